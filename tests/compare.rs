//! `stopgo compare`: tolerances set the exit code; the HTML report is one self-contained
//! file. The comparisons' own properties are the unit tests of `algo::compare`.

use crate::util::{stopgo, tiny_survey};
use nalgebra::Point2;
use stopgo::model::pose2;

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
