//! Reading and writing files: MCAP surveys and, one module each, the instruments' formats.

pub mod mcap;
pub mod path;
pub mod world;

pub use path::{Input, Output};
