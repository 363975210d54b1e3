//! A station: one rest of the trolley, with the scan fused from its sweeps.

use super::Scan;
use serde::{Deserialize, Serialize};

/// One rest of the trolley between two moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Station {
    /// Station number, 0-based, in recording order.
    pub id: u32,
    /// Name as given in the field (or `S<id>`).
    pub name: String,
    /// Start of the rest, ns.
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub start_ns: u64,
    /// End of the rest, ns.
    #[serde(rename = "end", with = "crate::model::time")]
    pub end_ns: u64,
    /// How many sweeps were fused into `scan`.
    pub scans_fused: u32,
    /// The station's scan: the per-beam fusion of its sweeps, with their spread as σ.
    /// `None` for a bare marker written by `capture` before `ingest` fused the sweeps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scan: Option<Scan>,
}

impl Station {
    /// Whether time `t_ns` lies within the rest.
    pub fn contains(&self, t_ns: u64) -> bool {
        (self.start_ns..=self.end_ns).contains(&t_ns)
    }
}
