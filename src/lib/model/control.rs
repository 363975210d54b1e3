//! Ground truth: total-station control points and GNSS perimeters.

use serde::{Deserialize, Serialize};

/// A point measured independently of the survey (`stopgo.ControlPoint` on `/control`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlPoint {
    pub id: String,
    /// Easting or local x, m.
    pub x: f64,
    /// Northing or local y, m.
    pub y: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z: Option<f64>,
    /// Standard deviations, m (0 when unknown).
    pub sigma_x: f64,
    pub sigma_y: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_z: Option<f64>,
    /// Point code: `corner`, `wall`, or the instrument's own code.
    pub code: String,
}
