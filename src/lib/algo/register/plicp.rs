//! Point-to-line matching (seed 001, §5): the points of a new scan against straight
//! segments of the existing data, perpendicular distances minimised by a Gauss-Markov
//! adjustment, the thresholds d_area and d_line halved in turn while the segments still
//! fix every direction.

use crate::model::{LineSegment, Pose2, Xy, pose2, wrap_angle, xyt};
use nalgebra::{Matrix2, Matrix3, Point2, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// How the perpendicular distances are weighted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weighting {
    /// By the inverse variance of each distance (point σ): the maximum-likelihood choice.
    Variance,
    /// By |s| / |s_max| of the segment (seed 001, eq. 7).
    Length,
}

/// Parameters of one matching level (the schedule lives in [`super::Params`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelParams {
    /// Points further than this from every segment are not used, m.
    pub d_area: f64,
    /// Only segments at least this long are matched against, m.
    pub min_segment_length: f64,
    pub weighting: Weighting,
    /// Gauss-Newton iterations at most.
    pub max_iterations: u32,
    /// Converged when a step moves less than this (m, and m at 1 m for rotation).
    pub tolerance: f64,
    /// Huber threshold in standard deviations: distances beyond it weigh less (points
    /// that found the wrong segment, mixed pixels); `None` for plain least squares.
    pub huber_k: Option<f64>,
}

/// A point of the new scan with its range σ.
#[derive(Debug, Clone, Copy)]
pub struct ScanPoint {
    pub p: Point2<f64>,
    /// Variance of the point along its beam, m².
    pub var_range: f64,
    /// Unit beam direction in the scan frame.
    pub beam: Vector2<f64>,
}

/// The result of matching one pair at one level.
#[derive(Debug, Clone, PartialEq)]
pub struct Match {
    /// Maps the new scan's frame into the reference's.
    pub pose: Pose2,
    /// Covariance of (x, y, θ): a-posteriori, including the reference segments' own errors.
    pub covariance: Matrix3<f64>,
    pub iterations: u32,
    pub correspondences: usize,
    pub inlier_ratio: f64,
    /// RMS perpendicular distance, m.
    pub rms: f64,
    /// A-posteriori standard deviation of unit weight.
    pub s0: f64,
    /// The segments leave a direction (nearly) unobserved.
    pub degenerate: bool,
}

/// Segments prepared for fast lookup: a uniform grid over their d_area neighbourhood.
struct SegmentIndex<'a> {
    lines: Vec<&'a LineSegment>,
    origin: Point2<f64>,
    cell: f64,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<u32>>,
}

fn xy(p: &Xy) -> Point2<f64> {
    Point2::new(p.x, p.y)
}

