//! `stopgo adjust`: M3500 from its initial values, a generated 10,000-pose graph with a
//! scaling series, the marginal covariances of M3500, and the walls as unknowns on a row
//! of rooms whose two long walls every station sees.

use crate::harness::{best_of, report_time};
use std::time::Duration;
use stopgo::algo::adjust::synthetic::{Spec, manhattan, row_of_rooms};
use stopgo::algo::adjust::{self, Kernel, Params, Problem, lines};

fn m3500() -> Problem {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sample-data/real/g2o/input_M3500_g2o.g2o"
    );
    let text = std::fs::read_to_string(path).expect("sample-data holds M3500");
    stopgo::io::g2o::Graph::parse(path, &text)
        .expect("M3500 parses")
        .to_problem()
}

/// g2o mode's parameters: plain Gauss-Newton, no statistics.
fn solver_only() -> Params {
    Params {
        kernel: Kernel::None,
        snooping: false,
        statistics: false,
        ..Params::default()
    }
}

fn generated(poses: usize, corridor: Option<i64>) -> Problem {
    manhattan(&Spec {
        poses,
        edges: 2 * poses,
        sigma_xy: 0.02,
        sigma_theta: 0.005,
        seed: 1,
        corridor,
    })
    .0
}

pub fn run() {
    walls();
    let problem = m3500();
    let (t, o) = best_of(5, || {
        adjust::solve(&problem, &solver_only()).expect("M3500 solves")
    });
    report_time(
        &format!(
            "adjust M3500 solve ({} it, 0.5χ² = {:.4})",
            o.iterations,
            0.5 * o.final_chi2
        ),
        t,
        Duration::from_millis(40),
    );
    let stats = Params {
        snooping: false,
        kernel: Kernel::None,
        ..Params::default()
    };
    let (_, o) = best_of(5, || adjust::solve(&problem, &stats).expect("M3500 solves"));
    report_time(
        "adjust M3500 marginals + per-observation statistics",
        Duration::from_secs_f64(o.statistics_ms / 1e3),
        Duration::from_millis(50),
    );
    let problem = generated(10_000, None);
    let (t, o) = best_of(3, || {
        adjust::solve(&problem, &solver_only()).expect("solves")
    });
    report_time(
        &format!(
            "adjust generated 10000 poses/{} edges, square ({} it)",
            problem.observations.len(),
            o.iterations
        ),
        t,
        Duration::from_millis(250),
    );
    // Bounded connectivity: a corridor 10 places wide, growing in length only.
    let mut series = Vec::new();
    for poses in [2_500, 5_000, 10_000, 20_000, 40_000] {
        let problem = generated(poses, Some(5));
        let (t, o) = best_of(3, || {
            adjust::solve(&problem, &solver_only()).expect("solves")
        });
        series.push((poses, t.as_secs_f64() / f64::from(o.iterations)));
        report_time(
            &format!(
                "adjust corridor {poses} poses/{} edges ({} it)",
                problem.observations.len(),
                o.iterations
            ),
            t,
            Duration::from_secs_f64(0.25 * poses as f64 / 10_000.0),
        );
    }
    let per_pose: Vec<String> = series
        .iter()
        .map(|(n, t)| format!("{:.2}", t / *n as f64 * 1e6))
        .collect();
    println!(
        "adjust corridor, µs per pose and iteration: {}",
        per_pose.join(", ")
    );
}

/// `adjust --walls` with its statistics on 100, 300 and 1000 stations. The budget is the
/// adjustment's share (a tenth) of the 30 s a 1000-station survey may take end to end.
/// A failure is printed as one, not hidden. The row is 2.5 km long at 1000 stations, and
/// its two long walls are seen by every station.
fn walls() {
    for rooms in [50, 150, 500] {
        let (initial, features, _) = row_of_rooms(rooms, 1);
        let (t, o) = best_of(if rooms > 100 { 1 } else { 3 }, || {
            lines::adjust(&initial, &features, &[], Some(0), &lines::Params::default())
        });
        let o = match o {
            Ok(o) => o,
            Err(e) => {
                println!("adjust --walls {} stations: FAILED: {e}", initial.len());
                continue;
            }
        };
        report_time(
            &format!(
                "adjust --walls {} stations, {} faces (s0 {:.2})",
                initial.len(),
                o.faces.len(),
                o.s0
            ),
            t,
            Duration::from_secs_f64(3.0 * rooms as f64 / 500.0),
        );
    }
}
