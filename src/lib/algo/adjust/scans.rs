//! The error a station's scan puts into every constraint of that station.
//!
//! A scan's noise moves the station's pose as the scan sees it, y = x ∘ exp(δ), the same
//! way for every partner it is matched with. A constraint measures y_i⁻¹·y_j, not
//! x_i⁻¹·x_j: its error holds δ_j − Ad(T⁻¹)·δ_i besides its own, and around any loop the
//! δ cancel. Treated as independent, the constraints claim that shared part once per
//! partner, so loops close better than their covariances say (s0 well below 1) while the
//! poses are off by δ, which no loop shows.
//!
//! Modelled as it is: the adjustment estimates the y, each scan constraint keeping only
//! its own part of the covariance; an observation of the x (odometry) gets the δ added;
//! and each pose's covariance gets its δ and, in a local frame, the datum station's δ
//! carried to it (the frame is the datum's scan, not its true pose).

use crate::model::{ScanCovariance, pose2, xyt};
use nalgebra::{Matrix2, Matrix3, SymmetricEigen};
use std::collections::HashMap;

/// Least share of a constraint's covariance kept as its own: where the scans' shared part
/// reaches the whole covariance the two estimates disagree, and the constraint is not
/// credited with more than ten times the information it was given.
pub const LEAST_OWN_SHARE: f64 = 0.1;

/// How much of the survey the model covered, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Modelled {
    /// Stations with a scan covariance.
    pub stations: usize,
    /// Scan constraints whose own share was raised to [`LEAST_OWN_SHARE`] in some direction.
    pub own_share_floored: usize,
}

/// Each station's scan covariance, by station id.
pub fn by_station(scans: &[ScanCovariance]) -> HashMap<u32, Matrix3<f64>> {
    scans
        .iter()
        .map(|s| (s.station, s.covariance_matrix()))
        .collect()
}

/// SE(2) adjoint of the pose (x, y, θ): Ad·ε = the perturbation ε of the pose's own
/// frame expressed in its parent's (T ∘ exp(ε) = exp(Ad·ε) ∘ T).
pub fn adjoint(pose: &[f64; 3]) -> Matrix3<f64> {
    let (s, c) = pose[2].sin_cos();
    Matrix3::new(c, -s, pose[1], s, c, -pose[0], 0.0, 0.0, 1.0)
}

/// The inverse of the pose (x, y, θ).
fn inverse(pose: &[f64; 3]) -> [f64; 3] {
    xyt(&pose2(pose[0], pose[1], pose[2]).inverse())
}

/// The covariance the two scans put into a relative pose `measured` (of `to` in `from`'s
/// frame, error ε in T ∘ exp(ε)): δ_to + Ad(T⁻¹)·δ_from.
pub fn shared(measured: &[f64; 3], from: &Matrix3<f64>, to: &Matrix3<f64>) -> Matrix3<f64> {
    let a = adjoint(&inverse(measured));
    to + a * from * a.transpose()
}

/// The information of a scan constraint's own error: its covariance less the scans'
/// `shared` part, each whitened direction keeping at least [`LEAST_OWN_SHARE`]. Returns
/// it and whether that floor was reached. An information that cannot be inverted (a
/// direction it does not observe) is returned as it is.
pub fn own_information(information: &Matrix3<f64>, shared: &Matrix3<f64>) -> (Matrix3<f64>, bool) {
    // Whitened by the constraint's information Ω = Lᵀ·L (L = Λ^½·Uᵀ), the covariance is I
    // and the shared part M = L·S·Lᵀ; what is left is I − M.
    let e = SymmetricEigen::new(*information);
    if e.eigenvalues.min() <= 0.0 {
        return (*information, false);
    }
    let root = Matrix3::from_diagonal(&e.eigenvalues.map(f64::sqrt)) * e.eigenvectors.transpose();
    let m = SymmetricEigen::new(root * shared * root.transpose());
    let mut clipped = false;
    let mut inner = Matrix3::zeros();
    for k in 0..3 {
        let own = 1.0 - m.eigenvalues[k];
        let own = if own < LEAST_OWN_SHARE {
            clipped = true;
            LEAST_OWN_SHARE
        } else {
            own
        };
        let v = m.eigenvectors.column(k);
        inner += v * v.transpose() / own;
    }
    let own = root.transpose() * inner * root;
    (0.5 * (own + own.transpose()), clipped)
}

/// The information to adjust a relative observation with, between stations whose scans
/// have the covariances `from` and `to`: its own part when the scans measured it
/// (`by_scans`), else (odometry) its covariance with theirs added; as given when the scans
/// have none. Also says whether the own part was floored.
pub fn information(
    information: &Matrix3<f64>,
    measured: &[f64; 3],
    from: &Matrix3<f64>,
    to: &Matrix3<f64>,
    by_scans: bool,
) -> (Matrix3<f64>, bool) {
    let shared = shared(measured, from, to);
    // Without scan covariances the observation stays as measured, to the last bit.
    if shared == Matrix3::zeros() {
        (*information, false)
    } else if by_scans {
        own_information(information, &shared)
    } else {
        (plus_shared(information, &shared), false)
    }
}

/// The information of an observation of the true poses (odometry) between scan poses:
/// its covariance plus the scans' `shared` part.
pub fn plus_shared(information: &Matrix3<f64>, shared: &Matrix3<f64>) -> Matrix3<f64> {
    match information.try_inverse() {
        Some(covariance) => (covariance + shared)
            .try_inverse()
            .map_or(*information, |i| 0.5 * (i + i.transpose())),
        None => *information,
    }
}

