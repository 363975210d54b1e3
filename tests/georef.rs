//! `stopgo georef`: PROJ against published values, honest station means, the ground-to-grid
//! correction, rejected epochs, the yard end to end, and the arm study (ignored; `make
//! arm-study`).

use crate::util::{repo, stopgo, validate_file};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use stopgo::algo::adjust::stats::chi2_quantile;
use stopgo::algo::georef::mean::{self, Epoch, MeanParams};
use stopgo::algo::georef::{self, Input, Instruments, Params, utm_zone_crs};
use stopgo::algo::simulate::gnss::{ErrorProcess, GnssModel};
use stopgo::geo::Projection;
use stopgo::io::mcap::{SurveyFile, SurveyWriter, topics};
use stopgo::model::*;

/// PROJ's own documentation of `proj -S` and `kp --factors` (docs/source/apps/proj.rst,
/// "echo 12 55 | proj -S +proj=utm +ellps=GRS80 +zone=32"): 12° E 55° N on GRS80 in UTM
/// zone 32 is E 691875.63214, N 6098907.82501, point scale 1.0000516809 and meridian
/// convergence 2.45820°.
#[test]
fn utm_matches_proj_published_example() {
    let p = Projection::new("+proj=utm +ellps=GRS80 +zone=32").unwrap();
    let (x, y) = p.to_projected(55.0, 12.0).unwrap();
    assert!((x - 691_875.632_14).abs() < 1e-3, "E = {x}");
    assert!((y - 6_098_907.825_01).abs() < 1e-3, "N = {y}");
    let (k, gamma) = p.factors(x, y).unwrap();
    // Finite differences of the projection: 2e-9 (2 µm per km) is their resolution.
    assert!((k - 1.000_051_680_9).abs() < 5e-9, "k = {k}");
    assert!((gamma.to_degrees() - 2.458_20).abs() < 1e-5, "γ = {gamma}");
}

/// The report's header names a CRS by PROJ's name and its datum, not by its code alone.
#[test]
fn a_crs_is_described_by_name_and_datum() {
    let d = stopgo::geo::describe("EPSG:32633").unwrap();
    assert!(
        d.starts_with("WGS 84 / UTM zone 33N (EPSG:32633)") && d.contains("WGS_1984"),
        "{d}"
    );
    let d = stopgo::geo::describe("EPSG:6707").unwrap();
    assert!(
        d.contains("RDN2008 / UTM zone 32N") && d.contains("Rete_Dinamica"),
        "{d}"
    );
    assert!(stopgo::geo::describe("EPSG:999999").is_none());
}

#[test]
fn projections_round_trip_in_national_grids() {
    // WGS 84 / UTM 33N, RDN2008 / UTM 33N, ETRS89 / UTM 33N, Monte Mario / Italy zone 2
    // (Gauss-Boaga, with a datum shift on the way).
    for crs in ["EPSG:32633", "EPSG:6708", "EPSG:25833", "EPSG:3004"] {
        let p = Projection::new(crs).unwrap();
        for (lat, lon) in [(38.1210, 15.6657), (38.0, 15.0), (37.5, 14.2), (41.9, 12.5)] {
            let (x, y) = p.to_projected(lat, lon).unwrap();
            let (lat2, lon2) = p.to_geographic(x, y).unwrap();
            let (x2, y2) = p.to_projected(lat2, lon2).unwrap();
            // 1e-8° ≈ 1 mm: the inverse of a datum shift is PROJ's approximation of it.
            let (dlat, dlon) = ((lat2 - lat).abs(), (lon2 - lon).abs());
            assert!(dlat < 1e-8 && dlon < 1e-8, "{crs}: {dlat:e} {dlon:e}");
            assert!((x2 - x).abs() < 1e-3 && (y2 - y).abs() < 1e-3, "{crs}");
        }
    }
    assert_eq!(utm_zone_crs(38.121, 15.6657), "EPSG:32633");
    assert_eq!(utm_zone_crs(-33.92, 18.42), "EPSG:32734");
    assert_eq!(utm_zone_crs(51.5, -0.12), "EPSG:32630");
}

/// Over many rests of the simulator's own receiver model (Gauss-Markov, τ = 30 s), the
/// error of each mean normalised by its covariance is χ²(2): the sum over 400 stations
/// lies inside χ²(800)'s 99 % interval. σ/√n of the same epochs would be far outside.
#[test]
fn station_means_are_chi2_consistent_for_correlated_epochs() {
    let model = GnssModel::preset("rtk-fixed").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let (stations, epochs) = (400, 120);
    let (mut honest, mut naive) = (0.0, 0.0);
    for _ in 0..stations {
        let mut process = ErrorProcess::new();
        let series: Vec<Epoch<2>> = (0..epochs)
            .map(|i| {
                let e = process.next(&model, 1.0, &mut rng);
                Epoch {
                    stamp_ns: i as u64 * 1_000_000_000,
                    value: [e.enu[0], e.enu[1]],
                    sigma: [e.reported_sigma_h; 2],
                    correlation: 0.0,
                    quality: 4,
                }
            })
            .collect();
        let m = mean::mean(&series, &MeanParams::default()).unwrap();
        honest += m.value[0].powi(2) / m.covariance[0] + m.value[1].powi(2) / m.covariance[3];
        let v = model.sigma_h.powi(2) / m.used as f64;
        naive += (m.value[0].powi(2) + m.value[1].powi(2)) / v;
    }
    let dof = 2.0 * stations as f64;
    let (lo, hi) = (chi2_quantile(0.005, dof), chi2_quantile(0.995, dof));
    assert!(
        honest > lo && honest < hi,
        "Σ NEES = {honest}, 99 % in [{lo}, {hi}]"
    );
    assert!(naive > 5.0 * hi, "σ/√n would pass: {naive}");
}

const SECOND: u64 = 1_000_000_000;

