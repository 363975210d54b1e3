//! `register` on simulated surveys: errors against the truth, and honest covariances.

use crate::util::{finishes, repo, stopgo};
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::model::{Constraint, Station, pose2, wrap_angle, xyt};

/// Truth poses (x, y, heading) by station order, from `truth-poses.csv`.
fn truth(sample: &str) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(repo(&format!("sample-data/{sample}/raw/truth-poses.csv")))
        .unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split(',').skip(2).map(|v| v.parse().unwrap()).collect();
            [f[0], f[1], f[2]]
        })
        .collect()
}

/// Runs ingest → features → register on a sample's raw logs; returns the survey.
pub fn registered(ingest: &[&str]) -> SurveyFile {
    registered_with(ingest, &[])
}

/// The same with arguments for `register`.
pub fn registered_with(ingest: &[&str], register: &[&str]) -> SurveyFile {
    let dir = tempfile::tempdir().unwrap();
    let f = featured(&repo(""), dir.path(), ingest);
    let r = dir.path().join("r.mcap");
    register_file(&f, register, &r);
    SurveyFile::from_bytes("r", &std::fs::read(&r).unwrap()).unwrap()
}

/// Runs `register` with `args` on a features file; exit 0 or 3.
pub fn register_file(features: &std::path::Path, args: &[&str], out: &std::path::Path) {
    finishes(
        stopgo()
            .arg("register")
            .args(args)
            .arg(features)
            .arg("-o")
            .arg(out),
    );
}

/// Runs ingest → features on raw logs (paths relative to `cwd`) into `dir`; returns the
/// features file.
pub fn featured(
    cwd: &std::path::Path,
    dir: &std::path::Path,
    ingest: &[&str],
) -> std::path::PathBuf {
    let (s, f) = (dir.join("s.mcap"), dir.join("f.mcap"));
    stopgo()
        .current_dir(cwd)
        .arg("ingest")
        .args(ingest)
        .arg("-o")
        .arg(&s)
        .assert()
        .success();
    stopgo()
        .arg("features")
        .arg(&s)
        .arg("-o")
        .arg(&f)
        .assert()
        .success();
    f
}

/// Error of each constraint against the truth: (dx, dy, dθ) in the `from` frame, and the
/// squared Mahalanobis distance under the constraint's own information.
pub fn errors(
    c: &[Constraint],
    truth: &[[f64; 3]],
    stations: &[Station],
) -> Vec<([f64; 3], f64, bool)> {
    let index = |id: u32| stations.iter().position(|s| s.id == id).unwrap();
    c.iter()
        .map(|c| {
            let (a, b) = (truth[index(c.from)], truth[index(c.to)]);
            let t = pose2(a[0], a[1], a[2]).inverse() * pose2(b[0], b[1], b[2]);
            let [tx, ty, tt] = xyt(&t);
            let e = [c.x - tx, c.y - ty, wrap_angle(c.theta - tt)];
            // The information is of the error in the measurement's frame.
            let (s, co) = c.theta.sin_cos();
            let v = nalgebra::Vector3::new(co * e[0] + s * e[1], -s * e[0] + co * e[1], e[2]);
            let m2 = (v.transpose() * c.information_matrix() * v)[0];
            (e, m2, c.to == c.from + 1)
        })
        .collect()
}

