//! Registration on surveys it was not tuned on: floor plans from the scene generator
//! (no prior at all) and the sample interior simulated with other seeds, through the
//! binary from `simulate` to `adjust`, scored against the simulator's truth.

use crate::util::{finishes, repo, stopgo};
use nalgebra::Point2;
use nalgebra::{Matrix3, Vector3};
use stopgo::algo::adjust;
use stopgo::algo::register::features_match::rigid_fit;
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::model::{Constraint, Pose2, PoseRecord, ScanCovariance, wrap_angle, xyt};

/// What a survey's adjusted poses make of the truth.
#[derive(Debug)]
struct Score {
    stations: usize,
    /// Of them, in block 0.
    in_block0: usize,
    blocks: u32,
    /// Of the stations in block 0, the share within 3 mm and 0.02° of the truth.
    within: f64,
    rms_mm: f64,
    worst_mm: f64,
    /// Stations more than 10 cm off without being flagged (another block, held by one
    /// constraint, or placed two ways).
    unflagged_far: Vec<u32>,
    /// Stations of block 0 besides the datum that `adjust` reports uncontrolled.
    uncontrolled: Vec<u32>,
    /// Why `adjust` kept the constraints' adjustment instead of the walls'.
    walls_declined: Option<String>,
    /// Mean over block 0's stations (the datum aside) of the squared Mahalanobis distance
    /// of the adjusted pose from the truth, both in the datum's frame: 3 when the
    /// covariances are honest.
    mahalanobis2: f64,
    /// The adjustment's a-posteriori s0 and whether its global test passed.
    s0: f64,
    global_test_passed: bool,
    /// The scan constraints' headings against the truth, and their triangles' misclosures.
    loops: LoopCheck,
}

/// What a survey's scan constraints say of their own covariances: their headings'
/// squared errors against the truth over their variances (1 when honest), and each
/// triangle of constraints' misclosure z² = mᵀ·Σ⁻¹·m, with Σ from the legs' covariances
/// taken as independent and from their own parts as the adjustment models them (χ²₃
/// when the model holds).
#[derive(Debug, Default, Clone)]
struct LoopCheck {
    heading_squares: f64,
    heading_variances: f64,
    independent_z2: Vec<f64>,
    own_z2: Vec<f64>,
}

/// Runs simulate → ingest → features → register (its defaults) → adjust in a temporary
/// folder and scores the adjusted poses against the truth, after the rigid fit of block
/// 0's stations on the truth (the datum is arbitrary).
fn survey(simulate: &[&str], ingest: &[&str]) -> Score {
    survey_on_grid(simulate, ingest, None, &[])
}

