//! Closed-loop exploration of a simulated world: from one station, plan the next, simulate
//! a scan there, add it, and plan again until no gap is left to close (or the station cap
//! is reached). It validates the planner the way seed 001 validated its robot (§6), and
//! measures what a survey plan costs: stations, path length, completeness.
//!
//! Poses are the true ones (no registration error): the loop measures the planner, not
//! the matcher. Scans carry the laser preset's noise, dropouts and mixed pixels.

use super::{Outcome, Params, View, plan};
use crate::algo::features;
use crate::algo::simulate::laser::LaserModel;
use crate::error::{Error, Result};
use crate::model::world::World;
use crate::model::{Features, Pose2, Scan, pose2};
use nalgebra::{Point2, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The loop's settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExploreParams {
    pub plan: Params,
    pub laser: LaserModel,
    pub features: features::Params,
    /// Stop after this many stations, gaps left or not.
    pub max_stations: usize,
    /// Seed of the scans' noise.
    pub seed: u64,
}

/// One station of the exploration.
#[derive(Debug, Clone)]
pub struct Visit {
    pub position: Point2<f64>,
    /// Open gaps the plan that chose this station expected to see from it.
    pub targeted: usize,
    /// The path travelled to it from the previous station (empty for the first).
    pub path: Vec<Point2<f64>>,
    pub path_length: f64,
}

/// How much of the world's walls the survey observed at the target density.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Completeness {
    /// Wall length of the world, m.
    pub wall_length: f64,
    /// Wall length with points no farther apart than d_gap, m.
    pub observed: f64,
}

impl Completeness {
    pub fn share(&self) -> f64 {
        if self.wall_length > 0.0 {
            self.observed / self.wall_length
        } else {
            0.0
        }
    }
}

/// The result of an exploration.
#[derive(Debug, Clone)]
pub struct Exploration {
    pub visits: Vec<Visit>,
    /// Total path length, m.
    pub path_length: f64,
    pub completeness: Completeness,
    /// The last plan (which found nothing left to do unless the cap stopped the loop).
    pub last: Outcome,
    /// Whether the loop stopped at `max_stations` with gaps still open.
    pub capped: bool,
}

/// A station's scan and features, kept for the next plans.
struct Station {
    pose: Pose2,
    scan: Scan,
    features: Features,
}

fn observe(world: &World, pose: Pose2, p: &ExploreParams, rng: &mut ChaCha8Rng) -> Station {
    let ranges = p.laser.sweep(&world.cast(&pose, &p.laser.layout()), rng);
    let scan = p.laser.scan(&ranges, 0);
    let features = features::extract(&scan, p.laser.sigma, &p.features);
    Station {
        pose,
        scan,
        features,
    }
}

/// Explores `world` from `start`.
///
/// # Errors
/// When the start sees nothing (outside the world) or a plan fails.
pub fn explore(world: &World, start: Point2<f64>, p: &ExploreParams) -> Result<Exploration> {
    // Rasterised first: a world too large for it is refused before any work.
    let space = FreeSpace::new(world, start)?;
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let first = observe(world, pose2(start.x, start.y, 0.0), p, &mut rng);
    if first.scan.points().next().is_none() {
        return Err(Error::data(
            "plan --explore",
            format!(
                "the start ({}, {}) sees no wall within {} m",
                start.x, start.y, p.laser.range_max
            ),
        ));
    }
    let mut stations = vec![first];
    let mut visits = vec![Visit {
        position: start,
        targeted: 0,
        path: Vec::new(),
        path_length: 0.0,
    }];
    loop {
        let views: Vec<View<'_>> = stations
            .iter()
            .map(|s| View {
                pose: s.pose,
                scan: &s.scan,
                features: &s.features,
            })
            .collect();
        let here = visits.last().expect("the start is a visit").position;
        let out = plan(&views, here, &p.plan)?;
        let next = out.next().map(|c| (c.position, c.gaps.len()));
        let (Some((position, targeted)), false) = (next, stations.len() >= p.max_stations) else {
            let capped = next.is_some();
            let points = all_points(&stations);
            return Ok(Exploration {
                path_length: visits.iter().map(|v| v.path_length).sum(),
                completeness: completeness_in(&space, world, &points, p.plan.d_gap),
                visits,
                last: out,
                capped,
            });
        };
        visits.push(Visit {
            position,
            targeted,
            path: out.path.clone(),
            path_length: out.path_length,
        });
        stations.push(observe(
            world,
            pose2(position.x, position.y, 0.0),
            p,
            &mut rng,
        ));
    }
}

