//! Point-to-line matching (seed 001, §5): the points of a new scan against straight
//! segments of the existing data, perpendicular distances minimised by a Gauss-Markov
//! adjustment, the thresholds d_area and d_line halved in turn while the segments still
//! fix every direction.

use crate::algo::features::Beam;
use crate::model::{LineSegment, Pose2, Xy, pose2, wrap_angle, xyt};
use nalgebra::{Matrix2, Matrix3, Point2, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// How the perpendicular distances are weighted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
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
    pub weighting: Weighting,
    /// Gauss-Newton iterations at most.
    pub max_iterations: u32,
    /// Converged when a step moves less than this (m, and m at 1 m for rotation) …
    pub tolerance: f64,
    /// … or when the correction still to come is below this many standard deviations of
    /// the estimate.
    pub step_sigma: f64,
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
    /// The direction of (x, y, θ) the segments do not observe at all (a corridor's axis),
    /// unit length: `covariance` holds nothing along it, and whoever takes the match must
    /// say what it knows there (a prior's variance, or that nothing is known).
    pub unobserved: Option<Vector3<f64>>,
    /// It took one odometry move's value and variance along the direction it does not
    /// observe (see `defer_to_prior`): that move is in it, and its error against the
    /// move says nothing of the odometry there.
    pub carries_move: bool,
}

/// A segment's geometry in the form the lookup needs, computed once per index.
struct Segment {
    r: f64,
    /// Covariance of (α, r).
    covariance: Matrix2<f64>,
    /// Unit normal (cos α, sin α).
    n: Vector2<f64>,
    start: Point2<f64>,
    /// Unit direction from start to end.
    t: Vector2<f64>,
    len: f64,
}

/// The segments of one scan at least a minimum length, prepared for fast lookup within
/// some d_area: a uniform grid over their d_area neighbourhood, each cell's candidates
/// stored contiguously (`cells[starts[c]..starts[c + 1]]`). It serves any level of that
/// d_area or less, so a station's index is built once for all the pairs it is in.
pub struct SegmentIndex {
    segments: Vec<Segment>,
    /// The longest segment's length, m.
    s_max: f64,
    d_area: f64,
    origin: Point2<f64>,
    inv_cell: f64,
    cols: usize,
    rows: usize,
    starts: Vec<u32>,
    cells: Vec<u32>,
}

fn xy(p: &Xy) -> Point2<f64> {
    Point2::new(p.x, p.y)
}

impl Segment {
    /// A feature segment in the form the lookups use: its line, normal, start, unit
    /// direction and length.
    fn of(line: &LineSegment) -> Self {
        let (a, b) = (xy(&line.start), xy(&line.end));
        let len = (b - a).norm();
        Segment {
            r: line.r,
            covariance: Matrix2::from_row_slice(&line.covariance),
            n: Vector2::new(line.alpha.cos(), line.alpha.sin()),
            start: a,
            t: if len > 0.0 {
                (b - a) / len
            } else {
                Vector2::zeros()
            },
            len,
        }
    }
}

