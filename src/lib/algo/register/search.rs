//! What a registration without a prior searches, decided from the scans themselves:
//! the relative rotations their walls allow, the translations their extent allows, and a
//! rotation-invariant descriptor that ranks which stations are likely to overlap.
//!
//! **Rotations.** A wall seen from two stations on the same side has the same normal in
//! the world, so the length-weighted histograms of the segment normals (each pointing from
//! the sensor to its segment) of two overlapping scans are rotated copies of each other,
//! up to what each one sees of the other's walls (the angle histogram of Weiss, Wetzler and
//! von Puttkamer, 1994). The peaks of their circular cross-correlation are the candidate
//! rotations; a room with four walls gives four, one of them right, and the correlative
//! search decides among them over a few degrees about each instead of the full turn.
//!
//! **Translations.** The new station stands where the reference scan's points are, or
//! close: the window is the reference's bounding box grown by a margin.
//!
//! **Descriptor.** The distances between pairs of parallel walls — a room's widths, seen
//! as two segments with opposite normals at r₁ + r₂, and a wall and a set-back face on the
//! same side at |r₁ − r₂| — do not change with where the station stands in the room or how
//! it is turned. Their length-weighted histogram (log scale) is the descriptor; two
//! stations seeing the same room share its widths.

use crate::model::{LineSegment, Pose2};
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// How rotations, windows and descriptors are drawn from the scans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchParams {
    /// Segments shorter than this do not vote for a rotation or a width, m.
    pub min_length: f64,
    /// σ of the blur of the normals' histogram, rad: the orientation error of a segment.
    pub normal_blur_rad: f64,
    /// Peaks of the correlation below this share of the highest are not tried.
    pub peak_share: f64,
    /// At most this many candidate rotations a pair.
    pub max_rotations: usize,
    /// Half-width of the search about each candidate rotation, rad.
    pub rotation_half_width_rad: f64,
    /// Segments of both scans together shorter than this (m): too few walls to trust the
    /// histogram, so the full turn is searched.
    pub min_total_length: f64,
    /// The translation window is the reference scan's extent grown by this, m.
    pub window_margin_m: f64,
}

impl Default for SearchParams {
    fn default() -> Self {
        SearchParams {
            min_length: 0.3,
            normal_blur_rad: 1.5f64.to_radians(),
            peak_share: 0.2,
            max_rotations: 8,
            rotation_half_width_rad: 2.5f64.to_radians(),
            min_total_length: 4.0,
            window_margin_m: 2.0,
        }
    }
}

/// Bins of the normals' histogram over the full turn.
const NORMAL_BINS: usize = 360;

/// A scan's segment normals, length-weighted and blurred, over the full turn.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalHistogram {
    bins: Vec<f64>,
    /// Length of the segments that voted, m.
    pub total_length: f64,
}

impl NormalHistogram {
    pub fn new(lines: &[LineSegment], p: &SearchParams) -> Self {
        let width = TAU / NORMAL_BINS as f64;
        let mut bins = vec![0.0; NORMAL_BINS];
        let mut total_length = 0.0;
        let reach = (3.0 * p.normal_blur_rad / width).ceil() as i64;
        for l in lines.iter().filter(|l| l.length() >= p.min_length) {
            let len = l.length();
            total_length += len;
            let centre = l.alpha.rem_euclid(TAU) / width;
            let c = centre.floor() as i64;
            for k in c - reach..=c + reach + 1 {
                let d = (k as f64 + 0.5 - centre) * width;
                let w = (-0.5 * (d / p.normal_blur_rad).powi(2)).exp();
                bins[k.rem_euclid(NORMAL_BINS as i64) as usize] += len * w;
            }
        }
        NormalHistogram { bins, total_length }
    }
}

