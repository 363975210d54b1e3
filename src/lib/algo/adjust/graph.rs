//! The observations of the adjustment linearised: each gives its residual, its analytic
//! Jacobian with respect to the (x, y, θ) of the poses it involves, and its information.
//!
//! One enum (`model::pose_graph::Observation`) for every kind, so `georef` adds GNSS
//! antennas and headings to the same problem as the registration's relative poses.

use crate::model::pose_graph::{Observation, Xyt};
use crate::model::wrap_angle;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// An observation linearised at the current poses. Rows beyond `dim` are zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearized {
    /// Number of scalar components (2 or 3, 1 for a heading).
    pub dim: usize,
    pub residual: Vector3<f64>,
    /// ∂residual/∂(x, y, θ) of each involved pose; the second is `None` for unary ones.
    pub jacobians: [(usize, Matrix3<f64>); 2],
    pub binary: bool,
    pub information: Matrix3<f64>,
}

fn rot(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// J = R(π/2): the derivative of R(θ) is J·R(θ).
const J: Matrix2<f64> = Matrix2::new(0.0, -1.0, 1.0, 0.0);

/// The point at `lever` on a pose, t + R(θ)·l, and its Jacobian (rows beyond 2 zero).
fn lever_point(p: &Xyt, lever: &Vector2<f64>) -> (Vector2<f64>, Matrix3<f64>) {
    let rl = rot(p[2]) * lever;
    let jrl = J * rl;
    let mut jp = Matrix3::zeros();
    jp[(0, 0)] = 1.0;
    jp[(1, 1)] = 1.0;
    jp[(0, 2)] = jrl.x;
    jp[(1, 2)] = jrl.y;
    (Vector2::new(p[0] + rl.x, p[1] + rl.y), jp)
}

/// The inverse of SE(2)'s V(φ) is [α β; −β α] with α = (φ/2)·cot(φ/2), β = φ/2.
/// Returns α and dα/dφ (series near 0, where cot blows up).
fn alpha(phi: f64) -> (f64, f64) {
    if phi.abs() < 1e-4 {
        let p2 = phi * phi;
        (
            1.0 - p2 / 12.0 - p2 * p2 / 720.0,
            -phi / 6.0 - p2 * phi / 180.0,
        )
    } else {
        let h = 0.5 * phi;
        let (s, c) = h.sin_cos();
        (h * c / s, 0.5 * c / s - 0.5 * h / (s * s))
    }
}

impl Observation {
    /// The poses it involves (one or two).
    pub fn poses(&self) -> (usize, Option<usize>) {
        match *self {
            Observation::Relative { from, to, .. } | Observation::LeverArmLink { from, to, .. } => {
                (from, Some(to))
            }
            Observation::LeverArm { pose, .. }
            | Observation::Heading { pose, .. }
            | Observation::Prior { pose, .. } => (pose, None),
        }
    }

    /// Number of scalar components.
    pub fn dim(&self) -> usize {
        match self {
            Observation::Relative { .. } | Observation::Prior { .. } => 3,
            Observation::LeverArm { .. } | Observation::LeverArmLink { .. } => 2,
            Observation::Heading { .. } => 1,
        }
    }

    /// Whether it fixes the frame (absolute position or heading), so no datum is needed.
    pub fn is_absolute(&self) -> bool {
        !matches!(self, Observation::Relative { .. })
    }

    /// The information matrix, zero-padded to 3×3.
    pub fn information(&self) -> Matrix3<f64> {
        match self {
            Observation::Relative { information, .. } | Observation::Prior { information, .. } => {
                *information
            }
            Observation::LeverArm { information, .. }
            | Observation::LeverArmLink { information, .. } => {
                let mut m = Matrix3::zeros();
                m.fixed_view_mut::<2, 2>(0, 0).copy_from(information);
                m
            }
            Observation::Heading { information, .. } => {
                let mut m = Matrix3::zeros();
                m[(0, 0)] = *information;
                m
            }
        }
    }

    /// Residual only (cheaper than [`Self::linearize`]).
    pub fn residual(&self, poses: &[Xyt]) -> Vector3<f64> {
        self.evaluate(poses, false).residual
    }

    /// Residual and analytic Jacobians at `poses`.
    pub fn linearize(&self, poses: &[Xyt]) -> Linearized {
        self.evaluate(poses, true)
    }

    fn evaluate(&self, poses: &[Xyt], jacobians: bool) -> Linearized {
        let mut out = Linearized {
            dim: self.dim(),
            residual: Vector3::zeros(),
            jacobians: [(0, Matrix3::zeros()), (0, Matrix3::zeros())],
            binary: false,
            information: self.information(),
        };
        match *self {
            Observation::Relative {
                from, to, measured, ..
            } => {
                let (pi, pj) = (poses[from], poses[to]);
                let ri_t = rot(pi[2]).transpose();
                let rm_t = rot(measured[2]).transpose();
                let dt = Vector2::new(pj[0] - pi[0], pj[1] - pi[1]);
                let d = ri_t * dt;
                let t_delta = rm_t * (d - Vector2::new(measured[0], measured[1]));
                let phi = wrap_angle(pj[2] - pi[2] - measured[2]);
                let (a, da) = alpha(phi);
                let b = 0.5 * phi;
                let v_inv = Matrix2::new(a, b, -b, a);
                let r_xy = v_inv * t_delta;
                out.residual = Vector3::new(r_xy.x, r_xy.y, phi);
                out.binary = true;
                if jacobians {
                    // ∂r_xy/∂φ through V⁻¹(φ); ∂φ/∂θ_j = 1, ∂φ/∂θ_i = −1.
                    let dv = Matrix2::new(da, 0.5, -0.5, da) * t_delta;
                    let a_t = v_inv * rm_t * ri_t; // ∂r_xy/∂t_j = −∂r_xy/∂t_i
                    let d_theta_i = v_inv * rm_t * (-(J * d)) - dv;
                    let mut ji = Matrix3::zeros();
                    ji.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-a_t));
                    ji.fixed_view_mut::<2, 1>(0, 2).copy_from(&d_theta_i);
                    ji[(2, 2)] = -1.0;
                    let mut jj = Matrix3::zeros();
                    jj.fixed_view_mut::<2, 2>(0, 0).copy_from(&a_t);
                    jj.fixed_view_mut::<2, 1>(0, 2).copy_from(&dv);
                    jj[(2, 2)] = 1.0;
                    out.jacobians = [(from, ji), (to, jj)];
                }
            }
            Observation::LeverArm {
                pose,
                lever,
                measured,
                ..
            } => {
                let (p, jp) = lever_point(&poses[pose], &lever);
                let v = p - measured;
                out.residual = Vector3::new(v.x, v.y, 0.0);
                out.jacobians[0] = (pose, jp);
            }
            Observation::LeverArmLink {
                from,
                to,
                lever_from,
                lever_to,
                transition,
                measured,
                ..
            } => {
                let (pf, jf) = lever_point(&poses[from], &lever_from);
                let (pt, jt) = lever_point(&poses[to], &lever_to);
                let v = pt - transition * pf - measured;
                out.residual = Vector3::new(v.x, v.y, 0.0);
                out.binary = true;
                let mut phi = Matrix3::zeros();
                phi.fixed_view_mut::<2, 2>(0, 0).copy_from(&transition);
                out.jacobians = [(from, -(phi * jf)), (to, jt)];
            }
            Observation::Heading { pose, measured, .. } => {
                out.residual = Vector3::new(wrap_angle(poses[pose][2] - measured), 0.0, 0.0);
                let mut jp = Matrix3::zeros();
                jp[(0, 2)] = 1.0;
                out.jacobians[0] = (pose, jp);
            }
            Observation::Prior { pose, measured, .. } => {
                let p = poses[pose];
                out.residual = Vector3::new(
                    p[0] - measured[0],
                    p[1] - measured[1],
                    wrap_angle(p[2] - measured[2]),
                );
                out.jacobians[0] = (pose, Matrix3::identity());
            }
        }
        out
    }

    /// rᵀ Ω r at `poses`.
    pub fn chi2(&self, poses: &[Xyt]) -> f64 {
        let r = self.residual(poses);
        r.dot(&(self.information() * r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Central differences of the residual, wrapping the angle component.
    fn numeric(obs: &Observation, poses: &[Xyt], pose: usize) -> Matrix3<f64> {
        let h = 1e-6;
        let mut m = Matrix3::zeros();
        for k in 0..3 {
            let mut plus = poses.to_vec();
            let mut minus = poses.to_vec();
            plus[pose][k] += h;
            minus[pose][k] -= h;
            let mut d = obs.residual(&plus) - obs.residual(&minus);
            if matches!(
                obs,
                Observation::Relative { .. } | Observation::Prior { .. }
            ) {
                d[2] = wrap_angle(d[2]);
            }
            if matches!(obs, Observation::Heading { .. }) {
                d[0] = wrap_angle(d[0]);
            }
            m.set_column(k, &(d / (2.0 * h)));
        }
        m
    }

    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let mut p = || -> Xyt {
                [
                    rng.random_range(-10.0..10.0),
                    rng.random_range(-10.0..10.0),
                    rng.random_range(-3.1..3.1),
                ]
            };
            let poses = vec![p(), p()];
            let m = p();
            let info = Matrix3::identity();
            let observations = [
                Observation::Relative {
                    from: 0,
                    to: 1,
                    measured: m,
                    information: info,
                },
                // Near-zero angular residual, where V⁻¹ uses its series.
                Observation::Relative {
                    from: 0,
                    to: 1,
                    measured: [m[0], m[1], wrap_angle(poses[1][2] - poses[0][2] + 1e-5)],
                    information: info,
                },
                Observation::LeverArm {
                    pose: 1,
                    lever: Vector2::new(m[0] * 0.1, m[1] * 0.1),
                    measured: Vector2::new(m[1], m[0]),
                    information: Matrix2::identity(),
                },
                Observation::LeverArmLink {
                    from: 0,
                    to: 1,
                    lever_from: Vector2::new(m[1] * 0.1, m[0] * 0.2),
                    lever_to: Vector2::new(m[0] * 0.1, m[1] * 0.1),
                    transition: Matrix2::new(0.6, 0.1, -0.05, 0.5),
                    measured: Vector2::new(m[1], m[0]),
                    information: Matrix2::identity(),
                },
                Observation::Heading {
                    pose: 0,
                    measured: m[2],
                    information: 1.0,
                },
                Observation::Prior {
                    pose: 1,
                    measured: m,
                    information: info,
                },
            ];
            for obs in &observations {
                let lin = obs.linearize(&poses);
                let n = if lin.binary { 2 } else { 1 };
                for (pose, analytic) in &lin.jacobians[..n] {
                    let num = numeric(obs, &poses, *pose);
                    let err = (analytic - num).abs().max();
                    assert!(err < 1e-6, "{obs:?} pose {pose}: {analytic} vs {num}");
                }
            }
        }
    }

    #[test]
    fn relative_residual_vanishes_at_the_measured_transform() {
        let measured = [1.5, -0.3, 2.9];
        let from = [3.0, 4.0, -2.5];
        let to = crate::model::xyt(
            &(crate::model::pose2(from[0], from[1], from[2])
                * crate::model::pose2(measured[0], measured[1], measured[2])),
        );
        let obs = Observation::Relative {
            from: 0,
            to: 1,
            measured,
            information: Matrix3::identity(),
        };
        assert!(obs.residual(&[from, to]).norm() < 1e-12);
    }
}
