//! Walls and a thinned point cloud of the whole survey in its final frame: the line segments
//! of every station, merged where several stations saw the same wall, and the stations'
//! scan points thinned to a minimum spacing. What `export` draws.
//!
//! Each segment's line `x cos α + y sin α = r` is carried into the final frame with its
//! covariance propagated from the segment's own (α, r) covariance and its station's pose
//! covariance. Two segments are the same wall when their (α, r) difference passes a χ² test
//! and they overlap or leave only a small gap along the line; each segment joins the wall
//! whose fused line it fits best (tested against the fused line, so walls do not chain). A group is fused by the information-weighted mean of its members' (α, r), and
//! its extent is the union of the members' end points projected onto the fused line.

use crate::model::pose::wrap_angle;
use crate::model::{Features, PoseRecord};
use nalgebra::{Matrix2, Matrix2x3, Point2, Vector2};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// How segments are grouped into walls.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// χ² bound (2 degrees of freedom) on the (α, r) difference of two segments of one
    /// wall; 9.21 is the 99 % quantile.
    pub chi2: f64,
    /// Largest gap along the line between two segments of one wall, m.
    pub max_gap: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            chi2: 9.21,
            max_gap: 0.10,
        }
    }
}

/// A segment of one station in the final frame, with its line's covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub station: u32,
    pub start: Point2<f64>,
    pub end: Point2<f64>,
    pub points: u32,
    /// Normal direction of the line, rad.
    pub alpha: f64,
    /// Distance of the line from `Outcome::origin`, m (may be negative).
    pub r: f64,
    /// Covariance of (α, r): rad², rad·m, m².
    pub covariance: Matrix2<f64>,
}

/// A wall: one segment, or several fused.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Wall {
    pub start: [f64; 2],
    pub end: [f64; 2],
    /// Normal direction, rad, (-π, π].
    pub alpha: f64,
    /// Distance of the line from the frame's origin, m.
    pub r: f64,
    /// σ of the direction, rad.
    pub sigma_alpha: f64,
    /// σ of the wall's position normal to it, at its midpoint, m.
    pub sigma_offset: f64,
    /// Stations whose segments were fused, ascending.
    pub stations: Vec<u32>,
    pub segments: usize,
    /// Scan points behind the member segments.
    pub points: u32,
}

impl Wall {
    pub fn length(&self) -> f64 {
        (self.end[0] - self.start[0]).hypot(self.end[1] - self.start[1])
    }
}

/// The walls of a survey.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub walls: Vec<Wall>,
    /// Segments that went in.
    pub segments: usize,
    /// The point lines are taken about internally (mean station position), so that their
    /// r stays small in a projected CRS.
    pub origin: Point2<f64>,
}

/// The line of `f`'s segment `k` in the final frame, relative to `origin`.
fn place_segment(
    pose: &PoseRecord,
    f: &Features,
    k: usize,
    origin: &Point2<f64>,
) -> Option<Segment> {
    let l = f.lines.get(k)?;
    let t = pose.pose();
    let (x, y) = (pose.x - origin.x, pose.y - origin.y);
    let alpha = l.alpha + pose.theta;
    let (s, c) = alpha.sin_cos();
    let r = l.r + x * c + y * s;
    let dr_dangle = -x * s + y * c;
    // ∂(α', r') / ∂(α, r) and ∂(α', r') / ∂(x, y, θ).
    let j_line = Matrix2::new(1.0, 0.0, dr_dangle, 1.0);
    let j_pose = Matrix2x3::new(0.0, 0.0, 1.0, c, s, dr_dangle);
    let covariance = j_line * Matrix2::from_row_slice(&l.covariance) * j_line.transpose()
        + j_pose * pose.cov() * j_pose.transpose();
    Some(Segment {
        station: f.station,
        start: t * Point2::new(l.start.x, l.start.y) - origin.coords,
        end: t * Point2::new(l.end.x, l.end.y) - origin.coords,
        points: l.points,
        alpha,
        r,
        covariance,
    })
}

/// `(α, r)` of `b` expressed like `a`'s: the same line with the normal flipped when the two
/// normals point apart.
fn aligned(a: f64, alpha: f64, r: f64) -> (f64, f64) {
    let d = wrap_angle(alpha - a);
    if d.abs() > std::f64::consts::FRAC_PI_2 {
        (a + wrap_angle(d - std::f64::consts::PI), -r)
    } else {
        (a + d, r)
    }
}

