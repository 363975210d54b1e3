//! The registration methods that need no good prior: correlative branch-and-bound search
//! (`global`) and seed 000's feature matching, on simulated scans with known transforms.

use crate::util::repo;
use nalgebra::Point2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use stopgo::algo::features;
use stopgo::algo::register::features_match::{FeatureParams, feature_match, rigid_fit};
use stopgo::algo::register::global::{GlobalMatch, GlobalParams, Window, global_match};
use stopgo::algo::simulate::laser::LaserModel;
use stopgo::model::world::{Obstacle, Wall, World};
use stopgo::model::{LineSegment, Pose2, Scan, pose2, wrap_angle, xyt};

/// A world of closed polygons (each a list of vertices) and round obstacles.
fn world(polygons: &[&[(f64, f64)]], obstacles: &[(f64, f64, f64)]) -> World {
    let mut w = World::default();
    for poly in polygons {
        for k in 0..poly.len() {
            let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
            w.walls.push(Wall {
                a: Point2::new(a.0, a.1),
                b: Point2::new(b.0, b.1),
            });
        }
    }
    w.obstacles = obstacles
        .iter()
        .map(|&(x, y, radius)| Obstacle {
            center: Point2::new(x, y),
            radius,
        })
        .collect();
    w
}

fn yard() -> World {
    let text = std::fs::read_to_string(repo("sample-data/yard/world.geojson")).unwrap();
    stopgo::io::world::parse_world("yard", &text, None).unwrap()
}

/// An L-shaped hall, arms of unequal width, with a pillar.
fn l_room() -> World {
    let outline: &[(f64, f64)] = &[
        (0.0, 0.0),
        (12.0, 0.0),
        (12.0, 5.0),
        (3.5, 5.0),
        (3.5, 9.0),
        (0.0, 9.0),
    ];
    world(&[outline], &[(6.0, 2.2, 0.2)])
}

/// The scan from `pose`: a noisy sweep of `laser`, as points in the sensor frame.
fn scan(w: &World, pose: &Pose2, laser: &LaserModel, rng: &mut ChaCha8Rng) -> Scan {
    let ranges = laser.sweep(&w.cast(pose, &laser.layout()), rng);
    laser.scan(&ranges, 0)
}

fn points(s: &Scan) -> Vec<Point2<f64>> {
    s.points().map(|(_, p)| p).collect()
}

/// The line segments `register` extracts from a scan of range noise `sigma` (its first
/// d_line).
fn lines(s: &Scan, sigma: f64) -> Vec<LineSegment> {
    let params = features::Params {
        d_line: stopgo::algo::register::Params::default().d_line,
        ..Default::default()
    };
    features::extract(s, sigma, &params).lines
}

