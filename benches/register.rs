//! Registration: `global` on a pair of 3600-beam scans (±5 m / 360°, one core), point-to-line
//! matching with a prior, and whole generated surveys of 110 and 1100 stations.

use crate::harness::{best_of, report_time};
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use stopgo::algo::features;
use stopgo::algo::register::{
    self,
    global::{GlobalParams, Window, global_match},
};
use stopgo::algo::simulate::laser::LaserModel;
use stopgo::model::world::{Obstacle, Wall, World};
use stopgo::model::{Pose2, Scan, pose2, wrap_angle, xyt};

/// A 9 m × 6 m room with a pillar, seen by the bosch-3600 from two stations 2.2 m and
/// 150° apart.
fn pair() -> (Scan, Scan, Pose2) {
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
    let layout = laser.layout();
    let scan = |p: &Pose2, rng: &mut ChaCha8Rng| Scan {
        stamp_ns: 0,
        frame_id: "laser".into(),
        start_angle: layout.start_angle,
        angle_step: layout.angle_step,
        ranges: laser
            .sweep(&world.cast(p, &layout), rng)
            .iter()
            .map(|&r| r as f32)
            .collect(),
        intensities: Vec::new(),
        range_min: laser.range_min as f32,
        range_max: laser.range_max as f32,
        range_sigma: Vec::new(),
    };
    (scan(&a, &mut rng), scan(&b, &mut rng), a.inverse() * b)
}

