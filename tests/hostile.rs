//! Hostile input, in process: every reader is run on thousands of deterministic mutations
//! of the sample files (bit flips, cut and repeated spans, numbers that are too big, not
//! numbers or not finite, lost separators, bytes that are not UTF-8) and must answer each
//! with a value or an error, never a panic. The fuzz targets under `fuzz/` search the same
//! readers without a budget; this is the part that runs in every `make test`.

use crate::util::repo;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use stopgo::io::detect::Format;
use stopgo::io::logs::{LogOptions, read_logs};

/// Mutations tried per reader and seed file.
const MUTATIONS: usize = 1500;

/// Fragments a mutation splices in: what breaks number parsing, sizes and layouts.
const NASTY: &[&str] = &[
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "9e18",
    "4294967296",
    "-1",
    "0",
    "-0",
    "1e-320",
    "",
    ",",
    ",,,,",
    " ",
    "\t",
    "\n",
    "\r\n",
    "*",
    "$",
    "#",
    "{",
    "}",
    "[",
    "]",
    "\"",
    "\u{feff}",
    "\u{fffd}",
    "2147483648",
    "18446744073709551615",
    "1.#INF",
    "0x10",
];

/// Seeds a reader starts from: a sample's first `max` bytes, cut at a line end for text.
fn seed(path: &str, max: usize) -> Vec<u8> {
    let bytes = std::fs::read(repo(path)).unwrap();
    if bytes.len() <= max {
        return bytes;
    }
    let cut = bytes[..max]
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(max, |i| i + 1);
    bytes[..cut].to_vec()
}

/// One mutation of `input`, chosen by `rng`.
fn mutate(input: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut out = input.to_vec();
    let edits = 1 + rng.random_range(0..4);
    for _ in 0..edits {
        if out.is_empty() {
            out.extend_from_slice(NASTY[rng.random_range(0..NASTY.len())].as_bytes());
            continue;
        }
        let at = rng.random_range(0..out.len());
        match rng.random_range(0..7) {
            0 => out[at] ^= 1 << rng.random_range(0..8),
            1 => out[at] = rng.random(),
            2 => {
                let end = (at + rng.random_range(1..64)).min(out.len());
                out.drain(at..end);
            }
            3 => {
                let end = (at + rng.random_range(1..256)).min(out.len());
                let span = out[at..end].to_vec();
                out.splice(at..at, span);
            }
            4 => out.truncate(at),
            5 => {
                // Replace the number (or word) at `at` with a nasty fragment.
                let is_word = |b: u8| b.is_ascii_alphanumeric() || b == b'.' || b == b'-';
                let mut start = at;
                while start > 0 && is_word(out[start - 1]) {
                    start -= 1;
                }
                let mut end = at;
                while end < out.len() && is_word(out[end]) {
                    end += 1;
                }
                let nasty = NASTY[rng.random_range(0..NASTY.len())].as_bytes();
                out.splice(start..end, nasty.iter().copied());
            }
            _ => {
                let nasty = NASTY[rng.random_range(0..NASTY.len())].as_bytes();
                out.splice(at..at, nasty.iter().copied());
            }
        }
    }
    out
}

thread_local! {
    /// Set while this thread runs a reader on a mutation, whose panics are counted, not printed.
    static MUTATING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Installs, once for the whole test binary, a panic hook that is quiet on a mutating
/// thread and the default one elsewhere (tests run in parallel and share the hook).
fn silence_expected_panics() {
    static INSTALL: std::sync::Once = std::sync::Once::new();
    INSTALL.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !MUTATING.get() {
                default(info);
            }
        }));
    });
}

