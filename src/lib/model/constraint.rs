//! A relative pose between two stations, as found by registration.

use super::pose::{Pose2, array_to_mat3, pose2};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// The transform that maps station `to`'s frame into station `from`'s
/// (`stopgo.Constraint` on `/constraints`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constraint {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    pub from: u32,
    pub to: u32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Information (inverse covariance) of the error in the measurement's own frame, as g2o
    /// defines it: of ε in T ∘ exp(ε), so ε_xy = Rᵀ(θ)·δ(x, y). Row-major.
    pub information: [f64; 9],
    /// `plicp`, `features`, `global`, `odometry`, `g2o`, …
    pub method: String,
    pub iterations: u32,
    /// Share of the new scan's points that found a correspondence.
    pub inlier_ratio: f64,
    /// RMS of the perpendicular residuals, m.
    pub rms: f64,
    /// A-posteriori standard deviation of unit weight.
    pub s0: f64,
    pub correspondences: u32,
    /// One direction was not observed (a corridor): the information says how little.
    pub degenerate: bool,
}

impl Constraint {
    pub fn transform(&self) -> Pose2 {
        pose2(self.x, self.y, self.theta)
    }

    pub fn information_matrix(&self) -> Matrix3<f64> {
        array_to_mat3(&self.information)
    }
}

/// The error of one station's scan that its constraints share: the covariance of
/// (x, y, θ), in the station's own frame (ε in T ∘ exp(ε)), of the scan's fit to a
/// perfect map of the beams its constraints use (`stopgo.ScanCovariance` on
/// `/scan_covariance`; how it is fitted: `register::plicp::shared_covariance`).
///
/// The noise of a scan enters every constraint the station is in as an error of the
/// station's pose, through the beams each constraint uses. Part of each constraint's
/// covariance is therefore shared with the station's other constraints, and no loop can
/// show it; the adjustment takes it out of the constraints and adds it to the pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanCovariance {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    pub station: u32,
    /// Row-major 3×3: m², m·rad, rad². Zero in a direction the scan does not observe.
    pub covariance: [f64; 9],
    /// Segments that determine it.
    pub lines: u32,
}

impl ScanCovariance {
    pub fn covariance_matrix(&self) -> Matrix3<f64> {
        array_to_mat3(&self.covariance)
    }
}