pub fn global() {
    let (sa, sb, truth) = pair();
    let points = |s: &Scan| s.points().map(|(_, q)| q).collect::<Vec<_>>();
    // The reference's segments as `register` extracts them (bosch-3600: σ 2 mm).
    let params = features::Params {
        d_line: register::Params::default().d_line,
        ..Default::default()
    };
    let lines = features::extract(&sa, 0.002, &params).lines;
    let (reference, points) = (points(&sa), points(&sb));
    let p = GlobalParams::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread pool");
    let (t, m) = pool.install(|| {
        best_of(10, || {
            global_match(
                &reference,
                &lines,
                &points,
                &Window::around(&Pose2::identity(), &p),
                &p,
            )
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

/// Stations of a CARMEN log, one per scan, with the log's FLASER odometry as the prior.
fn carmen_stations(path: &str) -> (Vec<stopgo::model::Station>, Vec<Option<Pose2>>) {
    let text =
        stopgo::io::text::TextFile::from_bytes(path.into(), std::fs::read(path).expect("log"))
            .expect("text");
    let log = stopgo::io::carmen::read(path, text.lines(), &Default::default()).expect("CARMEN");
    let stations = log
        .scans
        .iter()
        .enumerate()
        .map(|(k, s)| stopgo::model::Station {
            id: k as u32,
            name: format!("S{k}"),
            start_ns: s.scan.stamp_ns,
            end_ns: s.scan.stamp_ns,
            scans_fused: 1,
            scan: Some(s.scan.clone()),
        })
        .collect();
    let poses = log
        .scans
        .iter()
        .map(|s| Some(pose2(s.robot_pose[0], s.robot_pose[1], s.robot_pose[2])))
        .collect();
    (stations, poses)
}

/// Time to prepare `scans` as registration does (clusters, features at the first d_line,
/// segments at the first `levels` d_line in all), best of `runs`, per scan.
fn preparation(scans: &[&stopgo::model::Scan], sigma: f64, levels: u32, runs: usize) -> Duration {
    use stopgo::algo::{features, register::Params};
    let p = Params::default();
    let fp = features::Params {
        d_line: p.d_line,
        ..p.features
    };
    let (t, _) = best_of(runs, || {
        for scan in scans {
            let c = features::Clustered::new(scan, sigma, &fp);
            std::hint::black_box(c.features());
            for k in 1..levels {
                std::hint::black_box(c.lines(p.d_line / f64::from(1u32 << k)));
            }
        }
    });
    t / scans.len() as u32
}

/// `plicp` with a prior: a pair of 3600-beam stations of `interior/`, and the Intel log's
/// 909 consecutive pairs. Each figure includes preparing the stations (line extraction);
/// what that takes alone is printed beside it.
pub fn plicp() {
    use stopgo::algo::register::{self, Pairs, Params, PriorSource, Priors, prior};
    let root = env!("CARGO_MANIFEST_DIR");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    // Consecutive pairs only: what the figures are stated for.
    let consecutive = Params {
        pairs: Pairs::Consecutive,
        ..Params::default()
    };
    // Two consecutive interior stations from the simulator, odometry-like prior.
    let world = stopgo::io::world::read_world(
        std::path::Path::new(&format!("{root}/sample-data/interior/world.geojson")),
        None,
    )
    .expect("world");
    let laser = LaserModel::preset("bosch-3600").expect("preset");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let poses = [pose2(3.2, 5.0, 0.0), pose2(4.8, 5.05, 0.05)];
    let stations: Vec<stopgo::model::Station> = poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let exact = world.cast(p, &laser.layout());
            let ranges = laser.sweep(&exact, &mut rng);
            stopgo::model::Station {
                id: k as u32,
                name: format!("S{k}"),
                start_ns: k as u64,
                end_ns: k as u64,
                scans_fused: 1,
                scan: Some(laser.scan(&ranges, k as u64)),
            }
        })
        .collect();
    let scans = |stations: &[stopgo::model::Station]| -> Vec<stopgo::model::Scan> {
        stations.iter().filter_map(|s| s.scan.clone()).collect()
    };
    let guess = poses[0].inverse() * poses[1] * pose2(0.02, -0.01, 0.005);
    let p = Params {
        range_sigma: Some(0.002),
        ..consecutive.clone()
    };
    let odometry = |poses: Vec<Option<Pose2>>| Priors {
        poses,
        source: PriorSource::Odometry,
        noise: Some(prior::NoiseModel::default()),
    };
    let pair_prior = odometry(vec![Some(Pose2::identity()), Some(guess)]);
    let (t, out) = pool.install(|| best_of(100, || register::register(&stations, &pair_prior, &p)));
    assert_eq!(out.constraints.len(), 1, "the pair registers");
    // The pair reaches d_area 12.5 mm (4 σ of 2 mm stops the next): three d_line levels.
    let pair_scans = scans(&stations);
    let refs: Vec<&stopgo::model::Scan> = pair_scans.iter().collect();
    let prep = pool.install(|| preparation(&refs, 0.002, 3, 100));
    println!(
        "register: plicp 3600-beam pair: preparing a station {:.3} ms (3 d_line levels), matching alone {:.3} ms",
        prep.as_secs_f64() * 1e3,
        t.saturating_sub(prep * 2).as_secs_f64() * 1e3
    );
    report_time(
        "register: plicp, 2 × 3600 beams with a prior, both stations prepared (1 core)",
        t,
        Duration::from_millis(1),
    );
    let (stations, guesses) = carmen_stations(&format!(
        "{root}/sample-data/real/carmen/intel-corrected.log.gz"
    ));
    let intel_prior = odometry(guesses.clone());
    let intel = |pairs: Pairs| {
        let p = Params {
            range_sigma: Some(0.01),
            pairs,
            ..consecutive.clone()
        };
        pool.install(|| best_of(5, || register::register(&stations, &intel_prior, &p)))
    };
    let (t, out) = intel(Pairs::Consecutive);
    let pairs = stations.len() as u32 - 1;
    // Accuracy against the log's corrected poses, so that speed is not bought with it.
    let close = out
        .constraints
        .iter()
        .filter(|c| {
            let truth = prior::relative(&guesses, c.from as usize, c.to as usize).expect("pose");
            let [x, y, t] = xyt(&truth);
            (c.x - x).hypot(c.y - y) < 0.05 && wrap_angle(c.theta - t).abs() < 1f64.to_radians()
        })
        .count();
    println!(
        "register: Intel with prior, {close} of {pairs} consecutive pairs within 5 cm and 1° of the corrected log"
    );
    // Intel's 1 cm σ stops every pair at the first level: one d_line level.
    let intel_scans = scans(&stations);
    let refs: Vec<&stopgo::model::Scan> = intel_scans.iter().collect();
    let prep = pool.install(|| preparation(&refs, 0.01, 1, 10));
    let per_pair = t / pairs;
    println!(
        "register: Intel: preparing a station {:.4} ms, matching alone {:.4} ms a consecutive pair",
        prep.as_secs_f64() * 1e3,
        per_pair.saturating_sub(prep).as_secs_f64() * 1e3
    );
    // Reference: the C implementation of PLICP (csm) took about 0.5 ms a pair here; the
    // issue asks for 5× faster.
    report_time(
        &format!(
            "register: Intel, {pairs} consecutive pairs with prior, stations prepared, per pair ({} kept, 1 core)",
            out.constraints.len()
        ),
        per_pair,
        Duration::from_micros(100),
    );
    // The default also matches every skip-one pair (i → i + 2).
    let (t, out) = intel(Pairs::SkipOne);
    let matches = 2 * pairs - 1;
    println!(
        "register: Intel with the skip-one pairs, {matches} matches: {:.4} ms a match, {:.4} ms a consecutive pair ({} kept)",
        (t / matches).as_secs_f64() * 1e3,
        (t / pairs).as_secs_f64() * 1e3,
        out.constraints.len()
    );
}

/// The generated surveys' scanner range, m.
const SURVEY_RANGE_M: f64 = 30.0;

/// A generated floor plan of `rooms` rooms on `area_m2` (about one station per 15 m²),
/// seen from each station by 1440 beams over 360°, σ 2.5 mm, one sweep a station; with
/// each station's true pose.
fn generated_survey(rooms: usize, area_m2: f64) -> (Vec<stopgo::model::Station>, Vec<Pose2>) {
    use stopgo::algo::simulate::scene::{SceneParams, generate};
    let scene = generate(
        3,
        &SceneParams {
            rooms,
            area_m2,
            ..SceneParams::default()
        },
    )
    .expect("scene");
    let laser = LaserModel::preset("utm-30lx")
        .expect("preset")
        .with_layout(1440, 360.0)
        .expect("layout");
    let laser = LaserModel {
        sigma: 0.0025,
        range_max: SURVEY_RANGE_M,
        ..laser
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let stations = scene
        .stations
        .iter()
        .enumerate()
        .map(|(k, plan)| {
            let exact = scene.world.cast(&plan.pose, &laser.layout());
            let ranges = laser.sweep(&exact, &mut rng);
            stopgo::model::Station {
                id: k as u32,
                name: plan.name.clone(),
                start_ns: k as u64,
                end_ns: k as u64,
                scans_fused: 1,
                scan: Some(laser.scan(&ranges, k as u64)),
            }
        })
        .collect();
    (stations, scene.stations.iter().map(|s| s.pose).collect())
}

/// An odometry along the true poses: each move with errors of 2 cm + 2 % of its length
/// and 0.3° + 2 % of its turn (σ), accumulated, as a robot's wheels would give.
fn drifting_odometry(truth: &[Pose2]) -> Vec<Option<Pose2>> {
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let mut at = truth[0];
    let mut out = vec![Some(at)];
    for w in truth.windows(2) {
        let step = w[0].inverse() * w[1];
        let (d, turn) = (step.translation.vector.norm(), step.rotation.angle().abs());
        let st = 0.02 + 0.02 * d;
        let sr = 0.3f64.to_radians() + 0.02 * turn;
        let noisy = step * pose2(st * normal(), st * normal(), sr * normal());
        at *= noisy;
        out.push(Some(at));
    }
    out
}

/// Registers a generated survey as `register` does by default, both cores, and reports its
/// time against `budget`.
fn survey_run(
    what: &str,
    stations: &[stopgo::model::Station],
    truth: &[Pose2],
    priors: &register::Priors,
    budget: Duration,
) {
    let p = register::Params {
        range_sigma: Some(0.0025),
        ..register::Params::default()
    };
    let (t, out) = best_of(1, || register::register(stations, priors, &p));
    let placed = out.stations.iter().filter(|s| s.block == 0).count();
    // A constraint is confidently wrong when it misses the true relative pose by more
    // than 5 cm or 1° (right matches are within millimetres) and by more than its own
    // covariance allows (χ²₃ at 99.9 %): an odometry link or a corridor's free axis may be
    // that far off, honestly.
    let wrong = out
        .constraints
        .iter()
        .filter(|c| {
            let t = truth[c.from as usize].inverse() * truth[c.to as usize];
            let e = t.inverse() * pose2(c.x, c.y, c.theta);
            let far =
                e.translation.vector.norm() > 0.05 || e.rotation.angle().abs() > 1f64.to_radians();
            let [x, y, theta] = xyt(&e);
            let v = nalgebra::Vector3::new(x, y, theta);
            far && (v.transpose() * nalgebra::Matrix3::from_row_slice(&c.information) * v)[0]
                > 16.27
        })
        .count();
    println!(
        "register: survey of {} stations {what}: {} pairs tried, {} constraints ({wrong} confidently wrong), {} blocks, {placed} stations in the largest",
        stations.len(),
        out.pairs_tried,
        out.constraints.len(),
        out.blocks
    );
    report_time(
        &format!(
            "register: {} stations, {what}, end to end (2 cores)",
            stations.len()
        ),
        t,
        budget,
    );
}

/// Registration of a whole survey of about a hundred stations (28 rooms, 1700 m²): without
/// any prior (every pair the search proposes), and with an odometry (its noise model
/// estimated from the survey).
pub fn survey() {
    let (stations, truth) = generated_survey(28, 1700.0);
    let none = register::Priors::none(stations.len());
    survey_run(
        "without a prior",
        &stations,
        &truth,
        &none,
        Duration::from_secs(3),
    );
    survey_run(
        "with odometry",
        &stations,
        &truth,
        &odometry(&truth),
        Duration::from_secs(3),
    );
}

/// An odometry prior along the true poses, its noise model left to the survey.
fn odometry(truth: &[Pose2]) -> register::Priors {
    register::Priors {
        poses: drifting_odometry(truth),
        source: register::PriorSource::Odometry,
        noise: None,
    }
}

/// The thousand stations (280 rooms, 17 000 m²) with an odometry prior; its goal
/// is 30 s end to end. Without a prior it is not run: it takes far longer than that.
pub fn large_survey() {
    let (stations, truth) = generated_survey(280, 17000.0);
    survey_run(
        "with odometry",
        &stations,
        &truth,
        &odometry(&truth),
        Duration::from_secs(30),
    );
}

/// How well the descriptor ranks the stations a survey without a prior searches against
/// each other (`register` tries each station's first `descriptor_partners` to join its
/// blocks). Truth: a pair overlaps when each station measured at least `loop_min_overlap`
/// of the other's points at their true relative pose. Recall at k: the share of
/// overlapping pairs that one station's first k partners by similarity hold; precision
/// at k: the share of those first partners that overlap.
pub fn descriptor_recall() {
    use rayon::prelude::*;
    use stopgo::algo::register::search::{Descriptor, Polar};
    let p = register::Params::default();
    let line_params = features::Params {
        d_line: p.d_line,
        ..p.features.clone()
    };
    for (rooms, area_m2) in [(28, 1700.0), (280, 17000.0)] {
        let (stations, truth) = generated_survey(rooms, area_m2);
        let seen: Vec<(Descriptor, Polar, Vec<Point2<f64>>)> = stations
            .par_iter()
            .map(|s| {
                let scan = s.scan.as_ref().expect("a generated station has a scan");
                let lines = features::extract(scan, 0.0025, &line_params).lines;
                let points: Vec<Point2<f64>> = scan.points().map(|(_, q)| q).collect();
                (
                    Descriptor::new(&lines, &p.search),
                    Polar::new(&points, &[], 0.0),
                    points,
                )
            })
            .collect();
        let n = stations.len();
        // As `register` predicts overlap from its poses, here at the true ones.
        let share_measured = |a: usize, b: usize| {
            seen[a]
                .1
                .share_measured(&seen[b].2, &(truth[a].inverse() * truth[b]))
        };
        // Two stations farther apart than both their ranges cannot see one surface.
        let reach = 2.0 * SURVEY_RANGE_M;
        let overlapping: std::collections::BTreeSet<(usize, usize)> = (0..n)
            .into_par_iter()
            .flat_map_iter(|i| {
                (i + 1..n)
                    .filter(|&j| {
                        (truth[i].translation.vector - truth[j].translation.vector).norm() <= reach
                    })
                    .filter(|&j| {
                        share_measured(i, j).min(share_measured(j, i)) >= p.loop_min_overlap
                    })
                    .map(move |j| (i, j))
                    .collect::<Vec<_>>()
            })
            .collect();
        let ranked: Vec<Vec<usize>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut by: Vec<(f64, usize)> = (0..n)
                    .filter(|&j| j != i)
                    .map(|j| (seen[i].0.similarity(&seen[j].0), j))
                    .collect();
                by.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
                by.into_iter().map(|(_, j)| j).collect()
            })
            .collect();
        let mut figures = Vec::new();
        for k in [p.descriptor_partners, 20, 50] {
            let proposed: std::collections::BTreeSet<(usize, usize)> = (0..n)
                .flat_map(|i| ranked[i].iter().take(k).map(move |&j| (i.min(j), i.max(j))))
                .collect();
            let hits = proposed.intersection(&overlapping).count();
            figures.push(format!(
                "recall@{k} {:.1} %, precision@{k} {:.1} %",
                100.0 * hits as f64 / overlapping.len().max(1) as f64,
                100.0 * hits as f64 / proposed.len().max(1) as f64
            ));
        }
        println!(
            "register: descriptor on {n} stations ({} overlapping pairs): {}",
            overlapping.len(),
            figures.join("; ")
        );
    }
}