/// The candidate rotations of `b`'s frame in `a`'s (rad, wrapped), best first: the
/// peaks of the circular cross-correlation of their normals' histograms, refined between
/// bins by a parabola. `None` when the scans have too few walls to tell: search the full
/// turn.
pub fn rotation_candidates(
    a: &NormalHistogram,
    b: &NormalHistogram,
    p: &SearchParams,
) -> Option<Vec<f64>> {
    if a.total_length.min(b.total_length) < 0.5 * p.min_total_length
        || a.total_length + b.total_length < p.min_total_length
    {
        return None;
    }
    let n = NORMAL_BINS;
    // c[k]: a's bins against b's turned by k bins (a wall at α_b in b is at α_b + θ in a).
    let c: Vec<f64> = (0..n)
        .map(|k| (0..n).map(|i| a.bins[(i + k) % n] * b.bins[i]).sum())
        .collect();
    let top = c.iter().copied().fold(0.0, f64::max);
    if top <= 0.0 {
        return None;
    }
    let width = TAU / n as f64;
    let mut peaks: Vec<(f64, f64)> = (0..n)
        .filter(|&k| {
            let (l, r) = (c[(k + n - 1) % n], c[(k + 1) % n]);
            c[k] >= p.peak_share * top && c[k] > l && c[k] >= r
        })
        .map(|k| {
            let (l, m, r) = (c[(k + n - 1) % n], c[k], c[(k + 1) % n]);
            let curvature = l - 2.0 * m + r;
            let offset = if curvature < 0.0 {
                (0.5 * (l - r) / curvature).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            (m, crate::model::wrap_angle((k as f64 + offset) * width))
        })
        .collect();
    peaks.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.total_cmp(&y.1)));
    peaks.truncate(p.max_rotations);
    Some(peaks.into_iter().map(|(_, t)| t).collect())
}

/// The translations to search for a scan against `reference` (its points, in its frame):
/// their bounding box grown by the margin, as (lower, upper) corners; `None` for no points.
pub fn extent_window(
    reference: &[Point2<f64>],
    p: &SearchParams,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let mut finite = reference
        .iter()
        .filter(|q| q.x.is_finite() && q.y.is_finite());
    let first = finite.next()?.coords;
    let (lo, hi) = finite.fold((first, first), |(lo, hi), q| {
        (lo.inf(&q.coords), hi.sup(&q.coords))
    });
    let m = Vector2::repeat(p.window_margin_m);
    Some((lo - m, hi + m))
}

/// Bins of the widths' histogram, on a log scale from `WIDTH_MIN` to `WIDTH_MAX`.
const WIDTH_BINS: usize = 48;
const WIDTH_MIN: f64 = 0.3;
const WIDTH_MAX: f64 = 60.0;

/// A station's widths between parallel walls: rotation- and position-invariant within a
/// room. Two halves: opposite faces (r₁ + r₂) and faces on one side (|r₁ − r₂|).
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    bins: Vec<f64>,
}

impl Descriptor {
    pub fn new(lines: &[LineSegment], p: &SearchParams) -> Self {
        let long: Vec<&LineSegment> = lines
            .iter()
            .filter(|l| l.length() >= p.min_length)
            .collect();
        let mut bins = vec![0.0; 2 * WIDTH_BINS];
        let scale = WIDTH_BINS as f64 / (WIDTH_MAX / WIDTH_MIN).ln();
        let tolerance = 3f64.to_radians();
        let mut add = |half: usize, width: f64, weight: f64| {
            if !(WIDTH_MIN..WIDTH_MAX).contains(&width) {
                return;
            }
            // Split between the two nearest bins, so a width near a bin edge is not lost.
            let x = (width / WIDTH_MIN).ln() * scale - 0.5;
            let k = x.floor();
            let f = x - k;
            for (bin, w) in [(k, 1.0 - f), (k + 1.0, f)] {
                if (0.0..WIDTH_BINS as f64).contains(&bin) {
                    bins[half * WIDTH_BINS + bin as usize] += weight * w;
                }
            }
        };
        for (i, a) in long.iter().enumerate() {
            for b in &long[i + 1..] {
                let d = crate::model::wrap_angle(a.alpha - b.alpha).abs();
                let weight = a.length().min(b.length());
                if (d - PI).abs() < tolerance {
                    add(0, a.r + b.r, weight);
                } else if d < tolerance {
                    add(1, (a.r - b.r).abs(), weight);
                }
            }
        }
        // Square roots: the Hellinger form, so one long corridor does not outweigh the rest.
        let norm = bins.iter().sum::<f64>();
        if norm > 0.0 {
            bins.iter_mut().for_each(|v| *v = (*v / norm).sqrt());
        }
        Descriptor { bins }
    }

