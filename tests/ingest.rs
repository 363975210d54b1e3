//! `stopgo ingest` through the real binary: bad input (exit codes, messages, nothing
//! written on failure) and every sample survey's raw folder and real log, checked through
//! `stopgo info --json`.

use crate::util::{repo, stopgo};
use predicates::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A CARMEN log of `n` FLASER lines, 1 s apart, 5 beams each, no odometry.
fn carmen(n: usize) -> String {
    (0..n)
        .map(|k| format!("FLASER 5 1.0 1.1 1.2 1.3 1.4 0 0 0 0 0 0 {k}.0 host {k}.0\n"))
        .collect()
}

fn summary(survey: &Path) -> serde_json::Value {
    let out = stopgo()
        .args(["info", "--json"])
        .arg(survey)
        .assert()
        .success();
    serde_json::from_slice(&out.get_output().stdout).unwrap()
}

fn topics(v: &serde_json::Value) -> Vec<String> {
    v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn malformed_line_stops_with_file_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("laser.clf");
    let text = carmen(3).replace(
        "FLASER 5 1.0 1.1 1.2 1.3 1.4 0 0 0 0 0 0 1.0",
        "FLASER 5 1.0 1.1 x 1.3 1.4 0 0 0 0 0 0 1.0",
    );
    std::fs::write(&log, text).unwrap();
    let out = dir.path().join("out.mcap");
    stopgo()
        .arg("ingest")
        .arg(&log)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(1)
        .stderr(
            predicate::str::starts_with(format!("error: {}:2: expected ", log.display()))
                .and(predicate::str::contains("found 'x'")),
        );
    assert!(!out.exists(), "nothing is written on failure");

    // Lenient: the bad line is skipped and counted, the rest written, exit 3.
    stopgo()
        .args(["ingest", "--lenient", "--stations", "per-scan"])
        .arg(&log)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(3)
        .stderr(
            predicate::str::contains("skipped 1 records")
                .and(predicate::str::contains("1 records dropped")),
        );
    assert_eq!(summary(&out)["scans"], 2);
}

#[test]
fn truncated_gzip_keeps_the_data_before_the_cut_and_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(carmen(2000).as_bytes()).unwrap();
    let bytes = gz.finish().unwrap();
    let log = dir.path().join("laser.clf.gz");
    std::fs::write(&log, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("out.mcap");
    stopgo()
        .args(["ingest", "--stations", "per-scan"])
        .arg(&log)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(3)
        .stderr(predicate::str::contains("ends early"));
    let scans = summary(&out)["scans"].as_u64().unwrap();
    assert!(scans > 0 && scans < 2000, "{scans}");
}

#[test]
fn unknown_format_names_the_file_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, "station 1 by the gate\nstation 2 by the van\n").unwrap();
    let out = dir.path().join("out.mcap");
    stopgo()
        .arg("ingest")
        .arg(&notes)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(1)
        .stderr(predicate::str::starts_with(format!(
            "error: {}: not a format",
            notes.display()
        )));
    assert!(!out.exists());
}

fn ingest(args: &[&str], inputs: &[PathBuf]) -> (tempfile::TempDir, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("survey.mcap");
    stopgo()
        .arg("ingest")
        .args(args)
        .args(inputs)
        .arg("-o")
        .arg(&out)
        .assert()
        .success();
    let v = summary(&out);
    (dir, v)
}

#[test]
fn yard_raw_folder_gives_7_stations_of_3_sweeps_with_both_antennas() {
    let raw = |f: &str| repo("sample-data/yard/raw").join(f);
    let (_dir, v) = ingest(
        &[],
        &[
            raw("laser.scip"),
            raw("gnss-scanner.nmea"),
            raw("gnss-target.nmea"),
        ],
    );
    assert_eq!(v["stations"], 7);
    assert_eq!(
        v["scans_per_station"],
        serde_json::json!([3, 3, 3, 3, 3, 3, 3])
    );
    assert_eq!(v["scans"], 21);
    let t = topics(&v);
    for topic in [
        "/gnss/scanner",
        "/gnss/target",
        "/gnss/scanner/heading",
        "/stations",
        "/scan",
    ] {
        assert!(t.iter().any(|x| x == topic), "{topic} missing from {t:?}");
    }
    assert!(
        v["gnss"]["scanner"]["rtk-fixed"].as_u64().unwrap() > 0,
        "{}",
        v["gnss"]
    );
    assert!(
        v["gnss"]["target"]["rtk-fixed"].as_u64().unwrap() > 0,
        "{}",
        v["gnss"]
    );
}

