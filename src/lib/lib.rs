//! stopgo turns a recorded stop-and-go survey — a 2D laser scanner and one or two GNSS
//! antennas on a trolley that rests at stations — into a georeferenced plan.
//!
//! The pipeline is a chain of file → file stages over one survey file (MCAP, JSON
//! messages, a JSON Schema per channel):
//!
//! ```text
//! raw logs ─ ingest ─► survey ─ features ─ register ─ adjust ─ georef ─► grid / export / compare / plan
//! ```
//!
//! Each stage is a pure function from `Params` to an `Outcome` in [`algo`]; [`stage`] is the
//! frame that reads the survey, copies through what a stage leaves alone, appends its
//! products and its provenance, and writes the result atomically.

/// The algorithms, one module per stage.
pub mod algo;
/// Recording from the instruments over serial (`stopgo capture`), and device emulators.
pub mod capture;
/// The error type, with file, line and record context.
pub mod error;
/// Coordinate reference systems (PROJ).
pub mod geo;
/// File formats: the MCAP survey file and the instruments' raw logs.
pub mod io;
/// The survey's plain data types.
pub mod model;
/// Accuracy reports of `stopgo compare`: JSON, Markdown, self-contained HTML.
pub mod report;
/// The stage frame: copy-through, provenance, atomic output.
pub mod stage;
/// One-screen summaries of survey files (`stopgo info`).
pub mod summary;

pub use error::{Error, Result};
