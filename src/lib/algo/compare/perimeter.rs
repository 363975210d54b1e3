//! The check against a GNSS perimeter (seed 000 §3.5): each vertex's distance to the plan,
//! the directed Hausdorff distance of the edges, and the areas.

use super::datum::{align_and_match, nearest_on_segments};
use super::{Datum, Difference, Histogram, Kind, Params, Plan, Target, Unmatched, histogram};
use crate::error::{Error, Result};
use crate::model::Pose2;
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// The comparison with a perimeter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerimeterOutcome {
    pub differences: Vec<Difference>,
    pub unmatched: Vec<Unmatched>,
    pub datum: Option<Datum>,
    /// Mean and max distance of a vertex to the plan, m.
    pub mean_m: f64,
    pub max_m: f64,
    /// Directed Hausdorff distance perimeter → plan: the largest distance from a point of
    /// the perimeter's edges to the plan (to within `hausdorff_step`), m.
    pub hausdorff_m: f64,
    /// Area of each closed perimeter and of the polygon of its vertices' plan points, m².
    pub area_m2: f64,
    pub plan_area_m2: f64,
    /// plan − perimeter, m².
    pub area_difference_m2: f64,
    /// Seed 000's "average positioning deviation in percent" (Fig. 17), which the seed
    /// leaves undefined; here 100 × mean vertex deviation / mean edge length.
    pub percent: f64,
    pub histogram: Histogram,
}

/// Twice the signed area (shoelace), m².
fn area(points: &[Point2<f64>]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        * 0.5
}

/// One perimeter: ordered vertices (x, y), closed or open.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    pub id: String,
    pub vertices: Vec<Point2<f64>>,
    pub closed: bool,
}

/// The largest `distance` along the edge a–b, to within `tolerance`.
///
/// A distance to a set is 1-Lipschitz along a line, so on a piece of length `l` whose ends
/// are at `d0` and `d1` it cannot exceed `(d0 + d1 + l) / 2`: pieces that cannot beat the
/// largest distance found by more than `tolerance` are not split. The work then grows with
/// the edge's length over the distance, not with the edge's length over the tolerance.
fn farthest_along(
    a: Point2<f64>,
    b: Point2<f64>,
    distance: &impl Fn(&Point2<f64>) -> f64,
    tolerance: f64,
) -> f64 {
    let at = |t: f64| distance(&(a + (b - a) * t));
    let length = (b - a).norm();
    let (d0, d1) = (at(0.0), at(1.0));
    let mut best = d0.max(d1);
    let mut pieces = vec![(0.0, d0, 1.0, d1)];
    while let Some((t0, d0, t1, d1)) = pieces.pop() {
        let l = (t1 - t0) * length;
        if (d0 + d1 + l) / 2.0 <= best + tolerance || l <= tolerance {
            continue;
        }
        let tm = 0.5 * (t0 + t1);
        let dm = at(tm);
        best = best.max(dm);
        pieces.push((t0, d0, tm, dm));
        pieces.push((tm, dm, t1, d1));
    }
    best
}

/// Every ring's vertices as targets, named `outline/k` from 1.
fn vertex_targets(outlines: &[Outline], rings: &[Vec<Point2<f64>>]) -> Vec<Target> {
    outlines
        .iter()
        .zip(rings)
        .flat_map(|(o, r)| {
            r.iter().enumerate().map(move |(k, p)| Target {
                id: format!("{}/{}", o.id, k + 1),
                kind: Kind::Vertex,
                position: *p,
                sigma: [0.0, 0.0],
            })
        })
        .collect()
}

