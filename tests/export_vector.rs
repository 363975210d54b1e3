//! `stopgo export`: walls fused across stations, and every vector format read back by the
//! clients its users have (ogrinfo, ezdxf), golden files, and bad input through the binary.

use crate::util::*;
use nalgebra::{Isometry2, Point2, Vector2};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::path::{Path, PathBuf};
use std::process::Command;
use stopgo::algo::walls::{self, Params};
use stopgo::io::mcap::{SurveyWriter, topics};
use stopgo::model::*;

const S: u64 = 1_000_000_000;
const CRS: &str = "EPSG:32633";
/// The room's centre, UTM 33N.
const ROOM: [f64; 2] = [500_100.0, 4_200_200.0];

/// The line through two sensor-frame points as a segment, (α, r) with r ≥ 0.
fn segment(p: Point2<f64>, q: Point2<f64>, covariance: [f64; 4]) -> LineSegment {
    let d = (q - p).normalize();
    let mut n = Vector2::new(d.y, -d.x);
    if p.coords.dot(&n) < 0.0 {
        n = -n;
    }
    LineSegment {
        alpha: n.y.atan2(n.x),
        r: p.coords.dot(&n),
        covariance,
        misfit: None,
        start: Xy { x: p.x, y: p.y },
        end: Xy { x: q.x, y: q.y },
        points: 100,
        first_beam: 0,
        last_beam: 99,
    }
}

fn pose_record(id: u32, x: f64, y: f64, theta: f64, frame: &str) -> PoseRecord {
    PoseRecord {
        stamp_ns: (100 + 20 * u64::from(id)) * S,
        station: id,
        name: format!("P{id}"),
        frame_id: frame.into(),
        x,
        y,
        theta,
        covariance: [4e-6, 1e-6, 0.0, 1e-6, 1e-6, 0.0, 0.0, 0.0, 1e-8],
        block: 0,
        constraints: 0,
        controlled: false,
    }
}

/// The features of a station at `pose` seeing world segments `walls` (m, final frame).
fn features_seen(pose: &PoseRecord, walls: &[[[f64; 2]; 2]], covariance: [f64; 4]) -> Features {
    let inv = pose.pose().inverse();
    let local = |p: [f64; 2]| inv * Point2::new(p[0], p[1]);
    Features {
        stamp_ns: pose.stamp_ns,
        station: pose.station,
        jump_edges: vec![JumpEdge {
            position: Xy { x: 0.5, y: 0.0 },
            beam: 10,
            background_after: true,
        }],
        lines: walls
            .iter()
            .map(|w| segment(local(w[0]), local(w[1]), covariance))
            .collect(),
        corners: Vec::new(),
        poles: vec![Pole {
            center: Xy { x: 0.0, y: 1.0 },
            radius: 0.05,
            covariance: [1e-6, 0.0, 0.0, 1e-6],
            points: 12,
        }],
    }
}

#[test]
fn two_stations_seeing_one_wall_give_one_fused_wall_within_3_sigma_and_more_precise() {
    // The wall y = 2 from x = -1 … 2.5, seen from two places with independent noise.
    let truth = (std::f64::consts::FRAC_PI_2, 2.0);
    // Exact poses (zero covariance): only the simulated line noise is in the σ.
    let poses = [
        pose_record(0, 0.0, 0.0, 0.0, "local"),
        pose_record(1, 1.5, 0.5, 0.3, "local"),
    ]
    .map(|p| PoseRecord {
        covariance: [0.0; 9],
        ..p
    });
    let views = [[[-1.0, 2.0], [1.0, 2.0]], [[0.5, 2.0], [2.5, 2.0]]];
    let cov = [1e-4, 0.0, 0.0, 4e-6];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let (na, nr) = (
        Normal::new(0.0, 1e-2).unwrap(),
        Normal::new(0.0, 2e-3).unwrap(),
    );
    let trials = 400;
    let mut chi2_sum = 0.0;
    let mut beyond_3_sigma = 0;
    let mut split = 0;
    for _ in 0..trials {
        let features: Vec<Features> = poses
            .iter()
            .zip(&views)
            .map(|(p, v)| {
                let mut f = features_seen(p, std::slice::from_ref(v), cov);
                f.lines[0].alpha += na.sample(&mut rng);
                f.lines[0].r += nr.sample(&mut rng);
                f
            })
            .collect();
        let one = |k: usize| {
            walls::walls(&poses[k..=k], &features[k..=k], &[], &Params::default()).walls[0].clone()
        };
        let o = walls::walls(&poses, &features, &[], &Params::default());
        // The χ² gate at 99 % splits 1 % of true pairs.
        if o.walls.len() != 1 {
            split += 1;
            continue;
        }
        let w = &o.walls[0];
        assert_eq!(w.stations, vec![0, 1]);
        for k in 0..2 {
            let single = one(k);
            assert!(w.sigma_alpha < single.sigma_alpha, "{w:?} vs {single:?}");
            assert!(w.sigma_offset < single.sigma_offset, "{w:?} vs {single:?}");
        }
        // Not overdrawn: the union of the two views.
        let (x0, x1) = (w.start[0].min(w.end[0]), w.start[0].max(w.end[0]));
        assert!((x0 + 1.0).abs() < 0.05 && (x1 - 2.5).abs() < 0.05, "{w:?}");
        // Offset error at the midpoint and direction error, each against its σ.
        let mid = Point2::new(0.5 * (w.start[0] + w.end[0]), 0.5 * (w.start[1] + w.end[1]));
        let ea = (w.alpha - truth.0) / w.sigma_alpha;
        let eo = (mid.y - truth.1) / w.sigma_offset;
        beyond_3_sigma += usize::from(ea.abs() > 3.0) + usize::from(eo.abs() > 3.0);
        chi2_sum += ea * ea + eo * eo;
    }
    // Each normalised error has unit variance, so their squares sum to 2 on average; 400
    // trials put the mean within ±0.3 (about 4σ of the mean). 3σ is passed by 0.27 % of
    // normal errors: 2 of 800 expected, more than 8 means σ is too small.
    // 4 of 400 splits expected (binomial σ 2).
    assert!(split <= 12, "{split} of {trials} pairs not merged");
    let mean = chi2_sum / (trials - split) as f64;
    assert!(
        (mean - 2.0).abs() < 0.3,
        "mean of the squared normalised errors {mean}"
    );
    assert!(
        beyond_3_sigma <= 8,
        "{beyond_3_sigma} of {} beyond 3σ",
        2 * trials
    );
}

