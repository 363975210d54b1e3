//! Segments carried into the final frame and grouped into wall faces: each joins the face
//! whose fused line it fits best by a χ² test, tested against the face's best member near
//! it; faces whose fused lines agree are then joined.

use super::*;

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
        line: k,
        start: t * Point2::new(l.start.x, l.start.y) - origin.coords,
        end: t * Point2::new(l.end.x, l.end.y) - origin.coords,
        points: l.points,
        alpha,
        r,
        covariance,
        point_sigma: point_sigma(&l.covariance, l.points),
    })
}

/// The points' scatter about their line from the line's (α, r) covariance: the σ normal to
/// the line at its best-determined point (where r and α decorrelate) is σ/√n there.
pub(super) fn point_sigma(covariance: &[f64; 4], points: u32) -> f64 {
    let (var_alpha, cov, var_r) = (covariance[0], covariance[1], covariance[3]);
    let normal = if var_alpha > 0.0 {
        var_r - cov * cov / var_alpha
    } else {
        var_r
    };
    (normal.max(0.0) * f64::from(points.max(1))).sqrt()
}

/// `(α, r)` of `b` expressed like `a`'s: the same line with the normal flipped when the two
/// normals point apart.
fn aligned(a: f64, alpha: f64, r: f64) -> (f64, f64) {
    let (alpha, r, _) = aligned_line(a, alpha, r, &Matrix2::zeros());
    (alpha, r)
}

/// [`aligned`] with the line's (α, r) covariance: flipping the normal negates r, and with
/// it the covariance of α and r. Far from the origin that covariance is most of r's
/// variance, and left unflipped it made a wall seen from its far side agree with a line
/// 4 m off.
fn aligned_line(a: f64, alpha: f64, r: f64, covariance: &Matrix2<f64>) -> (f64, f64, Matrix2<f64>) {
    let d = wrap_angle(alpha - a);
    if d.abs() > std::f64::consts::FRAC_PI_2 {
        let mut flipped = *covariance;
        flipped[(0, 1)] = -flipped[(0, 1)];
        flipped[(1, 0)] = -flipped[(1, 0)];
        (a + wrap_angle(d - std::f64::consts::PI), -r, flipped)
    } else {
        (a + d, r, *covariance)
    }
}

pub(super) fn along(alpha: f64, p: &Point2<f64>) -> f64 {
    let (s, c) = alpha.sin_cos();
    -p.x * s + p.y * c
}

/// A wall being built: its members and their information-weighted line so far, in the
/// alignment of its first member.
struct Group {
    pub(super) members: Vec<usize>,
    /// Each member's extent along the first member's direction.
    spans: Vec<(f64, f64)>,
    info: Matrix2<f64>,
    rhs: Vector2<f64>,
    /// Extent along the first member's direction.
    pub(super) span: (f64, f64),
}

impl Group {
    pub(super) fn new(segments: &[Segment], i: usize) -> Option<Self> {
        let s = &segments[i];
        let info = s.covariance.try_inverse()?;
        let (u, v) = (along(s.alpha, &s.start), along(s.alpha, &s.end));
        Some(Group {
            members: vec![i],
            spans: vec![(u.min(v), u.max(v))],
            rhs: info * Vector2::new(s.alpha, s.r),
            info,
            span: (u.min(v), u.max(v)),
        })
    }

    /// The fused line so far, and the covariance it is tested with where `near` (an
    /// extent along the group's direction) lies. The stations' poses are correlated (one
    /// adjustment), so the fused line is no better known than its best member there: the
    /// one with most points among the members within `max_bridge` of `near` (the reach of
    /// a join), else the nearest. A segment's line says little of where its wall lies a
    /// kilometre along it, so the best member anywhere is no measure of the face elsewhere.
    pub(super) fn fused(
        &self,
        segments: &[Segment],
        near: (f64, f64),
        params: &Params,
    ) -> Option<(Vector2<f64>, Matrix2<f64>)> {
        let cov = self.info.try_inverse()?;
        let gap = |span: &(f64, f64)| {
            (near.0 - span.1)
                .max(span.0 - near.1)
                .max(params.max_bridge)
        };
        let (&best, _) = self
            .members
            .iter()
            .zip(&self.spans)
            .min_by(|(a, sa), (b, sb)| {
                gap(sa)
                    .total_cmp(&gap(sb))
                    .then(segments[**b].points.cmp(&segments[**a].points))
            })?;
        let (base, s) = (segments[self.members[0]].alpha, &segments[best]);
        let (_, _, local) = aligned_line(base, s.alpha, s.r, &s.covariance);
        let reference = if local.determinant() > cov.determinant() {
            local
        } else {
            cov
        };
        Some((cov * self.rhs, reference))
    }

    /// χ² of the line `(α, r)` with covariance `covariance`, seen over `near`, against the
    /// fused line.
    pub(super) fn chi2(
        &self,
        segments: &[Segment],
        (alpha, r, covariance): (f64, f64, &Matrix2<f64>),
        near: (f64, f64),
        params: &Params,
    ) -> Option<f64> {
        let (x, reference) = self.fused(segments, near, params)?;
        let (alpha, r, covariance) =
            aligned_line(segments[self.members[0]].alpha, alpha, r, covariance);
        let d = Vector2::new(alpha - x[0], r - x[1]);
        Some((d.transpose() * (reference + covariance).try_inverse()? * d)[0])
    }