/// Runs `read` on `MUTATIONS` mutations of `seed` and fails naming every input that
/// panicked; the inputs are kept under `target/hostile/` to be replayed.
fn survives(kind: &str, seed: &[u8], read: impl Fn(&[u8])) {
    silence_expected_panics();
    let mut failures = Vec::new();
    for k in 0..MUTATIONS {
        let mut rng = ChaCha8Rng::seed_from_u64(k as u64);
        let input = mutate(seed, &mut rng);
        MUTATING.set(true);
        let outcome = catch_unwind(AssertUnwindSafe(|| read(&input)));
        MUTATING.set(false);
        if outcome.is_err() {
            failures.push((k, input));
        }
    }
    if failures.is_empty() {
        return;
    }
    let dir = repo("target/hostile");
    std::fs::create_dir_all(&dir).unwrap();
    for (k, input) in &failures {
        std::fs::write(dir.join(format!("{}-{k}", kind.replace('/', "_"))), input).unwrap();
    }
    panic!(
        "{kind}: {} of {MUTATIONS} mutations panicked (mutation numbers {:?}); inputs in {}",
        failures.len(),
        failures.iter().map(|(k, _)| k).take(20).collect::<Vec<_>>(),
        dir.display()
    );
}

/// Every log reader behind `ingest`, strict and lenient, detected or forced to `format`.
fn logs(kind: &str, seed: &[u8], format: Format) {
    survives(kind, seed, |bytes| {
        for (lenient, format) in [(false, None), (true, Some(format))] {
            let options = LogOptions {
                format,
                lenient,
                ..LogOptions::default()
            };
            let _ = read_logs(&[(kind.to_string(), bytes.to_vec())], &options);
        }
    });
}

#[test]
fn carmen_logs() {
    logs(
        "carmen",
        &seed("sample-data/yard/raw/laser.clf", 12_000),
        Format::Carmen,
    );
}

#[test]
fn gzip_logs() {
    use std::io::Write;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(&seed("sample-data/yard/raw/laser.clf", 6_000))
        .unwrap();
    logs("gzip", &gz.finish().unwrap(), Format::Carmen);
}

#[test]
fn scip_logs() {
    logs(
        "scip",
        &seed("sample-data/yard/raw/laser.scip", 12_000),
        Format::Scip,
    );
}

#[test]
fn nmea_logs() {
    logs(
        "nmea",
        &seed("sample-data/real/nmea/nmea-rtk.log", 8_000),
        Format::Nmea,
    );
}

#[test]
fn gsi_logs() {
    logs(
        "gsi",
        &seed("sample-data/yard/raw/control.gsi", 4_000),
        Format::Gsi,
    );
}

#[test]
fn csv_logs() {
    logs(
        "csv-points",
        &seed("sample-data/yard/raw/control.csv", 3_000),
        Format::CsvPoints,
    );
    logs(
        "csv-poses",
        &seed("sample-data/yard/raw/truth-poses.csv", 3_000),
        Format::CsvPoints,
    );
}

#[test]
fn rosbag_logs() {
    logs(
        "rosbag",
        &seed(
            "sample-data/real/rosbag/laser_scan_matcher_demo.bag",
            40_000,
        ),
        Format::Carmen,
    );
    // Compressed chunks: the decoders see the damage too.
    for compression in ["lz4", "bz2"] {
        logs(
            &format!("rosbag-{compression}"),
            &seed(
                &format!("tests/fixtures/rosbags/scans-{compression}.bag"),
                40_000,
            ),
            Format::Carmen,
        );
    }
}

#[test]
fn mcap_surveys() {
    let seed = std::fs::read(repo("tests/fixtures/tiny.mcap")).unwrap();
    survives("mcap", &seed, |bytes| {
        use stopgo::io::mcap::topics;
        use stopgo::model::{Constraint, Features, PoseRecord, Station};
        if let Ok(survey) = stopgo::io::mcap::SurveyFile::from_bytes("mcap", bytes) {
            let _ = survey.decode::<Station>(topics::STATIONS);
            let _ = survey.decode::<Features>(topics::FEATURES);
            let _ = survey.decode::<Constraint>(topics::CONSTRAINTS);
            let _ = survey.decode::<PoseRecord>(topics::POSES);
            let _ = survey.provenance();
        }
    });
}

#[test]
fn geojson_worlds_and_perimeters() {
    for path in [
        "sample-data/yard/world.geojson",
        "sample-data/yard/raw/perimeter.geojson",
    ] {
        survives(path, &seed(path, 4_000), |bytes| {
            let text = String::from_utf8_lossy(bytes);
            let _ = stopgo::io::world::parse_world(path, &text, None);
            let _ = stopgo::io::csv::read_geojson_perimeters(path, &text);
        });
    }
}

