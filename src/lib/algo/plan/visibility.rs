//! Area of visibility of a gap (seed 001 §4 C): the ring sector [α1, α2] × [d1, d2] about
//! the gap's normal from which it can be observed. Seed 001 spans it on one side of the
//! normal only, beyond it as seen from the robot; `both_sides: false` takes the side the
//! fragment runs out to instead (so the next view looks into the gap, wherever the robot
//! stands). By default both sides count, since a gap
//! in a concave corner, whose neighbouring face was never seen, is visible only from the
//! side it was seen from. The sector is cut into zones of equal angle; each zone is visible up to the first
//! segment its central ray from the gap meets (an inverse visibility scan), and no farther
//! than the scanner reaches the target density there: beams Δφ apart land r·Δφ / cos θ
//! apart on a wall seen at incidence θ, so d_gap needs r ≤ d_gap · cos θ / Δφ.

use super::gaps::Segment;
use super::{Gap, Params};
use nalgebra::{Point2, Vector2};

/// The area of visibility of one gap.
#[derive(Debug, Clone, PartialEq)]
pub struct Area {
    origin: Point2<f64>,
    normal: Vector2<f64>,
    along: Vector2<f64>,
    alpha1: f64,
    zone: f64,
    /// Zones on each side of the normal.
    zones: usize,
    d1: f64,
    /// How far each zone is visible, m: the zones beyond the normal (towards the gap's
    /// direction) first, then those on the other side.
    reach: Vec<f64>,
}

/// Rays start this far from the gap, so the gap's own segment (and others through the
/// same point) do not stop them, m.
const RAY_START: f64 = 0.05;

