//! Line segments inside one cluster: split-and-merge (Nguyen et al. 2005), each line a
//! total-least-squares fit in Hessian form (α, r) whose 2×2 covariance is propagated from
//! every point's range σ along its beam (first order, as Pfister et al. 2003 and Arras &
//! Siegwart do), and neighbours merged only when their (α, r) agree by a χ² test.

use super::{Beam, Params};
use crate::algo::adjust::stats::normal_quantile;
use crate::model::{LineSegment, Xy};
use std::f64::consts::PI;
use std::sync::OnceLock;

/// A line `x cos α + y sin α = r` with the covariance of (α, r), row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub alpha: f64,
    pub r: f64,
    pub cov: [f64; 4],
}

/// A line without its covariance, with its normal `(c, s) = (cos α, sin α)` at hand.
#[derive(Debug, Clone, Copy)]
struct Line {
    alpha: f64,
    r: f64,
    c: f64,
    s: f64,
}

impl From<&Fit> for Line {
    fn from(f: &Fit) -> Self {
        let (s, c) = f.alpha.sin_cos();
        Line {
            alpha: f.alpha,
            r: f.r,
            c,
            s,
        }
    }
}

impl Line {
    /// Distance of `p` from the line, m.
    fn distance(&self, p: &Beam) -> f64 {
        (p.x * self.c + p.y * self.s - self.r).abs()
    }

    /// Whether `p` may belong to the line: within `d_line`, or within 3σ for a scanner
    /// noisier than the one `d_line` was chosen for.
    fn holds(&self, p: &Beam, d_line: f64) -> bool {
        self.distance(p) <= d_line.max(3.0 * p.sigma)
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI { w - 2.0 * PI } else { w }
}

/// The total-least-squares line through `pts` (at least three), in one pass.
fn line(pts: &[Beam]) -> Option<Line> {
    if pts.len() < 3 {
        return None;
    }
    // Sums about the first point keep the centred moments free of cancellation.
    let (x0, y0) = (pts[0].x, pts[0].y);
    let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p.x - x0, p.y - y0);
        sx += dx;
        sy += dy;
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let n = pts.len() as f64;
    let (mx, my) = (sx / n, sy / n);
    let (sxx, syy, sxy) = (sxx - sx * mx, syy - sy * my, sxy - sx * my);
    let mut alpha = 0.5 * (-2.0 * sxy).atan2(syy - sxx);
    let (mut s, mut c) = alpha.sin_cos();
    let mut r = (mx + x0) * c + (my + y0) * s;
    if r < 0.0 {
        (r, alpha, s, c) = (-r, alpha + PI, -s, -c);
    }
    Some(Line {
        alpha: wrap(alpha),
        r,
        c,
        s,
    })
}

/// The total-least-squares line through `pts` and its covariance; `None` for fewer than
/// three points or a degenerate (point-like) set.
pub fn fit(pts: &[Beam]) -> Option<Fit> {
    let Line { alpha, r, c, s } = line(pts)?;
    // The estimate zeroes the gradient g(α, r; ρ) of Σ dᵢ²/2 with dᵢ = pᵢ·n − r. By the
    // implicit function theorem dθ/dρᵢ = −H⁻¹ ∂g/∂ρᵢ, so Cov = H⁻¹ (Σ σᵢ² gᵢ gᵢᵀ) H⁻¹.
    let (mut h, mut m) = ([0.0; 3], [0.0; 3]);
    for p in pts {
        let pt = -p.x * s + p.y * c;
        let pn = p.x * c + p.y * s;
        let d = pn - r;
        h[0] += pt * pt - d * pn;
        h[1] -= pt;
        h[2] += 1.0;
        let un = p.ux * c + p.uy * s;
        let ut = -p.ux * s + p.uy * c;
        let g0 = un * pt + d * ut;
        let g1 = -un;
        let v = p.sigma * p.sigma;
        m[0] += v * g0 * g0;
        m[1] += v * g0 * g1;
        m[2] += v * g1 * g1;
    }
    let det = h[0] * h[2] - h[1] * h[1];
    if !(det.is_finite() && det > 1e-12 * h[0].abs().max(1.0) * h[2]) {
        return None;
    }
    let hi = [h[2] / det, -h[1] / det, h[0] / det];
    // Cov = Hi · M · Hi for symmetric 2×2 matrices stored as [a, b, d].
    let a0 = hi[0] * m[0] + hi[1] * m[1];
    let a1 = hi[0] * m[1] + hi[1] * m[2];
    let b0 = hi[1] * m[0] + hi[2] * m[1];
    let b1 = hi[1] * m[1] + hi[2] * m[2];
    let caa = a0 * hi[0] + a1 * hi[1];
    let car = a0 * hi[1] + a1 * hi[2];
    let crr = b0 * hi[1] + b1 * hi[2];
    Some(Fit {
        alpha,
        r,
        cov: [caa, car, car, crr],
    })
}

