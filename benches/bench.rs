//! `make bench`: each area's speed targets, printed as figure, target and ratio.
//! A plain harness (not criterion) because the targets are absolute budgets from the
//! issues, and a table of figure against budget is what a reader checks.

mod adjust;
mod harness;

fn main() {
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let benches: &[(&str, fn())] = &[("adjust", adjust::run)];
    println!(
        "{:<58} {:>12} {:>12} {:>7}",
        "benchmark", "figure", "budget", "ratio"
    );
    for (name, run) in benches {
        if filter.as_deref().is_none_or(|f| name.contains(f)) {
            run();
        }
    }
}
