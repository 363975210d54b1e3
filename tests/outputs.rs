//! Every output flag of every subcommand pointed at one of the run's own inputs, or at
//! another output: each run must refuse with exit 1 before writing, leave every input
//! byte-identical and leave no file behind.

use crate::util::{stopgo, tiny_survey};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The files of a scratch directory and their bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            let bytes = if p.is_dir() {
                Vec::new()
            } else {
                std::fs::read(&p).unwrap()
            };
            (p, bytes)
        })
        .collect()
}

#[test]
fn every_output_flag_refuses_an_input_or_another_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let file = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p.display().to_string()
    };
    let survey = file("survey.mcap", &tiny_survey());
    let graph = file("graph.g2o", b"VERTEX_SE2 0 0 0 0\nFIX 0\n");
    let instruments = file("instruments.json", br#"{"antennas": {}}"#);
    let control = file("control.csv", b"id,x,y\nA,1,2\n");
    let perimeter = file("perimeter.csv", b"id,x,y\nP,0,0\nP,1,0\nP,1,1\n");
    let world = file(
        "world.geojson",
        br#"{"type":"FeatureCollection","features":[{"type":"Feature","properties":{},"geometry":{"type":"LineString","coordinates":[[0,0],[5,0],[5,5]]}}]}"#,
    );
    let stations = file("stations.csv", b"name,x,y,heading_deg\nS1,1,1,0\n");
    let nmea = file("gnss.nmea", b"$GPGGA,,,,,,0,,,,,,,,*66\n");
    let dbf = file("walls.dbf", b"not a survey");
    let pgm = file("grid.pgm", b"P5\n1 1\n255\n\0");
    // The same file by another spelling: symlinks and `..` resolve to one file.
    let survey_link = d.join("link.mcap");
    std::os::unix::fs::symlink(&survey, &survey_link).unwrap();
    let survey_link = survey_link.display().to_string();
    let dotted = format!(
        "{}/../{}/survey.mcap",
        d.display(),
        d.file_name().unwrap().to_string_lossy()
    );
    let out = d.join("out.mcap").display().to_string();
    let sim_dir = d.display().to_string();

    let s = |v: &[&str]| v.iter().map(|a| a.to_string()).collect::<Vec<_>>();
    let overwrite = "overwrite the input";
    let twice = "two outputs";
    let cases: Vec<(Vec<String>, &str)> = vec![
        (s(&["features", &survey, "-o", &survey]), overwrite),
        (s(&["features", &survey, "-o", &survey_link]), overwrite),
        (s(&["features", &survey, "-o", &dotted]), overwrite),
        (
            s(&["features", &survey, "-o", &out, "--geojson", &survey]),
            overwrite,
        ),
        (s(&["register", &survey, "-o", &survey]), overwrite),
        (
            s(&["register", &survey, "-o", &out, "--report", &survey]),
            overwrite,
        ),
        (
            s(&["register", &survey, "-o", &out, "--g2o", &survey]),
            overwrite,
        ),
        (
            s(&["register", &survey, "-o", &out, "--report", &out]),
            twice,
        ),
        (s(&["adjust", &survey, "-o", &survey]), overwrite),
        (
            s(&["adjust", &survey, "-o", &out, "--report", &survey]),
            overwrite,
        ),
        (s(&["adjust", &survey, "-o", &out, "--report", &out]), twice),
        (
            s(&["adjust", "--g2o", &graph, "--out-g2o", &graph]),
            overwrite,
        ),
        (
            s(&["adjust", "--g2o", &graph, "--report", &graph]),
            overwrite,
        ),
        (s(&["georef", &survey, "-o", &survey]), overwrite),
        (
            s(&["georef", &survey, "-o", &out, "--report", &survey]),
            overwrite,
        ),
        (
            s(&[
                "georef",
                &survey,
                "-o",
                &out,
                "--instruments",
                &instruments,
                "--report",
                &instruments,
            ]),
            overwrite,
        ),
        (s(&["grid", &survey, "-o", &survey]), overwrite),
        (
            s(&[
                "grid",
                &pgm,
                "-o",
                &d.join("grid.yaml").display().to_string(),
            ]),
            overwrite,
        ),
        (
            s(&[
                "export",
                &dbf,
                "-o",
                &d.join("walls.shp").display().to_string(),
                "--layer",
                "walls",
            ]),
            overwrite,
        ),
        (s(&["compare", &survey, "--json", &survey]), overwrite),
        (s(&["compare", &survey, "--report", &survey]), overwrite),
        (s(&["compare", &survey, "--markdown", &survey]), overwrite),
        (
            s(&[
                "compare",
                &survey,
                "--control",
                &control,
                "--json",
                &control,
            ]),
            overwrite,
        ),
        (
            s(&[
                "compare",
                &survey,
                "--perimeter",
                &perimeter,
                "--report",
                &perimeter,
            ]),
            overwrite,
        ),
        (
            s(&["compare", &survey, "--json", &out, "--markdown", &out]),
            twice,
        ),
        (s(&["plan", &survey, "-o", &survey]), overwrite),
        (
            s(&["plan", "--explore", &world, "--start", "1,1", "-o", &world]),
            overwrite,
        ),
        (
            s(&[
                "simulate",
                "--world",
                &world,
                "--stations",
                &stations,
                "-o",
                &sim_dir,
            ]),
            overwrite,
        ),
        (s(&["ingest", &survey, "-o", &survey]), overwrite),
        (
            s(&[
                "ingest",
                &survey,
                "--gnss",
                &format!("rover={nmea}"),
                "-o",
                &nmea,
            ]),
            overwrite,
        ),
        (
            s(&[
                "capture",
                "--lidar",
                "/dev/null",
                "--stations",
                &stations,
                "-o",
                &stations,
                "--force",
            ]),
            overwrite,
        ),
    ];
    let before = snapshot(d);
    for (args, message) in &cases {
        let run = stopgo().args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(message), "{args:?}: {stderr}");
        assert_eq!(snapshot(d), before, "{args:?} changed the directory");
    }
}