#[test]
fn station_and_perimeter_tables() {
    let path = "sample-data/yard/stations.csv";
    survives(path, &seed(path, 2_000), |bytes| {
        let text = String::from_utf8_lossy(bytes);
        let _ = stopgo::io::world::parse_stations(path, &text, 60.0);
        let _ = stopgo::io::world::parse_waypoints(path, &text);
        let lines = stopgo::io::text::numbered(&text);
        let _ = stopgo::io::csv::read_perimeters(path, lines);
    });
}

#[test]
fn g2o_graphs_and_relations() {
    let path = "sample-data/real/g2o/input_INTEL.g2o";
    survives(path, &seed(path, 6_000), |bytes| {
        let text = String::from_utf8_lossy(bytes);
        if let Ok(g) = stopgo::io::g2o::Graph::parse(path, &text) {
            let _ = g.to_problem();
        }
    });
    let path = "sample-data/real/relations/intel.relations";
    survives(path, &seed(path, 4_000), |bytes| {
        let _ = stopgo::io::relations::parse(path, &String::from_utf8_lossy(bytes));
    });
}

// ---- the crashes found by the mutation run of issue 21, one regression test each ----

/// The yard's world with its first wall's first vertex replaced by `vertex` (JSON).
fn yard_world_with_vertex(dir: &std::path::Path, vertex: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(repo("sample-data/yard/world.geojson")).unwrap();
    let mut world: serde_json::Value = serde_json::from_str(&text).unwrap();
    world["features"][0]["geometry"]["coordinates"][0][0] = serde_json::from_str(vertex).unwrap();
    let path = dir.join("world.geojson");
    std::fs::write(&path, world.to_string()).unwrap();
    path
}

/// Runs the binary and checks it refused with exit `code` and a message containing `says`.
fn refuses(args: &[&str], code: i32, says: &str) {
    let out = crate::util::stopgo()
        .args(args)
        .timeout(std::time::Duration::from_secs(20))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {stderr}");
    assert!(stderr.contains(says), "{args:?}: {stderr}");
}

#[test]
fn world_position_of_one_number() {
    let dir = tempfile::tempdir().unwrap();
    let world = yard_world_with_vertex(dir.path(), "[558340.83]");
    let world = world.to_str().unwrap();
    let stations = repo("sample-data/yard/stations.csv");
    let out = dir.path().join("raw");
    refuses(
        &[
            "simulate",
            "--world",
            world,
            "--stations",
            stations.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ],
        1,
        "a position needs 2 or 3 finite coordinates",
    );
    let plan = dir.path().join("plan.geojson");
    refuses(
        &[
            "plan",
            "--explore",
            world,
            "--start",
            "558354.5,4219450.8",
            "-o",
            plan.to_str().unwrap(),
        ],
        1,
        "a position needs 2 or 3 finite coordinates",
    );
}

#[test]
fn explore_world_kilometres_wide_is_refused_not_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let world = yard_world_with_vertex(dir.path(), "[1058340.83, 4219463.856]");
    let plan = dir.path().join("plan.geojson");
    refuses(
        &[
            "plan",
            "--explore",
            world.to_str().unwrap(),
            "--start",
            "558354.5,4219450.8",
            "-o",
            plan.to_str().unwrap(),
        ],
        1,
        "is a coordinate wrong?",
    );
    assert!(!plan.exists());
}

#[test]
fn perimeter_point_of_one_number() {
    let text = r#"{"type":"Feature","properties":{},"geometry":{"type":"LineString","coordinates":[[1,2],[3]]}}"#;
    let e = stopgo::io::csv::read_geojson_perimeters("p.geojson", text).unwrap_err();
    assert!(e.to_string().contains("a position needs 2 or 3"), "{e}");
}

