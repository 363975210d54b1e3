//! The instrument formats against real data (gpsd's expected decodes, the Intel and ACES
//! CARMEN logs) and writer → reader round trips.

use crate::util::repo;
use std::io::Write;
use stopgo::io::text::{Recovery, TextFile, numbered};
use stopgo::io::{Input, carmen, csv, detect, gsi, nmea, scip};
use stopgo::model::FixQuality;

fn real(path: &str) -> TextFile {
    TextFile::read(&Input::Path(repo("sample-data/real").join(path))).unwrap()
}

fn nmea_log(path: &str) -> nmea::NmeaLog {
    let t = real(path);
    let opts = nmea::NmeaOptions {
        antenna: "scanner".into(),
        lenient: false,
    };
    nmea::read(&t.name, t.lines(), &opts).unwrap()
}

/// Ours within `tol` of gpsd's figure, else fails naming the sentence and the quantity.
fn assert_within(sentence: &str, what: &str, ours: f64, theirs: f64, tol: f64) {
    assert!(
        (ours - theirs).abs() <= tol,
        "{sentence}: {what} {ours} vs {theirs}"
    );
}

/// gpsd's status for our quality.
fn gpsd_status(q: FixQuality) -> i64 {
    match q {
        FixQuality::None => 0,
        FixQuality::Single => 1,
        FixQuality::Dgps => 2,
        FixQuality::RtkFixed => 3,
        FixQuality::RtkFloat => 4,
    }
}

/// Walks a gpsd `.chk`: every TPV must match the fix of the latest GGA (position, height,
/// status, and time when it has one), every ATT the latest HDT's heading. Returns the
/// numbers of positions, times and headings compared.
fn check_against_gpsd(log: &nmea::NmeaLog, chk: &str) -> (usize, usize, usize) {
    let (mut positions, mut times, mut headings) = (0, 0, 0);
    let (mut gga, mut hdt) = (0usize, 0usize);
    let mut last = "";
    for line in chk.lines() {
        if line.starts_with('$') {
            last = line;
            gga += usize::from(line.get(3..6) == Some("GGA"));
            hdt += usize::from(line.get(3..6) == Some("HDT"));
            continue;
        }
        if !line.starts_with('{') {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        match v["class"].as_str() {
            Some("TPV") if gga > 0 && v["lat"].is_number() => {
                let fix = &log.fixes[gga - 1];
                let lat = v["lat"].as_f64().unwrap();
                let lon = v["lon"].as_f64().unwrap();
                assert_within(last, "lat", fix.latitude, lat, 1e-9);
                assert_within(last, "lon", fix.longitude, lon, 1e-9);
                let hae = v["altHAE"].as_f64().unwrap();
                assert_within(last, "h", fix.altitude, hae, 1e-4);
                assert_eq!(
                    gpsd_status(fix.quality),
                    v["status"].as_i64().unwrap(),
                    "{last}"
                );
                positions += 1;
                if let Some(iso) = v["time"].as_str() {
                    assert_eq!(
                        iso_of(fix.stamp_ns),
                        iso,
                        "after {last}, fix {}",
                        fix.sentence
                    );
                    times += 1;
                }
            }
            Some("ATT") if hdt > 0 => {
                let want = v["heading"].as_f64().unwrap();
                assert!(
                    (log.headings[hdt - 1].heading_deg - want).abs() < 1e-9,
                    "{last}"
                );
                headings += 1;
            }
            _ => {}
        }
    }
    (positions, times, headings)
}

/// `2020-03-18T13:28:19.600Z` from ns, the way gpsd prints it (ms).
fn iso_of(ns: u64) -> String {
    let s = ns / 1_000_000_000;
    let ms = (ns % 1_000_000_000) / 1_000_000;
    let days = (s / 86_400) as i64;
    let tod = s % 86_400;
    // Inverse of days_from_civil by search over a small range is enough for a test.
    let mut y = 1970;
    while nmea::days_from_civil(y + 1, 1, 1) <= days {
        y += 1;
    }
    let mut m = 1;
    while m < 12 && nmea::days_from_civil(y, m + 1, 1) <= days {
        m += 1;
    }
    let d = days - nmea::days_from_civil(y, m, 1) + 1;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        tod / 3600,
        tod / 60 % 60,
        tod % 60
    )
}