    /// The gap between the group and `from`…`to` along its direction (negative where they
    /// overlap).
    pub(super) fn gap(&self, (from, to): (f64, f64)) -> f64 {
        (from - self.span.1).max(self.span.0 - to)
    }

    /// χ² of one segment against the fused line, if it passes and the segment overlaps the
    /// group or leaves a gap of at most `max_bridge`.
    fn test_segment(&self, segments: &[Segment], s: &Segment, params: &Params) -> Option<f64> {
        let base = segments[self.members[0]].alpha;
        let (u, v) = (along(base, &s.start), along(base, &s.end));
        let span = (u.min(v), u.max(v));
        if self.gap(span) > params.max_bridge {
            return None;
        }
        let chi2 = self.chi2(segments, (s.alpha, s.r, &s.covariance), span, params)?;
        (chi2 <= params.chi2).then_some(chi2)
    }

    /// Whether `other` is the same face: within `max_bridge` of this one along it, and its
    /// fused line passes the test against this one's or stays within `coincident` of it
    /// over the shorter one's extent.
    pub(super) fn joins(&self, other: &Group, segments: &[Segment], params: &Params) -> bool {
        let base = segments[self.members[0]].alpha;
        let span = other.span_along(segments, base);
        if self.gap(span) > params.max_bridge {
            return false;
        }
        let own_span = self.span_along(segments, segments[other.members[0]].alpha);
        let (Some((x, reference)), Some((own, _))) = (
            other.fused(segments, own_span, params),
            self.fused(segments, span, params),
        ) else {
            return false;
        };
        if self
            .chi2(segments, (x[0], x[1], &reference), span, params)
            .is_some_and(|c| c <= params.chi2)
        {
            return true;
        }
        let (alpha, r) = aligned(base, x[0], x[1]);
        let (own, theirs) = (
            Line {
                alpha: own[0],
                r: own[1],
                covariance: Matrix2::zeros(),
            },
            Line {
                alpha,
                r,
                covariance: Matrix2::zeros(),
            },
        );
        // Over the shorter one's extent (a short line leaning across a long wall is that
        // wall where it lies on it), and at least `min_length` of it, so that a scrap at
        // any angle is not "on" a wall.
        let shorter = if span.1 - span.0 < self.span.1 - self.span.0 {
            span
        } else {
            self.span
        };
        let (mid, half) = (
            0.5 * (shorter.0 + shorter.1),
            (0.5 * (shorter.1 - shorter.0)).max(0.5 * params.min_length),
        );
        [mid - half, mid + half]
            .iter()
            .all(|&u| (theirs.normal().dot(&own.at(u)) - theirs.r).abs() <= params.coincident)
    }

    /// The group's extent along the direction `base`.
    fn span_along(&self, segments: &[Segment], base: f64) -> (f64, f64) {
        self.members
            .iter()
            .flat_map(|&m| [&segments[m].start, &segments[m].end])
            .map(|p| along(base, p))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), u| {
                (lo.min(u), hi.max(u))
            })
    }

    fn add(&mut self, segments: &[Segment], i: usize) -> Option<()> {
        let s = &segments[i];
        let base = segments[self.members[0]].alpha;
        let (alpha, r, covariance) = aligned_line(base, s.alpha, s.r, &s.covariance);
        let w = covariance.try_inverse()?;
        self.info += w;
        self.rhs += w * Vector2::new(alpha, r);
        let (u, v) = (along(base, &s.start), along(base, &s.end));
        self.span = (self.span.0.min(u.min(v)), self.span.1.max(u.max(v)));
        self.members.push(i);
        self.spans.push((u.min(v), u.max(v)));
        Some(())
    }
}

/// A face's fused line, relative to the origin, in the alignment of its first member.
#[derive(Clone)]
pub(super) struct Line {
    pub(super) alpha: f64,
    pub(super) r: f64,
    pub(super) covariance: Matrix2<f64>,
}

impl Line {
    /// The members' fused line, as a [`Group`] of them in this order fuses it.
    pub(super) fn of(segments: &[Segment], members: &[usize]) -> Option<Line> {
        let mut group = Group::new(segments, members[0])?;
        for &m in &members[1..] {
            group.add(segments, m)?;
        }
        let covariance = group.info.try_inverse()?;
        let x = covariance * group.rhs;
        Some(Line {
            alpha: x[0],
            r: x[1],
            covariance,
        })
    }

    pub(super) fn normal(&self) -> Vector2<f64> {
        let (s, c) = self.alpha.sin_cos();
        Vector2::new(c, s)
    }

    /// The point of the line at `u` along it.
    pub(super) fn at(&self, u: f64) -> Vector2<f64> {
        let n = self.normal();
        n * self.r + Vector2::new(-n.y, n.x) * u
    }