impl<'a> SegmentIndex<'a> {
    fn new(lines: Vec<&'a LineSegment>, d_area: f64) -> Self {
        let cell = (4.0 * d_area).clamp(0.05, 1.0);
        let (mut lo, mut hi) = (
            Point2::new(f64::MAX, f64::MAX),
            Point2::new(f64::MIN, f64::MIN),
        );
        for l in &lines {
            for p in [xy(&l.start), xy(&l.end)] {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        let pad = d_area + cell;
        let origin = Point2::new(lo.x - pad, lo.y - pad);
        let cols = (((hi.x - lo.x + 2.0 * pad) / cell).ceil() as usize).clamp(1, 4096);
        let rows = (((hi.y - lo.y + 2.0 * pad) / cell).ceil() as usize).clamp(1, 4096);
        let mut cells = vec![Vec::new(); cols * rows];
        for (k, l) in lines.iter().enumerate() {
            let (a, b) = (xy(&l.start), xy(&l.end));
            // Walk the segment in half-cell steps and mark the cells within d_area of it.
            let len = (b - a).norm();
            let steps = ((len / (0.5 * cell)).ceil() as usize).max(1);
            // A point within d_area of the segment is within d_area + cell/4 of a sample.
            let reach = ((d_area + 0.25 * cell) / cell).ceil() as isize;
            for s in 0..=steps {
                let p = a + (b - a) * (s as f64 / steps as f64);
                let (cx, cy) = (
                    ((p.x - origin.x) / cell) as isize,
                    ((p.y - origin.y) / cell) as isize,
                );
                for dy in -reach..=reach {
                    for dx in -reach..=reach {
                        let (x, y) = (cx + dx, cy + dy);
                        if x >= 0 && y >= 0 && (x as usize) < cols && (y as usize) < rows {
                            let c = &mut cells[y as usize * cols + x as usize];
                            if c.last() != Some(&(k as u32)) {
                                c.push(k as u32);
                            }
                        }
                    }
                }
            }
        }
        for c in &mut cells {
            c.sort_unstable();
            c.dedup();
        }
        SegmentIndex {
            lines,
            origin,
            cell,
            cols,
            rows,
            cells,
        }
    }

    /// The nearest segment to `q` within `d_area` whose extent (padded by d_area) covers
    /// the foot point: (index, signed distance).
    fn nearest(&self, q: &Point2<f64>, d_area: f64) -> Option<(usize, f64)> {
        let x = ((q.x - self.origin.x) / self.cell).floor();
        let y = ((q.y - self.origin.y) / self.cell).floor();
        if x < 0.0 || y < 0.0 || x as usize >= self.cols || y as usize >= self.rows {
            return None;
        }
        let mut best: Option<(usize, f64)> = None;
        for &k in &self.cells[y as usize * self.cols + x as usize] {
            let l = self.lines[k as usize];
            let n = Vector2::new(l.alpha.cos(), l.alpha.sin());
            let d = q.coords.dot(&n) - l.r;
            if d.abs() > d_area || best.is_some_and(|(_, b)| b.abs() <= d.abs()) {
                continue;
            }
            let (a, b) = (xy(&l.start), xy(&l.end));
            let t = b - a;
            let len = t.norm();
            let along = (q - a).dot(&t) / len;
            if along < -d_area || along > len + d_area {
                continue;
            }
            best = Some((k as usize, d));
        }
        best
    }
}

/// How well a set of segments fixes the translation: the smallest over the largest
/// eigenvalue of Σ len·n·nᵀ (1 when orientations are spread evenly, 0 for one direction).
pub fn orientation_spread(lines: &[&LineSegment]) -> f64 {
    let mut m = Matrix2::zeros();
    for l in lines {
        let n = Vector2::new(l.alpha.cos(), l.alpha.sin());
        m += l.length() * n * n.transpose();
    }
    let e = SymmetricEigen::new(m).eigenvalues;
    let (lo, hi) = (e.min(), e.max());
    if hi <= 0.0 { 0.0 } else { lo / hi }
}

/// One side of a symmetric match: points of one scan against the other's segments.
pub struct Side<'a> {
    pub reference: &'a [LineSegment],
    pub points: &'a [ScanPoint],
    /// `false`: the new scan's points against the reference's segments; `true`: the
    /// reference's points against the new scan's segments (the pose maps new → reference).
    pub reverse: bool,
}

struct Prepared<'a> {
    index: SegmentIndex<'a>,
    points: &'a [ScanPoint],
    reverse: bool,
    s_max: f64,
}

/// One perpendicular distance and what the adjustment needs of it.
struct Term {
    /// ∂d/∂(x, y, θ)
    a: Vector3<f64>,
    d: f64,
    w: f64,
    /// Which side and segment, and ∂d/∂(α, r) of that segment.
    side: usize,
    line: usize,
    dd_dline: nalgebra::RowVector2<f64>,
}

