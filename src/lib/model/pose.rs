//! Estimated station poses with covariance.

use nalgebra::{Isometry2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

/// A rigid motion in the plane: sensor frame → local (or CRS) frame.
pub type Pose2 = Isometry2<f64>;
/// A 3×3 covariance in (x, y, θ): m², m·rad, rad².
pub type Cov3 = Matrix3<f64>;

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut w = a.rem_euclid(two_pi);
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

/// Builds a pose from x, y (m) and heading θ (rad).
pub fn pose2(x: f64, y: f64, theta: f64) -> Pose2 {
    Isometry2::new(Vector2::new(x, y), theta)
}

/// (x, y, θ) of a pose, θ wrapped to (-π, π].
pub fn xyt(p: &Pose2) -> [f64; 3] {
    [
        p.translation.x,
        p.translation.y,
        wrap_angle(p.rotation.angle()),
    ]
}

/// A row-major 3×3 array from a matrix.
pub fn mat3_to_array(m: &Matrix3<f64>) -> [f64; 9] {
    let mut a = [0.0; 9];
    for r in 0..3 {
        for c in 0..3 {
            a[3 * r + c] = m[(r, c)];
        }
    }
    a
}

/// A matrix from a row-major 3×3 array.
pub fn array_to_mat3(a: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::from_row_slice(a)
}

/// The estimated pose of one station (`stopgo.Pose` on `/poses`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseRecord {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    pub station: u32,
    pub name: String,
    /// `local`, or the CRS the pose is in (e.g. `EPSG:32633`).
    pub frame_id: String,
    pub x: f64,
    pub y: f64,
    /// Heading, rad, (-π, π].
    pub theta: f64,
    /// Covariance of (x, y, θ), row-major.
    pub covariance: [f64; 9],
}

impl PoseRecord {
    pub fn pose(&self) -> Pose2 {
        pose2(self.x, self.y, self.theta)
    }

    pub fn cov(&self) -> Cov3 {
        array_to_mat3(&self.covariance)
    }
}

/// `foxglove.FrameTransform` on `/tf`, so Foxglove draws each station.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameTransform {
    #[serde(with = "crate::model::time")]
    pub timestamp: u64,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: super::scan::WireVec3,
    pub rotation: super::scan::WireQuat,
}

impl FrameTransform {
    /// The transform that places `record`'s station in its frame.
    pub fn of(record: &PoseRecord) -> Self {
        FrameTransform {
            timestamp: record.stamp_ns,
            parent_frame_id: record.frame_id.clone(),
            child_frame_id: record.name.clone(),
            translation: super::scan::WireVec3 {
                x: record.x,
                y: record.y,
                z: 0.0,
            },
            rotation: super::scan::WireQuat::yaw(record.theta),
        }
    }
}
