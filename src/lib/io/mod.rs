//! Reading and writing files: MCAP surveys and, one module each, the instruments' formats.

pub mod g2o;
pub mod mcap;
pub mod path;

pub use path::{Input, Output};