#[test]
fn perimeter_vertex_far_away_gives_its_exact_hausdorff_distance() {
    use nalgebra::Point2;
    use stopgo::algo::compare::{Outline, Params, Plan, perimeter};
    use stopgo::model::placed::PlacedSegment;
    // A plan of one 10 m wall, and a perimeter with one vertex 500 km off: the bounded
    // search must find the far vertex's distance to within its tolerance. (The hang of
    // the sampled distance came from many segments times the extent; this checks the
    // search's answer, not its cost.)
    let wall = PlacedSegment {
        station: 0,
        start: Point2::new(0.0, 0.0),
        end: Point2::new(10.0, 0.0),
        line: 0,
        points: 100,
    };
    let plan = Plan {
        segments: &[wall],
        corners: &[],
        stations: &[],
        local: false,
    };
    let far = Outline {
        id: "P".into(),
        vertices: vec![
            Point2::new(0.0, 0.0),
            Point2::new(10.0, 0.0),
            Point2::new(5.0, 5.0e5),
        ],
        closed: true,
    };
    let params = Params {
        align: stopgo::algo::compare::Align::None,
        ..Params::default()
    };
    let o = perimeter(&[far], &plan, &params).unwrap();
    assert!(
        (o.hausdorff_m - 5.0e5).abs() < params.hausdorff_step,
        "{}",
        o.hausdorff_m
    );
}

#[test]
fn mcap_record_length_beyond_the_file_is_a_cut_not_an_allocation() {
    // Among the mutations of `mcap_surveys` are bit flips in a length inside a compressed
    // chunk that once made the reader reserve exabytes and abort: each must now end the
    // file there, with the messages before it kept.
    let seed = std::fs::read(repo("tests/fixtures/tiny.mcap")).unwrap();
    let cut_by_length = (0..MUTATIONS)
        .filter_map(|k| {
            let input = mutate(&seed, &mut ChaCha8Rng::seed_from_u64(k as u64));
            stopgo::io::mcap::SurveyFile::from_bytes("m.mcap", &input)
                .ok()?
                .truncated
        })
        .filter(|why| why.contains("length exceeds limit"))
        .count();
    assert!(
        cut_by_length > 0,
        "no mutation reached the record length limit"
    );
}

#[test]
fn options_that_are_not_numbers_of_their_range_are_usage_errors() {
    for (args, flag) in [
        (&["simulate", "--sigma", "NaN", "-o", "x"][..], "--sigma"),
        (
            &["simulate", "--spacing", "1e-9", "-o", "x"][..],
            "--spacing",
        ),
        (&["simulate", "--dwell=-5", "-o", "x"][..], "--dwell"),
        (
            &[
                "simulate",
                "--scene",
                "--crs",
                "EPSG:32633",
                "--origin",
                "1,NaN",
                "-o",
                "x",
            ][..],
            "--origin",
        ),
        (&["simulate", "--dropout", "2", "-o", "x"][..], "--dropout"),
        (&["register", "--d-area", "NaN", "-"][..], "--d-area"),
        (
            &["register", "--coarse-d-area", "0", "-"][..],
            "--coarse-d-area",
        ),
        (&["adjust", "--alpha", "2", "-"][..], "--alpha"),
        (&["adjust", "--kernel-width=-1", "-"][..], "--kernel-width"),
        (
            &["georef", "--correlation", "NaN", "-"][..],
            "--correlation",
        ),
        (
            &[
                "export",
                "--d-gap=-1",
                "-",
                "-o",
                "x.dxf",
                "--layer",
                "walls",
            ][..],
            "--d-gap",
        ),
        (&["compare", "--max-error", "NaN", "-"][..], "--max-error"),
        (
            &["compare", "--match-radius", "0", "-"][..],
            "--match-radius",
        ),
    ] {
        refuses(args, 2, flag);
    }
}

#[test]
fn georef_crs_in_degrees_is_refused() {
    let e = stopgo::geo::Projection::new("EPSG:4326").err().unwrap();
    assert!(e.to_string().contains("not a projected CRS"), "{e}");
    assert!(stopgo::geo::Projection::new("EPSG:32633").is_ok());
}