/// Inside exactly one closed outline (the hall, not a parked van) and clear of every wall
/// and obstacle by `clear` m.
fn free(w: &World, p: &Point2<f64>, clear: f64) -> bool {
    let near_wall = w.walls.iter().any(|s| {
        let e = s.b - s.a;
        let t = ((p - s.a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
        (s.a + e * t - p).norm() < clear
    });
    let near_obstacle = w
        .obstacles
        .iter()
        .any(|o| (o.center - p).norm() < o.radius + clear);
    // Crossings of a ray towards +x (slightly tilted, so it misses vertices).
    let crossings = w
        .walls
        .iter()
        .filter(|s| {
            let (a, b) = (s.a - p, s.b - p);
            let (ya, yb) = (a.y - 1e-7 * a.x, b.y - 1e-7 * b.x);
            (ya > 0.0) != (yb > 0.0) && a.x + (b.x - a.x) * ya / (ya - yb) > 0.0
        })
        .count();
    !near_wall && !near_obstacle && crossings % 2 == 1
}

/// A random pair of stations in free space that see each other: the second up to
/// `reach` m from the first, turned by up to 180°.
fn station_pair(w: &World, rng: &mut ChaCha8Rng, reach: f64) -> (Pose2, Pose2) {
    let (mut lo, mut hi) = (
        Point2::new(f64::MAX, f64::MAX),
        Point2::new(f64::MIN, f64::MIN),
    );
    for s in &w.walls {
        lo = lo.inf(&s.a.inf(&s.b));
        hi = hi.sup(&s.a.sup(&s.b));
    }
    loop {
        let a = Point2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
        let (d, dir) = (rng.random_range(0.0..reach), rng.random_range(-PI..PI));
        let b = a + nalgebra::Vector2::new(d * dir.cos(), d * dir.sin());
        if free(w, &a, 0.5) && free(w, &b, 0.5) && w.first_hit(&a, &b) > d {
            let ha = rng.random_range(-PI..PI);
            let hb = ha + rng.random_range(-PI..=PI);
            return (pose2(a.x, a.y, ha), pose2(b.x, b.y, hb));
        }
    }
}

/// Runs `cases` seeded pairs through `global_match`; returns the share found within two
/// cells and 1° and not flagged ambiguous, and how many wrong poses were not flagged.
fn global_success(w: &World, laser: &str, cases: u64, name: &str) -> (f64, usize) {
    let laser = LaserModel::preset(laser).unwrap();
    let p = GlobalParams::default();
    let (mut ok, mut confident_wrong) = (0, 0);
    for seed in 0..cases {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (a, b) = station_pair(w, &mut rng, 4.0);
        let truth = a.inverse() * b;
        let (sa, sb) = (scan(w, &a, &laser, &mut rng), scan(w, &b, &laser, &mut rng));
        let m = global_match(
            &points(&sa),
            &lines(&sa, laser.sigma),
            &points(&sb),
            &Window::around(&Pose2::identity(), &p),
            &p,
        );
        let [tx, ty, tt] = xyt(&truth);
        let right = m.as_ref().is_some_and(|m| {
            let [x, y, t] = xyt(&m.pose);
            (x - tx).hypot(y - ty) <= 2.0 * p.resolution_m
                && wrap_angle(t - tt).abs() <= 1f64.to_radians()
        });
        let flagged = m.as_ref().is_none_or(|m| m.ambiguous);
        let good = right && !flagged;
        confident_wrong += usize::from(!right && !flagged);
        if !good {
            eprintln!(
                "  {name} case {seed}: truth ({tx:.2}, {ty:.2}, {:.1}°), got {:?}",
                tt.to_degrees(),
                m.map(|m| (
                    xyt(&m.pose),
                    m.score,
                    m.runner_up,
                    m.runner_up_pose.map(|q| xyt(&q)),
                    m.ambiguous,
                    m.points
                ))
            );
        }
        ok += usize::from(good);
    }
    let rate = ok as f64 / cases as f64;
    eprintln!(
        "global, {name}: {ok} of {cases} pairs within 2 cells and 1° ({:.0} %)",
        100.0 * rate
    );
    (rate, confident_wrong)
}

#[test]
fn global_recovers_rotations_up_to_half_a_turn_in_the_yard() {
    let (rate, wrong) = global_success(&yard(), "utm-30lx", 40, "yard, utm-30lx");
    assert!(
        rate >= 0.95 && wrong == 0,
        "{rate}, {wrong} wrong poses not flagged"
    );
}

#[test]
fn global_recovers_rotations_up_to_half_a_turn_in_an_l_shaped_room() {
    let (rate, wrong) = global_success(&l_room(), "bosch-3600", 40, "L room, bosch-3600");
    assert!(
        rate >= 0.95 && wrong == 0,
        "{rate}, {wrong} wrong poses not flagged"
    );
}

/// A 6 m square room with `obstacles`, scanned twice from its centre a quarter turn
/// apart (seed 7), the scans matched by `global_match` with default parameters.
fn square_room_quarter_turn(obstacles: &[(f64, f64, f64)]) -> Option<GlobalMatch> {
    let square: &[(f64, f64)] = &[(0.0, 0.0), (6.0, 0.0), (6.0, 6.0), (0.0, 6.0)];
    let w = world(&[square], obstacles);
    let laser = LaserModel::preset("bosch-3600").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let a = pose2(3.0, 3.0, 0.0);
    let b = pose2(3.0, 3.0, PI / 2.0);
    let (sa, sb) = (
        scan(&w, &a, &laser, &mut rng),
        scan(&w, &b, &laser, &mut rng),
    );
    global_match(
        &points(&sa),
        &lines(&sa, laser.sigma),
        &points(&sb),
        &Window::around(&Pose2::identity(), &GlobalParams::default()),
        &GlobalParams::default(),
    )
}

#[test]
fn global_flags_a_square_room_seen_from_its_centre_as_ambiguous() {
    let m = square_room_quarter_turn(&[]).expect("the room fits at four rotations");
    eprintln!(
        "square room: score {:.3}, runner-up {:.3} at {:?}",
        m.score,
        m.runner_up,
        m.runner_up_pose.map(|p| xyt(&p))
    );
    assert!(
        m.ambiguous,
        "a four-fold symmetric room cannot tell 90° from 0°"
    );
    let alt = xyt(&m.runner_up_pose.unwrap())[2] - xyt(&m.pose)[2];
    let quarter = wrap_angle(alt) / (PI / 2.0);
    assert!(
        (quarter - quarter.round()).abs() < 0.05,
        "runner-up a quarter turn away: {quarter}"
    );
}

#[test]
fn global_is_not_ambiguous_once_a_pillar_breaks_the_symmetry() {
    // The same square, one pillar off the diagonals: the property above is not a constant.
    let m = square_room_quarter_turn(&[(4.5, 1.0, 0.3)]).unwrap();
    eprintln!(
        "square room with pillar: score {:.3}, runner-up {:.3}",
        m.score, m.runner_up
    );
    assert!(!m.ambiguous);
    assert!(wrap_angle(xyt(&m.pose)[2] - PI / 2.0).abs() < 1f64.to_radians());
}

/// A room with a block standing out of one wall: six corners and an occlusion.
fn block_room() -> World {
    let outline: &[(f64, f64)] = &[
        (0.0, 0.0),
        (8.0, 0.0),
        (8.0, 5.0),
        (5.0, 5.0),
        (5.0, 3.5),
        (3.0, 3.5),
        (3.0, 5.0),
        (0.0, 5.0),
    ];
    world(&[outline], &[])
}

#[test]
fn features_recover_a_small_motion_to_a_centimetre() {
    let w = block_room();
    let laser = LaserModel::preset("bosch-3600").unwrap();
    let fp = features::Params::default();
    let truth = pose2(0.4, 0.3, 10f64.to_radians());
    let mut worst: (f64, f64) = (0.0, 0.0);
    for seed in 0..10 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let a = pose2(2.0, 1.8, rng.random_range(-PI..PI));
        let b = a * truth;
        let fa = features::extract(&scan(&w, &a, &laser, &mut rng), 0.002, &fp);
        let fb = features::extract(&scan(&w, &b, &laser, &mut rng), 0.002, &fp);
        let m = feature_match(&fa, &fb, &Pose2::identity(), &FeatureParams::default())
            .expect("corners pair up");
        let e = truth.inverse() * m.pose;
        let [x, y, t] = xyt(&e);
        worst = (worst.0.max(x.hypot(y)), worst.1.max(t.abs().to_degrees()));
        assert!(m.pairs.len() >= 3, "{} pairs", m.pairs.len());
    }
    eprintln!(
        "features, block room: worst error {:.2} mm, {:.3}°",
        worst.0 * 1e3,
        worst.1
    );
    assert!(worst.0 < 0.01 && worst.1 < 0.2);
}

#[test]
fn features_pair_nothing_when_the_prior_is_far_off() {
    // Seed 000's thresholds are what keep a bad prior from pairing the wrong corners.
    let w = block_room();
    let laser = LaserModel::preset("bosch-3600").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let fp = features::Params::default();
    let a = pose2(2.0, 1.8, 0.0);
    let fa = features::extract(&scan(&w, &a, &laser, &mut rng), 0.002, &fp);
    let fb = features::extract(
        &scan(&w, &(a * pose2(0.2, 0.1, 2.0)), &laser, &mut rng),
        0.002,
        &fp,
    );
    assert!(feature_match(&fa, &fb, &Pose2::identity(), &FeatureParams::default()).is_none());
}

#[test]
fn closed_form_rigid_fit_is_exact_and_inverts() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..50 {
        let t = pose2(
            rng.random_range(-20.0..20.0),
            rng.random_range(-20.0..20.0),
            rng.random_range(-PI..PI),
        );
        let n = rng.random_range(3..10);
        let new: Vec<Point2<f64>> = (0..n)
            .map(|_| Point2::new(rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0)))
            .collect();
        let reference: Vec<Point2<f64>> = new.iter().map(|q| t * q).collect();
        let w: Vec<f64> = (0..n).map(|_| rng.random_range(0.1..10.0)).collect();
        let fit = rigid_fit(&reference, &new, &w).unwrap();
        let e = xyt(&(t.inverse() * fit));
        assert!(e.iter().all(|v| v.abs() < 1e-9), "{e:?}");
        let back = rigid_fit(&new, &reference, &w).unwrap();
        let round = xyt(&(fit * back));
        assert!(round.iter().all(|v| v.abs() < 1e-9), "{round:?}");
    }
    // Coincident points leave the rotation free.
    let p = [Point2::new(1.0, 2.0); 3];
    assert!(rigid_fit(&p, &p, &[1.0; 3]).is_none());
}

