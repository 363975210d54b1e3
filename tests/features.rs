//! `stopgo features`: walls, corners and poles recovered from simulated scans with honest
//! covariances, jump edges only on the near side of an occlusion, real Intel scans, and
//! the stage through the real binary.

use crate::util::{repo, stopgo, validate_file};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::{PI, TAU};
use std::io::Read;
use std::path::Path;
use stopgo::algo::features::{Params, extract};
use stopgo::io::mcap::{SurveyFile, SurveyWriter, topics};
use stopgo::model::{Features, LineSegment, Scan, Station};

const SIGMA: f64 = 0.002;
/// χ²(2) quantiles: 99 % and 3σ (99.73 %).
const CHI2_99: f64 = 9.210;
const CHI2_3SIGMA: f64 = 11.829;

/// A rectangular room seen from inside, in the sensor frame: walls `x cos α + y sin α = r`
/// in turn around the room, and an optional round pillar (centre, radius).
struct Room {
    walls: [(f64, f64); 4],
    pillar: Option<([f64; 2], f64)>,
}

impl Room {
    fn new(pillar: Option<([f64; 2], f64)>) -> Self {
        let a0 = 0.3;
        let r = [2.3, 1.6, 3.7, 2.4];
        let walls = std::array::from_fn(|k| (wrap(a0 + k as f64 * PI / 2.0), r[k]));
        Room { walls, pillar }
    }

    /// Range along bearing `phi`, noise-free.
    fn range(&self, phi: f64) -> f64 {
        let (s, c) = phi.sin_cos();
        let mut t = self
            .walls
            .iter()
            .filter_map(|&(a, r)| {
                let un = c * a.cos() + s * a.sin();
                (un > 1e-9).then(|| r / un)
            })
            .fold(f64::INFINITY, f64::min);
        if let Some(([cx, cy], rad)) = self.pillar {
            // |t u − c|² = R²: t² − 2 t (u·c) + |c|² − R² = 0, nearer root.
            let uc = c * cx + s * cy;
            let disc = uc * uc - (cx * cx + cy * cy - rad * rad);
            if disc >= 0.0 {
                let t0 = uc - disc.sqrt();
                if t0 > 0.0 {
                    t = t.min(t0);
                }
            }
        }
        t
    }

    /// A noisy full-turn scan of `n` beams, range σ `SIGMA`.
    fn scan(&self, n: usize, rng: &mut ChaCha8Rng) -> Scan {
        let noise = Normal::new(0.0, SIGMA).unwrap();
        let step = TAU / n as f64;
        let start = -PI + 0.123;
        Scan {
            stamp_ns: 0,
            frame_id: "laser".into(),
            start_angle: start,
            angle_step: step,
            ranges: (0..n)
                .map(|i| (self.range(start + step * i as f64) + noise.sample(rng)) as f32)
                .collect(),
            intensities: Vec::new(),
            range_min: 0.05,
            range_max: 30.0,
            range_sigma: vec![SIGMA as f32; n],
        }
    }

    /// The true corner between wall `k` and wall `k + 1`.
    fn corner(&self, k: usize) -> [f64; 2] {
        let (a1, r1) = self.walls[k];
        let (a2, r2) = self.walls[(k + 1) % 4];
        let det = a1.cos() * a2.sin() - a1.sin() * a2.cos();
        [
            (r1 * a2.sin() - r2 * a1.sin()) / det,
            (r2 * a1.cos() - r1 * a2.cos()) / det,
        ]
    }
}

fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// Mahalanobis distance² of a 2-vector error under a row-major 2×2 covariance.
fn mahalanobis(e: [f64; 2], c: &[f64; 4]) -> f64 {
    let det = c[0] * c[3] - c[1] * c[2];
    assert!(det > 0.0, "covariance {c:?} is not positive definite");
    (c[3] * e[0] * e[0] - (c[1] + c[2]) * e[0] * e[1] + c[0] * e[1] * e[1]) / det
}

