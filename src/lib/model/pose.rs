//! Estimated station poses with covariance.

use nalgebra::{Isometry2, Matrix2, Matrix3, SymmetricEigen, Vector2};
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

/// The frame of a local adjustment's datum block; each other block of a survey that fell
/// apart is in a frame of its own, [`block_frame`].
pub const LOCAL_FRAME: &str = "local";

/// The frame of block `block` of a local adjustment (0 is [`LOCAL_FRAME`]).
pub fn block_frame(block: usize) -> String {
    if block == 0 {
        LOCAL_FRAME.to_string()
    } else {
        format!("{LOCAL_FRAME}-block-{block}")
    }
}

/// Whether `frame` is one of a local adjustment's frames, [`block_frame`]'s.
pub fn is_block_frame(frame: &str) -> bool {
    frame == LOCAL_FRAME
        || frame
            .strip_prefix(LOCAL_FRAME)
            .and_then(|rest| rest.strip_prefix("-block-"))
            .is_some_and(|b| {
                b.bytes().all(|c| c.is_ascii_digit()) && !b.starts_with('0') && !b.is_empty()
            })
}

/// χ²(2 dof) 95 % quantile: scales σ axes to the 95 % error ellipse.
pub const CHI2_2_95: f64 = 5.991_464_547_107_979;

/// Semi-axes (95 %) and direction of the major axis (rad from the x axis, counter-clockwise,
/// (-π/2, π/2]) of a 2×2 position covariance.
pub fn ellipse95(c: &Matrix2<f64>) -> (f64, f64, f64) {
    let e = SymmetricEigen::new(*c);
    let (i, j) = if e.eigenvalues[0] >= e.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let v = e.eigenvectors.column(i);
    let mut angle = v[1].atan2(v[0]);
    if angle > std::f64::consts::FRAC_PI_2 {
        angle -= std::f64::consts::PI;
    } else if angle <= -std::f64::consts::FRAC_PI_2 {
        angle += std::f64::consts::PI;
    }
    let k = CHI2_2_95.sqrt();
    (
        k * e.eigenvalues[i].max(0.0).sqrt(),
        k * e.eigenvalues[j].max(0.0).sqrt(),
        angle,
    )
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
    /// The block of stations the pose shares a frame with: 0 holds the datum; stations of
    /// other blocks are each in their own block's frame, which no observation ties to it.
    #[serde(default)]
    pub block: u32,
    /// Constraints that hold the station.
    #[serde(default)]
    pub constraints: u32,
    /// No single constraint's loss would cut the station from its block's datum: an error
    /// in any one of them shows in the adjustment's residuals.
    #[serde(default)]
    pub controlled: bool,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_frames_are_known_and_nothing_else_is() {
        for b in 0..12 {
            assert!(is_block_frame(&block_frame(b)), "{b}");
        }
        assert_eq!(block_frame(0), "local");
        for other in [
            "EPSG:32633",
            "absolute",
            "local-block-0",
            "local-block-01",
            "local-block-+1",
            "local-block-",
            "local-block-x",
            "locals",
        ] {
            assert!(!is_block_frame(other), "{other}");
        }
    }

    #[test]
    fn ellipse_of_a_rotated_covariance_recovers_its_axes() {
        let (a, b, t) = (0.03_f64, 0.01_f64, 0.4_f64);
        let r = nalgebra::Rotation2::new(t).into_inner();
        let c = r * Matrix2::new(a * a, 0.0, 0.0, b * b) * r.transpose();
        let (a95, b95, dir) = ellipse95(&c);
        let k = CHI2_2_95.sqrt();
        assert!((a95 - k * a).abs() < 1e-12 && (b95 - k * b).abs() < 1e-12);
        assert!((dir - t).abs() < 1e-9, "{dir}");
    }
}

/// A reference pose (from `simulate`'s truth or a corrected log).
#[derive(Debug, Clone, PartialEq)]
pub struct TruthPose {
    pub name: String,
    pub stamp_ns: u64,
    pub x: f64,
    pub y: f64,
    /// rad.
    pub heading: f64,
}
