//! `stopgo plan`: the GeoJSON of one step on a simulated survey of the `interior/` world,
//! its determinism, bad input through the real binary, and the closed-loop exploration of
//! the whole world against seed 001's figures.

use crate::util::*;
use serde_json::Value;
use stopgo::algo::features;
use stopgo::algo::simulate::laser::LaserModel;
use stopgo::io::mcap::{SurveyWriter, topics};
use stopgo::io::world::read_world;
use stopgo::model::world::World;
use stopgo::model::*;

const S: u64 = 1_000_000_000;

fn interior() -> World {
    read_world(&repo("sample-data/interior/world.geojson"), None).unwrap()
}

/// Stations in the interior's corridor, placed by their true poses, with scans (the
/// bosch-3600's noise) and features: what `adjust` hands on (less the features or the
/// poses when asked; features only for the stations `featured` picks).
fn corridor_survey(featured: impl Fn(u32) -> bool, with_poses: bool) -> Vec<u8> {
    let world = interior();
    let laser = LaserModel::preset("bosch-3600").unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(4);
    let mut w = SurveyWriter::new().unwrap();
    let mut poses = Vec::new();
    for (id, (x, y)) in [(1.0, 5.0), (3.5, 5.2), (6.0, 5.0)].into_iter().enumerate() {
        let id = id as u32;
        let t = (100 + 20 * u64::from(id)) * S;
        let pose = pose2(x, y, 0.0);
        let ranges = laser.sweep(&world.cast(&pose, &laser.layout()), &mut rng);
        let scan = laser.scan(&ranges, t);
        if featured(id) {
            let f = features::extract(&scan, laser.sigma, &features::Params::default());
            w.write(
                topics::FEATURES,
                &Features {
                    station: id,
                    stamp_ns: t,
                    ..f
                },
            )
            .unwrap();
        }
        w.write(
            topics::STATIONS,
            &Station {
                id,
                name: format!("S{id}"),
                start_ns: t,
                end_ns: t + 5 * S,
                scans_fused: 1,
                scan: Some(scan),
            },
        )
        .unwrap();
        poses.push(PoseRecord {
            stamp_ns: t,
            station: id,
            name: format!("S{id}"),
            frame_id: "local".into(),
            x,
            y,
            theta: 0.0,
            covariance: [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-8],
            block: 0,
            constraints: 0,
            controlled: false,
        });
    }
    if !with_poses {
        poses.clear();
    }
    finish_survey(w, &poses, None)
}

fn kind<'a>(doc: &'a Value, k: &str) -> Vec<&'a Value> {
    doc["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["properties"]["kind"] == k)
        .collect()
}

fn xy(f: &Value) -> [f64; 2] {
    let c = &f["geometry"]["coordinates"];
    [c[0].as_f64().unwrap(), c[1].as_f64().unwrap()]
}

fn plan(dir: &std::path::Path, args: &[&str]) -> String {
    let out = dir.join("next.geojson");
    stopgo()
        .arg("plan")
        .arg(dir.join("survey.mcap"))
        .arg("-o")
        .arg(&out)
        .args(args)
        .assert()
        .success();
    std::fs::read_to_string(out).unwrap()
}