fn along(alpha: f64, p: &Point2<f64>) -> f64 {
    let (s, c) = alpha.sin_cos();
    -p.x * s + p.y * c
}

/// A wall being built: its members and their information-weighted line so far, in the
/// alignment of its first member.
struct Group {
    members: Vec<usize>,
    info: Matrix2<f64>,
    rhs: Vector2<f64>,
    /// Extent along the first member's direction.
    span: (f64, f64),
}

impl Group {
    fn new(segments: &[Segment], i: usize) -> Option<Self> {
        let s = &segments[i];
        let info = s.covariance.try_inverse()?;
        let (u, v) = (along(s.alpha, &s.start), along(s.alpha, &s.end));
        Some(Group {
            members: vec![i],
            rhs: info * Vector2::new(s.alpha, s.r),
            info,
            span: (u.min(v), u.max(v)),
        })
    }

    /// χ² of `s` against the fused line, if it also overlaps the wall or leaves a small gap.
    fn test(&self, segments: &[Segment], s: &Segment, params: &Params) -> Option<f64> {
        let cov = self.info.try_inverse()?;
        let x = cov * self.rhs;
        let base = segments[self.members[0]].alpha;
        let (alpha, r) = aligned(base, s.alpha, s.r);
        let d = Vector2::new(alpha - x[0], r - x[1]);
        // The stations' poses are correlated (one adjustment), so the fused line is no
        // better known than its best member: test against that member's covariance.
        let first = segments[self.members[0]].covariance;
        let reference = if first.determinant() > cov.determinant() {
            first
        } else {
            cov
        };
        let chi2 = (d.transpose() * (reference + s.covariance).try_inverse()? * d)[0];
        let (u, v) = (along(base, &s.start), along(base, &s.end));
        let gap = (u.min(v) - self.span.1).max(self.span.0 - u.max(v));
        (chi2 <= params.chi2 && gap <= params.max_gap).then_some(chi2)
    }

    fn add(&mut self, segments: &[Segment], i: usize) -> Option<()> {
        let s = &segments[i];
        let base = segments[self.members[0]].alpha;
        let (alpha, r) = aligned(base, s.alpha, s.r);
        let w = s.covariance.try_inverse()?;
        self.info += w;
        self.rhs += w * Vector2::new(alpha, r);
        let (u, v) = (along(base, &s.start), along(base, &s.end));
        self.span = (self.span.0.min(u.min(v)), self.span.1.max(u.max(v)));
        self.members.push(i);
        Some(())
    }
}

/// Fuses one group (indices into `segments`, ascending) into a wall.
fn fuse(segments: &[Segment], members: &[usize], origin: &Point2<f64>) -> Option<Wall> {
    let first = &segments[members[0]];
    let mut info = Matrix2::zeros();
    let mut rhs = Vector2::zeros();
    for &m in members {
        let s = &segments[m];
        let (alpha, r) = aligned(first.alpha, s.alpha, s.r);
        let w = s.covariance.try_inverse()?;
        info += w;
        rhs += w * Vector2::new(alpha, r);
    }
    let covariance = info.try_inverse()?;
    let x = covariance * rhs;
    let (alpha, r) = (x[0], x[1]);
    let (s, c) = alpha.sin_cos();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &m in members {
        for p in [&segments[m].start, &segments[m].end] {
            let u = along(alpha, p);
            lo = lo.min(u);
            hi = hi.max(u);
        }
    }
    let foot = Vector2::new(r * c, r * s);
    let dir = Vector2::new(-s, c);
    let start = origin.coords + foot + dir * lo;
    let end = origin.coords + foot + dir * hi;
    // σ normal to the wall at its midpoint: r − m·n with m the midpoint (relative to origin).
    let mid = 0.5 * (lo + hi);
    let j = Vector2::new(-mid, 1.0);
    let mut stations: Vec<u32> = members.iter().map(|&m| segments[m].station).collect();
    stations.sort_unstable();
    stations.dedup();
    let (alpha_abs, r_abs) = {
        let r0 = r + origin.x * c + origin.y * s;
        if r0 < 0.0 {
            (wrap_angle(alpha + std::f64::consts::PI), -r0)
        } else {
            (wrap_angle(alpha), r0)
        }
    };
    Some(Wall {
        start: [start.x, start.y],
        end: [end.x, end.y],
        alpha: alpha_abs,
        r: r_abs,
        sigma_alpha: covariance[(0, 0)].sqrt(),
        sigma_offset: (j.transpose() * covariance * j)[0].sqrt(),
        stations,
        segments: members.len(),
        points: members.iter().map(|&m| segments[m].points).sum(),
    })
}

