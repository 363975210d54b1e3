//! Corners (seed 000 §3.1): where two consecutive segments of a cluster meet at an angle,
//! both long enough or well enough supported; the position is their intersection, its
//! covariance propagated from both lines' (α, r) covariances.

use super::Params;
use super::lines::wrap;
use crate::model::{Corner, LineSegment, Xy};

/// Whether a segment is long enough, or has points enough, to make a corner.
fn supports(l: &LineSegment, params: &Params) -> bool {
    l.length() >= params.corner_min_length || l.points as usize >= params.corner_min_points
}

/// The corner of lines `lines[i]` and `lines[j]` (consecutive in scan order), if they make one.
fn corner(lines: &[LineSegment], i: usize, j: usize, params: &Params) -> Option<Corner> {
    let (a, b) = (&lines[i], &lines[j]);
    // The normals' difference is the directions' difference; a line and its opposite-normal
    // twin are the same line, so fold to [0, π/2].
    let turn = wrap(b.alpha - a.alpha);
    let fold = turn.abs().min(std::f64::consts::PI - turn.abs());
    if fold < params.corner_min_angle || !supports(a, params) || !supports(b, params) {
        return None;
    }
    let (sa, ca) = a.alpha.sin_cos();
    let (sb, cb) = b.alpha.sin_cos();
    let det = ca * sb - sa * cb;
    // A⁻¹ of A = [[ca, sa], [cb, sb]].
    let inv = [sb / det, -sa / det, -cb / det, ca / det];
    let x = inv[0] * a.r + inv[1] * b.r;
    let y = inv[2] * a.r + inv[3] * b.r;
    let gap = |p: &Xy| (p.x - x).hypot(p.y - y);
    if gap(&a.end) > params.corner_max_gap || gap(&b.start) > params.corner_max_gap {
        return None;
    }
    // From A p = r: ∂p/∂(α_k, r_k) = A⁻¹ e_k [−t_k·p, 1], with t_k the line's direction.
    let mut cov = [0.0; 4];
    for (k, l, s, c) in [(0, a, sa, ca), (1, b, sb, cb)] {
        let col = [inv[k], inv[2 + k]];
        let tp = -s * x + c * y;
        let (g0, g1) = (-tp, 1.0);
        let q = &l.covariance;
        // Variance of the scalar [g0, g1]·δ(α, r).
        let v = g0 * g0 * q[0] + 2.0 * g0 * g1 * q[1] + g1 * g1 * q[3];
        cov[0] += col[0] * col[0] * v;
        cov[1] += col[0] * col[1] * v;
        cov[3] += col[1] * col[1] * v;
    }
    cov[2] = cov[1];
    let direction = |l: &LineSegment| (l.end.y - l.start.y).atan2(l.end.x - l.start.x);
    Some(Corner {
        position: Xy { x, y },
        covariance: cov,
        direction_prev: direction(a),
        direction_next: direction(b),
        line_prev: i as u32,
        line_next: j as u32,
    })
}

/// The corners between consecutive lines `lines[first..]` of one cluster; a closed
/// contour also closes from its last line to its first.
pub fn between(lines: &[LineSegment], first: usize, closed: bool, params: &Params) -> Vec<Corner> {
    let n = lines.len();
    let mut out: Vec<Corner> = (first..n.saturating_sub(1))
        .filter_map(|i| corner(lines, i, i + 1, params))
        .collect();
    if closed && n >= first + 3 {
        out.extend(corner(lines, n - 1, first, params));
    }
    out
}
