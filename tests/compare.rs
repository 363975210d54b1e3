//! `stopgo compare`: known offsets are reported exactly; tolerances set the exit code; the
//! HTML report is one self-contained file.

use crate::util::{stopgo, tiny_survey};
use nalgebra::{Matrix2, Point2};
use stopgo::algo::compare::{self, Align, Kind, Params, Plan, Target};
use stopgo::model::placed::{PlacedCorner, PlacedSegment};
use stopgo::model::{Pose2, pose2};

/// A 6 × 4 m room: four walls and four corners, as placed by `t`.
fn room(t: &Pose2) -> (Vec<PlacedSegment>, Vec<PlacedCorner>) {
    let c = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)].map(|(x, y)| t * Point2::new(x, y));
    let segments = (0..4)
        .map(|k| PlacedSegment {
            station: 0,
            start: c[k],
            end: c[(k + 1) % 4],
            line: k,
            points: 100,
        })
        .collect();
    let corners = c
        .iter()
        .map(|p| PlacedCorner {
            station: 0,
            position: *p,
            covariance: Matrix2::identity() * 1e-6,
        })
        .collect();
    (segments, corners)
}

fn targets() -> Vec<Target> {
    let mut t: Vec<Target> = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)]
        .iter()
        .enumerate()
        .map(|(k, (x, y))| Target {
            id: format!("C{k}"),
            kind: Kind::Corner,
            position: Point2::new(*x, *y),
            sigma: [0.002; 2],
        })
        .collect();
    for (k, (x, y)) in [(3.0, 0.0), (6.0, 2.0), (3.0, 4.0), (0.0, 2.0)]
        .iter()
        .enumerate()
    {
        t.push(Target {
            id: format!("W{k}"),
            kind: Kind::Wall,
            position: Point2::new(*x, *y),
            sigma: [0.002; 2],
        });
    }
    t
}

#[test]
fn an_injected_offset_is_reported_exactly_without_a_datum() {
    let (s, c) = room(&pose2(0.003, -0.002, 0.0));
    let plan = Plan {
        segments: &s,
        corners: &c,
        stations: &[(0, Point2::new(3.0, 2.0))],
        local: false,
    };
    let o = compare::control(&targets(), &plan, &Params::default()).unwrap();
    assert!(o.unmatched.is_empty() && o.outliers.is_empty());
    let off = o.stats.offset.as_ref().unwrap();
    assert!(
        (off.dx_m - 0.003).abs() < 1e-12 && (off.dy_m + 0.002).abs() < 1e-12,
        "{off:?}"
    );
    for d in o.differences.iter().filter(|d| d.kind == Kind::Corner) {
        assert!((d.dx - 0.003).abs() < 1e-12 && (d.dy + 0.002).abs() < 1e-12);
    }
    // Corner |d| = √(3² + 2²) mm; the x walls see 3 mm, the y walls 2 mm.
    assert!((o.stats.max_m - 0.003f64.hypot(0.002)).abs() < 1e-12);
    assert!((o.stats.rmse_x_m.unwrap() - 0.003).abs() < 1e-12);
}

/// NSSDA's statement needs 20 well-distributed points with both coordinates: 4 corners
/// are not enough, 25 on a grid are, 25 in one corner of their extent are not.
#[test]
fn the_accuracy_statement_is_made_only_from_enough_well_distributed_points() {
    let (s, c) = room(&Pose2::identity());
    let plan = Plan {
        segments: &s,
        corners: &c,
        stations: &[],
        local: false,
    };
    let o = compare::control(&targets(), &plan, &Params::default()).unwrap();
    assert!(
        matches!(&o.statement, compare::AccuracyStatement::NotStated { reason } if reason.contains("at least 20")),
        "{:?}",
        o.statement
    );
    let statement = |grid: &dyn Fn(usize) -> Point2<f64>| {
        let corners: Vec<PlacedCorner> = (0..25)
            .map(|k| PlacedCorner {
                station: 0,
                position: grid(k),
                covariance: Matrix2::identity() * 1e-6,
            })
            .collect();
        // 1 mm off in x and in y alternately: RMSE x and y balanced.
        let targets: Vec<Target> = (0..25)
            .map(|k| Target {
                id: format!("C{k}"),
                kind: Kind::Corner,
                position: grid(k)
                    + if k % 2 == 0 {
                        nalgebra::Vector2::new(0.001, 0.0)
                    } else {
                        nalgebra::Vector2::new(0.0, 0.001)
                    },
                sigma: [0.002; 2],
            })
            .collect();
        let plan = Plan {
            segments: &[],
            corners: &corners,
            stations: &[],
            local: false,
        };
        compare::control(&targets, &plan, &Params::default())
            .unwrap()
            .statement
    };
    let spread = statement(&|k| Point2::new((k % 5) as f64 * 3.0, (k / 5) as f64 * 3.0));
    assert!(
        matches!(
            spread,
            compare::AccuracyStatement::Tested { points: 25, .. }
        ),
        "{spread:?}"
    );
    // All but one in the lower left: the upper quadrants are empty.
    let bunched = statement(&|k| {
        if k == 0 {
            Point2::new(20.0, 20.0)
        } else {
            Point2::new((k % 5) as f64, (k / 5) as f64)
        }
    });
    assert!(
        matches!(&bunched, compare::AccuracyStatement::NotStated { reason } if reason.contains("not well distributed")),
        "{bunched:?}"
    );
}

