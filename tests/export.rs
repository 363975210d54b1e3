//! `stopgo grid`: the outputs read back by the clients their users have (gdalinfo), the ROS
//! map_server YAML, the `foxglove.Grid` channel, and bad input through the real binary.

use crate::util::*;
use std::path::Path;
use std::process::Command;
use stopgo::algo::grid::{self, Params, StationScan};
use stopgo::io::mcap::{SurveyFile, SurveyWriter, topics};
use stopgo::model::*;

const S: u64 = 1_000_000_000;
const CRS: &str = "EPSG:32633";
/// The room's centre, UTM 33N.
const ROOM: [f64; 2] = [500_100.0, 4_200_200.0];

/// A 4 m square room centred on (0, 0), seen by a 720-beam scanner at `(x, y)`, heading 0.
fn room_scan(stamp_ns: u64, x: f64, y: f64) -> Scan {
    let n = 720;
    let step = std::f64::consts::TAU / n as f64;
    Scan {
        stamp_ns,
        frame_id: "laser".into(),
        start_angle: -std::f64::consts::PI,
        angle_step: step,
        ranges: (0..n)
            .map(|i| square_room_range(x, y, -std::f64::consts::PI + step * i as f64))
            .collect(),
        intensities: Vec::new(),
        range_min: 0.05,
        range_max: 10.0,
        range_sigma: Vec::new(),
    }
}

/// The poses of a two-station survey in UTM 33N (or `local`).
fn poses(frame: &str) -> Vec<PoseRecord> {
    [(0u32, 0.0, 0.0), (1, 0.4, 0.1)]
        .iter()
        .map(|&(id, x, y)| PoseRecord {
            stamp_ns: (100 + 20 * u64::from(id)) * S,
            station: id,
            name: format!("P{id}"),
            frame_id: frame.into(),
            x: ROOM[0] + x,
            y: ROOM[1] + y,
            theta: 0.0,
            covariance: [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-8],
            block: 0,
            constraints: 0,
            controlled: false,
        })
        .collect()
}

/// A survey with two stations of the room, placed by `poses` (none when empty), with the
/// survey's CRS when it is not local.
fn survey(poses: &[PoseRecord], crs: Option<&str>) -> Vec<u8> {
    let mut w = SurveyWriter::new().unwrap();
    for id in 0..2u32 {
        let t0 = (100 + 20 * u64::from(id)) * S;
        w.write(
            topics::STATIONS,
            &Station {
                id,
                name: format!("P{id}"),
                start_ns: t0,
                end_ns: t0 + 5 * S,
                scans_fused: 1,
                scan: Some(room_scan(
                    t0,
                    [0.0, 0.4][id as usize],
                    [0.0, 0.1][id as usize],
                )),
            },
        )
        .unwrap();
    }
    finish_survey(w, poses, crs)
}

