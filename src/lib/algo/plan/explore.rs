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
use crate::algo::simulate::world::World;
use crate::error::{Error, Result};
use crate::model::{Features, Pose2, Scan, pose2};
use nalgebra::Point2;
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
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let first = observe(world, pose2(start.x, start.y, 0.0), p, &mut rng);
    if first.scan.points().next().is_none() {
        return Err(Error::Invalid(format!(
            "plan --explore: the start ({}, {}) sees no wall within {} m",
            start.x, start.y, p.laser.range_max
        )));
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
                completeness: completeness(world, &points, p.plan.d_gap),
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
        stations.push(observe(world, pose2(position.x, position.y, 0.0), p, &mut rng));
    }
}

fn all_points(stations: &[Station]) -> Vec<Point2<f64>> {
    stations
        .iter()
        .flat_map(|s| s.scan.points().map(move |(_, q)| s.pose * q))
        .collect()
}

/// Points farther than this from a wall are not on it, m (5σ of the bosch-class scanner).
const ON_WALL: f64 = 0.01;

/// The share of the world's wall length observed at the target density: a stretch of wall
/// counts where consecutive points on it lie no more than `d_gap` apart (and so do a
/// wall's ends and its first and last point).
pub fn completeness(world: &World, points: &[Point2<f64>], d_gap: f64) -> Completeness {
    let mut wall_length = 0.0;
    let mut observed = 0.0;
    for w in &world.walls {
        let e = w.b - w.a;
        let length = e.norm();
        if length == 0.0 {
            continue;
        }
        let u = e / length;
        let mut t: Vec<f64> = points
            .iter()
            .filter(|p| {
                let v = *p - w.a;
                (v.x * u.y - v.y * u.x).abs() <= ON_WALL
            })
            .map(|p| (p - w.a).dot(&u))
            .filter(|t| (-d_gap..=length + d_gap).contains(t))
            .map(|t| t.clamp(0.0, length))
            .collect();
        t.sort_by(f64::total_cmp);
        wall_length += length;
        let (Some(&lo), Some(&hi)) = (t.first(), t.last()) else {
            continue;
        };
        let mut covered: f64 = t
            .windows(2)
            .map(|s| s[1] - s[0])
            .filter(|&d| d <= d_gap)
            .sum();
        if lo <= d_gap {
            covered += lo;
        }
        if length - hi <= d_gap {
            covered += length - hi;
        }
        observed += covered;
    }
    Completeness {
        wall_length,
        observed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::simulate::world::Wall;

    #[test]
    fn completeness_counts_the_densely_observed_length_only() {
        let world = World {
            walls: vec![Wall {
                a: Point2::new(0.0, 0.0),
                b: Point2::new(10.0, 0.0),
            }],
            ..World::default()
        };
        // Dense (1 cm) from 0 to 4 m, sparse (5 cm) from 4 to 7 m, nothing beyond; a point
        // off the wall does not count.
        let mut pts: Vec<Point2<f64>> = (0..=400).map(|i| Point2::new(i as f64 * 0.01, 0.001)).collect();
        pts.extend((1..=60).map(|i| Point2::new(4.0 + i as f64 * 0.05, -0.002)));
        pts.push(Point2::new(8.0, 0.5));
        let c = completeness(&world, &pts, 0.02);
        assert!((c.wall_length - 10.0).abs() < 1e-12);
        assert!((c.observed - 4.0).abs() < 1e-6, "{c:?}");
        assert!((c.share() - 0.4).abs() < 1e-6);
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
        assert!(e.visits.len() >= 2 && e.visits.len() <= 8, "{}", e.visits.len());
        // The path to each station runs over accessible cells and ends at it.
        for v in &e.visits[1..] {
            assert!((v.path.last().unwrap() - v.position).norm() < 1e-9);
        }
    }
}