/// [`survey`] of a world in `grid`, a projected CRS: the truth is on its grid and the
/// plan on the ground, so the truth is reduced to the ground by the grid's point scale
/// factor at the first station before it is compared.
/// `adjust` runs with `adjust_args` (its statistics are those of the adjustment that gave
/// the stations' coordinates).
fn survey_on_grid(
    simulate: &[&str],
    ingest: &[&str],
    grid: Option<&str>,
    adjust_args: &[&str],
) -> Score {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let raw = d.join("raw");
    stopgo()
        .current_dir(repo(""))
        .arg("simulate")
        .args(simulate)
        .arg("-o")
        .arg(&raw)
        .assert()
        .success();
    let f = crate::register::featured(&raw, d, ingest);
    let (c, a) = (d.join("c.mcap"), d.join("a.mcap"));
    let report = d.join("register.json");
    crate::register::register_file(&f, &["--report", report.to_str().unwrap()], &c);
    let adjust_report = d.join("adjust.json");
    finishes(
        stopgo()
            .arg("adjust")
            .arg(&c)
            .arg("-o")
            .arg(&a)
            .arg("--report")
            .arg(&adjust_report)
            .args(adjust_args),
    );
    let adjust_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&adjust_report).unwrap()).unwrap();
    let adjusted = if adjust_json["stations_from"] == "walls" {
        &adjust_json["walls"]
    } else {
        &adjust_json
    };
    let poses: Vec<PoseRecord> = SurveyFile::from_bytes("a", &std::fs::read(&a).unwrap())
        .unwrap()
        .decode(topics::POSES)
        .unwrap();
    let network: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let mut truth: Vec<[f64; 3]> = std::fs::read_to_string(raw.join("truth-poses.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').skip(2).map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    if let Some(crs) = grid {
        let k = stopgo::geo::Projection::new(crs)
            .unwrap()
            .factors(truth[0][0], truth[0][1])
            .unwrap()
            .0;
        for t in &mut truth {
            (t[0], t[1]) = (t[0] / k, t[1] / k);
        }
    }
    assert_eq!(poses.len(), truth.len(), "every station has a pose");
    let flagged = |p: &PoseRecord| {
        let s = &network["stations"][p.station as usize];
        p.block != 0 || s["support"].as_u64() < Some(2) || s["ambiguous"] == true
    };
    let block0: Vec<usize> = (0..poses.len()).filter(|&k| poses[k].block == 0).collect();
    let fit = onto_truth(&block0, &poses, &truth);
    let errors: Vec<(f64, f64)> = poses
        .iter()
        .zip(&truth)
        .map(|(p, t)| {
            let q = fit * p.pose();
            (
                (q.translation.x - t[0]).hypot(q.translation.y - t[1]),
                wrap_angle(q.rotation.angle() - t[2]).abs().to_degrees(),
            )
        })
        .collect();
    let in_block0: Vec<(f64, f64)> = block0.iter().map(|&k| errors[k]).collect();
    let n = in_block0.len() as f64;
    let mahalanobis2 = in_datum_frame(&block0, &poses, &truth);
    Score {
        stations: poses.len(),
        in_block0: block0.len(),
        blocks: poses.iter().map(|p| p.block + 1).max().unwrap_or(0),
        within: in_block0
            .iter()
            .filter(|e| e.0 < 0.003 && e.1 < 0.02)
            .count() as f64
            / n,
        rms_mm: (in_block0.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt() * 1e3,
        worst_mm: in_block0.iter().map(|e| e.0).fold(0.0, f64::max) * 1e3,
        unflagged_far: block0
            .iter()
            .filter(|&&k| errors[k].0 > 0.1 && !flagged(&poses[k]))
            .map(|&k| poses[k].station)
            .collect(),
        uncontrolled: adjust_json["stations"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["block"] == 0 && s["datum"] == false && s["controlled"] == false)
            .map(|s| s["station"].as_u64().unwrap() as u32)
            .collect(),
        walls_declined: adjust_json["walls_declined"].as_str().map(str::to_string),
        mahalanobis2,
        s0: adjusted["s0"].as_f64().unwrap_or(f64::NAN),
        global_test_passed: adjusted["global_test"]["passed"] == true,
        loops: loop_check(
            &SurveyFile::from_bytes("c", &std::fs::read(&c).unwrap()).unwrap(),
            &truth,
        ),
    }
}

/// The [`LoopCheck`] of a survey's scan constraints; the first constraint of a pair
/// stands for it.
fn loop_check(constraints: &SurveyFile, truth: &[[f64; 3]]) -> LoopCheck {
    let list: Vec<Constraint> = constraints.decode(topics::CONSTRAINTS).unwrap();
    let scans: Vec<ScanCovariance> = constraints.decode(topics::SCAN_COVARIANCE).unwrap();
    let scan = adjust::scans::by_station(&scans);
    let none = Matrix3::zeros();
    let mut out = LoopCheck::default();
    // Per unordered pair (low, high): the pose of high in low, and the covariances of ε
    // (T ∘ exp(ε)) as measured and of its own part.
    let mut edges = std::collections::BTreeMap::new();
    for c in list.iter().filter(|c| c.method.contains("plicp")) {
        let information = c.information_matrix();
        let (own, _) = adjust::scans::information(
            &information,
            &[c.x, c.y, c.theta],
            scan.get(&c.from).unwrap_or(&none),
            scan.get(&c.to).unwrap_or(&none),
            true,
        );
        let (Some(covariance), Some(own)) = (information.try_inverse(), own.try_inverse()) else {
            continue;
        };
        let (f, t) = (c.from as usize, c.to as usize);
        let error = wrap_angle(c.theta - (truth[t][2] - truth[f][2]));
        out.heading_squares += error * error;
        out.heading_variances += covariance[(2, 2)];
        let pose = c.transform();
        let edge = if c.from < c.to {
            (pose, covariance, own)
        } else {
            // The inverse's ε is −Ad(T)·ε, in the other station's frame.
            let a = -adjust::scans::adjoint(&xyt(&pose));
            (
                pose.inverse(),
                a * covariance * a.transpose(),
                a * own * a.transpose(),
            )
        };
        edges
            .entry((c.from.min(c.to), c.from.max(c.to)))
            .or_insert(edge);
    }
    for (&(a, b), ab) in &edges {
        for (&(_, c), bc) in edges.range((b, 0)..(b + 1, 0)) {
            let Some(ac) = edges.get(&(a, c)) else {
                continue;
            };
            // T_ac⁻¹·T_ab·T_bc = exp(m), m = Ad(T_bc⁻¹)·ε_ab + ε_bc − ε_ac in c's frame.
            let m = Vector3::from(xyt(&(ac.0.inverse() * ab.0 * bc.0)));
            let carry = adjust::scans::adjoint(&xyt(&bc.0.inverse()));
            for (legs, z2) in [
                ((ab.1, bc.1, ac.1), &mut out.independent_z2),
                ((ab.2, bc.2, ac.2), &mut out.own_z2),
            ] {
                let sum = carry * legs.0 * carry.transpose() + legs.1 + legs.2;
                if let Some(inverse) = sum.try_inverse() {
                    z2.push((m.transpose() * inverse * m)[0]);
                }
            }
        }
    }
    out
}

/// The mean squared Mahalanobis distance of the poses `use_` from the truth carried into
/// the frame the adjustment holds (its datum, the one pose without covariance).
fn in_datum_frame(use_: &[usize], poses: &[PoseRecord], truth: &[[f64; 3]]) -> f64 {
    let d = *use_
        .iter()
        .find(|&&k| poses[k].covariance.iter().all(|&v| v == 0.0))
        .expect("a datum");
    let t = |k: usize| stopgo::model::pose2(truth[k][0], truth[k][1], truth[k][2]);
    let carry = poses[d].pose() * t(d).inverse();
    let m2: Vec<f64> = use_
        .iter()
        .filter(|&&k| k != d)
        .map(|&k| {
            let q = carry * t(k);
            let e = nalgebra::Vector3::new(
                poses[k].x - q.translation.x,
                poses[k].y - q.translation.y,
                wrap_angle(poses[k].theta - q.rotation.angle()),
            );
            let inverse = poses[k].cov().try_inverse().expect("a covariance");
            (e.transpose() * inverse * e)[0]
        })
        .collect();
    m2.iter().sum::<f64>() / m2.len() as f64
}

/// The rigid transform that carries the stations `use_` of `poses` onto the truth in the
/// least-squares sense, refitted once without the stations more than 5 cm off, so that
/// one station placed wrong does not drag the others.
fn onto_truth(use_: &[usize], poses: &[PoseRecord], truth: &[[f64; 3]]) -> Pose2 {
    let at = |k: usize| Point2::new(poses[k].x, poses[k].y);
    let truth_at = |k: usize| Point2::new(truth[k][0], truth[k][1]);
    let new: Vec<Point2<f64>> = use_.iter().map(|&k| at(k)).collect();
    let reference: Vec<Point2<f64>> = use_.iter().map(|&k| truth_at(k)).collect();
    let fit = |w: &[f64]| rigid_fit(&reference, &new, w).expect("two stations to fit");
    let first = fit(&vec![1.0; use_.len()]);
    let kept: Vec<f64> = use_
        .iter()
        .map(|&k| f64::from(u8::from((first * at(k) - truth_at(k)).norm() < 0.05)))
        .collect();
    if kept.iter().sum::<f64>() >= 2.0 {
        fit(&kept)
    } else {
        first
    }
}

/// A generated floor plan (rotated, rooms behind thick walls with doors, furniture, a
/// pillar), stations placed by hand room by room 1–8 m apart at any heading, no
/// odometry, no GNSS, three sweeps a station.
fn scene(seed: &str, scanner: &[&str]) -> Score {
    let mut args = vec!["--scene", "--scene-seed", seed, "--laser", "utm-30lx"];
    args.extend_from_slice(scanner);
    args.extend_from_slice(&["--range-max", "30", "--formats", "clf,truth"]);
    let score = survey(&args, &["laser.clf"]);
    eprintln!("scene {seed} {scanner:?}: {score:?}");
    score
}

fn holds_together(score: &Score) {
    eprintln!(
        "  {} stations, {} block(s), {:.0} % within 3 mm and 0.02°, position RMS {:.2} mm, worst {:.2} mm",
        score.stations,
        score.blocks,
        score.within * 100.0,
        score.rms_mm,
        score.worst_mm
    );
    assert_eq!(score.blocks, 1, "one network: {score:?}");
    assert!(
        score.within >= 0.95,
        "95 % within 3 mm and 0.02°: {score:?}"
    );
    assert!(
        score.unflagged_far.is_empty(),
        "no confident wrong station: {score:?}"
    );
}

#[test]
fn a_generated_floor_plan_holds_together_without_any_prior_360_scanner() {
    holds_together(&scene(
        "12",
        &["--beams", "1440", "--fov", "360", "--sigma", "0.0025"],
    ));
}

#[test]
fn a_generated_floor_plan_holds_together_without_any_prior_270_scanner() {
    holds_together(&scene(
        "11",
        &["--beams", "1081", "--fov", "270", "--sigma", "0.003"],
    ));
}

/// A survey whose constraints hang 17 of its 18 stations on bridges (the first four a
/// chain) while every station sees faces the others see: the walls' adjustment, which
/// places the stations, checks every one of them, and `adjust` says so.
#[test]
fn stations_the_faces_check_are_controlled_whatever_bridges_the_constraints_have() {
    let score = scene(
        "51",
        &["--beams", "1081", "--fov", "270", "--sigma", "0.005"],
    );
    holds_together(&score);
    assert!(score.uncontrolled.is_empty(), "{score:?}");
}

/// A scanner of 1° beams over 180° with a robot's odometry: few scan matches, moves 0.1–1.5
/// m off, the constraints' poses 0.66 m RMS from the truth. Grouped into faces at those
/// poses, the walls' adjustment put the stations 0.22 m RMS off with its global test
/// passed, every station controlled, after rejecting 12 of 78 segments. A station it
/// moves 90σ from where the constraints put it shows the grouping wrong: the default
/// keeps the constraints', which say the stations are uncontrolled.
#[test]
fn walls_grouped_at_poses_far_off_are_declined_for_the_constraints_that_say_so() {
    let score = survey(
        &[
            "--scene",
            "--scene-seed",
            "100",
            "--laser",
            "utm-30lx",
            "--beams",
            "181",
            "--fov",
            "180",
            "--sigma",
            "0.01",
            "--range-max",
            "30",
            "--odometry",
            "robot",
            "--formats",
            "clf,truth",
        ],
        &["laser.clf"],
    );
    let why = score.walls_declined.clone().unwrap_or_default();
    assert!(why.contains("grouped at poses too far off"), "{score:?}");
    assert!(score.uncontrolled.len() >= 10, "{score:?}");
}

/// A scanner that reaches 5.6 m (URG-04LX, 240°) in rooms larger than that: most of what
/// a station saw free lies in beams that returned nothing. Without them, a corner laid
/// onto another room's corner contradicts nothing, and on this plan the largest block was
/// four stations metres and 90° wrong, held by loops of such matches. Taken as free space
/// to 90 % of the range, they refute those matches: the survey falls into blocks (11 for
/// 18 stations), which it says, and the largest (3 stations) is right.
#[test]
fn a_short_range_scanners_no_returns_refute_a_corner_laid_onto_another_room() {
    let args = [
        "--scene",
        "--scene-seed",
        "72",
        "--laser",
        "urg-04lx",
        "--formats",
        "clf,truth",
    ];
    let score = survey(&args, &["laser.clf"]);
    assert!(
        score.in_block0 >= 3 && score.unflagged_far.is_empty() && score.within == 1.0,
        "the largest block is right: {score:?}"
    );
}

/// A sample's own simulation arguments with another seed.
fn with_seed(args: &str, seed: &str) -> Vec<String> {
    let mut a: Vec<String> = args.split_whitespace().map(str::to_string).collect();
    let k = a.iter().position(|x| x == "--seed").unwrap();
    a[k + 1] = seed.to_string();
    a
}

/// The adjustment's statistics over many seeds of the sample interior and yard (`make
/// adjust-stats`; `STOPGO_SEEDS` sets how many, 20 by default), without GNSS: per seed
/// s0, the global test and the poses' mean Mahalanobis² against the truth, then the share
/// of seeds that pass (nominal 95 % at α = 5 %), the mean Mahalanobis² (nominal 3) and
/// what the scan constraints' loops say of the model ([`LoopCheck`]), as Markdown.
#[test]
#[ignore = "a study of a few minutes: make adjust-stats"]
fn adjust_statistics_over_seeds() {
    let seeds: u32 = std::env::var("STOPGO_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    // Sample, its scanner's log, the CRS of its world (the truth's grid).
    for (sample, log, grid) in [
        ("interior", "laser.clf.gz", None),
        ("yard", "laser.scip", Some("EPSG:32633")),
    ] {
        let args =
            std::fs::read_to_string(repo(&format!("sample-data/{sample}/simulate.args"))).unwrap();
        for (model, adjust_args) in [
            ("constraints", &["--model", "constraints"][..]),
            ("walls", &["--walls"][..]),
        ] {
            println!(
                "\n{sample}, {model}\n\n| seed | s0 | global test | Mahalanobis² | position RMS, mm |\n|---|---|---|---|---|"
            );
            let mut scores = Vec::new();
            for seed in 1..=seeds {
                let a = with_seed(&args, &seed.to_string());
                let a: Vec<&str> = a.iter().map(String::as_str).collect();
                let score = survey_on_grid(&a, &[log], grid, adjust_args);
                assert_eq!(score.blocks, 1, "{sample} seed {seed}: {score:?}");
                println!(
                    "| {seed} | {:.3} | {} | {:.2} | {:.3} |",
                    score.s0,
                    if score.global_test_passed {
                        "passed"
                    } else {
                        "failed"
                    },
                    score.mahalanobis2,
                    score.rms_mm
                );
                scores.push(score);
            }
            summarise(&format!("{sample}, {model}"), &scores);
        }
    }
}

/// The study's summary of one sample's seeds.
fn summarise(sample: &str, scores: &[Score]) {
    let n = scores.len();
    let passed = scores.iter().filter(|s| s.global_test_passed).count();
    let (lo, hi) = scores.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), s| {
        (lo.min(s.s0), hi.max(s.s0))
    });
    println!(
        "\n{sample}, {n} seeds: global test passed {passed} / {n}, s0 {lo:.2}–{hi:.2}, \
         mean Mahalanobis² {:.2} (nominal 3)",
        scores.iter().map(|s| s.mahalanobis2).sum::<f64>() / n as f64
    );
    let heading_squares: f64 = scores.iter().map(|s| s.loops.heading_squares).sum();
    let heading_variances: f64 = scores.iter().map(|s| s.loops.heading_variances).sum();
    let median = |z2: Vec<f64>| {
        let mut z2 = z2;
        z2.sort_by(f64::total_cmp);
        (z2.len(), z2.get(z2.len() / 2).copied().unwrap_or(f64::NAN))
    };
    let (triangles, independent) = median(
        scores
            .iter()
            .flat_map(|s| s.loops.independent_z2.clone())
            .collect(),
    );
    let (_, own) = median(scores.iter().flat_map(|s| s.loops.own_z2.clone()).collect());
    println!(
        "scan constraints' heading errors against the truth: {:.2} of their variances (1 when \
         honest); {triangles} triangles' misclosures, median z²: {independent:.2} with the legs \
         independent, {own:.2} with their own parts as adjusted (χ²₃: 2.37)",
        heading_squares / heading_variances
    );
}

