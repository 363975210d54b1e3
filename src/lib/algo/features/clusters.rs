//! Clusters of consecutive scan points (seed 000 eq. 1), split by an adaptive breakpoint
//! detector (Borges & Aldon 2004), and the jump edges on the near side of each split.

use super::Params;
use crate::model::{JumpEdge, Scan, Xy};
use std::f64::consts::TAU;

/// One valid beam: its index, direction, range and range σ, and its point in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beam {
    pub index: u32,
    /// Unit vector along the beam (cos, sin of its bearing).
    pub ux: f64,
    pub uy: f64,
    /// Range, m.
    pub range: f64,
    /// Range standard deviation, m.
    pub sigma: f64,
    pub x: f64,
    pub y: f64,
}

/// A run of consecutive valid beams, as positions `start..start + len` (mod the number of
/// valid beams: a full-turn scan's cluster may wrap past its last beam).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cluster {
    pub start: usize,
    pub len: usize,
    /// Whether the cluster is a closed contour (a full turn with no break).
    pub closed: bool,
}

impl Cluster {
    /// The cluster's beams in scan order.
    pub fn beams(&self, all: &[Beam]) -> Vec<Beam> {
        (0..self.len)
            .map(|k| all[(self.start + k) % all.len()])
            .collect()
    }
}

/// The clusters of a scan and the jump edges between them.
pub struct Split {
    pub clusters: Vec<Cluster>,
    pub jump_edges: Vec<JumpEdge>,
}

/// The scan's valid beams, with their σ (`sigma_default` where the scan has none).
pub fn beams(scan: &Scan, sigma_default: f64) -> Vec<Beam> {
    // Beam directions by rotating the previous one (a sin_cos per beam would cost more
    // than the rest of the extractor), re-anchored every 64 beams so rounding cannot grow.
    let (ss, cs) = scan.angle_step.sin_cos();
    let (mut uy, mut ux) = (0.0, 1.0);
    let mut out = Vec::with_capacity(scan.ranges.len());
    for i in 0..scan.ranges.len() {
        if i % 64 == 0 {
            (uy, ux) = scan.bearing(i).sin_cos();
        } else {
            (ux, uy) = (ux * cs - uy * ss, ux * ss + uy * cs);
        }
        if !scan.is_valid(i) {
            continue;
        }
        let range = f64::from(scan.ranges[i]);
        out.push(Beam {
            index: i as u32,
            ux,
            uy,
            range,
            // A σ of 0 (one sweep fused) or NaN says nothing: the instrument's σ applies.
            sigma: scan
                .range_sigma
                .get(i)
                .map(|&s| f64::from(s))
                .filter(|s| *s > 0.0)
                .unwrap_or(sigma_default),
            x: range * ux,
            y: range * uy,
        });
    }
    out
}

/// Whether the scan's beams cover a full turn, so its last beam neighbours its first.
fn full_turn(scan: &Scan) -> bool {
    let step = scan.angle_step.abs();
    step > 0.0 && ((scan.ranges.len() as f64 + 0.5) * step) >= TAU
}

/// The breakpoint distance's growth with range for points `gap` beams apart: a surface
/// seen at incidence λ puts them sin Δφ / sin(λ − Δφ) · range apart; `None` when Δφ ≥ λ
/// (always a break).
fn growth(gap: usize, step: f64, lambda: f64) -> Option<f64> {
    let dphi = step * gap as f64;
    (dphi < lambda).then(|| dphi.sin() / (lambda - dphi).sin())
}

/// Whether consecutive points `a`, `b` lie on different surfaces: farther apart than a
/// surface seen at incidence λ would put them (`growth`), plus the noise.
fn is_break(a: &Beam, b: &Beam, growth: Option<f64>, params: &Params) -> bool {
    let Some(g) = growth else {
        return true;
    };
    // The nearer range is the one the formula holds for in both beam directions.
    let d_max = a.range.min(b.range) * g
        + params.breakpoint_sigma_factor * (a.sigma * a.sigma + b.sigma * b.sigma).sqrt();
    (a.x - b.x).powi(2) + (a.y - b.y).powi(2) > d_max * d_max
}

/// Splits the scan's valid `beams` into clusters and finds the jump edges.
///
/// A jump edge is the end point of a cluster whose neighbouring beam, with no beam missing
/// in between, returned from farther away: the near side of the jump stays put when the
/// trolley moves, the occluded far side does not. Next to missing returns the background
/// is unknown, so no edge is claimed there.
pub fn split(beams: &[Beam], scan: &Scan, params: &Params) -> Split {
    let m = beams.len();
    let n = scan.ranges.len();
    let step = scan.angle_step.abs();
    let cyclic = full_turn(scan) && m > 1;
    let pairs = if cyclic { m } else { m.saturating_sub(1) };
    let growth1 = growth(1, step, params.breakpoint_lambda);
    let mut jump_edges = Vec::new();
    let mut breaks = Vec::new();
    for k in 0..pairs {
        let (a, b) = (&beams[k], &beams[(k + 1) % m]);
        let gap = (b.index as usize + n - a.index as usize) % n;
        let g = if gap == 1 {
            growth1
        } else {
            growth(gap, step, params.breakpoint_lambda)
        };
        if !is_break(a, b, g, params) {
            continue;
        }
        breaks.push(k);
        if gap == 1 {
            let (near, background_after) = if a.range < b.range {
                (a, true)
            } else {
                (b, false)
            };
            jump_edges.push(JumpEdge {
                position: Xy {
                    x: near.x,
                    y: near.y,
                },
                beam: near.index,
                background_after,
            });
        }
    }
    jump_edges.sort_by_key(|e| e.beam);
    let clusters = if m == 0 {
        Vec::new()
    } else if cyclic && breaks.is_empty() {
        // A closed contour: start at the farthest point, which is a vertex of any convex
        // room seen from inside, so no wall is cut in two at the seam.
        let far = (0..m)
            .max_by(|&i, &j| beams[i].range.total_cmp(&beams[j].range))
            .unwrap_or(0);
        vec![Cluster {
            start: far,
            len: m,
            closed: true,
        }]
    } else {
        // Each cluster runs from just after one break to the next (inclusive); in a cyclic
        // scan the first one wraps past the last beam.
        let mut out = Vec::with_capacity(breaks.len() + 1);
        let mut start = if cyclic {
            (breaks[breaks.len() - 1] + 1) % m
        } else {
            0
        };
        let ends: Vec<usize> = if cyclic {
            breaks.clone()
        } else {
            breaks.iter().copied().chain([m - 1]).collect()
        };
        for end in ends {
            let len = (end + m - start) % m + 1;
            out.push(Cluster {
                start,
                len,
                closed: false,
            });
            start = (end + 1) % m;
        }
        out.sort_by_key(|c| beams[c.start].index);
        out
    };
    Split {
        clusters,
        jump_edges,
    }
}
