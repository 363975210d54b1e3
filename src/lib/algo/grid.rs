//! Occupancy grid mapping (seed 000 §3.4): every beam of every station, placed by the
//! station's final pose, updates the cells it crosses in log-odds with an inverse sensor
//! model — a miss for each cell the beam passes, a hit for the cell it ends in — clamped so
//! the map stays able to change. Cells no beam reached stay unknown.
//!
//! Beams are traversed exactly (Amanatides & Woo 1987): every cell the segment touches,
//! once, in order. The grid is cut into bands of rows, one rayon task each; every band
//! replays all beams in survey order, fast-forwarded to where they enter it, so each cell
//! sees its updates in the same order as a serial run and the result is byte-identical
//! whatever the thread count.

use crate::error::{Error, Result};
use crate::model::grid::{Grid, log_odds};
use crate::model::{Pose2, Scan};
use nalgebra::Point2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The inverse sensor model and the grid's geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Cell size, m.
    pub resolution: f64,
    /// Probability that the cell a beam ends in is occupied.
    pub p_hit: f64,
    /// Probability that a cell a beam passes through is occupied (< 0.5).
    pub p_miss: f64,
    /// Lowest and highest probability a cell may reach (clamping), so later beams can
    /// still change it.
    pub p_min: f64,
    pub p_max: f64,
    /// Unknown cells kept around the beams' extent, cells.
    pub margin: usize,
    /// Along a beam without a return, the cells up to this distance are free (0: none).
    /// Nothing within the scanner's range reflected it, which a dark, glancing or
    /// mirroring surface also causes, so how far it vouches for free space is the
    /// surveyor's call; the scanner's whole range would draw rays through windows and
    /// doors to the edge of a huge grid.
    pub no_return_free_m: f64,
    /// Refuse grids larger than this, cells (memory guard).
    pub max_cells: usize,
}

impl Default for Params {
    fn default() -> Self {
        // Hit/miss and clamping as OctoMap's defaults (Hornung et al. 2013).
        Params {
            resolution: 0.05,
            p_hit: 0.7,
            p_miss: 0.4,
            p_min: 0.12,
            p_max: 0.97,
            margin: 2,
            no_return_free_m: 0.0,
            max_cells: 400_000_000,
        }
    }
}

/// One beam in grid coordinates (cell units): from the sensor to the return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub from: [f64; 2],
    pub to: [f64; 2],
    /// Whether `to` is a return (its cell is hit); else every cell is passed through.
    pub hit: bool,
}

/// A grid and what it took to make it.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub grid: Grid,
    /// Beams traced.
    pub rays: u64,
    /// Cell updates made (hits and misses).
    pub updates: u64,
    /// Cells observed at least once.
    pub known_cells: u64,
}

/// The beams of one station: its scan placed by its pose (sensor → frame).
pub struct StationScan<'a> {
    pub pose: Pose2,
    pub scan: &'a Scan,
}

/// Rows per band: large enough that the per-band test of every beam is cheap against the
/// traversal, small enough that two cores share the bands evenly.
const BAND_ROWS: usize = 32;