/// Mahalanobis distance² between two line estimates, as χ²(2) under "the same line".
pub fn chi2_between(a: &Fit, b: &Fit) -> f64 {
    let mut da = wrap(a.alpha - b.alpha);
    let mut dr = a.r - b.r;
    // Lines close to the origin may come out with opposite normals.
    if da.abs() > PI / 2.0 {
        da = wrap(da + PI);
        dr = a.r + b.r;
    }
    let c = [
        a.cov[0] + b.cov[0],
        a.cov[1] + b.cov[1],
        a.cov[3] + b.cov[3],
    ];
    let det = c[0] * c[2] - c[1] * c[1];
    if det <= 0.0 {
        return f64::INFINITY;
    }
    (c[2] * da * da - 2.0 * c[1] * da * dr + c[0] * dr * dr) / det
}

/// Chance that noise alone puts the farthest of a straight run's points beyond the split
/// threshold.
const SPLIT_ALPHA: f64 = 0.01;

/// How many σ the farthest of `n` points may lie from their line by noise alone: the
/// two-sided Šidák bound at `SPLIT_ALPHA`, at least 3. A fixed 3 σ splits a long wall at
/// its noise (a thousand points put about three beyond it), pieces that the merge then
/// has to join again. The chord through two noisy end points adds its own error, so a
/// straight run of a thousand still splits about one time in five (the test below); the
/// merge joins those.
fn noise_bound(n: usize) -> f64 {
    let bound = |n: usize| normal_quantile(1.0 - SPLIT_ALPHA / (2.0 * n.max(1) as f64)).max(3.0);
    // Tabled for the runs of one scan: the quantile costs as much as a split's pass.
    static TABLE: OnceLock<Vec<f64>> = OnceLock::new();
    let table = TABLE.get_or_init(|| (0..NOISE_TABLE).map(bound).collect());
    table.get(n).copied().unwrap_or_else(|| bound(n))
}

/// Run lengths `noise_bound` keeps in its table.
const NOISE_TABLE: usize = 4096;

/// Splits `pts[lo..=hi]` at the point farthest from the chord while that is beyond
/// `d_line`, or beyond what noise explains for that many points (`noise_bound` σ of its
/// range) where the scanner is noisier than `d_line` was chosen for; pushes the split
/// points (each the last point of one piece and the first of the next) into `cuts`.
fn split(pts: &[Beam], lo: usize, hi: usize, params: &Params, cuts: &mut Vec<usize>) {
    if hi < lo + 2 {
        return;
    }
    let (a, b) = (&pts[lo], &pts[hi]);
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len = dx.hypot(dy);
    let (mut worst, mut at) = (0.0, lo);
    for (k, p) in pts.iter().enumerate().take(hi).skip(lo + 1) {
        let d = if len > 0.0 {
            ((p.x - a.x) * dy - (p.y - a.y) * dx).abs() / len
        } else {
            (p.x - a.x).hypot(p.y - a.y)
        };
        if d > worst {
            worst = d;
            at = k;
        }
    }
    if worst > params.d_line.max(noise_bound(hi - lo - 1) * pts[at].sigma) {
        split(pts, lo, at, params, cuts);
        cuts.push(at);
        split(pts, at, hi, params, cuts);
    }
}

/// Settles the boundaries between consecutive pieces: each grows over the points between
/// them (left by pieces too short to keep) that its line holds (`Line::holds`) and nearer
/// to it than to its neighbour's, then a shared boundary moves to where the two lines are
/// equally near, so no point near a corner biases the wrong wall.
fn refine(pts: &[Beam], pieces: &mut [(usize, usize)], d_line: f64) {
    for k in 1..pieces.len() {
        let (prev, next) = (pieces[k - 1], pieces[k]);
        // The point beside a cut may lie on the other line: judge by the lines without it.
        let (Some(fa), Some(fb)) = (
            line(&pts[prev.0..prev.1 - 1]),
            line(&pts[next.0 + 1..next.1]),
        ) else {
            continue;
        };
        let nearer_a = |p: &Beam| fa.distance(p) < fb.distance(p);
        let (mut end, mut start) = (prev.1, next.0);
        while end < start && nearer_a(&pts[end]) && fa.holds(&pts[end], d_line) {
            end += 1;
        }
        while start > end && !nearer_a(&pts[start - 1]) && fb.holds(&pts[start - 1], d_line) {
            start -= 1;
        }
        if start == end {
            while end > prev.0 + 1 && !nearer_a(&pts[end - 1]) {
                end -= 1;
            }
            while end + 1 < next.1 && nearer_a(&pts[end]) {
                end += 1;
            }
            start = end;
        }
        pieces[k - 1].1 = end;
        pieces[k].0 = start;
    }
}

