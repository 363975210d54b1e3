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

mod corners;
mod faces;
mod group;
mod rooms;

use corners::*;
pub use faces::Sight;
use faces::*;
use group::*;
pub use group::{Grouped, fused_line, group, segments};
pub use rooms::{Room, rooms};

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
}
