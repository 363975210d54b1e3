//! Registration without a prior: `global` on a pair of 3600-beam scans, ±5 m / 360°, one core.

use crate::harness::{best_of, report_time};
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use stopgo::algo::register::global::{GlobalParams, global_match};
use stopgo::algo::simulate::laser::LaserModel;
use stopgo::algo::simulate::world::{Obstacle, Wall, World};
use stopgo::model::{Pose2, pose2, wrap_angle, xyt};

/// A 9 m × 6 m room with a pillar, seen by the bosch-3600 from two stations 2.2 m and
/// 150° apart.
fn pair() -> (Vec<Point2<f64>>, Vec<Point2<f64>>, Pose2) {
    let v = [(0.0, 0.0), (9.0, 0.0), (9.0, 6.0), (0.0, 6.0)];
    let walls = (0..4)
        .map(|k| {
            let (a, b) = (v[k], v[(k + 1) % 4]);
            Wall {
                a: Point2::new(a.0, a.1),
                b: Point2::new(b.0, b.1),
            }
        })
        .collect();
    let obstacles = vec![Obstacle {
        center: Point2::new(6.0, 2.0),
        radius: 0.25,
    }];
    let world = World {
        walls,
        obstacles,
        ..World::default()
    };
    let laser = LaserModel::preset("bosch-3600").expect("preset");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (a, b) = (
        pose2(2.5, 2.0, 0.3),
        pose2(4.0, 3.6, 0.3 + 150f64.to_radians()),
    );
    let scan = |p: &Pose2, rng: &mut ChaCha8Rng| {
        let layout = laser.layout();
        let ranges = laser.sweep(&world.cast(p, &layout), rng);
        ranges
            .iter()
            .enumerate()
            .filter(|(_, r)| **r > laser.range_min && **r < laser.range_max)
            .map(|(i, r)| {
                let (s, c) = layout.bearing(i).sin_cos();
                Point2::new(r * c, r * s)
            })
            .collect::<Vec<_>>()
    };
    let (sa, sb) = (scan(&a, &mut rng), scan(&b, &mut rng));
    (sa, sb, a.inverse() * b)
}

pub fn global() {
    let (reference, points, truth) = pair();
    let p = GlobalParams::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread pool");
    let (t, m) = pool.install(|| {
        best_of(10, || {
            global_match(&reference, &points, &Pose2::identity(), &p)
        })
    });
    let m = m.expect("the room matches");
    let (e, f) = (xyt(&m.pose), xyt(&truth));
    assert!((e[0] - f[0]).hypot(e[1] - f[1]) < 0.1 && wrap_angle(e[2] - f[2]).abs() < 0.02);
    report_time(
        "register: global, 3600 beams, ±5 m / 360°, one core",
        t,
        Duration::from_millis(30),
    );
}
