//! Feature matching (seed 000, §3.2–3.3): the point features of two scans (corners, jump
//! edges, pole centres) paired through a dissimilarity matrix, then the rigid transform
//! that lays the new scan's paired features onto the reference's in the least-squares
//! sense.
//!
//! The dissimilarity of eq. 2 is the distance of two features once the prior pose is
//! applied, infinite when they cannot be the same point: a different kind, a corner whose
//! adjacent line directions differ beyond a threshold, a jump edge occluding the other
//! side, poles of different radii. The smallest entry is paired and its row and column
//! removed until none is left below the distance threshold. The transform starts in closed
//! form (weighted 2D Horn/Umeyama, exact on exact data) and is then refined by Gauss-Newton
//! with each pair weighted by its full 2×2 covariance; pairs that the fit rejects at
//! χ²₂(99.9 %) are dropped and the fit repeated.

use crate::model::{Features, Pose2, pose2, wrap_angle, xyt};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Rotation2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Parameters of feature matching.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureParams {
    /// Features farther apart than this once the prior is applied are not paired (the
    /// elimination's stopping threshold), m: what the prior may be off by at the features.
    pub max_distance_m: f64,
    /// Two corners are not paired when either adjacent line direction differs by more than
    /// this once the prior's rotation is applied (seed 000's threshold on α), rad.
    pub max_direction_diff_rad: f64,
    /// Whether jump edges take part (they move with the viewpoint where they are the
    /// silhouette of a round object rather than a wall's end).
    pub use_jump_edges: bool,
    /// Position σ of a jump edge, which carries no covariance of its own (beam spacing
    /// and mixed pixels dominate), m.
    pub jump_edge_sigma_m: f64,
    /// Whether pole centres take part.
    pub use_poles: bool,
    /// Poles whose radii differ by more than this are not paired, m.
    pub max_radius_diff_m: f64,
    /// Fewest pairs a transform is computed from (2 fix it; 3 give redundancy).
    pub min_pairs: usize,
    /// Gauss-Newton iterations with the full covariances after the closed form.
    pub iterations: u32,
    /// Times the features are paired again from the fitted pose, at most.
    pub rounds: u32,
    /// Pairs whose squared Mahalanobis residual exceeds this are dropped (χ²₂ 99.9 %).
    pub max_chi2: f64,
}

impl Default for FeatureParams {
    fn default() -> Self {
        FeatureParams {
            max_distance_m: 1.0,
            max_direction_diff_rad: 20f64.to_radians(),
            use_jump_edges: true,
            jump_edge_sigma_m: 0.02,
            use_poles: true,
            max_radius_diff_m: 0.05,
            min_pairs: 3,
            iterations: 5,
            rounds: 5,
            max_chi2: 13.82,
        }
    }
}

/// What a point feature is, with what decides whether two can be the same point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// Directions of the line before and after it, in beam order, rad.
    Corner {
        prev: f64,
        next: f64,
    },
    /// Whether the occluded background lies after the edge in beam order.
    JumpEdge {
        background_after: bool,
    },
    Pole {
        radius: f64,
    },
}

/// A point feature in its scan's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointFeature {
    pub kind: Kind,
    pub position: Point2<f64>,
    /// Covariance of the position, m².
    pub covariance: Matrix2<f64>,
}

fn cov2(a: &[f64; 4]) -> Matrix2<f64> {
    Matrix2::new(a[0], a[1], a[2], a[3])
}

/// The point features of a scan: corners, then jump edges, then poles (those `p` admits).
/// The indices of [`FeatureMatch::pairs`] are into this list.
pub fn point_features(f: &Features, p: &FeatureParams) -> Vec<PointFeature> {
    let corners = f.corners.iter().map(|c| PointFeature {
        kind: Kind::Corner {
            prev: c.direction_prev,
            next: c.direction_next,
        },
        position: Point2::new(c.position.x, c.position.y),
        covariance: cov2(&c.covariance),
    });
    let var = p.jump_edge_sigma_m * p.jump_edge_sigma_m;
    let edges = f
        .jump_edges
        .iter()
        .filter(|_| p.use_jump_edges)
        .map(|e| PointFeature {
            kind: Kind::JumpEdge {
                background_after: e.background_after,
            },
            position: Point2::new(e.position.x, e.position.y),
            covariance: Matrix2::identity() * var,
        });
    let poles = f
        .poles
        .iter()
        .filter(|_| p.use_poles)
        .map(|q| PointFeature {
            kind: Kind::Pole { radius: q.radius },
            position: Point2::new(q.center.x, q.center.y),
            covariance: cov2(&q.covariance),
        });
    corners.chain(edges).chain(poles).collect()
}