/// `adjust` on a registered survey: every pose within its own covariance of the truth
/// (expressed in the first station's frame, the local datum), and s0 ≈ 1.
fn adjusted_poses_match_the_truth(survey: &SurveyFile, truth: &[[f64; 3]]) {
    use stopgo::model::PoseRecord;
    let dir = tempfile::tempdir().unwrap();
    let (r, a) = (dir.path().join("r.mcap"), dir.path().join("a.mcap"));
    let mut w = stopgo::io::mcap::SurveyWriter::new().unwrap();
    for m in &survey.messages {
        let c = &survey.channels[m.channel];
        let id = w.copy_channel(c).unwrap();
        w.write_raw(id, m.log_time, m.publish_time, &m.data)
            .unwrap();
    }
    std::fs::write(&r, w.into_bytes().unwrap()).unwrap();
    let report = dir.path().join("report.json");
    finishes(
        stopgo()
            .arg("adjust")
            .arg(&r)
            .arg("-o")
            .arg(&a)
            .arg("--report")
            .arg(&report),
    );
    let adjusted = SurveyFile::from_bytes("a", &std::fs::read(&a).unwrap()).unwrap();
    let poses: Vec<PoseRecord> = adjusted.decode(topics::POSES).unwrap();
    assert_eq!(poses.len(), truth.len());
    let t0 = pose2(truth[0][0], truth[0][1], truth[0][2]).inverse();
    let (mut m2_sum, mut worst) = (0.0, 0.0f64);
    let mut position_errors = Vec::new();
    for (p, t) in poses.iter().zip(truth) {
        let [tx, ty, tt] = xyt(&(t0 * pose2(t[0], t[1], t[2])));
        let e = nalgebra::Vector3::new(p.x - tx, p.y - ty, wrap_angle(p.theta - tt));
        worst = worst.max(e.xy().norm());
        position_errors.push(e.xy().norm());
        // The datum station is held: no covariance, no error.
        if let Some(inv) = p.cov().try_inverse() {
            let m2 = (e.transpose() * inv * e)[0];
            if m2 > 20.0 {
                eprintln!(
                    "  pose {} m²={m2:.0} err=({:.1} mm, {:.1} mm, {:.4}°) σ=({:.1} mm, {:.1} mm)",
                    p.station,
                    e.x * 1e3,
                    e.y * 1e3,
                    e.z.to_degrees(),
                    p.cov()[(0, 0)].sqrt() * 1e3,
                    p.cov()[(1, 1)].sqrt() * 1e3
                );
            }
            m2_sum += m2;
        }
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    eprintln!(
        "adjusted: worst position error {:.2} mm, mean Mahalanobis² {:.2} (3 expected), report s0 {}",
        worst * 1e3,
        m2_sum / (poses.len() - 1) as f64,
        report["s0"]
    );
    assert!(
        m2_sum / ((poses.len() - 1) as f64) < 6.0,
        "pose errors consistent with the covariances"
    );
    // Corridor stations whose axis the scans leave unobserved rest on odometry (with its
    // σ of centimetres); every other station is at the millimetre.
    let p95 = median_at(position_errors, 0.95);
    eprintln!("adjusted: 95 % of the stations within {:.2} mm", p95 * 1e3);
    assert!(
        p95 < 0.005,
        "95 % of the stations within 5 mm after adjustment"
    );
    assert!(worst < 0.05, "every station within 5 cm after adjustment");
}

/// The q-quantile (0.5: the median).
fn median_at(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn interior_consecutive_pairs_to_a_millimetre_with_honest_covariance() {
    let survey = registered(&["sample-data/interior/raw/laser.clf.gz"]);
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    let all: Vec<Constraint> = survey.decode(topics::CONSTRAINTS).unwrap();
    // The odometry beside the matches is an observation of its own, not a registration.
    let (odometry, constraints): (Vec<Constraint>, Vec<Constraint>) =
        all.into_iter().partition(|c| c.method == "odometry");
    // A degenerate match (the corridor) stands for its move's odometry along the axis it
    // does not observe: that move is not written again beside it.
    let carried = constraints
        .iter()
        .filter(|c| c.degenerate && c.to == c.from + 1)
        .count();
    assert!(
        odometry.len() + carried + 2 >= stations.len() - 1,
        "the odometry of every consecutive pair the match agrees with is kept: {} (and {carried} carried by degenerate matches)",
        odometry.len()
    );
    let e = errors(&constraints, &truth("interior"), &stations);
    let consecutive: Vec<_> = e.iter().filter(|x| x.2).collect();
    let pos = median_at(
        consecutive.iter().map(|x| x.0[0].hypot(x.0[1])).collect(),
        0.5,
    );
    let ang = median_at(
        consecutive
            .iter()
            .map(|x| x.0[2].abs().to_degrees())
            .collect(),
        0.5,
    );
    let m2: Vec<f64> = e.iter().map(|x| x.1).collect();
    let mean_m2 = m2.iter().sum::<f64>() / m2.len() as f64;
    let within = m2.iter().filter(|&&m| m < 11.34).count() as f64 / m2.len() as f64;
    eprintln!(
        "interior: {} constraints ({} consecutive of {}), median error {:.3} mm / {:.4}°, mean Mahalanobis² {:.2} (3 expected), {:.1} % within χ²₃(99 %)",
        e.len(),
        consecutive.len(),
        stations.len() - 1,
        pos * 1e3,
        ang,
        mean_m2,
        100.0 * within
    );
    let mut worst: Vec<_> = e.iter().zip(&constraints).collect();
    worst.sort_by(|a, b| b.0.1.total_cmp(&a.0.1));
    for (x, c) in worst
        .iter()
        .filter(|(x, _)| x.2)
        .take(6)
        .chain(worst.iter().take(6))
    {
        eprintln!(
            "  {}→{} m²={:.1} err=({:.2} mm, {:.2} mm, {:.4}°) n={} ratio={:.2} s0={:.2} rms={:.2} mm deg={}",
            c.from,
            c.to,
            x.1,
            x.0[0] * 1e3,
            x.0[1] * 1e3,
            x.0[2].to_degrees(),
            c.correspondences,
            c.inlier_ratio,
            c.s0,
            c.rms * 1e3,
            c.degenerate
        );
    }
    // Two door passages see too little of each other to register (they stay connected
    // through their neighbours' pairs); every other consecutive pair must register.
    assert!(
        consecutive.len() + 2 >= stations.len() - 1,
        "{} consecutive pairs",
        consecutive.len()
    );
    assert!(pos < 1e-3, "median position error {pos}");
    assert!(ang < 0.01, "median angle error {ang}°");
    assert!(within > 0.95, "covariances honest: {within}");
    adjusted_poses_match_the_truth(&survey, &truth("interior"));
}

/// The corrected laser pose of each station's scan in a CARMEN log.
fn log_poses(log: &str, stations: &[Station]) -> Vec<[f64; 3]> {
    let text =
        stopgo::io::text::TextFile::from_bytes(log.into(), std::fs::read(repo(log)).unwrap())
            .unwrap();
    let carmen = stopgo::io::carmen::read(log, text.lines(), &Default::default()).unwrap();
    stations
        .iter()
        .map(|s| {
            let stamp = s.scan.as_ref().unwrap().stamp_ns;
            carmen
                .scans
                .iter()
                .find(|c| c.scan.stamp_ns == stamp)
                .unwrap()
                .laser_pose
        })
        .collect()
}

/// ACES, a real log nothing was tuned on, with its corrected poses as the prior: no scan
/// constraint the network accepts is half a metre or 5° off the log. Its corridors repeat
/// every door: a correlative search run before the odometry's noise was known found the
/// next door's alias of a pair, which placed four stations one period off (2.1–3.1 m),
/// and the loop pairs registered from those poses confirmed them.
#[test]
fn aces_with_its_poses_as_prior_accepts_no_constraint_half_a_metre_off_the_log() {
    let log = "sample-data/real/carmen/aces-corrected.log.gz";
    let survey = registered_with(&["--stations", "per-scan", log], &["--range-sigma", "0.02"]);
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    assert_eq!(stations.len(), 440);
    let truth = log_poses(log, &stations);
    let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS).unwrap();
    let scans: Vec<Constraint> = constraints
        .into_iter()
        .filter(|c| c.correspondences > 0)
        .collect();
    let e = errors(&scans, &truth, &stations);
    let off: Vec<String> = scans
        .iter()
        .zip(&e)
        .filter(|(_, x)| x.0[0].hypot(x.0[1]) > 0.5 || x.0[2].abs() > 5f64.to_radians())
        .map(|(c, x)| format!("{} → {} ({:.2} m)", c.from, c.to, x.0[0].hypot(x.0[1])))
        .collect();
    assert!(
        off.is_empty(),
        "{} of {} off: {off:?}",
        off.len(),
        scans.len()
    );
}

/// The Intel Research Lab log with its poses thrown away: consecutive scans registered
/// from scratch, compared with the log's corrected poses.
#[test]
fn intel_consecutive_scans_without_prior() {
    let log = "sample-data/real/carmen/intel-corrected.log.gz";
    let survey = registered_with(
        &["--stations", "per-scan", "--ignore-odometry", log],
        &["--range-sigma", "0.01", "--pairs", "consecutive"],
    );
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    assert_eq!(stations.len(), 910);
    // The corrected poses are the laser poses of the log's FLASER lines. Four of those are
    // stamped before the one above them (file lines 5638 and 5629, …) and the stations are
    // in time order, so each station takes the pose of the scan with its stamp.
    let truth = log_poses(log, &stations);
    let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS).unwrap();
    let e: Vec<_> = errors(&constraints, &truth, &stations)
        .into_iter()
        .filter(|x| x.2)
        .collect();
    let good = e
        .iter()
        .filter(|x| x.0[0].hypot(x.0[1]) < 0.05 && x.0[2].abs() < 1f64.to_radians())
        .count();
    let pairs = stations.len() - 1;
    eprintln!(
        "intel: {} of {pairs} consecutive pairs registered, {good} within 5 cm and 1° ({:.1} % of all pairs, {:.1} % of those registered)",
        e.len(),
        100.0 * good as f64 / pairs as f64,
        100.0 * good as f64 / e.len() as f64
    );
    let quantiles = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        [0.5, 0.9, 0.95, 0.99].map(|q| v[((v.len() - 1) as f64 * q).round() as usize])
    };
    eprintln!(
        "intel: error quantiles 50/90/95/99 % of the registered pairs: position {:.1?} mm, heading {:.2?}°",
        quantiles(e.iter().map(|x| x.0[0].hypot(x.0[1]) * 1e3).collect()),
        quantiles(e.iter().map(|x| x.0[2].abs().to_degrees()).collect())
    );
    let within = |x: &[f64; 3]| x[0].hypot(x[1]) < 0.05 && x[2].abs() < 1f64.to_radians();
    let consecutive: Vec<&Constraint> = constraints.iter().filter(|c| c.to == c.from + 1).collect();
    let mut methods = std::collections::BTreeMap::new();
    for (x, c) in e.iter().zip(&consecutive) {
        let m = methods.entry(c.method.as_str()).or_insert((0, 0));
        m.0 += 1;
        m.1 += usize::from(within(&x.0));
    }
    eprintln!("intel: (registered, within) by method: {methods:?}");
    // Whose noise is it? An error n of one pose (the log's, or a scan's own distortion)
    // enters the pair before it as +n and the pair after it as −n, so the heading errors of
    // adjacent pairs correlate at ρ = −var(n) / (2·var(n) + var(m)), where m is the error
    // of each match on its own: −2ρ is the share of the pose errors in the pairs' variance.
    let heading: std::collections::BTreeMap<u32, f64> = e
        .iter()
        .zip(&consecutive)
        .filter(|(x, _)| x.0[0].hypot(x.0[1]) < 0.15 && x.0[2].abs() < 3f64.to_radians())
        .map(|(x, c)| (c.from, x.0[2]))
        .collect();
    let adjacent: Vec<(f64, f64)> = heading
        .iter()
        .filter_map(|(k, a)| Some((*a, *heading.get(&(k + 1))?)))
        .collect();
    let n = adjacent.len() as f64;
    let (ma, mb) = adjacent
        .iter()
        .fold((0.0, 0.0), |(sa, sb), (a, b)| (sa + a / n, sb + b / n));
    let mean = |f: &dyn Fn(&(f64, f64)) -> f64| adjacent.iter().map(f).sum::<f64>() / n;
    let rho = mean(&|(a, b)| (a - ma) * (b - mb))
        / (mean(&|(a, _)| (a - ma).powi(2)) * mean(&|(_, b)| (b - mb).powi(2))).sqrt();
    eprintln!(
        "intel: heading errors of adjacent pairs correlate at {rho:.2} over {} pairs: {:.0} % of their variance is per pose, {:.0} % per match",
        adjacent.len(),
        -200.0 * rho,
        100.0 + 200.0 * rho
    );
    // Standard error of ρ over ~800 pairs is ~0.035: this is far from 0.
    assert!(
        rho < -0.15,
        "the errors against the log are largely per pose, not per match: ρ = {rho:.2}"
    );
    let mut bad: Vec<_> = e
        .iter()
        .zip(&consecutive)
        .filter(|(x, _)| !within(&x.0))
        .collect();
    bad.sort_by(|a, b| b.0.1.total_cmp(&a.0.1));
    // The goal is 90 % (issue 17); this pins what the search reaches today (70.2 %) so a
    // change that loses pairs shows. Over half of the errors' variance against the log's
    // poses (median 24 mm, 0.35°) is per pose: 5 cm and 1° sit near the corrected log's
    // own noise.
    assert!(
        good * 100 >= pairs * 68,
        "{good} of {pairs} pairs within 5 cm and 1°"
    );
    for (x, c) in bad.iter().take(10) {
        eprintln!(
            "  {}→{} {} err=({:.0} mm, {:.0} mm, {:.2}°) n={} ratio={:.2} s0={:.2}",
            c.from,
            c.to,
            c.method,
            x.0[0] * 1e3,
            x.0[1] * 1e3,
            x.0[2].to_degrees(),
            c.correspondences,
            c.inlier_ratio,
            c.s0
        );
    }
}