#[test]
fn walls_at_different_offsets_stay_apart() {
    let poses = [
        pose_record(0, 0.0, 0.0, 0.0, "local"),
        pose_record(1, 1.0, 0.0, 0.0, "local"),
    ];
    let features = [
        features_seen(
            &poses[0],
            &[[[-1.0, 2.0], [1.0, 2.0]]],
            [1e-6, 0.0, 0.0, 1e-6],
        ),
        features_seen(
            &poses[1],
            &[[[0.0, 2.05], [2.0, 2.05]]],
            [1e-6, 0.0, 0.0, 1e-6],
        ),
    ];
    assert_eq!(
        walls::walls(&poses, &features, &[], &Params::default())
            .walls
            .len(),
        2
    );
}

/// A 360° scan of 3600 beams from `pose` against `world` (segments, final frame), with
/// σ 2 mm range noise.
fn scan_of(pose: &PoseRecord, world: &[[[f64; 2]; 2]], rng: &mut rand_chacha::ChaCha8Rng) -> Scan {
    let noise = Normal::new(0.0, 0.002).unwrap();
    let beams = 3600;
    let step = std::f64::consts::TAU / f64::from(beams);
    let ranges = (0..beams)
        .map(|i| {
            let bearing = pose.theta - std::f64::consts::PI + step * f64::from(i);
            let d = Vector2::new(bearing.cos(), bearing.sin());
            let nearest = world
                .iter()
                .filter_map(|w| {
                    // pose + t·d = a + s·(b − a), 0 ≤ s ≤ 1, t > 0.
                    let (a, b) = (Vector2::from(w[0]), Vector2::from(w[1]));
                    let e = b - a;
                    let det = d.x * -e.y + e.x * d.y;
                    if det.abs() < 1e-12 {
                        return None;
                    }
                    let q = a - Vector2::new(pose.x, pose.y);
                    let t = (q.x * -e.y + e.x * q.y) / det;
                    let s = (d.x * q.y - d.y * q.x) / det;
                    (t > 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
                })
                .fold(f64::INFINITY, f64::min);
            if nearest.is_finite() {
                (nearest + noise.sample(rng)) as f32
            } else {
                0.0
            }
        })
        .collect();
    Scan {
        ranges,
        range_max: 30.0,
        ..scan(pose.stamp_ns, beams as usize)
    }
}

#[test]
fn a_doorway_the_beams_went_through_stays_open_though_a_segment_spans_it_and_corners_meet() {
    // The wall y = 2 with a 0.9 m doorway at x = 0 … 0.9, a room behind it, a radiator
    // column in front of the wall's left part, the wall x = -3 meeting it in a corner.
    let door = (0.0, 0.9);
    let world = [
        [[-3.0, 2.0], [door.0, 2.0]],
        [[door.1, 2.0], [3.0, 2.0]],
        [[-3.0, 5.0], [3.0, 5.0]],
        [[-3.0, -2.0], [3.0, -2.0]],
        [[-2.0, 1.9], [-1.96, 1.9]],
        [[-3.0, -2.0], [-3.0, 2.0]],
    ];
    let poses = [
        pose_record(0, -2.0, 0.0, 0.3, "local"),
        pose_record(1, 2.0, 0.5, -1.0, "local"),
        pose_record(2, 0.4, -1.0, 2.0, "local"),
    ];
    let cov = [1e-6, 0.0, 0.0, 1e-6];
    // Station 0's segment runs across the doorway, as one at grazing incidence does; the
    // others split at the door.
    let features: Vec<Features> = vec![
        features_seen(&poses[0], &[[[-3.0, 2.0], [3.0, 2.0]], world[5]], cov),
        features_seen(&poses[1], &[world[0], world[1]], cov),
        features_seen(
            &poses[2],
            &[world[0], world[1], [[-2.0, 1.9], [-1.96, 1.9]]],
            cov,
        ),
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let scans: Vec<Scan> = poses.iter().map(|p| scan_of(p, &world, &mut rng)).collect();
    let sights: Vec<walls::Sight<'_>> = poses
        .iter()
        .zip(&scans)
        .map(|(p, scan)| walls::Sight {
            station: p.station,
            pose: p,
            scan,
        })
        .collect();
    let o = walls::walls(&poses, &features, &sights, &Params::default());
    let on_the_wall: Vec<&walls::Wall> = o
        .walls
        .iter()
        .filter(|w| !w.clutter && (w.start[1] - 2.0).abs() < 0.01 && (w.end[1] - 2.0).abs() < 0.01)
        .collect();
    let mut spans: Vec<(f64, f64)> = on_the_wall
        .iter()
        .map(|w| (w.start[0].min(w.end[0]), w.start[0].max(w.end[0])))
        .collect();
    spans.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert_eq!(spans.len(), 2, "{spans:?}");
    // The pieces end within a beam's footprint (≤ 2 cm here) of the door's jambs.
    assert!((spans[0].1 - door.0).abs() < 0.02, "{spans:?}");
    assert!((spans[1].0 - door.1).abs() < 0.02, "{spans:?}");
    assert!(spans[0].0 < -2.9 && spans[1].1 > 2.9, "{spans:?}");
    // One face, one opening: the doorway, as wide as it is to the same 2 cm.
    assert_eq!(on_the_wall[0].face, on_the_wall[1].face);
    let openings: Vec<&walls::Gap> = o
        .gaps
        .iter()
        .filter(|g| g.kind == walls::GapKind::Opening)
        .collect();
    assert_eq!(openings.len(), 1, "{:?}", o.gaps);
    assert!(
        (openings[0].width() - 0.9).abs() < 0.04,
        "{:?}",
        openings[0]
    );
    assert!(openings[0].crossings > 10, "{:?}", openings[0]);
    // Station 2 stands in front of the door and sees through it.
    assert!(openings[0].stations.contains(&2), "{:?}", openings[0]);
    // The corner: both walls end at one point, the crossing of their lines, within 5 mm
    // of the true corner (the lines are exact here; the snap closed what the last hits left).
    let west = o
        .walls
        .iter()
        .find(|w| !w.clutter && (w.start[0] + 3.0).abs() < 0.01 && (w.end[0] + 3.0).abs() < 0.01)
        .expect("the wall x = -3");
    let north_end = if west.start[1] > west.end[1] {
        west.start
    } else {
        west.end
    };
    let left = on_the_wall
        .iter()
        .find(|w| w.start[0].min(w.end[0]) < -2.0)
        .unwrap();
    let west_end = if left.start[0] < left.end[0] {
        left.start
    } else {
        left.end
    };
    assert_eq!(north_end, west_end, "{west:?} {left:?}");
    assert!(
        (north_end[0] + 3.0).hypot(north_end[1] - 2.0) < 0.005,
        "{north_end:?}"
    );
    // The column's 4 cm face is clutter, not wall.
    assert!(
        o.walls
            .iter()
            .any(|w| w.clutter && (w.start[1] - 1.9).abs() < 0.01),
        "{:?}",
        o.walls
    );
}

/// The fixture: a 4 m room seen from two stations, in UTM 33N (or local).
pub(crate) fn room_survey(crs: Option<&str>) -> Vec<u8> {
    let frame = crs.unwrap_or("local");
    let (ox, oy) = if crs.is_some() {
        (ROOM[0], ROOM[1])
    } else {
        (0.0, 0.0)
    };
    let poses = [
        pose_record(0, ox, oy, 0.0, frame),
        pose_record(1, ox + 0.4, oy + 0.1, 0.2, frame),
    ];
    let c = |x: f64, y: f64| [ox + x, oy + y];
    let room = [
        [c(-2.0, -2.0), c(2.0, -2.0)],
        [c(2.0, -2.0), c(2.0, 2.0)],
        [c(2.0, 2.0), c(-2.0, 2.0)],
        [c(-2.0, 2.0), c(-2.0, -2.0)],
    ];
    let mut w = SurveyWriter::new().unwrap();
    for p in &poses {
        let iso: Isometry2<f64> = p.pose();
        let n = 72;
        let scan = Scan {
            stamp_ns: p.stamp_ns,
            frame_id: "laser".into(),
            start_angle: -std::f64::consts::PI,
            angle_step: std::f64::consts::TAU / n as f64,
            ranges: (0..n)
                .map(|i| {
                    // Range to the square room along the beam's world direction.
                    let b = -std::f64::consts::PI
                        + std::f64::consts::TAU * i as f64 / n as f64
                        + iso.rotation.angle();
                    square_room_range(p.x - ox, p.y - oy, b)
                })
                .collect(),
            intensities: Vec::new(),
            range_min: 0.05,
            range_max: 10.0,
            range_sigma: Vec::new(),
        };
        w.write(
            topics::STATIONS,
            &Station {
                id: p.station,
                name: p.name.clone(),
                start_ns: p.stamp_ns,
                end_ns: p.stamp_ns + 5 * S,
                scans_fused: 3,
                scan: Some(scan),
            },
        )
        .unwrap();
    }
    for p in &poses {
        w.write(
            topics::FEATURES,
            &features_seen(p, &room, [1e-6, 0.0, 0.0, 1e-6]),
        )
        .unwrap();
    }
    finish_survey(w, &poses, crs)
}

/// Exports `layer` of the room survey (UTM 33N unless `crs` is `None`) into `dir/name`.
fn export(dir: &Path, crs: Option<&str>, layer: &str, name: &str, extra: &[&str]) -> PathBuf {
    let input = dir.join(format!("room-{}.mcap", crs.is_some()));
    if !input.exists() {
        std::fs::write(&input, room_survey(crs)).unwrap();
    }
    let out = dir.join(name);
    stopgo()
        .arg("export")
        .arg(&input)
        .args(["--layer", layer, "-o"])
        .arg(&out)
        .args(extra)
        .assert()
        .success();
    out
}

#[test]
fn the_room_comes_out_as_one_closed_polygon_of_its_area_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let geojson = export(
        dir.path(),
        Some(CRS),
        "rooms",
        "rooms.geojson",
        &["--projected"],
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(geojson).unwrap()).unwrap();
    let rooms = doc["features"].as_array().unwrap();
    assert_eq!(rooms.len(), 1, "{doc}");
    assert_eq!(rooms[0]["geometry"]["type"], "Polygon");
    let ring = rooms[0]["geometry"]["coordinates"][0].as_array().unwrap();
    assert_eq!(ring.first(), ring.last());
    // The 4 × 4 m room, its corners met from 72-beam scans (5° apart).
    let area = rooms[0]["properties"]["area"].as_f64().unwrap();
    assert!((area - 16.0).abs() < 0.01, "{area}");
    assert!((rooms[0]["properties"]["perimeter"].as_f64().unwrap() - 16.0).abs() < 0.01);
    // Its four faces, one piece each, in the faces table.
    let faces =
        std::fs::read_to_string(export(dir.path(), Some(CRS), "faces", "faces.csv", &[])).unwrap();
    let rows: Vec<&str> = faces.lines().skip(1).collect();
    assert_eq!(rows.len(), 4, "{faces}");
    for row in rows {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells[1], "1", "{row}");
        assert!(
            (cells[2].parse::<f64>().unwrap() - 4.0).abs() < 0.01,
            "{row}"
        );
    }
    for name in ["rooms.gpkg", "rooms.shp"] {
        let out = export(dir.path(), Some(CRS), "rooms", name, &[]);
        if let Some(info) = ogrinfo(&out) {
            assert!(info.contains("Geometry: Polygon"), "{name}: {info}");
            assert!(info.contains("Feature Count: 1"), "{name}: {info}");
        }
    }
}

