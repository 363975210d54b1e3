//! The floor plan's walls, and a thinned point cloud of the whole survey, in its final
//! frame: what `export` draws.
//!
//! A wall *face* is one line `x cos α + y sin α = r`, fused from the line segments of every
//! station that saw it. Each segment is carried into the final frame with its (α, r)
//! covariance propagated from its own and its station's pose covariance. A segment joins the
//! face whose fused line it fits best by a χ² test (against the fused line, so faces do not
//! chain) when it overlaps the face or leaves a gap no wider than the widest opening; faces
//! whose fused lines pass the same test are then joined, since the greedy order can split
//! one face. The fused line is the information-weighted mean of its members' lines.
//!
//! Where a face is solid is not the union of its segments' extents: a segment at grazing
//! incidence runs straight across a doorway whose few beams it could not split on. It is
//! read from the scans themselves. A beam whose return lies on the face's line is a *hit*;
//! two neighbouring beams of one scan that both hit it make the stretch between them solid;
//! a beam whose return lies well beyond the line *saw through* it there, and no stretch
//! containing such a crossing is solid. The solid stretches, joined across gaps no wider
//! than `max_gap` that nothing saw through, are the face's pieces; a gap between two pieces
//! is an *opening* when beams crossed it and *unobserved* when none did. A station without a
//! scan contributes its segments' extents as solid.

use crate::model::pose::wrap_angle;
use crate::model::{Features, PoseRecord, Scan};
use nalgebra::{Matrix2, Matrix2x3, Point2, Vector2};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// How segments are grouped into faces and faces cut into pieces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// χ² bound (2 degrees of freedom) on the (α, r) difference of two segments of one
    /// face; 9.21 is the 99 % quantile.
    pub chi2: f64,
    /// Widest gap along a face that nothing saw through and that is drawn closed, m.
    pub max_gap: f64,
    /// Widest gap between two pieces of one face, m: an opening or an unobserved stretch
    /// up to this width belongs to the face; pieces further apart are faces of their own.
    /// 3 m holds a double door or a garage door.
    pub max_bridge: f64,
    /// A return within this distance of a face's line (normal to it) is a hit on it, m; at
    /// least three times the points' scatter about their segments is used.
    pub on_wall: f64,
    /// A return this far beyond a face's line (normal to it) saw through it, m: more than
    /// a scanner's range noise, less than any door reveal.
    pub see_through: f64,
    /// Two faces whose lines stay this close over the shorter one's extent are one, m,
    /// whatever their χ²: the scans cannot tell them apart (the two sides of a thin
    /// partition and a skirting board are further apart).
    pub coincident: f64,
    /// Pieces shorter than this are clutter (radiator columns, furniture legs, door
    /// leaves seen edge-on), m.
    pub min_length: f64,
    /// Pieces whose position normal to the face is known worse than this are clutter, m.
    pub max_sigma: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            chi2: 9.21,
            max_gap: 0.10,
            max_bridge: 3.0,
            on_wall: ON_WALL,
            see_through: 0.05,
            coincident: 0.005,
            min_length: 0.25,
            max_sigma: 0.01,
        }
    }
}

/// A return this close to a face's line is on it (the default of `Params::on_wall`), m.
pub const ON_WALL: f64 = 0.01;

/// A segment of one station in the final frame, with its line's covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub station: u32,
    /// Index of the segment among its station's lines.
    pub line: usize,
    pub start: Point2<f64>,
    pub end: Point2<f64>,
    pub points: u32,
    /// Normal direction of the line, rad.
    pub alpha: f64,
    /// Distance of the line from `Outcome::origin`, m (may be negative).
    pub r: f64,
    /// Covariance of (α, r): rad², rad·m, m².
    pub covariance: Matrix2<f64>,
    /// Scatter of the segment's points about its line, m, from its own σ of r and its
    /// point count.
    pub point_sigma: f64,
}

/// A solid piece of a wall face.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Wall {
    /// The face it lies on (index among the outcome's faces); the pieces of one face share
    /// its line.
    pub face: usize,
    pub start: [f64; 2],
    pub end: [f64; 2],
    /// Normal direction, rad, (-π, π].
    pub alpha: f64,
    /// Distance of the line from the frame's origin, m.
    pub r: f64,
    /// σ of the direction, rad.
    pub sigma_alpha: f64,
    /// σ of the piece's position normal to it, at its midpoint, m.
    pub sigma_offset: f64,
    /// Stations whose scans hit the piece, ascending.
    pub stations: Vec<u32>,
    /// Segments of the face that overlap the piece.
    pub segments: usize,
    /// Scan points on the piece.
    pub points: u32,
    /// Shorter than `Params::min_length` or known worse than `Params::max_sigma`.
    pub clutter: bool,
}

impl Wall {
    pub fn length(&self) -> f64 {
        (self.end[0] - self.start[0]).hypot(self.end[1] - self.start[1])
    }
}

/// What lies between two pieces of one face.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GapKind {
    /// Beams went through: a doorway, a window, a passage.
    Opening,
    /// No beam reached it: hidden behind something, or never in view.
    Unobserved,
}

/// A gap between two pieces of one face.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Gap {
    pub face: usize,
    pub kind: GapKind,
    pub start: [f64; 2],
    pub end: [f64; 2],
    /// Beams that crossed the face's line in the gap.
    pub crossings: u32,
    /// Stations whose beams crossed it, ascending.
    pub stations: Vec<u32>,
}