#[test]
fn a_plan_names_the_next_station_its_path_and_the_gaps_with_their_counters() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("survey.mcap"),
        corridor_survey(|_| true, true),
    )
    .unwrap();
    let png = dir.path().join("score.png");
    let html = dir.path().join("view.html");
    let text = plan(
        dir.path(),
        &[
            "--png",
            png.to_str().unwrap(),
            "--html",
            html.to_str().unwrap(),
        ],
    );
    let doc: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(doc["type"], "FeatureCollection");
    assert!(doc["note"].as_str().unwrap().contains("local frame"));
    let next = kind(&doc, "next_station");
    assert_eq!(next.len(), 1);
    let candidates = kind(&doc, "candidate");
    assert!(!candidates.is_empty() && candidates.len() < 10);
    let mut last = f64::INFINITY;
    for (k, c) in next.iter().chain(&candidates).enumerate() {
        let p = &c["properties"];
        assert_eq!(p["rank"], k + 1);
        let score = p["score"].as_f64().unwrap();
        assert!(score <= last, "ranked by score");
        last = score;
        assert_eq!(p["gaps_seen"], p["gaps"].as_array().unwrap().len());
        assert!(p["gaps_seen"].as_u64().unwrap() >= 1);
        // A candidate stands in free space, clear of the trolley's radius from every wall.
        let q = xy(c);
        let clear = interior()
            .walls
            .iter()
            .map(|w| {
                let e = w.b - w.a;
                let v = nalgebra::Point2::new(q[0], q[1]) - w.a;
                let t = (v.dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
                (v - e * t).norm()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(clear > 0.25, "{q:?} is {clear} m from a wall");
    }
    // The path runs from the last station (3rd, at (6, 5)) to the next one.
    let path = kind(&doc, "path");
    assert_eq!(path.len(), 1);
    let pts = path[0]["geometry"]["coordinates"].as_array().unwrap();
    let first = [pts[0][0].as_f64().unwrap(), pts[0][1].as_f64().unwrap()];
    let end = pts.last().unwrap();
    assert!((first[0] - 6.0).abs() < 1e-9 && (first[1] - 5.0).abs() < 1e-9);
    let to = xy(next[0]);
    assert!((end[0].as_f64().unwrap() - to[0]).abs() < 1e-9);
    assert!((end[1].as_f64().unwrap() - to[1]).abs() < 1e-9);
    let length: f64 = pts
        .windows(2)
        .map(|w| {
            let d = |k: usize| w[1][k].as_f64().unwrap() - w[0][k].as_f64().unwrap();
            d(0).hypot(d(1))
        })
        .sum();
    let said = path[0]["properties"]["length_m"].as_f64().unwrap();
    assert!((length - said).abs() < 1e-3, "{length} vs {said}");
    assert!(next[0]["properties"]["travel_m"].as_f64().unwrap() >= length - 0.2);
    // Gaps: unit direction ⟂ unit normal, counters against v_counter, partners are gaps.
    let gaps = kind(&doc, "gap");
    assert!(
        gaps.len() >= 5,
        "the corridor's doors leave gaps: {}",
        gaps.len()
    );
    for g in &gaps {
        let p = &g["properties"];
        let v = |k: &str, i: usize| p[k][i].as_f64().unwrap();
        let (d, n) = (
            [v("direction", 0), v("direction", 1)],
            [v("normal", 0), v("normal", 1)],
        );
        assert!((d[0].hypot(d[1]) - 1.0).abs() < 1e-5 && (n[0].hypot(n[1]) - 1.0).abs() < 1e-5);
        assert!((d[0] * n[0] + d[1] * n[1]).abs() < 1e-5);
        let counter = p["counter"].as_u64().unwrap();
        assert_eq!(p["given_up"].as_bool().unwrap(), counter >= 3);
        if let Some(partner) = p["partner"].as_u64() {
            assert!((partner as usize) < gaps.len());
            assert_ne!(
                gaps[partner as usize]["properties"]["fragment"],
                p["fragment"]
            );
        }
    }
    let open = gaps
        .iter()
        .filter(|g| g["properties"]["given_up"] == false)
        .count();
    assert_eq!(doc["plan"]["open_gaps"], open);
    assert_eq!(doc["plan"]["gaps"], gaps.len());
    // Every gap the next station is to see is an open one.
    for id in next[0]["properties"]["gaps"].as_array().unwrap() {
        let g = gaps[id.as_u64().unwrap() as usize];
        assert_eq!(g["properties"]["given_up"], false);
    }
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // The HTML view embeds the same picture and lists the next station first.
    let page = std::fs::read_to_string(&html).unwrap();
    use base64::Engine;
    let embedded = base64::engine::general_purpose::STANDARD.encode(&bytes);
    assert!(page.contains(&format!("data:image/png;base64,{embedded}")));
    let first_row = format!("<tr><td>1</td><td>{:.2}</td><td>{:.2}</td>", to[0], to[1]);
    assert!(page.contains(&first_row), "{first_row}");
    let leftovers = std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(
        leftovers, 4,
        "survey, GeoJSON, PNG, HTML and no temporary file"
    );
}

#[test]
fn a_plan_is_the_same_byte_for_byte_on_any_number_of_threads() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("survey.mcap"),
        corridor_survey(|_| true, true),
    )
    .unwrap();
    let one = plan(dir.path(), &["--threads", "1"]);
    let two = plan(dir.path(), &["--threads", "2"]);
    let again = plan(dir.path(), &[]);
    assert_eq!(one, two);
    assert_eq!(one, again);
    let piped = stopgo()
        .arg("plan")
        .arg(dir.path().join("survey.mcap"))
        .args(["-o", "-"])
        .output()
        .unwrap();
    assert!(piped.status.success());
    assert_eq!(
        String::from_utf8(piped.stdout).unwrap(),
        one,
        "-o - writes the same to stdout"
    );
}