/// The yard's raw logs: the laser and both GNSS antennas.
const YARD_LOGS: [&str; 3] = [
    "sample-data/yard/raw/laser.scip",
    "sample-data/yard/raw/gnss-scanner.nmea",
    "sample-data/yard/raw/gnss-target.nmea",
];

/// Seed 000's case through the binary: the yard's stations, turned by up to a half turn
/// between stops, registered with no prior by the global search alone.
#[test]
fn yard_without_prior_by_global_search() {
    let survey = registered_with(
        &YARD_LOGS,
        &[
            "--no-prior",
            "--method",
            "global",
            "--window",
            "8",
            "--pairs",
            "consecutive",
        ],
    );
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS).unwrap();
    let consecutive: Vec<_> = errors(&constraints, &truth("yard"), &stations)
        .into_iter()
        .zip(&constraints)
        .filter(|(e, _)| e.2)
        .collect();
    assert_eq!(
        consecutive.len(),
        stations.len() - 1,
        "every consecutive pair"
    );
    for (e, c) in consecutive {
        assert_eq!(c.method, "global+plicp");
        // The utm-30lx's σ is 30 mm: a centimetre and a tenth of a degree at most.
        assert!(
            e.0[0].hypot(e.0[1]) < 0.02 && e.0[2].abs() < 0.1f64.to_radians(),
            "{}→{}: {:?}",
            c.from,
            c.to,
            e.0
        );
    }
}

