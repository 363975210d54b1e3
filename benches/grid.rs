//! Occupancy grid of the `interior/` sample survey (93 stations × 3600 beams) at 1 cm.

use crate::harness::{best_of, interior_plan, report_rate};
use stopgo::algo::grid::{Params, StationScan, build};
use stopgo::algo::simulate::{Params as SimParams, laser::LaserModel, simulate};
use stopgo::model::Scan;

pub fn interior() {
    let (world, stations) = interior_plan();
    let params = SimParams::new(LaserModel::preset("bosch-3600").unwrap());
    let sim = simulate(&world, &stations, &params).unwrap();
    // One sweep per station, placed by the true pose: the grid's input after `georef`.
    let scans: Vec<(usize, Scan)> = sim
        .stations
        .iter()
        .enumerate()
        .filter_map(|(k, _)| sim.sweeps.iter().find(|s| s.station == k).map(|s| (k, s)))
        .map(|(k, s)| (k, params.laser.scan(&s.ranges, s.stamp_ns)))
        .collect();
    let placed: Vec<StationScan<'_>> = scans
        .iter()
        .map(|(k, scan)| StationScan {
            pose: sim.stations[*k].pose,
            scan,
        })
        .collect();
    let grid = Params {
        resolution: 0.01,
        ..Params::default()
    };
    let (t, out) = best_of(5, || build(&placed, &grid).unwrap());
    assert!(out.known_cells > 0);
    // The floor is for two cores; scale it to the machine's.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    report_rate(
        &format!(
            "grid interior/ at 1 cm: {} beams, {} × {} cells",
            out.rays, out.grid.width, out.grid.height
        ),
        out.updates as f64 / t.as_secs_f64() / 1e6,
        200.0 * cores / 2.0,
        "M/s",
    );
}
