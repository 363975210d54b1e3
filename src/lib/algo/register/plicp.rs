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
        let (mut lo, mut hi) = (Point2::new(f64::MAX, f64::MAX), Point2::new(f64::MIN, f64::MIN));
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
            let reach = ((d_area / cell).ceil() as isize) + 1;
            for s in 0..=steps {
                let p = a + (b - a) * (s as f64 / steps as f64);
                let (cx, cy) = (((p.x - origin.x) / cell) as isize, ((p.y - origin.y) / cell) as isize);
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
        SegmentIndex { lines, origin, cell, cols, rows, cells }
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

/// Matches `points` (new scan frame) against `reference` segments from `prior`.
/// `None` when too few correspondences remain to determine three parameters.
pub fn match_level(
    reference: &[LineSegment],
    points: &[ScanPoint],
    prior: &Pose2,
    p: &LevelParams,
) -> Option<Match> {
    let lines: Vec<&LineSegment> = reference
        .iter()
        .filter(|l| l.length() >= p.min_segment_length)
        .collect();
    if lines.len() < 2 {
        return None;
    }
    let s_max = lines.iter().map(|l| l.length()).fold(0.0, f64::max);
    let index = SegmentIndex::new(lines, p.d_area);
    let mut pose = *prior;
    let mut iterations = 0;
    loop {
        iterations += 1;
        let [tx, ty, th] = xyt(&pose);
        let (s, c) = th.sin_cos();
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut used = 0usize;
        for sp in points {
            let q = pose * sp.p;
            let Some((k, d)) = index.nearest(&q, p.d_area) else { continue };
            let l = index.lines[k];
            let n = Vector2::new(l.alpha.cos(), l.alpha.sin());
            // ∂q/∂θ = R'(θ)·p
            let dq = Vector2::new(-s * sp.p.x - c * sp.p.y, c * sp.p.x - s * sp.p.y);
            let a = Vector3::new(n.x, n.y, n.dot(&dq));
            let w = weight(sp, &n, th, l, s_max, p.weighting);
            h += w * a * a.transpose();
            g += w * a * d;
            used += 1;
        }
        if used < 3 {
            return None;
        }
        let step = solve_truncated(&h, &g)?;
        pose = pose2(tx - step.x, ty - step.y, wrap_angle(th - step.z));
        let moved = step.x.hypot(step.y) + step.z.abs();
        if moved < p.tolerance || iterations >= p.max_iterations {
            break;
        }
    }
    Some(statistics(&index, points, &pose, p, s_max, iterations))
}

/// Weight of one distance.
fn weight(sp: &ScanPoint, n: &Vector2<f64>, theta: f64, l: &LineSegment, s_max: f64, w: Weighting) -> f64 {
    match w {
        Weighting::Length => l.length() / s_max,
        Weighting::Variance => {
            // The range error lies along the beam; its share across the line is the cosine
            // of the incidence angle. A floor keeps grazing beams from weighing nothing.
            let (s, c) = theta.sin_cos();
            let beam = Vector2::new(c * sp.beam.x - s * sp.beam.y, s * sp.beam.x + c * sp.beam.y);
            let along = n.dot(&beam);
            1.0 / (sp.var_range * along * along).max(1e-10)
        }
    }
}

/// Gauss-Newton step from normal equations, leaving directions with (almost) no
/// information unchanged rather than guessing them (a corridor's axis).
fn solve_truncated(h: &Matrix3<f64>, g: &Vector3<f64>) -> Option<Vector3<f64>> {
    let e = SymmetricEigen::new(*h);
    let max = e.eigenvalues.max();
    if !(max > 0.0) {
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
    index: &SegmentIndex,
    points: &[ScanPoint],
    pose: &Pose2,
    p: &LevelParams,
    s_max: f64,
    iterations: u32,
) -> Match {
    let [_, _, th] = xyt(pose);
    let (s, c) = th.sin_cos();
    let mut h = Matrix3::zeros();
    let (mut vtpv, mut sum_d2, mut used) = (0.0, 0.0, 0usize);
    // Per segment: Σ w·a·∂d/∂(α, r), for the segments' own error (it is common to all
    // the points on one segment, so it does not average out).
    let mut per_line: Vec<nalgebra::Matrix3x2<f64>> = vec![nalgebra::Matrix3x2::zeros(); index.lines.len()];
    for sp in points {
        let q = pose * sp.p;
        let Some((k, d)) = index.nearest(&q, p.d_area) else { continue };
        let l = index.lines[k];
        let n = Vector2::new(l.alpha.cos(), l.alpha.sin());
        let t = Vector2::new(-l.alpha.sin(), l.alpha.cos());
        let dq = Vector2::new(-s * sp.p.x - c * sp.p.y, c * sp.p.x - s * sp.p.y);
        let a = Vector3::new(n.x, n.y, n.dot(&dq));
        let w = weight(sp, &n, th, l, s_max, p.weighting);
        h += w * a * a.transpose();
        vtpv += w * d * d;
        sum_d2 += d * d;
        used += 1;
        let dd_dline = nalgebra::RowVector2::new(q.coords.dot(&t), -1.0);
        per_line[k] += w * a * dd_dline;
    }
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
        let inv = if lambda > max * 1e-12 { 1.0 / lambda } else { 1e6 };
        h_inv += v * v.transpose() * inv;
    }
    let mut line_part = Matrix3::zeros();
    for (k, m) in per_line.iter().enumerate() {
        let cov = Matrix2::from_row_slice(&index.lines[k].covariance);
        line_part += m * cov * m.transpose();
    }
    // The a-posteriori covariance s0²·(AᵀGA)⁻¹, plus what the reference segments' own
    // errors add through the sensitivity of the solution to them.
    let covariance = h_inv * s0 * s0 + h_inv * line_part * h_inv;
    Match {
        pose: *pose,
        covariance: 0.5 * (covariance + covariance.transpose()),
        iterations,
        correspondences: used,
        inlier_ratio: used as f64 / points.len().max(1) as f64,
        rms: (sum_d2 / used.max(1) as f64).sqrt(),
        s0,
        degenerate,
    }
}