    /// σ normal to the line at `u` along it.
    pub(super) fn sigma_at(&self, u: f64) -> f64 {
        let j = Vector2::new(-u, 1.0);
        (j.transpose() * self.covariance * j)[0].max(0.0).sqrt()
    }
}

/// Joins groups that [`Group::joins`] calls one face (their fused lines pass the χ² test,
/// each no better known than its best member, or lie within `coincident`, and their
/// extents are within `max_bridge`), until none do. The greedy pass can split one face when its first members
/// happen to lean apart.
fn join_groups(segments: &[Segment], groups: &mut Vec<Group>, params: &Params) {
    let mut joined = true;
    while joined {
        joined = false;
        let mut a = 0;
        while a < groups.len() {
            let mut b = a + 1;
            while b < groups.len() {
                if groups[a].joins(&groups[b], segments, params) {
                    // The better-determined group leads: its first member is the
                    // reference every later test is made against.
                    if segments[groups[b].members[0]].points > segments[groups[a].members[0]].points
                    {
                        groups.swap(a, b);
                    }
                    let absorbed = groups.remove(b);
                    for i in absorbed.members {
                        // A member's covariance inverted when it joined its first group.
                        let _ = groups[a].add(segments, i);
                    }
                    joined = true;
                } else {
                    b += 1;
                }
            }
            a += 1;
        }
    }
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

/// The segments of every placed station grouped into faces: their frame's origin, the
/// segments, and each face's members (ascending), in the order of each face's first
/// segment (poses' order, then line order).
pub struct Grouped {
    pub origin: Point2<f64>,
    pub segments: Vec<Segment>,
    pub faces: Vec<Vec<usize>>,
}

/// Groups the segments of every station with a pose into faces ([`Grouped`]).
pub fn group(poses: &[PoseRecord], features: &[Features], params: &Params) -> Grouped {
    let n = poses.len().max(1) as f64;
    let origin = Point2::new(
        poses.iter().map(|p| p.x).sum::<f64>() / n,
        poses.iter().map(|p| p.y).sum::<f64>() / n,
    );
    let segs = segments(poses, features, &origin);
    // Each segment joins the face whose fused line it fits best, or starts one: tested
    // against the fused line, not pairwise, so faces cannot chain through neighbours
    // that each agree with the next. The best-determined segments go first.
    let mut order: Vec<usize> = (0..segs.len()).collect();
    order.sort_by(|&a, &b| segs[b].points.cmp(&segs[a].points).then(a.cmp(&b)));
    let mut building: Vec<Group> = Vec::new();
    for i in order {
        let best = building
            .iter()
            .enumerate()
            .filter_map(|(g, group)| group.test_segment(&segs, &segs[i], params).map(|c| (g, c)))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let joined = best.is_some_and(|(g, _)| building[g].add(&segs, i).is_some());
        if !joined {
            building.extend(Group::new(&segs, i));
        }
    }
    join_groups(&segs, &mut building, params);
    let mut faces: Vec<Vec<usize>> = building
        .into_iter()
        .map(|mut g| {
            g.members.sort_unstable();
            g.members
        })
        .collect();
    faces.sort_by_key(|g| g[0]);
    Grouped {
        origin,
        segments: segs,
        faces,
    }
}

/// The fused line (α, r) of `members`, in the alignment of the first, relative to the
/// segments' origin.
pub fn fused_line(segments: &[Segment], members: &[usize]) -> Option<(f64, f64)> {
    Line::of(segments, members).map(|l| (l.alpha, l.r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::adjust::synthetic::row_of_rooms;

    /// The largest distance of a face's members' ends from its fused line, m.
    fn spread(segments: &[Segment], members: &[usize]) -> f64 {
        let (alpha, r) = fused_line(segments, members).unwrap();
        let (s, c) = alpha.sin_cos();
        members
            .iter()
            .flat_map(|&m| [segments[m].start, segments[m].end])
            .map(|p| (p.x * c + p.y * s - r).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn parallel_walls_stay_apart_far_from_the_mean_station() {
        // 2.5 km of rooms in a row: the two long walls, 4 m apart, are tested 1.25 km
        // from the mean station at the row's ends, where one segment's (α, r) about that
        // origin says little of where its wall lies.
        let (poses, features, _) = row_of_rooms(500, 1);
        let grouped = group(&poses, &features, &Params::default());
        let worst = grouped
            .faces
            .iter()
            .map(|f| spread(&grouped.segments, f))
            .fold(0.0, f64::max);
        assert!(worst < 0.05, "a face spans {worst:.2} m across its line");
        // The long walls are one face each, not cut up along the row.
        let long = grouped.faces.iter().filter(|f| f.len() >= 100).count();
        assert_eq!(long, 2, "faces of at least 100 segments");
    }

    #[test]
    fn aligned_flips_an_opposite_normal() {
        let (a, r) = aligned(0.1, 0.1 + std::f64::consts::PI, 2.0);
        assert!((a - 0.1).abs() < 1e-12 && (r + 2.0).abs() < 1e-12);
    }
}