/// Visits every correspondence at `pose`: each point's nearest segment within d_area.
fn for_each_term(sides: &[Prepared], pose: &Pose2, p: &LevelParams, mut f: impl FnMut(Term)) {
    let [tx, ty, th] = xyt(pose);
    let (s, c) = th.sin_cos();
    let rot = |v: &Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
    let rot_t = |v: &Vector2<f64>| Vector2::new(c * v.x + s * v.y, -s * v.x + c * v.y);
    let t = Vector2::new(tx, ty);
    for (side_index, side) in sides.iter().enumerate() {
        for sp in side.points {
            // The point in the segments' frame, and its beam direction there.
            let (q, beam) = if side.reverse {
                (Point2::from(rot_t(&(sp.p.coords - t))), rot_t(&sp.beam))
            } else {
                (Point2::from(rot(&sp.p.coords) + t), rot(&sp.beam))
            };
            let Some((k, d)) = side.index.nearest(&q, p.d_area) else {
                continue;
            };
            let l = side.index.lines[k];
            let n = Vector2::new(l.alpha.cos(), l.alpha.sin());
            let a = if side.reverse {
                // q = Rᵀ(p − t): ∂q/∂t = −Rᵀ, ∂q/∂θ = −Rᵀ·J·(p − t).
                let rn = rot(&n);
                let v = sp.p.coords - t;
                Vector3::new(-rn.x, -rn.y, -(rn.x * -v.y + rn.y * v.x))
            } else {
                // q = R·p + t: ∂q/∂θ = R'(θ)·p.
                let dq = Vector2::new(-s * sp.p.x - c * sp.p.y, c * sp.p.x - s * sp.p.y);
                Vector3::new(n.x, n.y, n.dot(&dq))
            };
            let w = weight(sp, &n, &beam, l, side.s_max, p.weighting) * huber(d, sp, &n, &beam, p);
            let tangent = Vector2::new(-n.y, n.x);
            f(Term {
                a,
                d,
                w,
                side: side_index,
                line: k,
                dd_dline: nalgebra::RowVector2::new(q.coords.dot(&tangent), -1.0),
            });
        }
    }
}

/// Matches the sides' points against their segments, starting at `start`. The prior
/// (pose and information) holds directions the segments barely observe (a corridor's
/// axis) where it was, instead of letting them slide into a false minimum; the reported
/// covariance is that of the measurements alone. `None` when too few correspondences
/// remain to determine three parameters.
pub fn match_level(
    sides: &[Side],
    start: &Pose2,
    prior: (&Pose2, &Matrix3<f64>),
    p: &LevelParams,
) -> Option<Match> {
    let prepared: Vec<Prepared> = sides
        .iter()
        .filter_map(|side| {
            let lines: Vec<&LineSegment> = side
                .reference
                .iter()
                .filter(|l| l.length() >= p.min_segment_length)
                .collect();
            let s_max = lines.iter().map(|l| l.length()).fold(0.0, f64::max);
            (!lines.is_empty()).then(|| Prepared {
                index: SegmentIndex::new(lines, p.d_area),
                points: side.points,
                reverse: side.reverse,
                s_max,
            })
        })
        .collect();
    if prepared.iter().map(|s| s.index.lines.len()).sum::<usize>() < 2 {
        return None;
    }
    let mut pose = *start;
    let [px, py, pt] = xyt(prior.0);
    let mut iterations = 0;
    loop {
        iterations += 1;
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut used = 0usize;
        for_each_term(&prepared, &pose, p, |t| {
            h += t.w * t.a * t.a.transpose();
            g += t.w * t.a * t.d;
            used += 1;
        });
        if used < 3 {
            return None;
        }
        let [tx, ty, th] = xyt(&pose);
        let off = Vector3::new(tx - px, ty - py, wrap_angle(th - pt));
        let step = solve_truncated(&(h + prior.1), &(g + prior.1 * off))?;
        pose = pose2(tx - step.x, ty - step.y, wrap_angle(th - step.z));
        let moved = step.x.hypot(step.y) + step.z.abs();
        if moved < p.tolerance || iterations >= p.max_iterations {
            break;
        }
    }
    let total: usize = sides.iter().map(|s| s.points.len()).sum();
    Some(statistics(&prepared, total, &pose, p, iterations))
}

/// Weight of one distance.
fn weight(
    sp: &ScanPoint,
    n: &Vector2<f64>,
    beam: &Vector2<f64>,
    l: &LineSegment,
    s_max: f64,
    w: Weighting,
) -> f64 {
    match w {
        Weighting::Length => l.length() / s_max,
        Weighting::Variance => {
            // The range error lies along the beam; its share across the line is the cosine
            // of the incidence angle. A floor keeps grazing beams from weighing nothing.
            let along = n.dot(beam);
            1.0 / (sp.var_range * along * along).max(1e-10)
        }
    }
}

