//! Pose guesses for registration from the other sensors: wheel odometry, or GNSS
//! positions with a dual-antenna or arm heading.

use crate::algo::simulate::radii;
use crate::model::{GnssFix, GnssHeading, Odometry, Pose2, Station, pose2};
use nalgebra::{Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

/// The odometry pose at `t` (the reading at or before it).
fn odometry_at(odometry: &[Odometry], t: u64) -> Option<Pose2> {
    let i = odometry.partition_point(|o| o.stamp_ns <= t);
    let o = odometry.get(i.checked_sub(1)?)?;
    Some(pose2(o.x, o.y, o.theta))
}

/// Each station's pose in the odometry frame, at the middle of its rest.
pub fn odometry_poses(stations: &[Station], odometry: &[Odometry]) -> Vec<Option<Pose2>> {
    stations
        .iter()
        .map(|s| odometry_at(odometry, s.start_ns / 2 + s.end_ns / 2))
        .collect()
}

/// The mean of an antenna's fixes during a rest, in a local east-north frame around
/// `origin` (lat, lon in degrees), m.
fn mean_position(fixes: &[GnssFix], s: &Station, origin: (f64, f64)) -> Option<Point2<f64>> {
    let (m, n) = radii(origin.0);
    let (mut e, mut north, mut k) = (0.0, 0.0, 0.0);
    for f in fixes.iter().filter(|f| s.contains(f.stamp_ns)) {
        e += (f.longitude - origin.1).to_radians() * n * origin.0.to_radians().cos();
        north += (f.latitude - origin.0).to_radians() * m;
        k += 1.0;
    }
    (k > 0.0).then(|| Point2::new(e / k, north / k))
}

/// Each station's pose in a local east-north frame from GNSS: the scanner antenna's mean
/// position, and the heading from a dual-antenna receiver's headings or, failing that,
/// from the second antenna on the arm (along the scanner's x axis).
pub fn gnss_poses(
    stations: &[Station],
    scanner: &[GnssFix],
    target: Option<&[GnssFix]>,
    headings: &[GnssHeading],
) -> Vec<Option<Pose2>> {
    let Some(first) = scanner.first() else {
        return vec![None; stations.len()];
    };
    let origin = (first.latitude, first.longitude);
    stations
        .iter()
        .map(|s| {
            let p = mean_position(scanner, s, origin)?;
            let (mut sx, mut sy) = (0.0, 0.0);
            for h in headings.iter().filter(|h| s.contains(h.stamp_ns)) {
                // True heading clockwise from north → angle counter-clockwise from east.
                let a = (90.0 - h.heading_deg).to_radians();
                sx += a.cos();
                sy += a.sin();
            }
            let theta = if sx != 0.0 || sy != 0.0 {
                sy.atan2(sx)
            } else {
                let q = mean_position(target?, s, origin)?;
                (q.y - p.y).atan2(q.x - p.x)
            };
            Some(pose2(p.x, p.y, theta))
        })
        .collect()
}

/// The relative pose of station `j` seen from station `i`, from absolute guesses.
pub fn relative(poses: &[Option<Pose2>], i: usize, j: usize) -> Option<Pose2> {
    Some(poses[i]?.inverse() * poses[j]?)
}

/// How far off a relative odometry guess may be: wheel odometry drifts with distance and
/// turn (wheel-diameter and track-width errors of a few per mille to a per cent).
/// σ_xy = translation + translation_per_m · d; σ_θ = rotation + rotation_per_rad · |turn|
/// + rotation_per_m · d.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseModel {
    pub translation_m: f64,
    pub translation_per_m: f64,
    pub rotation_rad: f64,
    pub rotation_per_rad: f64,
    pub rotation_per_m: f64,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel {
            translation_m: 0.02,
            translation_per_m: 0.02,
            rotation_rad: 0.005,
            rotation_per_rad: 0.02,
            rotation_per_m: 0.005,
        }
    }
}

/// Median of a Rayleigh variable of unit σ (a 2D error's length) and of |N(0, 1)|.
const RAYLEIGH_MEDIAN: f64 = 1.177_410_022_515_474_6;
const HALF_NORMAL_MEDIAN: f64 = 0.674_489_750_196_081_7;

impl NoiseModel {
    /// σ of translation (each axis) and rotation of a relative guess.
    pub fn sigmas(&self, rel: &Pose2) -> (f64, f64) {
        let d = rel.translation.vector.norm();
        let turn = rel.rotation.angle().abs();
        (
            self.translation_m + self.translation_per_m * d,
            self.rotation_rad + self.rotation_per_rad * turn + self.rotation_per_m * d,
        )
    }