impl SegmentIndex {
    /// The index of `lines` at least `min_length` long for lookups within `d_area`; `None`
    /// when no segment is that long.
    pub fn new(lines: &[LineSegment], min_length: f64, d_area: f64) -> Option<Self> {
        let cell = (4.0 * d_area).clamp(0.25, 1.0);
        let segments: Vec<Segment> = lines
            .iter()
            .filter(|l| l.length() >= min_length)
            .map(Segment::of)
            .collect();
        if segments.is_empty() {
            return None;
        }
        let s_max = segments.iter().map(|s| s.len).fold(0.0, f64::max);
        let (mut lo, mut hi) = (
            Point2::new(f64::MAX, f64::MAX),
            Point2::new(f64::MIN, f64::MIN),
        );
        for s in &segments {
            for p in [s.start, s.start + s.t * s.len] {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        let pad = d_area + cell;
        let origin = Point2::new(lo.x - pad, lo.y - pad);
        let cols = (((hi.x - lo.x + 2.0 * pad) / cell).ceil() as usize).clamp(1, 4096);
        let rows = (((hi.y - lo.y + 2.0 * pad) / cell).ceil() as usize).clamp(1, 4096);
        // A point within d_area of the segment is within d_area + cell/4 of a sample.
        let reach = ((d_area + 0.25 * cell) / cell).ceil() as isize;
        // Calls `f(cell, k)` once for every cell within reach of segment k, in order of k.
        let visit = |f: &mut dyn FnMut(usize, u32)| {
            let mut last = vec![u32::MAX; cols * rows];
            for (k, s) in segments.iter().enumerate() {
                // Walk the segment in half-cell steps and mark the cells around each step.
                let steps = ((s.len / (0.5 * cell)).ceil() as usize).max(1);
                for i in 0..=steps {
                    let p = s.start + s.t * (s.len * i as f64 / steps as f64);
                    let (cx, cy) = (
                        ((p.x - origin.x) / cell) as isize,
                        ((p.y - origin.y) / cell) as isize,
                    );
                    for y in (cy - reach).max(0)..=(cy + reach).min(rows as isize - 1) {
                        for x in (cx - reach).max(0)..=(cx + reach).min(cols as isize - 1) {
                            let c = y as usize * cols + x as usize;
                            if last[c] != k as u32 {
                                last[c] = k as u32;
                                f(c, k as u32);
                            }
                        }
                    }
                }
            }
        };
        // Count per cell, then fill: each cell's candidates contiguous and in order of k.
        let mut starts = vec![0u32; cols * rows + 1];
        visit(&mut |c, _| starts[c + 1] += 1);
        for c in 0..cols * rows {
            starts[c + 1] += starts[c];
        }
        let mut cells = vec![0u32; starts[cols * rows] as usize];
        let mut next = starts.clone();
        visit(&mut |c, k| {
            cells[next[c] as usize] = k;
            next[c] += 1;
        });
        Some(SegmentIndex {
            segments,
            s_max,
            d_area,
            origin,
            inv_cell: 1.0 / cell,
            cols,
            rows,
            starts,
            cells,
        })
    }

    /// The nearest segment to `q` within `d_area` whose extent covers the foot point and
    /// that faces `beam` (the direction `q` was measured along): (index, signed distance).
    /// A beam that reaches a segment from behind sees the other face of a wall: matched to
    /// this one, the scan would slide by the wall's thickness. A point beyond a segment's
    /// end is not on it: past a door jamb's corner it lies on the jamb's end face, and
    /// matched to the wall's line it holds the scan where the jamb's two faces meet, as
    /// much as 10 cm off along the wall with millimetres of claimed σ (measured on the
    /// generated surveys of the benchmark, where a padding of even 1 cm kept such matches).
    fn nearest(&self, q: &Point2<f64>, beam: &Vector2<f64>, d_area: f64) -> Option<(usize, f64)> {
        let x = (q.x - self.origin.x) * self.inv_cell;
        let y = (q.y - self.origin.y) * self.inv_cell;
        // Truncation is the floor for the non-negative cell coordinates that pass.
        if !(x >= 0.0 && y >= 0.0) || x as usize >= self.cols || y as usize >= self.rows {
            return None;
        }
        let c = y as usize * self.cols + x as usize;
        let mut best: Option<(usize, f64)> = None;
        for &k in &self.cells[self.starts[c] as usize..self.starts[c + 1] as usize] {
            let s = &self.segments[k as usize];
            let d = q.coords.dot(&s.n) - s.r;
            if d.abs() > d_area
                || best.is_some_and(|(_, b)| b.abs() <= d.abs())
                || beam.dot(&s.n) <= 0.0
            {
                continue;
            }
            let along = (q - s.start).dot(&s.t);
            if !(0.0..=s.len).contains(&along) {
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
#[derive(Clone, Copy)]
pub struct Side<'a> {
    /// The other scan's segments; `None` when it has none long enough.
    pub reference: Option<&'a SegmentIndex>,
    pub points: &'a [ScanPoint],
    /// Every `stride`-th point is matched: levels that only bring the pose within a finer
    /// one's reach need not pay for all of them.
    pub stride: usize,
    /// `false`: the new scan's points against the reference's segments; `true`: the
    /// reference's points against the new scan's segments (the pose maps new → reference).
    pub reverse: bool,
}

/// A side with segments to match against.
struct Prepared<'a> {
    index: &'a SegmentIndex,
    points: &'a [ScanPoint],
    stride: usize,
    reverse: bool,
}

impl Prepared<'_> {
    /// The points matched, with their index in `points`.
    fn matched(&self) -> impl Iterator<Item = (usize, &ScanPoint)> {
        self.points.iter().enumerate().step_by(self.stride)
    }
}

/// One perpendicular distance and what the adjustment needs of it.
struct Term {
    /// ∂d/∂(x, y, θ)
    a: Vector3<f64>,
    d: f64,
    w: f64,
    /// Which side, point and segment, and ∂d/∂(α, r) of that segment.
    side: usize,
    point: usize,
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
        for (point, sp) in side.matched() {
            // The point in the segments' frame, and its beam direction there.
            let (q, beam) = if side.reverse {
                (Point2::from(rot_t(&(sp.p.coords - t))), rot_t(&sp.beam))
            } else {
                (Point2::from(rot(&sp.p.coords) + t), rot(&sp.beam))
            };
            let Some((k, d)) = side.index.nearest(&q, &beam, p.d_area) else {
                continue;
            };
            let seg = &side.index.segments[k];
            let n = seg.n;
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
            let w = weight(d, sp, &n, &beam, seg.len, side.index.s_max, p);
            let tangent = Vector2::new(-n.y, n.x);
            f(Term {
                a,
                d,
                w,
                side: side_index,
                point,
                line: k,
                dd_dline: nalgebra::RowVector2::new(q.coords.dot(&tangent), -1.0),
            });
        }
    }
}

/// What one pass over the correspondences sums: the normal equations, and, where the
/// level reports, what its statistics need.
struct Sums {
    h: Matrix3<f64>,
    g: Vector3<f64>,
    used: usize,
    /// Σ w·d² and Σ d².
    vtpv: f64,
    sum_d2: f64,
    per_side: Vec<usize>,
    /// Per side and segment: Σ w·a·∂d/∂(α, r), for the segments' own error (it is common
    /// to all the points on one segment, so it does not average out); empty unless the
    /// level reports.
    per_line: Vec<Vec<nalgebra::Matrix3x2<f64>>>,
}

impl Sums {
    fn new(sides: &[Prepared], report: bool) -> Self {
        Sums {
            h: Matrix3::zeros(),
            g: Vector3::zeros(),
            used: 0,
            vtpv: 0.0,
            sum_d2: 0.0,
            per_side: vec![0; sides.len()],
            per_line: if report {
                sides
                    .iter()
                    .map(|s| vec![nalgebra::Matrix3x2::zeros(); s.index.segments.len()])
                    .collect()
            } else {
                Vec::new()
            },
        }
    }

    /// Sums one pass at `pose`, replacing the last.
    fn pass(&mut self, sides: &[Prepared], pose: &Pose2, p: &LevelParams) {
        self.h = Matrix3::zeros();
        self.g = Vector3::zeros();
        (self.used, self.vtpv, self.sum_d2) = (0, 0.0, 0.0);
        self.per_side.fill(0);
        for lines in &mut self.per_line {
            lines.fill(nalgebra::Matrix3x2::zeros());
        }
        let report = !self.per_line.is_empty();
        for_each_term(sides, pose, p, |t| {
            let wa = t.w * t.a;
            self.h += wa * t.a.transpose();
            self.g += wa * t.d;
            self.used += 1;
            self.vtpv += t.w * t.d * t.d;
            self.sum_d2 += t.d * t.d;
            self.per_side[t.side] += 1;
            if report {
                self.per_line[t.side][t.line] += wa * t.dd_dline;
            }
        });
    }
}

/// A level's solution, with the segment indexes it was found with and the sums of its
/// last pass.
pub struct Solved<'a> {
    sides: Vec<Prepared<'a>>,
    total: usize,
    sums: Sums,
    /// The step taken after the last pass: the solution is the pass's pose less it.
    step: Vector3<f64>,
    pub pose: Pose2,
    pub iterations: u32,
}

impl Solved<'_> {
    /// Correspondences, residuals, s0 and an honest covariance at the solution, from the
    /// last pass: one at the solution, or the one before a step below a hundredth of σ (by
    /// default), whose correspondences are those of the solution and whose Σw·d² is
    /// carried across the step (the rms is that of the pass). Only for a level matched
    /// with `report`.
    pub fn statistics(&self) -> Match {
        assert!(
            self.sums.per_line.len() == self.sides.len(),
            "statistics of a level matched without report"
        );
        statistics(
            &self.sides,
            &self.sums,
            &self.step,
            self.total,
            &self.pose,
            self.iterations,
        )
    }
}

