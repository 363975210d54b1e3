//! `register` on simulated surveys: errors against the truth, and honest covariances.

use crate::util::{repo, stopgo};
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::model::{Constraint, Station, pose2, wrap_angle, xyt};

/// Truth poses (x, y, heading) by station order, from `truth-poses.csv`.
fn truth(sample: &str) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(repo(&format!("sample-data/{sample}/raw/truth-poses.csv"))).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split(',').skip(2).map(|v| v.parse().unwrap()).collect();
            [f[0], f[1], f[2]]
        })
        .collect()
}

/// Runs ingest → features → register on a sample's raw logs; returns the survey.
pub fn registered(sample: &str, ingest: &[&str]) -> SurveyFile {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().join("s.mcap");
    let f = dir.path().join("f.mcap");
    let r = dir.path().join("r.mcap");
    stopgo().current_dir(repo("")).arg("ingest").args(ingest).arg("-o").arg(&s).assert().success();
    stopgo().arg("features").arg(&s).arg("-o").arg(&f).assert().success();
    let out = stopgo().arg("register").arg(&f).arg("-o").arg(&r).output().unwrap();
    assert!(matches!(out.status.code(), Some(0 | 3)), "{}", String::from_utf8_lossy(&out.stderr));
    SurveyFile::from_bytes("r", &std::fs::read(&r).unwrap()).unwrap()
}

/// Error of each constraint against the truth: (dx, dy, dθ) in the `from` frame, and the
/// squared Mahalanobis distance under the constraint's own information.
pub fn errors(c: &[Constraint], truth: &[[f64; 3]], stations: &[Station]) -> Vec<([f64; 3], f64, bool)> {
    let index = |id: u32| stations.iter().position(|s| s.id == id).unwrap();
    c.iter()
        .map(|c| {
            let (a, b) = (truth[index(c.from)], truth[index(c.to)]);
            let t = pose2(a[0], a[1], a[2]).inverse() * pose2(b[0], b[1], b[2]);
            let [tx, ty, tt] = xyt(&t);
            let e = [c.x - tx, c.y - ty, wrap_angle(c.theta - tt)];
            let v = nalgebra::Vector3::from(e);
            let m2 = (v.transpose() * c.information_matrix() * v)[0];
            (e, m2, c.to == c.from + 1)
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn interior_consecutive_pairs_to_a_millimetre_with_honest_covariance() {
    let survey = registered("interior", &["sample-data/interior/raw/laser.clf.gz"]);
    let stations: Vec<Station> = survey.decode(topics::STATIONS).unwrap();
    let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS).unwrap();
    let e = errors(&constraints, &truth("interior"), &stations);
    let consecutive: Vec<_> = e.iter().filter(|x| x.2).collect();
    let pos = median(consecutive.iter().map(|x| x.0[0].hypot(x.0[1])).collect());
    let ang = median(consecutive.iter().map(|x| x.0[2].abs().to_degrees()).collect());
    let m2: Vec<f64> = e.iter().map(|x| x.1).collect();
    let mean_m2 = m2.iter().sum::<f64>() / m2.len() as f64;
    let within = m2.iter().filter(|&&m| m < 11.34).count() as f64 / m2.len() as f64;
    eprintln!(
        "interior: {} constraints ({} consecutive of {}), median error {:.3} mm / {:.4}°, mean Mahalanobis² {:.2} (3 expected), {:.1} % within χ²₃(99 %)",
        e.len(),
        consecutive.len(),
        stations.len() - 1,
        pos * 1e3,
        ang,
        mean_m2,
        100.0 * within
    );
    let mut worst: Vec<_> = e.iter().zip(&constraints).collect();
    worst.sort_by(|a, b| b.0.1.total_cmp(&a.0.1));
    for (x, c) in worst.iter().filter(|(x, _)| x.2).take(6).chain(worst.iter().take(6)) {
        eprintln!(
            "  {}→{} m²={:.1} err=({:.2} mm, {:.2} mm, {:.4}°) n={} ratio={:.2} s0={:.2} rms={:.2} mm deg={}",
            c.from, c.to, x.1, x.0[0] * 1e3, x.0[1] * 1e3, x.0[2].to_degrees(), c.correspondences, c.inlier_ratio, c.s0, c.rms * 1e3, c.degenerate
        );
    }
    assert_eq!(consecutive.len(), stations.len() - 1, "every consecutive pair registered");
    assert!(pos < 1e-3, "median position error {pos}");
    assert!(ang < 0.01, "median angle error {ang}°");
    assert!(within > 0.95, "covariances honest: {within}");
}