/// The transform from pairs of features and how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMatch {
    /// Maps the new scan's frame into the reference's.
    pub pose: Pose2,
    /// (reference, new) indices into the two scans' [`point_features`], by increasing
    /// dissimilarity; only the pairs the fit kept.
    pub pairs: Vec<(usize, usize)>,
    /// RMS distance of the paired features after the fit, m.
    pub rms: f64,
    /// Covariance of (x, y, θ) propagated from the features' covariances (a-priori: the
    /// a-posteriori one is `s0² · covariance`).
    pub covariance: Matrix3<f64>,
    /// A-posteriori standard deviation of unit weight, from 2·pairs − 3 degrees of freedom
    /// (about 1 when the features' covariances are right).
    pub s0: f64,
}

/// Whether `a` (reference) and `b` (new, rotated by `theta` into the reference frame) may
/// be the same point: B = 0 of eq. 2, else B = ∞.
fn compatible(a: &Kind, b: &Kind, theta: f64, p: &FeatureParams) -> bool {
    let close = |x: f64, y: f64| wrap_angle(x - y - theta).abs() <= p.max_direction_diff_rad;
    match (a, b) {
        (Kind::Corner { prev, next }, Kind::Corner { prev: pb, next: nb }) => {
            close(*prev, *pb) && close(*next, *nb)
        }
        (
            Kind::JumpEdge {
                background_after: x,
            },
            Kind::JumpEdge {
                background_after: y,
            },
        ) => x == y,
        (Kind::Pole { radius: x }, Kind::Pole { radius: y }) => {
            (x - y).abs() <= p.max_radius_diff_m
        }
        _ => false,
    }
}

