//! `stopgo adjust`: known optima of public pose graphs, statistical honesty on graphs with
//! known truth, data snooping, and the stage on a survey written here.

use crate::util::*;
use nalgebra::{Matrix3, Vector2};
use predicates::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use stopgo::algo::adjust::synthetic::{Spec, manhattan};
use stopgo::algo::adjust::{self, Datum, Kernel, Observation, Params, Problem, stats};
use stopgo::io::mcap::{SurveyFile, SurveyWriter, topics};
use stopgo::model::*;

fn g2o_stats(file: &str, extra: &[&str]) -> serde_json::Value {
    let out = stopgo()
        .args(["adjust", "--g2o"])
        .arg(repo(file))
        .arg("--stats")
        .args(extra)
        .assert()
        .success();
    serde_json::from_slice(&out.get_output().stdout).expect("--stats prints JSON")
}

/// Plain least squares: what the statistics are about.
fn plain() -> Params {
    Params {
        kernel: Kernel::None,
        snooping: false,
        ..Params::default()
    }
}

#[test]
fn m3500_reaches_the_gtsam_optimum() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m3500.g2o");
    let s = g2o_stats(
        "sample-data/real/g2o/input_M3500_g2o.g2o",
        &["--out-g2o", out.to_str().unwrap()],
    );
    assert_eq!(s["vertices"], 3500);
    assert_eq!(s["edges"], 5453);
    // GTSAM 4.3 Gauss-Newton, first pose fixed: 0.5·χ² = 68.957 (given to 5 digits).
    let half = 0.5 * s["final_chi2"].as_f64().unwrap();
    assert!((half - 68.957).abs() <= 0.0005, "0.5·χ² = {half}");
    assert!(s["iterations"].as_u64().unwrap() <= 10, "{s}");
    assert!(s["solve_ms"].as_f64().unwrap() > 0.0);
    // The written optimum is one: started there, the engine stays (1e-6 relative).
    let again = g2o_stats(out.to_str().unwrap(), &[]);
    let (i, f) = (
        again["initial_chi2"].as_f64().unwrap(),
        again["final_chi2"].as_f64().unwrap(),
    );
    assert!((i - 2.0 * half).abs() < 1e-6 * i, "{i} vs {}", 2.0 * half);
    assert!((f - i).abs() < 1e-6 * i);
}

#[test]
fn intel_converges_with_its_nearly_singular_edge_kept() {
    let s = g2o_stats("sample-data/real/g2o/input_INTEL.g2o", &[]);
    assert_eq!(s["converged"], true);
    // python-graphslam's Gauss-Newton reaches χ² = 215.8183 with g2o's residual; ours is
    // the SE(2) logarithm (GTSAM's), which differs at second order.
    let chi2 = s["final_chi2"].as_f64().unwrap();
    assert!((chi2 - 215.8183).abs() < 1e-3 * 215.8183, "χ² = {chi2}");
    assert!(s["iterations"].as_u64().unwrap() <= 15);
}

#[test]
fn bad_g2o_is_reported_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.g2o");
    std::fs::write(
        &bad,
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 2 1 0 0 1 0 0 1 0 1\n",
    )
    .unwrap();
    stopgo()
        .args(["adjust", "--g2o"])
        .arg(&bad)
        .assert()
        .code(1)
        .stderr(predicate::str::contains("bad.g2o:3:").and(predicate::str::contains("vertex 2")));
}