#[test]
fn a_png_of_the_plan_over_a_world_reads_back_as_a_picture_and_truth_wants_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world.geojson");
    let c = |x: f64, y: f64| format!("[{}, {}]", ROOM[0] + x, ROOM[1] + y);
    std::fs::write(
        &world,
        format!(
            r#"{{"type": "FeatureCollection", "features": [{{"type": "Feature", "properties": {{"name": "wall"}}, "geometry": {{"type": "LineString", "coordinates": [{}, {}]}}}}]}}"#,
            c(-2.0, -2.0),
            c(2.0, -2.0)
        ),
    )
    .unwrap();
    let png = export(
        dir.path(),
        Some(CRS),
        "rooms,walls,stations",
        "plan.png",
        &["--truth", world.to_str().unwrap()],
    );
    if let Some(info) = client("gdalinfo", &["--version"])
        .map(|bin| String::from_utf8(Command::new(bin).arg(&png).output().unwrap().stdout).unwrap())
    {
        assert!(
            info.contains("Driver: PNG/Portable Network Graphics"),
            "{info}"
        );
        // A 4 m room and its margins at 1 cm a pixel, three bands.
        assert!(info.contains("Size is 500, 500"), "{info}");
        assert!(info.contains("Band 3"), "{info}");
    }
    let input = dir.path().join("room-true.mcap");
    stopgo()
        .arg("export")
        .arg(&input)
        .args(["--layer", "walls", "-o"])
        .arg(dir.path().join("walls.geojson"))
        .args(["--truth", world.to_str().unwrap()])
        .assert()
        .code(1)
        .stderr(predicates::str::contains("--truth draws under a .png only"));
    assert!(!dir.path().join("walls.geojson").exists());
}

