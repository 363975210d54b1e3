//! Test helpers: the real binary, fixtures, schema validation, a small survey of every type.

use std::path::PathBuf;
use stopgo::io::mcap::{SurveyFile, SurveyWriter, schema, topics};
use stopgo::model::*;

/// The `stopgo` binary under test: `STOPGO_BIN` when set (worktrees sharing one target
/// directory overwrite each other's `target/debug/stopgo`), else cargo's.
pub fn stopgo() -> assert_cmd::Command {
    match std::env::var_os("STOPGO_BIN") {
        Some(bin) => assert_cmd::Command::new(bin),
        None => assert_cmd::Command::cargo_bin("stopgo").expect("the stopgo binary is built"),
    }
}

/// Runs a stage that may finish with data dropped: exit 0 or 3, else the test fails
/// with the stage's stderr.
pub fn finishes(cmd: &mut assert_cmd::Command) {
    let out = cmd.output().expect("the stage runs");
    assert!(
        matches!(out.status.code(), Some(0 | 3)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Ends a survey being written: its poses, then its CRS as survey metadata when it has one.
pub fn finish_survey(mut w: SurveyWriter, poses: &[PoseRecord], crs: Option<&str>) -> Vec<u8> {
    for p in poses {
        w.write(topics::POSES, p).unwrap();
    }
    if let Some(crs) = crs {
        w.metadata(
            stopgo::io::mcap::SURVEY_METADATA,
            [("crs".to_string(), crs.to_string())].into(),
        )
        .unwrap();
    }
    w.into_bytes().unwrap()
}

/// Exact range from (x, y) along `bearing` to the walls of a 4 m square room centred on
/// the origin: the test fixtures' scans.
pub fn square_room_range(x: f64, y: f64, bearing: f64) -> f32 {
    let (s, c) = bearing.sin_cos();
    let tx = ((2.0 * c.signum() - x) / c).abs();
    let ty = ((2.0 * s.signum() - y) / s).abs();
    tx.min(ty) as f32
}

/// A file under the repository root.
pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// Compares `actual` with a golden file; `STOPGO_BLESS=1` rewrites it instead.
pub fn golden(name: &str, actual: &str) {
    if let Some(expected) = golden_expected(name, actual) {
        let path = repo("tests/golden").join(name);
        assert_eq!(actual, expected, "differs from {}", path.display());
    }
}

/// The text of a golden file to compare `actual` with, or `None` when `STOPGO_BLESS=1`
/// and the file was rewritten with `actual` instead.
pub fn golden_expected(name: &str, actual: &str) -> Option<String> {
    let path = repo("tests/golden").join(name);
    if std::env::var_os("STOPGO_BLESS").is_some() {
        std::fs::write(&path, actual).unwrap();
        return None;
    }
    let expected = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (run with STOPGO_BLESS=1)", path.display()));
    Some(expected)
}

/// Validates one JSON value against our schema of that name.
pub fn validate(schema_name: &str, value: &serde_json::Value) -> Result<(), String> {
    let def = schema(schema_name).ok_or_else(|| format!("no schema {schema_name}"))?;
    let schema: serde_json::Value = serde_json::from_str(def.text).map_err(|e| e.to_string())?;
    let validator = jsonschema::validator_for(&schema).map_err(|e| e.to_string())?;
    let errors: Vec<String> = validator
        .iter_errors(value)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors.join("; "))
    }
}

/// Validates every message of a survey file against the schema its channel names.
pub fn validate_file(file: &SurveyFile) {
    for (i, m) in file.messages.iter().enumerate() {
        let c = &file.channels[m.channel];
        let value: serde_json::Value = serde_json::from_slice(&m.data)
            .unwrap_or_else(|e| panic!("message {i} on {} is not JSON: {e}", c.topic));
        validate(&c.schema_name, &value)
            .unwrap_or_else(|e| panic!("message {i} on {} ({}): {e}", c.topic, c.schema_name));
    }
}

/// A scan of `n` beams over a full turn, ranges from a formula.
pub fn scan(stamp_ns: u64, n: usize) -> Scan {
    Scan {
        stamp_ns,
        frame_id: "laser".into(),
        start_angle: -std::f64::consts::PI,
        angle_step: std::f64::consts::TAU / n as f64,
        ranges: (0..n).map(|i| 2.0 + (i % 7) as f32 * 0.125).collect(),
        intensities: Vec::new(),
        range_min: 0.05,
        range_max: 7.5,
        range_sigma: Vec::new(),
    }
}

/// A fix at the seed-000 yard.
pub fn fix(stamp_ns: u64, antenna: &str, quality: FixQuality) -> GnssFix {
    GnssFix {
        stamp_ns,
        antenna: antenna.into(),
        latitude: 38.1234567,
        longitude: 15.6543210,
        altitude: 71.25,
        position_covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 4e-4],
        position_covariance_type: gnss::covariance_type::DIAGONAL_KNOWN,
        quality,
        satellites: 14,
        hdop: Some(0.8),
        sentence: "GGA".into(),
    }
}