/// The (α, r) error of `line` against the wall `(alpha, r)`.
fn line_error(line: &LineSegment, (alpha, r): (f64, f64)) -> [f64; 2] {
    [wrap(line.alpha - alpha), line.r - r]
}

#[test]
fn room_walls_and_corners_with_honest_covariance_over_1000_trials() {
    let room = Room::new(None);
    let params = Params::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let trials = 1000;
    let (mut line_chi2, mut line_over) = (0.0, 0);
    let (mut corner_chi2, mut corner_over) = (0.0, 0);
    for t in 0..trials {
        let f = extract(&room.scan(720, &mut rng), SIGMA, &params);
        assert_eq!(
            f.lines.len(),
            4,
            "trial {t}: {} lines, not the 4 walls",
            f.lines.len()
        );
        assert!(
            f.jump_edges.is_empty(),
            "trial {t}: a jump edge in a convex room"
        );
        assert!(f.poles.is_empty(), "trial {t}: a pole in an empty room");
        for &wall in &room.walls {
            let line = f
                .lines
                .iter()
                .min_by(|a, b| {
                    let d = |l: &LineSegment| line_error(l, wall)[0].abs();
                    d(a).total_cmp(&d(b))
                })
                .unwrap();
            let e = line_error(line, wall);
            assert!(
                e[0].abs() < 0.01 && e[1].abs() < 0.01,
                "trial {t}: wall {wall:?} missed: {e:?}"
            );
            let d2 = mahalanobis(e, &line.covariance);
            line_chi2 += d2;
            line_over += usize::from(d2 > CHI2_99);
        }
        assert_eq!(f.corners.len(), 4, "trial {t}: {} corners", f.corners.len());
        for k in 0..4 {
            let [x, y] = room.corner(k);
            let c = f
                .corners
                .iter()
                .min_by(|a, b| {
                    let d = |c: &stopgo::model::Corner| (c.position.x - x).hypot(c.position.y - y);
                    d(a).total_cmp(&d(b))
                })
                .unwrap();
            let d2 = mahalanobis([c.position.x - x, c.position.y - y], &c.covariance);
            corner_chi2 += d2;
            corner_over += usize::from(d2 > CHI2_3SIGMA);
        }
    }
    // Σ d² over N independent estimates is χ²(2N): mean 2N, σ 2√N; 99 % two-sided band.
    let n = (4 * trials) as f64;
    let band = 2.576 * 2.0 * n.sqrt();
    eprintln!(
        "lines: Σd² = {line_chi2:.0} (expect {:.0} ± {band:.0}), {line_over} over the 99 % quantile; \
         corners: Σd² = {corner_chi2:.0}, {corner_over} beyond 3σ",
        2.0 * n
    );
    assert!(
        (line_chi2 - 2.0 * n).abs() < band,
        "line covariance not honest: Σd² = {line_chi2}"
    );
    // 1 % of 4000 is 40 ± 6.3; allow the 99 % binomial band.
    assert!(
        line_over < 57,
        "{line_over} lines beyond the 99 % quantile of 4000"
    );
    // Each corner within 3σ at the nominal rate (0.27 % of 4000 = 10.8; 99 % binomial
    // bound 20); neighbouring corners share a line, so their Σd² gets twice the band.
    assert!(corner_over <= 20, "{corner_over} corners beyond 3σ of 4000");
    assert!(
        (corner_chi2 - 2.0 * n).abs() < 2.0 * band,
        "corner covariance not honest: Σd² = {corner_chi2}"
    );
}