fn ogrinfo(path: &Path) -> Option<String> {
    ogrinfo_listing(path, &["-al", "-so", "-ro"])
}

/// What `ogrinfo` with `args` prints of `path`; `None` without GDAL's tools.
fn ogrinfo_listing(path: &Path, args: &[&str]) -> Option<String> {
    let bin = client("ogrinfo", &["--version"])?;
    let out = Command::new(bin).args(args).arg(path).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(String::from_utf8(out.stdout).unwrap())
}

fn assert_layer(info: &str, geometry: &str, count: usize, crs_id: Option<&str>) {
    assert!(info.contains(&format!("Geometry: {geometry}")), "{info}");
    assert!(info.contains(&format!("Feature Count: {count}")), "{info}");
    if let Some(id) = crs_id {
        assert!(info.contains(id), "no {id} in {info}");
    }
}

/// Layer, output name, extra arguments, geometry, feature count, CRS text ogrinfo shows.
type Case = (
    &'static str,
    &'static str,
    &'static [&'static str],
    &'static str,
    usize,
    &'static str,
);

#[test]
fn ogrinfo_reads_every_vector_format_with_its_crs_geometry_and_count() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [Case; 6] = [
        // GeoJSON is WGS 84 (RFC 7946); --projected names the survey's CRS.
        (
            "walls",
            "walls.geojson",
            &[],
            "Line String",
            4,
            "ID[\"EPSG\",4326]]",
        ),
        (
            "walls",
            "walls-utm.geojson",
            &["--projected"],
            "Line String",
            4,
            "UTM zone 33N",
        ),
        ("stations", "stations.shp", &[], "Point", 2, "UTM zone 33N"),
        (
            "walls",
            "walls.gpkg",
            &[],
            "Line String",
            4,
            "ID[\"EPSG\",32633]]",
        ),
        (
            "trajectory",
            "trajectory.gpkg",
            &[],
            "Line String",
            1,
            "ID[\"EPSG\",32633]]",
        ),
        ("features", "features.shp", &[], "Point", 4, "UTM zone 33N"),
    ];
    for (layer, name, extra, geometry, count, crs) in cases {
        let out = export(dir.path(), Some(CRS), layer, name, extra);
        let Some(info) = ogrinfo(&out) else { return };
        assert_layer(&info, geometry, count, Some(crs));
    }
    for part in ["stations.shx", "stations.dbf", "stations.prj"] {
        assert!(dir.path().join(part).exists(), "{part}");
    }
    // Attributes a surveyor expects, by name.
    let info = ogrinfo(&dir.path().join("walls.gpkg")).unwrap();
    for field in ["length", "sigma_offset", "stations"] {
        assert!(info.contains(&format!("{field}: ")), "{field} in {info}");
    }
}