#[test]
fn a_helmert_datum_recovers_a_rotated_local_plan() {
    // The plan in a local frame: truth = datum · plan.
    let datum = pose2(12.5, -3.25, 0.7);
    let (s, c) = room(&datum.inverse());
    let plan = Plan {
        segments: &s,
        corners: &c,
        stations: &[(0, datum.inverse() * Point2::new(3.0, 2.0))],
        local: true,
    };
    let o = compare::control(
        &targets(),
        &plan,
        &Params {
            align: Align::Auto,
            ..Params::default()
        },
    )
    .unwrap();
    let d = o.datum.unwrap();
    assert!((d.tx_m - 12.5).abs() < 1e-9 && (d.ty_m + 3.25).abs() < 1e-9);
    assert!((d.rotation_deg - 0.7f64.to_degrees()).abs() < 1e-9);
    assert!(o.stats.max_m < 1e-9, "{}", o.stats.max_m);
    assert_eq!(o.stats.dof, 4 * 2 + 4 - 3);
}

/// A wall point hidden behind a cabinet the station saw instead is not in the plan; one
/// in front of the wall it matched, in space the station saw free, is a blunder.
#[test]
fn a_point_behind_what_the_station_saw_is_not_in_the_plan_one_in_front_is_a_blunder() {
    let (mut s, c) = room(&Pose2::identity());
    // A 0.6 m cabinet 9 cm in front of the wall y = 4, seen from the station at (3, 2).
    s.push(PlacedSegment {
        station: 0,
        start: Point2::new(3.7, 3.91),
        end: Point2::new(4.3, 3.91),
        line: 4,
        points: 400,
    });
    let plan = Plan {
        segments: &s,
        corners: &c,
        stations: &[(0, Point2::new(3.0, 2.0))],
        local: false,
    };
    let mut t = targets();
    for (id, x, y) in [("behind", 4.0, 4.0), ("in front", 1.5, 3.93)] {
        t.push(Target {
            id: id.into(),
            kind: Kind::Wall,
            position: Point2::new(x, y),
            sigma: [0.002; 2],
        });
    }
    // Most points scatter by a millimetre, so 9 cm stands out.
    for (k, x) in [0.2, 0.5, 1.0, 1.2, 2.0, 2.5, 3.3, 3.6, 4.4, 4.7, 5.0, 5.5]
        .iter()
        .enumerate()
    {
        t.push(Target {
            id: format!("S{k}"),
            kind: Kind::Wall,
            position: Point2::new(*x, if k % 2 == 0 { 0.001 } else { -0.001 }),
            sigma: [0.002; 2],
        });
    }
    let o = compare::control(&t, &plan, &Params::default()).unwrap();
    let ids = |v: &[compare::Difference]| v.iter().map(|d| d.id.clone()).collect::<Vec<_>>();
    assert_eq!(ids(&o.not_in_plan), ["behind"]);
    assert_eq!(ids(&o.outliers), ["in front"]);
}

/// A control file in `dir` with one corner: where station 0 of the tiny survey places its
/// corner (1.8, 1.0), by pose (0, 0.25, 0.5), shifted by `dx` in x.
fn tiny_corner_control(dir: &std::path::Path, dx: f64) -> std::path::PathBuf {
    let p = pose2(0.0, 0.25, 0.5) * Point2::new(1.8, 1.0);
    let control = dir.join("c.csv");
    std::fs::write(
        &control,
        format!("id,x,y,code\nK1,{},{},corner\n", p.x + dx, p.y),
    )
    .unwrap();
    control
}