#[test]
fn nmea_rtk_matches_gpsd() {
    let log = nmea_log("nmea/nmea-rtk.log");
    let chk = real("nmea/nmea-rtk.log.chk");
    assert_eq!(log.fixes.len(), 122);
    let (p, t, _) = check_against_gpsd(&log, &chk.text);
    assert!(p >= 120 && t >= 120, "compared {p} positions, {t} times");
    assert!(log.fixes.iter().any(|f| f.quality == FixQuality::RtkFixed));
    assert_eq!(log.raw.len(), 253, "every line kept");
    assert!(log.unknown.is_empty() && log.skipped.is_empty());
}

#[test]
fn skytraq_matches_gpsd_with_heading() {
    let log = nmea_log("nmea/skytraq-PX1172RH_DS.log");
    let chk = real("nmea/skytraq-PX1172RH_DS.log.chk");
    let (p, t, h) = check_against_gpsd(&log, &chk.text);
    assert!(
        p >= 1 && t >= 5 && h >= 5,
        "compared {p} positions, {t} times, {h} headings"
    );
    assert_eq!(
        log.headings.len(),
        9,
        "one heading per epoch (THS and HDT agree)"
    );
    assert_eq!(log.unknown.get("PSTI"), Some(&54));
    assert_eq!(log.unknown.get("GSV"), Some(&42));
    assert!(log.fixes.iter().all(|f| f.quality == FixQuality::RtkFloat));
}

#[test]
fn nmea_writers_round_trip_sub_millimetre() {
    let gga = nmea::Gga {
        time_of_day_s: 86_399.95,
        latitude_deg: -38.123_456_789_01,
        longitude_deg: 15.654_321_012_34,
        quality: 4,
        satellites: 17,
        hdop: 0.7,
        altitude_msl_m: 71.234,
        geoid_separation_m: 44.5,
    };
    let gst = nmea::Gst {
        time_of_day_s: 86_399.95,
        rms_m: 0.01,
        sigma_major_m: 0.012,
        sigma_minor_m: 0.008,
        orientation_deg: 30.0,
        sigma_lat_m: 0.009,
        sigma_lon_m: 0.011,
        sigma_alt_m: 0.02,
    };
    // The RMC just after midnight: the GGA before it belongs to the previous day.
    let rmc = nmea::Rmc {
        time_of_day_s: 0.05,
        date: (2026, 3, 1),
        latitude_deg: gga.latitude_deg,
        longitude_deg: gga.longitude_deg,
        speed_knots: 0.0,
        course_deg: 0.0,
        valid: true,
    };
    let text = [
        gga.to_sentence("GN"),
        gst.to_sentence("GN"),
        nmea::Hdt { heading_deg: 123.4 }.to_sentence("GN"),
        rmc.to_sentence("GN"),
    ]
    .concat();
    assert!(text.starts_with("$GNGGA,235959.95,3807.40740734,S,01539.25926074,E,4,17,"));
    let log = nmea::read("mem", numbered(&text), &Default::default()).unwrap();
    let f = &log.fixes[0];
    // 1e-8 minute is 1.9e-5 m: the written position is good to well below a millimetre.
    assert!((f.latitude - gga.latitude_deg).abs() * 111_000.0 < 1e-4);
    assert!((f.longitude - gga.longitude_deg).abs() * 88_000.0 < 1e-4);
    assert!((f.altitude - 115.734).abs() < 1e-9);
    assert_eq!(
        f.position_covariance_type,
        stopgo::model::gnss::covariance_type::DIAGONAL_KNOWN
    );
    assert!(
        (f.position_covariance[0] - 0.011f64.powi(2)).abs() < 1e-12,
        "east from σ lon"
    );
    assert!(
        (f.position_covariance[4] - 0.009f64.powi(2)).abs() < 1e-12,
        "north from σ lat"
    );
    let day = nmea::days_from_civil(2026, 2, 28) as u64; // 2026-03-01 minus the rollover
    assert_eq!(f.stamp_ns, day * 86_400_000_000_000 + 86_399_950_000_000);
    assert_eq!(log.headings[0].heading_deg, 123.4);
    assert_eq!(log.headings[0].stamp_ns, f.stamp_ns);
}

#[test]
fn nmea_bad_checksum_strict_and_lenient() {
    let good = nmea::Hdt { heading_deg: 1.0 }.to_sentence("GP");
    let text = format!("{good}$GPHDT,2.000,T*00\r\n{good}");
    let err = nmea::read("g.nmea", numbered(&text), &Default::default()).unwrap_err();
    let want = nmea::checksum("GPHDT,2.000,T");
    assert_eq!(
        err.to_string(),
        format!("g.nmea:2: expected checksum {want:02X}, found 00 (--lenient skips such records)")
    );
    let opts = nmea::NmeaOptions {
        lenient: true,
        ..Default::default()
    };
    let log = nmea::read("g.nmea", numbered(&text), &opts).unwrap();
    assert_eq!(log.skipped.get("checksum"), Some(&1));
    assert_eq!(log.raw.len(), 3);
}