    /// Similarity in [0, 1]: the Bhattacharyya coefficient of the two histograms (0 when
    /// either is empty).
    pub fn similarity(&self, other: &Descriptor) -> f64 {
        self.bins.iter().zip(&other.bins).map(|(a, b)| a * b).sum()
    }
}

/// The bearing of (x, y) in [0, 2π), to within 2·10⁻⁵ rad (a bin is 9·10⁻³): a polynomial
/// for atan on the first octant, the others by symmetry. The free-space tests look up
/// millions of points, and `atan2` was most of their time.
fn bearing(x: f64, y: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax >= ay { (ay, ax) } else { (ax, ay) };
    if hi == 0.0 {
        return 0.0;
    }
    let z = lo / hi;
    let z2 = z * z;
    let mut a = z
        * (0.999_866
            + z2 * (-0.330_299_5 + z2 * (0.180_141 + z2 * (-0.085_133 + z2 * 0.020_835_1))));
    if ay > ax {
        a = std::f64::consts::FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        a = TAU - a;
    }
    if a >= TAU { 0.0 } else { a }
}

/// Bins of the polar table over the full turn.
pub const POLAR_BINS: usize = 720;

/// What a station measured, bearing by bearing: the shortest and longest range of its
/// points in each half-degree of bearing, and how far its beams there saw free space.
#[derive(Debug, Clone, PartialEq)]
pub struct Polar {
    ranges: Vec<(f32, f32)>,
    /// The shortest distance up to which every beam of the bin saw free space: a return's
    /// range, or for a beam without a return the reach it is trusted to (nothing that
    /// returns lies nearer); infinite where no beam looked.
    clear: Vec<f32>,
}

impl Polar {
    /// From a scan's points in its sensor frame, and the bearings (rad, the same frame) of
    /// its beams that returned nothing, each taken as free space up to `no_return_reach`
    /// m (0: such beams say nothing).
    pub fn new(points: &[Point2<f64>], no_returns: &[f64], no_return_reach: f64) -> Self {
        let mut ranges = vec![(f32::INFINITY, f32::NEG_INFINITY); POLAR_BINS];
        let mut clear = vec![f32::INFINITY; POLAR_BINS];
        for q in points.iter().filter(|q| q.x.is_finite() && q.y.is_finite()) {
            let k = Self::bin(q);
            let (lo, hi) = &mut ranges[k];
            let r = q.coords.norm() as f32;
            *lo = lo.min(r);
            *hi = hi.max(r);
            clear[k] = clear[k].min(r);
        }
        if no_return_reach > 0.0 {
            for &b in no_returns.iter().filter(|b| b.is_finite()) {
                let k = Self::bin(&Point2::new(b.cos(), b.sin()));
                clear[k] = clear[k].min(no_return_reach as f32);
            }
        }
        Polar { ranges, clear }
    }

    fn bin(q: &Point2<f64>) -> usize {
        let a = bearing(q.x, q.y);
        ((a / TAU * POLAR_BINS as f64) as usize).min(POLAR_BINS - 1)
    }

    /// Whether every beam of the station in `q`'s bearing and the bearings beside it (its
    /// frame) passed beyond `q` by more than 5 cm and 1 % of |q|: `q` lies in space the
    /// station saw free, not at the edge of something a beam just missed.
    pub fn free(&self, q: &Point2<f64>) -> bool {
        self.look(q).1
    }

    /// The bearing bin of `q` and whether it lies in free space ([`Polar::free`]).
    pub fn look(&self, q: &Point2<f64>) -> (usize, bool) {
        let d = q.coords.norm() as f32;
        let k = Self::bin(q);
        let free = [POLAR_BINS - 1, 0, 1].iter().all(|&o| {
            let clear = self.clear[(k + o) % POLAR_BINS];
            clear.is_finite() && clear > d + 0.05 + 0.01 * d
        });
        (k, free)
    }