#[test]
fn interior_raw_log_gives_93_stations() {
    let (_dir, v) = ingest(&[], &[repo("sample-data/interior/raw/laser.clf.gz")]);
    assert_eq!(v["stations"], 93);
    assert!(topics(&v).iter().any(|t| t == "/odom"));
}

#[test]
fn intel_per_scan_gives_910_stations() {
    let (_dir, v) = ingest(
        &["--stations", "per-scan"],
        &[repo("sample-data/real/carmen/intel-corrected.log.gz")],
    );
    assert_eq!(v["stations"], 910);
    assert_eq!(v["beams_per_scan"], serde_json::json!([180, 180]));
}

#[test]
fn gpsd_logs_ingest_with_every_fix() {
    let nmea = |f: &str| repo("sample-data/real/nmea").join(f);
    let (_dir, v) = ingest(
        &["--gnss", &format!("rtk={}", nmea("nmea-rtk.log").display())],
        &[nmea("nmea-rtk.log"), nmea("skytraq-PX1172RH_DS.log")],
    );
    // The fix counts the NMEA reader gives (itself checked against gpsd's decode).
    for (antenna, file) in [("rtk", "nmea-rtk.log"), ("gnss", "skytraq-PX1172RH_DS.log")] {
        let text = std::fs::read_to_string(nmea(file)).unwrap();
        let log =
            stopgo::io::nmea::read(file, stopgo::io::text::numbered(&text), &Default::default())
                .unwrap();
        let n: u64 = v["gnss"][antenna]
            .as_object()
            .unwrap()
            .values()
            .map(|c| c.as_u64().unwrap())
            .sum();
        assert_eq!(n, log.fixes.len() as u64, "{antenna}: {}", v["gnss"]);
        assert!(n > 0);
    }
    assert!(
        topics(&v).iter().any(|t| t == "/gnss/gnss/heading"),
        "SkyTraq HDT heading"
    );
    assert!(topics(&v).iter().any(|t| t.starts_with("/raw/")));
}

#[test]
fn csv_scans_wide_and_long_and_fixes() {
    use stopgo::io::{csv, text::Recovery, text::numbered};
    use stopgo::model::FixQuality;
    let wide = "time,start_angle,angle_step,range_0,range_1,range_2,range_max\n\
                10.5,-1.0,0.5,1.25,0,2.5,4.0\n11.5,-1.0,0.5,1.0,1.5,3.0,4.0\n";
    let long =
        "# one scan of 3 beams\ntime,angle,range\n10.5,-1.0,1.25\n10.5,-0.5,0\n10.5,0.0,2.5\n";
    let a = csv::read_scans(&mut Recovery::strict("w.csv"), numbered(wide), "laser").unwrap();
    let b = csv::read_scans(&mut Recovery::strict("l.csv"), numbered(long), "laser").unwrap();
    assert_eq!(a.len(), 2);
    assert_eq!(b.len(), 1);
    for s in [&a[0], &b[0]] {
        assert_eq!(s.stamp_ns, 10_500_000_000);
        assert_eq!((s.start_angle, s.angle_step), (-1.0, 0.5));
        assert_eq!(s.ranges, vec![1.25, 0.0, 2.5]);
        assert!(s.is_valid(0) && !s.is_valid(1));
    }
    assert_eq!((a[0].range_max, b[0].range_max), (4.0, 2.5));
    let uneven = "time,angle,range\n1,0.0,1\n1,0.1,1\n1,0.3,1\n";
    let e = csv::read_scans(&mut Recovery::strict("u.csv"), numbered(uneven), "laser")
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "u.csv:4: expected evenly spaced beams, angle 0.200000 rad, found '0.3'"
    );

    let fixes = "time,latitude,longitude,height,quality,sigma_e,sigma_n,sigma_u\n\
                 100,38.1,15.6,71.2,rtk-fixed,0.01,0.02,0.03\n101,38.1,15.6,71.2,5,,,\n";
    let f = csv::read_fixes(&mut Recovery::strict("f.csv"), numbered(fixes), "rover").unwrap();
    assert_eq!(
        (f[0].quality, f[1].quality),
        (FixQuality::RtkFixed, FixQuality::RtkFloat)
    );
    assert_eq!(f[0].sigma_en(), (0.01, 0.02));
    assert!((f[0].position_covariance[8] - 9e-4).abs() < 1e-18);
    assert_eq!(f[1].position_covariance_type, 0, "no σ: unknown");
    let bad = fixes.replace("rtk-fixed", "great");
    let e = csv::read_fixes(&mut Recovery::strict("f.csv"), numbered(&bad), "rover")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("f.csv:2: expected a fix quality"), "{e}");
}