/// Every field of every layer a GeoPackage holds is described, with its unit, in the
/// schema extension's `gpkg_data_columns`, read back through GDAL.
#[test]
fn a_geopackage_describes_every_field_with_its_unit() {
    let dir = tempfile::tempdir().unwrap();
    let layers = [
        "walls",
        "openings",
        "unobserved",
        "clutter",
        "faces",
        "rooms",
        "points",
        "stations",
        "trajectory",
        "features",
        "poles",
        "poses",
    ];
    for layer in layers {
        let out = export(dir.path(), Some(CRS), layer, &format!("{layer}.gpkg"), &[]);
        let Some(info) = ogrinfo(&out) else { return };
        let fields: Vec<&str> = info
            .lines()
            .filter_map(|l| l.split_once(": ").map(|(name, _)| name))
            .filter(|name| !name.contains(' ') && !name.is_empty())
            .filter(|name| {
                info.contains(&format!("{name}: String"))
                    || info.contains(&format!("{name}: Real"))
                    || info.contains(&format!("{name}: Integer64"))
            })
            .collect();
        assert!(!fields.is_empty(), "{layer}: no fields in {info}");
        let sql = format!(
            "SELECT column_name, name, description FROM gpkg_data_columns WHERE table_name = '{layer}'"
        );
        let described = ogrinfo_listing(&out, &["-ro", "-q", "-sql", &sql]).unwrap();
        for field in fields {
            assert!(
                described.contains(&format!("column_name (String) = {field}\n")),
                "{layer}.{field} is not described: {described}"
            );
        }
        if layer == "stations" {
            for text in [
                "name (String) = σx [m]",
                "description (String) = covariance of x and y, m²",
                "name (String) = azimuth [°]",
            ] {
                assert!(described.contains(text), "{text} in {described}");
            }
        }
    }
}

/// A survey in its local frame never passes for WGS 84: its GeoJSON and GeoPackage open
/// in GDAL with the engineering CRS, and its Shapefile has no `.prj`, with a warning.
#[test]
fn a_local_plan_opens_in_gdal_as_an_engineering_crs() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["walls.geojson", "walls.gpkg"] {
        let out = export(dir.path(), None, "walls", name, &[]);
        let Some(info) = ogrinfo(&out) else { return };
        assert!(
            info.contains("ENGCRS[\"stopgo local frame\"") && !info.contains("4326"),
            "{name}: {info}"
        );
    }
    // The Shapefile cannot say it, and the user is told so.
    let shp = dir.path().join("stations.shp");
    stopgo()
        .arg("export")
        .arg(dir.path().join("room-false.mcap"))
        .args(["--layer", "stations", "-o"])
        .arg(&shp)
        .assert()
        .success()
        .stderr(predicates::str::contains("no .prj is written"));
    assert!(shp.exists() && !dir.path().join("stations.prj").exists());
}

#[test]
fn geojson_in_wgs84_places_the_room_where_utm_33n_says() {
    let dir = tempfile::tempdir().unwrap();
    let out = export(dir.path(), Some(CRS), "poses", "poses.geojson", &[]);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    let c = &doc["features"][0]["geometry"]["coordinates"];
    // UTM 33N (500 100, 4 200 200): east of the central meridian 15° E, about 37.95° N.
    let p = stopgo::geo::Projection::new(CRS).unwrap();
    let (lat, lon) = p.to_geographic(ROOM[0], ROOM[1]).unwrap();
    assert!((c[0].as_f64().unwrap() - lon).abs() < 1e-9, "{c}");
    assert!((c[1].as_f64().unwrap() - lat).abs() < 1e-9, "{c}");
    assert!(
        lon > 15.0 && lon < 15.01 && (lat - 37.95).abs() < 0.05,
        "{lat} {lon}"
    );
    assert!(doc.get("crs").is_none());
}

