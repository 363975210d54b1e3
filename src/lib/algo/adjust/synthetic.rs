//! Pose graphs with known truth, for tests and benchmarks: a walk on a Manhattan grid
//! (unit steps, right-angle turns) in a bounded area, so it revisits places and closes
//! loops, with odometry-chained initial values as in the standard g2o datasets; and
//! surveys of straight walls seen as line segments, for the adjustment with the walls as
//! unknowns ([`super::lines`]).

use super::{Observation, Problem, Xyt};
use crate::model::{Features, LineSegment, PoseRecord, Xy, pose2, xyt};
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
/// true poses. Long because it is one walk: the moves, the odometry and the loop
/// closures draw from one random stream, whose order is what a seed stands for.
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

/// σ of a synthetic segment's direction (rad) and distance (m); the two correlate by
/// [`SEGMENT_CORRELATION`].
pub const SEGMENT_SIGMA: (f64, f64) = (2e-3, 1e-3);
pub const SEGMENT_CORRELATION: f64 = 0.3;

/// The wall `from`–`to` as the segment a station at `pose` fits to it: the true line in the
/// station's frame (r ≥ 0) with (α, r) noise drawn from the covariance it carries
/// ([`SEGMENT_SIGMA`]), its extent the wall's, 200 points.
pub fn segment_seen(
    pose: &Xyt,
    (from, to): ([f64; 2], [f64; 2]),
    rng: &mut impl Rng,
) -> LineSegment {
    let (s, c) = pose[2].sin_cos();
    let local = |p: [f64; 2]| {
        let (dx, dy) = (p[0] - pose[0], p[1] - pose[1]);
        Xy {
            x: c * dx + s * dy,
            y: -s * dx + c * dy,
        }
    };
    let (a, b) = (local(from), local(to));
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len = dx.hypot(dy);
    let mut n = (dy / len, -dx / len);
    let mut r = a.x * n.0 + a.y * n.1;
    if r < 0.0 {
        (n, r) = ((-n.0, -n.1), -r);
    }
    let unit = Normal::new(0.0, 1.0).expect("σ 1 is valid");
    let (z1, z2): (f64, f64) = (unit.sample(rng), unit.sample(rng));
    let ((sa, sr), rho) = (SEGMENT_SIGMA, SEGMENT_CORRELATION);
    LineSegment {
        alpha: n.1.atan2(n.0) + sa * z1,
        r: r + sr * (rho * z1 + (1.0 - rho * rho).sqrt() * z2),
        covariance: [sa * sa, rho * sa * sr, rho * sa * sr, sr * sr],
        misfit: None,
        start: a,
        end: b,
        points: 200,
        first_beam: 0,
        last_beam: 199,
    }
}

/// Pose records of `truth` as an earlier adjustment would give them: `offset` off in x,
/// y and θ (station 0, the datum, exact) with `variance` on each.
pub fn survey_poses(truth: &[Xyt], offset: f64, variance: f64) -> Vec<PoseRecord> {
    truth
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let e = if k == 0 { 0.0 } else { offset };
            PoseRecord {
                stamp_ns: k as u64,
                station: k as u32,
                name: format!("S{k}"),
                frame_id: "local".into(),
                x: p[0] + e,
                y: p[1] - e,
                theta: p[2] + e,
                covariance: [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance],
                block: 0,
                constraints: 2,
                controlled: true,
            }
        })
        .collect()
}

/// A row of `rooms` rooms, 5 × 4 m each along x, with two stations in each (turned at
/// random) that see their room's four walls; the south and north walls run the whole
/// row, so two faces are seen from every station, as a corridor's are. Returns the
/// initial poses (1 mm off, σ 1 mm), the features and the true poses.
pub fn row_of_rooms(rooms: usize, seed: u64) -> (Vec<PoseRecord>, Vec<Features>, Vec<Xyt>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut truth = Vec::with_capacity(2 * rooms);
    let mut features = Vec::with_capacity(2 * rooms);
    for room in 0..rooms {
        let x0 = 5.0 * room as f64;
        let walls = [
            ([x0, 0.0], [x0 + 5.0, 0.0]),
            ([x0 + 5.0, 0.0], [x0 + 5.0, 4.0]),
            ([x0 + 5.0, 4.0], [x0, 4.0]),
            ([x0, 4.0], [x0, 0.0]),
        ];
        for (dx, y) in [(1.5, 1.5), (3.5, 2.5)] {
            let pose = [x0 + dx, y, rng.random_range(-3.1..3.1)];
            let k = truth.len();
            features.push(Features {
                stamp_ns: k as u64,
                station: k as u32,
                jump_edges: Vec::new(),
                lines: walls
                    .iter()
                    .map(|&w| segment_seen(&pose, w, &mut rng))
                    .collect(),
                corners: Vec::new(),
                poles: Vec::new(),
            });
            truth.push(pose);
        }
    }
    (survey_poses(&truth, 1e-3, 1e-6), features, truth)
}
