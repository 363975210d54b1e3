//! The algorithms, one module per stage and the pieces stages share: pure functions from `Params` to an `Outcome`, no I/O.

pub mod adjust;
pub mod compare;
pub mod disjoint;
pub mod features;
pub mod georef;
pub mod grid;
pub mod ingest;
pub mod plan;
pub mod register;
pub mod simulate;
pub mod walls;