#[test]
fn inputs_that_give_nothing_are_not_a_success() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let out = out.to_str().unwrap();
    // A bag cut right after its header: nothing recorded is no empty survey with exit 0.
    let bag = std::fs::read(repo("sample-data/real/rosbag/laser_scan_matcher_demo.bag")).unwrap();
    let cut = dir.path().join("cut.bag");
    std::fs::write(&cut, &bag[..4200]).unwrap();
    let run = crate::util::stopgo()
        .args(["ingest", cut.to_str().unwrap(), "-o", out])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("gave no scans"), "{stderr}");
    // A format forced on a file of another format is an error.
    let nmea = repo("sample-data/real/nmea/nmea-rtk.log");
    refuses(
        &[
            "ingest",
            "--format",
            "carmen",
            nmea.to_str().unwrap(),
            "-o",
            out,
        ],
        1,
        "is it in another format?",
    );
}

#[test]
fn mcap_without_its_closing_magic_is_reported_cut() {
    let bytes = crate::util::tiny_survey();
    let survey = stopgo::io::mcap::SurveyFile::from_bytes("m.mcap", &bytes[..bytes.len() - 1]);
    let why = survey.unwrap().truncated.unwrap();
    assert!(why.contains("closing magic"), "{why}");
    let whole = stopgo::io::mcap::SurveyFile::from_bytes("m.mcap", &bytes).unwrap();
    assert_eq!(whole.truncated, None);
}

#[test]
fn lenient_skips_lines_that_are_not_utf8_and_short_csv_rows() {
    let mut log = b"id,x,y\nA,1,2\nB,3\n".to_vec();
    log.extend_from_slice(b"C,\xff\xfe,4\nD,5,6\n");
    let inputs = [("points.csv".to_string(), log)];
    // Strict, the text is decoded before it is parsed: the bytes stop the read first.
    let strict = read_logs(&inputs, &LogOptions::default()).unwrap_err();
    assert!(
        strict.to_string().contains("points.csv:4: expected UTF-8"),
        "{strict}"
    );
    let lenient = LogOptions {
        lenient: true,
        ..LogOptions::default()
    };
    let rec = read_logs(&inputs, &lenient).unwrap();
    let ids: Vec<&str> = rec.control.iter().map(|c| c.id.as_str()).collect();
    assert_eq!(ids, ["A", "D"]);
    assert_eq!(rec.dropped(), 2, "{:?}", rec.skipped);
}