/// A corridor 2.4 m wide and 9 m long, closed at the far end, scanned by a SICK-like
/// 180-beam scanner (1° steps, as in the Intel log) from two stations 1 m apart along it.
fn corridor_step(
    lines_of: impl Fn(&Scan) -> Vec<LineSegment>,
    p: &GlobalParams,
) -> Option<GlobalMatch> {
    let outline: &[(f64, f64)] = &[(0.0, -1.2), (9.0, -1.2), (9.0, 1.2), (0.0, 1.2)];
    let w = world(&[outline], &[]);
    let laser = LaserModel {
        name: "custom".into(),
        steps_per_turn: 360,
        first_step: 0,
        last_step: 179,
        front_step: 90,
        range_min: 0.1,
        range_max: 30.0,
        sigma: 0.01,
        dropout_prob: 0.0,
        mixed_pixel_prob: 0.0,
        sweep_period_s: 0.0133,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (a, b) = (pose2(1.0, 0.1, 0.0), pose2(2.0, 0.1, 0.0));
    let (sa, sb) = (
        scan(&w, &a, &laser, &mut rng),
        scan(&w, &b, &laser, &mut rng),
    );
    global_match(
        &points(&sa),
        &lines_of(&sa),
        &points(&sb),
        &Window::around(&Pose2::identity(), p),
        p,
    )
}

#[test]
fn global_finds_a_step_along_a_sparsely_sampled_corridor() {
    // The far wall fixes the step; the side walls, sampled every 0.1–1 m by 1° beams, fit
    // as blobs only where the beams repeat, at no motion: the segments remove that pull.
    let p = GlobalParams::default();
    let m = corridor_step(|s| lines(s, 0.01), &p).expect("the corridor matches");
    let [x, y, t] = xyt(&m.pose);
    eprintln!(
        "corridor: ({x:.2}, {y:.2}, {:.2}°) score {:.3} runner-up {:.3} ambiguous {}",
        t.to_degrees(),
        m.score,
        m.runner_up,
        m.ambiguous
    );
    assert!((x - 1.0).hypot(y) <= 0.1 && t.abs() < 1f64.to_radians());
    assert!(!m.ambiguous);
    // Points alone on a 5 cm grid land at no motion: the fixture tests the pull. On the
    // default 10 cm grid the far wall's few points weigh enough to find the step.
    let fine = GlobalParams {
        resolution_m: 0.05,
        ..p.clone()
    };
    let blobs = corridor_step(|_| Vec::new(), &fine).expect("the corridor matches");
    eprintln!(
        "corridor, points only, 5 cm: {:?} score {:.3}",
        xyt(&blobs.pose),
        blobs.score
    );
    assert!(xyt(&blobs.pose)[0].abs() < 0.5);
    let coarse = corridor_step(|_| Vec::new(), &p).expect("the corridor matches");
    eprintln!("corridor, points only, 10 cm: {:?}", xyt(&coarse.pose));
    assert!((xyt(&coarse.pose)[0] - 1.0).abs() <= 0.1);
}

/// The defaults pass the search's own check; sizes that would overflow its integer grid
/// and scores, or make it endless, do not.
#[test]
fn global_params_refuse_what_the_search_cannot_honour() {
    let ok = GlobalParams::default();
    assert_eq!(ok.check(), Ok(()));
    let bad = [
        GlobalParams {
            max_points: 70_000,
            ..ok.clone()
        },
        GlobalParams {
            depth: 31,
            ..ok.clone()
        },
        GlobalParams {
            blur_m: Some(0.0),
            ..ok.clone()
        },
        GlobalParams {
            resolution_m: f64::NAN,
            ..ok.clone()
        },
        GlobalParams {
            window_m: 51.0,
            ..ok.clone()
        },
    ];
    for p in bad {
        assert!(p.check().is_err(), "{p:?}");
    }
}