/// The sides that have segments to match against, for lookups within `d_area`.
fn with_segments<'a>(sides: &[Side<'a>], d_area: f64) -> Vec<Prepared<'a>> {
    sides
        .iter()
        .filter_map(|side| {
            let index = side.reference?;
            // A smaller index would miss segments within reach.
            assert!(index.d_area >= d_area, "index for a smaller d_area");
            Some(Prepared {
                index,
                points: side.points,
                stride: side.stride.max(1),
                reverse: side.reverse,
            })
        })
        .collect()
}

/// Which of each side's points find a segment of the other scan at `pose` (what the
/// match at that pose would use): the scans' overlap, point by point. A side without
/// segments uses none of its points.
pub fn correspondences(sides: &[Side], pose: &Pose2, p: &LevelParams) -> Vec<Vec<bool>> {
    let prepared = with_segments(sides, p.d_area);
    let mut used: Vec<Vec<bool>> = sides.iter().map(|s| vec![false; s.points.len()]).collect();
    // `prepared` skips the sides without segments; map its indices back.
    let kept: Vec<usize> = (0..sides.len())
        .filter(|&k| sides[k].reference.is_some())
        .collect();
    for_each_term(&prepared, pose, p, |t| {
        if t.w > 0.0 {
            used[kept[t.side]][t.point] = true;
        }
    });
    used
}

