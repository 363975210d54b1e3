//! Matching truth to the plan and the rigid datum that carries the plan into the truth's
//! frame: candidates within the radius, a coarse datum by voting, the weighted fit, and
//! the robust rematch rounds.

use super::{Align, Datum, Difference, Kind, Params, Plan, Target, Unmatched};
use crate::algo::georef::helmert;
use crate::error::{Error, Result};
use crate::model::placed::{PlacedCorner, PlacedSegment};
use crate::model::{Pose2, pose2};
use nalgebra::{Matrix2, Point2, Vector2};

/// A candidate match in the plan's frame: plan point, unit normal (walls), station.
struct Hit {
    point: Point2<f64>,
    normal: Option<Vector2<f64>>,
    station: u32,
    covariance: Matrix2<f64>,
}

fn foot(s: &PlacedSegment, p: &Point2<f64>) -> Option<(Point2<f64>, f64)> {
    let v = s.end - s.start;
    let l2 = v.norm_squared();
    if l2 == 0.0 {
        return None;
    }
    let t = (p - s.start).dot(&v) / l2;
    let f = s.start + v * t.clamp(0.0, 1.0);
    Some((f, t))
}

/// The plan counterpart of a point given in the plan's frame.
fn find(kind: Kind, p: &Point2<f64>, plan: &Plan, radius: f64) -> Option<Hit> {
    match kind {
        Kind::Corner => plan
            .corners
            .iter()
            .filter(|c| (c.position - p).norm() <= radius)
            .min_by(|a, b| a.covariance.trace().total_cmp(&b.covariance.trace()))
            .map(|c| Hit {
                point: c.position,
                normal: None,
                station: c.station,
                covariance: c.covariance,
            }),
        Kind::Wall => plan
            .segments
            .iter()
            .filter_map(|s| {
                let (f, t) = foot(s, p)?;
                ((0.0..=1.0).contains(&t) && (f - p).norm() <= radius).then_some((s, f))
            })
            .max_by_key(|(s, _)| s.points)
            .map(|(s, f)| {
                let v = (s.end - s.start).normalize();
                Hit {
                    point: f,
                    normal: Some(Vector2::new(-v.y, v.x)),
                    station: s.station,
                    covariance: Matrix2::zeros(),
                }
            }),
        Kind::Vertex => nearest_on_segments(plan.segments, p)
            .filter(|(_, f)| (f - p).norm() <= radius)
            .map(|(s, f)| Hit {
                point: f,
                normal: None,
                station: s.station,
                covariance: Matrix2::zeros(),
            }),
    }
}

pub(super) fn nearest_on_segments<'a>(
    segments: &'a [PlacedSegment],
    p: &Point2<f64>,
) -> Option<(&'a PlacedSegment, Point2<f64>)> {
    segments
        .iter()
        .filter_map(|s| foot(s, p).map(|(f, _)| (s, f)))
        .min_by(|a, b| (a.1 - p).norm().total_cmp(&(b.1 - p).norm()))
}