/// A search window that is no window, or one the search cannot cover, is refused by name.
#[test]
fn register_refuses_an_empty_or_endless_search_window() {
    // Not a positive finite number: a usage error (2); finite but endless: the search's.
    for (flag, value, code, says) in [
        ("--window", "0", 2, "expected a finite number > 0"),
        ("--window", "inf", 2, "expected a finite number > 0"),
        ("--window", "1e12", 1, "global search:"),
        ("--window-angle", "-5", 2, "expected a finite number > 0"),
        ("--window-angle", "NaN", 2, "expected a finite number > 0"),
    ] {
        stopgo()
            .args([
                "register",
                &format!("{flag}={value}"),
                "in.mcap",
                "-o",
                "out.mcap",
            ])
            .assert()
            .code(code)
            .stderr(predicates::str::contains(says))
            .stderr(predicates::str::contains(flag));
    }
}

/// Pairs are matched in parallel and the search itself is parallel: the constraints must
/// not depend on how many threads did the work.
#[test]
fn register_output_is_byte_identical_on_any_number_of_threads() {
    let dir = tempfile::tempdir().unwrap();
    let f = featured(&repo(""), dir.path(), &YARD_LOGS);
    let run = |threads: &str, method: &str| {
        let out = dir.path().join(format!("r-{threads}-{method}.mcap"));
        finishes(
            stopgo()
                .args(["--threads", threads, "register", "--method", method])
                .arg(&f)
                .arg("-o")
                .arg(&out),
        );
        std::fs::read(&out).unwrap()
    };
    for method in ["auto", "global"] {
        assert_eq!(run("1", method), run("2", method), "--method {method}");
    }
}