/// Many independent graphs: the pose errors against the truth, normalised by the reported
/// marginals, and the global test statistics are χ²-distributed with the stated dof.
#[test]
fn errors_are_consistent_with_the_reported_covariances() {
    let trials = 150;
    let (mut pose_stat, mut pose_dof) = (0.0, 0.0);
    let (mut global_stat, mut global_dof) = (0.0, 0.0);
    let mut redundancy_gap: f64 = 0.0;
    let (mut w_count, mut w_over) = (0.0f64, 0.0f64);
    for seed in 0..trials {
        let (problem, truth) = manhattan(&Spec {
            poses: 40,
            edges: 70,
            sigma_xy: 0.02,
            sigma_theta: 0.005,
            seed,
            corridor: None,
        });
        let o = adjust::solve(&problem, &plain()).unwrap();
        assert!(o.converged);
        // One pose per graph keeps the terms independent.
        let p = 39;
        let e = nalgebra::Vector3::new(
            o.poses[p][0] - truth[p][0],
            o.poses[p][1] - truth[p][1],
            wrap_angle(o.poses[p][2] - truth[p][2]),
        );
        let cov = Matrix3::from_row_slice(&o.covariances[p]);
        pose_stat += e.dot(&(cov.try_inverse().unwrap() * e));
        pose_dof += 3.0;
        let t = o.global_test.as_ref().unwrap();
        global_stat += t.statistic;
        global_dof += t.dof as f64;
        for (s, w) in o.observations.iter().filter_map(|s| s.w.map(|w| (s, w))) {
            w_count += 1.0;
            w_over += f64::from(u8::from(w.abs() > s.critical));
        }
        let r: f64 = o.observations.iter().map(|s| s.redundancy).sum();
        redundancy_gap = redundancy_gap.max((r - t.dof as f64).abs());
    }
    for (what, stat, dof) in [
        ("poses", pose_stat, pose_dof),
        ("global", global_stat, global_dof),
    ] {
        let (lo, hi) = (
            stats::chi2_quantile(0.005, dof),
            stats::chi2_quantile(0.995, dof),
        );
        assert!(
            (lo..=hi).contains(&stat),
            "{what}: {stat} not in [{lo}, {hi}] (dof {dof})"
        );
    }
    // False alarms of the w-test at α₀ = 0.001 per observation: at most the binomial
    // 99.9 % bound (fewer is fine, the tests of one graph are correlated).
    let expected = 0.001 * w_count;
    assert!(
        w_over <= expected + 3.1 * expected.sqrt() + 1.0,
        "{w_over} false alarms in {w_count}"
    );
    assert!(
        redundancy_gap < 1e-6,
        "Σ redundancy numbers = dof, off by {redundancy_gap}"
    );
}

#[test]
fn data_snooping_removes_the_gross_error_first() {
    let (mut problem, truth) = manhattan(&Spec {
        poses: 80,
        edges: 160,
        sigma_xy: 0.02,
        sigma_theta: 0.005,
        seed: 11,
        corridor: None,
    });
    // A loop closure 0.5 m off (25 σ).
    let bad = problem
        .observations
        .iter()
        .position(|o| matches!(o, Observation::Relative { from, to, .. } if to - from > 5))
        .unwrap();
    if let Observation::Relative { measured, .. } = &mut problem.observations[bad] {
        measured[0] += 0.5;
    }
    let o = adjust::solve(&problem, &Params::default()).unwrap();
    // The gross error goes first; what follows is at chance level (this seed's clean graph
    // has a 4.06 among its 160 observations).
    assert_eq!(o.rejected[0].observation, bad, "{:?}", o.rejected);
    assert!(o.rejected[0].w.abs() > 10.0);
    assert!(
        o.rejected[1..].iter().all(|r| r.w.abs() < 4.5),
        "{:?}",
        o.rejected
    );
    for (k, s) in o.observations.iter().enumerate() {
        if !s.rejected {
            assert!(
                s.w.is_none_or(|w| w.abs() <= s.critical),
                "observation {k}: {s:?}"
            );
        }
    }
    assert!(o.observations[bad].rejected);
    assert!(o.global_test.as_ref().unwrap().passed);
    let worst = o
        .poses
        .iter()
        .zip(&truth)
        .map(|(p, t)| (p[0] - t[0]).hypot(p[1] - t[1]))
        .fold(0.0, f64::max);
    assert!(worst < 0.2, "worst position error {worst} m");
}