/// A 200 m straight survey at the yard's latitude, 58 km east of the central meridian:
/// 11 stations 20 m apart, constraints in ground metres, two antennas on a 3 m arm and HDT
/// true headings, all from the exact truth plus white noise.
struct Line {
    truth: Vec<[f64; 3]>,
    stations: Vec<Station>,
    constraints: Vec<Constraint>,
    fixes: Vec<GnssFix>,
    headings: Vec<GnssHeading>,
    instruments: Instruments,
}

fn line_survey(seed: u64) -> Line {
    let proj = Projection::new("EPSG:32633").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = |s: f64| Normal::new(0.0, s).unwrap();
    let dir: f64 = 0.5;
    let truth: Vec<[f64; 3]> = (0..11)
        .map(|i| {
            let d = 20.0 * f64::from(i);
            [558_300.0 + d * dir.cos(), 4_219_400.0 + d * dir.sin(), dir]
        })
        .collect();
    let instruments = Instruments {
        antennas: [("scanner", [0.0, 0.0, 0.25]), ("target", [3.0, 0.0, 0.25])]
            .into_iter()
            .map(|(n, l)| (n.to_string(), l))
            .collect(),
    };
    let mut stations = Vec::new();
    let mut fixes = Vec::new();
    let mut headings = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        let start = (1_000 + 100 * i as u64) * SECOND;
        stations.push(Station {
            id: i as u32,
            name: format!("S{}", i + 1),
            start_ns: start,
            end_ns: start + 59 * SECOND,
            scans_fused: 1,
            scan: None,
        });
        let (k, gamma) = proj.factors(t[0], t[1]).unwrap();
        let pose = pose2(t[0], t[1], t[2]);
        for e in 0..60 {
            let stamp = start + e * SECOND;
            for (name, l) in &instruments.antennas {
                let p = pose * nalgebra::Point2::new(k * l[0], k * l[1]);
                let (lat, lon) = proj
                    .to_geographic(
                        p.x + noise(0.01).sample(&mut rng),
                        p.y + noise(0.01).sample(&mut rng),
                    )
                    .unwrap();
                fixes.push(GnssFix {
                    stamp_ns: stamp,
                    antenna: name.clone(),
                    latitude: lat,
                    longitude: lon,
                    altitude: 71.25,
                    position_covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 4e-4],
                    position_covariance_type: gnss::covariance_type::DIAGONAL_KNOWN,
                    quality: FixQuality::RtkFixed,
                    satellites: 18,
                    hdop: Some(0.7),
                    sentence: String::new(),
                });
            }
            let azimuth = std::f64::consts::FRAC_PI_2 - t[2] + gamma;
            headings.push(GnssHeading {
                stamp_ns: stamp,
                antenna: "scanner".into(),
                heading_deg: (azimuth.to_degrees() + noise(0.1).sample(&mut rng)).rem_euclid(360.0),
                sigma_deg: None,
                sentence: "HDT".into(),
            });
        }
    }
    let constraints = truth
        .windows(2)
        .enumerate()
        .map(|(i, w)| {
            let (k, _) = proj
                .factors(0.5 * (w[0][0] + w[1][0]), 0.5 * (w[0][1] + w[1][1]))
                .unwrap();
            let rel = pose2(w[0][0], w[0][1], w[0][2]).inverse() * pose2(w[1][0], w[1][1], w[1][2]);
            let r = xyt(&rel);
            Constraint {
                stamp_ns: stations[i + 1].start_ns,
                from: i as u32,
                to: i as u32 + 1,
                x: r[0] / k + noise(0.002).sample(&mut rng),
                y: r[1] / k + noise(0.002).sample(&mut rng),
                theta: r[2] + noise(2e-4).sample(&mut rng),
                information: [2.5e5, 0.0, 0.0, 0.0, 2.5e5, 0.0, 0.0, 0.0, 2.5e7],
                method: "truth".into(),
                iterations: 0,
                inlier_ratio: 1.0,
                rms: 0.0,
                s0: 1.0,
                correspondences: 0,
                degenerate: false,
            }
        })
        .collect();
    Line {
        truth,
        stations,
        constraints,
        fixes,
        headings,
        instruments,
    }
}

/// The global test of a georeferencing's joint adjustment.
fn joint_global_test(o: &georef::Outcome) -> stopgo::algo::adjust::GlobalTest {
    o.joint
        .as_ref()
        .unwrap()
        .adjustment
        .global_test
        .clone()
        .unwrap()
}

fn run_line(line: &Line, ground_to_grid: bool) -> georef::Outcome {
    let mut params = Params {
        crs: "auto".into(),
        instruments: line.instruments.clone(),
        ground_to_grid,
        ..Params::default()
    };
    params.positions.correlation_s = 0.0;
    params.adjust.snooping = false;
    let input = Input {
        stations: &line.stations,
        constraints: &line.constraints,
        local: &[],
        fixes: &line.fixes,
        headings: &line.headings,
        scans: &[],
        features: &[],
    };
    georef::georef(&input, &params).unwrap()
}

/// The factor at the yard is 0.99963 (−37 cm/km) and γ = 0.41°: with both applied the
/// 200 m survey passes the global test and every station's error is inside 3.5 σ of its
/// covariance (χ²(3) at 0.99: 11.3); taking ground for grid distances and true for grid
/// headings fails the global test and puts stations outside their budget.
#[test]
fn scale_factor_and_convergence_put_a_200_m_survey_on_the_grid() {
    let line = line_survey(3);
    let o = run_line(&line, true);
    assert_eq!(o.crs, "EPSG:32633");
    assert!(
        (o.scale_factor - 0.99963).abs() < 2e-5,
        "k = {}",
        o.scale_factor
    );
    let test = joint_global_test(&o);
    assert!(test.passed, "{test:?}");
    for (p, t) in o.poses.iter().zip(&line.truth) {
        let e = nalgebra::Vector3::new(p.x - t[0], p.y - t[1], wrap_angle(p.theta - t[2]));
        let nees = e.dot(&(p.cov().try_inverse().unwrap() * e));
        assert!(nees < 11.3, "{}: error {e:?}, NEES {nees}", p.name);
    }
    let wrong = run_line(&line, false);
    let test = joint_global_test(&wrong);
    assert!(!test.passed, "uncorrected passes: {test:?}");
    let worst = wrong
        .poses
        .iter()
        .zip(&line.truth)
        .map(|(p, t)| {
            let e = nalgebra::Vector3::new(p.x - t[0], p.y - t[1], wrap_angle(p.theta - t[2]));
            e.dot(&(p.cov().try_inverse().unwrap() * e))
        })
        .fold(0.0, f64::max);
    assert!(
        worst > 11.3,
        "uncorrected stations within their budget: NEES {worst}"
    );
}

