//! The algorithms: pure functions from `Params` to an `Outcome`, no I/O.

pub mod adjust;
