//! Exact ray casting in the simulated world (`model::world`): its wall segments and round
//! obstacles as a scanner sees them.

use crate::model::Pose2;
use crate::model::world::World;
use nalgebra::{Point2, Vector2};
use std::f64::consts::TAU;

/// The angular layout of a scan's beams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamLayout {
    /// Bearing of beam 0 in the sensor frame, rad.
    pub start_angle: f64,
    /// Increment, rad (either sign).
    pub angle_step: f64,
    pub beams: usize,
}

impl BeamLayout {
    pub fn bearing(&self, i: usize) -> f64 {
        self.start_angle + self.angle_step * i as f64
    }
}

/// Unit vector at angle `a`.
fn dir(a: f64) -> Vector2<f64> {
    let (s, c) = a.sin_cos();
    Vector2::new(c, s)
}

fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

impl World {
    /// Exact distance along each beam from `pose` to the first wall or obstacle
    /// (`f64::INFINITY` where nothing is hit), in the world's units.
    ///
    /// Rather than testing every beam against every object, each object is projected onto
    /// the beams it subtends (an angular interval) and intersected with those beams only:
    /// the cost is objects + beams × depth complexity, microseconds for 3600 beams.
    pub fn cast(&self, pose: &Pose2, layout: &BeamLayout) -> Vec<f64> {
        let n = layout.beams;
        let mut ranges = vec![f64::INFINITY; n];
        if n == 0 {
            return ranges;
        }
        let p = Point2::from(pose.translation.vector);
        let heading = pose.rotation.angle();
        let step = layout.angle_step.abs();
        // Beam index 0 of the ascending layout, and how to map back to the scan's order.
        let (origin, ascending) = if layout.angle_step >= 0.0 {
            (layout.start_angle, true)
        } else {
            (layout.bearing(n - 1), false)
        };
        let turn = (TAU / step).round() as i64;
        let mut visit = |lo: f64, width: f64, hit: &dyn Fn(&Vector2<f64>) -> Option<f64>| {
            let u = (lo - heading - origin).rem_euclid(TAU);
            let first = (u / step - 1e-9).ceil() as i64;
            let last = ((u + width) / step + 1e-9).floor() as i64;
            for k in first..=last {
                let mut j = k;
                if j >= turn && turn > 0 {
                    j -= turn;
                }
                if j < 0 || j as usize >= n {
                    continue;
                }
                let i = if ascending {
                    j as usize
                } else {
                    n - 1 - j as usize
                };
                let d = dir(heading + layout.bearing(i));
                if let Some(t) = hit(&d) {
                    if t < ranges[i] {
                        ranges[i] = t;
                    }
                }
            }
        };
        for w in &self.walls {
            let a = w.a - p;
            let b = w.b - p;
            let e = w.b - w.a;
            if cross(&a, &e).abs() < 1e-12 {
                continue; // seen edge-on: the wall has no width
            }
            let (ba, bb) = (a.y.atan2(a.x), b.y.atan2(b.x));
            let mut width = (bb - ba).rem_euclid(TAU);
            let mut lo = ba;
            if width > std::f64::consts::PI {
                width = TAU - width;
                lo = bb;
            }
            visit(lo, width, &|d| {
                let denom = cross(d, &e);
                if denom.abs() < 1e-15 {
                    return None;
                }
                let t = cross(&a, &e) / denom;
                let s = cross(&a, d) / denom;
                (t > 0.0 && (-1e-9..=1.0 + 1e-9).contains(&s)).then_some(t)
            });
        }
        for o in &self.obstacles {
            let c = o.center - p;
            let d2 = c.norm_squared();
            if d2 <= o.radius * o.radius {
                continue; // the sensor stands inside it
            }
            let half = (o.radius / d2.sqrt()).asin();
            let bearing = c.y.atan2(c.x);
            visit(bearing - half, 2.0 * half, &|d| {
                let along = d.dot(&c);
                let disc = o.radius * o.radius - (d2 - along * along);
                (disc >= 0.0 && along > 0.0).then(|| along - disc.sqrt())
            });
        }
        ranges
    }

    /// Distance from `from` to the first object along the direction to `to`, for visibility
    /// tests (a total station's line of sight).
    pub fn first_hit(&self, from: &Point2<f64>, to: &Point2<f64>) -> f64 {
        let v = to - from;
        let pose = Pose2::new(from.coords, v.y.atan2(v.x));
        let layout = BeamLayout {
            start_angle: 0.0,
            angle_step: 1.0,
            beams: 1,
        };
        self.cast(&pose, &layout)[0]
    }

    /// Wall end points where two walls meet at an angle of at least `min_angle` rad.
    pub fn corners(&self, min_angle: f64) -> Vec<Point2<f64>> {
        let mut out: Vec<Point2<f64>> = Vec::new();
        for (i, w) in self.walls.iter().enumerate() {
            for v in [w.a, w.b] {
                let meets = self.walls.iter().enumerate().any(|(j, u)| {
                    if i == j {
                        return false;
                    }
                    let (shared, other) = if (u.a - v).norm() < 1e-9 {
                        (true, u.b)
                    } else if (u.b - v).norm() < 1e-9 {
                        (true, u.a)
                    } else {
                        (false, v)
                    };
                    let mine = if v == w.a { w.b } else { w.a };
                    shared && {
                        let d1 = (mine - v).normalize();
                        let d2 = (other - v).normalize();
                        let angle = d1.dot(&d2).clamp(-1.0, 1.0).acos();
                        // A straight continuation (π) is no corner.
                        (std::f64::consts::PI - angle) >= min_angle
                    }
                });
                if meets && !out.iter().any(|c| (c - v).norm() < 1e-9) {
                    out.push(v);
                }
            }
        }
        out
    }
}