#[test]
fn pillar_gives_jump_edges_only_on_its_side_and_a_pole() {
    let (centre, radius) = ([1.2, 0.5], 0.15);
    let room = Room::new(Some((centre, radius)));
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut pole_chi2, trials) = (0.0, 200);
    for t in 0..trials {
        let f = extract(&room.scan(720, &mut rng), SIGMA, &Params::default());
        // The pillar's two silhouette edges, both on the pillar: the wall behind is the
        // occluded far side, which moves with the trolley.
        assert_eq!(f.jump_edges.len(), 2, "trial {t}: {:?}", f.jump_edges);
        for e in &f.jump_edges {
            let d = (e.position.x - centre[0]).hypot(e.position.y - centre[1]);
            assert!(
                (d - radius).abs() < 0.01,
                "trial {t}: edge {e:?} is not on the pillar"
            );
        }
        // In beam order the background follows the first edge and precedes the second.
        let after: Vec<bool> = f.jump_edges.iter().map(|e| e.background_after).collect();
        assert_eq!(after, [false, true], "trial {t}");
        assert_eq!(f.poles.len(), 1, "trial {t}: {:?}", f.poles);
        let p = &f.poles[0];
        assert!(
            (p.radius - radius).abs() < 0.01,
            "trial {t}: radius {}",
            p.radius
        );
        pole_chi2 += mahalanobis(
            [p.center.x - centre[0], p.center.y - centre[1]],
            &p.covariance,
        );
        // No segment spans the pillar: every line lies on one wall, within its covariance
        // (χ²(2) beyond 20 has probability 5·10⁻⁵).
        for l in &f.lines {
            let on_wall = room
                .walls
                .iter()
                .any(|&w| mahalanobis(line_error(l, w), &l.covariance) < 20.0);
            assert!(on_wall, "trial {t}: line {l:?} is on no wall");
        }
    }
    let band = 2.576 * 2.0 * f64::from(trials).sqrt();
    eprintln!(
        "pole centre: Σd² = {pole_chi2:.0} (expect {} ± {band:.0})",
        2 * trials
    );
    assert!(
        (pole_chi2 - 2.0 * f64::from(trials)).abs() < band,
        "pole covariance not honest: Σd² = {pole_chi2}"
    );
}

/// A survey of three stations in the room, the middle one a bare marker without a scan.
fn room_survey(dir: &std::path::Path) -> std::path::PathBuf {
    let mut w = SurveyWriter::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for id in 0..3u32 {
        let room = Room::new((id == 2).then_some(([1.2, 0.5], 0.15)));
        let t0 = u64::from(id + 1) * 60_000_000_000;
        let station = Station {
            id,
            name: format!("S{id}"),
            start_ns: t0,
            end_ns: t0 + 5_000_000_000,
            scans_fused: 1,
            scan: (id != 1).then(|| Scan {
                stamp_ns: t0,
                ..room.scan(720, &mut rng)
            }),
        };
        w.write(topics::STATIONS, &station).unwrap();
    }
    let path = dir.join("room.mcap");
    std::fs::write(&path, w.into_bytes().unwrap()).unwrap();
    path
}