/// The real binary on mutated files, as a user's pipeline would meet them: every run ends
/// with 0, 1 or 3 (never a panic or a signal) within 20 s, leaves its input byte-identical
/// and no temporary beside its output. Fewer mutations than the in-process tests: each is
/// a process; `STOPGO_BINARY_MUTATIONS` (`make hostile`) sets how many a case.
#[test]
fn subcommands_on_mutated_files_end_cleanly() {
    let runs: u64 = std::env::var("STOPGO_BINARY_MUTATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(25);
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out").display().to_string();
    let stations = repo("sample-data/yard/stations.csv").display().to_string();
    let control = repo("sample-data/yard/raw/control.gsi")
        .display()
        .to_string();
    let survey = || std::fs::read(repo("tests/fixtures/tiny.mcap")).unwrap();
    let cases: [(&str, Vec<u8>, Vec<&str>); 17] = [
        ("survey.mcap", survey(), vec!["info", "IN"]),
        (
            "survey.mcap",
            survey(),
            vec!["features", "IN", "-o", "OUT.mcap"],
        ),
        (
            "survey.mcap",
            survey(),
            vec!["register", "IN", "-o", "OUT.mcap"],
        ),
        (
            "survey.mcap",
            survey(),
            vec!["adjust", "IN", "-o", "OUT.mcap"],
        ),
        (
            "survey.mcap",
            survey(),
            vec!["adjust", "--walls", "IN", "-o", "OUT.mcap"],
        ),
        (
            "survey.mcap",
            survey(),
            vec![
                "georef",
                "IN",
                "-o",
                "OUT.mcap",
                "--crs",
                "EPSG:32633",
                "--antenna",
                "scanner=0,0,0.25",
                "--antenna",
                "target=3,0,0.25",
            ],
        ),
        ("survey.mcap", survey(), vec!["grid", "IN", "-o", "OUT.tif"]),
        (
            "survey.mcap",
            survey(),
            vec!["export", "IN", "-o", "OUT.shp", "--layer", "poses"],
        ),
        // A room whose scans make walls, so that the plan's steps see mutated scans.
        (
            "room.mcap",
            crate::export_vector::room_survey(None),
            vec![
                "export",
                "IN",
                "-o",
                "OUT.dxf",
                "--layer",
                "walls,openings,unobserved,clutter,rooms,faces",
            ],
        ),
        (
            "survey.mcap",
            survey(),
            vec![
                "compare",
                "IN",
                "--control",
                &control,
                "--align",
                "none",
                "--json",
                "OUT.json",
            ],
        ),
        (
            "survey.mcap",
            survey(),
            vec!["plan", "IN", "-o", "OUT.geojson"],
        ),
        (
            "control.gsi",
            seed("sample-data/yard/raw/control.gsi", 6_000),
            vec!["ingest", "IN", "-o", "OUT.mcap"],
        ),
        (
            "laser.scip",
            seed("sample-data/yard/raw/laser.scip", 12_000),
            vec!["ingest", "--lenient", "IN", "-o", "OUT.mcap"],
        ),
        (
            "laser.clf",
            seed("sample-data/yard/raw/laser.clf", 12_000),
            vec!["ingest", "--lenient", "IN", "-o", "OUT.mcap"],
        ),
        (
            "gnss.nmea",
            seed("sample-data/real/nmea/nmea-rtk.log", 6_000),
            vec!["ingest", "IN", "-o", "OUT.mcap"],
        ),
        (
            "world.geojson",
            seed("sample-data/yard/world.geojson", 100_000),
            vec![
                "simulate",
                "--world",
                "IN",
                "--stations",
                &stations,
                "--laser",
                "utm-30lx",
                "-o",
                "OUT.d",
            ],
        ),
        (
            "graph.g2o",
            seed("sample-data/real/g2o/input_INTEL.g2o", 6_000),
            vec!["adjust", "--g2o", "IN", "--out-g2o", "OUT.g2o"],
        ),
    ];
    for (name, seed, args) in &cases {
        let input = d.join(name);
        for k in 0..runs {
            let bytes = mutate(seed, &mut ChaCha8Rng::seed_from_u64(k));
            std::fs::write(&input, &bytes).unwrap();
            let args: Vec<String> = args
                .iter()
                .map(|a| {
                    a.replace("IN", &input.display().to_string())
                        .replace("OUT", &out)
                })
                .collect();
            let run = crate::util::stopgo()
                .arg("-q")
                .args(&args)
                .timeout(std::time::Duration::from_secs(20))
                .output()
                .unwrap();
            let code = run.status.code();
            assert!(
                matches!(code, Some(0 | 1 | 3)),
                "{args:?} mutation {k}: {code:?} {}",
                String::from_utf8_lossy(&run.stderr)
            );
            assert_eq!(
                std::fs::read(&input).unwrap(),
                bytes,
                "{args:?} changed its input"
            );
            let debris: Vec<String> = std::fs::read_dir(d)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|f| f.contains(".tmp"))
                .collect();
            assert!(debris.is_empty(), "{args:?} mutation {k} left {debris:?}");
        }
    }
}

#[test]
fn simulate_world_with_a_wall_thousands_of_kilometres_long() {
    // Found by the binary-level mutation run: one vertex 4,200 km off made the total
    // station's candidate points millions (5 s idle, past 20 s on a loaded machine).
    let dir = tempfile::tempdir().unwrap();
    let world = yard_world_with_vertex(dir.path(), "[558360.563, 4249.0]");
    let stations = repo("sample-data/yard/stations.csv");
    let out = dir.path().join("raw");
    let run = crate::util::stopgo()
        .args(["simulate", "--world", world.to_str().unwrap(), "--stations"])
        .arg(&stations)
        .args(["--laser", "utm-30lx", "-o"])
        .arg(&out)
        .timeout(std::time::Duration::from_secs(20))
        .output()
        .unwrap();
    assert_eq!(
        run.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // Functional, not a timing: the control points stay within the total station's reach.
    let control = std::fs::read_to_string(out.join("control.csv")).unwrap();
    let far = control
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2)?.parse::<f64>().ok())
        .filter(|y| *y < 4_219_000.0)
        .count();
    assert_eq!(far, 0, "no control point beyond any set-up's reach");
}