/// The Huber factor of a distance: 1 inside k σ, k σ / |d| beyond (iteratively
/// reweighted least squares).
fn huber(d: f64, sp: &ScanPoint, n: &Vector2<f64>, beam: &Vector2<f64>, p: &LevelParams) -> f64 {
    let Some(k) = p.huber_k else { return 1.0 };
    let sigma = (sp.var_range * n.dot(beam).powi(2)).sqrt().max(1e-5);
    let z = d.abs() / sigma;
    if z <= k { 1.0 } else { k / z }
}

/// Gauss-Newton step from normal equations, leaving directions with (almost) no
/// information unchanged rather than guessing them (a corridor's axis).
fn solve_truncated(h: &Matrix3<f64>, g: &Vector3<f64>) -> Option<Vector3<f64>> {
    let e = SymmetricEigen::new(*h);
    let max = e.eigenvalues.max();
    if max.is_nan() || max <= 0.0 {
        return None;
    }
    let mut step = Vector3::zeros();
    for i in 0..3 {
        let lambda = e.eigenvalues[i];
        if lambda > max * 1e-9 {
            let v = e.eigenvectors.column(i);
            step += v * (v.dot(g) / lambda);
        }
    }
    Some(step)
}

/// Final correspondences, residuals, s0 and an honest covariance at `pose`.
fn statistics(
    sides: &[Prepared],
    total: usize,
    pose: &Pose2,
    p: &LevelParams,
    iterations: u32,
) -> Match {
    let mut h = Matrix3::zeros();
    let (mut vtpv, mut sum_d2, mut used) = (0.0, 0.0, 0usize);
    let mut per_side = vec![0usize; sides.len()];
    // Per segment: Σ w·a·∂d/∂(α, r), for the segments' own error (it is common to all
    // the points on one segment, so it does not average out).
    let mut per_line: Vec<Vec<nalgebra::Matrix3x2<f64>>> = sides
        .iter()
        .map(|s| vec![nalgebra::Matrix3x2::zeros(); s.index.lines.len()])
        .collect();
    for_each_term(sides, pose, p, |t| {
        h += t.w * t.a * t.a.transpose();
        vtpv += t.w * t.d * t.d;
        sum_d2 += t.d * t.d;
        used += 1;
        per_side[t.side] += 1;
        per_line[t.side][t.line] += t.w * t.a * t.dd_dline;
    });
    let redundancy = used.saturating_sub(3).max(1) as f64;
    let s0 = (vtpv / redundancy).sqrt();
    let e = SymmetricEigen::new(h);
    let max = e.eigenvalues.max();
    let mut h_inv = Matrix3::zeros();
    // Translation and rotation have different units: judge observability on the
    // rotation scaled by a typical range (5 m).
    let scale = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / 5.0));
    let scaled = SymmetricEigen::new(scale * h * scale).eigenvalues;
    let degenerate = scaled.min() < 1e-4 * scaled.max();
    for i in 0..3 {
        let lambda = e.eigenvalues[i];
        let v = e.eigenvectors.column(i);
        // An unobserved direction gets a huge variance instead of a made-up small one.
        let inv = if lambda > max * 1e-12 {
            1.0 / lambda
        } else {
            1e6
        };
        h_inv += v * v.transpose() * inv;
    }
    let mut line_part = Matrix3::zeros();
    for (side, lines) in sides.iter().zip(&per_line) {
        for (k, m) in lines.iter().enumerate() {
            let cov = Matrix2::from_row_slice(&side.index.lines[k].covariance);
            line_part += m * cov * m.transpose();
        }
    }
    // The a-posteriori covariance s0²·(AᵀGA)⁻¹, plus what the reference segments' own
    // errors add through the sensitivity of the solution to them.
    // Matched both ways, each scan's noise enters twice (as points, and through its
    // segments); treating the two sides as independent would count the data twice.
    // Scale by how much the second side added: ×2 for two equal sides, ×1 for one.
    let largest = per_side.iter().copied().max().unwrap_or(0).max(1);
    let reuse = used as f64 / largest as f64;
    let covariance = (h_inv * s0 * s0 + h_inv * line_part * h_inv) * reuse;
    Match {
        pose: *pose,
        covariance: 0.5 * (covariance + covariance.transpose()),
        iterations,
        correspondences: used,
        inlier_ratio: used as f64 / total.max(1) as f64,
        rms: (sum_d2 / used.max(1) as f64).sqrt(),
        s0,
        degenerate,
    }
}
