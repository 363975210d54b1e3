//! Raw instrument text kept beside its decode, so nothing recorded is lost.

use serde::{Deserialize, Serialize};

/// One line as the instrument sent it (`stopgo.RawLine` on `/raw/<source>`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLine {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    /// File name or device the line came from.
    pub source: String,
    /// 1-based line number in the source.
    pub line: u64,
    pub text: String,
}

/// A wheel-odometry reading (`stopgo.Odometry` on `/odom`): the robot's own dead reckoning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Odometry {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}