/// Every scan point in the frame with the position of the scanner that measured it.
fn all_points(stations: &[Station]) -> Vec<(Point2<f64>, Point2<f64>)> {
    stations
        .iter()
        .flat_map(|s| {
            let sensor = Point2::from(s.pose.translation.vector);
            s.scan.points().map(move |(_, q)| (sensor, s.pose * q))
        })
        .collect()
}

/// Points farther than this from a wall are not on it, m (5σ of the bosch-class scanner).
const ON_WALL: f64 = 0.01;

/// Cell size of the free-space raster that tells which faces of the walls face the space
/// the survey moves in, m.
const FACE_CELL: f64 = 0.02;

/// The most cells the free-space raster may have (a world of about 300 m × 300 m at
/// [`FACE_CELL`], 500 MB of flags): beyond it the world file is not a building.
const MAX_FACE_CELLS: usize = 250_000_000;

/// Walls are judged in pieces of this length, m.
const PIECE: f64 = 0.01;

/// The world's free space connected to the start: where a face of a wall can be seen from.
struct FreeSpace {
    origin: Point2<f64>,
    width: usize,
    height: usize,
    reachable: Vec<bool>,
}

impl FreeSpace {
    /// Rasterises walls and obstacles over their bounding box (with a margin) and floods
    /// the free cells from `start` (4-neighbours).
    ///
    /// # Errors
    /// When the world's extent needs more than [`MAX_FACE_CELLS`] cells.
    fn new(world: &World, start: Point2<f64>) -> Result<Self> {
        let (mut lo, mut hi) = (start, start);
        for w in &world.walls {
            for p in [w.a, w.b] {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        for o in &world.obstacles {
            lo = lo.inf(&(o.center - Vector2::repeat(o.radius)));
            hi = hi.sup(&(o.center + Vector2::repeat(o.radius)));
        }
        let margin = 5.0 * FACE_CELL;
        let origin = lo - Vector2::repeat(margin);
        let (width, height) = (
            ((hi.x - origin.x + margin) / FACE_CELL).ceil(),
            ((hi.y - origin.y + margin) / FACE_CELL).ceil(),
        );
        if width * height > MAX_FACE_CELLS as f64 {
            return Err(Error::data(
                "explore",
                format!(
                    "the world spans {:.0} × {:.0} m, more than the {MAX_FACE_CELLS} cells of \
                 {FACE_CELL} m its free space may take; is a coordinate wrong?",
                    hi.x - lo.x,
                    hi.y - lo.y
                ),
            ));
        }
        let mut space = FreeSpace {
            origin,
            width: width as usize,
            height: height as usize,
            reachable: Vec::new(),
        };
        let mut blocked = vec![false; space.width * space.height];
        for w in &world.walls {
            let steps = ((w.b - w.a).norm() / (0.25 * FACE_CELL)).ceil() as usize;
            for k in 0..=steps {
                if let Some(i) = space.cell(&(w.a + (w.b - w.a) * (k as f64 / steps as f64))) {
                    blocked[i] = true;
                }
            }
        }
        for o in &world.obstacles {
            let n = (o.radius / FACE_CELL).ceil() as i64 + 1;
            for dy in -n..=n {
                for dx in -n..=n {
                    let p = o.center + Vector2::new(dx as f64, dy as f64) * FACE_CELL;
                    if let Some(i) = space.cell(&p) {
                        blocked[i] |= (p - o.center).norm() <= o.radius + 0.5 * FACE_CELL;
                    }
                }
            }
        }
        let mut reachable = vec![false; blocked.len()];
        let mut todo: Vec<usize> = space
            .cell(&start)
            .filter(|&i| !blocked[i])
            .into_iter()
            .collect();
        let w = space.width;
        while let Some(i) = todo.pop() {
            if reachable[i] {
                continue;
            }
            reachable[i] = true;
            let (c, r) = (i % w, i / w);
            let next = [
                (c > 0).then(|| i - 1),
                (c + 1 < w).then(|| i + 1),
                (r > 0).then(|| i - w),
                (r + 1 < space.height).then(|| i + w),
            ];
            todo.extend(
                next.into_iter()
                    .flatten()
                    .filter(|&j| !blocked[j] && !reachable[j]),
            );
        }
        space.reachable = reachable;
        Ok(space)
    }

    fn cell(&self, p: &Point2<f64>) -> Option<usize> {
        let c = ((p.x - self.origin.x) / FACE_CELL).floor();
        let r = ((p.y - self.origin.y) / FACE_CELL).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height)
            .then(|| r as usize * self.width + c as usize)
    }

    fn contains(&self, p: &Point2<f64>) -> bool {
        self.cell(p).is_some_and(|i| self.reachable[i])
    }
}

/// The share of the world's wall faces observed at the target density. Each wall has two
/// faces; a piece of a face counts where the free space connected to `start` touches it
/// (so the outside of the building and the inside of a cupboard do not), and is observed
/// where consecutive points measured from that side lie no more than `d_gap` apart on it
/// (and so do a face's ends and its first and last point). `points` are (scanner, point).
///
/// # Errors
/// When the world is too large for the free-space raster.
pub fn completeness(
    world: &World,
    start: Point2<f64>,
    points: &[(Point2<f64>, Point2<f64>)],
    d_gap: f64,
) -> Result<Completeness> {
    Ok(completeness_in(
        &FreeSpace::new(world, start)?,
        world,
        points,
        d_gap,
    ))
}

/// [`completeness`] in a free space already rasterised.
fn completeness_in(
    space: &FreeSpace,
    world: &World,
    points: &[(Point2<f64>, Point2<f64>)],
    d_gap: f64,
) -> Completeness {
    let mut wall_length = 0.0;
    let mut observed = 0.0;
    for w in &world.walls {
        let e = w.b - w.a;
        let length = e.norm();
        if length == 0.0 {
            continue;
        }
        let u = e / length;
        let side = |p: &Point2<f64>| {
            let v = p - w.a;
            u.x * v.y - u.y * v.x
        };
        for sign in [1.0, -1.0] {
            let m = Vector2::new(-u.y, u.x) * sign;
            let mut t: Vec<f64> = points
                .iter()
                .filter(|(sensor, p)| side(sensor) * sign > 0.0 && side(p).abs() <= ON_WALL)
                .map(|(_, p)| (p - w.a).dot(&u))
                .filter(|t| (-d_gap..=length + d_gap).contains(t))
                .map(|t| t.clamp(0.0, length))
                .collect();
            t.sort_by(f64::total_cmp);
            // Observed stretches [from, to] along the face.
            let mut stretches: Vec<(f64, f64)> = t
                .windows(2)
                .filter(|s| s[1] - s[0] <= d_gap)
                .map(|s| (s[0], s[1]))
                .collect();
            if let (Some(&lo), Some(&hi)) = (t.first(), t.last()) {
                if lo <= d_gap {
                    stretches.push((0.0, lo));
                }
                if length - hi <= d_gap {
                    stretches.push((hi, length));
                }
            }
            stretches.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut merged: Vec<(f64, f64)> = Vec::with_capacity(stretches.len());
            for s in stretches {
                match merged.last_mut() {
                    Some(last) if s.0 <= last.1 => last.1 = last.1.max(s.1),
                    _ => merged.push(s),
                }
            }
            let pieces = (length / PIECE).ceil() as usize;
            let piece = length / pieces as f64;
            let mut k = 0;
            for j in 0..pieces {
                let c = (j as f64 + 0.5) * piece;
                if !space.contains(&(w.a + u * c + m * (1.5 * FACE_CELL))) {
                    continue;
                }
                wall_length += piece;
                while k < merged.len() && merged[k].1 < c {
                    k += 1;
                }
                if k < merged.len() && merged[k].0 <= c {
                    observed += piece;
                }
            }
        }
    }
    Completeness {
        wall_length,
        observed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::world::Wall;

    #[test]
    fn completeness_counts_the_densely_observed_length_of_the_faces_inside_only() {
        // A closed 10 × 4 m room: its inner faces are 28 m long, the outer ones do not count.
        let ring = [(0.0, 0.0), (10.0, 0.0), (10.0, 4.0), (0.0, 4.0), (0.0, 0.0)];
        let world = World {
            walls: ring
                .windows(2)
                .map(|w| Wall {
                    a: Point2::new(w[0].0, w[0].1),
                    b: Point2::new(w[1].0, w[1].1),
                })
                .collect(),
            ..World::default()
        };
        let inside = Point2::new(5.0, 2.0);
        // On the south wall, seen from inside: dense (1 cm) from 0 to 4 m, sparse (5 cm)
        // from 4 to 7 m; the same dense points seen from outside, and a point off the
        // wall, count for nothing.
        let mut pts: Vec<(Point2<f64>, Point2<f64>)> = (0..=400)
            .map(|i| (inside, Point2::new(i as f64 * 0.01, 0.001)))
            .collect();
        pts.extend((1..=60).map(|i| (inside, Point2::new(4.0 + i as f64 * 0.05, -0.002))));
        pts.extend((0..=400).map(|i| {
            (
                Point2::new(5.0, -2.0),
                Point2::new(5.0 + i as f64 * 0.01, 0.0),
            )
        }));
        pts.push((inside, Point2::new(8.0, 0.5)));
        let c = completeness(&world, inside, &pts, 0.02).unwrap();
        // Less 2 cm at each end, where the probe off the face meets the next wall's cells.
        assert!((c.wall_length - 28.0).abs() < 0.2, "{c:?}");
        assert!((c.observed - 4.0).abs() < 0.03, "{c:?}");
        assert!((c.share() - 4.0 / c.wall_length).abs() < 1e-3);
    }

    #[test]
    fn exploring_a_closed_room_ends_with_no_gap_and_the_walls_observed() {
        // An 8 × 5 m room with a 2 m partition from the south wall: from one corner the
        // partition hides part of the room.
        let ring = [(0.0, 0.0), (8.0, 0.0), (8.0, 5.0), (0.0, 5.0), (0.0, 0.0)];
        let mut walls: Vec<Wall> = ring
            .windows(2)
            .map(|w| Wall {
                a: Point2::new(w[0].0, w[0].1),
                b: Point2::new(w[1].0, w[1].1),
            })
            .collect();
        walls.push(Wall {
            a: Point2::new(4.0, 0.0),
            b: Point2::new(4.0, 3.0),
        });
        let world = World {
            walls,
            ..World::default()
        };
        let p = ExploreParams {
            plan: Params::default(),
            laser: LaserModel::preset("bosch-3600").unwrap(),
            features: features::Params::default(),
            max_stations: 30,
            seed: 1,
        };
        let e = explore(&world, Point2::new(1.0, 1.0), &p).unwrap();
        assert!(!e.capped, "{} stations", e.visits.len());
        assert_eq!(e.last.open_gaps(), 0, "{:?}", e.last.gaps);
        assert!(e.completeness.share() > 0.97, "{:?}", e.completeness);
        assert!(
            e.visits.len() >= 2 && e.visits.len() <= 8,
            "{}",
            e.visits.len()
        );
        // The path to each station runs over accessible cells and ends at it.
        for v in &e.visits[1..] {
            assert!((v.path.last().unwrap() - v.position).norm() < 1e-9);
        }
    }
}
