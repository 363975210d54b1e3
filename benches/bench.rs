//! `make bench`: each area's speed targets, printed as figure, target and ratio.
//! A plain harness (not criterion) because the targets are absolute budgets from the
//! issues, and a table of figure against budget is what a reader checks.

mod adjust;
mod capture;
mod features;
mod formats;
mod grid;
mod harness;
mod ingest;
mod plan;
mod register;
mod simulate;

fn main() {
    // `cargo test --all-targets` runs this binary too, without `--bench`: checking that it
    // builds is all a test run wants of it; its figures come from `cargo bench`.
    if !std::env::args().any(|a| a == "--bench") {
        println!("benchmarks run with `make bench` (cargo bench passes --bench)");
        return;
    }
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let benches: &[(&str, fn())] = &[
        ("simulate", simulate::run),
        ("adjust", adjust::run),
        ("features", || {
            features::one_scan();
            features::survey();
        }),
        ("formats::carmen", formats::carmen_parse),
        ("formats::nmea", formats::nmea_parse),
        ("register::global", register::global),
        ("register::plicp", register::plicp),
        ("register::survey", register::survey),
        ("register::large_survey", register::large_survey),
        ("register::descriptor", register::descriptor_recall),
        ("ingest", ingest::intel_per_scan),
        ("grid", grid::interior),
        ("plan", plan::step),
        ("capture::scan", capture::scan),
    ];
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
