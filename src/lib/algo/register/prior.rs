//! Pose guesses for registration from the other sensors: wheel odometry, or GNSS
//! positions with a dual-antenna or arm heading.

use crate::algo::simulate::radii;
use crate::model::{GnssFix, GnssHeading, Odometry, Pose2, Station, pose2};
use nalgebra::{Matrix3, Point2, Vector3};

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

/// How far a relative guess may be off: wheel odometry drifts with distance and turn
/// (wheel-diameter and track-width errors of a few per mille to a per cent).
pub fn odometry_covariance(rel: &Pose2) -> Matrix3<f64> {
    let d = rel.translation.vector.norm();
    let turn = rel.rotation.angle().abs();
    let st = 0.02 + 0.02 * d;
    let sr = 0.005 + 0.02 * turn + 0.005 * d;
    Matrix3::from_diagonal(&Vector3::new(st * st, st * st, sr * sr))
}

/// How far a GNSS guess may be off: a few centimetres, and the heading's error.
pub fn gnss_covariance() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(0.03f64.powi(2), 0.03f64.powi(2), 0.01f64.powi(2)))
}

/// No guess at all: anywhere within metres, any heading.
pub fn unknown_covariance() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(4.0, 4.0, 10.0))
}