/// Runs the real binary; returns its stderr and exit code.
fn run(args: &[&str]) -> (String, i32) {
    let out = stopgo().args(args).output().unwrap();
    (
        String::from_utf8_lossy(&out.stderr).into_owned(),
        out.status.code().unwrap_or(-1),
    )
}

/// Runs a copy of the binary (a long study must not see it rebuilt under its feet).
fn run_copy(bin: &std::path::Path, args: &[&str]) -> (String, i32) {
    let out = std::process::Command::new(bin).args(args).output().unwrap();
    (
        String::from_utf8_lossy(&out.stderr).into_owned(),
        out.status.code().unwrap_or(-1),
    )
}

fn truth_poses(path: &std::path::Path) -> Vec<(String, [f64; 3])> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let n = |k: usize| f[k].parse::<f64>().unwrap();
            (f[0].to_string(), [n(2), n(3), n(4)])
        })
        .collect()
}

/// The largest position (m) and heading (rad) error of `poses` against the truth.
fn worst_error(poses: &[PoseRecord], truth: &[(String, [f64; 3])]) -> (f64, f64) {
    let mut worst = (0.0f64, 0.0f64);
    for p in poses {
        let t = &truth.iter().find(|t| t.0 == p.name).unwrap().1;
        worst.0 = worst.0.max((p.x - t[0]).hypot(p.y - t[1]));
        worst.1 = worst.1.max(wrap_angle(p.theta - t[2]).abs());
    }
    worst
}

/// A file of the yard sample, as an argument.
fn yard(n: &str) -> String {
    repo(&format!("sample-data/yard/{n}"))
        .to_string_lossy()
        .into_owned()
}

const LEVERS: [&str; 4] = [
    "--antenna",
    "scanner=0,0,0.25",
    "--antenna",
    "target=3,0,0.25",
];

/// Every observation of a georef report's joint adjustment is named by its stations and
/// kind, and every station is in its table with σ and a 95 % ellipse.
fn assert_traceable(report: &str, poses: usize) {
    let text = std::fs::read_to_string(report).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let observations = v["joint"]["adjustment"]["observations"].as_array().unwrap();
    assert!(!observations.is_empty());
    let mut kinds = std::collections::BTreeSet::new();
    for ob in observations {
        let kind = ob["kind"].as_str().unwrap();
        kinds.insert(kind.to_string());
        match kind {
            "constraint" => assert!(ob["from"].is_u64() && ob["to"].is_u64(), "{ob}"),
            "antenna" | "heading" => {
                assert!(ob["station"].is_u64() && ob["antenna"].is_string(), "{ob}")
            }
            "antenna_link" => assert!(
                ob["from"].is_u64() && ob["to"].is_u64() && ob["antenna"].is_string(),
                "{ob}"
            ),
            other => panic!("observation of kind {other}"),
        }
    }
    // Each antenna's rests are one series: linked from station to station.
    assert!(
        ["constraint", "antenna", "antenna_link"]
            .iter()
            .all(|k| kinds.contains(*k)),
        "{kinds:?}"
    );
    assert!(v["joint"]["adjustment"].get("poses").is_none());
    let stations = v["stations"].as_array().unwrap();
    assert_eq!(stations.len(), poses);
    for s in stations {
        let (sx, a) = (
            s["sigma_x_m"].as_f64().unwrap(),
            s["ellipse_95"]["semi_major_m"].as_f64().unwrap(),
        );
        // The 95 % semi-major axis is √5.99 σ along its direction, so at least 2.4 σx.
        assert!(sx > 0.0 && a >= 2.44 * sx, "{s}");
        // Its own antennas control a station; the local network may control others.
        if !s["gnss_antennas"].as_array().unwrap().is_empty() {
            assert_eq!(s["controlled"], true, "{s}");
        }
    }
}

/// The commands from the yard's raw logs (`raw`) to its local adjustment, `a.mcap` in
/// `out`.
fn to_adjusted(raw: &dyn Fn(&str) -> String, out: &dyn Fn(&str) -> String) -> Vec<Vec<String>> {
    let step = |a: &[&str]| a.iter().map(|s| s.to_string()).collect();
    vec![
        step(&[
            "ingest",
            &raw("laser.scip"),
            &raw("gnss-scanner.nmea"),
            &raw("gnss-target.nmea"),
            "-o",
            &out("s.mcap"),
        ]),
        step(&["features", &out("s.mcap"), "-o", &out("f.mcap")]),
        step(&["register", &out("f.mcap"), "-o", &out("r.mcap")]),
        step(&["adjust", &out("r.mcap"), "-o", &out("a.mcap")]),
    ]
}

/// Every pose of the yard within 3 cm and 0.1° of the truth: more than 4σ of the worst
/// station's error budget (2–7 mm and 0.01–0.04°, 1σ, from the covariances).
fn assert_on_the_yard_truth(poses: &[PoseRecord], model: &str) {
    let (dp, dt) = worst_error(
        poses,
        &truth_poses(&repo("sample-data/yard/raw/truth-poses.csv")),
    );
    assert!(
        dp < 0.03 && dt < 0.1f64.to_radians(),
        "{model}: worst {dp} m, {}°",
        dt.to_degrees()
    );
}