/// Seed 000's greedy elimination over the dissimilarity matrix: the smallest finite entry
/// below `max_distance_m` is paired, its row and column struck, until none is left.
pub fn pair_features(
    reference: &[PointFeature],
    new: &[PointFeature],
    prior: &Pose2,
    p: &FeatureParams,
) -> Vec<(usize, usize)> {
    let theta = xyt(prior)[2];
    let mut entries: Vec<(f64, usize, usize)> = Vec::new();
    for (j, b) in new.iter().enumerate() {
        let moved = prior * b.position;
        for (i, a) in reference.iter().enumerate() {
            let d = (a.position - moved).norm();
            if d <= p.max_distance_m && compatible(&a.kind, &b.kind, theta, p) {
                entries.push((d, i, j));
            }
        }
    }
    // Taking the entries in increasing order, skipping struck rows and columns, is the
    // same as eliminating the matrix's smallest entry again and again.
    entries.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let (mut used_a, mut used_b) = (vec![false; reference.len()], vec![false; new.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in entries {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            pairs.push((i, j));
        }
    }
    pairs
}

/// The rigid transform minimising Σ wₖ‖aₖ − (R bₖ + t)‖² (it maps `new` onto `reference`),
/// in closed form. `None` with fewer than two pairs, non-positive total weight, or when the
/// points of `new` all coincide (the rotation is then undetermined).
pub fn rigid_fit(reference: &[Point2<f64>], new: &[Point2<f64>], weights: &[f64]) -> Option<Pose2> {
    let n = reference.len();
    if n < 2 || new.len() != n || weights.len() != n {
        return None;
    }
    let sw: f64 = weights.iter().sum();
    if sw.is_nan() || sw <= 0.0 {
        return None;
    }
    let mean = |pts: &[Point2<f64>]| {
        pts.iter()
            .zip(weights)
            .map(|(q, w)| q.coords * *w)
            .sum::<Vector2<f64>>()
            / sw
    };
    let (ma, mb) = (mean(reference), mean(new));
    // θ maximises Σ w a'ᵀ R b' = cos θ · Σ w a'·b' + sin θ · Σ w a'×b'.
    let (mut dot, mut cross, mut spread) = (0.0, 0.0, 0.0);
    for ((a, b), w) in reference.iter().zip(new).zip(weights) {
        let (a, b) = (a.coords - ma, b.coords - mb);
        dot += w * a.dot(&b);
        cross += w * (b.x * a.y - b.y * a.x);
        spread += w * b.norm_squared();
    }
    if spread <= 1e-24 * sw {
        return None;
    }
    let theta = cross.atan2(dot);
    let t = ma - Rotation2::new(theta) * mb;
    Some(pose2(t.x, t.y, theta))
}

/// Gauss-Newton on Σ rₖᵀ Cₖ⁻¹ rₖ with rₖ = aₖ − (R bₖ + t), Cₖ = Σaₖ + R Σbₖ Rᵀ, from `start`.
/// Returns the pose, the normal matrix, and each pair's squared Mahalanobis residual.
fn refine(
    a: &[PointFeature],
    b: &[PointFeature],
    start: Pose2,
    iterations: u32,
) -> Option<(Pose2, Matrix3<f64>, Vec<f64>)> {
    let mut pose = start;
    let normal_and_chi2 = |pose: &Pose2| {
        let [_, _, th] = xyt(pose);
        let r = Rotation2::new(th);
        let (s, c) = th.sin_cos();
        let mut n = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut chi2 = Vec::with_capacity(a.len());
        for (fa, fb) in a.iter().zip(b) {
            let q = fb.position.coords;
            let res = fa.position.coords - (r * q + pose.translation.vector);
            let cov = fa.covariance + r.matrix() * fb.covariance * r.matrix().transpose();
            let w = cov.try_inverse()?;
            // ∂r/∂(tx, ty, θ) = [−I | −R′ b].
            let j = Matrix2x3::new(-1.0, 0.0, s * q.x + c * q.y, 0.0, -1.0, -c * q.x + s * q.y);
            n += j.transpose() * w * j;
            g += j.transpose() * w * res;
            chi2.push((res.transpose() * w * res)[0]);
        }
        Some((n, g, chi2))
    };
    for _ in 0..iterations {
        let (n, g, _) = normal_and_chi2(&pose)?;
        let step = -(n.try_inverse()? * g);
        let [x, y, th] = xyt(&pose);
        pose = pose2(x + step.x, y + step.y, th + step.z);
        if step.norm() < 1e-12 {
            break;
        }
    }
    let (n, _, chi2) = normal_and_chi2(&pose)?;
    Some((pose, n, chi2))
}

/// The fit of `pairs` (by increasing dissimilarity), dropping the pairs it rejects and
/// fitting again; `None` when fewer than two remain or the geometry leaves it undetermined.
fn fit_pairs(
    fa: &[PointFeature],
    fb: &[PointFeature],
    mut pairs: Vec<(usize, usize)>,
    p: &FeatureParams,
) -> Option<FeatureMatch> {
    loop {
        if pairs.len() < 2 {
            return None;
        }
        let a: Vec<PointFeature> = pairs.iter().map(|&(i, _)| fa[i]).collect();
        let b: Vec<PointFeature> = pairs.iter().map(|&(_, j)| fb[j]).collect();
        // The trace of Cₖ does not depend on the rotation: isotropic weights for the start.
        let w: Vec<f64> = a
            .iter()
            .zip(&b)
            .map(|(x, y)| 2.0 / (x.covariance + y.covariance).trace())
            .collect();
        let pa: Vec<Point2<f64>> = a.iter().map(|f| f.position).collect();
        let pb: Vec<Point2<f64>> = b.iter().map(|f| f.position).collect();
        let start = rigid_fit(&pa, &pb, &w)?;
        let (pose, normal, chi2) = refine(&a, &b, start, p.iterations)?;
        let kept: Vec<(usize, usize)> = pairs
            .iter()
            .zip(&chi2)
            .filter(|(_, c)| **c <= p.max_chi2)
            .map(|(q, _)| *q)
            .collect();
        if kept.len() < pairs.len() {
            pairs = kept;
            continue;
        }
        let sq: f64 = pa
            .iter()
            .zip(&pb)
            .map(|(x, y)| (x - pose * y).norm_squared())
            .sum();
        let redundancy = 2 * pairs.len() - 3;
        return Some(FeatureMatch {
            pose,
            rms: (sq / pairs.len() as f64).sqrt(),
            covariance: normal.try_inverse()?,
            s0: (chi2.iter().sum::<f64>() / redundancy as f64).sqrt(),
            pairs,
        });
    }
}

/// Pairs the features of `new` with those of `reference` from `prior` (the new scan's
/// frame into the reference's) and fits the transform; pairs again from the fitted pose
/// while that changes the pairing (a prior off by a rotation pairs only the near features
/// at first). `None` when fewer than `min_pairs` (at least 2) pairs survive or the
/// geometry does not fix the transform.
pub fn feature_match(
    reference: &Features,
    new: &Features,
    prior: &Pose2,
    p: &FeatureParams,
) -> Option<FeatureMatch> {
    let (fa, fb) = (point_features(reference, p), point_features(new, p));
    let mut pairs = pair_features(&fa, &fb, prior, p);
    let mut m = fit_pairs(&fa, &fb, pairs.clone(), p)?;
    for _ in 0..p.rounds {
        let again = pair_features(&fa, &fb, &m.pose, p);
        if again == pairs {
            break;
        }
        m = fit_pairs(&fa, &fb, again.clone(), p)?;
        pairs = again;
    }
    (m.pairs.len() >= p.min_pairs.max(2)).then_some(m)
}