/// Matches the sides' points against their segments, starting at `start`. The prior
/// (pose and information) holds directions the segments barely observe (a corridor's
/// axis) where it was, instead of letting them slide into a false minimum; the reported
/// covariance is that of the measurements alone. `None` when too few correspondences
/// remain to determine three parameters.
///
/// Converged when a step moves less than `p.tolerance`, when the correction still to come
/// (the step times ρ / (1 − ρ), ρ the ratio of the last two steps: the iteration converges
/// linearly once the correspondences settle) is below `p.step_sigma` standard deviations of
/// the estimate, or when the pose comes back to within that of one of the last few (a
/// point at the edge of d_area going in and out: more iterations only go round the cycle).
/// With `report`, each pass also sums what [`Solved::statistics`] needs, so that they come
/// from the last pass instead of one more.
pub fn match_level<'a>(
    sides: &[Side<'a>],
    start: &Pose2,
    prior: (&Pose2, &Matrix3<f64>),
    p: &LevelParams,
    report: bool,
) -> Option<Solved<'a>> {
    let prepared = with_segments(sides, p.d_area);
    if prepared
        .iter()
        .map(|s| s.index.segments.len())
        .sum::<usize>()
        < 2
    {
        return None;
    }
    let mut pose = *start;
    let [px, py, pt] = xyt(prior.0);
    let mut iterations = 0;
    // The last few poses, for the cycle test, and the last step's length in σ.
    let mut recent: Vec<Vector3<f64>> = Vec::with_capacity(CYCLE + 1);
    let mut last_sigmas: Option<f64> = None;
    let mut sums = Sums::new(&prepared, report);
    let (mut step, small) = loop {
        iterations += 1;
        sums.pass(&prepared, &pose, p);
        if sums.used < 3 {
            return None;
        }
        let [tx, ty, th] = xyt(&pose);
        let off = Vector3::new(tx - px, ty - py, wrap_angle(th - pt));
        let normal = sums.h + prior.1;
        let step = solve_truncated(&normal, &(sums.g + prior.1 * off))?;
        pose = pose2(tx - step.x, ty - step.y, wrap_angle(th - step.z));
        let now = Vector3::new(tx - step.x, ty - step.y, th - step.z);
        // Lengths in standard deviations of the estimate (the normal matrix is its inverse
        // covariance for unit weight).
        let sigmas = |v: &Vector3<f64>| (v.transpose() * normal * v)[0].max(0.0).sqrt();
        let moved = step.x.hypot(step.y) + step.z.abs();
        let length = sigmas(&step);
        let to_come = last_sigmas
            .map(|last| length / last)
            .filter(|rho| *rho < 1.0)
            .map_or(f64::INFINITY, |rho| length * rho / (1.0 - rho));
        let cycled = recent[..recent.len().saturating_sub(1)]
            .iter()
            .any(|old| sigmas(&(now - old)) < p.step_sigma);
        if moved < p.tolerance || to_come < p.step_sigma || cycled || iterations >= p.max_iterations
        {
            break (step, moved < p.tolerance || length < p.step_sigma);
        }
        last_sigmas = Some(length);
        if recent.len() > CYCLE {
            recent.remove(0);
        }
        recent.push(now);
    };
    // The statistics come from the last pass where its step is negligible; after a stop on
    // a cycle, on the iteration cap or on a large step that was predicted to converge,
    // the correspondences may differ at the solution, so they get a pass of their own.
    if report && !small {
        sums.pass(&prepared, &pose, p);
        step = Vector3::zeros();
    }
    let total: usize = sides
        .iter()
        .map(|s| s.points.len().div_ceil(s.stride.max(1)))
        .sum();
    Some(Solved {
        sides: prepared,
        total,
        sums,
        step,
        pose,
        iterations,
    })
}

/// Longest cycle of poses the iteration is watched for.
const CYCLE: usize = 4;