fn carmen_log(path: &str) -> carmen::CarmenLog {
    let t = real(path);
    assert!(t.warning.is_none());
    carmen::read(&t.name, t.lines(), &Default::default()).unwrap()
}

#[test]
fn intel_and_aces_logs() {
    let intel = carmen_log("carmen/intel-corrected.log.gz");
    assert_eq!(intel.scans.len(), 910);
    assert_eq!(intel.odometry.len(), 14_541);
    assert_eq!(intel.unknown.get("NEFF"), Some(&910));
    assert_eq!(intel.params.len(), 2);
    let s = &intel.scans[0];
    assert_eq!(s.scan.ranges.len(), 180);
    assert!((s.scan.angle_step - 1f64.to_radians()).abs() < 1e-15);
    assert!((s.scan.start_angle + std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    assert_eq!(s.scan.stamp_ns, 32_906_800_000);
    assert_eq!(s.laser_pose, [0.600266, -0.0320327, -0.354665]);
    let last = intel.scans.last().unwrap().scan.stamp_ns;
    assert!(
        (2_600e9..2_700e9).contains(&(last as f64)),
        "relative seconds, 0–2691 s"
    );
    let aces = carmen_log("carmen/aces-corrected.log.gz");
    assert_eq!(aces.scans.len(), 440);
    assert_eq!(
        aces.params
            .get("simulator_num_readings")
            .map(String::as_str),
        Some("180")
    );
}

#[test]
fn carmen_writers_round_trip() {
    let ranges = [1.23456, 0.0, 7.5];
    let text = [
        carmen::format_flaser(
            &ranges,
            [1.0, 2.0, 0.5],
            [1.1, 2.1, 0.4],
            1_700_000_000.25,
            "sim",
            0.25,
        ),
        carmen::format_robotlaser1(
            -2.0,
            4.0,
            0.01,
            30.0,
            0.01,
            &ranges,
            [1.0, 2.0, 0.5],
            [0.9, 2.0, 0.5],
            1_700_000_000.5,
            "sim",
            0.5,
        ),
        carmen::format_odom(1.0, 2.0, 0.5, 0.1, 0.0, 0.0, 1_700_000_000.75, "sim", 0.75),
    ]
    .concat();
    let log = carmen::read("mem", numbered(&text), &Default::default()).unwrap();
    assert_eq!(log.scans.len(), 2);
    assert_eq!(log.scans[0].scan.ranges, vec![1.2346f32, 0.0, 7.5]);
    assert_eq!(log.scans[0].scan.stamp_ns, 1_700_000_000_250_000_000);
    assert_eq!(log.scans[1].scan.start_angle, -2.0);
    assert_eq!(log.scans[1].robot_pose, [0.9, 2.0, 0.5]);
    assert_eq!(log.odometry[0].stamp_ns, 1_700_000_000_750_000_000);
}

#[test]
fn carmen_bad_line_names_file_and_line() {
    let text = "ODOM 0 0 0 0 0 0 1.0 h 1.0\nODOM 0 zero 0 0 0 0 2.0 h 2.0\n";
    let err = carmen::read("x.clf", numbered(text), &Default::default()).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("x.clf:2: expected odometry y, m, found 'zero'"),
        "{err}"
    );
    let opts = carmen::CarmenOptions {
        lenient: true,
        ..Default::default()
    };
    let log = carmen::read("x.clf", numbered(text), &opts).unwrap();
    assert_eq!(log.odometry.len(), 1);
    assert_eq!(log.skipped.get("malformed ODOM"), Some(&1));
}

#[test]
fn truncated_gzip_keeps_lines_before_the_cut() {
    let bytes = std::fs::read(repo("sample-data/real/carmen/aces-corrected.log.gz")).unwrap();
    let cut = bytes[..bytes.len() / 2].to_vec();
    let t = TextFile::from_bytes("cut.gz".into(), cut).unwrap();
    assert!(t.warning.as_deref().unwrap().contains("ends early"));
    let log = carmen::read(&t.name, t.lines(), &Default::default()).unwrap();
    assert!((100..440).contains(&log.scans.len()), "{}", log.scans.len());
    // Through a real file, too: the reader must not see the cut line.
    let mut f = tempfile::NamedTempFile::new().unwrap();
    f.write_all(&bytes[..bytes.len() / 3]).unwrap();
    let t = TextFile::read(&Input::Path(f.path().to_path_buf())).unwrap();
    assert!(t.text.ends_with('\n'));
}

#[test]
fn scip_round_trip_all_encodings() {
    let g = scip::Geometry::default();
    assert!(
        (g.angle_of_step(f64::from(g.afrt) + 256.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-15
    );
    for v in [0u32, 1, 63, 64, 4095, 262_143] {
        assert_eq!(scip::decode(scip::encode(v, 3).as_bytes()), Some(v));
    }
    assert_eq!(scip::checksum("00"), 'P');
    assert_eq!(scip::checksum("99"), 'b');
    let ranges: Vec<u32> = (0..682)
        .map(|i| if i == 5 { 7 } else { 500 + i * 3 })
        .collect();
    let mut text = scip::format_pp(&g);
    let mut want = Vec::new();
    for (k, cmd) in ["MD", "GD", "MS", "ME"].iter().enumerate() {
        let r = scip::ScanReply {
            command: cmd.to_string(),
            start_step: 44,
            end_step: 725,
            cluster: 1,
            scan_interval: 0,
            remaining: cmd.starts_with('M').then_some(3),
            status: if cmd.starts_with('M') { "99" } else { "00" }.into(),
            timestamp_ms: 0x1FF_FFFF + k as u32, // wraps at 24 bits
            ranges_mm: if *cmd == "MS" {
                ranges.iter().map(|r| r % 4096).collect()
            } else {
                ranges.clone()
            },
            intensities: if *cmd == "ME" {
                (0..682).collect()
            } else {
                Vec::new()
            },
        };
        text.push_str(&format!("# host_ns={}\n", 1_000 + k));
        text.push_str(&scip::format_scan_reply(&r));
        want.push(r);
    }
    assert!(
        text.lines().all(|l| l.len() <= 66),
        "64 data characters + checksum"
    );
    let log = scip::read("cap.scip", numbered(&text), &Default::default()).unwrap();
    assert_eq!(log.geometry.as_ref(), Some(&g));
    assert_eq!(log.scans.len(), 4);
    for (s, r) in log.scans.iter().zip(&want) {
        assert_eq!(s.timestamp_ms, r.timestamp_ms & scip::TIMESTAMP_MASK);
        assert_eq!(s.scan.ranges.len(), 682);
        assert_eq!(s.scan.ranges[5], 0.0, "error code 7 < DMIN is no return");
        assert_eq!(s.scan.ranges[6], (r.ranges_mm[6] as f32) / 1000.0);
        assert!((s.scan.start_angle - g.angle_of_step(44.0)).abs() < 1e-15);
    }
    assert_eq!(log.scans[3].scan.intensities[681], 681.0);
    assert_eq!(log.scans[1].host_ns, Some(1_001));
    // One changed data character breaks its line's checksum: named by file and line.
    let bad_line = text.lines().position(|l| l.len() == 65).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let l = &mut lines[bad_line];
    let c = if l.starts_with('1') { "2" } else { "1" };
    l.replace_range(0..1, c);
    let broken = lines.join("\n") + "\n";
    let err = scip::read("cap.scip", numbered(&broken), &Default::default()).unwrap_err();
    assert!(
        err.to_string()
            .starts_with(&format!("cap.scip:{}: expected checksum", bad_line + 1)),
        "{err}"
    );
}

#[test]
fn gsi_fixtures_both_widths() {
    for (file, width) in [
        ("tests/fixtures/gsi/points-gsi16.gsi", 16),
        ("tests/fixtures/gsi/points-gsi8.gsi", 8),
    ] {
        let text = std::fs::read_to_string(repo(file)).unwrap();
        let blocks = gsi::read(&mut Recovery::strict(file), numbered(&text)).unwrap();
        assert_eq!(blocks.len(), 3, "{file}");
        assert!(blocks.iter().all(|b| b.width == width));
        let b = &blocks[0];
        assert_eq!(b.point_id(), Some("1001"));
        // Hz 123.45678 gon, V 98.76543 gon
        assert!((b.angle(21).unwrap() - 123.456_78 * std::f64::consts::PI / 200.0).abs() < 1e-12);
        assert!((b.angle(22).unwrap() - 98.765_43 * std::f64::consts::PI / 200.0).abs() < 1e-12);
        assert!((b.length(31).unwrap() - 12.345).abs() < 1e-12);
        assert!((b.length(87).unwrap() - 1.3).abs() < 1e-12);
        assert!((b.length(88).unwrap() - 1.524).abs() < 1e-12);
        // Block 2 in sexagesimal degrees and 0.1 mm: 35°45'10.0", 8.7654 m.
        let b = &blocks[1];
        assert!(
            (b.angle(21).unwrap() - (35.0 + 45.0 / 60.0 + 10.0 / 3600.0f64).to_radians()).abs()
                < 1e-12
        );
        assert!((b.length(32).unwrap() - 8.7654).abs() < 1e-12);
        let cps = gsi::to_control_points(&blocks);
        assert_eq!(cps.len(), 1);
        assert_eq!((cps[0].id.as_str(), cps[0].code.as_str()), ("C3", "CORNER"));
        assert!((cps[0].x - 1000.123).abs() < 1e-12 && (cps[0].y - 2000.456).abs() < 1e-12);
        assert!((cps[0].z.unwrap() + 3.21).abs() < 1e-12, "negative height");
        // The writer gives GSI-16 that reads back to the same words.
        let written: String = blocks.iter().map(gsi::format_gsi16_block).collect();
        let again = gsi::read(&mut Recovery::strict("w"), numbered(&written)).unwrap();
        for (a, b) in again.iter().zip(&blocks) {
            assert_eq!(a.words.len(), b.words.len());
            for (wa, wb) in a.words.iter().zip(&b.words) {
                match (&wa.value, &wb.value) {
                    (gsi::GsiValue::Angle(x), gsi::GsiValue::Angle(y))
                    | (gsi::GsiValue::Length(x), gsi::GsiValue::Length(y)) => {
                        assert!((x - y).abs() < 1e-12)
                    }
                    (x, y) => assert_eq!(x, y),
                }
            }
        }
    }
}

#[test]
fn gsi_bad_word_is_a_parse_error() {
    let err = gsi::read(
        &mut Recovery::strict("t.gsi"),
        numbered("*110001+00000000000000P1 21.02x+0000000012345678\n"),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("t.gsi:1: expected a supported unit digit for word 21"),
        "{err}"
    );
}

#[test]
fn csv_control_points_and_perimeters() {
    let text = "# control\nid,x,y,z,sigma_x,sigma_y,code\nC1,10.5,20.25,1.0,0.002,0.003,corner\nC2,11,21,,0.002,0.002,wall\n";
    let cps = csv::read_control_points(&mut Recovery::strict("c.csv"), numbered(text)).unwrap();
    assert_eq!(cps.len(), 2);
    assert_eq!((cps[0].sigma_y, cps[1].z), (0.003, None));
    let back = csv::read_control_points(
        &mut Recovery::strict("w"),
        numbered(&csv::format_control_points(&cps)),
    )
    .unwrap();
    assert_eq!(back, cps);
    let err = csv::read_control_points(
        &mut Recovery::strict("c.csv"),
        numbered("id,x,y\nC1,1,north\n"),
    )
    .unwrap_err();
    assert_eq!(err.to_string(), "c.csv:2: expected y, m, found 'north'");
    let per = csv::read_perimeters(
        "p.csv",
        numbered("id,x,y\nA,0,0\nA,1,0\nA,1,1\nA,0,0\nB,5,5\nB,6,5\n"),
    )
    .unwrap();
    assert_eq!(per.len(), 2);
    assert!(per[0].closed && !per[1].closed);
    let gj = r#"{"type":"FeatureCollection","features":[{"type":"Feature","properties":{"name":"yard"},"geometry":{"type":"Polygon","coordinates":[[[0,0],[4,0],[4,3],[0,0]]]}}]}"#;
    let per = csv::read_geojson_perimeters("p.geojson", gj).unwrap();
    assert_eq!(
        (per[0].id.as_str(), per[0].vertices.len(), per[0].closed),
        ("yard", 4, true)
    );
}

#[test]
fn detects_formats_by_content() {
    use detect::Format;
    let cases = [
        ("nmea/skytraq-PX1172RH_DS.log", Format::Nmea),
        ("nmea/nmea-rtk.log", Format::Nmea),
        ("carmen/intel-corrected.log.gz", Format::Carmen),
    ];
    for (path, want) in cases {
        assert_eq!(detect::detect(&real(path).text), Some(want), "{path}");
    }
    let gsi = std::fs::read_to_string(repo("tests/fixtures/gsi/points-gsi8.gsi")).unwrap();
    assert_eq!(detect::detect(&gsi), Some(Format::Gsi));
    assert_eq!(
        detect::detect(&scip::format_pp(&Default::default())),
        Some(Format::Scip)
    );
    assert_eq!(detect::detect("id,x,y\n"), Some(Format::CsvPoints));
    assert_eq!(detect::detect("hello world\n"), None);
}