/// What the scans add to the covariance of an adjusted pose (x, y, θ in the adjustment's
/// frame): the station's own δ, and when the frame is held at another station (the
/// datum), that station's δ carried to it. The datum itself gets nothing: the frame is
/// its scan.
pub fn pose_covariance(
    pose: &[f64; 3],
    own: &Matrix3<f64>,
    datum: Option<(&[f64; 3], &Matrix3<f64>)>,
) -> Matrix3<f64> {
    let mut body = *own;
    if let Some((datum_pose, datum_scan)) = datum {
        // The pose relative to the datum, U = D⁻¹·P; the datum's δ moves it by
        // −Ad(U⁻¹)·δ_d in its own frame.
        let d = pose2(datum_pose[0], datum_pose[1], datum_pose[2]);
        let u = xyt(&(d.inverse() * pose2(pose[0], pose[1], pose[2])));
        let a = adjoint(&inverse(&u));
        body += a * datum_scan * a.transpose();
    }
    // From the pose's own frame to the adjustment's: the position turned by θ.
    let (s, c) = pose[2].sin_cos();
    let mut to_world = Matrix3::identity();
    to_world
        .fixed_view_mut::<2, 2>(0, 0)
        .copy_from(&Matrix2::new(c, -s, s, c));
    to_world * body * to_world.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// The relative pose's error (of `to` in `from`'s frame, ε in T ∘ exp(ε)) when the two
    /// scans see their stations moved by δ_from and δ_to.
    fn error_of(
        from: &[f64; 3],
        to: &[f64; 3],
        d_from: &[f64; 3],
        d_to: &[f64; 3],
    ) -> Vector3<f64> {
        let p = |v: &[f64; 3]| pose2(v[0], v[1], v[2]);
        let truth = p(from).inverse() * p(to);
        let seen = (p(from) * p(d_from)).inverse() * (p(to) * p(d_to));
        let e = xyt(&(truth.inverse() * seen));
        Vector3::new(e[0], e[1], e[2])
    }

    #[test]
    fn the_shared_part_is_what_a_scan_s_pose_error_does_to_the_constraint() {
        let (from, to) = ([1.0, -2.0, 0.7], [4.0, 3.0, -2.1]);
        let measured = xyt(&(pose2(1.0, -2.0, 0.7).inverse() * pose2(4.0, 3.0, -2.1)));
        let d = [2e-6, -3e-6, 4e-6];
        let v = Vector3::new(d[0], d[1], d[2]);
        for (d_from, d_to) in [(d, [0.0; 3]), ([0.0; 3], d)] {
            let e = error_of(&from, &to, &d_from, &d_to);
            let one = v * v.transpose();
            let zero = Matrix3::zeros();
            let (sf, st) = if d_from == d {
                (one, zero)
            } else {
                (zero, one)
            };
            let predicted = shared(&measured, &sf, &st);
            let seen = e * e.transpose();
            assert!(
                (predicted - seen).abs().max() < 1e-3 * seen.abs().max(),
                "{predicted} vs {seen}"
            );
        }
    }

    #[test]
    fn the_own_information_is_what_is_left_of_the_covariance() {
        let covariance = Matrix3::new(4e-8, 1e-8, 2e-9, 1e-8, 9e-8, -3e-9, 2e-9, -3e-9, 1e-9);
        let information = covariance.try_inverse().unwrap();
        let (none, floored) = own_information(&information, &Matrix3::zeros());
        assert!(!floored);
        assert!((none - information).abs().max() < 1e-6 * information.abs().max());
        let (half, floored) = own_information(&information, &(covariance * 0.5));
        assert!(!floored);
        assert!((half - information * 2.0).abs().max() < 1e-6 * information.abs().max());
        // A shared part as large as the whole is inconsistent: the constraint keeps its floor.
        let (all, floored) = own_information(&information, &covariance);
        assert!(floored);
        let expected = information / LEAST_OWN_SHARE;
        assert!((all - expected).abs().max() < 1e-6 * expected.abs().max());
        // Observations of the true poses get the scans' part added instead.
        let plus = plus_shared(&information, &covariance);
        assert!((plus - information * 0.5).abs().max() < 1e-6 * information.abs().max());
    }

    #[test]
    fn the_datum_s_scan_error_swings_the_stations_far_from_it() {
        // The frame is the datum's scan: a rotation error σ at the datum moves a station
        // 10 m along its x axis by 10·σ sideways, and turns it by σ.
        let sigma = 1e-5;
        let datum_scan = Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, sigma * sigma));
        let datum = [0.0, 0.0, 0.0];
        let station = [10.0, 0.0, std::f64::consts::FRAC_PI_2];
        let c = pose_covariance(&station, &Matrix3::zeros(), Some((&datum, &datum_scan)));
        assert!(c[(0, 0)].abs() < 1e-20, "{c}");
        assert!(
            (c[(1, 1)] - 100.0 * sigma * sigma).abs() < 1e-6 * 100.0 * sigma * sigma,
            "{c}"
        );
        assert!(
            (c[(2, 2)] - sigma * sigma).abs() < 1e-6 * sigma * sigma,
            "{c}"
        );
        // Its own error is turned into the frame: a station facing +y moves its x error
        // along the frame's y.
        let own = Matrix3::from_diagonal(&Vector3::new(4e-8, 0.0, 0.0));
        let c = pose_covariance(&station, &own, None);
        assert!(
            (c[(1, 1)] - 4e-8).abs() < 1e-15 && c[(0, 0)].abs() < 1e-20,
            "{c}"
        );
    }
}