/// The grid the library makes of the same input, for expected figures.
fn expected_grid(poses: &[PoseRecord], resolution: f64) -> stopgo::model::grid::Grid {
    let scans: Vec<Scan> = poses
        .iter()
        .map(|p| room_scan(p.stamp_ns, p.x - ROOM[0], p.y - ROOM[1]))
        .collect();
    let placed: Vec<StationScan<'_>> = poses
        .iter()
        .zip(&scans)
        .map(|(p, scan)| StationScan {
            pose: p.pose(),
            scan,
        })
        .collect();
    grid::build(
        &placed,
        &Params {
            resolution,
            ..Params::default()
        },
    )
    .unwrap()
    .grid
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn geotiff_has_the_crs_pixel_size_and_origin_gdalinfo_reports() {
    let Some(gdalinfo) = client("gdalinfo", &["--version"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let poses = poses(CRS);
    let input = write(dir.path(), "s.mcap", &survey(&poses, Some(CRS)));
    let tif = dir.path().join("plan.tif");
    stopgo()
        .args(["grid", "--resolution", "0.05", "-o"])
        .arg(&tif)
        .arg(&input)
        .assert()
        .success();
    let out = Command::new(gdalinfo)
        .arg("-json")
        .arg(&tif)
        .output()
        .unwrap();
    assert!(out.status.success());
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(
        wkt.contains("UTM zone 33N") && wkt.contains(r#"ID["EPSG",32633]"#),
        "{wkt}"
    );
    let g = expected_grid(&poses, 0.05);
    let gt: Vec<f64> = info["geoTransform"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let top = g.origin[1] + g.height as f64 * 0.05;
    for (a, b) in gt.iter().zip([g.origin[0], 0.05, 0.0, top, 0.0, -0.05]) {
        assert!((a - b).abs() < 1e-9, "geotransform {gt:?}");
    }
    assert_eq!(info["size"], serde_json::json!([g.width, g.height]));
    let band = &info["bands"][0];
    assert_eq!(band["type"], "Float32");
    assert_eq!(band["noDataValue"], "NaN");
    // The 4 m room and a margin of two cells around it.
    assert!(g.width as f64 * 0.05 > 4.0 && g.width as f64 * 0.05 < 4.4);
}

#[test]
fn trinary_geotiff_marks_walls_occupied_and_the_room_free() {
    let Some(_) = client("gdalinfo", &["--version"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let poses = poses(CRS);
    let input = write(dir.path(), "s.mcap", &survey(&poses, Some(CRS)));
    let tif = dir.path().join("t.tif");
    stopgo()
        .args(["grid", "--values", "trinary", "-o"])
        .arg(&tif)
        .arg(&input)
        .assert()
        .success();
    let ds = gdal::Dataset::open(&tif).unwrap();
    let band = ds.rasterband(1).unwrap();
    let (w, h) = ds.raster_size();
    let cells = band.read_as::<u8>((0, 0), (w, h), (w, h), None).unwrap();
    let gt = ds.geo_transform().unwrap();
    let at = |x: f64, y: f64| {
        let c = ((x - gt[0]) / gt[1]) as usize;
        let r = ((y - gt[3]) / gt[5]) as usize;
        cells.data()[r * w + c]
    };
    let [x0, y0] = ROOM;
    assert_eq!(at(x0 + 1.0, y0), 0, "inside the room: free");
    // The wall at x = 2 m: its returns fall on either side of the cell boundary there.
    let wall = [at(x0 + 2.01, y0 + 0.5), at(x0 + 1.99, y0 + 0.5)];
    assert!(wall.contains(&100), "east wall: occupied, got {wall:?}");
    assert_eq!(at(x0 + 2.08, y0 + 0.5), 255, "outside the room: unknown");
    assert_eq!(band.no_data_value(), Some(255.0));
}

#[test]
fn ros_map_yaml_has_every_field_map_server_needs() {
    let dir = tempfile::tempdir().unwrap();
    let poses = poses("local");
    let input = write(dir.path(), "s.mcap", &survey(&poses, None));
    let yaml = dir.path().join("map.yaml");
    stopgo()
        .args(["grid", "--resolution", "0.1", "-o"])
        .arg(&yaml)
        .arg(&input)
        .assert()
        .success();
    let text = std::fs::read_to_string(&yaml).unwrap();
    let g = expected_grid(&poses, 0.1);
    let fields: std::collections::BTreeMap<&str, &str> =
        text.lines().filter_map(|l| l.split_once(": ")).collect();
    for key in [
        "image",
        "mode",
        "resolution",
        "origin",
        "negate",
        "occupied_thresh",
        "free_thresh",
    ] {
        assert!(fields.contains_key(key), "{key} missing from\n{text}");
    }
    assert_eq!(fields["image"], "map.pgm");
    assert_eq!(fields["resolution"], "0.1");
    assert_eq!(
        fields["origin"],
        format!("[{}, {}, 0.0]", g.origin[0], g.origin[1])
    );
    let pgm = std::fs::read(dir.path().join("map.pgm")).unwrap();
    let header = format!("P5\n{} {}\n255\n", g.width, g.height);
    assert!(pgm.starts_with(header.as_bytes()));
    assert_eq!(pgm.len(), header.len() + g.width * g.height);
    // Grey levels read back through the YAML's thresholds as map_server does.
    let occ = |v: u8| (255.0 - f64::from(v)) / 255.0;
    let (occupied, free): (f64, f64) = (
        fields["occupied_thresh"].parse().unwrap(),
        fields["free_thresh"].parse().unwrap(),
    );
    let pixels = &pgm[header.len()..];
    for (level, want) in [(0u8, "occupied"), (254, "free"), (205, "unknown")] {
        assert!(pixels.contains(&level), "no {want} pixel");
        let got = match occ(level) {
            p if p > occupied => "occupied",
            p if p < free => "free",
            _ => "unknown",
        };
        assert_eq!(got, want, "grey {level}");
    }
    golden("grid-map.yaml", &text);
}

#[test]
fn mcap_output_adds_a_foxglove_grid_that_validates() {
    let dir = tempfile::tempdir().unwrap();
    let poses = poses("local");
    let input = write(dir.path(), "s.mcap", &survey(&poses, None));
    let out = dir.path().join("g.mcap");
    stopgo()
        .args(["grid", "--resolution", "0.1", "-o"])
        .arg(&out)
        .arg(&input)
        .assert()
        .success();
    let file = SurveyFile::read(&stopgo::io::Input::Path(out)).unwrap();
    validate_file(&file);
    let grids: Vec<GridMessage> = file.decode(topics::GRID).unwrap();
    let g = expected_grid(&poses, 0.1);
    assert_eq!(grids.len(), 1);
    assert_eq!(grids[0].column_count as usize, g.width);
    assert_eq!(grids[0].data.len(), 4 * g.width * g.height);
    assert_eq!(grids[0].pose.position.x, g.origin[0]);
    assert_eq!(file.decode::<Station>(topics::STATIONS).unwrap().len(), 2);
}

#[test]
fn grid_output_is_byte_identical_across_runs_and_thread_counts() {
    let dir = tempfile::tempdir().unwrap();
    let input = write(dir.path(), "s.mcap", &survey(&poses("local"), None));
    let run = |threads: &str, sub: &str| {
        let d = dir.path().join(sub);
        std::fs::create_dir(&d).unwrap();
        let p = d.join("map.yaml");
        stopgo()
            .args(["--threads", threads, "grid", "-o"])
            .arg(&p)
            .arg(&input)
            .assert()
            .success();
        (
            std::fs::read(&p).unwrap(),
            std::fs::read(d.join("map.pgm")).unwrap(),
        )
    };
    assert_eq!(run("1", "a"), run("2", "b"));
}

#[test]
fn grid_without_poses_fails_naming_the_missing_stage() {
    let dir = tempfile::tempdir().unwrap();
    let input = write(dir.path(), "s.mcap", &survey(&[], None));
    let tif = dir.path().join("g.tif");
    stopgo()
        .args(["grid", "-o"])
        .arg(&tif)
        .arg(&input)
        .assert()
        .code(1)
        .stderr(predicates::str::contains("no /poses channel"));
    assert!(!tif.exists(), "no output on failure");
    stopgo()
        .args(["grid", "-o", "g.bmp"])
        .arg(&input)
        .assert()
        .code(1)
        .stderr(predicates::str::contains("unknown grid format `.bmp`"));
}

#[test]
fn a_station_without_a_pose_is_left_out_with_exit_code_3() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = poses("local");
    p.truncate(1);
    let input = write(dir.path(), "s.mcap", &survey(&p, None));
    stopgo()
        .args(["grid", "-o"])
        .arg(dir.path().join("g.png"))
        .arg(&input)
        .assert()
        .code(3)
        .stderr(predicates::str::contains("P1"));
    let png = std::fs::read(dir.path().join("g.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
}