/// `georef` with `args` and the yard's lever arms, which must succeed (exit 0 or 3): its
/// stderr and the `/poses` it wrote to `output`, the file validated against the schemas.
fn georef_poses(args: &[&str], output: &str) -> (String, Vec<PoseRecord>) {
    let mut args = args.to_vec();
    args.extend(LEVERS);
    let (err, code) = run(&args);
    assert!(code == 0 || code == 3, "{err}");
    let file = SurveyFile::from_bytes(output, &std::fs::read(output).unwrap()).unwrap();
    validate_file(&file);
    (err, file.decode(topics::POSES).unwrap())
}

/// `georef --walls` on the adjusted yard `adjusted`: the stations' segments observe the
/// faces instead of the scan constraints. Its poses are the report's and the file's, its
/// antennas and headings are named in its statistics, and it lands on the truth as the
/// constraints' joint adjustment (`constraints`) does: both are held by the same
/// antennas (20 seeds: position RMS 1.1–4.9 mm either way, `make georef-stats`).
fn walls_land_where_the_constraints_do(
    adjusted: &str,
    constraints: &[PoseRecord],
    p: &dyn Fn(&str) -> String,
) {
    let (g, report) = (p("gw.mcap"), p("walls.json"));
    let (err, poses) = georef_poses(
        &["georef", "--walls", adjusted, "-o", &g, "--report", &report],
        &g,
    );
    assert!(err.contains("georef --walls:"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(v["joint"]["stations_from"], "walls");
    let walls = &v["joint"]["walls"];
    assert!(walls["global_test"]["dof"].as_u64() > Some(50), "{walls}");
    let observations = walls["observations"].as_array().unwrap();
    // Two antennas and a heading at each of the 7 stations, and each antenna's 6 links
    // from station to station; no scan constraint.
    assert_eq!(observations.len(), 33);
    assert!(observations.iter().all(|o| match o["kind"].as_str() {
        Some("antenna" | "heading") => o["station"].is_u64(),
        Some("antenna_link") => o["from"].is_u64() && o["to"].is_u64(),
        _ => false,
    }));
    assert!(!walls["segments"].as_array().unwrap().is_empty());
    for (row, pose) in v["stations"].as_array().unwrap().iter().zip(&poses) {
        assert_eq!(row["x_m"].as_f64(), Some(pose.x));
    }
    assert_on_the_yard_truth(&poses, "walls");
    for (w, c) in poses.iter().zip(constraints) {
        let apart = (w.x - c.x).hypot(w.y - c.y);
        let sigma = (w.covariance[0] + w.covariance[4]).sqrt();
        assert!(
            apart < 3.0 * sigma,
            "{}: walls and constraints {apart} m apart, σ {sigma}",
            w.name
        );
    }
    // Registered straight from the ingested survey, it has no segments: an error naming
    // the file and what to run, and no output.
    let (r, a) = (p("r-raw.mcap"), p("a-raw.mcap"));
    assert_eq!(run(&["register", &p("s.mcap"), "-o", &r]).1, 0);
    assert_eq!(run(&["adjust", &r, "-o", &a]).1, 0);
    let none = p("none.mcap");
    let mut args = vec!["georef", "--walls", &a, "-o", &none];
    args.extend(LEVERS);
    let (err, code) = run(&args);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&a)
            && err.contains("georef: --walls needs")
            && err.contains("run `stopgo features` before `register`"),
        "{err}"
    );
    assert!(!std::path::Path::new(&none).exists());
}

/// A local adjustment that fell into blocks is georeferenced, each block carried into the
/// grid by its own antennas: the yard registered, its constraints between its first
/// three stations and the other four dropped, adjusted in two frames, then georeferenced
/// onto the truth with each station's block kept.
#[test]
fn a_survey_in_blocks_is_held_by_each_blocks_antennas() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    for args in &to_adjusted(&|n| yard(&format!("raw/{n}")), &p)[..3] {
        let (err, code) = run(&args.iter().map(|s| &**s).collect::<Vec<_>>());
        assert_eq!(code, 0, "{args:?}: {err}");
    }
    let registered =
        SurveyFile::from_bytes("r.mcap", &std::fs::read(p("r.mcap")).unwrap()).unwrap();
    let stations: Vec<Station> = registered.decode(topics::STATIONS).unwrap();
    let first: Vec<u32> = stations.iter().take(3).map(|s| s.id).collect();
    let mut w = SurveyWriter::new().unwrap();
    for s in &stations {
        w.write(topics::STATIONS, s).unwrap();
    }
    let constraints: Vec<Constraint> = registered.decode(topics::CONSTRAINTS).unwrap();
    let within = |c: &&Constraint| first.contains(&c.from) == first.contains(&c.to);
    let kept: Vec<&Constraint> = constraints.iter().filter(within).collect();
    assert!(kept.len() < constraints.len() && kept.len() >= 4);
    for c in kept {
        w.write(topics::CONSTRAINTS, c).unwrap();
    }
    let scans: Vec<ScanCovariance> = registered.decode(topics::SCAN_COVARIANCE).unwrap();
    for s in &scans {
        w.write(topics::SCAN_COVARIANCE, s).unwrap();
    }
    for (antenna, fixes) in registered.gnss().unwrap() {
        for f in &fixes {
            w.write(&topics::gnss(&antenna), f).unwrap();
        }
        let headings: Vec<GnssHeading> =
            registered.decode(&topics::gnss_heading(&antenna)).unwrap();
        for h in &headings {
            w.write(&topics::gnss_heading(&antenna), h).unwrap();
        }
    }
    std::fs::write(p("split.mcap"), w.into_bytes().unwrap()).unwrap();
    let (err, code) = run(&["adjust", &p("split.mcap"), "-o", &p("a.mcap")]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("2 blocks"), "{err}");
    let adjusted = SurveyFile::from_bytes("a.mcap", &std::fs::read(p("a.mcap")).unwrap()).unwrap();
    let local: Vec<PoseRecord> = adjusted.decode(topics::POSES).unwrap();
    assert!(
        local.iter().any(|l| l.frame_id == "local-block-1"),
        "{local:?}"
    );

    let (a, g, report) = (p("a.mcap"), p("g.mcap"), p("g.json"));
    let (err, poses) = georef_poses(&["georef", &a, "-o", &g, "--report", &report], &g);
    assert!(err.contains("in 2 blocks (local, local-block-1)"), "{err}");
    assert_eq!(poses.len(), 7);
    assert!(poses.iter().all(|q| q.frame_id == "EPSG:32633"));
    assert_on_the_yard_truth(&poses, "blocks");
    for q in &poses {
        let l = local.iter().find(|l| l.station == q.station).unwrap();
        assert_eq!(q.block, l.block, "{}", q.name);
    }
    assert!(poses.iter().any(|q| q.block == 1));
}