/// The line segments of every placed station in the final frame, relative to `origin`.
pub fn segments(poses: &[PoseRecord], features: &[Features], origin: &Point2<f64>) -> Vec<Segment> {
    let mut out = Vec::new();
    for p in poses {
        let Some(f) = crate::model::features::of_station(features, p.station) else {
            continue;
        };
        out.extend((0..f.lines.len()).filter_map(|k| place_segment(p, f, k, origin)));
    }
    out
}

/// Groups and fuses the segments of every station with a pose into walls, in the order of
/// each wall's first segment (poses' order, then line order).
pub fn walls(poses: &[PoseRecord], features: &[Features], params: &Params) -> Outcome {
    let n = poses.len().max(1) as f64;
    let origin = Point2::new(
        poses.iter().map(|p| p.x).sum::<f64>() / n,
        poses.iter().map(|p| p.y).sum::<f64>() / n,
    );
    let segs = segments(poses, features, &origin);
    // Each segment joins the wall whose fused line it fits best, or starts one: tested
    // against the fused line, not pairwise, so walls cannot chain through neighbours
    // that each agree with the next. The best-determined segments go first.
    let mut order: Vec<usize> = (0..segs.len()).collect();
    order.sort_by(|&a, &b| segs[b].points.cmp(&segs[a].points).then(a.cmp(&b)));
    let mut building: Vec<Group> = Vec::new();
    for i in order {
        let best = building
            .iter()
            .enumerate()
            .filter_map(|(g, group)| group.test(&segs, &segs[i], params).map(|c| (g, c)))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let joined = best.is_some_and(|(g, _)| building[g].add(&segs, i).is_some());
        if !joined {
            building.extend(Group::new(&segs, i));
        }
    }
    let mut groups: Vec<Vec<usize>> = building
        .into_iter()
        .map(|mut g| {
            g.members.sort_unstable();
            g.members
        })
        .collect();
    groups.sort_by_key(|g| g[0]);
    Outcome {
        walls: groups
            .iter()
            .filter_map(|g| fuse(&segs, g, &origin))
            .collect(),
        segments: segs.len(),
        origin,
    }
}

/// A scan point kept by thinning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPoint {
    pub station: u32,
    pub position: Point2<f64>,
}

/// Thins points (in order) so that no two kept points are closer than `d_gap` (m): a point
/// is kept when no earlier kept point lies within `d_gap`. `d_gap ≤ 0` keeps every point.
pub fn thin(points: impl IntoIterator<Item = CloudPoint>, d_gap: f64) -> Vec<CloudPoint> {
    if d_gap <= 0.0 {
        return points.into_iter().collect();
    }
    let cell = |p: &Point2<f64>| ((p.x / d_gap).floor() as i64, (p.y / d_gap).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<Point2<f64>>> = HashMap::new();
    let mut kept = Vec::new();
    for q in points {
        let (cx, cy) = cell(&q.position);
        let near = (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                grid.get(&(cx + dx, cy + dy)).is_some_and(|ps| {
                    ps.iter()
                        .any(|p| (p - q.position).norm_squared() < d_gap * d_gap)
                })
            })
        });
        if !near {
            grid.entry((cx, cy)).or_default().push(q.position);
            kept.push(q);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_points_at_least_d_gap_apart_and_covers_the_rest() {
        let pts: Vec<CloudPoint> = (0..1000)
            .map(|i| CloudPoint {
                station: 0,
                position: Point2::new(i as f64 * 0.001, (i % 3) as f64 * 0.004),
            })
            .collect();
        let kept = thin(pts.clone(), 0.02);
        for (i, a) in kept.iter().enumerate() {
            for b in &kept[i + 1..] {
                assert!((a.position - b.position).norm() >= 0.02);
            }
        }
        // Every dropped point has a kept one within d_gap.
        for p in &pts {
            assert!(
                kept.iter()
                    .any(|k| (k.position - p.position).norm() < 0.02 + 1e-12)
            );
        }
        assert!(kept.len() < 60 && kept.len() > 40, "{}", kept.len());
    }

    #[test]
    fn aligned_flips_an_opposite_normal() {
        let (a, r) = aligned(0.1, 0.1 + std::f64::consts::PI, 2.0);
        assert!((a - 0.1).abs() < 1e-12 && (r + 2.0).abs() < 1e-12);
    }
}