#[test]
fn gnss_lever_arms_and_headings_fix_the_frame() {
    let (mut problem, truth) = manhattan(&Spec {
        poses: 30,
        edges: 50,
        sigma_xy: 0.01,
        sigma_theta: 0.002,
        seed: 5,
        corridor: None,
    });
    problem.fixed = vec![false; 30];
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = Normal::new(0.0, 0.01).unwrap();
    let lever = Vector2::new(0.4, -0.2);
    for (p, t) in truth.iter().enumerate().step_by(3) {
        let at = pose2(t[0], t[1], t[2]) * nalgebra::Point2::from(lever);
        problem.observations.push(Observation::LeverArm {
            pose: p,
            lever,
            measured: Vector2::new(at.x + n.sample(&mut rng), at.y + n.sample(&mut rng)),
            information: Matrix3::identity().fixed_view::<2, 2>(0, 0) * 1e4,
        });
    }
    problem.observations.push(Observation::Heading {
        pose: 7,
        measured: truth[7][2] + 0.001,
        information: 1e6,
    });
    // A frame far from the initial values: the absolute observations must move it there.
    let shift = |p: &[f64; 3]| [p[0] + 1000.0, p[1] - 500.0, p[2]];
    for o in &mut problem.observations {
        if let Observation::LeverArm { measured, .. } = o {
            measured.x += 1000.0;
            measured.y -= 500.0;
        }
    }
    let o = adjust::solve(&problem, &plain()).unwrap();
    assert_eq!(o.datum, Datum::Absolute);
    for (p, t) in o.poses.iter().zip(&truth) {
        let t = shift(t);
        let cov = Matrix3::from_row_slice(&o.covariances[0]);
        assert!(cov[(0, 0)] > 0.0);
        assert!((p[0] - t[0]).hypot(p[1] - t[1]) < 0.05, "{p:?} vs {t:?}");
    }
    assert!(o.s0 > 0.5 && o.s0 < 1.5, "s0 = {}", o.s0);
}

#[test]
fn disconnected_poses_are_an_error() {
    let problem = Problem {
        poses: vec![[0.0; 3]; 3],
        fixed: vec![],
        observations: vec![Observation::Relative {
            from: 0,
            to: 1,
            measured: [1.0, 0.0, 0.0],
            information: Matrix3::identity(),
        }],
    };
    let e = adjust::solve(&problem, &plain()).unwrap_err().to_string();
    assert!(
        e.contains("1 poses are not connected") && e.contains("poses 2"),
        "{e}"
    );
}

const S: u64 = 1_000_000_000;

/// A survey of `truth.len()` stations with noisy constraints (chain + loops), no /poses.
fn survey(outlier: bool) -> (Vec<u8>, Vec<Xyt>, usize) {
    let (problem, truth) = manhattan(&Spec {
        poses: 25,
        edges: 45,
        sigma_xy: 0.005,
        sigma_theta: 0.001,
        seed: 21,
        corridor: None,
    });
    let mut w = SurveyWriter::new().unwrap();
    for k in 0..truth.len() as u32 {
        let t0 = 1_000 * S + u64::from(k) * 30 * S;
        w.write(
            topics::STATIONS,
            &Station {
                id: k + 100,
                name: format!("S{k}"),
                start_ns: t0,
                end_ns: t0 + 10 * S,
                scans_fused: 1,
                scan: None,
            },
        )
        .unwrap();
    }
    for (k, o) in problem.observations.iter().enumerate() {
        let Observation::Relative {
            from,
            to,
            measured,
            information,
        } = o
        else {
            unreachable!()
        };
        let mut m = *measured;
        if outlier && k == 30 {
            m[1] += 0.3;
        }
        w.write(
            topics::CONSTRAINTS,
            &Constraint {
                stamp_ns: 1_000 * S + *to as u64 * 30 * S,
                from: *from as u32 + 100,
                to: *to as u32 + 100,
                x: m[0],
                y: m[1],
                theta: m[2],
                information: stopgo::model::pose::mat3_to_array(information),
                method: "plicp".into(),
                iterations: 5,
                inlier_ratio: 0.9,
                rms: 0.004,
                s0: 1.0,
                correspondences: 300,
                degenerate: false,
            },
        )
        .unwrap();
    }
    (w.into_bytes().unwrap(), truth, problem.observations.len())
}

type Xyt = [f64; 3];

