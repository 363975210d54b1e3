//! A ground-truth relation between two scans (Kümmerle et al. 2009): what `compare
//! --relations` scores a trajectory against.

/// One relation: where the scan at `t_j` stands in the frame of the scan at `t_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    pub t_i: f64,
    pub t_j: f64,
    pub dx: f64,
    pub dy: f64,
    pub dyaw: f64,
}
