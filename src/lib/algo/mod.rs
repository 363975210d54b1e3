//! The algorithms, one module per stage: pure functions from `Params` to an `Outcome`.

pub mod ingest;
pub mod register;
pub mod simulate;