/// `--datum` carries the sample interior, adjusted in the frame of its first station,
/// into the frame of its control points (`compare`'s fit): its stations come out where the
/// simulator put them, which they do not without it. A survey with a CRS is refused.
#[test]
fn export_datum_writes_the_interior_in_its_control_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let raw = repo("sample-data/interior/raw");
    let f = crate::register::featured(&raw, d, &["laser.clf.gz"]);
    let (c, a) = (d.join("c.mcap"), d.join("a.mcap"));
    crate::register::register_file(&f, &[], &c);
    crate::util::finishes(stopgo().arg("adjust").arg(&c).arg("-o").arg(&a));
    let truth: std::collections::HashMap<u32, [f64; 3]> =
        std::fs::read_to_string(raw.join("truth-poses.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<&str> = l.split(',').collect();
                let n = |k: usize| v[k].parse::<f64>().unwrap();
                (v[0][1..].parse().unwrap(), [n(2), n(3), n(4)])
            })
            .collect();
    // The worst station's distance (m) and heading difference (°) from the truth.
    let worst = |extra: &[&str]| -> (f64, f64) {
        let out = d.join("poses.csv");
        stopgo()
            .arg("export")
            .arg(&a)
            .args(["--layer", "poses", "-o"])
            .arg(&out)
            .args(extra)
            .assert()
            .success();
        std::fs::read_to_string(&out)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<&str> = l.split(',').collect();
                let t = truth[&v[0][1..].parse::<u32>().unwrap()];
                let n = |k: usize| v[k].parse::<f64>().unwrap();
                (
                    (n(2) - t[0]).hypot(n(3) - t[1]),
                    stopgo::model::wrap_angle(n(4) - t[2]).abs().to_degrees(),
                )
            })
            .fold((0.0, 0.0), |w, e| (e.0.max(w.0), e.1.max(w.1)))
    };
    let control = raw.join("control.csv");
    let (position, heading) = worst(&["--datum", control.to_str().unwrap()]);
    assert!(
        position < 0.003 && heading < 0.02,
        "{position} m, {heading}°"
    );
    let (position, _) = worst(&[]);
    assert!(
        position > 0.5,
        "without the datum the plan is in its first station's frame"
    );
    // The poles, in the control's frame, are the world's radiator columns and pillar.
    let poles = d.join("poles.geojson");
    stopgo()
        .arg("export")
        .arg(&a)
        .args([
            "--layer",
            "poles",
            "--datum",
            control.to_str().unwrap(),
            "-o",
        ])
        .arg(&poles)
        .assert()
        .success();
    let json = |path: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let xy = |f: &serde_json::Value| {
        let c = &f["geometry"]["coordinates"];
        [c[0].as_f64().unwrap(), c[1].as_f64().unwrap()]
    };
    let world = json(&repo("sample-data/interior/world.geojson"));
    let circles: Vec<[f64; 2]> = world["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["geometry"]["type"] == "Point")
        .map(xy)
        .collect();
    let found = json(&poles);
    let found: Vec<[f64; 2]> = found["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(xy)
        .collect();
    let near = |p: &[f64; 2], q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < 0.02;
    let seen = circles
        .iter()
        .filter(|c| found.iter().any(|p| near(p, c)))
        .count();
    let spurious = found
        .iter()
        .filter(|p| !circles.iter().any(|c| near(p, c)))
        .count();
    // 71 of 73 and 1 spurious today.
    assert!(
        seen >= 65 && spurious <= 3,
        "{seen} of {} circles, {spurious} spurious",
        circles.len()
    );
    let georeferenced = export(d, Some(CRS), "walls", "w.geojson", &[]);
    let input = georeferenced.with_file_name("room-true.mcap");
    let refused = stopgo()
        .arg("export")
        .arg(&input)
        .args(["--layer", "walls", "-o"])
        .arg(d.join("x.geojson"))
        .args(["--datum", control.to_str().unwrap()])
        .assert()
        .code(1);
    let stderr = String::from_utf8_lossy(&refused.get_output().stderr).to_string();
    assert!(stderr.contains("already in EPSG:32633"), "{stderr}");
    assert!(!d.join("x.geojson").exists());
}

/// A second reader of the DXF, independent of ezdxf: GDAL's DXF driver finds the same
/// walls, point for point, as the projected GeoJSON of the same survey: each piece of the
/// GeoJSON is an edge of one of the DXF's polylines, and there are no others.
#[test]
fn gdal_reads_the_dxf_walls_where_the_geojson_has_them() {
    let dir = tempfile::tempdir().unwrap();
    let dxf = export(dir.path(), Some(CRS), "walls", "walls.dxf", &[]);
    let geojson = export(
        dir.path(),
        Some(CRS),
        "walls",
        "walls.geojson",
        &["--projected"],
    );
    let Some(listing) = ogrinfo_listing(&dxf, &["-al", "-q", "-ro"]) else {
        return;
    };
    let read: Vec<Vec<[f64; 2]>> = listing
        .lines()
        .filter_map(|l| {
            // A LINE comes back with z, a polyline without.
            let l = l.trim();
            l.strip_prefix("LINESTRING Z (")
                .or_else(|| l.strip_prefix("LINESTRING ("))
        })
        .map(|coordinates| {
            coordinates
                .trim_end_matches(')')
                .split(',')
                .map(|p| {
                    let v: Vec<f64> = p.split_whitespace().map(|x| x.parse().unwrap()).collect();
                    [v[0], v[1]]
                })
                .collect()
        })
        .collect();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&geojson).unwrap()).unwrap();
    let written: Vec<Vec<[f64; 2]>> = doc["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            f["geometry"]["coordinates"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
                .collect()
        })
        .collect();
    // GDAL gives a closed polyline its first vertex again at the end.
    let edges: Vec<[[f64; 2]; 2]> = read
        .iter()
        .flat_map(|l| l.windows(2).map(|w| [w[0], w[1]]))
        .collect();
    assert_eq!(edges.len(), written.len(), "{listing}");
    assert!(!edges.is_empty());
    // GDAL prints 15 significant digits: 1e-7 m at E 500 km; a corner is where the first
    // piece at it ends, within the plan's 1 mm.
    let near = |p: &[f64; 2], q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-3;
    for piece in &written {
        let (a, b) = (&piece[0], &piece[piece.len() - 1]);
        assert!(
            edges
                .iter()
                .any(|[p, q]| (near(p, a) && near(q, b)) || (near(p, b) && near(q, a))),
            "{piece:?} is no edge of {listing}"
        );
    }
}