    /// The share of `points` (another station's, in its frame) that this station measured
    /// too, with that station at `pose` in this one's frame: about 64 of them, evenly spaced
    /// in scan order, each looked up in its bearing ([`Polar::measured`]).
    pub fn share_measured(&self, points: &[Point2<f64>], pose: &Pose2) -> f64 {
        let step = (points.len() / 64).max(1);
        let (mut seen, mut total) = (0usize, 0usize);
        for q in points.iter().step_by(step) {
            total += 1;
            if self.measured(&(pose * q)) {
                seen += 1;
            }
        }
        if total == 0 {
            0.0
        } else {
            seen as f64 / total as f64
        }
    }

    /// Whether the station measured a surface at `q` (its frame): a range within 5 cm and
    /// 1 % of |q| in its bearing or the next ones.
    pub fn measured(&self, q: &Point2<f64>) -> bool {
        let d = q.coords.norm() as f32;
        let tol = 0.05 + 0.01 * d;
        let k = Self::bin(q);
        [POLAR_BINS - 1, 0, 1].iter().any(|&o| {
            let (lo, hi) = self.ranges[(k + o) % POLAR_BINS];
            d >= lo - tol && d <= hi + tol
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Xy;

    /// A segment of a wall at normal `alpha` and distance `r`, `len` long.
    fn seg(alpha: f64, r: f64, len: f64) -> LineSegment {
        let (s, c) = alpha.sin_cos();
        let foot = Vector2::new(c, s) * r;
        let t = Vector2::new(-s, c) * (len / 2.0);
        LineSegment {
            alpha,
            r,
            covariance: [0.0; 4],
            misfit: None,
            start: Xy {
                x: foot.x - t.x,
                y: foot.y - t.y,
            },
            end: Xy {
                x: foot.x + t.x,
                y: foot.y + t.y,
            },
            points: 100,
            first_beam: 0,
            last_beam: 99,
        }
    }

    /// The walls of an axis-aligned room [0, w] × [0, h] seen from (x, y) turned by θ.
    fn room(w: f64, h: f64, x: f64, y: f64, theta: f64) -> Vec<LineSegment> {
        [
            (0.0, w - x, h),
            (PI / 2.0, h - y, w),
            (PI, x, h),
            (-PI / 2.0, y, w),
        ]
        .iter()
        .map(|&(a, r, len)| seg(crate::model::wrap_angle(a - theta), r, len))
        .collect()
    }

    #[test]
    fn the_true_rotation_is_among_the_candidates_of_a_rectangular_room() {
        let p = SearchParams::default();
        for &(ta, tb) in &[(0.3, 1.9), (-2.0, 2.5), (0.0, 0.0), (1.0, -1.234)] {
            let a = NormalHistogram::new(&room(8.0, 5.0, 2.0, 1.5, ta), &p);
            let b = NormalHistogram::new(&room(8.0, 5.0, 6.0, 3.5, tb), &p);
            let found = rotation_candidates(&a, &b, &p).unwrap();
            let truth = crate::model::wrap_angle(tb - ta);
            let best = found
                .iter()
                .map(|t| crate::model::wrap_angle(t - truth).abs())
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 0.2f64.to_radians(),
                "{ta} {tb}: {found:?} vs {truth}"
            );
            // A rectangle: four candidates, a quarter turn apart.
            assert_eq!(found.len(), 4, "{found:?}");
        }
    }

    #[test]
    fn too_few_walls_search_the_full_turn() {
        let p = SearchParams::default();
        let a = NormalHistogram::new(&[seg(0.0, 2.0, 1.0)], &p);
        assert!(rotation_candidates(&a, &a, &p).is_none());
    }

    #[test]
    fn the_descriptor_does_not_change_with_position_and_heading_in_a_room_and_tells_rooms_apart() {
        let p = SearchParams::default();
        let a = Descriptor::new(&room(8.0, 5.0, 2.0, 1.5, 0.4), &p);
        let b = Descriptor::new(&room(8.0, 5.0, 6.5, 3.0, -2.2), &p);
        let other = Descriptor::new(&room(4.0, 3.0, 1.0, 1.0, 0.0), &p);
        assert!(a.similarity(&b) > 0.99, "{}", a.similarity(&b));
        assert!(a.similarity(&other) < 0.1, "{}", a.similarity(&other));
    }

    #[test]
    fn the_window_is_the_extent_grown_by_the_margin() {
        let p = SearchParams::default();
        let pts = [
            Point2::new(1.0, -2.0),
            Point2::new(-3.0, 4.0),
            Point2::new(f64::NAN, 0.0),
        ];
        let (lo, hi) = extent_window(&pts, &p).unwrap();
        assert_eq!(lo, Vector2::new(-5.0, -4.0));
        assert_eq!(hi, Vector2::new(3.0, 6.0));
        assert!(extent_window(&[], &p).is_none());
    }

    #[test]
    fn the_fast_bearing_matches_atan2() {
        for k in 0..10_000 {
            let a = k as f64 * 0.000_7 - 0.3;
            for r in [1e-3, 1.0, 40.0] {
                let (x, y) = (r * a.cos(), r * a.sin());
                let exact = y.atan2(x).rem_euclid(TAU);
                let d = (bearing(x, y) - exact).abs();
                assert!(d.min(TAU - d) < 2e-5, "{a}: {} vs {exact}", bearing(x, y));
            }
        }
        assert_eq!(bearing(0.0, 0.0), 0.0);
    }

    #[test]
    fn a_point_is_measured_where_the_station_saw_a_surface_not_in_front_or_behind_it() {
        // 1 cm apart: a return in every 0.5° bearing bin, as a 0.25° scanner gives.
        let wall: Vec<Point2<f64>> = (0..400)
            .map(|k| Point2::new(3.0, -2.0 + 0.01 * k as f64))
            .collect();
        let polar = Polar::new(&wall, &[], 0.0);
        assert!(polar.measured(&Point2::new(3.01, 0.5)));
        assert!(
            !polar.measured(&Point2::new(2.0, 0.5)),
            "in front: seen through"
        );
        assert!(!polar.measured(&Point2::new(4.0, 0.5)), "behind: hidden");
        assert!(
            !polar.measured(&Point2::new(-3.0, 0.5)),
            "never looked there"
        );
        assert!(polar.free(&Point2::new(2.0, 0.5)));
        assert!(!polar.free(&Point2::new(3.02, 0.5)));
        assert!(!polar.free(&Point2::new(4.0, 0.5)));
        assert!(!polar.free(&Point2::new(-3.0, 0.5)));
    }

    #[test]
    fn a_beam_without_a_return_saw_free_space_up_to_its_reach_only() {
        // Beams every 0.25° from −30° to 30° returned nothing; the rest of the turn has none.
        let none: Vec<f64> = (-120..=120)
            .map(|k| f64::from(k) * 0.25_f64.to_radians())
            .collect();
        let polar = Polar::new(&[], &none, 5.0);
        assert!(polar.free(&Point2::new(3.0, 0.5)));
        assert!(!polar.free(&Point2::new(5.5, 0.0)), "beyond the reach");
        assert!(!polar.free(&Point2::new(0.0, 3.0)), "no beam looked there");
        assert!(
            !polar.measured(&Point2::new(3.0, 0.5)),
            "free is not measured"
        );
        let silent = Polar::new(&[], &none, 0.0);
        assert!(
            !silent.free(&Point2::new(3.0, 0.5)),
            "no-returns say nothing"
        );
        // A return nearer than the reach bounds its bearing's free space.
        let wall = [Point2::new(2.0, 0.0)];
        let both = Polar::new(&wall, &none, 5.0);
        assert!(!both.free(&Point2::new(3.0, 0.0)));
        assert!(both.free(&Point2::new(1.5, 0.0)));
    }
}
