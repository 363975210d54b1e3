//! The algorithms of the pipeline: pure functions from `Params` to an `Outcome`, no I/O.

pub mod features;