#[test]
fn ezdxf_audits_the_dxf_with_no_errors_and_finds_the_layers() {
    let dir = tempfile::tempdir().unwrap();
    let out = export(dir.path(), Some(CRS), "walls", "walls.dxf", &[]);
    let stations = export(dir.path(), Some(CRS), "stations", "stations.dxf", &[]);
    // A plan: walls, station marks and their labels in one drawing.
    let plan = export(dir.path(), Some(CRS), "walls,stations", "plan.dxf", &[]);
    let python = std::env::var("STOPGO_EZDXF_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| repo("target/venv/bin/python"));
    // recover reads what AutoCAD would refuse and counts what it had to mend.
    let script = "import sys, ezdxf\n\
        from ezdxf import recover\n\
        for f in sys.argv[1:]:\n\
        \x20   doc, mended = recover.readfile(f)\n\
        \x20   a = doc.audit()\n\
        \x20   print(len(mended.errors), len(mended.fixes), len(a.fixes))\n\
        \x20   msp = doc.modelspace()\n\
        \x20   print(len(a.errors), doc.dxfversion, ','.join(sorted(l.dxf.name for l in doc.layers)),\n\
        \x20         len(msp.query('LINE[layer==\"WALLS\"]')),\n\
        \x20         ';'.join('%d%s' % (len(p), 'c' if p.closed else '') for p in msp.query('LWPOLYLINE[layer==\"WALLS\"]')),\n\
        \x20         len(msp.query('POINT[layer==\"STATIONS\"]')),\n\
        \x20         len(msp.query('TEXT[layer==\"LABELS\"]')))\n\
        \x20   lo, hi = doc.header['$EXTMIN'], doc.header['$EXTMAX']\n\
        \x20   print(lo[0], lo[1], hi[0], hi[1])\n";
    if !python.exists()
        || Command::new(&python)
            .args(["-c", "import ezdxf"])
            .status()
            .map_or(true, |s| !s.success())
    {
        assert!(
            std::env::var_os("CI").is_none(),
            "ezdxf is missing at {}; `make target/venv/bin/ezdxf` installs it",
            python.display()
        );
        eprintln!(
            "note: ezdxf not found at {}; test skipped",
            python.display()
        );
        return;
    }
    let o = Command::new(&python)
        .args(["-c", script])
        .arg(&out)
        .arg(&stations)
        .arg(&plan)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // Nothing mended on reading or by the audit (errors, fixes; fixes).
    assert_eq!(lines[0], "0 0 0", "{text}");
    assert_eq!(lines[3], "0 0 0", "{text}");
    // Errors, version (AC1015 = R2000), layers, wall lines, wall polylines (vertices,
    // c when closed: the room's four walls are one), station points, labels.
    assert_eq!(
        lines[1],
        "0 AC1015 0,CLUTTER,Defpoints,FACES,LABELS,OPENINGS,POINTS,POLES,ROOMS,STATIONS,UNOBSERVED,WALLS 0 4c 0 0",
        "{text}"
    );
    assert_eq!(
        lines[4],
        "0 AC1015 0,CLUTTER,Defpoints,FACES,LABELS,OPENINGS,POINTS,POLES,ROOMS,STATIONS,UNOBSERVED,WALLS 0  2 2",
        "{text}"
    );
    // The extents hold the drawing (in UTM, near the room), so a CAD opens on it.
    assert_eq!(lines[6], "0 0 0", "{text}");
    assert_eq!(
        lines[7],
        "0 AC1015 0,CLUTTER,Defpoints,FACES,LABELS,OPENINGS,POINTS,POLES,ROOMS,STATIONS,UNOBSERVED,WALLS 0 4c 2 2",
        "{text}"
    );
    for extents in [lines[2], lines[5], lines[8]] {
        let v: Vec<f64> = extents.split(' ').map(|x| x.parse().unwrap()).collect();
        assert!(v[0] <= v[2] && v[1] <= v[3], "{extents}");
        for (k, corner) in [(0, ROOM[0]), (1, ROOM[1]), (2, ROOM[0]), (3, ROOM[1])] {
            assert!((v[k] - corner).abs() < 20.0, "{extents}");
        }
    }
}

/// Compares text with a golden file, numbers within a relative 1e-9 (floats printed by
/// PROJ, GDAL or libm may differ in the last digits between machines).
fn golden_close(name: &str, actual: &str) {
    let Some(expected) = golden_expected(name, actual) else {
        return;
    };
    let split = |s: &str| -> Vec<String> {
        s.split(|c: char| c.is_whitespace() || "[](){},:\"=".contains(c))
            .filter(|t| !t.is_empty())
            .map(String::from)
            .collect()
    };
    let (a, e) = (split(actual), split(&expected));
    assert_eq!(a.len(), e.len(), "{name}: token count differs:\n{actual}");
    for (x, y) in a.iter().zip(&e) {
        match (x.parse::<f64>(), y.parse::<f64>()) {
            (Ok(u), Ok(v)) => assert!(
                (u - v).abs() <= 1e-9 * u.abs().max(v.abs()).max(1e-3),
                "{name}: {u} vs {v}"
            ),
            _ => assert_eq!(x, y, "{name}"),
        }
    }
}

/// ogrinfo's full listing, without the lines that change from run to run.
fn listing(path: &Path) -> Option<String> {
    let bin = client("ogrinfo", &["--version"])?;
    let out = Command::new(bin)
        .args(["-al", "-ro"])
        .arg(path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    Some(
        text.lines()
            .filter(|l| {
                !l.contains("DBF_DATE") && !l.contains("Open of") && !l.contains("using driver")
            })
            .collect::<Vec<_>>()
            .join("\n"),
    )
}

#[test]
fn every_format_matches_its_golden_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let read = |p: PathBuf| std::fs::read_to_string(p).unwrap();
    golden_close(
        "export-walls.geojson",
        &read(export(d, Some(CRS), "walls", "walls.geojson", &[])),
    );
    golden_close(
        "export-stations-utm.geojson",
        &read(export(
            d,
            Some(CRS),
            "stations",
            "s.geojson",
            &["--projected"],
        )),
    );
    golden_close(
        "export-trajectory-local.geojson",
        &read(export(d, None, "trajectory", "t.geojson", &[])),
    );
    golden_close(
        "export-poses.csv",
        &read(export(d, Some(CRS), "poses", "poses.csv", &[])),
    );
    golden_close(
        "export-points.csv",
        &read(export(d, None, "points", "points.csv", &[])),
    );
    golden_close(
        "export-poses.g2o",
        &read(export(d, None, "poses", "poses.g2o", &[])),
    );
    // DXF: the entities against the golden file, and the whole file byte-identical from
    // run to run (the header's dates are fixed, not the clock's).
    let dxf = read(export(d, Some(CRS), "walls", "walls.dxf", &[]));
    std::thread::sleep(std::time::Duration::from_millis(1100));
    assert_eq!(read(export(d, Some(CRS), "walls", "walls.dxf", &[])), dxf);
    let start = dxf.find("ENTITIES").unwrap();
    let end = start + dxf[start..].find("ENDSEC").unwrap();
    golden_close("export-walls.dxf-entities", &dxf[start..end]);
    let shp = export(d, Some(CRS), "stations", "stations.shp", &[]);
    let gpkg = export(d, Some(CRS), "features", "features.gpkg", &[]);
    if let (Some(a), Some(b)) = (listing(&shp), listing(&gpkg)) {
        golden_close("export-stations.shp.txt", &a);
        golden_close("export-features.gpkg.txt", &b);
    }
}

#[test]
fn poses_csv_has_the_exact_columns_one_row_per_station_in_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        std::fs::read_to_string(export(dir.path(), Some(CRS), "poses", "p.csv", &[])).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "station,time,x,y,heading,sigma_x,sigma_y,covariance_xy,sigma_heading"
    );
    assert_eq!(lines.len(), 3);
    let row: Vec<f64> = lines[2]
        .split(',')
        .skip(1)
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(row[0], 120.0);
    assert!((row[1] - (ROOM[0] + 0.4)).abs() < 1e-9 && (row[3] - 0.2).abs() < 1e-15);
    // σx, σxy (so that the ellipse can be rebuilt) and σθ of the fixture's covariance.
    assert!((row[4] - 2e-3).abs() < 1e-15 && (row[6] - 1e-6).abs() < 1e-18);
    assert!((row[7] - 1e-4).abs() < 1e-15);
}

