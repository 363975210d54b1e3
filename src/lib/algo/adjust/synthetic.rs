//! Pose graphs with known truth, for tests and benchmarks: a walk on a Manhattan grid
//! (unit steps, right-angle turns) in a bounded area, so it revisits places and closes
//! loops, with odometry-chained initial values as in the standard g2o datasets.

use super::{Observation, Problem, Xyt};
use crate::model::{pose2, xyt};
use nalgebra::Matrix3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::HashMap;

/// What to generate.
#[derive(Debug, Clone)]
pub struct Spec {
    pub poses: usize,
    /// Total edges: the n − 1 odometry edges plus loop closures (as many as the walk
    /// allows, up to this).
    pub edges: usize,
    /// σ of each translation component, m.
    pub sigma_xy: f64,
    /// σ of the rotation, rad.
    pub sigma_theta: f64,
    pub seed: u64,
    /// Confine the walk to a corridor |y| ≤ this (cells), so separators stay bounded as
    /// the graph grows; `None`: a square.
    pub corridor: Option<i64>,
}

/// A problem (initial values chained from the noisy odometry, first pose held) and the
/// true poses.
pub fn manhattan(spec: &Spec) -> (Problem, Vec<Xyt>) {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    // About four visits per place, so loops close often.
    let cells = (spec.poses / 4).max(9) as f64;
    let (side_x, side_y) = match spec.corridor {
        Some(w) => (
            ((cells / (2 * w + 1) as f64 - 1.0) / 2.0).ceil().max(1.0) as i64,
            w,
        ),
        None => {
            let s = ((cells.sqrt() - 1.0) / 2.0).ceil().max(1.0) as i64;
            (s, s)
        }
    };
    let mut truth: Vec<Xyt> = Vec::with_capacity(spec.poses);
    let (mut x, mut y, mut heading) = (0i64, 0i64, 0i64);
    let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    let information = Matrix3::from_diagonal(&nalgebra::Vector3::new(
        spec.sigma_xy.powi(-2),
        spec.sigma_xy.powi(-2),
        spec.sigma_theta.powi(-2),
    ));
    let nxy = Normal::new(0.0, spec.sigma_xy).expect("σ is finite");
    let nth = Normal::new(0.0, spec.sigma_theta).expect("σ is finite");
    let mut observations = Vec::with_capacity(spec.edges);
    let measure = |rng: &mut ChaCha8Rng, truth: &[Xyt], from: usize, to: usize| {
        let (a, b) = (truth[from], truth[to]);
        let rel = pose2(a[0], a[1], a[2]).inverse() * pose2(b[0], b[1], b[2]);
        let noise = pose2(nxy.sample(rng), nxy.sample(rng), nth.sample(rng));
        Observation::Relative {
            from,
            to,
            measured: xyt(&(rel * noise)),
            information,
        }
    };
    let loops_wanted = spec.edges.saturating_sub(spec.poses.saturating_sub(1));
    let mut loops = 0;
    for i in 0..spec.poses {
        if i > 0 {
            // Turn left, right or go on; turn back at the border of the area.
            match rng.random_range(0..4) {
                0 => heading += 1,
                1 => heading -= 1,
                _ => {}
            }
            let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][heading.rem_euclid(4) as usize];
            if (x + dx).abs() > side_x || (y + dy).abs() > side_y {
                heading += 2;
            }
            let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][heading.rem_euclid(4) as usize];
            x += dx;
            y += dy;
        }
        let theta = crate::model::wrap_angle(heading as f64 * std::f64::consts::FRAC_PI_2);
        truth.push([x as f64, y as f64, theta]);
        if i > 0 {
            observations.push(measure(&mut rng, &truth, i - 1, i));
        }
        let here = cells.entry((x, y)).or_default();
        // Close a loop to an earlier visit of this place, spreading closures over the walk.
        if loops < loops_wanted && !here.is_empty() {
            let remaining = (spec.poses - i).max(1);
            let per_pose = (loops_wanted - loops).div_ceil(remaining);
            for _ in 0..per_pose.min(here.len()) {
                let j = here[rng.random_range(0..here.len())];
                if j + 1 != i && loops < loops_wanted {
                    observations.push(measure(&mut rng, &truth, j, i));
                    loops += 1;
                }
            }
        }
        cells.entry((x, y)).or_default().push(i);
    }
    // Initial values: the noisy odometry chained from the (true) first pose.
    let mut poses = vec![truth[0]];
    for obs in observations.iter() {
        if let Observation::Relative {
            from, to, measured, ..
        } = obs
        {
            if *to == poses.len() && *from + 1 == *to {
                let p = poses[*from];
                let next = pose2(p[0], p[1], p[2]) * pose2(measured[0], measured[1], measured[2]);
                poses.push(xyt(&next));
            }
        }
    }
    let mut fixed = vec![false; spec.poses];
    fixed[0] = true;
    (
        Problem {
            poses,
            fixed,
            observations,
        },
        truth,
    )
}
