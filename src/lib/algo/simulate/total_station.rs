//! The total-station ground truth: wall corners and wall points measured by polar
//! observation from one or more set-ups, with a TPS400's noise.

use crate::error::Result;
use crate::geo::Projection;
use crate::model::world::StationPlan;
use crate::model::world::World;
use nalgebra::Point2;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// A total station and how it is used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TotalStationModel {
    /// Distance σ: constant part, m, plus `sigma_distance_ppm` of the distance.
    pub sigma_distance_m: f64,
    pub sigma_distance_ppm: f64,
    /// Angle σ (horizontal and vertical), arc seconds.
    pub sigma_angle_arcsec: f64,
    /// Instrument height above the ground, m.
    pub instrument_height_m: f64,
    /// Set-up points; empty: chosen among the stations until every point is seen.
    pub setups: Vec<[f64; 2]>,
    /// Spacing of the wall points, m.
    pub wall_spacing_m: f64,
    /// Smallest turn between two walls that makes a corner, deg.
    pub corner_angle_deg: f64,
    /// Smallest angle between line of sight and wall for a usable reflectorless shot, deg.
    pub min_incidence_deg: f64,
}

impl Default for TotalStationModel {
    /// A Leica TPS400: 2 mm + 2 ppm, 5″ (seed 001's tachymeter).
    fn default() -> Self {
        TotalStationModel {
            sigma_distance_m: 0.002,
            sigma_distance_ppm: 2.0,
            sigma_angle_arcsec: 5.0,
            instrument_height_m: 1.5,
            setups: Vec::new(),
            wall_spacing_m: 1.0,
            corner_angle_deg: 20.0,
            min_incidence_deg: 15.0,
        }
    }
}

/// One measured point.
#[derive(Debug, Clone, PartialEq)]
pub struct TsObservation {
    pub id: String,
    /// `corner` or `wall`.
    pub code: String,
    /// Set-up coordinates (x, y, ground height).
    pub setup: [f64; 3],
    pub instrument_height: f64,
    pub reflector_height: f64,
    /// Horizontal direction = grid azimuth, clockwise from north, rad.
    pub hz: f64,
    /// Zenith angle, rad.
    pub v: f64,
    /// Slope distance (a ground distance), m.
    pub slope: f64,
    /// Coordinates computed from the polar observation, m.
    pub east: f64,
    pub north: f64,
    pub height: f64,
    /// σ of east and north from the observation's error propagation, m.
    pub sigma_e: f64,
    pub sigma_n: f64,
    /// Where the point really is.
    pub truth: [f64; 2],
}

struct Candidate {
    id: String,
    code: &'static str,
    p: Point2<f64>,
    /// Direction of the wall it lies on (for the incidence test), unit.
    along: nalgebra::Vector2<f64>,
}

/// The longest reflectorless distance of common total stations, m: no set-up measures
/// farther, so points on walls beyond it of every station are not candidates (a damaged
/// world with a wall thousands of kilometres long would otherwise yield millions).
const REFLECTORLESS_RANGE_M: f64 = 500.0;