/// The full chain on the yard sample lands on the truth, with the constraints and with
/// the walls as unknowns.
#[test]
fn yard_end_to_end_lands_on_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    for args in to_adjusted(&|n| yard(&format!("raw/{n}")), &p) {
        let (err, code) = run(&args.iter().map(|s| &**s).collect::<Vec<_>>());
        assert_eq!(code, 0, "{args:?}: {err}");
    }
    let (a, g) = (p("a.mcap"), p("g.mcap"));
    let report = p("report.json");
    let mut args = vec!["georef", &a, "-o", &g, "-v", "--report", &report];
    args.extend(LEVERS);
    let (err, code) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert_traceable(&report, 7);
    assert!(err.contains("georef residuals (joint adjustment)"), "{err}");
    let file = SurveyFile::from_bytes("g.mcap", &std::fs::read(p("g.mcap")).unwrap()).unwrap();
    validate_file(&file);
    assert_eq!(file.crs().as_deref(), Some("EPSG:32633"));
    let poses: Vec<PoseRecord> = file.decode(topics::POSES).unwrap();
    assert_eq!(poses.len(), 7);
    assert!(poses.iter().all(|p| p.frame_id == "EPSG:32633"));
    assert_on_the_yard_truth(&poses, "constraints");
    walls_land_where_the_constraints_do(&a, &poses, &p);
    // The poles fused from every station that saw them stand where the world's trees are,
    // with their radii; a DXF draws them as circles. (The lamp post, 6 cm, is too thin
    // for the scanner's beams to fit an arc to.)
    let poles = p("poles.geojson");
    let (err, code) = run(&[
        "export",
        &g,
        "--layer",
        "poles",
        "--projected",
        "-o",
        &poles,
    ]);
    assert_eq!(code, 0, "{err}");
    let read = |path: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let found = read(&poles);
    let found = found["features"].as_array().unwrap();
    let world = read(&yard("world.geojson"));
    let trees: Vec<&serde_json::Value> = world["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| {
            f["geometry"]["type"] == "Point" && f["properties"]["radius"].as_f64() >= Some(0.1)
        })
        .collect();
    assert_eq!(found.len(), trees.len(), "{found:?}");
    for tree in trees {
        let at =
            |f: &serde_json::Value, k: usize| f["geometry"]["coordinates"][k].as_f64().unwrap();
        let pole = found
            .iter()
            .min_by(|a, b| {
                let d =
                    |f: &serde_json::Value| (at(f, 0) - at(tree, 0)).hypot(at(f, 1) - at(tree, 1));
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        let off = (at(pole, 0) - at(tree, 0)).hypot(at(pole, 1) - at(tree, 1));
        let radius = pole["properties"]["radius"].as_f64().unwrap();
        let truth = tree["properties"]["radius"].as_f64().unwrap();
        assert!(
            off < 0.02 && (radius - truth).abs() < 0.01,
            "{pole} for {tree}"
        );
    }
    let plan = p("plan.dxf");
    let (err, code) = run(&["export", &g, "--layer", "walls,poles", "-o", &plan]);
    assert_eq!(code, 0, "{err}");
    let dxf = std::fs::read_to_string(&plan).unwrap();
    assert_eq!(dxf.matches("\r\nCIRCLE\r\n").count(), found.len());
    // A missing instrument file is named; the instruments given are in the metadata.
    let (err, code) = run(&[
        "georef",
        &p("a.mcap"),
        "-o",
        &p("g2.mcap"),
        "--instruments",
        &p("none.json"),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("none.json"), "{err}");
    let meta = file.survey_metadata();
    let instruments: Instruments = serde_json::from_str(&meta["instruments"]).unwrap();
    assert_eq!(instruments.antennas["target"], [3.0, 0.0, 0.25]);
}

#[test]
fn an_antenna_without_a_lever_arm_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let survey = dir.path().join("s.mcap");
    std::fs::write(&survey, crate::util::tiny_survey()).unwrap();
    let s = survey.to_string_lossy();
    let out = dir.path().join("g.mcap");
    let (err, code) = run(&[
        "georef",
        &s,
        "-o",
        &out.to_string_lossy(),
        "--antenna",
        "scanner=0,0,0.25",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&format!("{s}: georef: antenna `target`")) && err.contains("no lever arm"),
        "{err}"
    );
    assert!(!out.exists());
}

/// Float and multipath epochs from `simulate --float-prob --outlier-prob` are left out of
/// the means, named in the report, and the stations still land within 3 cm.
#[test]
fn float_and_multipath_epochs_are_rejected_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let sim = [
        "simulate",
        "--world",
        &yard("world.geojson"),
        "--stations",
        &yard("stations.csv"),
        "--laser",
        "utm-30lx",
        "--gnss",
        "rtk-fixed",
        "--arm",
        "3",
        "--heading",
        "--ground-height",
        "71",
        "--seed",
        "11",
        "--float-prob",
        "0.03",
        "--outlier-prob",
        "0.03",
        "-o",
        &p("raw"),
    ];
    let (err, code) = run(&sim);
    assert_eq!(code, 0, "{err}");
    let raw = |n: &str| format!("{}/{n}", p("raw"));
    let (err, code) = run(&[
        "ingest",
        &raw("laser.scip"),
        &raw("gnss-scanner.nmea"),
        &raw("gnss-target.nmea"),
        "-o",
        &p("s.mcap"),
    ]);
    assert_eq!(code, 0, "{err}");
    let (s, g) = (p("s.mcap"), p("g.mcap"));
    let mut args = vec!["georef", &s, "-o", &g];
    args.extend(LEVERS);
    let report = p("report.json");
    args.extend(["--report", &report]);
    let (err, code) = run(&args);
    assert!(code == 0 || code == 3, "{err}");
    assert!(
        err.contains("of lower fix quality") && err.contains("outliers"),
        "{err}"
    );
    let o: georef::Outcome =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let reasons: Vec<mean::Reason> = o
        .positions
        .iter()
        .flat_map(|m| m.rejected.iter().map(|r| r.reason))
        .collect();
    assert!(reasons.contains(&mean::Reason::Quality) && reasons.contains(&mean::Reason::Outlier));
    // Every float epoch during a rest is among the rejected.
    let file = SurveyFile::from_bytes("s.mcap", &std::fs::read(p("s.mcap")).unwrap()).unwrap();
    let stations: Vec<Station> = file.decode(topics::STATIONS).unwrap();
    for (antenna, fixes) in file.gnss().unwrap() {
        for f in fixes.iter().filter(|f| f.quality == FixQuality::RtkFloat) {
            let Some(s) = stations.iter().find(|s| s.contains(f.stamp_ns)) else {
                continue;
            };
            let m = o
                .positions
                .iter()
                .find(|m| m.station == s.id && m.antenna == antenna)
                .unwrap();
            assert!(
                m.rejected.iter().any(|r| r.stamp_ns == f.stamp_ns),
                "float epoch {} kept",
                f.stamp_ns
            );
        }
    }
    let (dp, _) = worst_error(
        &o.poses,
        &truth_poses(std::path::Path::new(&raw("truth-poses.csv"))),
    );
    assert!(dp < 0.03, "worst {dp} m");
}