/// `stopgo features INPUT -o OUT`, to add options to.
fn features_stage(input: &Path, out: &Path) -> assert_cmd::Command {
    let mut cmd = stopgo();
    cmd.args([
        "features",
        input.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    cmd
}

#[test]
fn stage_writes_one_record_per_station_and_geojson() {
    let dir = tempfile::tempdir().unwrap();
    let input = room_survey(dir.path());
    let (out, geo) = (dir.path().join("f.mcap"), dir.path().join("f.geojson"));
    let run = || {
        features_stage(&input, &out)
            .args(["--geojson", geo.to_str().unwrap()])
            .assert()
            // Station 1 has no scan: skipped, so the run finished with data dropped.
            .code(3)
            .stderr(predicates::str::contains("without a scan, skipped: 1\n"));
        std::fs::read(&out).unwrap()
    };
    let first = run();
    assert_eq!(first, run(), "same input and parameters, different output");
    let file = SurveyFile::from_bytes("f.mcap", &first).unwrap();
    validate_file(&file);
    let features: Vec<Features> = file.decode(topics::FEATURES).unwrap();
    let ids: Vec<u32> = features.iter().map(|f| f.station).collect();
    assert_eq!(ids, [0, 2]);
    assert_eq!(features[0].stamp_ns, 60_000_000_000);
    assert_eq!((features[0].lines.len(), features[0].corners.len()), (4, 4));
    assert_eq!(
        (features[1].jump_edges.len(), features[1].poles.len()),
        (2, 1)
    );
    assert!(
        file.has_topic(topics::STATIONS),
        "input channels are copied through"
    );
    let prov = file.provenance().unwrap();
    assert!(prov.iter().any(|p| p.stage == "features"), "{prov:?}");

    let fc: serde_json::Value = serde_json::from_slice(&std::fs::read(&geo).unwrap()).unwrap();
    assert_eq!(fc["type"], "FeatureCollection");
    let items = fc["features"].as_array().unwrap();
    let count = |station: u32, kind: &str| {
        items
            .iter()
            .filter(|f| f["properties"]["station"] == station && f["properties"]["kind"] == kind)
            .count()
    };
    assert_eq!((count(0, "line"), count(0, "corner")), (4, 4));
    assert_eq!((count(2, "jump_edge"), count(2, "pole")), (2, 1));
}

#[test]
fn stage_rejects_missing_input_and_bad_params() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("f.mcap");
    features_stage(Path::new("no-such.mcap"), &out)
        .assert()
        .code(1)
        .stderr(predicates::str::contains("no-such.mcap"));
    let input = room_survey(dir.path());
    features_stage(&input, &out)
        .args(["--params", r#"{"d_lin": 0.03}"#])
        .assert()
        .code(1)
        .stderr(predicates::str::contains("unknown field `d_lin`"));
    assert!(!out.exists(), "a failed run leaves no output");
}

/// The Intel Research Lab scans: 180 beams, 1° apart from −90°, ranges ≥ 80 m no return.
/// Each as (scan, laser pose x, y, θ from the corrected log).
fn intel_scans() -> Vec<(Scan, [f64; 3])> {
    let mut text = String::new();
    let file = std::fs::File::open(repo("sample-data/real/carmen/intel-corrected.log.gz")).unwrap();
    flate2::read::GzDecoder::new(file)
        .read_to_string(&mut text)
        .unwrap();
    text.lines()
        .filter(|l| l.starts_with("FLASER 180 "))
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .skip(2)
                .take(183)
                .map(|x| x.parse().unwrap())
                .collect();
            let scan = Scan {
                stamp_ns: 0,
                frame_id: "laser".into(),
                start_angle: -PI / 2.0,
                angle_step: PI / 180.0,
                ranges: v[..180].iter().map(|&r| r as f32).collect(),
                intensities: Vec::new(),
                range_min: 0.01,
                range_max: 50.0,
                range_sigma: Vec::new(),
            };
            (scan, [v[180], v[181], v[182]])
        })
        .collect()
}

/// Median distance from scan `b`'s points to their nearest point of scan `a`, both placed
/// by their poses, with beams taken to run from `start` by `step`.
fn overlap(a: &(Scan, [f64; 3]), b: &(Scan, [f64; 3]), start: f64, step: f64) -> f64 {
    let world = |(s, [x, y, t]): &(Scan, [f64; 3])| -> Vec<[f64; 2]> {
        let s = Scan {
            start_angle: start,
            angle_step: step,
            ..s.clone()
        };
        s.points()
            .filter(|(_, p)| p.coords.norm() < 20.0)
            .map(|(_, p)| {
                [
                    x + p.x * t.cos() - p.y * t.sin(),
                    y + p.x * t.sin() + p.y * t.cos(),
                ]
            })
            .collect()
    };
    let (pa, pb) = (world(a), world(b));
    let mut d: Vec<f64> = pb
        .iter()
        .map(|q| {
            pa.iter()
                .map(|p| (p[0] - q[0]).hypot(p[1] - q[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

#[test]
fn intel_beam_convention_fits_the_corrected_poses() {
    // Against the mirrored convention (from +90° clockwise), the assumed one puts
    // consecutive scans on top of each other.
    let scans = intel_scans();
    assert_eq!(scans.len(), 910);
    let (mut better, mut pairs) = (0, 0);
    for k in (0..scans.len() - 1).step_by(15) {
        let ours = overlap(&scans[k], &scans[k + 1], -PI / 2.0, PI / 180.0);
        let mirrored = overlap(&scans[k], &scans[k + 1], PI / 2.0, -PI / 180.0);
        better += usize::from(ours < mirrored);
        pairs += 1;
    }
    assert!(
        better * 10 >= pairs * 9,
        "only {better} of {pairs} pairs fit better"
    );
}

#[test]
fn intel_scans_have_segments_and_corners_and_none_across_a_jump() {
    let params = Params::default();
    let (mut with_walls, mut with_lines, mut with_corners) = (0, 0, 0);
    for (k, (scan, _)) in intel_scans().iter().enumerate() {
        let f = extract(scan, 0.01, &params);
        // A scan "has walls" when a run of 20 consecutive beams returned from within 10 m.
        let near: Vec<bool> = (0..180)
            .map(|i| scan.is_valid(i) && scan.ranges[i] < 10.0)
            .collect();
        let has_walls = near.windows(20).any(|w| w.iter().all(|&b| b));
        with_walls += usize::from(has_walls);
        with_lines += usize::from(has_walls && !f.lines.is_empty());
        with_corners += usize::from(has_walls && !f.corners.is_empty());
        for l in &f.lines {
            let (s, c) = l.alpha.sin_cos();
            for i in l.first_beam as usize..=l.last_beam as usize {
                if !scan.is_valid(i) {
                    continue;
                }
                let (ps, pc) = scan.bearing(i).sin_cos();
                let r = f64::from(scan.ranges[i]);
                let d = (r * pc * c + r * ps * s - l.r).abs();
                // A segment across a jump would hold points of the other surface, far off it.
                assert!(
                    d < 3.0 * params.d_line,
                    "scan {k}: beam {i} is {d} m off line {l:?}"
                );
            }
        }
    }
    eprintln!(
        "intel: {with_walls} scans with walls, {with_lines} with segments, {with_corners} with corners"
    );
    assert_eq!(with_lines, with_walls, "a scan with walls gave no segment");
    // Many Intel scans look down corridors or at clutter where no two walls meet in view
    // at 30° or more; 348 of 910 have a corner with the defaults. Guard that figure.
    assert!(
        with_corners * 10 >= with_walls * 3,
        "only {with_corners} of {with_walls} scans gave a corner"
    );
}

#[test]
fn per_beam_sigma_scales_the_covariance_and_zero_sigma_falls_back() {
    let room = Room::new(None);
    let scan = room.scan(720, &mut ChaCha8Rng::seed_from_u64(1));
    let params = Params::default();
    let base = extract(&scan, SIGMA, &params);
    let doubled = Scan {
        range_sigma: vec![(2.0 * SIGMA) as f32; 720],
        ..scan.clone()
    };
    let wide = extract(&doubled, SIGMA, &params);
    assert_eq!(base.lines.len(), wide.lines.len());
    for (a, b) in base.lines.iter().zip(&wide.lines) {
        for k in 0..4 {
            let ratio = b.covariance[k] / a.covariance[k];
            assert!(
                (ratio - 4.0).abs() < 1e-3,
                "covariance ratio {ratio}, expected 4"
            );
        }
    }
    let zero = Scan {
        range_sigma: vec![0.0; 720],
        ..scan.clone()
    };
    let none = Scan {
        range_sigma: Vec::new(),
        ..scan
    };
    assert_eq!(
        extract(&zero, SIGMA, &params),
        extract(&none, SIGMA, &params)
    );
    // The per-beam σ is an f32: the same value as a default gives the same features.
    assert_eq!(
        extract(&none, f64::from(SIGMA as f32), &params),
        base,
        "per-beam σ differs from the same default"
    );
}