impl Gap {
    pub fn width(&self) -> f64 {
        (self.end[0] - self.start[0]).hypot(self.end[1] - self.start[1])
    }
}

/// The walls of a survey.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub walls: Vec<Wall>,
    pub gaps: Vec<Gap>,
    /// Faces the pieces lie on.
    pub faces: usize,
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
fn point_sigma(covariance: &[f64; 4], points: u32) -> f64 {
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

fn along(alpha: f64, p: &Point2<f64>) -> f64 {
    let (s, c) = alpha.sin_cos();
    -p.x * s + p.y * c
}

/// A wall being built: its members and their information-weighted line so far, in the
/// alignment of its first member.
struct Group {
    members: Vec<usize>,
    /// Each member's extent along the first member's direction.
    spans: Vec<(f64, f64)>,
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
    fn fused(
        &self,
        segments: &[Segment],
        near: (f64, f64),
        params: &Params,
    ) -> Option<(Vector2<f64>, Matrix2<f64>)> {
        let cov = self.info.try_inverse()?;
        let gap = |span: &(f64, f64)| {
            (near.0 - span.1)
                .max(span.0 - near.1)
                .max(0.0)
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
    fn chi2(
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
    fn gap(&self, (from, to): (f64, f64)) -> f64 {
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
    fn joins(&self, other: &Group, segments: &[Segment], params: &Params) -> bool {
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
struct Line {
    alpha: f64,
    r: f64,
    covariance: Matrix2<f64>,
}

impl Line {
    /// The members' fused line, as a [`Group`] of them in this order fuses it.
    fn of(segments: &[Segment], members: &[usize]) -> Option<Line> {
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

    fn normal(&self) -> Vector2<f64> {
        let (s, c) = self.alpha.sin_cos();
        Vector2::new(c, s)
    }

    /// The point of the line at `u` along it.
    fn at(&self, u: f64) -> Vector2<f64> {
        let n = self.normal();
        n * self.r + Vector2::new(-n.y, n.x) * u
    }

    /// σ normal to the line at `u` along it.
    fn sigma_at(&self, u: f64) -> f64 {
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

/// What the scans say of a face: stretches between neighbouring beams that both hit its
/// line, and where beams went through it.
#[derive(Default)]
struct Evidence {
    /// (from, to along the line, station, hits).
    solid: Vec<(f64, f64, u32, u32)>,
    /// Where beams crossed the line, and how well: (along the line, σ along it, station).
    crossings: Vec<(f64, f64, u32)>,
}

/// A placed station's scan, which says where its faces are solid and where open.
pub struct Sight<'a> {
    pub station: u32,
    pub pose: &'a PoseRecord,
    pub scan: &'a Scan,
}

/// A face being read from the scans.
struct Face {
    line: Line,
    /// The members' extent along the line, widened by `max_gap`: where hits count.
    extent: (f64, f64),
    /// The extent widened by `max_bridge`: where crossings count, so that a corner can
    /// be closed only across a stretch no beam went through.
    reach: (f64, f64),
    /// A return within this of the line is a hit, m.
    band: f64,
    /// A return this far beyond the line saw through it, m.
    beyond: f64,
    evidence: Evidence,
    /// The last beam of the current scan that hit the face, and where.
    last_hit: Option<(usize, f64)>,
}

impl Face {
    fn of(segments: &[Segment], members: &[usize], params: &Params) -> Option<Face> {
        let line = Line::of(segments, members)?;
        let mut extent = (f64::INFINITY, f64::NEG_INFINITY);
        let mut scatter: Vec<f64> = Vec::new();
        for &m in members {
            let s = &segments[m];
            for p in [&s.start, &s.end] {
                let u = along(line.alpha, p);
                extent = (extent.0.min(u), extent.1.max(u));
            }
            scatter.push(s.point_sigma);
        }
        scatter.sort_by(f64::total_cmp);
        let band = params.on_wall.max(3.0 * scatter[scatter.len() / 2]);
        Some(Face {
            line,
            extent: (extent.0 - params.max_gap, extent.1 + params.max_gap),
            reach: (extent.0 - params.max_bridge, extent.1 + params.max_bridge),
            band,
            beyond: params.see_through.max(2.0 * band),
            evidence: Evidence::default(),
            last_hit: None,
        })
    }

    fn along(&self, p: &Vector2<f64>) -> f64 {
        along(self.line.alpha, &Point2::from(*p))
    }

    fn within(&self, u: f64) -> bool {
        u >= self.extent.0 && u <= self.extent.1
    }
}

/// Reads one scan into the faces' evidence. A return is a hit on the one face whose line
/// it lies closest to (within that face's band): a return belongs to one surface, so a
/// spurious line leaning across a wall does not borrow the wall's hits.
fn read_sight(faces: &mut [Face], sight: &Sight<'_>, origin: &Point2<f64>) {
    let t = sight.pose.pose();
    let from = Vector2::new(sight.pose.x - origin.x, sight.pose.y - origin.y);
    // Which side of each line the scanner stands on; a scanner on the line sees nothing
    // of it.
    let sides: Vec<Option<f64>> = faces
        .iter_mut()
        .map(|f| {
            f.last_hit = None;
            let side = f.line.normal().dot(&from) - f.line.r;
            (side.abs() >= f.band).then_some(side)
        })
        .collect();
    for i in 0..sight.scan.ranges.len() {
        if !sight.scan.is_valid(i) {
            continue;
        }
        let (s, c) = sight.scan.bearing(i).sin_cos();
        let range = f64::from(sight.scan.ranges[i]);
        let hit = (t * Point2::new(range * c, range * s)).coords - origin.coords;
        let mut best: Option<(usize, f64, f64)> = None;
        for (k, (face, side)) in faces.iter_mut().zip(&sides).enumerate() {
            let Some(side) = *side else { continue };
            let n = face.line.normal();
            let depth = n.dot(&hit) - face.line.r;
            if depth.abs() <= face.band {
                let u = face.along(&hit);
                if face.within(u) && best.is_none_or(|b| depth.abs() < b.1) {
                    best = Some((k, depth.abs(), u));
                }
            } else if depth * side < 0.0 && depth.abs() > face.beyond {
                let crossing = from + (hit - from) * (side / (side - depth));
                let u = face.along(&crossing);
                if u >= face.reach.0 && u <= face.reach.1 {
                    // The band's uncertainty normal to the line, along it at this
                    // incidence: a grazing beam says little about where it crossed.
                    let sin = n.dot(&(hit - from).normalize()).abs();
                    let sigma = face.band * (1.0 - sin * sin).sqrt() / sin.max(1e-6);
                    face.evidence
                        .crossings
                        .push((u, sigma.max(0.5 * face.band), sight.station));
                }
            }
        }
        if let Some((k, _, u)) = best {
            let face = &mut faces[k];
            let from = match face.last_hit {
                Some((j, p)) if j + 1 == i => p,
                _ => u,
            };
            face.evidence
                .solid
                .push((from.min(u), from.max(u), sight.station, 1));
            face.last_hit = Some((i, u));
        }
    }
}

/// A solid stretch of a face, along its line.
struct Piece {
    from: f64,
    to: f64,
    /// Stations whose hits make it, ascending.
    stations: Vec<u32>,
    hits: u32,
}

/// The solid pieces of one face along its line, from its evidence, and its crossings
/// sorted; stations without a scan (`scanned` false) contribute their segments' extents.
fn pieces(
    face: Face,
    segments: &[Segment],
    members: &[usize],
    scanned: &dyn Fn(u32) -> bool,
    params: &Params,
) -> (Vec<Piece>, Vec<(f64, f64, u32)>) {
    let mut evidence = face.evidence;
    for &m in members {
        let s = &segments[m];
        if !scanned(s.station) {
            let (u, v) = (
                along(face.line.alpha, &s.start),
                along(face.line.alpha, &s.end),
            );
            evidence
                .solid
                .push((u.min(v), u.max(v), s.station, s.points));
        }
    }
    let mut crossings = evidence.crossings;
    crossings.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    // Whether a beam certainly crossed between a and b: inside by more than its σ.
    let crossed = |a: f64, b: f64| {
        let k = crossings.partition_point(|&(u, _, _)| u <= a);
        crossings[k..]
            .iter()
            .take_while(|&&(u, _, _)| u < b)
            .any(|&(u, sigma, _)| u - sigma > a && u + sigma < b)
    };
    let mut solid: Vec<(f64, f64, u32, u32)> = evidence
        .solid
        .into_iter()
        .filter(|&(a, b, _, _)| !crossed(a, b))
        .collect();
    solid.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.cmp(&b.2))
    });
    let mut out: Vec<Piece> = Vec::new();
    for (a, b, station, hits) in solid {
        match out.last_mut() {
            Some(last) if a - last.to <= params.max_gap && !crossed(last.to, a) => {
                last.to = last.to.max(b);
                if !last.stations.contains(&station) {
                    last.stations.push(station);
                }
                last.hits += hits;
            }
            _ => out.push(Piece {
                from: a,
                to: b,
                stations: vec![station],
                hits,
            }),
        }
    }
    // A lone hit is no stretch.
    out.retain(|p| p.to > p.from);
    for p in &mut out {
        p.stations.sort_unstable();
    }
    (out, crossings)
}

/// One face cut into its walls.
struct Cut {
    walls: Vec<Wall>,
    gaps: Vec<Gap>,
    line: Line,
    /// Where beams crossed its line, sorted: (along it, σ along it, station).
    crossings: Vec<(f64, f64, u32)>,
    /// Its hit band, m.
    band: f64,
}

/// The walls of one face: its pieces, and the openings and unobserved stretches between
/// neighbouring pieces that are not clutter.
fn face_walls(
    face: Face,
    segments: &[Segment],
    members: &[usize],
    index: usize,
    scanned: &dyn Fn(u32) -> bool,
    origin: &Point2<f64>,
    params: &Params,
) -> Cut {
    let (line, band) = (face.line.clone(), face.band);
    let (found, crossings) = pieces(face, segments, members, scanned, params);
    let point = |u: f64| {
        let p = origin.coords + line.at(u);
        [p.x, p.y]
    };
    let (alpha, r) = {
        let (s, c) = line.alpha.sin_cos();
        let r0 = line.r + origin.x * c + origin.y * s;
        if r0 < 0.0 {
            (wrap_angle(line.alpha + std::f64::consts::PI), -r0)
        } else {
            (wrap_angle(line.alpha), r0)
        }
    };
    // A piece that no segment of the face overlaps is left out: the line is known only
    // where its segments are, and beyond them it borrows the hits of whatever surface it
    // leans across.
    let placed: Vec<((f64, f64), Wall)> = found
        .iter()
        .filter_map(|p| {
            let sigma_offset = line.sigma_at(0.5 * (p.from + p.to));
            let overlapping = members
                .iter()
                .filter(|&&m| {
                    let s = &segments[m];
                    let (u, v) = (along(line.alpha, &s.start), along(line.alpha, &s.end));
                    u.max(v) >= p.from && u.min(v) <= p.to
                })
                .count();
            let wall = Wall {
                face: index,
                start: point(p.from),
                end: point(p.to),
                alpha,
                r,
                sigma_alpha: line.covariance[(0, 0)].max(0.0).sqrt(),
                sigma_offset,
                stations: p.stations.clone(),
                segments: overlapping,
                points: p.hits,
                clutter: p.to - p.from < params.min_length || sigma_offset > params.max_sigma,
            };
            (overlapping > 0).then_some(((p.from, p.to), wall))
        })
        .collect();
    // Between walls only: the gaps between fragments of clutter are nobody's doorways.
    let solid: Vec<(f64, f64)> = placed
        .iter()
        .filter(|(_, w)| !w.clutter)
        .map(|(span, _)| *span)
        .collect();
    let gaps = gaps_between(&solid, &crossings, params.max_bridge)
        .into_iter()
        .map(|(a, b, crossed, stations)| Gap {
            face: index,
            kind: if crossed > 0 {
                GapKind::Opening
            } else {
                GapKind::Unobserved
            },
            start: point(a),
            end: point(b),
            crossings: crossed,
            stations,
        })
        .collect();
    Cut {
        walls: placed.into_iter().map(|(_, w)| w).collect(),
        gaps,
        line,
        crossings,
        band,
    }
}

/// The gaps of at most `max_bridge` between neighbouring stretches along a line, each
/// with the number of crossings in it and the stations whose beams crossed.
fn gaps_between(
    solid: &[(f64, f64)],
    crossings: &[(f64, f64, u32)],
    max_bridge: f64,
) -> Vec<(f64, f64, u32, Vec<u32>)> {
    solid
        .windows(2)
        .filter(|w| w[1].0 - w[0].1 <= max_bridge)
        .map(|w| {
            let (a, b) = (w[0].1, w[1].0);
            let k = crossings.partition_point(|&(u, _, _)| u <= a);
            let inside = &crossings[k..][..crossings[k..].partition_point(|&(u, _, _)| u < b)];
            let mut stations: Vec<u32> = inside.iter().map(|c| c.2).collect();
            stations.sort_unstable();
            stations.dedup();
            (a, b, inside.len() as u32, stations)
        })
        .collect()
}

/// Whether no beam certainly crossed face `f`'s line between the points `p` and `q` (on
/// it).
fn unseen(
    faces: &[FaceLine],
    origin: &Point2<f64>,
    f: usize,
    p: &Vector2<f64>,
    q: &Vector2<f64>,
) -> bool {
    let (line, crossings, _) = &faces[f];
    let along = |x: &Vector2<f64>| along(line.alpha, &Point2::from(x - origin.coords));
    let (a, b) = (along(p).min(along(q)), along(p).max(along(q)));
    // Certainly inside, by more than its σ, as for a stretch of wall.
    !crossings
        .iter()
        .any(|&(u, sigma, _)| u - sigma > a && u + sigma < b)
}

/// Whether another piece of wall `w`'s face lies on the stretch from `p` to `q`.
fn beyond_own(walls: &[Wall], w: usize, p: &Vector2<f64>, q: &Vector2<f64>) -> bool {
    let (p, q) = ([p.x, p.y], [q.x, q.y]);
    walls.iter().enumerate().any(|(k, other)| {
        k != w
            && other.face == walls[w].face
            && [other.start, other.end]
                .iter()
                .any(|e| distance_to_segment(&Vector2::from(*e), &p, &q) <= MEETS)
    })
}

/// Whether a wall other than `pair` comes within `tolerance` of the stretch from `p` to
/// `q`: a stretch that runs behind another wall was hidden by it, not left unseen at a
/// corner of its own.
fn behind_another(
    walls: &[Wall],
    pair: [usize; 2],
    p: &Vector2<f64>,
    q: &Vector2<f64>,
    tolerance: f64,
) -> bool {
    let (a, b) = ([p.x, p.y], [q.x, q.y]);
    walls.iter().enumerate().any(|(k, w)| {
        !pair.contains(&k)
            && !w.clutter
            && (segment_distance(&a, &b, &w.start, &w.end) <= tolerance)
    })
}

/// The distance between two segments (0 where they cross).
fn segment_distance(a: &[f64; 2], b: &[f64; 2], c: &[f64; 2], d: &[f64; 2]) -> f64 {
    let (pa, pb, pc, pd) = (
        Vector2::from(*a),
        Vector2::from(*b),
        Vector2::from(*c),
        Vector2::from(*d),
    );
    let cross = |o: Vector2<f64>, u: Vector2<f64>, v: Vector2<f64>| {
        (u - o).x * (v - o).y - (u - o).y * (v - o).x
    };
    let crosses =
        cross(pa, pb, pc) * cross(pa, pb, pd) < 0.0 && cross(pc, pd, pa) * cross(pc, pd, pb) < 0.0;
    if crosses {
        return 0.0;
    }
    [
        distance_to_segment(&pa, c, d),
        distance_to_segment(&pb, c, d),
        distance_to_segment(&pc, a, b),
        distance_to_segment(&pd, a, b),
    ]
    .into_iter()
    .fold(f64::INFINITY, f64::min)
}

/// A face's line, its crossings (along it, σ, station) and its hit band, m.
type FaceLine = (Line, Vec<(f64, f64, u32)>, f64);

/// The smallest angle between two faces that meet at a corner; flatter meetings are left
/// alone, where a few millimetres across would move the corner by decimetres along.
const CORNER_ANGLE: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// Meets the walls at their corners: where the lines of two walls of different faces
/// cross within `max_gap` of an end of each, both ends move to the crossing (an L); where
/// it is that near an end of one and inside the other, that end moves onto the other (a
/// T). The last hits of two faces stop short of their corner by the band and the beams'
/// spacing there; as along a wall, a stretch a beam went through is not closed. Each end
/// moves once, to its nearest crossing.
fn snap_corners(walls: &mut [Wall], faces: &[FaceLine], origin: &Point2<f64>, params: &Params) {
    let tolerance = params.max_gap;
    // (distance moved, wall, end, the crossing)
    let mut moves: Vec<(f64, usize, usize, [f64; 2])> = Vec::new();
    let ends = |w: &Wall| [Vector2::from(w.start), Vector2::from(w.end)];
    for i in 0..walls.len() {
        for j in 0..walls.len() {
            let (a, b) = (&walls[i], &walls[j]);
            if i == j || a.face == b.face || a.clutter || b.clutter {
                continue;
            }
            let (da, db) = (
                (Vector2::from(a.end) - Vector2::from(a.start)).normalize(),
                (Vector2::from(b.end) - Vector2::from(b.start)).normalize(),
            );
            let sin = da.x * db.y - da.y * db.x;
            if sin.abs() < CORNER_ANGLE.sin() {
                continue;
            }
            // a.start + s·da = b.start + t·db
            let w = Vector2::from(b.start) - Vector2::from(a.start);
            let s = (w.x * db.y - w.y * db.x) / sin;
            let crossing = Vector2::from(a.start) + da * s;
            let length = a.length();
            let near_end = |e: &Vector2<f64>| (crossing - e).norm();
            let [a0, a1] = ends(a);
            let a_end = [near_end(&a0), near_end(&a1)];
            let inside_a = s > tolerance && s < length - tolerance;
            // Wall j's ends that the crossing is near, when wall i either ends there too
            // or runs through it.
            for (k, e) in ends(b).iter().enumerate() {
                let d = near_end(e);
                if d > tolerance || !unseen(faces, origin, b.face, e, &crossing) {
                    continue;
                }
                let a_near = a_end.iter().any(|&x| x <= tolerance);
                if a_near || inside_a {
                    moves.push((d, j, k, [crossing.x, crossing.y]));
                }
            }
        }
    }
    moves.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut moved = std::collections::HashSet::new();
    for (_, w, end, to) in moves {
        if moved.insert((w, end)) {
            if end == 0 {
                walls[w].start = to;
            } else {
                walls[w].end = to;
            }
        }
    }
}

/// How near two points are to be one: a wall's end on another wall, a vertex of the
/// plan's graph, m.
const MEETS: f64 = 1e-3;

/// Whether a wall's end meets another wall: another's end, or a point on another, within
/// [`MEETS`].
fn is_met(walls: &[Wall], own: usize, end: [f64; 2]) -> bool {
    let e = Vector2::from(end);
    walls
        .iter()
        .enumerate()
        .any(|(k, w)| k != own && !w.clutter && distance_to_segment(&e, &w.start, &w.end) <= MEETS)
}

fn distance_to_segment(p: &Vector2<f64>, a: &[f64; 2], b: &[f64; 2]) -> f64 {
    let (a, b) = (Vector2::from(*a), Vector2::from(*b));
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (a + d * t - p).norm()
}

/// The corners no scan saw: two walls of different faces whose free ends stop short of the
/// crossing of their lines, by more than `max_gap` (else they were snapped) and at most
/// `max_bridge`, with no beam through either stretch, no other piece of their faces on
/// it and no other wall within `max_gap` of it, are drawn to it as unobserved stretches.
/// A wall end beside a doorway is not extended: the doorway's beams cross it.
fn unseen_corners(
    walls: &[Wall],
    lines: &[FaceLine],
    origin: &Point2<f64>,
    params: &Params,
) -> Vec<Gap> {
    let free: Vec<[bool; 2]> = walls
        .iter()
        .enumerate()
        .map(|(k, w)| [!is_met(walls, k, w.start), !is_met(walls, k, w.end)])
        .collect();
    // (the two stretches' length, wall, end, wall, end, the corner)
    let mut corners: Vec<(f64, usize, usize, usize, usize, Vector2<f64>)> = Vec::new();
    for i in 0..walls.len() {
        for j in i + 1..walls.len() {
            let (a, b) = (&walls[i], &walls[j]);
            if a.face == b.face || a.clutter || b.clutter {
                continue;
            }
            let (pa, pb) = (Vector2::from(a.start), Vector2::from(b.start));
            let (da, db) = (Vector2::from(a.end) - pa, Vector2::from(b.end) - pb);
            let sin = (da.x * db.y - da.y * db.x) / (da.norm() * db.norm());
            if sin.abs() < CORNER_ANGLE.sin() {
                continue;
            }
            let w = pb - pa;
            let s = (w.x * db.y - w.y * db.x) / (da.x * db.y - da.y * db.x);
            let t = (w.x * da.y - w.y * da.x) / (da.x * db.y - da.y * db.x);
            // Beyond an end of each, not inside either.
            if (0.0..=1.0).contains(&s) || (0.0..=1.0).contains(&t) {
                continue;
            }
            let corner = pa + da * s;
            let (ea, eb) = (usize::from(s > 1.0), usize::from(t > 1.0));
            if !free[i][ea] || !free[j][eb] {
                continue;
            }
            let end_a = if ea == 0 { pa } else { pa + da };
            let end_b = if eb == 0 { pb } else { pb + db };
            let (la, lb) = ((corner - end_a).norm(), (corner - end_b).norm());
            if la.max(lb) > params.max_bridge
                || !unseen(lines, origin, a.face, &end_a, &corner)
                || !unseen(lines, origin, b.face, &end_b, &corner)
                || beyond_own(walls, i, &end_a, &corner)
                || beyond_own(walls, j, &end_b, &corner)
                || behind_another(walls, [i, j], &end_a, &corner, params.max_gap)
                || behind_another(walls, [i, j], &end_b, &corner, params.max_gap)
            {
                continue;
            }
            corners.push((la + lb, i, ea, j, eb, corner));
        }
    }
    corners.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.3.cmp(&y.3)));
    let mut used = std::collections::HashSet::new();
    let mut out = Vec::new();
    for (_, i, ea, j, eb, corner) in corners {
        if used.contains(&(i, ea)) || used.contains(&(j, eb)) {
            continue;
        }
        used.insert((i, ea));
        used.insert((j, eb));
        for (w, e) in [(i, ea), (j, eb)] {
            let end = if e == 0 { walls[w].start } else { walls[w].end };
            if (Vector2::from(end) - corner).norm() > 1e-9 {
                out.push(Gap {
                    face: walls[w].face,
                    kind: GapKind::Unobserved,
                    start: end,
                    end: [corner.x, corner.y],
                    crossings: 0,
                    stations: Vec::new(),
                });
            }
        }
    }
    out
}

/// Whether another face's wall ends on an unseen gap (within 1 mm, the corners met): the
/// gap is where a wall runs into this one (a T-junction of thick walls), solid, not a
/// stretch nobody saw. Furniture standing off a wall, whose end the snap left apart
/// because beams went between, leaves the wall behind it unobserved.
fn is_junction(gap: &Gap, walls: &[Wall]) -> bool {
    walls.iter().any(|w| {
        w.face != gap.face
            && !w.clutter
            && [w.start, w.end]
                .iter()
                .any(|&e| distance_to_segment(&Vector2::from(e), &gap.start, &gap.end) <= MEETS)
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

/// Groups the segments of every station with a pose into faces ([`group`]) and cuts each
/// into its pieces by what `sights` (the stations' scans) saw.
pub fn walls(
    poses: &[PoseRecord],
    features: &[Features],
    sights: &[Sight<'_>],
    params: &Params,
) -> Outcome {
    let Grouped {
        origin,
        segments: segs,
        faces: groups,
    } = group(poses, features, params);
    let (mut faces, members): (Vec<Face>, Vec<&Vec<usize>>) = groups
        .iter()
        .filter_map(|g| Face::of(&segs, g, params).map(|f| (f, g)))
        .unzip();
    for sight in sights {
        read_sight(&mut faces, sight, &origin);
    }
    let scanned = |station: u32| sights.iter().any(|s| s.station == station);
    let (mut walls, mut gaps, mut lines) = (Vec::new(), Vec::new(), Vec::new());
    let count = faces.len();
    for (index, (face, members)) in faces.into_iter().zip(members).enumerate() {
        let cut = face_walls(face, &segs, members, index, &scanned, &origin, params);
        walls.extend(cut.walls);
        gaps.extend(cut.gaps);
        lines.push((cut.line, cut.crossings, cut.band));
    }
    snap_corners(&mut walls, &lines, &origin, params);
    gaps.retain(|g| g.kind == GapKind::Opening || !is_junction(g, &walls));
    gaps.extend(unseen_corners(&walls, &lines, &origin, params));
    Outcome {
        walls,
        gaps,
        faces: count,
        segments: segs.len(),
        origin,
    }
}

/// A room: a closed ring of walls, openings and unobserved stretches around stations.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Room {
    /// The ring, counter-clockwise, its first point repeated last.
    pub ring: Vec<[f64; 2]>,
    /// m².
    pub area: f64,
    /// m.
    pub perimeter: f64,
    /// Openings on its boundary.
    pub openings: usize,
    /// Length of its boundary that no scan saw, m.
    pub unobserved: f64,
}

/// What an edge of the plan's graph is.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Edge {
    Wall,
    Opening,
    Unobserved,
}

/// The plan's graph: its vertices (ends within 1 mm are one) and its edges, split where a
/// vertex lies on one.
struct Graph {
    vertices: Vec<Vector2<f64>>,
    /// Neighbours of each vertex: (vertex, what the edge is), by angle counter-clockwise.
    around: Vec<Vec<(usize, Edge)>>,
}

impl Graph {
    fn of(o: &Outcome) -> Graph {
        let mut lines: Vec<(Vector2<f64>, Vector2<f64>, Edge)> = o
            .walls
            .iter()
            .filter(|w| !w.clutter)
            .map(|w| (Vector2::from(w.start), Vector2::from(w.end), Edge::Wall))
            .collect();
        lines.extend(o.gaps.iter().map(|g| {
            let kind = match g.kind {
                GapKind::Opening => Edge::Opening,
                GapKind::Unobserved => Edge::Unobserved,
            };
            (Vector2::from(g.start), Vector2::from(g.end), kind)
        }));
        let mut vertices: Vec<Vector2<f64>> = Vec::new();
        let index = |p: Vector2<f64>, vertices: &mut Vec<Vector2<f64>>| match vertices
            .iter()
            .position(|v| (v - p).norm() <= MEETS)
        {
            Some(k) => k,
            None => {
                vertices.push(p);
                vertices.len() - 1
            }
        };
        let ends: Vec<(usize, usize, Edge)> = lines
            .iter()
            .map(|&(a, b, kind)| (index(a, &mut vertices), index(b, &mut vertices), kind))
            .collect();
        let mut around: Vec<Vec<(usize, Edge)>> = vec![Vec::new(); vertices.len()];
        for (a, b, kind) in ends {
            let (pa, pb) = (vertices[a], vertices[b]);
            // The vertices on the edge, in order along it: T-junctions split it.
            let mut on: Vec<(f64, usize)> = vertices
                .iter()
                .enumerate()
                .filter_map(|(k, v)| {
                    let d = pb - pa;
                    let t = (v - pa).dot(&d) / d.norm_squared().max(1e-12);
                    let off = (pa + d * t - v).norm();
                    (off <= MEETS && t > 0.0 && t < 1.0 && k != a && k != b).then_some((t, k))
                })
                .collect();
            on.sort_by(|x, y| x.0.total_cmp(&y.0));
            let chain: Vec<usize> = std::iter::once(a)
                .chain(on.into_iter().map(|(_, k)| k))
                .chain(std::iter::once(b))
                .collect();
            for w in chain.windows(2) {
                if w[0] != w[1] && !around[w[0]].iter().any(|&(n, _)| n == w[1]) {
                    around[w[0]].push((w[1], kind));
                    around[w[1]].push((w[0], kind));
                }
            }
        }
        for (k, list) in around.iter_mut().enumerate() {
            let at = vertices[k];
            list.sort_by(|x, y| {
                let (dx, dy) = (vertices[x.0] - at, vertices[y.0] - at);
                dx.y.atan2(dx.x)
                    .total_cmp(&dy.y.atan2(dy.x))
                    .then(x.0.cmp(&y.0))
            });
        }
        Graph { vertices, around }
    }

    /// The bounded faces of the graph, each as its vertices and edges in counter-clockwise
    /// order: walking an edge, the next one turns as far right as the vertex allows.
    fn faces(&self) -> Vec<Vec<(usize, Edge)>> {
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        for u in 0..self.vertices.len() {
            for &(v, _) in &self.around[u] {
                if seen.contains(&(u, v)) {
                    continue;
                }
                let mut face = Vec::new();
                let (mut a, mut b) = (u, v);
                while seen.insert((a, b)) {
                    let list = &self.around[b];
                    let back = list.iter().position(|&(n, _)| n == a).unwrap_or(0);
                    // The neighbour just clockwise of the way back keeps the face on
                    // the left.
                    let (next, _) = list[(back + list.len() - 1) % list.len()];
                    let edge = self.around[a]
                        .iter()
                        .find(|&&(n, _)| n == b)
                        .map_or(Edge::Wall, |&(_, k)| k);
                    face.push((a, edge));
                    (a, b) = (b, next);
                }
                out.push(face);
            }
        }
        out
    }
}

/// Twice the signed area of a ring (counter-clockwise positive).
fn shoelace(ring: &[Vector2<f64>]) -> f64 {
    ring.iter()
        .zip(ring.iter().cycle().skip(1))
        .map(|(p, q)| p.x * q.y - q.x * p.y)
        .sum()
}

fn contains(ring: &[Vector2<f64>], p: &Vector2<f64>) -> bool {
    let mut inside = false;
    for (a, b) in ring.iter().zip(ring.iter().cycle().skip(1)) {
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y) {
            inside = !inside;
        }
    }
    inside
}

/// The rooms of a plan: the bounded faces of the graph of its walls, openings and
/// unobserved stretches that hold at least one of `stations` and no other such face (the
/// building's outline holds every room; a box of furniture, seen from outside, holds no
/// station), and that are at least `min_width` wide (twice the area over the perimeter:
/// the band between a thick wall's two faces is not a room).
pub fn rooms(o: &Outcome, stations: &[Point2<f64>], min_width: f64) -> Vec<Room> {
    let graph = Graph::of(o);
    let candidates: Vec<(Vec<usize>, Vec<Edge>, f64)> = graph
        .faces()
        .into_iter()
        .filter_map(|face| {
            let ring: Vec<Vector2<f64>> = face.iter().map(|&(k, _)| graph.vertices[k]).collect();
            let area = 0.5 * shoelace(&ring);
            let held = stations.iter().any(|s| contains(&ring, &s.coords));
            (area > 0.0 && held).then(|| {
                (
                    face.iter().map(|&(k, _)| k).collect(),
                    face.iter().map(|&(_, e)| e).collect(),
                    area,
                )
            })
        })
        .collect();
    let ring_of =
        |ids: &[usize]| -> Vec<Vector2<f64>> { ids.iter().map(|&k| graph.vertices[k]).collect() };
    candidates
        .iter()
        .enumerate()
        .filter(|(i, (ids, _, _))| {
            let ring = ring_of(ids);
            !candidates.iter().enumerate().any(|(j, (other, _, _))| {
                j != *i
                    && other
                        .iter()
                        .any(|k| !ids.contains(k) && contains(&ring, &graph.vertices[*k]))
            })
        })
        .filter_map(|(_, (ids, edges, area))| {
            let ring = ring_of(ids);
            let lengths: Vec<f64> = ring
                .iter()
                .zip(ring.iter().cycle().skip(1))
                .map(|(p, q)| (q - p).norm())
                .collect();
            let perimeter: f64 = lengths.iter().sum();
            (2.0 * area / perimeter >= min_width).then(|| {
                let mut closed: Vec<[f64; 2]> = ring.iter().map(|p| [p.x, p.y]).collect();
                closed.push(closed[0]);
                Room {
                    ring: closed,
                    area: *area,
                    perimeter,
                    openings: edges.iter().filter(|&&e| e == Edge::Opening).count(),
                    unobserved: edges
                        .iter()
                        .zip(&lengths)
                        .filter(|(e, _)| **e == Edge::Unobserved)
                        .fold(0.0, |sum, (_, l)| sum + l),
                }
            })
        })
        .collect()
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

    fn wall(face: usize, a: [f64; 2], b: [f64; 2]) -> Wall {
        Wall {
            face,
            start: a,
            end: b,
            alpha: 0.0,
            r: 0.0,
            sigma_alpha: 0.0,
            sigma_offset: 0.0,
            stations: vec![0],
            segments: 1,
            points: 10,
            clutter: false,
        }
    }

    #[test]
    fn rooms_close_through_doors_and_split_at_a_t_and_a_box_of_furniture_is_none() {
        // A 6 × 3 m plan split by the wall x = 4, which meets the outer walls in two Ts
        // and has a 0.9 m door; the west room's south wall has a 1 m door; a 1 × 0.5 m box
        // stands in the west room.
        let mut walls = vec![
            wall(0, [0.0, 0.0], [1.0, 0.0]),
            wall(0, [2.0, 0.0], [6.0, 0.0]),
            wall(1, [6.0, 0.0], [6.0, 3.0]),
            wall(2, [6.0, 3.0], [0.0, 3.0]),
            wall(3, [0.0, 3.0], [0.0, 0.0]),
            wall(4, [4.0, 0.0], [4.0, 1.0]),
            wall(4, [4.0, 1.9], [4.0, 3.0]),
        ];
        for (k, (a, b)) in [
            ([1.0, 1.0], [2.0, 1.0]),
            ([2.0, 1.0], [2.0, 1.5]),
            ([2.0, 1.5], [1.0, 1.5]),
            ([1.0, 1.5], [1.0, 1.0]),
        ]
        .into_iter()
        .enumerate()
        {
            walls.push(wall(5 + k, a, b));
        }
        let gap = |face, a, b| Gap {
            face,
            kind: GapKind::Opening,
            start: a,
            end: b,
            crossings: 10,
            stations: vec![0],
        };
        let o = Outcome {
            walls,
            gaps: vec![
                gap(0, [1.0, 0.0], [2.0, 0.0]),
                gap(4, [4.0, 1.0], [4.0, 1.9]),
            ],
            faces: 9,
            segments: 11,
            origin: Point2::origin(),
        };
        let stations = [Point2::new(0.5, 2.0), Point2::new(5.0, 1.0)];
        let mut found = rooms(&o, &stations, 0.5);
        found.sort_by(|a, b| a.area.total_cmp(&b.area));
        assert_eq!(found.len(), 2, "{found:?}");
        // East 2 × 3 m, west 4 × 3 m (the box inside is not cut out: it is furniture).
        assert!((found[0].area - 6.0).abs() < 1e-9, "{found:?}");
        assert!((found[0].perimeter - 10.0).abs() < 1e-9, "{found:?}");
        assert_eq!(found[0].openings, 1);
        assert!((found[1].area - 12.0).abs() < 1e-9, "{found:?}");
        assert_eq!(found[1].openings, 2);
        assert_eq!(found[1].ring.first(), found[1].ring.last());
        // Without the door's edge the wall x = 4 leaves a gap the graph does not close:
        // the two rooms are one of 18 m².
        let mut shut = o.clone();
        shut.gaps.pop();
        let open: Vec<Room> = rooms(&shut, &stations, 0.5);
        assert_eq!(open.len(), 1, "{open:?}");
        assert!((open[0].area - 18.0).abs() < 1e-9, "{open:?}");
    }

    #[test]
    fn aligned_flips_an_opposite_normal() {
        let (a, r) = aligned(0.1, 0.1 + std::f64::consts::PI, 2.0);
        assert!((a - 0.1).abs() < 1e-12 && (r + 2.0).abs() < 1e-12);
    }
}

#[cfg(test)]
mod grouping {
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
}