/// Weight of one distance `d`: by `p.weighting`, times the Huber factor (1 inside k σ,
/// k σ / |d| beyond: iteratively reweighted least squares).
fn weight(
    d: f64,
    sp: &ScanPoint,
    n: &Vector2<f64>,
    beam: &Vector2<f64>,
    len: f64,
    s_max: f64,
    p: &LevelParams,
) -> f64 {
    // The range error lies along the beam; its share across the line is the cosine of the
    // incidence angle. A floor keeps grazing beams from weighing nothing.
    let along = n.dot(beam);
    let inv_var = 1.0 / (sp.var_range * along * along).max(1e-10);
    let w = match p.weighting {
        Weighting::Length => len / s_max,
        Weighting::Variance => inv_var,
    };
    let Some(k) = p.huber_k else { return w };
    // (d / σ)², so the square root is only taken beyond k σ.
    let z2 = d * d * inv_var;
    if z2 <= k * k { w } else { w * k / z2.sqrt() }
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

/// Correspondences, residuals, s0 and an honest covariance at `pose`, from the sums of
/// the pass the last `step` was solved from.
fn statistics(
    sides: &[Prepared],
    sums: &Sums,
    step: &Vector3<f64>,
    total: usize,
    pose: &Pose2,
    iterations: u32,
) -> Match {
    let Sums {
        h,
        g,
        used,
        sum_d2,
        ref per_side,
        ref per_line,
        ..
    } = *sums;
    // The residuals after the step, d − a·step: Σ w·d² less what the step removed.
    let vtpv = (sums.vtpv - 2.0 * step.dot(&g) + (step.transpose() * h * step)[0]).max(0.0);
    let redundancy = used.saturating_sub(3).max(1) as f64;
    let s0 = (vtpv / redundancy).sqrt();
    // Translation and rotation have different units: judge observability on the
    // rotation scaled by a typical range (5 m).
    let scale = rotation_scaled();
    let scaled = SymmetricEigen::new(scale * h * scale);
    let (weakest, strongest) = (scaled.eigenvalues.imin(), scaled.eigenvalues.max());
    let degenerate = scaled.eigenvalues[weakest] < 1e-4 * strongest;
    // A direction without information is left out of the inverse: the reciprocal of a
    // near-zero eigenvalue would swamp the others' precision in every later product.
    let h_inv = observed_inverse(&h);
    let empty: Vec<usize> = (0..3)
        .filter(|&k| scaled.eigenvalues[k] <= OBSERVED_RELATIVE * strongest)
        .collect();
    let direction = |k: usize| {
        let v = scale * scaled.eigenvectors.column(k);
        v / v.norm()
    };
    let unobserved = empty.contains(&weakest).then(|| direction(weakest));
    // Only the weakest direction is named; should another have no information either
    // (no match that fixes anything gets here with two), it gets a huge variance, never
    // the zero of the inverse that leaves it out.
    let unnamed: Matrix3<f64> = empty
        .iter()
        .filter(|&&k| k != weakest)
        .map(|&k| direction(k) * direction(k).transpose() * UNOBSERVED_VARIANCE)
        .sum();
    let mut line_part = Matrix3::zeros();
    for (side, lines) in sides.iter().zip(per_line) {
        for (k, m) in lines.iter().enumerate() {
            line_part += m * side.index.segments[k].covariance * m.transpose();
        }
    }
    // The a-posteriori covariance s0²·(AᵀGA)⁻¹, plus what the reference segments' own
    // errors add through the sensitivity of the solution to them.
    // Matched both ways, each scan's noise enters twice (as points, and through its
    // segments); treating the two sides as independent would count the data twice.
    // Scale by how much the second side added: ×2 for two equal sides, ×1 for one.
    let largest = per_side.iter().copied().max().unwrap_or(0).max(1);
    let reuse = used as f64 / largest as f64;
    let covariance = (h_inv * s0 * s0 + h_inv * line_part * h_inv) * reuse + unnamed;
    Match {
        pose: *pose,
        covariance: 0.5 * (covariance + covariance.transpose()),
        iterations,
        correspondences: used,
        inlier_ratio: used as f64 / total.max(1) as f64,
        rms: (sum_d2 / used.max(1) as f64).sqrt(),
        s0,
        degenerate,
        unobserved,
        carries_move: false,
    }
}

/// The error of a station's scan that its constraints share, as the covariance of the
/// station's pose from its own segments, as if matched to a perfect map of them:
/// s0²·(Σ Gᵀ·C⁻¹·G)⁻¹ over the segments of at least `min_length`, with C a segment's
/// (α, r) covariance and G how (α, r) move when the station's pose moves by ε in
/// T ∘ exp(ε) (α − ε_θ, r − n·ε_xy). s0² is the scan's own variance factor, the beams'
/// squared distances from their segments against what their σ lets expect (the matches'
/// covariances are a-posteriori too); 1 when `beams` do not tell. A direction the
/// segments do not observe (a corridor's axis) gets no variance: nothing about it is
/// shared. Returns the covariance and the number of segments used.
///
/// A constraint sees only the part of the scan that overlaps its partner, so what two
/// constraints share is the noise of the beams both use: each constraint's pose from its
/// own beams errs by H_i⁻¹, and two of them covary by X_ij = H_i⁻¹·H_ij·H_j⁻¹, H_ij the
/// information of the beams both use (a segment's information shared equally by its
/// beams). Given the beams each constraint uses (`overlaps`, by position in `beams`), the
/// covariance is the one error S per scan that fits the X_ij best, each pair weighed by
/// what its constraints observe ([`fitted_shared`]); with one constraint, its H_i⁻¹; with
/// none, the whole scan's.
pub fn shared_covariance(
    lines: &[LineSegment],
    beams: &[Beam],
    min_length: f64,
    overlaps: &[Vec<bool>],
) -> (Matrix3<f64>, u32) {
    let segments: Vec<(Matrix3<f64>, Vec<usize>)> = lines
        .iter()
        .filter(|l| l.length() >= min_length)
        .filter_map(|l| {
            let c_inv = Matrix2::from_row_slice(&l.covariance).try_inverse()?;
            let (s, c) = l.alpha.sin_cos();
            let g = nalgebra::Matrix2x3::new(0.0, 0.0, -1.0, -c, -s, 0.0);
            Some((
                g.transpose() * c_inv * g,
                segment_positions(beams, l.first_beam, l.last_beam),
            ))
        })
        .collect();
    let variance_factor = variance_factor(lines, beams, min_length).unwrap_or(1.0);
    // What the beams a constraint uses bring, a segment's information shared by its beams.
    let information_of = |uses: &[bool]| -> Matrix3<f64> {
        segments
            .iter()
            .filter(|(_, at)| !at.is_empty())
            .map(|(info, at)| {
                info * at.iter().filter(|&&b| uses.get(b) == Some(&true)).count() as f64
                    / at.len() as f64
            })
            .sum()
    };
    let covariance = match overlaps {
        [] => observed_inverse(&segments.iter().map(|(info, _)| info).sum()),
        [only] => observed_inverse(&information_of(only)),
        _ => {
            let infos: Vec<Matrix3<f64>> = overlaps.iter().map(|o| information_of(o)).collect();
            // How many constraints use each beam, n_b.
            let mut users = vec![0usize; beams.len()];
            for o in overlaps {
                for (n, _) in users.iter_mut().zip(o).filter(|(_, used)| **used) {
                    *n += 1;
                }
            }
            // Σ_{i≠j} H_ij = Σ_b n_b·(n_b − 1)·h_b.
            let mut shared_pairs = Matrix3::zeros();
            for (info, at) in &segments {
                let pairs: usize = at
                    .iter()
                    .map(|&b| users[b] * users[b].saturating_sub(1))
                    .sum();
                shared_pairs += info * pairs as f64 / at.len().max(1) as f64;
            }
            fitted_shared(&infos, &shared_pairs)
        }
    };
    let covariance = covariance * variance_factor;
    (
        0.5 * (covariance + covariance.transpose()),
        segments.len() as u32,
    )
}

/// The S that minimises Σ_{i≠j} ‖H_i^½·(S − X_ij)·H_j^½‖²: a pair's misfit whitened by
/// what its two constraints observe, so that a direction a constraint barely observes
/// (where its own covariance is large anyway) does not set what the others share. Its
/// normal equations, Σ_{i≠j} H_i·S·H_j = Σ_{i≠j} H_ij (`shared_pairs`), need no X_ij:
/// constraints on the whole scan give S = H⁻¹, on disjoint parts S = 0. Solved in the
/// scaled frame of [`observed_inverse`], directions nothing determines left at zero, and
/// a negative part (overlaps sharing less than nothing, by noise) clipped.
fn fitted_shared(infos: &[Matrix3<f64>], shared_pairs: &Matrix3<f64>) -> Matrix3<f64> {
    let scale = rotation_scaled();
    let scaled: Vec<Matrix3<f64>> = infos.iter().map(|h| scale * h * scale).collect();
    let total: Matrix3<f64> = scaled.iter().sum();
    // vec(A·S·B) = (Bᵀ ⊗ A)·vec(S); Σ_{i≠j} H_j ⊗ H_i = ΣH ⊗ ΣH − Σ H_i ⊗ H_i.
    let mut system = total.kronecker(&total);
    for h in &scaled {
        system -= h.kronecker(h);
    }
    let rhs = scale * shared_pairs * scale;
    let rhs = nalgebra::SVector::<f64, 9>::from_column_slice(rhs.as_slice());
    let solution = nalgebra::SMatrix::<f64, 9, 9>::from_column_slice(system.as_slice())
        .svd(true, true)
        .solve(&rhs, system.abs().max() * 1e-12)
        .unwrap_or_else(|_| nalgebra::SVector::zeros());
    let s = Matrix3::from_column_slice(solution.as_slice());
    let e = SymmetricEigen::new(0.5 * (s + s.transpose()));
    let clipped = e.eigenvectors
        * Matrix3::from_diagonal(&e.eigenvalues.map(|l| l.max(0.0)))
        * e.eigenvectors.transpose();
    scale * clipped * scale
}

/// Scales (x, y, θ) so that a rotation counts by its effect at a typical range (5 m), for
/// comparing it with translations.
fn rotation_scaled() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1.0 / 5.0))
}

