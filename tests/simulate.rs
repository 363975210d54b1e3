//! `simulate`: exact ray casting, honest noise, and reproducibility.

use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stopgo::algo::simulate::laser::LaserModel;
use stopgo::algo::simulate::world::BeamLayout;
use stopgo::model::pose2;
use stopgo::model::world::{Obstacle, Wall, World};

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

use crate::util::{repo, stopgo};
use stopgo::geo::Projection;

/// Runs `stopgo simulate` with a sample's committed arguments into `dir`.
fn simulate_sample(name: &str, dir: &std::path::Path, extra: &[&str]) {
    let args = std::fs::read_to_string(repo(&format!("sample-data/{name}/simulate.args"))).unwrap();
    stopgo()
        .current_dir(repo(""))
        .arg("simulate")
        .args(args.split_whitespace())
        .args(extra)
        .arg("-o")
        .arg(dir)
        .assert()
        .success();
}

fn listing(dir: &std::path::Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn committed_sample_surveys_are_what_simulate_makes() {
    for name in ["yard", "interior"] {
        let dir = tempfile::tempdir().unwrap();
        simulate_sample(name, dir.path(), &[]);
        let committed = repo(&format!("sample-data/{name}/raw"));
        assert_eq!(
            listing(dir.path()),
            listing(&committed),
            "{name}: file list"
        );
        for f in listing(&committed) {
            let a = std::fs::read(dir.path().join(&f)).unwrap();
            let b = std::fs::read(committed.join(&f)).unwrap();
            assert!(
                a == b,
                "{name}/{f} differs from a fresh simulation (run `make sample-data`)"
            );
        }
    }
}

#[test]
fn another_seed_gives_another_survey() {
    let a = tempfile::tempdir().unwrap();
    simulate_sample("yard", a.path(), &["--seed", "2", "--formats", "nmea"]);
    let fresh = std::fs::read(a.path().join("gnss-scanner.nmea")).unwrap();
    let committed = std::fs::read(repo("sample-data/yard/raw/gnss-scanner.nmea")).unwrap();
    assert_ne!(fresh, committed);
}

#[test]
fn every_nmea_sentence_has_a_valid_checksum() {
    for f in ["gnss-scanner.nmea", "gnss-target.nmea"] {
        let text = std::fs::read_to_string(repo(&format!("sample-data/yard/raw/{f}"))).unwrap();
        let mut n = 0;
        for line in text.lines() {
            let (body, sum) = line[1..].rsplit_once('*').expect("a checksum");
            assert_eq!(
                u8::from_str_radix(sum, 16).unwrap(),
                stopgo::io::nmea::checksum(body),
                "{f}: {line}"
            );
            n += 1;
        }
        assert!(n > 2000, "{f}: {n} sentences");
    }
}

#[test]
fn projection_round_trips_within_a_millimetre() {
    let p = Projection::new("EPSG:32633").unwrap();
    for (x, y) in [
        (558354.5, 4219450.8),
        (500000.0, 4000000.0),
        (280000.0, 5200000.0),
    ] {
        let (lat, lon) = p.to_geographic(x, y).unwrap();
        let (x2, y2) = p.to_projected(lat, lon).unwrap();
        assert!(
            (x2 - x).abs() < 1e-3 && (y2 - y).abs() < 1e-3,
            "({x}, {y}) → ({x2}, {y2})"
        );
    }
}

#[test]
fn utm_scale_factor_and_convergence_at_the_yard() {
    let p = Projection::new("EPSG:32633").unwrap();
    let (x, y) = (558354.5, 4219450.8);
    let (k, gamma) = p.factors(x, y).unwrap();
    // Transverse Mercator: k ≈ k0 (1 + E'²/2R²), E' = 58.35 km from the central meridian.
    let r = 6_381_000.0f64;
    let expected = 0.9996 * (1.0 + (x - 500_000.0f64).powi(2) / (2.0 * r * r));
    assert!((k - expected).abs() < 2e-6, "k = {k}, expected {expected}");
    // γ ≈ Δλ sin φ, east of the central meridian (15° E) positive.
    let (lat, lon) = p.to_geographic(x, y).unwrap();
    let approx = (lon - 15.0).to_radians() * lat.to_radians().sin();
    assert!(
        (gamma - approx).abs() < 1e-4,
        "γ = {gamma}, approx {approx}"
    );
}

/// A noiseless receiver's NMEA, read back and projected, lands on the antenna's true
/// position: the writer's precision and the projection together lose less than 1 mm.
#[test]
fn noiseless_gnss_lands_on_the_truth() {
    use stopgo::algo::simulate::{Antenna, Params, gnss::GnssModel, laser::LaserModel, simulate};
    use stopgo::io::world::{parse_stations, parse_world};
    let world = parse_world(
        "yard",
        &std::fs::read_to_string(repo("sample-data/yard/world.geojson")).unwrap(),
        None,
    )
    .unwrap();
    let stations = parse_stations(
        "stations",
        &std::fs::read_to_string(repo("sample-data/yard/stations.csv")).unwrap(),
        10.0,
    )
    .unwrap();
    let mut params = Params::new(LaserModel::preset("utm-30lx").unwrap());
    let mut g = GnssModel::preset("rtk-fixed").unwrap();
    g.sigma_h = 0.0;
    g.sigma_v = 0.0;
    params.gnss = Some(g);
    params.antennas = vec![Antenna {
        name: "scanner".into(),
        lever_arm: [0.0, 0.0, 0.0],
    }];
    let sim = simulate(&world, &stations, &params).unwrap();
    let files = stopgo::report::simulation::files(
        &sim,
        "",
        stopgo::report::simulation::Formats {
            carmen: false,
            scip: false,
            truth: false,
            ..Default::default()
        },
    )
    .unwrap();
    let text = String::from_utf8(files[0].1.clone()).unwrap();
    let log = stopgo::io::nmea::read(
        "gnss",
        stopgo::io::text::numbered(&text),
        &stopgo::io::nmea::NmeaOptions {
            antenna: "scanner".into(),
            lenient: false,
        },
    )
    .unwrap();
    let proj = Projection::new("EPSG:32633").unwrap();
    for st in &sim.stations {
        let mid = (st.start_ns + st.end_ns) / 2;
        let fix = log
            .fixes
            .iter()
            .min_by_key(|f| f.stamp_ns.abs_diff(mid))
            .unwrap();
        let (x, y) = proj.to_projected(fix.latitude, fix.longitude).unwrap();
        let t = st.pose.translation;
        assert!(
            (x - t.x).abs() < 1e-3 && (y - t.y).abs() < 1e-3,
            "{}: ({x}, {y})",
            st.name
        );
    }
}

/// The SCIP capture carries the same sweeps as the CARMEN log, to the millimetre the
/// protocol carries.
#[test]
fn scip_and_carmen_logs_hold_the_same_sweeps() {
    use stopgo::io::{carmen, scip, text::TextFile};
    let read = |f: &str| TextFile::from_bytes(f.into(), std::fs::read(repo(f)).unwrap()).unwrap();
    let s = read("sample-data/yard/raw/laser.scip");
    let c = read("sample-data/yard/raw/laser.clf");
    let s = scip::read("scip", s.lines(), &Default::default()).unwrap();
    let c = carmen::read("clf", c.lines(), &Default::default()).unwrap();
    assert_eq!(s.scans.len(), 21);
    assert_eq!(s.scans.len(), c.scans.len());
    for (a, b) in s.scans.iter().zip(&c.scans) {
        assert!(
            a.scan.stamp_ns.abs_diff(b.scan.stamp_ns) < 1_000,
            "same time to 1 µs"
        );
        assert!((a.scan.start_angle - b.scan.start_angle).abs() < 1e-9);
        assert!((a.scan.angle_step - b.scan.angle_step).abs() < 1e-9);
        for (ra, rb) in a.scan.ranges.iter().zip(&b.scan.ranges) {
            assert!((ra - rb).abs() <= 0.00051, "{ra} vs {rb}");
        }
    }
}

/// Wheel odometry along a straight run and a turn integrates to the true motion, give or
/// take its systematic errors.
#[test]
fn odometry_follows_the_trajectory() {
    use stopgo::algo::simulate::motion::{MotionParams, OdometryModel, Trajectory};
    use stopgo::model::world::StationPlan;
    let plan = |x: f64, y: f64, h: f64| StationPlan {
        name: "s".into(),
        pose: pose2(x, y, h),
        dwell_s: 2.0,
    };
    let stations = [
        plan(0.0, 0.0, 0.0),
        plan(2.0, 0.0, 0.0),
        plan(2.0, 2.0, std::f64::consts::FRAC_PI_2),
    ];
    let traj = Trajectory::plan(&stations, &MotionParams::default(), 100.0);
    let model = OdometryModel {
        noise_per_sqrt_m: 0.0,
        ..OdometryModel::default()
    };
    let odo = model.integrate(&traj, traj.span(), &mut ChaCha8Rng::seed_from_u64(1));
    let at = |t: f64| odo.iter().rev().find(|o| o.0 <= t).unwrap().1;
    for (k, &(r0, r1)) in traj.rests.iter().enumerate() {
        let p = at(0.5 * (r0 + r1));
        let truth = stations[0].pose.inverse() * stations[k].pose;
        let d = (p.translation.vector - truth.translation.vector).norm();
        assert!(
            d < 0.05,
            "station {k}: odometry {:?} vs truth {:?}",
            p,
            truth
        );
    }
}

/// A generated scene placed in a CRS (`--crs`, `--origin`) is the same plan moved by the
/// origin, its world in that CRS; without `--origin` the command says what is missing and
/// writes nothing.
#[test]
fn a_generated_scene_is_placed_in_a_crs_by_its_origin() {
    let (local, placed) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let scene = ["simulate", "--scene", "--scene-seed", "2"];
    stopgo()
        .args(scene)
        .arg("-o")
        .arg(local.path())
        .assert()
        .success();
    stopgo()
        .args(scene)
        .args(["--crs", "EPSG:32633", "--origin", "558000,4219000"])
        .args(["--gnss", "rtk-fixed"])
        .arg("-o")
        .arg(placed.path())
        .assert()
        .success();
    let rows = |dir: &std::path::Path| -> Vec<Vec<f64>> {
        std::fs::read_to_string(dir.join("stations.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').skip(1).map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (a, b) = (rows(local.path()), rows(placed.path()));
    assert_eq!(a.len(), b.len());
    for (a, b) in a.iter().zip(&b) {
        assert!((b[0] - a[0] - 558_000.0).abs() < 1e-3 && (b[1] - a[1] - 4_219_000.0).abs() < 1e-3);
        assert_eq!(a[2], b[2], "headings unchanged");
    }
    let world: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(placed.path().join("world.geojson")).unwrap(),
    )
    .unwrap();
    assert!(world.to_string().contains("EPSG:32633"), "{world}");
    // The walls moved with the stations.
    let first = &world["features"][0]["geometry"]["coordinates"];
    let east = first[0][0].as_f64().or(first[0].as_f64()).unwrap();
    assert!((557_000.0..560_000.0).contains(&east), "{first}");
    let nowhere = tempfile::tempdir().unwrap();
    let out = nowhere.path().join("out");
    stopgo()
        .args(scene)
        .args(["--crs", "EPSG:32633"])
        .arg("-o")
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicates::str::contains("--origin E,N"));
    assert!(!out.exists());
}
