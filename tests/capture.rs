//! `stopgo capture` against device emulators on pseudo terminals: a full unattended
//! recording, a corrupted checksum, an emulator killed mid-scan, a wrong baud rate, the
//! recording process killed, `--probe`.

use crate::util::{repo, stopgo, validate_file};
use std::process::{Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};
use stopgo::capture::emulator::{self, Emulator, EmulatorOptions, NmeaContent, ScipContent};
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::io::scip;
use stopgo::io::text::numbered;
use stopgo::model::{GnssFix, RawLine, Scan, Station};

/// Pty numbers are reused: a capture reopening a vanished device must not find another
/// test's emulator there, so the tests of this module run one at a time.
static PTYS: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> MutexGuard<'static, ()> {
    PTYS.lock().unwrap_or_else(|e| e.into_inner())
}

fn yard(file: &str) -> String {
    std::fs::read_to_string(repo("sample-data/yard/raw").join(file)).unwrap()
}

fn laser(options: EmulatorOptions) -> Emulator {
    let content = ScipContent::read("laser.scip", &yard("laser.scip")).unwrap();
    emulator::scip(content, options, None).unwrap()
}

fn receiver(options: EmulatorOptions) -> Emulator {
    let content = NmeaContent::read("gnss-scanner.nmea", &yard("gnss-scanner.nmea")).unwrap();
    emulator::nmea(content, options, None).unwrap()
}

fn fast() -> EmulatorOptions {
    EmulatorOptions {
        speed: 20.0,
        ..Default::default()
    }
}

/// The yard log's scans, as the emulators serve them in order.
fn log_scans() -> Vec<Scan> {
    scip::read(
        "laser.scip",
        numbered(&yard("laser.scip")),
        &Default::default(),
    )
    .unwrap()
    .scans
    .into_iter()
    .map(|s| s.scan)
    .collect()
}

fn stations_file(dir: &tempfile::TempDir, names: &[&str]) -> String {
    let p = dir.path().join("stations.txt");
    std::fs::write(&p, names.join("\n")).unwrap();
    p.display().to_string()
}

/// A short station plan: 0.1 s dwell, 3 scans and 2 fixes a station, names from `names`.
fn quick_stations(names: &str) -> [&str; 8] {
    [
        "--dwell",
        "0.1s",
        "--scans",
        "3",
        "--fixes",
        "2",
        "--stations",
        names,
    ]
}