/// Seed 000, Fig. 17: "deviations average positioning" by arm length.
const SEED_000: [(f64, &str); 5] = [
    (3.0, "11 %"),
    (2.0, "19 %"),
    (1.5, "37 %"),
    (1.0, "> 65 %, only occasionally"),
    (0.5, "not determined"),
];

/// A study's set-up: its number of seeds (from `variable`, else `default`), a scratch
/// directory and a copy of the binary in it (a long study must not see it rebuilt under
/// its feet).
fn study(variable: &str, default: u64) -> (u64, tempfile::TempDir, std::path::PathBuf) {
    let seeds = std::env::var(variable)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default);
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("stopgo");
    std::fs::copy(assert_cmd::cargo::cargo_bin("stopgo"), &bin).unwrap();
    (seeds, dir, bin)
}

/// The arm study (`make arm-study`): the yard for each arm length and several seeds,
/// RMS over stations and seeds of the heading and position error of (i) the arm alone
/// (scanner antenna + direction to the target antenna, station by station), (ii) the
/// joint adjustment (constraints + both antennas), (iii) the joint adjustment with HDT
/// headings; a Markdown table on stdout.
#[test]
#[ignore = "a study, not a test: make arm-study"]
fn arm_study() {
    let (seeds, dir, bin) = study("ARM_STUDY_SEEDS", 10);
    let (world, stations) = (yard("world.geojson"), yard("stations.csv"));
    println!(
        "| arm | seed 000 (Fig. 17) | arm alone: heading RMS | arm alone: position RMS | joint: heading RMS | joint: position RMS | joint + HDT: heading RMS | joint + HDT: position RMS | determined (local adjustment connected) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (arm, paper) in SEED_000 {
        let mut sums = [0.0f64; 6];
        let mut counts = [0usize; 3];
        let mut runs = 0;
        let mut determined = 0;
        let mut locally_adjusted = 0;
        for seed in 1..=seeds {
            for heading in [false, true] {
                let d = dir.path().join(format!("{arm}-{seed}-{heading}"));
                let p = |n: &str| d.join(n).to_string_lossy().into_owned();
                let arm_s = arm.to_string();
                let out = d.to_string_lossy().into_owned();
                let seed_s = seed.to_string();
                let mut sim = vec![
                    "simulate",
                    "--world",
                    &world,
                    "--stations",
                    &stations,
                    "--laser",
                    "utm-30lx",
                    "--gnss",
                    "rtk-fixed",
                    "--arm",
                    &arm_s,
                    "--ground-height",
                    "71",
                    "--seed",
                    &seed_s,
                    "-o",
                    &out,
                ];
                if heading {
                    sim.push("--heading");
                }
                let _ = run_copy(&bin, &sim);
                let target = format!("target={arm},0,0.25");
                let ok = |args: &[String]| {
                    let (_, code) =
                        run_copy(&bin, &args.iter().map(|a| a.as_str()).collect::<Vec<_>>());
                    code == 0 || code == 3
                };
                let steps: [Vec<String>; 3] = [
                    vec![
                        "ingest".into(),
                        p("laser.scip"),
                        p("gnss-scanner.nmea"),
                        p("gnss-target.nmea"),
                        "-o".into(),
                        p("s.mcap"),
                    ],
                    vec!["features".into(), p("s.mcap"), "-o".into(), p("f.mcap")],
                    vec!["register".into(), p("f.mcap"), "-o".into(), p("r.mcap")],
                ];
                let registered = steps.iter().all(|s| ok(s));
                // A registration graph that falls apart cannot be adjusted locally; the
                // antennas still hold every station in the joint adjustment.
                let adjusted =
                    registered && ok(&["adjust".into(), p("r.mcap"), "-o".into(), p("a.mcap")]);
                let georef_input = if adjusted { p("a.mcap") } else { p("r.mcap") };
                let ok = registered
                    && ok(&[
                        "georef".into(),
                        georef_input,
                        "-o".into(),
                        p("g.mcap"),
                        "--antenna".into(),
                        "scanner=0,0,0.25".into(),
                        "--antenna".into(),
                        target,
                        "--report".into(),
                        p("g.json"),
                    ]);
                if !heading && adjusted {
                    locally_adjusted += 1;
                }
                if !heading {
                    runs += 1;
                }
                if !ok {
                    continue;
                }
                let Ok(o) = serde_json::from_str::<georef::Outcome>(
                    &std::fs::read_to_string(p("g.json")).unwrap_or_default(),
                ) else {
                    continue;
                };
                let truth = truth_poses(&d.join("truth-poses.csv"));
                let mut add = |poses: &[PoseRecord], slot: usize| {
                    for q in poses {
                        let number = station_number(&q.name);
                        let t = &truth
                            .iter()
                            .find(|t| station_number(&t.0) == number)
                            .unwrap()
                            .1;
                        sums[2 * slot] += wrap_angle(q.theta - t[2]).powi(2);
                        sums[2 * slot + 1] += (q.x - t[0]).powi(2) + (q.y - t[1]).powi(2);
                        counts[slot] += 1;
                    }
                };
                if heading {
                    add(&o.poses, 2);
                } else {
                    determined += 1;
                    add(&o.arm, 0);
                    add(&o.poses, 1);
                }
            }
        }
        let rms = |slot: usize| {
            if counts[slot] == 0 {
                return ("–".to_string(), "–".to_string());
            }
            let n = counts[slot] as f64;
            (
                format!("{:.3}°", (sums[2 * slot] / n).sqrt().to_degrees()),
                format!("{:.1} mm", 1000.0 * (sums[2 * slot + 1] / n).sqrt()),
            )
        };
        let (a, j, h) = (rms(0), rms(1), rms(2));
        println!(
            "| {arm} m | {paper} | {} | {} | {} | {} | {} | {} | {determined}/{runs} ({locally_adjusted}) |",
            a.0, a.1, j.0, j.1, h.0, h.1
        );
    }
}