/// The part of the segment a–b inside the box lo–hi, as parameters 0 ≤ t0 < t1 ≤ 1 along
/// it (Liang–Barsky), or `None` when it misses the box.
fn clip(a: Point2<f64>, b: Point2<f64>, lo: Point2<f64>, hi: Point2<f64>) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    let d = b - a;
    for (p, q) in [
        (-d.x, a.x - lo.x),
        (d.x, hi.x - a.x),
        (-d.y, a.y - lo.y),
        (d.y, hi.y - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    (t0 < t1).then_some((t0, t1))
}

impl TotalStationModel {
    /// Corners, and points every `wall_spacing_m` on the walls' parts within the box
    /// `reach`.
    fn candidates(&self, world: &World, reach: (Point2<f64>, Point2<f64>)) -> Vec<Candidate> {
        let mut out = Vec::new();
        for (i, c) in world
            .corners(self.corner_angle_deg.to_radians())
            .into_iter()
            .enumerate()
        {
            out.push(Candidate {
                id: format!("C{:03}", i + 1),
                code: "corner",
                p: c,
                along: nalgebra::Vector2::zeros(),
            });
        }
        let mut n = 0;
        for w in &world.walls {
            let Some((t0, t1)) = clip(w.a, w.b, reach.0, reach.1) else {
                continue;
            };
            // A wall wholly in reach keeps its own ends (exact, as before clipping).
            let at = |t: f64| {
                if t <= 0.0 {
                    w.a
                } else if t >= 1.0 {
                    w.b
                } else {
                    w.a + (w.b - w.a) * t
                }
            };
            let (a, b) = (at(t0), at(t1));
            let v = b - a;
            let len = v.norm();
            if len < 0.5 * self.wall_spacing_m {
                continue;
            }
            let m = (len / self.wall_spacing_m).round().max(1.0) as usize;
            for j in 0..m {
                n += 1;
                out.push(Candidate {
                    id: format!("W{n:03}"),
                    code: "wall",
                    p: a + v * ((j as f64 + 0.5) / m as f64),
                    along: v / len,
                });
            }
        }
        out
    }

    fn sees(&self, world: &World, from: &Point2<f64>, c: &Candidate) -> bool {
        let d = (c.p - from).norm();
        if d < 0.5 {
            return false;
        }
        if c.along.norm() > 0.0 {
            let sin_incidence = ((c.p - from) / d).perp(&c.along).abs();
            if sin_incidence < self.min_incidence_deg.to_radians().sin() {
                return false;
            }
        }
        world.first_hit(from, &c.p) >= d - 1e-6
    }

    /// Measures every candidate point from the first set-up that sees it.
    pub fn observe(
        &self,
        world: &World,
        stations: &[StationPlan],
        projection: Option<&Projection>,
        rng: &mut impl Rng,
    ) -> Result<Vec<TsObservation>> {
        let spots = stations
            .iter()
            .map(|s| Point2::from(s.pose.translation.vector))
            .chain(self.setups.iter().map(|s| Point2::new(s[0], s[1])));
        let (lo, hi) = spots.fold(
            (
                Point2::new(f64::MAX, f64::MAX),
                Point2::new(f64::MIN, f64::MIN),
            ),
            |(lo, hi), p| (lo.inf(&p), hi.sup(&p)),
        );
        let margin = nalgebra::Vector2::repeat(REFLECTORLESS_RANGE_M);
        let candidates = self.candidates(world, (lo - margin, hi + margin));
        let setups: Vec<Point2<f64>> = if self.setups.is_empty() {
            self.choose_setups(world, stations, &candidates)
        } else {
            self.setups
                .iter()
                .map(|s| Point2::new(s[0], s[1]))
                .collect()
        };
        let sigma_angle = (self.sigma_angle_arcsec / 3600.0).to_radians();
        let mut out = Vec::new();
        for c in &candidates {
            let Some(s) = setups.iter().find(|s| self.sees(world, s, c)) else {
                continue;
            };
            let k = match projection {
                Some(p) => p.factors(s.x, s.y)?.0,
                None => 1.0,
            };
            let grid = c.p - s;
            let ground = grid.norm() / k;
            let sigma_d = self.sigma_distance_m + self.sigma_distance_ppm * 1e-6 * ground;
            let mut n = || -> f64 { StandardNormal.sample(&mut *rng) };
            let hz = grid.x.atan2(grid.y).rem_euclid(std::f64::consts::TAU) + sigma_angle * n();
            let v = std::f64::consts::FRAC_PI_2 + sigma_angle * n();
            let slope = ground + sigma_d * n();
            let horizontal = slope * v.sin() * k;
            out.push(TsObservation {
                id: c.id.clone(),
                code: c.code.to_string(),
                setup: [s.x, s.y, 0.0],
                instrument_height: self.instrument_height_m,
                reflector_height: self.instrument_height_m,
                hz,
                v,
                slope,
                east: s.x + horizontal * hz.sin(),
                north: s.y + horizontal * hz.cos(),
                height: slope * v.cos(),
                sigma_e: sigma_d.hypot(ground * sigma_angle),
                sigma_n: sigma_d.hypot(ground * sigma_angle),
                truth: [c.p.x, c.p.y],
            });
        }
        Ok(out)
    }

    /// Greedy set-up choice among the stations: each next set-up sees most of what the
    /// previous ones did not.
    fn choose_setups(
        &self,
        world: &World,
        stations: &[StationPlan],
        candidates: &[Candidate],
    ) -> Vec<Point2<f64>> {
        let spots: Vec<Point2<f64>> = stations
            .iter()
            .map(|s| Point2::from(s.pose.translation.vector))
            .collect();
        let visible: Vec<Vec<bool>> = spots
            .iter()
            .map(|s| candidates.iter().map(|c| self.sees(world, s, c)).collect())
            .collect();
        let mut seen = vec![false; candidates.len()];
        let mut chosen = Vec::new();
        loop {
            let gain = |v: &Vec<bool>| v.iter().zip(&seen).filter(|(a, b)| **a && !**b).count();
            let Some((best, g)) = visible
                .iter()
                .enumerate()
                .map(|(i, v)| (i, gain(v)))
                .max_by_key(|&(i, g)| (g, std::cmp::Reverse(i)))
            else {
                break;
            };
            if g == 0 {
                break;
            }
            for (s, v) in seen.iter_mut().zip(&visible[best]) {
                *s |= *v;
            }
            chosen.push(spots[best]);
        }
        chosen
    }
}