/// The cosine of the incidence (84°) below which a point's misfit is taken at it.
const GRAZING_COSINE: f64 = 0.1;

/// The segment over `pts`, its line `f` fitted to `fitted` (all of `pts`, or all but a
/// mixed-pixel candidate at an open end): the extent is the whole run's.
fn segment(pts: &[Beam], fitted: &[Beam], f: &Fit) -> LineSegment {
    let (s, c) = f.alpha.sin_cos();
    let project = |p: &Beam| {
        let d = p.x * c + p.y * s - f.r;
        Xy {
            x: p.x - d * c,
            y: p.y - d * s,
        }
    };
    let (first, last) = (&pts[0], &pts[pts.len() - 1]);
    // A range error moves a point along its beam, so normal to the line by its σ times
    // the cosine of the incidence; floored, since at grazing incidence the footprint
    // along the surface, not the range, spreads the points.
    let misfit = fitted
        .iter()
        .map(|p| {
            let normal_sigma = p.sigma * (p.ux * c + p.uy * s).abs().max(GRAZING_COSINE);
            ((p.x * c + p.y * s - f.r) / normal_sigma).powi(2)
        })
        .sum();
    LineSegment {
        alpha: f.alpha,
        r: f.r,
        covariance: f.cov,
        misfit: Some(misfit),
        start: project(first),
        end: project(last),
        points: fitted.len() as u32,
        first_beam: first.index,
        last_beam: last.index,
    }
}

/// The line segments of one cluster's points (in scan order). A `closed` contour starts
/// at a corner, so the points there are moved to the line across the seam they fit.
pub fn extract(pts: &[Beam], closed: bool, params: &Params) -> Vec<LineSegment> {
    let found = pieces(pts, params);
    let shift = if closed {
        seam_shift(pts, &found, params.d_line)
    } else {
        0
    };
    if shift == 0 {
        return segments(pts, &found, !closed && params.refit_ends);
    }
    let mut rotated = pts.to_vec();
    rotated.rotate_left(shift.rem_euclid(pts.len() as isize) as usize);
    segments(&rotated, &pieces(&rotated, params), false)
}

/// Fewest points an end segment's line is refitted from once its outermost point is left
/// out; a shorter one keeps its fit over all its points.
const REFIT_POINTS: usize = 6;

/// The pieces as segments. At the ends of an `open` cluster the beam next to the range
/// jump may return a mix of the near and far surfaces (a mixed pixel); one that lands
/// within the split tolerance pulls a short segment's line by more than its points'
/// scatter, so the end segments' lines are fitted without their outermost point (the
/// extent keeps it).
fn segments(pts: &[Beam], pieces: &[((usize, usize), Fit)], open: bool) -> Vec<LineSegment> {
    pieces
        .iter()
        .map(|&((a, b), f)| {
            let (from, to) = (
                a + usize::from(open && a == 0),
                b - usize::from(open && b == pts.len()),
            );
            let refit = (from, to) != (a, b) && to - from >= REFIT_POINTS;
            match refit.then(|| fit(&pts[from..to])).flatten() {
                Some(inner) => segment(&pts[a..b], &pts[from..to], &inner),
                None => segment(&pts[a..b], &pts[a..b], &f),
            }
        })
        .collect()
}

/// How far to rotate a closed contour so its seam falls between two lines: positive when
/// the first points belong to the last line, negative when the last belong to the first.
fn seam_shift(pts: &[Beam], pieces: &[((usize, usize), Fit)], d_line: f64) -> isize {
    let (Some(&((a0, _), fa)), Some(&((_, b1), fb))) = (pieces.first(), pieces.last()) else {
        return 0;
    };
    if pieces.len() < 2 || a0 != 0 || b1 != pts.len() {
        return 0;
    }
    let (fa, fb) = (Line::from(&fa), Line::from(&fb));
    let belongs =
        |p: &Beam, to: &Line, from: &Line| to.distance(p) < from.distance(p) && to.holds(p, d_line);
    let lead = pts.iter().take_while(|p| belongs(p, &fb, &fa)).count();
    if lead > 0 {
        return lead as isize;
    }
    -(pts
        .iter()
        .rev()
        .take_while(|p| belongs(p, &fa, &fb))
        .count() as isize)
}

