//! Timing helpers: best of several runs, printed against a budget.

use std::time::{Duration, Instant};
use stopgo::algo::simulate::stations_along;
use stopgo::io::world::{parse_waypoints, parse_world};
use stopgo::model::world::{StationPlan, World};

/// The `interior/` sample's world and the stations along its path (1.6 m apart, 5 s dwell).
pub fn interior_plan() -> (World, Vec<StationPlan>) {
    let root = env!("CARGO_MANIFEST_DIR");
    let read =
        |f: &str| std::fs::read_to_string(format!("{root}/sample-data/interior/{f}")).unwrap();
    let world = parse_world("world", &read("world.geojson"), None).unwrap();
    let path = parse_waypoints("path", &read("path.csv")).unwrap();
    let stations = stations_along(&path, 1.6, 5.0).unwrap();
    (world, stations)
}

/// Runs `f` `runs` times and returns the fastest wall time (least disturbed by the machine).
pub fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (Duration, T) {
    let mut best = Duration::MAX;
    let mut last = None;
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let out = f();
        best = best.min(t.elapsed());
        last = Some(out);
    }
    (best, last.expect("at least one run"))
}

/// Prints a time against its budget; ratio < 1 is within budget.
pub fn report_time(name: &str, figure: Duration, budget: Duration) {
    let ratio = figure.as_secs_f64() / budget.as_secs_f64();
    println!(
        "{name:<58} {:>9.3} ms {:>9.3} ms {ratio:>7.2}{}",
        figure.as_secs_f64() * 1e3,
        budget.as_secs_f64() * 1e3,
        if ratio <= 1.0 { "" } else { "  OVER BUDGET" }
    );
}

/// Prints a rate against its floor; ratio ≥ 1 meets it.
pub fn report_rate(name: &str, figure: f64, floor: f64, unit: &str) {
    let ratio = figure / floor;
    println!(
        "{name:<58} {:>9.1} {unit} {:>9.1} {unit} {ratio:>7.2}{}",
        figure,
        floor,
        if ratio >= 1.0 { "" } else { "  UNDER TARGET" }
    );
}