fn cross(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Distance along the ray `o + t·d` (d unit) to segment `s`, if it meets it beyond `RAY_START`.
pub fn hit(o: &Point2<f64>, d: &Vector2<f64>, s: &Segment) -> Option<f64> {
    let e = s.1 - s.0;
    let denom = cross(d, &e);
    if denom.abs() < 1e-12 {
        return None;
    }
    let a = s.0 - o;
    let t = cross(&a, &e) / denom;
    let u = cross(&a, d) / denom;
    (t > RAY_START && (0.0..=1.0).contains(&u)).then_some(t)
}

impl Area {
    /// The area of `gap` among `segments`, for a scanner of angular step `scanner_step` rad.
    pub fn new(gap: &Gap, segments: &[Segment], scanner_step: f64, params: &Params) -> Self {
        let zones = ((params.alpha2 - params.alpha1) / params.zone)
            .ceil()
            .max(1.0) as usize;
        let zone = (params.alpha2 - params.alpha1) / zones as f64;
        let sides: &[f64] = if params.both_sides {
            &[1.0, -1.0]
        } else {
            &[1.0]
        };
        // Every ray leaves on the normal's side and ends within d2: other segments cannot
        // cut it.
        let near: Vec<Segment> = segments
            .iter()
            .filter(|s| {
                let (a, b) = (s.0 - gap.position, s.1 - gap.position);
                let e = b - a;
                let t = (-a.dot(&e) / e.norm_squared().max(1e-18)).clamp(0.0, 1.0);
                (a.dot(&gap.normal) > 0.0 || b.dot(&gap.normal) > 0.0)
                    && (a + e * t).norm() <= params.d2
            })
            .copied()
            .collect();
        let reach = sides
            .iter()
            .flat_map(|&side| (0..zones).map(move |j| (side, j)))
            .map(|(side, j)| {
                let theta = params.alpha1 + (j as f64 + 0.5) * zone;
                let d = gap.normal * theta.cos() + gap.direction * (side * theta.sin());
                let density = if scanner_step > 0.0 {
                    params.d_gap * theta.cos() / scanner_step
                } else {
                    f64::INFINITY
                };
                near.iter()
                    .filter_map(|s| hit(&gap.position, &d, s))
                    .fold(params.d2.min(density), f64::min)
            })
            .collect();
        Area {
            origin: gap.position,
            normal: gap.normal,
            along: gap.direction,
            alpha1: params.alpha1,
            zone,
            zones,
            d1: params.d1,
            reach,
        }
    }

    /// The zone `p` lies in (index into `reach`) and its distance, if inside the sector.
    fn zone_of(&self, p: &Point2<f64>) -> Option<(usize, f64)> {
        let v = p - self.origin;
        let r = v.norm();
        let theta = v.dot(&self.along).atan2(v.dot(&self.normal));
        let j = ((theta.abs() - self.alpha1) / self.zone).floor();
        // Negated so that a NaN distance or angle is outside too.
        if !(r >= self.d1 && j >= 0.0) || j as usize >= self.zones {
            return None;
        }
        let side = if theta >= 0.0 { 0 } else { self.zones };
        (side + (j as usize) < self.reach.len()).then_some((side + j as usize, r))
    }

    /// Whether the gap can be observed from `p`.
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        self.zone_of(p).is_some_and(|(k, r)| r <= self.reach[k])
    }

    /// Whether `p` lies inside the area with its neighbouring zones on either side: off
    /// the edges a ray that grazes an occluder draws, where the gap's own station stands.
    pub fn contains_firmly(&self, p: &Point2<f64>) -> bool {
        self.zone_of(p).is_some_and(|(k, r)| {
            let side = k / self.zones * self.zones;
            let lo = k.saturating_sub(1).max(side);
            let hi = (k + 1).min(side + self.zones - 1);
            self.reach[lo..=hi].iter().all(|&reach| r <= reach)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gap() -> Gap {
        // A fragment along y = 0 ending at the origin, running out along +x, seen from +y.
        Gap {
            position: Point2::origin(),
            direction: Vector2::new(1.0, 0.0),
            normal: Vector2::new(0.0, 1.0),
            fragment: 0,
            counter: 0,
            given_up: false,
            partner: None,
        }
    }

    fn at(theta_deg: f64, r: f64) -> Point2<f64> {
        let t = theta_deg.to_radians();
        Point2::new(r * t.sin(), r * t.cos())
    }

    #[test]
    fn the_open_sector_is_the_ring_between_the_angles_on_the_gap_side() {
        let p = Params {
            both_sides: false,
            ..Params::default()
        };
        let a = Area::new(&gap(), &[], 0.0, &p);
        assert!(a.contains(&at(30.0, 3.0)));
        assert!(a.contains(&at(6.0, 0.31)) && a.contains(&at(59.0, 7.49)));
        assert!(!a.contains(&at(30.0, 0.29)), "inside d1");
        assert!(!a.contains(&at(30.0, 7.51)), "beyond d2");
        assert!(!a.contains(&at(4.0, 3.0)), "below α1");
        assert!(!a.contains(&at(61.0, 3.0)), "beyond α2");
        assert!(
            !a.contains(&at(-30.0, 3.0)),
            "the side the fragment was seen from"
        );
        assert!(!a.contains(&at(150.0, 3.0)), "behind the wall");
        let both = Area::new(&gap(), &[], 0.0, &Params::default());
        assert!(both.contains(&at(-30.0, 3.0)) && both.contains(&at(30.0, 3.0)));
        assert!(!both.contains(&at(-4.0, 3.0)) && !both.contains(&at(-61.0, 3.0)));
        assert!(!both.contains(&at(-150.0, 3.0)), "behind the wall");
    }

    #[test]
    fn a_segment_in_front_of_the_gap_cuts_its_zones() {
        let p = Params::default();
        // A segment at y = 2 from x = 0.5 to 1.5: directions 14°–37° from the normal meet it.
        let wall = (Point2::new(0.5, 2.0), Point2::new(1.5, 2.0));
        let a = Area::new(&gap(), &[wall], 0.0, &p);
        assert!(a.contains(&at(25.0, 2.0)), "in front of the segment");
        assert!(!a.contains(&at(25.0, 3.0)), "behind it");
        assert!(a.contains(&at(45.0, 5.0)), "beside it");
        assert!(a.contains(&at(10.0, 5.0)), "beside it, nearer the normal");
        // Firmly inside: off the zones whose neighbours the segment cuts.
        assert!(a.contains(&at(40.0, 5.0)) && !a.contains_firmly(&at(37.5, 5.0)));
        assert!(a.contains_firmly(&at(45.0, 5.0)) && a.contains_firmly(&at(25.0, 1.0)));
    }

    #[test]
    fn the_density_bound_shortens_the_reach_at_grazing_angles() {
        let p = Params::default();
        // bosch-3600: 0.1° steps reach 2 cm spacing at 11.5 m · cos θ.
        let a = Area::new(&gap(), &[], 0.1f64.to_radians(), &p);
        assert!(
            a.contains(&at(20.0, 7.4)),
            "7.5 m limit: cos 20° · 11.46 = 10.8 m"
        );
        assert!(
            a.contains(&at(55.0, 6.4)) && !a.contains(&at(55.0, 6.8)),
            "cos 55° · 11.46 = 6.57 m"
        );
    }

    #[test]
    fn a_gap_with_a_non_finite_normal_is_seen_from_nowhere() {
        let nan = Gap {
            normal: Vector2::new(f64::NAN, f64::NAN),
            ..gap()
        };
        let a = Area::new(&nan, &[], 0.0, &Params::default());
        for (theta, r) in [(30.0, 3.0), (-30.0, 1.0), (150.0, 5.0)] {
            assert!(!a.contains(&at(theta, r)), "{theta}° {r} m");
            assert!(!a.contains_firmly(&at(theta, r)), "{theta}° {r} m");
        }
    }
}