    pub fn covariance(&self, rel: &Pose2) -> Matrix3<f64> {
        let (st, sr) = self.sigmas(rel);
        Matrix3::from_diagonal(&Vector3::new(st * st, st * st, sr * sr))
    }

    /// The default model's shape scaled to the survey, from (guess, match) pairs of the
    /// same moves: each error over the σ the default gives it, scaled first by its median
    /// (blind to the matches that went wrong while they are fewer than half) and then by
    /// the RMS of the errors within 3 σ of that scale, so that the wrong matches, which
    /// lie far beyond, do not bias it. With fewer than 5 pairs the default is kept.
    pub fn estimate(pairs: &[(Pose2, Pose2)]) -> Self {
        let base = NoiseModel::default();
        if pairs.len() < 5 {
            return base;
        }
        let mut ut = Vec::with_capacity(pairs.len());
        let mut ur = Vec::with_capacity(pairs.len());
        for (guess, matched) in pairs {
            let e = guess.inverse() * matched;
            let (st, sr) = base.sigmas(guess);
            ut.push(e.translation.vector.norm() / st);
            ur.push(crate::model::wrap_angle(e.rotation.angle()).abs() / sr);
        }
        // A 2D error's length is Rayleigh (2 degrees of freedom), |rotation| half-normal.
        let kt = robust_scale(&mut ut, RAYLEIGH_MEDIAN, 2.0);
        let kr = robust_scale(&mut ur, HALF_NORMAL_MEDIAN, 1.0);
        NoiseModel {
            translation_m: base.translation_m * kt,
            translation_per_m: base.translation_per_m * kt,
            rotation_rad: base.rotation_rad * kr,
            rotation_per_rad: base.rotation_per_rad * kr,
            rotation_per_m: base.rotation_per_m * kr,
        }
    }
}

/// σ of errors `u` whose lengths have `dof` normal components of that σ: the median
/// over `unit_median` (the median of a unit-σ length) as a start, then twice the RMS of
/// those within 3 σ, corrected for the cut.
fn robust_scale(u: &mut [f64], unit_median: f64, dof: f64) -> f64 {
    let m = u.len() / 2;
    let mut k = *u.select_nth_unstable_by(m, f64::total_cmp).1 / unit_median;
    for _ in 0..2 {
        let cut = 3.0 * k;
        let (sum, n) = u
            .iter()
            .filter(|&&v| v <= cut)
            .fold((0.0, 0usize), |(s, n), &v| (s + v * v, n + 1));
        if n < 5 || sum <= 0.0 {
            break;
        }
        k = (sum / (n as f64 * dof * TRUNCATED_SECOND_MOMENT[dof as usize - 1])).sqrt();
    }
    k.clamp(0.02, 100.0)
}

/// E[u² | u ≤ 3σ] / (dof σ²) for one and two normal components (|N| and Rayleigh), so
/// that the RMS of the errors kept by a 3 σ cut estimates σ without bias.
const TRUNCATED_SECOND_MOMENT: [f64; 2] = [0.973_337, 0.949_448];

/// How far a GNSS guess may be off: a few centimetres, and the heading's error.
pub fn gnss_covariance() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(
        0.03f64.powi(2),
        0.03f64.powi(2),
        0.01f64.powi(2),
    ))
}

/// No guess at all: anywhere within metres, any heading.
pub fn unknown_covariance() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(4.0, 4.0, 10.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn the_noise_is_estimated_from_the_matches_that_agree_and_not_the_ones_that_went_wrong() {
        // Odometry three times worse than the default, a third of the matches far off.
        let truth = NoiseModel::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut pairs = Vec::new();
        for k in 0..600 {
            let guess = pose2(0.5 + (k % 7) as f64 * 0.3, 0.1, 0.05 * (k % 5) as f64);
            let (st, sr) = truth.sigmas(&guess);
            let e = if k % 3 == 0 {
                pose2(2.0, -1.0, 1.0)
            } else {
                pose2(
                    3.0 * st * unit.sample(&mut rng),
                    3.0 * st * unit.sample(&mut rng),
                    3.0 * sr * unit.sample(&mut rng),
                )
            };
            pairs.push((guess, guess * e));
        }
        let m = NoiseModel::estimate(&pairs);
        // The far-off third is cut; the scale is the inliers' own.
        let kt = m.translation_m / truth.translation_m;
        let kr = m.rotation_rad / truth.rotation_rad;
        assert!((2.7..3.3).contains(&kt), "{kt}");
        assert!((2.7..3.3).contains(&kr), "{kr}");
    }
}