/// The inverse of a station's pose information where it observes the pose, zero in a
/// direction it (almost) does not, judged with the rotation scaled by a typical range, as
/// the matches do.
fn observed_inverse(information: &Matrix3<f64>) -> Matrix3<f64> {
    let scale = rotation_scaled();
    scale * eigen_inverse(&(scale * information * scale), OBSERVED_RELATIVE) * scale
}

/// The variance (m², rad²) a match claims along a direction nothing observes: huge, so
/// that it is never mistaken for a measurement there.
pub(super) const UNOBSERVED_VARIANCE: f64 = 1e6;

/// Information below this share of the largest (rotation scaled) counts as none.
const OBSERVED_RELATIVE: f64 = 1e-9;

/// The inverse of a symmetric matrix through its eigenvalues, over those that are
/// positive and above `min_relative` of the largest; the others count as nothing.
pub(super) fn eigen_inverse(m: &Matrix3<f64>, min_relative: f64) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*m);
    let max = e.eigenvalues.max();
    let mut inverse = Matrix3::zeros();
    for k in 0..3 {
        let lambda = e.eigenvalues[k];
        if max > 0.0 && lambda > 0.0 && lambda > max * min_relative && lambda.is_finite() {
            let v = e.eigenvectors.column(k);
            inverse += v * v.transpose() / lambda;
        }
    }
    inverse
}