/// The georeferencing adjustment's statistics over seeds of the yard sample (`make
/// georef-stats`; `STOPGO_SEEDS`, 20 by default): see [`georef_study`].
#[test]
#[ignore = "a study of a minute: make georef-stats"]
fn georef_statistics_over_seeds() {
    let (seeds, dir, bin) = study("STOPGO_SEEDS", 20);
    let args = std::fs::read_to_string(repo("sample-data/yard/simulate.args")).unwrap();
    let runs: Vec<Run> = (1..=seeds)
        .map(|seed| {
            let mut simulate: Vec<String> = args.split_whitespace().map(str::to_string).collect();
            let k = simulate.iter().position(|a| a == "--seed").unwrap();
            simulate[k + 1] = seed.to_string();
            Run {
                label: seed.to_string(),
                dir: dir.path().join(seed.to_string()),
                simulate,
            }
        })
        .collect();
    georef_study("yard", &runs, &bin);
}

/// The same on scenes unlike the yard (`make georef-stats`; `STOPGO_SCENE_SEEDS`, 4 by
/// default): generated plans 1–3 (`simulate --scene`) placed in UTM 33N near the yard,
/// each with the yard's instruments (rtk-fixed antennas 3 m apart, HDT, the UTM-30LX)
/// and stations about 20 s apart, so that consecutive rests share their GNSS error.
#[test]
#[ignore = "a study of a minute: make georef-stats"]
fn georef_statistics_over_seeds_on_generated_scenes() {
    let (seeds, dir, bin) = study("STOPGO_SCENE_SEEDS", 4);
    let mut runs = Vec::new();
    for scene in 1..=3 {
        for seed in 1..=seeds {
            let label = format!("{scene}-{seed}");
            let simulate = format!(
                "--scene --scene-seed {scene} --crs EPSG:32633 --origin 558000,4219000 --laser utm-30lx --gnss rtk-fixed --arm 3 --heading --ground-height 71 --seed {seed}"
            );
            runs.push(Run {
                dir: dir.path().join(&label),
                label,
                simulate: simulate.split_whitespace().map(str::to_string).collect(),
            });
        }
    }
    georef_study("generated scenes", &runs, &bin);
}

/// One simulated survey of a study: its label, its folder, and the `simulate` arguments
/// that make it.
struct Run {
    label: String,
    dir: std::path::PathBuf,
    simulate: Vec<String>,
}

/// The station number in a name (`S7`, `S07`): the simulator's truth and `ingest` number
/// stations alike but pad them differently.
fn station_number(name: &str) -> u32 {
    name.trim_start_matches(|c: char| !c.is_ascii_digit())
        .parse()
        .unwrap()
}