/// Compares the plan with perimeters.
pub fn perimeter(outlines: &[Outline], plan: &Plan, params: &Params) -> Result<PerimeterOutcome> {
    // A closed ring repeats its first vertex; compare it once.
    let rings: Vec<Vec<Point2<f64>>> = outlines
        .iter()
        .map(|o| {
            let mut v = o.vertices.clone();
            if o.closed && v.len() > 1 && v.first() == v.last() {
                v.pop();
            }
            v
        })
        .collect();
    let targets = vertex_targets(outlines, &rings);
    if targets.is_empty() {
        return Err(Error::data("compare", "the perimeter has no vertices"));
    }
    if plan.segments.is_empty() {
        return Err(Error::data("compare", "the plan has no wall segments"));
    }
    let (differences, unmatched, datum) =
        align_and_match(&targets, plan, params, params.perimeter_radius)?;
    let t = datum
        .as_ref()
        .map(Datum::pose)
        .unwrap_or_else(Pose2::identity);
    let inv = t.inverse();
    let plan_distance = |p: &Point2<f64>| {
        let q = inv * p;
        nearest_on_segments(plan.segments, &q).map_or(f64::INFINITY, |(_, f)| (f - q).norm())
    };
    let mut hausdorff: f64 = 0.0;
    let (mut edge_sum, mut edges) = (0.0, 0usize);
    let (mut a_truth, mut a_plan) = (0.0, 0.0);
    for (o, ring) in outlines.iter().zip(&rings) {
        let n = ring.len();
        let m = if o.closed { n } else { n.saturating_sub(1) };
        for i in 0..m {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            let len = (b - a).norm();
            edge_sum += len;
            edges += 1;
            hausdorff = hausdorff.max(farthest_along(a, b, &plan_distance, params.hausdorff_step));
        }
        if o.closed && n > 2 {
            // The plan's polygon: each vertex replaced by its plan point (the vertex itself
            // when unmatched, so the area difference shows only what was compared).
            let moved: Vec<Point2<f64>> = (0..n)
                .map(|k| {
                    let id = format!("{}/{}", o.id, k + 1);
                    differences
                        .iter()
                        .find(|d| d.id == id)
                        .map_or(ring[k], |d| Point2::new(d.plan_x, d.plan_y))
                })
                .collect();
            a_truth += area(ring).abs();
            a_plan += area(&moved).abs();
        }
    }
    let mean = differences.iter().map(|d| d.d).sum::<f64>() / differences.len().max(1) as f64;
    let max = differences.iter().map(|d| d.d).fold(0.0, f64::max);
    let mean_edge = edge_sum / edges.max(1) as f64;
    Ok(PerimeterOutcome {
        histogram: histogram(differences.iter().map(|d| d.d), params.histogram_bin),
        differences,
        unmatched,
        datum,
        mean_m: mean,
        max_m: max,
        hausdorff_m: hausdorff,
        area_m2: a_truth,
        plan_area_m2: a_plan,
        area_difference_m2: a_plan - a_truth,
        percent: if mean_edge > 0.0 {
            100.0 * mean / mean_edge
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::super::Align;
    use super::super::fixtures::room;
    use super::*;
    use crate::model::Pose2;

    /// The 6 × 4 m room's outline, `grown` outwards on every side.
    fn outline(grown: f64) -> Outline {
        let (lo, hi) = (-grown, grown);
        Outline {
            id: "P".into(),
            vertices: [
                (lo, lo),
                (6.0 + hi, lo),
                (6.0 + hi, 4.0 + hi),
                (lo, 4.0 + hi),
                (lo, lo),
            ]
            .map(|(x, y)| Point2::new(x, y))
            .to_vec(),
            closed: true,
        }
    }

    /// The outlines against the room, in one frame.
    fn against_the_room(outlines: &[Outline], radius: f64) -> Result<PerimeterOutcome> {
        let (s, c) = room(&Pose2::identity());
        let plan = Plan {
            segments: &s,
            corners: &c,
            stations: &[],
            local: false,
        };
        let params = Params {
            align: Align::None,
            perimeter_radius: radius,
            ..Params::default()
        };
        perimeter(outlines, &plan, &params)
    }

    #[test]
    fn an_outline_grown_by_two_centimetres_is_measured_exactly() {
        let e = 0.02;
        let o = against_the_room(&[outline(e)], 1.0).unwrap();
        // Each vertex is e√2 from its corner; an edge is e from its wall.
        assert_eq!(
            o.differences.len(),
            4,
            "the closing vertex is compared once"
        );
        assert!((o.mean_m - e * 2f64.sqrt()).abs() < 1e-12, "{}", o.mean_m);
        assert!((o.max_m - e * 2f64.sqrt()).abs() < 1e-12);
        assert!((o.hausdorff_m - e * 2f64.sqrt()).abs() < 1e-12);
        assert!((o.area_m2 - 6.04 * 4.04).abs() < 1e-9);
        assert!((o.plan_area_m2 - 24.0).abs() < 1e-9);
        assert!((o.area_difference_m2 + 0.4016).abs() < 1e-9);
        // 100 × mean deviation / mean edge length (5.04 m).
        assert!((o.percent - 100.0 * e * 2f64.sqrt() / 5.04).abs() < 1e-9);
    }

    #[test]
    fn vertices_beyond_the_radius_are_unmatched_and_an_empty_outline_is_refused() {
        let o = against_the_room(&[outline(1.0)], 0.5).unwrap();
        let ids: Vec<&str> = o.unmatched.iter().map(|u| u.id.as_str()).collect();
        assert_eq!(ids, ["P/1", "P/2", "P/3", "P/4"]);
        // Each names how far the outline is from it, beyond the radius.
        assert!(
            o.unmatched
                .iter()
                .all(|u| u.nearest_m.is_some_and(|d| d > u.radius_m)),
            "{:?}",
            o.unmatched
        );
        let empty = Outline {
            vertices: Vec::new(),
            ..outline(0.0)
        };
        assert!(against_the_room(&[empty], 0.5).is_err());
    }
}