/// A scan's variance factor: its beams' squared distances from the segments (of at least
/// `min_length`) they were fitted to, against what the beams' σ lets expect, per degree of
/// freedom. `None` when the beams do not tell (no segment, or no beam beyond the two
/// each segment's parameters take).
pub fn variance_factor(lines: &[LineSegment], beams: &[Beam], min_length: f64) -> Option<f64> {
    let (mut squares, mut expected, mut points, mut used) = (0.0, 0.0, 0usize, 0usize);
    for l in lines.iter().filter(|l| l.length() >= min_length) {
        if Matrix2::from_row_slice(&l.covariance)
            .try_inverse()
            .is_none()
        {
            continue;
        }
        let (s, c) = l.alpha.sin_cos();
        let fitted = segment_positions(beams, l.first_beam, l.last_beam);
        for b in fitted.iter().map(|&k| &beams[k]) {
            let d = b.x * c + b.y * s - l.r;
            let along = b.ux * c + b.uy * s;
            squares += d * d;
            expected += b.sigma * b.sigma * along * along;
        }
        points += fitted.len();
        used += 1;
    }
    // Each segment's two parameters took two of its points' degrees of freedom.
    let dof = points.saturating_sub(2 * used);
    (dof > 0 && expected > 0.0).then(|| squares / expected * points as f64 / dof as f64)
}