#[test]
fn mcap_record_longer_than_its_uncompressed_chunk_is_a_cut_not_a_panic() {
    // Found by `make fuzz` (mcap target): inside an uncompressed chunk the mcap crate
    // subtracts a record's length from what the chunk has left without checking it fits,
    // which panics where overflow checks are on (this test's build) and reads on past the
    // chunk where they are off. Such a chunk must end the file where it starts.
    let mut out = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(&mut out)
        .unwrap();
    let channel = w
        .add_channel(0, "/note", "json", &std::collections::BTreeMap::new())
        .unwrap();
    for k in 0..3u64 {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: k as u32,
            log_time: k,
            publish_time: k,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let sound = out.into_inner();
    let read = stopgo::io::mcap::SurveyFile::from_bytes("sound.mcap", &sound).unwrap();
    assert_eq!((read.messages.len(), read.truncated), (3, None));
    // The first top-level chunk (opcode 0x06) after the magic and the header record, and
    // its first record's length: made longer than the chunk's records.
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    let mut at = 8;
    while sound[at] != 0x06 {
        at += 9 + u64_at(&sound, at + 1) as usize;
    }
    let records_len_at = at + 9 + 32;
    let first_record_len_at = records_len_at + 8 + 1;
    let mut broken = sound.clone();
    let past = u64_at(&sound, records_len_at) + 100;
    broken[first_record_len_at..first_record_len_at + 8].copy_from_slice(&past.to_le_bytes());
    let read = catch_unwind(AssertUnwindSafe(|| {
        stopgo::io::mcap::SurveyFile::from_bytes("broken.mcap", &broken)
    }))
    .expect("no panic")
    .unwrap();
    let why = read.truncated.expect("reported as cut");
    assert!(why.contains(&format!("the chunk at byte {at}")), "{why}");
    assert!(why.contains("past the chunk"), "{why}");
    assert!(read.messages.is_empty());
    // The fuzzer's second find: the same in a file cut inside the chunk (the reader
    // streams a chunk's records before the whole chunk is there): the chunk's records
    // declared shorter than its first record, the file ending in that record.
    let mut cut = sound[..first_record_len_at + 8 + 20].to_vec();
    cut[records_len_at..records_len_at + 8].copy_from_slice(&20u64.to_le_bytes());
    let read = catch_unwind(AssertUnwindSafe(|| {
        stopgo::io::mcap::SurveyFile::from_bytes("cut.mcap", &cut)
    }))
    .expect("no panic")
    .unwrap();
    let why = read.truncated.expect("reported as cut");
    assert!(why.contains("past the chunk's 20 bytes"), "{why}");
}

#[test]
fn mcap_attachment_shorter_than_its_header_is_skipped_not_a_panic() {
    // Found by `make fuzz` (mcap target): the mcap crate's parser slices an attachment's
    // body out of range when it is shorter than its header and CRC (a panic in release
    // builds too). A survey has no use for attachments: they are skipped unparsed.
    let survey = std::fs::read(repo("tests/fixtures/tiny.mcap")).unwrap();
    let whole = stopgo::io::mcap::SurveyFile::from_bytes("tiny.mcap", &survey).unwrap();
    // After the magic and the header record: an attachment (0x09) of 33 bytes, whose
    // times, empty name and media type and data length take 32 of them.
    let header_end = 8 + 9 + u64::from_le_bytes(survey[9..17].try_into().unwrap()) as usize;
    let mut broken = survey[..header_end].to_vec();
    broken.push(0x09);
    broken.extend_from_slice(&33u64.to_le_bytes());
    broken.extend_from_slice(&[0u8; 33]);
    broken.extend_from_slice(&survey[header_end..]);
    let read = catch_unwind(AssertUnwindSafe(|| {
        stopgo::io::mcap::SurveyFile::from_bytes("broken.mcap", &broken)
    }))
    .expect("no panic")
    .unwrap();
    assert_eq!(read.messages, whole.messages);
}
