//! How the trolley moves: the timeline of rests and moves, and a robot's wheel odometry.

use crate::model::world::StationPlan;
use crate::model::{Pose2, pose2, wrap_angle};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Between stations the trolley turns on the spot to face the next station, rolls straight
/// there, and turns to the station's heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionParams {
    /// Rolling speed, m/s.
    pub speed_mps: f64,
    /// Turning rate, deg/s.
    pub turn_rate_dps: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        MotionParams {
            speed_mps: 0.5,
            turn_rate_dps: 45.0,
        }
    }
}

/// The true trajectory: poses at key times, linear in between.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// (time s, x, y, θ) with θ unwrapped so interpolation takes the short way.
    keys: Vec<(f64, f64, f64, f64)>,
    /// Rest intervals (start s, end s), one per station.
    pub rests: Vec<(f64, f64)>,
}

impl Trajectory {
    /// Plans the timeline from `t0` (s).
    pub fn plan(stations: &[StationPlan], motion: &MotionParams, t0: f64) -> Self {
        let mut traj = Trajectory::default();
        let mut t = t0;
        let mut theta_prev = 0.0;
        for (i, s) in stations.iter().enumerate() {
            let x = s.pose.translation.x;
            let y = s.pose.translation.y;
            let heading = s.pose.rotation.angle();
            if i == 0 {
                theta_prev = heading;
                traj.keys.push((t, x, y, heading));
            } else {
                let &(_, px, py, _) = traj.keys.last().expect("a previous key");
                let dist = (x - px).hypot(y - py);
                let turn = |from: f64, to: f64| from + wrap_angle(to - from);
                if dist > 1e-9 {
                    let face = turn(theta_prev, (y - py).atan2(x - px));
                    t += (face - theta_prev).abs().to_degrees() / motion.turn_rate_dps;
                    traj.keys.push((t, px, py, face));
                    t += dist / motion.speed_mps;
                    traj.keys.push((t, x, y, face));
                    theta_prev = face;
                }
                let fin = turn(theta_prev, heading);
                t += (fin - theta_prev).abs().to_degrees() / motion.turn_rate_dps;
                traj.keys.push((t, x, y, fin));
                theta_prev = fin;
            }
            traj.rests.push((t, t + s.dwell_s));
            t += s.dwell_s;
            traj.keys.push((t, x, y, theta_prev));
        }
        traj
    }

    /// Start and end of the whole run, s.
    pub fn span(&self) -> (f64, f64) {
        (
            self.keys.first().map_or(0.0, |k| k.0),
            self.keys.last().map_or(0.0, |k| k.0),
        )
    }

    /// The true pose at time `t` (s).
    pub fn pose_at(&self, t: f64) -> Pose2 {
        let k = &self.keys;
        if k.is_empty() {
            return Pose2::identity();
        }
        let i = k.partition_point(|key| key.0 <= t);
        if i == 0 {
            return pose2(k[0].1, k[0].2, k[0].3);
        }
        if i == k.len() {
            let l = k[k.len() - 1];
            return pose2(l.1, l.2, l.3);
        }
        let (a, b) = (k[i - 1], k[i]);
        let f = if b.0 > a.0 {
            (t - a.0) / (b.0 - a.0)
        } else {
            1.0
        };
        pose2(
            a.1 + f * (b.1 - a.1),
            a.2 + f * (b.2 - a.2),
            a.3 + f * (b.3 - a.3),
        )
    }
}

/// A differential-drive robot's odometry errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryModel {
    /// Wheel base, m.
    pub track_width_m: f64,
    /// Scale error of the left and right wheel (wheel-diameter error), relative.
    pub left_scale_error: f64,
    pub right_scale_error: f64,
    /// Error of the track width the robot believes, relative.
    pub track_width_error: f64,
    /// Random wheel-travel noise, m per √m travelled.
    pub noise_per_sqrt_m: f64,
    /// Readings per second.
    pub rate_hz: f64,
}

impl Default for OdometryModel {
    fn default() -> Self {
        OdometryModel {
            track_width_m: 0.4,
            left_scale_error: -0.002,
            right_scale_error: 0.002,
            track_width_error: 0.01,
            noise_per_sqrt_m: 0.005,
            rate_hz: 10.0,
        }
    }
}

impl OdometryModel {
    /// Dead reckoning along `traj` from `t0` to `t1`: (time s, odometry pose).
    pub fn integrate(
        &self,
        traj: &Trajectory,
        (t0, t1): (f64, f64),
        rng: &mut impl Rng,
    ) -> Vec<(f64, Pose2)> {
        let dt = 1.0 / self.rate_hz;
        let steps = ((t1 - t0) / dt).floor() as usize;
        let mut out = Vec::with_capacity(steps + 1);
        let mut est = Pose2::identity();
        let mut prev = traj.pose_at(t0);
        out.push((t0, est));
        let b = self.track_width_m;
        let believed_b = b * (1.0 + self.track_width_error);
        for k in 1..=steps {
            let t = t0 + k as f64 * dt;
            let now = traj.pose_at(t);
            let rel = prev.inv_mul(&now);
            let ds = rel.translation.x;
            let dth = rel.rotation.angle();
            let (mut dr, mut dl) = (ds + dth * b / 2.0, ds - dth * b / 2.0);
            let noise = |d: f64, rng: &mut dyn rand::RngCore| {
                let w: f64 = StandardNormal.sample(rng);
                self.noise_per_sqrt_m * d.abs().sqrt() * w
            };
            dr = dr * (1.0 + self.right_scale_error) + noise(dr, rng);
            dl = dl * (1.0 + self.left_scale_error) + noise(dl, rng);
            let ds_est = 0.5 * (dr + dl);
            let dth_est = (dr - dl) / believed_b;
            // Midpoint integration of the arc.
            let step = pose2(
                ds_est * (0.5 * dth_est).cos(),
                ds_est * (0.5 * dth_est).sin(),
                dth_est,
            );
            est *= step;
            out.push((t, est));
            prev = now;
        }
        out
    }
}