/// Distance from `p` (the plan's frame) to the nearest plan feature of `kind`, whatever
/// the radius: a corner, or the nearest point of a segment; and, for a wall, whether that
/// point is a piece's end with `p` beyond it.
fn nearest(kind: Kind, p: &Point2<f64>, plan: &Plan) -> (Option<f64>, bool) {
    match kind {
        Kind::Corner => (
            plan.corners
                .iter()
                .map(|c| (c.position - p).norm())
                .min_by(f64::total_cmp),
            false,
        ),
        Kind::Wall | Kind::Vertex => plan
            .segments
            .iter()
            .filter_map(|s| foot(s, p))
            .map(|(f, t)| ((f - p).norm(), !(0.0..=1.0).contains(&t)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or((None, false), |(d, beyond)| {
                (Some(d), beyond && kind == Kind::Wall)
            }),
    }
}

/// Matches every target under the datum `t` (plan → truth): hits, and the targets without
/// one with how far their nearest feature is.
fn match_all(
    targets: &[Target],
    plan: &Plan,
    t: &Pose2,
    radius: f64,
) -> (Vec<(usize, Hit)>, Vec<Unmatched>) {
    let inv = t.inverse();
    let mut hits = Vec::new();
    let mut unmatched = Vec::new();
    for (i, target) in targets.iter().enumerate() {
        let p = inv * target.position;
        match find(target.kind, &p, plan, radius) {
            Some(h) => hits.push((i, h)),
            None => {
                let (nearest_m, beyond_piece_end) = nearest(target.kind, &p, plan);
                unmatched.push(Unmatched {
                    id: target.id.clone(),
                    kind: target.kind,
                    nearest_m,
                    beyond_piece_end,
                    radius_m: radius,
                });
            }
        }
    }
    (hits, unmatched)
}

fn difference(target: &Target, hit: &Hit, t: &Pose2) -> Difference {
    let p = t * hit.point;
    let raw = p - target.position;
    let (dx, dy, d) = match hit.normal {
        Some(n) => {
            let n = t.rotation * n;
            let d = raw.dot(&n);
            (d * n.x, d * n.y, d)
        }
        None => (raw.x, raw.y, raw.norm()),
    };
    Difference {
        id: target.id.clone(),
        kind: target.kind,
        x: target.position.x,
        y: target.position.y,
        plan_x: p.x,
        plan_y: p.y,
        dx,
        dy,
        d,
        station: hit.station,
    }
}

/// Corner clusters: placed corners within `radius` of a cluster's first corner merged.
fn clusters(corners: &[PlacedCorner], radius: f64) -> Vec<Point2<f64>> {
    let mut out: Vec<(Point2<f64>, Vector2<f64>, f64)> = Vec::new();
    for c in corners {
        match out
            .iter_mut()
            .find(|(first, _, _)| (first - c.position).norm() <= radius)
        {
            Some((_, sum, n)) => {
                *sum += c.position.coords;
                *n += 1.0;
            }
            None => out.push((c.position, c.position.coords, 1.0)),
        }
    }
    out.into_iter()
        .map(|(_, s, n)| Point2::from(s / n))
        .collect()
}

/// The rigid transform taking a → a2 onto b → b2 (a pair of point pairs).
fn from_two(a: Point2<f64>, a2: Point2<f64>, b: Point2<f64>, b2: Point2<f64>) -> Pose2 {
    let (va, vb) = (a2 - a, b2 - b);
    let theta = vb.y.atan2(vb.x) - va.y.atan2(va.x);
    let r = nalgebra::Rotation2::new(theta);
    let tr = b.coords - r * a.coords;
    pose2(tr.x, tr.y, theta)
}

/// A first datum by voting: every pair of truth corners against every pair of corner
/// clusters of the same length gives a transform; the one that brings most truth corners
/// within the radius of a cluster wins (ties: smallest summed distance).
fn coarse(targets: &[Target], plan: &Plan, params: &Params) -> Option<Pose2> {
    let truth: Vec<Point2<f64>> = targets
        .iter()
        .filter(|t| t.kind != Kind::Wall)
        .map(|t| t.position)
        .collect();
    let placed = clusters(plan.corners, params.cluster_radius);
    let score = |t: &Pose2| {
        let inv = t.inverse();
        let mut n = 0usize;
        let mut sum = 0.0;
        for p in &truth {
            let q = inv * p;
            if let Some(d) = placed
                .iter()
                .map(|c| (c - q).norm())
                .min_by(f64::total_cmp)
                .filter(|d| *d <= params.match_radius)
            {
                n += 1;
                sum += d;
            }
        }
        (n, sum)
    };
    let mut best: Option<(usize, f64, Pose2)> = None;
    for i in 0..truth.len() {
        for j in i + 1..truth.len() {
            let lt = (truth[j] - truth[i]).norm();
            for k in 0..placed.len() {
                for l in 0..placed.len() {
                    if k == l
                        || ((placed[l] - placed[k]).norm() - lt).abs() > params.coarse_tolerance
                    {
                        continue;
                    }
                    let t = from_two(placed[k], placed[l], truth[i], truth[j]);
                    let (n, sum) = score(&t);
                    if best
                        .as_ref()
                        .is_none_or(|(bn, bs, _)| n > *bn || (n == *bn && sum < *bs))
                    {
                        best = Some((n, sum, t));
                    }
                }
            }
        }
    }
    best.filter(|(n, _, _)| *n >= 2).map(|(_, _, t)| t)
}

/// The matches whose |d| is within 3 robust standard deviations (1.4826 · median |d|):
/// a feature in front of the true wall (a radiator, a cupboard) must not pull the datum.
fn robust(targets: &[Target], hits: Vec<(usize, Hit)>, t: &Pose2) -> Vec<(usize, Hit)> {
    let d: Vec<f64> = hits
        .iter()
        .map(|(i, h)| difference(&targets[*i], h, t).d.abs())
        .collect();
    let limit = robust_limit(&d);
    hits.into_iter()
        .zip(d)
        .filter(|(_, d)| *d <= limit)
        .map(|(h, _)| h)
        .collect()
}

/// 3 · 1.4826 · median of the |d| (∞ without any).
pub(super) fn robust_limit(d: &[f64]) -> f64 {
    let mut sorted = d.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted
        .get(sorted.len() / 2)
        .map_or(f64::INFINITY, |m| 3.0 * 1.4826 * m)
}

/// The weighted rigid fit of matched pairs (plan → truth).
fn fit_datum(
    targets: &[Target],
    hits: &[(usize, Hit)],
    t: &Pose2,
    params: &Params,
) -> Option<Datum> {
    let pairs: Vec<helmert::Pair> = hits
        .iter()
        .map(|(i, h)| {
            let target = &targets[*i];
            let sx = target.sigma[0].max(params.sigma_floor);
            let sy = target.sigma[1].max(params.sigma_floor);
            let covariance = match h.normal {
                Some(n) => {
                    // The wall's direction in the truth frame; along it the point is free.
                    let n = t.rotation * n;
                    let a = Vector2::new(-n.y, n.x);
                    let s2 = 0.5 * (sx * sx + sy * sy);
                    n * n.transpose() * s2 + a * a.transpose() * params.along_wall_sigma.powi(2)
                }
                None => {
                    let r = t.rotation.to_rotation_matrix().into_inner();
                    Matrix2::new(sx * sx, 0.0, 0.0, sy * sy) + r * h.covariance * r.transpose()
                }
            };
            // For a wall, the truth point's foot on the placed wall is the plan point.
            helmert::Pair {
                local: h.point.coords,
                grid: target.position.coords,
                covariance,
            }
        })
        .collect();
    let fit = helmert::fit(&pairs, Some(1.0))?;
    let c = |k: usize| {
        fit.covariance
            .get(4 * k)
            .copied()
            .unwrap_or(0.0)
            .max(0.0)
            .sqrt()
    };
    Some(Datum {
        tx_m: fit.tx,
        ty_m: fit.ty,
        rotation_deg: fit.rotation.to_degrees(),
        sigma: [c(0), c(1), c(2).to_degrees()],
        s0: fit.s0,
        dof: fit.dof,
        pairs: pairs.len(),
    })
}

/// Matches `targets` to the plan, aligning it first when asked: (differences, unmatched,
/// datum).
pub(super) fn align_and_match(
    targets: &[Target],
    plan: &Plan,
    params: &Params,
    radius: f64,
) -> Result<(Vec<Difference>, Vec<Unmatched>, Option<Datum>)> {
    let helmert = match params.align {
        Align::Auto => plan.local,
        Align::Helmert => true,
        Align::None => false,
    };
    let mut t = Pose2::identity();
    let mut datum = None;
    if helmert {
        t = coarse(targets, plan, params).ok_or_else(|| {
            Error::data(
                "compare",
                "no datum found: fewer than two truth corners or vertices match \
                 placed corners in any position; check that truth and plan show the same \
                 place, or give --align none",
            )
        })?;
        for _ in 0..params.iterations {
            let (hits, _) = match_all(targets, plan, &t, radius);
            let hits = robust(targets, hits, &t);
            let Some(d) = fit_datum(targets, &hits, &t, params) else {
                break;
            };
            let next = d.pose();
            let change = (next.translation.vector - t.translation.vector).norm()
                + (next.rotation.angle() - t.rotation.angle()).abs();
            t = next;
            datum = Some(d);
            if change < 1e-10 {
                break;
            }
        }
        if datum.is_none() {
            return Err(Error::data(
                "compare",
                "too few matched points to estimate the datum (3 coordinates needed)",
            ));
        }
    }
    let (hits, unmatched) = match_all(targets, plan, &t, radius);
    let differences = hits
        .iter()
        .map(|(i, h)| difference(&targets[*i], h, &t))
        .collect();
    Ok((differences, unmatched, datum))
}

#[cfg(test)]
mod tests {
    use super::super::control;
    use super::super::fixtures::{room, targets};
    use super::*;

    #[test]
    fn a_helmert_datum_recovers_a_rotated_local_plan() {
        // The plan in a local frame: truth = datum · plan.
        let datum = pose2(12.5, -3.25, 0.7);
        let (s, c) = room(&datum.inverse());
        let plan = Plan {
            segments: &s,
            corners: &c,
            stations: &[(0, datum.inverse() * Point2::new(3.0, 2.0))],
            local: true,
        };
        let o = control(
            &targets(),
            &plan,
            &Params {
                align: Align::Auto,
                ..Params::default()
            },
            None,
        )
        .unwrap();
        let d = o.datum.unwrap();
        assert!((d.tx_m - 12.5).abs() < 1e-9 && (d.ty_m + 3.25).abs() < 1e-9);
        assert!((d.rotation_deg - 0.7f64.to_degrees()).abs() < 1e-9);
        assert!(o.stats.max_m < 1e-9, "{}", o.stats.max_m);
        assert_eq!(o.stats.dof, 4 * 2 + 4 - 3);
    }

    #[test]
    fn the_transform_from_two_point_pairs_carries_both_and_its_inverse_carries_them_back() {
        let truth = pose2(-4.0, 7.5, 2.2);
        let (a, a2) = (Point2::new(1.0, 2.0), Point2::new(4.0, -1.0));
        let (b, b2) = (truth * a, truth * a2);
        let t = from_two(a, a2, b, b2);
        for (p, q) in [(a, b), (a2, b2)] {
            assert!((t * p - q).norm() < 1e-12);
            assert!((t.inverse() * q - p).norm() < 1e-12);
        }
        assert!((t.rotation.angle() - truth.rotation.angle()).abs() < 1e-12);
    }
}