/// Positions in `beams` (in scan order) of the beams a segment was fitted to, by beam
/// index; on a full-turn scan the run may wrap past the last beam.
fn segment_positions(beams: &[Beam], first: u32, last: u32) -> Vec<usize> {
    let from = beams.partition_point(|b| b.index < first);
    let to = beams.partition_point(|b| b.index <= last);
    if first <= last {
        (from..to.max(from)).collect()
    } else {
        (from..beams.len()).chain(0..to).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(alpha: f64, r: f64, sigma_alpha: f64, sigma_r: f64) -> LineSegment {
        let (s, c) = alpha.sin_cos();
        let foot = Vector2::new(c * r, s * r);
        let along = Vector2::new(-s, c);
        let (a, b) = (foot - along, foot + along);
        LineSegment {
            alpha,
            r,
            covariance: [sigma_alpha * sigma_alpha, 0.0, 0.0, sigma_r * sigma_r],
            misfit: None,
            start: Xy { x: a.x, y: a.y },
            end: Xy { x: b.x, y: b.y },
            points: 100,
            first_beam: 0,
            last_beam: 99,
        }
    }

    #[test]
    fn a_point_past_a_segment_s_end_is_not_matched_to_its_line() {
        // A wall 2 m ahead, from y = −1 to 1, seen from the origin along +x: a point on it
        // matches; one 2 mm past its end, on the line and well within d_area, is on another
        // surface (the jamb's end face) and matches nothing.
        let index = SegmentIndex::new(&[wall(0.0, 2.0, 1e-3, 1e-3)], 0.1, 0.05).unwrap();
        let beam = Vector2::new(1.0, 0.0);
        let (k, d) = index
            .nearest(&Point2::new(2.003, 0.999), &beam, 0.05)
            .unwrap();
        assert_eq!(k, 0);
        assert!((d - 0.003).abs() < 1e-12, "{d}");
        assert_eq!(index.nearest(&Point2::new(2.003, 1.002), &beam, 0.05), None);
        assert_eq!(index.nearest(&Point2::new(2.0, -1.002), &beam, 0.05), None);
    }

    #[test]
    fn a_corner_s_two_walls_fix_the_station_as_their_covariances_say() {
        // A wall across x and one across y: each fixes its own axis to its σ_r, and both
        // fix the heading to σ_α/√2.
        let (sa, sr) = (1e-3, 2e-3);
        let lines = [
            wall(0.0, 2.0, sa, sr),
            wall(std::f64::consts::FRAC_PI_2, 3.0, sa, sr),
        ];
        let (c, used) = shared_covariance(&lines, &[], 0.2, &[]);
        assert_eq!(used, 2);
        let expected = Matrix3::from_diagonal(&Vector3::new(sr * sr, sr * sr, sa * sa / 2.0));
        assert!((c - expected).abs().max() < 1e-9 * sr * sr, "{c}");
    }

    /// Ten beams on a wall (α, r), alternately `k`·σ·cos(incidence) in front and behind.
    fn beams_on(alpha: f64, r: f64, first: u32, k: f64, sigma: f64) -> Vec<Beam> {
        let (s, c) = alpha.sin_cos();
        (0..10)
            .map(|i| {
                let t = -0.5 + 0.1 * f64::from(i);
                let on = Vector2::new(c * r - s * t, s * r + c * t);
                let u = on / on.norm();
                let along = u.x * c + u.y * s;
                let d = if i % 2 == 0 { 1.0 } else { -1.0 } * k * sigma * along;
                let p = on + Vector2::new(c, s) * d;
                Beam {
                    index: first + i,
                    ux: u.x,
                    uy: u.y,
                    range: p.norm(),
                    sigma,
                    x: p.x,
                    y: p.y,
                }
            })
            .collect()
    }

    /// A corner's two walls, across x (beams 0–9) and across y (beams 10–19), σ_α 1 mrad
    /// and σ_r 2 mm, and their beams `k`·σ off them, σ = 1 cm.
    fn corner_scan(k: f64) -> ([LineSegment; 2], Vec<Beam>) {
        let (sa, sr, sigma) = (1e-3, 2e-3, 0.01);
        let mut lines = [
            wall(0.0, 2.0, sa, sr),
            wall(std::f64::consts::FRAC_PI_2, 3.0, sa, sr),
        ];
        (lines[0].first_beam, lines[0].last_beam) = (0, 9);
        (lines[1].first_beam, lines[1].last_beam) = (10, 19);
        let mut beams = beams_on(0.0, 2.0, 0, k, sigma);
        beams.extend(beams_on(std::f64::consts::FRAC_PI_2, 3.0, 10, k, sigma));
        (lines, beams)
    }

    #[test]
    fn a_scan_noisier_than_its_sigma_says_shares_more() {
        let (lines, _) = corner_scan(1.0);
        let (alone, _) = shared_covariance(&lines, &[], 0.2, &[]);
        for (k, factor) in [(1.0, 1.0), (2.0, 4.0)] {
            let (lines, beams) = corner_scan(k);
            let (c, _) = shared_covariance(&lines, &beams, 0.2, &[]);
            // Residuals of k σ give k², and the 4 fitted parameters of 20 beams 20/16.
            let expected = alone * factor * 20.0 / 16.0;
            assert!(
                (c - expected).abs().max() < 1e-9 * expected.abs().max(),
                "{c} vs {expected}"
            );
        }
    }

    #[test]
    fn constraints_share_the_noise_of_the_beams_they_both_use() {
        let (lines, beams) = corner_scan(1.0);
        let (whole, _) = shared_covariance(&lines, &beams, 0.2, &[]);
        let all = vec![true; 20];
        let (both_whole, _) = shared_covariance(&lines, &beams, 0.2, &[all.clone(), all]);
        assert!(
            (both_whole - whole).abs().max() < 1e-6 * whole.abs().max(),
            "two constraints on the whole scan share all of it: {both_whole} vs {whole}"
        );
        let first: Vec<bool> = (0..20).map(|b| b < 10).collect();
        let second: Vec<bool> = first.iter().map(|u| !u).collect();
        let (apart, _) = shared_covariance(&lines, &beams, 0.2, &[first.clone(), second]);
        assert!(
            apart.abs().max() < 1e-9 * whole.abs().max(),
            "constraints on different walls share nothing: {apart}"
        );
        // One constraint alone errs by what its own beams fix: the first wall's x and θ.
        let (one, _) = shared_covariance(&lines, &beams, 0.2, &[first]);
        assert!(
            one[(1, 1)].abs() < 1e-15,
            "the first wall says nothing of y: {one}"
        );
        assert!(
            (one[(0, 0)] - whole[(0, 0)]).abs() < 1e-6 * whole[(0, 0)],
            "{one}"
        );
    }

    #[test]
    fn a_corridor_shares_nothing_along_its_axis_and_short_pieces_count_for_nothing() {
        let (sa, sr) = (1e-3, 2e-3);
        let mut lines = vec![
            wall(0.0, 1.0, sa, sr),
            wall(std::f64::consts::PI, 1.0, sa, sr),
        ];
        let mut stub = wall(std::f64::consts::FRAC_PI_2, 5.0, sa, sr);
        stub.end = Xy {
            x: stub.start.x + 0.05,
            y: stub.start.y,
        };
        lines.push(stub);
        let (c, used) = shared_covariance(&lines, &[], 0.2, &[]);
        assert_eq!(used, 2);
        assert!(c[(1, 1)].abs() < 1e-15, "nothing along the corridor: {c}");
        assert!((c[(0, 0)] - sr * sr / 2.0).abs() < 1e-9 * sr * sr, "{c}");
    }
}
