//! Simulating the `interior/` sample survey (93 stations × 3 sweeps × 3600 beams).

use crate::harness::{best_of, interior_plan, report_time};
use std::time::Duration;
use stopgo::algo::simulate::{Params, laser::LaserModel, motion::OdometryModel, simulate};
use stopgo::report::simulation::{Formats, files};

pub fn run() {
    let (world, stations) = interior_plan();
    let mut params = Params::new(LaserModel::preset("bosch-3600").unwrap());
    params.odometry = Some(OdometryModel::default());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (t, sim) = pool.install(|| best_of(3, || simulate(&world, &stations, &params).unwrap()));
    report_time(
        "simulate interior/: ray casting + noise (1 core)",
        t,
        Duration::from_millis(1000),
    );
    let text = Formats {
        scip: false,
        gzip: false,
        ..Formats::default()
    };
    let (t2, _) = best_of(3, || files(&sim, "", text).unwrap());
    report_time(
        "simulate interior/: + CARMEN/GSI/CSV text (1 core)",
        t + t2,
        Duration::from_millis(1000),
    );
    let layout = params.laser.layout();
    let pose = stations[10].pose;
    let (t3, _) = best_of(20, || world.cast(&pose, &layout));
    report_time(
        "ray cast one 3600-beam scan",
        t3,
        Duration::from_micros(1000),
    );
}