fn read(path: &std::path::Path) -> SurveyFile {
    SurveyFile::from_bytes(path.display().to_string(), &std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn emulated_unattended_recording_goes_through_ingest_with_its_stations() {
    let _g = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("desk.mcap");
    let names = stations_file(&dir, &["north gate", "B", "C"]);
    stopgo()
        .args(["capture", "--emulate"])
        .arg(repo("sample-data/yard/raw"))
        .args([
            "--emulate-speed",
            "20",
            "--dwell",
            "0.2s",
            "--scans",
            "3",
            "--fixes",
            "3",
        ])
        .args(["--stations", &names, "-o"])
        .arg(&out)
        .timeout(Duration::from_secs(60))
        .assert()
        .code(0);
    let capture = read(&out);
    assert!(capture.truncated.is_none(), "{:?}", capture.truncated);
    validate_file(&capture);
    let scans: Vec<Scan> = capture.decode(topics::SCAN).unwrap();
    assert_eq!(scans.len(), 9);
    // The emulator serves the log's scans in order: the first station is the log's first.
    let log = log_scans();
    for (got, want) in scans.iter().zip(&log) {
        assert_eq!(got.ranges, want.ranges);
    }
    assert!(scans.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
    // Both antennas, decoded with their GST σ, and every line kept raw.
    for antenna in ["scanner", "target"] {
        let fixes: Vec<GnssFix> = capture.decode(&topics::gnss(antenna)).unwrap();
        assert!(fixes.len() >= 9, "{antenna}: {} fixes", fixes.len());
        assert!(fixes.iter().all(|f| f.position_covariance_type == 2));
        let raw: Vec<RawLine> = capture.decode(&format!("/raw/{antenna}")).unwrap();
        assert!(
            fixes
                .iter()
                .all(|f| raw.iter().any(|l| l.text == f.sentence))
        );
        assert!(raw.iter().enumerate().all(|(i, l)| l.line == i as u64 + 1));
    }
    let raw: Vec<RawLine> = capture.decode("/raw/scip").unwrap();
    assert!(raw.iter().any(|l| l.text.starts_with("PROD:")));
    assert!(raw.iter().any(|l| l.text == "QT"), "QT on exit is recorded");
    // The fixes of the first station are those of the log's first rest (the shared scene).
    let markers: Vec<Station> = capture.decode(topics::STATIONS).unwrap();
    let first_log: Vec<GnssFix> = stopgo::io::nmea::read(
        "gnss-scanner.nmea",
        numbered(&yard("gnss-scanner.nmea")),
        &Default::default(),
    )
    .unwrap()
    .fixes;
    let fixes: Vec<GnssFix> = capture.decode(&topics::gnss("scanner")).unwrap();
    for f in fixes.iter().filter(|f| markers[0].contains(f.stamp_ns)) {
        let d_lat_m = (f.latitude - first_log[0].latitude) * 111_000.0;
        assert!(d_lat_m.abs() < 0.2, "{d_lat_m} m from the log's first rest");
    }

    let ingested = dir.path().join("survey.mcap");
    stopgo()
        .args(["ingest", "--stations", "markers"])
        .arg(&out)
        .arg("-o")
        .arg(&ingested)
        .assert()
        .code(0);
    let survey = read(&ingested);
    validate_file(&survey);
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    let names: Vec<&str> = stations.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["north gate", "B", "C"]);
    assert!(stations.iter().all(|s| s.scans_fused == 3), "{stations:?}");
    assert!(
        !survey.topics_under("/raw/").is_empty(),
        "raw lines travel on"
    );
}

#[test]
fn a_corrupted_checksum_is_counted_and_the_recording_goes_on() {
    let _g = one_at_a_time();
    let lidar = laser(EmulatorOptions {
        corrupt_scan: Some(2),
        ..fast()
    });
    let gnss = receiver(EmulatorOptions {
        corrupt_line: Some(5),
        ..fast()
    });
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bad.mcap");
    let names = stations_file(&dir, &["A", "B"]);
    let assert = stopgo()
        .args(["capture", "--lidar", lidar.path()])
        .args(["--gnss", &format!("scanner={}", gnss.path())])
        .args(quick_stations(&names))
        .arg("-o")
        .arg(&out)
        .timeout(Duration::from_secs(30))
        .assert()
        .code(3);
    let stderr = String::from_utf8_lossy(&assert.get_output().stderr).to_string();
    assert!(stderr.contains("laser: checksum: 1 dropped"), "{stderr}");
    assert!(stderr.contains("scanner: checksum: 1 dropped"), "{stderr}");
    let capture = read(&out);
    let markers: Vec<Station> = capture.decode(topics::STATIONS).unwrap();
    assert_eq!(markers.len(), 2);
    assert!(
        markers.iter().all(|m| m.scans_fused == 3),
        "the bad scan was taken again"
    );
    assert_eq!(capture.decode::<Scan>(topics::SCAN).unwrap().len(), 6);
    // The corrupted line itself is kept raw.
    let raw: Vec<RawLine> = capture.decode("/raw/scanner").unwrap();
    assert!(raw.iter().any(|l| l.line == 5));
}

#[test]
fn an_emulator_killed_mid_scan_leaves_everything_before_the_cut() {
    let _g = one_at_a_time();
    let lidar = laser(EmulatorOptions {
        cut_after: Some(4),
        ..fast()
    });
    let gnss = receiver(fast());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cut.mcap");
    let names = stations_file(&dir, &["A", "B", "C"]);
    let assert = stopgo()
        .args(["capture", "--lidar", lidar.path()])
        .args(["--gnss", &format!("scanner={}", gnss.path())])
        .args(quick_stations(&names))
        .args(["--reopen-timeout", "1s", "-o"])
        .arg(&out)
        .timeout(Duration::from_secs(30))
        .assert()
        .code(3);
    assert!(!lidar.is_running());
    let stderr = String::from_utf8_lossy(&assert.get_output().stderr).to_string();
    assert!(
        stderr.contains("laser lost") && stderr.contains("never came back"),
        "{stderr}"
    );
    let capture = read(&out);
    validate_file(&capture);
    let scans: Vec<Scan> = capture.decode(topics::SCAN).unwrap();
    let log = log_scans();
    assert_eq!(scans.len(), 4, "the four whole scans before the cut");
    for (got, want) in scans.iter().zip(&log) {
        assert_eq!(got.ranges, want.ranges);
    }
    let markers: Vec<Station> = capture.decode(topics::STATIONS).unwrap();
    assert_eq!(
        markers.iter().map(|m| m.scans_fused).collect::<Vec<_>>(),
        [3, 1],
        "A whole, B cut short"
    );
    let raw: Vec<RawLine> = capture.decode("/raw/scip").unwrap();
    assert!(
        raw.iter()
            .any(|l| l.text.starts_with("# stopgo capture: device lost"))
    );
}

#[test]
fn a_wrong_baud_rate_is_a_clear_error() {
    let _g = one_at_a_time();
    let lidar = laser(fast());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.mcap");
    stopgo()
        .args([
            "capture",
            "--lidar",
            &format!("{}:9600", lidar.path()),
            "-o",
        ])
        .arg(&out)
        .timeout(Duration::from_secs(30))
        .assert()
        .code(1)
        .stderr(predicates::str::contains(lidar.path()))
        .stderr(predicates::str::contains("wrong baud rate? (9600 set"));
    assert!(!out.exists(), "no recording is left behind");

    let gnss = receiver(fast());
    stopgo()
        .args([
            "capture",
            "--gnss",
            &format!("scanner={}:4800", gnss.path()),
            "-o",
        ])
        .arg(&out)
        .timeout(Duration::from_secs(30))
        .assert()
        .code(1)
        .stderr(predicates::str::contains(
            "antenna scanner: no NMEA sentence",
        ))
        .stderr(predicates::str::contains("wrong baud rate? (4800 set"));
}

/// An interactive recording (a named station by Enter/Enter) killed without warning keeps
/// all but its last second; Ctrl-C instead finalises the file.
#[test]
fn a_killed_recording_keeps_all_but_its_last_second() {
    let _g = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    for signal in ["-KILL", "-INT"] {
        let out = dir.path().join(format!("live{signal}.mcap"));
        let mut child = Command::new(assert_cmd::cargo::cargo_bin("stopgo"))
            .args(["capture", "--mode", "md", "--emulate"])
            .arg(repo("sample-data/yard/raw"))
            .arg("-o")
            .arg(&out)
            .stdin(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The recording's own messages pace the test, not the machine's speed.
        let (tx, lines) = std::sync::mpsc::channel::<String>();
        let stderr = child.stderr.take().unwrap();
        let reader = std::thread::spawn(move || {
            use std::io::BufRead;
            let mut all = String::new();
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                all.push_str(&line);
                all.push('\n');
                let _ = tx.send(line);
            }
            all
        });
        let wait_for = |prefix: &str| -> String {
            loop {
                let line = lines
                    .recv_timeout(Duration::from_secs(60))
                    .unwrap_or_else(|_| panic!("{signal}: no line starting `{prefix}`"));
                if line.starts_with(prefix) {
                    return line;
                }
            }
        };
        let mut stdin = child.stdin.take().unwrap();
        use std::io::Write;
        wait_for("recording");
        writeln!(stdin, "tree by the gate").unwrap();
        wait_for("station tree by the gate: started");
        std::thread::sleep(Duration::from_millis(1200));
        writeln!(stdin).unwrap();
        let ended = wait_for("station tree by the gate: ");
        let scans_said: u32 = ended
            .trim_start_matches("station tree by the gate: ")
            .split(' ')
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{signal}: `{ended}`"));
        // Recorded after the station: what a kill may lose at most is the last second.
        std::thread::sleep(Duration::from_millis(1500));
        let killed_ns = stopgo::capture::port::now_ns();
        Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        let t = Instant::now();
        let status = child.wait().unwrap();
        let said = reader.join().unwrap();
        assert!(t.elapsed() < Duration::from_secs(10));
        let file = read(&out);
        let markers: Vec<Station> = file.decode(topics::STATIONS).unwrap();
        assert_eq!(markers.len(), 1, "{signal}");
        assert_eq!(markers[0].name, "tree by the gate");
        assert_eq!(markers[0].scans_fused, scans_said, "{said}");
        assert!(scans_said > 0, "{said}");
        let scans: Vec<Scan> = file.decode(topics::SCAN).unwrap();
        let last = scans.last().unwrap().stamp_ns;
        if signal == "-KILL" {
            assert!(file.truncated.is_some());
            assert!(
                killed_ns - last < 1_200_000_000,
                "lost {} s",
                (killed_ns - last) as f64 / 1e9
            );
        } else {
            // Exit 3 only when a device dropped out during the run (a loaded machine can
            // starve the emulator), and then the recording says so.
            match status.code() {
                Some(0) => {}
                Some(3) => assert!(said.contains(" lost ("), "{said}"),
                other => panic!("{signal}: exit {other:?}: {said}"),
            }
            assert!(file.truncated.is_none(), "{:?}", file.truncated);
            validate_file(&file);
        }
    }
}

#[test]
fn probe_tells_a_receiver_from_a_scanner() {
    let _g = one_at_a_time();
    let gnss = receiver(fast());
    stopgo()
        .args(["capture", "--probe", gnss.path()])
        .timeout(Duration::from_secs(30))
        .assert()
        .code(0)
        .stdout(predicates::str::contains(
            "NMEA 0183 GNSS receiver at 115200 baud",
        ))
        .stdout(predicates::str::contains("GGA×"))
        .stdout(predicates::str::contains("rtk-fixed"));
    let lidar = laser(fast());
    stopgo()
        .args(["capture", "--probe", lidar.path()])
        .timeout(Duration::from_secs(30))
        .assert()
        .code(0)
        .stdout(predicates::str::contains(
            "SCIP 2.0 laser scanner at 115200 baud",
        ))
        .stdout(predicates::str::contains("model utm-30lx"));
}

/// A scanner unplugged mid-scan and plugged in again (a udev symlink pointing at the new
/// device): the capture reopens it, records the gap and completes its stations.
#[test]
fn a_device_that_comes_back_is_reopened_and_the_gap_recorded() {
    let _g = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("lidar");
    let first = laser(EmulatorOptions {
        cut_after: Some(4),
        ..fast()
    });
    std::os::unix::fs::symlink(first.path(), &link).unwrap();
    let gnss = receiver(fast());
    let out = dir.path().join("replug.mcap");
    let names = stations_file(&dir, &["A", "B", "C"]);
    let child = Command::new(assert_cmd::cargo::cargo_bin("stopgo"))
        .args(["capture", "--lidar"])
        .arg(&link)
        .args(["--gnss", &format!("scanner={}", gnss.path())])
        .args(quick_stations(&names))
        .args(["--reopen-timeout", "10s", "-o"])
        .arg(&out)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while first.is_running() {
        assert!(t.elapsed() < Duration::from_secs(20), "the cut never came");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let second = laser(fast());
    std::fs::remove_file(&link).unwrap();
    std::os::unix::fs::symlink(second.path(), &link).unwrap();
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("laser back after"), "{stderr}");
    let capture = read(&out);
    let markers: Vec<Station> = capture.decode(topics::STATIONS).unwrap();
    assert_eq!(
        markers.iter().map(|m| m.scans_fused).collect::<Vec<_>>(),
        [3, 3, 3]
    );
    // The scanner restarted its counter: its clock is fitted anew, so the scans after the
    // gap are stamped after it and fall in the stations that counted them (they were put
    // back at the first run's time, all in the second station, and the third had none).
    let scans: Vec<Scan> = capture.decode(topics::SCAN).unwrap();
    assert!(
        scans.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns),
        "{:?}",
        scans.iter().map(|s| s.stamp_ns).collect::<Vec<_>>()
    );
    for m in &markers {
        let held = scans.iter().filter(|s| m.contains(s.stamp_ns)).count();
        assert_eq!(held, 3, "station {}: {held} scans by their stamps", m.name);
    }
    let raw: Vec<RawLine> = capture.decode("/raw/scip").unwrap();
    let lost = raw.iter().position(|l| l.text.contains("device lost"));
    let back = raw
        .iter()
        .position(|l| l.text.contains("device back after"));
    assert!(
        lost.is_some() && back > lost,
        "the gap is in the raw channel"
    );
}

#[test]
fn a_recording_is_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("site.mcap");
    std::fs::write(&out, b"yesterday").unwrap();
    stopgo()
        .args(["capture", "--lidar", "/dev/null", "-o"])
        .arg(&out)
        .assert()
        .code(1)
        .stderr(predicates::str::contains("without --force"));
    assert_eq!(std::fs::read(&out).unwrap(), b"yesterday");
}