#[test]
fn a_tolerance_exceeded_exits_3_and_writes_the_reports() {
    let dir = tempfile::tempdir().unwrap();
    let survey = dir.path().join("s.mcap");
    std::fs::write(&survey, tiny_survey()).unwrap();
    let control = tiny_corner_control(dir.path(), 0.004);
    let run = |max: &str| {
        let (html, json) = (dir.path().join("r.html"), dir.path().join("r.json"));
        let out = stopgo()
            .args([
                "compare",
                survey.to_str().unwrap(),
                "--control",
                control.to_str().unwrap(),
                "--align",
                "none",
            ])
            .args([
                "--report",
                html.to_str().unwrap(),
                "--json",
                json.to_str().unwrap(),
                "--max-error",
                max,
                "--project",
                "Hall B, as built",
            ])
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        (out, v, std::fs::read_to_string(&html).unwrap())
    };
    let (out, v, html) = run("0.003");
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("exceeds --max-error"));
    assert_eq!(v["pass"], false);
    assert_eq!(v["verdict"], "fail");
    assert_eq!(v["control"]["n"], 1);
    // The header: the project as given, the field work from the data's own clock.
    assert_eq!(v["header"]["project"], "Hall B, as built");
    assert_eq!(v["header"]["client"], serde_json::Value::Null);
    assert_eq!(v["header"]["heights"], "none: a 2-D plan");
    let start = v["header"]["field_work"][0].as_str().unwrap();
    assert!(start.starts_with("1970-01-01T00:16:40Z"), "{start}");
    assert!(html.contains("Hall B, as built") && html.contains("not given"));
    assert!((v["control"]["max_m"].as_f64().unwrap() - 0.004).abs() < 1e-4);
    // Self-contained: inline SVG, no scripts, no external references.
    assert!(html.contains("<svg") && !html.contains("<script"));
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"));
    let (out, v, _) = run("0.005");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(v["pass"], true);
}

/// Runs Debian's Chromium headless (installed by `make setup-deps`) with `args`.
fn chromium(args: &[&str]) -> std::process::Output {
    // Its own profile, and no reliance on a large /dev/shm: a CI container has neither.
    let profile = tempfile::tempdir().unwrap();
    std::process::Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(args)
        .output()
        .expect("chromium (Debian package `chromium`, installed by `make setup-deps`)")
}

/// The HTML report in a browser: no console or resource errors, A4 pages when printed,
/// and nothing wider than A4's printable width (210 mm less the 15 mm margins = 680 px).
#[test]
fn the_html_report_prints_on_a4_in_a_headless_browser() {
    let dir = tempfile::tempdir().unwrap();
    // A file name with no place to break: the table cell must wrap it.
    let survey = dir
        .path()
        .join(format!("{}.mcap", "survey_of_hall_b".repeat(12)));
    std::fs::write(&survey, tiny_survey()).unwrap();
    let control = tiny_corner_control(dir.path(), 0.0);
    let html = dir.path().join("r.html");
    stopgo()
        .arg("compare")
        .arg(&survey)
        .arg("--control")
        .arg(&control)
        .args(["--align", "none", "--report", html.to_str().unwrap()])
        .args([
            "--project",
            &"A long project name that must wrap ".repeat(8),
        ])
        .assert()
        .success();
    let report = std::fs::read_to_string(&html).unwrap();
    // The figures come before the appendix, which lists the stations.
    let (figure, appendix) = (report.find("<svg"), report.find("<h2>Appendix: stations"));
    assert!(figure.is_some() && appendix.is_some() && figure < appendix);

    let pdf = dir.path().join("r.pdf");
    let printed = chromium(&[
        "--enable-logging=stderr",
        "--v=0",
        "--no-pdf-header-footer",
        &format!("--print-to-pdf={}", pdf.display()),
        &format!("file://{}", html.display()),
    ]);
    let log = String::from_utf8_lossy(&printed.stderr);
    assert!(printed.status.success(), "{log}");
    assert!(!log.contains("CONSOLE"), "{log}");
    let bytes = std::fs::read(&pdf).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let boxes: Vec<&str> = text
        .match_indices("/MediaBox [")
        .map(|(i, _)| &text[i + 11..])
        .collect();
    assert!(!boxes.is_empty(), "no pages in the PDF");
    for b in boxes {
        let size: Vec<f64> = b[..b.find(']').unwrap()]
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        // A4 is 595.3 × 841.9 pt.
        assert!(
            (size[2] - 595.3).abs() < 1.0 && (size[3] - 841.9).abs() < 1.0,
            "page {size:?}"
        );
    }

    // The print rules applied on a screen of the printable width: nothing overflows it,
    // and no script or resource error is raised.
    let probe = dir.path().join("probe.html");
    let instrumented = report
        .replace("@media print", "@media all")
        .replace(
            "<head>",
            "<head><script>window.failures=[];addEventListener('error',\
             e=>failures.push(String(e.message||e.target.src||e.target.href)),true);</script>",
        )
        .replace(
            "</body>",
            "<script>var d=document.documentElement;document.body.setAttribute('data-fit',\
             (d.scrollWidth<=d.clientWidth)+' '+d.scrollWidth+' '+d.clientWidth+' '+failures.join(';'));</script></body>",
        );
    std::fs::write(&probe, instrumented).unwrap();
    let dom = chromium(&[
        "--window-size=680,1000",
        "--dump-dom",
        &format!("file://{}", probe.display()),
    ]);
    let dom = String::from_utf8_lossy(&dom.stdout);
    let fit = dom
        .split("data-fit=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .expect("the probe ran");
    assert!(
        fit.starts_with("true") && fit.trim_end().split(' ').count() == 3,
        "{fit}"
    );
}
