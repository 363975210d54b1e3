//! `simulate`: exact ray casting, honest noise, and reproducibility.

use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stopgo::algo::simulate::laser::LaserModel;
use stopgo::algo::simulate::world::{BeamLayout, Obstacle, Wall, World};
use stopgo::model::pose2;

fn square(half: f64) -> World {
    let c = [
        Point2::new(-half, -half),
        Point2::new(half, -half),
        Point2::new(half, half),
        Point2::new(-half, half),
    ];
    World {
        walls: (0..4)
            .map(|i| Wall {
                a: c[i],
                b: c[(i + 1) % 4],
            })
            .collect(),
        ..World::default()
    }
}

/// Analytic distance from (x, y) along bearing φ to the walls of the square |x|,|y| ≤ h.
fn analytic(h: f64, x: f64, y: f64, phi: f64) -> f64 {
    let (s, c) = phi.sin_cos();
    let tx = if c > 0.0 {
        (h - x) / c
    } else if c < 0.0 {
        (-h - x) / c
    } else {
        f64::INFINITY
    };
    let ty = if s > 0.0 {
        (h - y) / s
    } else if s < 0.0 {
        (-h - y) / s
    } else {
        f64::INFINITY
    };
    tx.min(ty)
}

#[test]
fn ray_casting_in_a_square_room_is_exact() {
    let world = square(3.0);
    for (x, y, th, start, step, n) in [
        (
            0.3,
            -1.1,
            0.7,
            -std::f64::consts::PI,
            std::f64::consts::TAU / 3600.0,
            3600,
        ),
        (-2.0, 2.5, -2.9, -2.0862, 0.006136, 682),
        (1.0, 0.0, 3.1, 2.35, -0.004363, 1081), // a clockwise scanner
    ] {
        let layout = BeamLayout {
            start_angle: start,
            angle_step: step,
            beams: n,
        };
        let r = world.cast(&pose2(x, y, th), &layout);
        for (i, &ri) in r.iter().enumerate() {
            let expected = analytic(3.0, x, y, th + layout.bearing(i));
            assert!((ri - expected).abs() < 1e-9, "beam {i}: {ri} vs {expected}");
        }
    }
}

#[test]
fn a_pillar_shadows_the_wall_behind_it() {
    let mut world = square(3.0);
    world.obstacles.push(Obstacle {
        center: Point2::new(2.0, 0.0),
        radius: 0.25,
    });
    let layout = BeamLayout {
        start_angle: -0.3,
        angle_step: 0.001,
        beams: 601,
    };
    let r = world.cast(&pose2(0.0, 0.0, 0.0), &layout);
    // The beam straight ahead meets the pillar's front at 1.75 m, not the wall at 3 m.
    assert!((r[300] - 1.75).abs() < 1e-12);
    // Beams just outside the pillar's half-angle asin(0.25/2) reach the wall.
    let half = (0.25f64 / 2.0).asin();
    let i = 300 + (half / 0.001).ceil() as usize + 1;
    assert!((r[i] - analytic(3.0, 0.0, 0.0, layout.bearing(i))).abs() < 1e-9);
}

#[test]
fn range_noise_matches_the_preset_and_dropouts_their_rate() {
    let mut laser = LaserModel::preset("bosch-3600").unwrap();
    laser.mixed_pixel_prob = 0.0;
    let exact = vec![3.0; 100_000];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let r = laser.sweep(&exact, &mut rng);
    let returns: Vec<f64> = r.iter().copied().filter(|&x| x > 0.0).collect();
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let sd = (returns.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    assert!(
        (sd / laser.sigma - 1.0).abs() < 0.05,
        "σ {sd} vs {}",
        laser.sigma
    );
    assert!(
        (mean - 3.0).abs() < 4.0 * laser.sigma / n.sqrt(),
        "unbiased: {mean}"
    );
    // Dropouts: binomial(1e5, 0.002) → mean 200, sd 14; accept ±4 sd.
    let drops = r.len() - returns.len();
    let (m, s) = (200.0, (1e5f64 * 0.002 * 0.998).sqrt());
    assert!(((drops as f64) - m).abs() < 4.0 * s, "{drops} dropouts");
}

#[test]
fn ranges_beyond_reach_are_no_returns() {
    let laser = LaserModel::preset("urg-04lx").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let r = laser.sweep(&[6.0, f64::INFINITY, 0.01], &mut rng);
    assert_eq!(r, vec![0.0, 0.0, 0.0]);
}

#[test]
fn presets_have_the_documented_geometry() {
    let u = LaserModel::preset("urg-04lx").unwrap();
    assert_eq!(u.beams(), 682);
    assert!(
        (u.start_angle() + 2.0862).abs() < 1e-3,
        "{}",
        u.start_angle()
    );
    let t = LaserModel::preset("utm-30lx").unwrap();
    assert_eq!(t.beams(), 1081);
    assert!((t.angle_step().to_degrees() - 0.25).abs() < 1e-12);
    assert!((t.start_angle().to_degrees() + 135.0).abs() < 1e-9);
    let b = LaserModel::preset("bosch-3600").unwrap();
    assert_eq!(b.beams(), 3600);
    assert!((b.start_angle() + std::f64::consts::PI).abs() < 1e-12);
}