#[test]
fn bad_input_stops_with_a_message_and_exit_code_1() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("next.geojson");
    let no_features = dir.path().join("no-features.mcap");
    std::fs::write(&no_features, corridor_survey(|_| false, true)).unwrap();
    let no_poses = dir.path().join("no-poses.mcap");
    std::fs::write(&no_poses, corridor_survey(|_| true, false)).unwrap();
    let world = dir.path().join("world.geojson");
    std::fs::write(&world, r#"{"type": "FeatureCollection", "features": []}"#).unwrap();
    let interior = repo("sample-data/interior/world.geojson");
    let survey = |f: &std::path::Path| vec![f.as_os_str().to_owned()];
    let explore = |w: &std::path::Path, start: &str| {
        vec![
            "--explore".into(),
            w.as_os_str().to_owned(),
            format!("--start={start}").into(),
        ]
    };
    let cases: Vec<(Vec<std::ffi::OsString>, i32, &str)> = vec![
        (survey(&no_features), 1, "no /features channel"),
        (survey(&no_poses), 1, "no /poses channel"),
        (vec!["missing.mcap".into()], 1, "missing.mcap"),
        (explore(&world, "1,1"), 1, "no walls or obstacles"),
        (explore(&interior, "1;1"), 2, "X,Y"),
        // Outside the building the start sees no wall (or stands in no free space).
        (explore(&interior, "-40,-40"), 1, "-40"),
    ];
    for (args, code, message) in cases {
        stopgo()
            .arg("plan")
            .args(&args)
            .arg("-o")
            .arg(&out)
            .assert()
            .code(code)
            .stderr(predicates::str::contains(message));
    }
    assert!(!out.exists(), "nothing written on failure");
}

#[test]
fn outputs_that_would_overwrite_the_input_or_each_other_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let survey = dir.path().join("survey.mcap");
    let bytes = corridor_survey(|_| true, true);
    std::fs::write(&survey, &bytes).unwrap();
    let world = dir.path().join("world.geojson");
    std::fs::copy(repo("sample-data/interior/world.geojson"), &world).unwrap();
    let world_bytes = std::fs::read(&world).unwrap();
    let out = dir.path().join("next.geojson");
    let png = dir.path().join("score.png");
    let s = |p: &std::path::Path| p.as_os_str().to_owned();
    // Planning `survey` or exploring `world`, to -o `out` and the extra outputs given.
    let from_survey = |extra: &[(&str, &std::path::Path)]| {
        let mut args = vec![s(&survey), "-o".into(), s(&out)];
        args.extend(extra.iter().flat_map(|(f, p)| [f.into(), s(p)]));
        args
    };
    let exploring = |extra: &[(&str, &std::path::Path)]| {
        let mut args = vec!["--explore".into(), s(&world), "--start=0.8,5".into()];
        args.extend(from_survey(extra).into_iter().skip(1));
        args
    };
    let cases: Vec<(Vec<std::ffi::OsString>, &str)> = vec![
        (from_survey(&[("--png", &survey)]), "overwrite the input"),
        (from_survey(&[("--html", &survey)]), "overwrite the input"),
        (from_survey(&[("--png", &out)]), "two outputs"),
        (
            from_survey(&[("--png", &png), ("--html", &png)]),
            "two outputs",
        ),
        (exploring(&[("--png", &world)]), "overwrite the input"),
        (exploring(&[("--html", &world)]), "overwrite the input"),
    ];
    for (args, message) in cases {
        stopgo()
            .arg("plan")
            .args(&args)
            .assert()
            .code(1)
            .stderr(predicates::str::contains(message));
    }
    assert_eq!(
        std::fs::read(&survey).unwrap(),
        bytes,
        "the survey is unchanged"
    );
    assert_eq!(
        std::fs::read(&world).unwrap(),
        world_bytes,
        "the world is unchanged"
    );
    assert!(!out.exists() && !png.exists(), "nothing written");
}