/// `--g2o` writes the constraints on their own: every constraint an edge with its
/// measurement and information, a vertex per station chained along them, the first
/// station fixed; the graph adjusts where the survey does.
#[test]
fn constraints_export_on_their_own_as_a_g2o_graph() {
    let dir = tempfile::tempdir().unwrap();
    let f = featured(&repo(""), dir.path(), &YARD_LOGS);
    let (c, g) = (dir.path().join("c.mcap"), dir.path().join("c.g2o"));
    register_file(&f, &["--g2o", g.to_str().unwrap()], &c);
    let survey = SurveyFile::from_bytes("c", &std::fs::read(&c).unwrap()).unwrap();
    let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS).unwrap();
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    let graph =
        stopgo::io::g2o::Graph::parse("c.g2o", &std::fs::read_to_string(&g).unwrap()).unwrap();
    assert_eq!(graph.vertices.len(), stations.len());
    assert_eq!(graph.edges.len(), constraints.len());
    assert_eq!(graph.fixed, vec![u64::from(stations[0].id)]);
    for (e, c) in graph.edges.iter().zip(&constraints) {
        assert_eq!((e.from, e.to), (u64::from(c.from), u64::from(c.to)));
        assert_eq!(e.measured, [c.x, c.y, c.theta]);
        let i = c.information_matrix();
        assert_eq!(e.information[1], i[(0, 1)]);
        assert_eq!(e.information[5], i[(2, 2)]);
    }
    // Chained, not adjusted: the first edge out of the fixed station holds exactly.
    let e = &graph.edges[0];
    let v = |id: u64| graph.vertices.iter().find(|v| v.0 == id).unwrap().1;
    assert_eq!(
        e.from, graph.fixed[0],
        "the first constraint leaves the first station"
    );
    let [x, y, t] = v(e.to);
    assert!((x - e.measured[0]).abs() < 1e-9 && (y - e.measured[1]).abs() < 1e-9);
    assert!(wrap_angle(t - e.measured[2]).abs() < 1e-9);
    let adjusted = dir.path().join("a.g2o");
    stopgo()
        .arg("adjust")
        .arg("--g2o")
        .arg(&g)
        .arg("--out-g2o")
        .arg(&adjusted)
        .assert()
        .success();
}