#[test]
fn stage_writes_poses_with_covariances_in_a_local_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, truth, constraints) = survey(false);
    let input = dir.path().join("in.mcap");
    let output = dir.path().join("out.mcap");
    let report = dir.path().join("report.json");
    std::fs::write(&input, bytes).unwrap();
    stopgo()
        .args(["adjust"])
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .arg("--report")
        .arg(&report)
        .assert()
        .success()
        .stderr(predicate::str::contains("local frame, station 100 held"));
    let file = SurveyFile::read(&stopgo::io::Input::Path(output)).unwrap();
    validate_file(&file);
    let poses: Vec<PoseRecord> = file.decode(topics::POSES).unwrap();
    let tf: Vec<FrameTransform> = file.decode(topics::TF).unwrap();
    assert_eq!((poses.len(), tf.len()), (truth.len(), truth.len()));
    // Station 100 is held at the origin and the truth starts there too.
    let mut stat = 0.0;
    for (p, t) in poses.iter().zip(&truth).skip(1) {
        assert_eq!(p.frame_id, "local");
        let e = nalgebra::Vector3::new(p.x - t[0], p.y - t[1], wrap_angle(p.theta - t[2]));
        let q = p.cov().try_inverse().unwrap();
        stat += e.dot(&(q * e));
    }
    // Correlated terms, so only a loose bound: mean 3 per pose.
    assert!(stat < 3.0 * 24.0 * 3.0, "Σ eᵀΣ⁻¹e = {stat}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert!(r["s0"].as_f64().unwrap() > 0.5 && r["s0"].as_f64().unwrap() < 1.5);
    assert_eq!(r["observations"].as_array().unwrap().len(), constraints);
    // Each observation says whether its own share was floored; the summary counts them.
    let observations = r["observations"].as_array().unwrap();
    assert!(
        observations
            .iter()
            .all(|o| o["own_share_floored"].is_boolean())
    );
    let floored = observations
        .iter()
        .filter(|o| o["own_share_floored"] == true)
        .count();
    assert_eq!(
        Some(floored as u64),
        r["scan_errors"]["own_share_floored"].as_u64()
    );
    assert!(r["global_test"]["passed"].as_bool().unwrap());
}

#[test]
fn stage_exits_3_when_snooping_rejects_a_constraint() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _, _) = survey(true);
    let input = dir.path().join("in.mcap");
    std::fs::write(&input, bytes).unwrap();
    stopgo()
        .args(["adjust"])
        .arg(&input)
        .arg("-o")
        .arg(dir.path().join("out.mcap"))
        .assert()
        .code(3)
        .stderr(
            predicate::str::is_match(r"1 constraint rejected by data snooping: \d+ → \d+ \(w = ")
                .unwrap(),
        );
}

/// By default `adjust` tries the walls and, where they cannot place every station (here
/// each station sees one wall), keeps the constraints' adjustment and says why; `--model
/// walls` makes that an error.
#[test]
fn the_default_keeps_the_constraints_where_the_walls_cannot_place_a_station() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _, _) = survey(false);
    let plain = SurveyFile::from_bytes("plain", &bytes).unwrap();
    let mut w = SurveyWriter::new().unwrap();
    let stations: Vec<Station> = plain.decode(topics::STATIONS).unwrap();
    for s in &stations {
        w.write(topics::STATIONS, s).unwrap();
    }
    let constraints: Vec<Constraint> = plain.decode(topics::CONSTRAINTS).unwrap();
    for c in &constraints {
        w.write(topics::CONSTRAINTS, c).unwrap();
    }
    for s in &stations {
        let wall = stopgo::model::LineSegment {
            alpha: 0.0,
            r: 2.0,
            covariance: [1e-6, 0.0, 0.0, 1e-6],
            misfit: Some(98.0),
            start: stopgo::model::Xy { x: 2.0, y: -1.0 },
            end: stopgo::model::Xy { x: 2.0, y: 1.0 },
            points: 100,
            first_beam: 0,
            last_beam: 99,
        };
        let features = stopgo::model::Features {
            stamp_ns: s.start_ns,
            station: s.id,
            jump_edges: Vec::new(),
            lines: vec![wall],
            corners: Vec::new(),
            poles: Vec::new(),
        };
        w.write(topics::FEATURES, &features).unwrap();
    }
    let input = dir.path().join("in.mcap");
    std::fs::write(&input, w.into_bytes().unwrap()).unwrap();
    let (output, report) = (dir.path().join("out.mcap"), dir.path().join("r.json"));
    stopgo()
        .arg("adjust")
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .arg("--report")
        .arg(&report)
        .assert()
        .success()
        .stderr(predicate::str::contains(
            "the stations come from the constraints' adjustment, not the walls': the walls do not determine every station",
        ));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(r["stations_from"], "constraints");
    assert!(
        r["walls_declined"]
            .as_str()
            .unwrap()
            .contains("see no two walls"),
        "{r}"
    );
    let strict = dir.path().join("strict.mcap");
    stopgo()
        .args(["adjust", "--model", "walls"])
        .arg(&input)
        .arg("-o")
        .arg(&strict)
        .assert()
        .code(1)
        .stderr(predicate::str::contains(
            "--model auto keeps the constraints' adjustment",
        ));
    assert!(!strict.exists());
}