#[test]
fn parameters_out_of_range_are_refused_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let survey = dir.path().join("survey.mcap");
    std::fs::write(&survey, corridor_survey(|_| true, true)).unwrap();
    let out = dir.path().join("next.geojson");
    // Not a finite number of the right sign: a usage error (2); finite but beyond what
    // the planner can use: an error of the run (1). Both name the flag.
    for (flag, value, code) in [
        ("--radius", "inf", 2),
        ("--radius", "11", 1),
        ("--d-gap", "NaN", 2),
        ("--d-gap", "2", 1),
        ("--resolution", "inf", 2),
        ("--candidates", "0", 1),
        ("--v-counter", "0", 1),
    ] {
        stopgo()
            .arg("plan")
            .arg(&survey)
            .arg("-o")
            .arg(&out)
            .arg(format!("{flag}={value}"))
            .timeout(std::time::Duration::from_secs(60))
            .assert()
            .code(code)
            .stderr(predicates::str::contains(flag));
    }
    assert!(!out.exists());
}

#[test]
fn stations_without_features_are_named_and_the_exit_code_says_data_was_lost() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("survey.mcap"),
        corridor_survey(|id| id != 0, true),
    )
    .unwrap();
    let out = dir.path().join("next.geojson");
    stopgo()
        .arg("plan")
        .arg(dir.path().join("survey.mcap"))
        .arg("-o")
        .arg(&out)
        .assert()
        .code(3)
        .stderr(predicates::str::contains("S0"))
        .stderr(predicates::str::contains("no scan or features"));
    assert!(out.exists(), "the plan of the other stations is written");
}

/// Seed 001 §6: 93 stations and just over 160 m for its ≈ 150 m² interior. Our `interior/`
/// world (15 × 10 m, five rooms and a corridor, radiators, a pillar and a cupboard) was
/// explored from (0.8, 5) in 43 stations and 87 m at 95.6 % completeness when this test was
/// last measured (stations every 25 cm over the whole floor reach 98.0 %: the back of the
/// cupboard and the wall behind the radiators are out of sight).
#[test]
fn exploring_the_interior_closes_its_gaps_in_fewer_stations_than_seed_001() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("explored.geojson");
    let run = stopgo()
        .args(["plan", "--explore"])
        .arg(repo("sample-data/interior/world.geojson"))
        .args(["--start", "0.8,5", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    println!("{stdout}");
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let e = &doc["exploration"];
    let stations = e["stations"].as_u64().unwrap();
    let completeness = e["completeness"].as_f64().unwrap();
    let path = e["path_length_m"].as_f64().unwrap();
    assert_eq!(e["capped"], false);
    assert!(stations <= 50, "{stations} stations");
    assert!(completeness >= 0.94, "{completeness}");
    assert!(path < 160.0, "{path} m");
    assert_eq!(kind(&doc, "station").len() as u64, stations);
    assert!(stdout.contains("time"));
}