#[test]
fn export_refuses_a_survey_without_poses_and_a_layer_the_format_cannot_hold() {
    let dir = tempfile::tempdir().unwrap();
    let bare = dir.path().join("bare.mcap");
    let mut w = SurveyWriter::new().unwrap();
    w.write(
        topics::STATIONS,
        &Station {
            id: 0,
            name: "P0".into(),
            start_ns: S,
            end_ns: 2 * S,
            scans_fused: 1,
            scan: None,
        },
    )
    .unwrap();
    std::fs::write(&bare, w.into_bytes().unwrap()).unwrap();
    let room = dir.path().join("room.mcap");
    std::fs::write(&room, room_survey(Some(CRS))).unwrap();
    // Input, layers, output, what the message says; none leaves an output.
    for (input, layers, output, message) in [
        (&bare, "walls", "w.geojson", "no /poses channel"),
        (
            &room,
            "points",
            "p.g2o",
            "points layer cannot be written as g2o",
        ),
        (&room, "walls", "w.xyz", "unknown export format"),
        // Only a DXF holds several layers.
        (
            &room,
            "walls,stations",
            "two.gpkg",
            "2 layers given, and a GeoPackage file holds one",
        ),
    ] {
        stopgo()
            .arg("export")
            .arg(input)
            .args(["--layer", layers, "-o"])
            .arg(dir.path().join(output))
            .assert()
            .code(1)
            .stderr(predicates::str::contains(message));
        assert!(!dir.path().join(output).exists(), "{output}");
    }
}