/// SIGINT and SIGTERM end a stage with exit 130 through its handler (not by the signal's
/// default action), and nothing is left behind. The stage waits on its standard input, so
/// the signal comes while it runs, which the test sees from `/proc` (Linux) and not from
/// a sleep.
#[test]
fn an_interrupted_stage_exits_130_and_leaves_nothing() {
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    for signal in ["-INT", "-TERM"] {
        let out = dir.path().join("features.mcap");
        let mut child = Command::new(assert_cmd::cargo::cargo_bin("stopgo"))
            .args(["features", "-", "-o"])
            .arg(&out)
            .stdin(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Held open until the child is gone: waiting closes a child's stdin, and an end
        // of input would race the signal.
        let stdin = child.stdin.take();
        let syscall = format!("/proc/{}/syscall", child.id());
        let start = std::time::Instant::now();
        let stat = format!("/proc/{}/stat", child.id());
        // Blocked in read(2) on standard input: syscall 0 on x86-64, 63 on aarch64. Where
        // `syscall` is not readable (ptrace restrictions), the main thread asleep (`S`).
        let reading = || match std::fs::read_to_string(&syscall) {
            Ok(s) => s.starts_with("0 0x0") || s.starts_with("63 0x0"),
            Err(_) => std::fs::read_to_string(&stat).is_ok_and(|s| {
                s.rsplit_once(") ")
                    .is_some_and(|(_, rest)| rest.starts_with('S'))
            }),
        };
        while !reading() {
            assert!(
                start.elapsed().as_secs() < 60,
                "the stage never read its input"
            );
            std::thread::yield_now();
        }
        Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        let run = child.wait_with_output().unwrap();
        drop(stdin);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(130), "{signal}: {stderr}");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert!(left.is_empty(), "{signal} left {left:?}");
    }
}