/// Each run simulated and taken to its local adjustment, then georeferenced with the
/// constraints (each antenna one series, and with independent rests) and with the walls
/// as unknowns (`--walls`): per run s0, the global test of the adjustment that placed the
/// stations, the poses' Mahalanobis² against the truth in the grid (3-D, nominal 3;
/// position alone, nominal 2) and the position RMS; then the share of runs that pass
/// (nominal 95 % at α = 5 %) and each kind's χ² over its redundancy, as Markdown.
fn georef_study(title: &str, runs: &[Run], bin: &std::path::Path) {
    let ok = |args: &[&str]| {
        let (err, code) = run_copy(bin, args);
        assert!(code == 0 || code == 3, "{args:?}: {err}");
    };
    for (model, extra) in [
        ("constraints", None),
        (
            "constraints, independent rests",
            Some("--independent-rests"),
        ),
        ("walls", Some("--walls")),
    ] {
        println!(
            "\n{title}, georef, {model}\n\n| run | s0 | global test | Mahalanobis² | position M² | position RMS, mm | segments χ²/r | GNSS χ²/r |\n|---|---|---|---|---|---|---|---|"
        );
        let (mut passed, mut m2, mut m2_position) = (0, 0.0, 0.0);
        // Each seed's χ²/r of the walls' segments and of their other observations, and
        // their redundancies.
        let mut groups: Vec<[(f64, f64); 2]> = Vec::new();
        // Each kind's χ²/r in the constraints' joint adjustment, seed by seed.
        let mut kinds: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
        for run in runs {
            let d = &run.dir;
            let p = |n: &str| d.join(n).to_string_lossy().into_owned();
            if !d.join("a.mcap").exists() {
                let raw = p("raw");
                let mut sim: Vec<&str> = vec!["simulate"];
                sim.extend(run.simulate.iter().map(String::as_str));
                sim.extend(["-o", &raw]);
                ok(&sim);
                for step in to_adjusted(&|n| p(&format!("raw/{n}")), &p) {
                    ok(&step.iter().map(String::as_str).collect::<Vec<_>>());
                }
            }
            let (a, g, report) = (p("a.mcap"), p("g.mcap"), p("g.json"));
            let mut georef = vec!["georef", &a, "-o", &g, "--report", &report];
            georef.extend(LEVERS);
            georef.extend(extra);
            ok(&georef);
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
            let statistics = stopgo::report::Adjustment::from_report(&v);
            let s0 = statistics.s0.unwrap();
            let pass = statistics.global_test_passed.unwrap();
            let file = SurveyFile::from_bytes(&g, &std::fs::read(&g).unwrap()).unwrap();
            let poses: Vec<PoseRecord> = file.decode(topics::POSES).unwrap();
            let truth = truth_poses(&d.join("raw/truth-poses.csv"));
            let (mut seed_m2, mut seed_position, mut squares) = (0.0, 0.0, 0.0);
            for q in &poses {
                let number = station_number(&q.name);
                let t = &truth
                    .iter()
                    .find(|t| station_number(&t.0) == number)
                    .unwrap()
                    .1;
                let e = nalgebra::Vector3::new(q.x - t[0], q.y - t[1], wrap_angle(q.theta - t[2]));
                let c = nalgebra::Matrix3::from_row_slice(&q.covariance);
                seed_m2 += e.dot(&(c.try_inverse().unwrap() * e));
                let c2 = c.fixed_view::<2, 2>(0, 0).into_owned();
                seed_position += e.xy().dot(&(c2.try_inverse().unwrap() * e.xy()));
                squares += e.xy().norm_squared();
            }
            let n = poses.len() as f64;
            let rms = (squares / n).sqrt() * 1e3;
            let walls = &v["joint"]["walls"];
            let group = |key: &str| chi2_over_redundancy(&walls[key]);
            let (segments, gnss) = (group("segments"), group("observations"));
            let shown =
                |g: Option<(f64, f64)>| g.map_or("—".to_string(), |g| format!("{:.2}", g.0));
            println!(
                "| {} | {s0:.3} | {} | {:.2} | {:.2} | {rms:.2} | {} | {} |",
                run.label,
                if pass { "passed" } else { "failed" },
                seed_m2 / n,
                seed_position / n,
                shown(segments),
                shown(gnss)
            );
            if let (Some(s), Some(g)) = (segments, gnss) {
                groups.push([s, g]);
            }
            let observations = v["joint"]["adjustment"]["observations"].as_array().unwrap();
            for kind in ["constraint", "antenna", "antenna_link", "heading"] {
                let of_kind: Vec<serde_json::Value> = observations
                    .iter()
                    .filter(|o| o["kind"] == kind)
                    .cloned()
                    .collect();
                if let Some((ratio, _)) = chi2_over_redundancy(&of_kind.into()) {
                    kinds.entry(kind.to_string()).or_default().push(ratio);
                }
            }
            passed += usize::from(pass);
            m2 += seed_m2 / n;
            m2_position += seed_position / n;
        }
        let n = runs.len() as f64;
        println!(
            "\n{title}, georef, {model}, {} runs: global test passed {passed} / {}, mean Mahalanobis² {:.2} (nominal 3), position {:.2} (nominal 2)",
            runs.len(),
            runs.len(),
            m2 / n,
            m2_position / n
        );
        let spread: Vec<String> = kinds
            .iter()
            .filter(|(_, values)| values.len() > 1)
            .map(|(kind, values)| {
                let (mean, sd) = mean_and_sd(values);
                format!("{kind} {mean:.2} (sd {sd:.2})")
            })
            .collect();
        println!(
            "χ²/r of the joint adjustment's observations by kind over the seeds: {}",
            spread.join(", ")
        );
        for (k, what) in ["segments", "GNSS observations"].iter().enumerate() {
            let (values, redundancy): (Vec<f64>, Vec<f64>) = groups.iter().map(|g| g[k]).unzip();
            if values.len() < 2 {
                continue;
            }
            let (mean, sd) = mean_and_sd(&values);
            let r = redundancy.iter().sum::<f64>() / values.len() as f64;
            println!(
                "{what}' χ²/r over the seeds: mean {mean:.2}, sd {sd:.3} (independent errors: {:.3} for r = {r:.0})",
                (2.0 / r).sqrt()
            );
        }
    }
}

/// The mean and the sample standard deviation.
fn mean_and_sd(values: &[f64]) -> (f64, f64) {
    let m = values.len() as f64;
    let mean = values.iter().sum::<f64>() / m;
    let sd = (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1.0)).sqrt();
    (mean, sd)
}

/// Σχ² over Σ redundancy of the kept (not rejected) entries of a report's list, with that
/// redundancy; `None` without a list.
fn chi2_over_redundancy(list: &serde_json::Value) -> Option<(f64, f64)> {
    let kept: Vec<&serde_json::Value> = list
        .as_array()?
        .iter()
        .filter(|x| x["rejected"] == false)
        .collect();
    let sum = |key: &str| kept.iter().filter_map(|x| x[key].as_f64()).sum::<f64>();
    let redundancy = sum("redundancy");
    (redundancy > 0.0).then(|| (sum("chi2") / redundancy, redundancy))
}