/// Builds the occupancy grid of `stations`, beams in the given order.
///
/// # Errors
/// When the parameters are not a sensor model (`p_miss < 0.5 < p_hit`, clamps around
/// them), there are no valid beams, or the grid would exceed `max_cells`.
pub fn build(stations: &[StationScan<'_>], params: &Params) -> Result<Outcome> {
    check(params)?;
    let mut world: Vec<(Point2<f64>, Point2<f64>, bool)> = stations
        .iter()
        .flat_map(|s| {
            let origin = s.pose * Point2::origin();
            s.scan
                .points()
                .map(move |(_, p)| (origin, s.pose * p, true))
        })
        .collect();
    if world.is_empty() {
        return Err(Error::data("grid", "no station has a valid beam to map"));
    }
    if params.no_return_free_m > 0.0 {
        let free = params.no_return_free_m;
        for s in stations {
            let origin = s.pose * Point2::origin();
            world.extend(
                (0..s.scan.ranges.len())
                    .filter(|&i| s.scan.is_no_return(i))
                    .map(|i| {
                        let (sin, cos) = s.scan.bearing(i).sin_cos();
                        (origin, s.pose * Point2::new(free * cos, free * sin), false)
                    }),
            );
        }
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (a, b, _) in &world {
        for p in [a, b] {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    let res = params.resolution;
    let m = params.margin as f64;
    // Snap the origin to a multiple of the resolution, so grids of one survey line up.
    let origin = [
        ((lo[0] / res).floor() - m) * res,
        ((lo[1] / res).floor() - m) * res,
    ];
    let width = ((hi[0] - origin[0]) / res).floor() as usize + 1 + params.margin;
    let height = ((hi[1] - origin[1]) / res).floor() as usize + 1 + params.margin;
    if width.saturating_mul(height) > params.max_cells {
        return Err(Error::data(
            "grid",
            format!(
                "{width} × {height} cells at {res} m exceed the limit of {} cells; use a coarser resolution",
                params.max_cells
            ),
        ));
    }
    let to_cell = |p: &Point2<f64>| [(p.x - origin[0]) / res, (p.y - origin[1]) / res];
    let rays: Vec<Ray> = world
        .iter()
        .map(|(a, b, hit)| Ray {
            from: to_cell(a),
            to: to_cell(b),
            hit: *hit,
        })
        .collect();
    let (log_odds, updates) = integrate(&rays, width, height, params);
    let known_cells = log_odds.iter().filter(|l| !l.is_nan()).count() as u64;
    Ok(Outcome {
        grid: Grid {
            origin,
            resolution: res,
            width,
            height,
            log_odds,
        },
        rays: rays.len() as u64,
        updates,
        known_cells,
    })
}

fn check(p: &Params) -> Result<()> {
    let ok = p.resolution > 0.0
        && p.resolution.is_finite()
        && 0.0 < p.p_min
        && p.p_min < p.p_miss
        && p.p_miss < 0.5
        && 0.5 < p.p_hit
        && p.p_hit < p.p_max
        && p.p_max < 1.0
        && p.no_return_free_m >= 0.0
        && p.no_return_free_m.is_finite();
    if ok {
        Ok(())
    } else {
        Err(Error::parameter(
            "grid",
            format!(
                "need resolution > 0, 0 < p_min < p_miss < 0.5 < p_hit < p_max < 1 and a \
             finite no-return distance ≥ 0, got resolution {} m, p_min {}, p_miss {}, p_hit {}, \
             p_max {}, no-return distance {} m",
                p.resolution, p.p_min, p.p_miss, p.p_hit, p.p_max, p.no_return_free_m
            ),
        ))
    }
}

/// Applies every ray to a `width × height` grid of unknown cells; returns the log-odds and
/// the number of cell updates. Rays must lie inside the grid.
pub fn integrate(rays: &[Ray], width: usize, height: usize, params: &Params) -> (Vec<f32>, u64) {
    let model = Model {
        hit: log_odds(params.p_hit) as f32,
        miss: log_odds(params.p_miss) as f32,
        min: log_odds(params.p_min) as f32,
        max: log_odds(params.p_max) as f32,
    };
    let traversals: Vec<(Traversal, bool)> = rays
        .par_iter()
        .map(|r| (Traversal::new(r), r.hit))
        .collect();
    let mut cells = vec![f32::NAN; width * height];
    let updates: u64 = cells
        .par_chunks_mut(BAND_ROWS * width)
        .enumerate()
        .map(|(band, chunk)| {
            let rows = band * BAND_ROWS..band * BAND_ROWS + chunk.len() / width;
            let mut n = 0u64;
            for (t, hit) in &traversals {
                t.for_rows(rows.clone(), |col, row, last| {
                    let c = &mut chunk[(row - rows.start) * width + col];
                    let l = if c.is_nan() { 0.0 } else { *c };
                    let step = if last && *hit { model.hit } else { model.miss };
                    *c = (l + step).clamp(model.min, model.max);
                    n += 1;
                });
            }
            n
        })
        .sum();
    (cells, updates)
}

#[derive(Clone, Copy)]
struct Model {
    hit: f32,
    miss: f32,
    min: f32,
    max: f32,
}

/// The Amanatides–Woo traversal of one segment, with the crossing parameters written as
/// `t0 + n·Δt` (not accumulated), so the state after any number of steps is computed
/// directly and equals what stepping would reach.
#[derive(Debug, Clone, Copy)]
pub struct Traversal {
    cell: [i64; 2],
    step: [i64; 2],
    /// Parameter (0 at `from`, 1 at `to`) of the first crossing on each axis.
    t0: [f64; 2],
    /// Parameter between crossings on each axis (∞ when the segment is parallel to it).
    dt: [f64; 2],
    /// Crossings on each axis from the start cell to the end cell.
    total: [i64; 2],
}

impl Traversal {
    pub fn new(ray: &Ray) -> Self {
        let mut t = Traversal {
            cell: [0; 2],
            step: [0; 2],
            t0: [f64::INFINITY; 2],
            dt: [f64::INFINITY; 2],
            total: [0; 2],
        };
        for k in 0..2 {
            let (a, b) = (ray.from[k], ray.to[k]);
            let (ca, cb) = (a.floor() as i64, b.floor() as i64);
            t.cell[k] = ca;
            t.total[k] = (cb - ca).abs();
            t.step[k] = (cb - ca).signum();
            let d = b - a;
            if t.total[k] > 0 {
                t.dt[k] = 1.0 / d.abs();
                let boundary = if d > 0.0 { ca as f64 + 1.0 } else { ca as f64 };
                t.t0[k] = (boundary - a) / d;
            }
        }
        t
    }

    fn t(&self, k: usize, n: i64) -> f64 {
        self.t0[k] + n as f64 * self.dt[k]
    }

    /// Whether the next step, after `n` steps on each axis, is along x.
    fn steps_x(&self, n: [i64; 2]) -> bool {
        n[0] < self.total[0] && (n[1] == self.total[1] || self.t(0, n[0]) < self.t(1, n[1]))
    }

    /// Calls `visit(col, row, is_last)` for every cell of the segment whose row lies in
    /// `rows`, in order along the segment.
    pub fn for_rows(
        &self,
        rows: std::ops::Range<usize>,
        mut visit: impl FnMut(usize, usize, bool),
    ) {
        let (r_lo, r_hi) = (rows.start as i64, rows.end as i64);
        let y0 = self.cell[1];
        let y1 = y0 + self.step[1] * self.total[1];
        if y0.max(y1) < r_lo || y0.min(y1) >= r_hi {
            return;
        }
        // Fast-forward to the first row inside the band: k steps in y, and every x step
        // that comes before the k-th y step.
        let entry = if self.step[1] > 0 { r_lo } else { r_hi - 1 };
        let mut n = [0i64; 2];
        if !(r_lo..r_hi).contains(&y0) {
            let k = (entry - y0).abs();
            let ty = self.t(1, k - 1);
            n[0] = if self.dt[0].is_finite() {
                (((ty - self.t0[0]) / self.dt[0]).ceil().max(0.0) as i64).min(self.total[0])
            } else {
                0
            };
            while n[0] > 0 && !self.steps_x([n[0] - 1, k - 1]) {
                n[0] -= 1;
            }
            while self.steps_x([n[0], k - 1]) {
                n[0] += 1;
            }
            n[1] = k;
        }
        let steps = self.total[0] + self.total[1];
        // The same decision as `steps_x`, with the two crossing parameters kept between steps.
        let (mut tx, mut ty) = (self.t(0, n[0]), self.t(1, n[1]));
        loop {
            let col = self.cell[0] + self.step[0] * n[0];
            let row = self.cell[1] + self.step[1] * n[1];
            if !(r_lo..r_hi).contains(&row) {
                return;
            }
            let last = n[0] + n[1] == steps;
            visit(col as usize, row as usize, last);
            if last {
                return;
            }
            if n[0] < self.total[0] && (n[1] == self.total[1] || tx < ty) {
                n[0] += 1;
                tx = self.t(0, n[0]);
            } else {
                n[1] += 1;
                ty = self.t(1, n[1]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::grid::{Occupancy, probability};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cells(ray: &Ray, rows: std::ops::Range<usize>) -> Vec<(usize, usize, bool)> {
        let mut v = Vec::new();
        Traversal::new(ray).for_rows(rows, |c, r, l| v.push((c, r, l)));
        v
    }

    #[test]
    fn traversal_visits_the_cells_a_segment_crosses() {
        let ray = Ray {
            from: [0.5, 0.5],
            to: [3.5, 1.9],
            hit: true,
        };
        // Crossings: x = 1 at t = 1/6, y = 1 at t = 0.357, x = 2 at 0.5, x = 3 at 0.833.
        assert_eq!(
            cells(&ray, 0..10),
            [
                (0, 0, false),
                (1, 0, false),
                (1, 1, false),
                (2, 1, false),
                (3, 1, true)
            ]
        );
        // The band of row 1 alone starts where the segment enters it.
        assert_eq!(
            cells(&ray, 1..2),
            [(1, 1, false), (2, 1, false), (3, 1, true)]
        );
    }

    #[test]
    fn bands_together_visit_exactly_the_whole_traversal() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..2000 {
            let mut p = || [rng.random_range(0.0..50.0), rng.random_range(0.0..50.0)];
            let ray = Ray {
                from: p(),
                to: p(),
                hit: true,
            };
            let whole = cells(&ray, 0..50);
            // Each step moves to a 4-neighbour and the last cell holds the end point.
            for w in whole.windows(2) {
                let d = w[0].0.abs_diff(w[1].0) + w[0].1.abs_diff(w[1].1);
                assert_eq!(d, 1, "{ray:?}");
            }
            let end = whole.last().unwrap();
            assert_eq!(
                (end.0, end.1),
                (ray.to[0] as usize, ray.to[1] as usize),
                "{ray:?}"
            );
            let mut banded = Vec::new();
            for b in (0..50).step_by(7) {
                banded.extend(cells(&ray, b..(b + 7).min(50)));
            }
            let mut sorted = whole.clone();
            sorted.sort();
            banded.sort();
            assert_eq!(banded, sorted, "{ray:?}");
        }
    }

    /// A scanner over ±45° before a wall at x = 2 m; `no_return(a)` beams (by bearing)
    /// return nothing.
    fn wall_scan(no_return: impl Fn(f64) -> bool) -> Scan {
        let n = 91;
        Scan {
            stamp_ns: 0,
            frame_id: "laser".into(),
            start_angle: -std::f64::consts::FRAC_PI_4,
            angle_step: std::f64::consts::FRAC_PI_2 / (n - 1) as f64,
            ranges: (0..n)
                .map(|i| {
                    let a = -std::f64::consts::FRAC_PI_4
                        + std::f64::consts::FRAC_PI_2 * i as f64 / (n - 1) as f64;
                    if no_return(a) {
                        0.0
                    } else {
                        (2.0 / a.cos()) as f32
                    }
                })
                .collect(),
            intensities: Vec::new(),
            range_min: 0.1,
            range_max: 10.0,
            range_sigma: Vec::new(),
        }
    }

    /// A door in the wall (bearings within ±10°) returns nothing: free up to the stated
    /// distance along those beams when one is given, else unknown; the wall's beams are
    /// the same either way.
    #[test]
    fn a_beam_without_return_is_free_only_to_the_stated_distance() {
        let scan = wall_scan(|a| a.abs() < 10f64.to_radians());
        let pose = crate::model::pose2(10.0, 20.0, 0.3);
        let grid = |free: f64| {
            let params = Params {
                no_return_free_m: free,
                ..Params::default()
            };
            build(&[StationScan { pose, scan: &scan }], &params).unwrap()
        };
        let (none, three) = (grid(0.0), grid(3.0));
        let probability = |o: &Outcome, x: f64, y: f64| {
            let p = pose * Point2::new(x, y);
            o.grid.cell_of(p.x, p.y).and_then(|c| o.grid.probability(c))
        };
        for (x, y) in [(1.0, 0.0), (2.5, 0.1), (2.9, -0.2)] {
            assert_eq!(probability(&none, x, y), None, "({x}, {y}) without");
            assert!(
                probability(&three, x, y).is_some_and(|p| p < 0.5),
                "({x}, {y}) with 3 m: {:?}",
                probability(&three, x, y)
            );
        }
        // Beyond the stated distance, and beside the door behind the wall: unknown.
        assert_eq!(probability(&three, 3.2, 0.0), None);
        assert_eq!(probability(&three, 2.5, 1.5), None);
        // Past the wall where it stands (the bearing of 30°): occupied in both.
        for o in [&none, &three] {
            assert!(
                probability(o, 2.0 + 1e-3, 2.0 * 30f64.to_radians().tan()).is_some_and(|p| p > 0.5)
            );
        }
        assert_eq!(three.rays - none.rays, 19);
    }

    #[test]
    fn a_wall_is_occupied_the_room_free_and_behind_it_unknown() {
        let scan = wall_scan(|_| false);
        let pose = crate::model::pose2(10.0, 20.0, 0.3);
        let params = Params::default();
        let out = build(&[StationScan { pose, scan: &scan }], &params).unwrap();
        let g = &out.grid;
        let at = |x: f64, y: f64| {
            let p = pose * Point2::new(x, y);
            g.cell_of(p.x, p.y).unwrap()
        };
        assert_eq!(
            g.classify(at(2.0 + 1e-3, 0.0), 0.65, 0.2),
            Occupancy::Occupied
        );
        assert_eq!(g.classify(at(1.0, 0.0), 0.65, 0.2), Occupancy::Free);
        assert_eq!(g.probability(at(2.5, 0.0)), None, "behind the wall");
        assert_eq!(g.probability(at(-0.08, 0.0)), None, "behind the scanner");
        // Clamping: the scanner's own cell, crossed by every beam, sits at p_min exactly.
        let own = g.probability(at(0.0, 0.0)).unwrap();
        assert!((own - params.p_min).abs() < 1e-6, "{own}");
        assert!(out.updates > out.rays && out.known_cells > 0);
    }

    #[test]
    fn the_grid_is_the_same_on_any_number_of_threads() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let rays: Vec<Ray> = (0..3000)
            .map(|_| Ray {
                from: [rng.random_range(0.0..200.0), rng.random_range(0.0..200.0)],
                to: [rng.random_range(0.0..200.0), rng.random_range(0.0..200.0)],
                hit: rng.random(),
            })
            .collect();
        let p = Params::default();
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| integrate(&rays, 200, 200, &p))
        };
        let (a, na) = run(1);
        let (b, nb) = run(3);
        assert_eq!(na, nb);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    #[test]
    fn log_odds_and_probability_are_inverse() {
        for p in [0.01, 0.12, 0.5, 0.7, 0.97] {
            assert!((probability(log_odds(p)) - p).abs() < 1e-12);
        }
    }
}