#[test]
fn csv_logs_ingest_through_the_binary_by_content() {
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans.txt");
    let mut text = String::from("time,start_angle,angle_step,range_0,range_1,range_2\n");
    for k in 0..6 {
        // Two rests of three identical sweeps, 30 s apart.
        let t = if k < 3 { k as f64 } else { 30.0 + k as f64 };
        let r = if k < 3 { 2.0 } else { 3.0 };
        text.push_str(&format!("{t},-1.0,1.0,{r},{r},{r}\n"));
    }
    std::fs::write(&scans, text).unwrap();
    let fixes = dir.path().join("gnss-pole.csv");
    std::fs::write(
        &fixes,
        "time,latitude,longitude,height,quality\n1,38.1,15.6,71.2,rtk-fixed\n",
    )
    .unwrap();
    let (_d, v) = ingest(&["--stations", "gap=10"], &[scans, fixes]);
    assert_eq!(v["scans"], 6);
    assert_eq!(v["stations"], 2);
    assert_eq!(v["gnss"]["pole"]["rtk-fixed"], 1);
}

#[test]
fn demo_bag_ingests_one_station_per_scan() {
    let (_dir, v) = ingest(
        &["--stations", "per-scan"],
        &[repo("sample-data/real/rosbag/laser_scan_matcher_demo.bag")],
    );
    assert_eq!(v["scans"], 360);
    assert_eq!(v["stations"], 360);
    assert_eq!(v["beams_per_scan"], serde_json::json!([681, 681]));
}

/// A CARMEN log of sweeps of 5 beams at the given times (s), each at the given ranges.
fn carmen_sweeps(sweeps: &[(f64, f64)]) -> String {
    sweeps
        .iter()
        .map(|(t, r)| {
            let ranges: Vec<String> = (0..5)
                .map(|k| format!("{:.3}", r + 0.1 * k as f64))
                .collect();
            format!(
                "FLASER 5 {} 0 0 0 0 0 0 {t:.3} host {t:.3}\n",
                ranges.join(" ")
            )
        })
        .collect()
}

#[test]
fn a_gap_shorter_than_the_dwell_still_cuts_where_the_trolley_moved() {
    // Sweeps 4.5 s apart at one set-up, then a move of 4.3 s to another: `gap=5` alone
    // would fuse the six sweeps of two places into one station.
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("laser.clf");
    let at = |t0: f64, r: f64| [(t0, r), (t0 + 4.5, r), (t0 + 9.0, r)];
    let sweeps = [at(0.0, 1.0), at(13.3, 2.0)].concat();
    std::fs::write(&log, carmen_sweeps(&sweeps)).unwrap();
    let out = dir.path().join("survey.mcap");
    stopgo()
        .args(["ingest", "--stations", "gap=5"])
        .arg(&log)
        .arg("-o")
        .arg(&out)
        .assert()
        .stderr(predicate::str::contains(
            "--stations gap=5: the sweeps at 9.0 s and 13.3 s are 4.3 s apart, but 0 % of \
             their beams agree (at rest: at least 90 %): a new station starts at 13.3 s",
        ));
    let v = summary(&out);
    assert_eq!(v["scans_per_station"], serde_json::json!([3, 3]), "{v}");
    // Sweeps that agree are still one station whatever their gap within `gap=`.
    let same = [at(0.0, 1.0), at(13.3, 1.0)].concat();
    std::fs::write(&log, carmen_sweeps(&same)).unwrap();
    let (_dir, v) = ingest(&["--stations", "gap=5"], &[log]);
    assert_eq!(v["stations"], 1, "{v}");
}