/// Split, refine, merge: the pieces of `pts` (half-open ranges) with their lines.
fn pieces(pts: &[Beam], params: &Params) -> Vec<((usize, usize), Fit)> {
    let min = params.min_line_points.max(3);
    if pts.len() < min {
        return Vec::new();
    }
    let mut cuts = Vec::new();
    split(pts, 0, pts.len() - 1, params, &mut cuts);
    // Half-open pieces; a cut point starts the next piece until `refine` places it.
    let mut bounds = vec![0];
    bounds.extend(cuts);
    bounds.push(pts.len());
    let mut pieces: Vec<(usize, usize)> = bounds
        .windows(2)
        .map(|w| (w[0], w[1]))
        .filter(|&(a, b)| b - a >= min)
        .collect();
    // A piece that refining shrinks below the minimum is dropped, and its neighbours then
    // settle the points it leaves.
    loop {
        refine(pts, &mut pieces, params.d_line);
        let before = pieces.len();
        pieces.retain(|&(a, b)| b - a >= min);
        if pieces.len() == before {
            break;
        }
    }
    // Merge neighbours (adjacent in the cluster) that estimate the same line. The split
    // chose the pieces' end points as extremes of the noise, so the test leaves them out.
    let trimmed = |(a, b): (usize, usize)| fit(&pts[a + 1..b - 1]);
    let mut merged: Vec<((usize, usize), Option<Fit>)> = Vec::with_capacity(pieces.len());
    for piece in pieces {
        let t = trimmed(piece);
        if let Some((last, lt)) = merged.last_mut() {
            let same = match (&*lt, &t) {
                (Some(a), Some(b)) => chi2_between(a, b) < params.merge_chi2,
                _ => false,
            };
            if last.1 == piece.0 && same {
                *last = (last.0, piece.1);
                *lt = trimmed(*last);
                continue;
            }
        }
        merged.push((piece, t));
    }
    merged
        .into_iter()
        .filter_map(|((a, b), _)| fit(&pts[a..b]).map(|f| ((a, b), f)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn noise_bound_is_the_sidak_quantile_above_three_sigma() {
        // Φ⁻¹(1 − 0.01 / 2000) = 4.4172.
        assert!(
            (noise_bound(1000) - 4.4172).abs() < 1e-3,
            "{}",
            noise_bound(1000)
        );
        assert_eq!(noise_bound(2), 3.0);
        // The table and the direct quantile agree across its end.
        for n in [NOISE_TABLE - 1, NOISE_TABLE, 2 * NOISE_TABLE] {
            let direct = normal_quantile(1.0 - SPLIT_ALPHA / (2.0 * n as f64));
            assert!((noise_bound(n) - direct).abs() < 1e-12);
        }
        assert!(noise_bound(NOISE_TABLE - 1) < noise_bound(2 * NOISE_TABLE));
    }

    /// A straight run of 1000 points, σ 2 mm across it, with d_line below the noise: a
    /// fixed 3σ splits nearly every trial at its noise; the bound keeps most runs whole
    /// (the chord through two noisy end points adds its own error, so not 99 %).
    #[test]
    fn noise_alone_seldom_splits_a_straight_run() {
        let sigma = 0.002;
        let params = Params {
            d_line: 0.0,
            ..Params::default()
        };
        let noise = Normal::new(0.0, sigma).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let trials = 200;
        let mut split_runs = 0;
        for _ in 0..trials {
            let pts: Vec<Beam> = (0..1000)
                .map(|i| {
                    let (x, y) = (-3.0 + 0.006 * i as f64, 2.0 + noise.sample(&mut rng));
                    let range = x.hypot(y);
                    Beam {
                        index: i,
                        ux: x / range,
                        uy: y / range,
                        range,
                        sigma,
                        x,
                        y,
                    }
                })
                .collect();
            let mut cuts = Vec::new();
            split(&pts, 0, pts.len() - 1, &params, &mut cuts);
            split_runs += usize::from(!cuts.is_empty());
        }
        eprintln!("noise split {split_runs} of {trials} straight runs");
        assert!(
            split_runs * 2 < trials,
            "{split_runs} of {trials} runs split"
        );
    }
}