#[test]
fn walls_without_features_stop_with_what_to_run_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _, _) = survey(false);
    let input = dir.path().join("in.mcap");
    std::fs::write(&input, bytes).unwrap();
    let output = dir.path().join("out.mcap");
    stopgo()
        .args(["adjust", "--walls"])
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .assert()
        .code(1)
        .stderr(
            predicate::str::contains("in.mcap").and(predicate::str::contains(
                "--walls needs the stations' line segments (/features)",
            )),
        );
    assert!(!output.exists());
}

#[test]
fn stage_names_a_constraint_to_a_missing_station() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.mcap");
    let mut w = SurveyWriter::new().unwrap();
    w.write(
        topics::STATIONS,
        &Station {
            id: 0,
            name: "S0".into(),
            start_ns: S,
            end_ns: 2 * S,
            scans_fused: 1,
            scan: None,
        },
    )
    .unwrap();
    let mut c: Constraint = SurveyFile::from_bytes("t", &tiny_survey())
        .unwrap()
        .decode(topics::CONSTRAINTS)
        .unwrap()
        .remove(0);
    c.to = 9;
    w.write(topics::CONSTRAINTS, &c).unwrap();
    std::fs::write(&input, w.into_bytes().unwrap()).unwrap();
    let out = dir.path().join("out.mcap");
    stopgo()
        .args(["adjust"])
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(1)
        .stderr(predicate::str::contains(
            "names station 9, which is not on /stations",
        ))
        // The stage names the survey the algorithm's complaint is about.
        .stderr(predicate::str::contains(format!(
            "{}: adjust: constraint",
            input.display()
        )));
    assert!(!out.exists());
}

#[test]
fn stage_holds_the_station_given_with_fix_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _, _) = survey(false);
    let input = dir.path().join("in.mcap");
    std::fs::write(&input, bytes).unwrap();
    let run = |name: &str| {
        let out = dir.path().join(name);
        stopgo()
            .args(["adjust", "--fix", "110"])
            .arg(&input)
            .arg("-o")
            .arg(&out)
            .assert()
            .success()
            .stderr(predicate::str::contains("station 110 held"));
        std::fs::read(out).unwrap()
    };
    let (a, b) = (run("a.mcap"), run("b.mcap"));
    assert_eq!(a, b, "same input, same bytes");
    // A station that is not there is the flag's fault, not the survey's.
    let out = dir.path().join("c.mcap");
    let refused = stopgo()
        .args(["adjust", "--fix", "999"])
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(1)
        .stderr(predicate::str::contains("--fix: 999: no such station"));
    let said = String::from_utf8_lossy(&refused.get_output().stderr).into_owned();
    assert!(!said.contains(&input.display().to_string()), "{said}");
    assert!(!out.exists());
    let file = SurveyFile::from_bytes("a.mcap", &a).unwrap();
    let poses: Vec<PoseRecord> = file.decode(topics::POSES).unwrap();
    let held = poses.iter().find(|p| p.station == 110).unwrap();
    assert_eq!((held.x, held.y, held.theta), (0.0, 0.0, 0.0));
    assert_eq!(held.covariance, [0.0; 9]);
    assert!(
        poses
            .iter()
            .filter(|p| p.station != 110)
            .all(|p| p.cov()[(0, 0)] > 0.0)
    );
}