const S: u64 = 1_000_000_000;

/// A small survey with a message of every type we write (2 stations).
pub fn tiny_survey() -> Vec<u8> {
    let mut w = SurveyWriter::new().unwrap();
    for k in 0..4u64 {
        w.write(
            topics::SCAN,
            &scan(1_000 * S + k * S / 10 + 20 * S * (k / 2), 360),
        )
        .unwrap();
    }
    for (id, t0) in [(0u32, 1_000 * S), (1, 1_020 * S)] {
        let station = Station {
            id,
            name: format!("S{id}"),
            start_ns: t0,
            end_ns: t0 + 10 * S,
            scans_fused: 2,
            scan: Some(Scan {
                range_sigma: vec![0.002; 360],
                ..scan(t0, 360)
            }),
        };
        w.write(topics::STATIONS, &station).unwrap();
        for e in 0..3u64 {
            let q = if e == 2 {
                FixQuality::RtkFloat
            } else {
                FixQuality::RtkFixed
            };
            w.write(&topics::gnss("scanner"), &fix(t0 + e * S, "scanner", q))
                .unwrap();
            w.write(
                &topics::gnss("target"),
                &fix(t0 + e * S, "target", FixQuality::RtkFixed),
            )
            .unwrap();
        }
        w.write(
            &format!("{}/heading", topics::gnss("scanner")),
            &GnssHeading {
                stamp_ns: t0,
                antenna: "scanner".into(),
                heading_deg: 244.28,
                sigma_deg: Some(0.1),
                sentence: "HDT".into(),
            },
        )
        .unwrap();
        w.write(
            topics::FEATURES,
            &Features {
                stamp_ns: t0,
                station: id,
                jump_edges: vec![JumpEdge {
                    position: Xy { x: 1.0, y: 0.5 },
                    beam: 12,
                    background_after: true,
                }],
                lines: vec![LineSegment {
                    alpha: 0.1,
                    r: 2.0,
                    covariance: [1e-6, 0.0, 0.0, 4e-6],
                    misfit: None,
                    start: Xy { x: 2.0, y: -1.0 },
                    end: Xy { x: 1.8, y: 1.0 },
                    points: 40,
                    first_beam: 100,
                    last_beam: 139,
                }],
                corners: vec![Corner {
                    position: Xy { x: 1.8, y: 1.0 },
                    covariance: [1e-6, 0.0, 0.0, 1e-6],
                    direction_prev: 1.67,
                    direction_next: 3.1,
                    line_prev: 0,
                    line_next: 0,
                }],
                poles: vec![Pole {
                    center: Xy { x: -1.0, y: 2.0 },
                    radius: 0.1,
                    covariance: [1e-6, 0.0, 0.0, 1e-6],
                    points: 9,
                }],
            },
        )
        .unwrap();
        let pose = PoseRecord {
            stamp_ns: t0,
            station: id,
            name: format!("S{id}"),
            frame_id: "local".into(),
            x: f64::from(id) * 1.5,
            y: 0.25,
            theta: 0.5,
            covariance: [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-8],
            block: 0,
            constraints: 0,
            controlled: false,
        };
        w.write(topics::POSES, &pose).unwrap();
        w.write(topics::TF, &FrameTransform::of(&pose)).unwrap();
        w.write(
            topics::ODOM,
            &Odometry {
                stamp_ns: t0,
                x: f64::from(id),
                y: 0.0,
                theta: 0.0,
            },
        )
        .unwrap();
        w.write(
            "/raw/gnss-scanner.nmea",
            &RawLine {
                stamp_ns: t0,
                source: "gnss-scanner.nmea".into(),
                line: u64::from(id) + 1,
                text: "$GPGGA,...".into(),
            },
        )
        .unwrap();
    }
    w.write(
        topics::CONSTRAINTS,
        &Constraint {
            stamp_ns: 1_020 * S,
            from: 0,
            to: 1,
            x: 1.5,
            y: 0.0,
            theta: 0.0,
            information: [1e6, 0.0, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0, 1e8],
            method: "plicp".into(),
            iterations: 7,
            inlier_ratio: 0.97,
            rms: 0.0021,
            s0: 1.05,
            correspondences: 321,
            degenerate: false,
        },
    )
    .unwrap();
    for id in 0..2u32 {
        w.write(
            topics::SCAN_COVARIANCE,
            &ScanCovariance {
                stamp_ns: 1_000 * S + u64::from(id) * 10 * S,
                station: id,
                covariance: [4e-8, 1e-9, 0.0, 1e-9, 3e-8, 0.0, 0.0, 0.0, 2e-10],
                lines: 6,
            },
        )
        .unwrap();
    }
    w.write(
        topics::GRID,
        &GridMessage {
            timestamp: 1_020 * S,
            frame_id: "local".into(),
            pose: grid::GridPose {
                position: scan::WireVec3 {
                    x: -1.0,
                    y: -1.0,
                    z: 0.0,
                },
                orientation: scan::WireQuat::yaw(0.0),
            },
            column_count: 2,
            cell_size: grid::CellSize { x: 0.05, y: 0.05 },
            row_stride: 8,
            cell_stride: 4,
            fields: vec![grid::GridField {
                name: "probability".into(),
                offset: 0,
                numeric_type: grid::FLOAT32,
            }],
            data: [0.12f32, 0.97, f32::NAN, 0.5]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        },
    )
    .unwrap();
    w.write(
        topics::CONTROL,
        &ControlPoint {
            id: "C1".into(),
            x: 3.0,
            y: 4.0,
            z: Some(0.0),
            sigma_x: 0.002,
            sigma_y: 0.002,
            sigma_z: None,
            code: "corner".into(),
        },
    )
    .unwrap();
    w.metadata(
        stopgo::io::mcap::PROVENANCE,
        [
            ("stage", "ingest"),
            ("version", "0.1.0"),
            ("parameters", r#"{"stations":"markers"}"#),
            ("inputs", r#"["raw/laser.scip"]"#),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect(),
    )
    .unwrap();
    w.into_bytes().unwrap()
}

/// A client tool (gdalinfo, ogrinfo), or `None` with a note when it is missing outside CI;
/// in CI a missing tool fails the test, since `.ci/run` installs it.
pub fn client(program: &str, probe: &[&str]) -> Option<String> {
    let found = std::process::Command::new(program)
        .args(probe)
        .output()
        .is_ok_and(|o| o.status.success());
    if found {
        return Some(program.to_string());
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "{program} is missing; CI must install it (.ci/run, make test)"
    );
    eprintln!("note: {program} not found; test skipped (CI fails instead)");
    None
}
