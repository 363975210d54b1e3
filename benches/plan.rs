//! One `plan` step on the `interior/` sample survey (its stations along the path, one
//! noisy bosch-3600 sweep each, true poses): gaps, areas of visibility, assignment, grid,
//! score map and path. An operator waits for it between two stations.

use crate::harness::{best_of, interior_plan, report_time};
use nalgebra::Point2;
use rand::SeedableRng;
use std::time::Duration;
use stopgo::algo::features;
use stopgo::algo::plan::{Params, View, plan};
use stopgo::algo::simulate::laser::LaserModel;

pub fn step() {
    let (world, stations) = interior_plan();
    let laser = LaserModel::preset("bosch-3600").unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let observed: Vec<_> = stations
        .iter()
        .map(|s| {
            let ranges = laser.sweep(&world.cast(&s.pose, &laser.layout()), &mut rng);
            let scan = laser.scan(&ranges, 0);
            let f = features::extract(&scan, laser.sigma, &features::Params::default());
            (s.pose, scan, f)
        })
        .collect();
    let views: Vec<View<'_>> = observed.iter().map(View::from).collect();
    let here = Point2::from(stations.last().unwrap().pose.translation.vector);
    let (t, out) = best_of(3, || plan(&views, here, &Params::default()).unwrap());
    report_time(
        &format!(
            "plan step interior/: {} stations, {} gaps",
            views.len(),
            out.gaps.len()
        ),
        t,
        Duration::from_millis(1000),
    );
}