/// The sample interior (seeds 2, 6 and 7) adjusted with the walls as unknowns, as `adjust`
/// does by default: each
/// station's segments are independent observations, so the global test passes on clean
/// data (with the constraints it fails low, s0 ≈ 0.8), the poses' covariances are honest,
/// and the poses stay within 0.2 mm RMS of the truth. Seed 7 rejects an odometry
/// constraint, whose test then needs a covariance no observation links any more (it
/// stopped the stage with a panic once the faces were blocks of the factor).
#[test]
fn the_walls_as_unknowns_pass_their_global_test_with_honest_covariances() {
    let args = std::fs::read_to_string(repo("sample-data/interior/simulate.args")).unwrap();
    let mut mahalanobis2 = Vec::new();
    for seed in ["2", "6", "7"] {
        let a = with_seed(&args, seed);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let constraints = survey_on_grid(&a, &["laser.clf.gz"], None, &["--model", "constraints"]);
        // The default (`--model auto`) adjusts with the walls where they place every station.
        let walls = survey(&a, &["laser.clf.gz"]);
        eprintln!("interior seed {seed}: constraints {constraints:?}\nwalls {walls:?}");
        assert!(!constraints.global_test_passed && constraints.s0 < 0.9);
        assert!(
            walls.global_test_passed && (0.95..=1.05).contains(&walls.s0),
            "seed {seed}: s0 {:.3}",
            walls.s0
        );
        // Seeds 1–20: 0.049–0.154 mm (the constraints' 0.069–0.223 mm).
        assert!(
            walls.rms_mm < 0.2,
            "seed {seed}: {:.3} mm with the walls, {:.3} mm with the constraints",
            walls.rms_mm,
            constraints.rms_mm
        );
        mahalanobis2.push(walls.mahalanobis2);
    }
    // Seeds 1–20 average 3.16 (1.9–5.7); three seeds' mean scatters more.
    let mean = mahalanobis2.iter().sum::<f64>() / mahalanobis2.len() as f64;
    assert!(
        (1.5..=5.0).contains(&mean),
        "poses' covariances against the truth: mean Mahalanobis² {mean:.2} ({mahalanobis2:?})"
    );
}

