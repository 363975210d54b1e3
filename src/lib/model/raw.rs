//! Raw instrument text kept beside its decode, so nothing recorded is lost.

use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// One line as the instrument sent it (`stopgo.RawLine` on `/raw/<source>`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLine {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    /// File name or device the line came from; shared by every line of a log (a log
    /// has hundreds of thousands of lines, and one copy of its name is enough).
    #[serde(with = "shared_str")]
    pub source: Arc<str>,
    /// 1-based line number in the source.
    pub line: u64,
    pub text: String,
}

/// Serde for `Arc<str>` as a plain string (serde's own needs its `rc` feature).
mod shared_str {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::sync::Arc;

    pub fn serialize<S: Serializer>(s: &Arc<str>, ser: S) -> Result<S::Ok, S::Error> {
        ser.serialize_str(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Arc<str>, D::Error> {
        String::deserialize(d).map(Into::into)
    }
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
