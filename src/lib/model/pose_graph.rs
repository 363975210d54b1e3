//! The pose graph an adjustment solves: poses as (x, y, θ), and what was observed of them
//! (relative poses, lever-arm positions, headings, priors). Plain data, so the g2o reader
//! and writer and the adjustment share it; the residuals and Jacobians are the
//! adjustment's (`algo::adjust::graph`).

use nalgebra::{Matrix2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

/// A pose as the engine holds it: x, y (m), θ (rad).
pub type Xyt = [f64; 3];

/// One observation. Poses are indices into the problem's pose list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Observation {
    /// Pose `to` seen from pose `from`: `pose_to = pose_from ∘ measured`. The residual is
    /// the SE(2) logarithm of `measured⁻¹ ∘ pose_from⁻¹ ∘ pose_to` (as GTSAM's
    /// `BetweenFactor<Pose2>`), so it is exact for large rotations too.
    Relative {
        from: usize,
        to: usize,
        measured: Xyt,
        information: Matrix3<f64>,
    },
    /// The position of a point at lever arm `lever` (m, in the pose's frame) on the
    /// trolley: `p = t + R(θ)·l`, e.g. a GNSS antenna's fix in the local or CRS frame.
    LeverArm {
        pose: usize,
        lever: Vector2<f64>,
        measured: Vector2<f64>,
        information: Matrix2<f64>,
    },
    /// Two lever-arm points of one antenna's time-correlated error, at poses `from` and
    /// `to`: `p_to − Φ·p_from`, with `p = t + R(θ)·l` (each pose with its own lever, e.g.
    /// scaled to the grid) and Φ the `transition` of the error from one to the other (the
    /// innovation of a Gauss-Markov error, `georef::series`).
    LeverArmLink {
        from: usize,
        to: usize,
        lever_from: Vector2<f64>,
        lever_to: Vector2<f64>,
        transition: Matrix2<f64>,
        measured: Vector2<f64>,
        information: Matrix2<f64>,
    },
    /// The heading θ of a pose (rad), e.g. from a dual-antenna receiver; information in 1/rad².
    Heading {
        pose: usize,
        measured: f64,
        information: f64,
    },
    /// A prior on a whole pose: residual (x − x₀, y − y₀, wrap(θ − θ₀)).
    Prior {
        pose: usize,
        measured: Xyt,
        information: Matrix3<f64>,
    },
}

/// The poses to estimate and what was observed of them.
#[derive(Debug, Clone, Default)]
pub struct Problem {
    /// Initial values, (x, y, θ).
    pub poses: Vec<Xyt>,
    /// Poses held at their initial values (the datum).
    pub fixed: Vec<bool>,
    pub observations: Vec<Observation>,
}