/// The sample interior with the seeds that once drifted by 240 mm and 91 mm (seeds 2
/// and 6): the same path, odometry and scanner, other noise.
#[test]
fn the_sample_interior_with_other_seeds_holds_to_3_mm() {
    let args = std::fs::read_to_string(repo("sample-data/interior/simulate.args")).unwrap();
    let mut mahalanobis2 = Vec::new();
    for seed in ["2", "6"] {
        let a = with_seed(&args, seed);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let score = survey(&a, &["laser.clf.gz"]);
        eprintln!("interior seed {seed}: {score:?}");
        assert_eq!(score.stations, 93);
        holds_together(&score);
        mahalanobis2.push(score.mahalanobis2);
    }
    // Honest covariances give 3. One survey's mean scatters, as every station shares the
    // datum's one draw; with the constraints taken as independent these two gave 8.1,
    // with the scans' shared error modelled 3.3.
    let mean = mahalanobis2.iter().sum::<f64>() / mahalanobis2.len() as f64;
    assert!(
        (1.5..=5.0).contains(&mean),
        "poses' covariances against the truth: mean Mahalanobis² {mean:.2} (seeds 2, 6: {mahalanobis2:?})"
    );
}

/// A featureless corridor (two parallel walls 2 m apart and 100 m long, their ends beyond
/// the scanner's 8 m) with a robot's odometry: the scans fix each station across the
/// corridor and in heading but say nothing along it, where only the odometry's moves do.
/// They once fell apart into blocks of two stations (each match "too weak" along the axis,
/// the odometry's move refused on its own).
#[test]
fn a_featureless_corridor_holds_together_on_its_odometry() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("corridor.geojson");
    let wall = |y: f64| {
        format!(
            r#"{{"type":"Feature","properties":{{}},"geometry":{{"type":"LineString","coordinates":[[-50,{y}],[50,{y}]]}}}}"#
        )
    };
    std::fs::write(
        &world,
        format!(
            r#"{{"type":"FeatureCollection","features":[{},{}]}}"#,
            wall(-1.0),
            wall(1.0)
        ),
    )
    .unwrap();
    // 12 stations about 1 m apart, off the centre line and turned up to 14° either way.
    let stations = dir.path().join("stations.csv");
    let mut csv = String::from("name,x,y,heading_deg\n");
    for k in 0..12 {
        let k = f64::from(k);
        let wobble = (k * 2.3).sin();
        csv += &format!(
            "S{},{:.2},{:.2},{:.1}\n",
            k + 1.0,
            -5.5 + 1.05 * k + 0.15 * wobble,
            0.35 * (k * 1.7).cos(),
            14.0 * wobble
        );
    }
    std::fs::write(&stations, csv).unwrap();
    for (seed, scanner) in [
        ("1", ["--laser", "bosch-3600", "--sigma", "0.002"]),
        ("2", ["--laser", "utm-30lx", "--sigma", "0.003"]),
    ] {
        let mut args = vec![
            "--world",
            world.to_str().unwrap(),
            "--stations",
            stations.to_str().unwrap(),
            "--range-max",
            "8",
            "--odometry",
            "robot",
            "--seed",
            seed,
            "--formats",
            "clf,truth",
        ];
        args.extend_from_slice(&scanner);
        let score = survey(&args, &["laser.clf"]);
        eprintln!("corridor {scanner:?}: {score:?}");
        assert_eq!(score.blocks, 1, "one network: {score:?}");
        // Along the axis the stations are where the odometry's moves put them (5 mm a
        // √m of random wheel travel, ±0.2 % scale), a few centimetres over 11 m.
        assert!(score.worst_mm < 60.0, "{score:?}");
        assert!(score.unflagged_far.is_empty(), "{score:?}");
    }
}
