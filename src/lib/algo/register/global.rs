//! Registration without a usable prior: correlative scan matching (Olson 2009) searched by
//! multi-resolution branch-and-bound (Hess et al. 2016, Cartographer §V).
//!
//! The reference scan's points and the segments fitted to them are rasterised into a
//! likelihood grid (each a Gaussian of σ `blur_m` in the distance to it); grid `h` of the
//! pyramid holds, in each cell, the maximum of the finest grid over the 2ʰ × 2ʰ cells
//! starting there, so the score of a 2ʰ-cell block of translations at one rotation is
//! bounded from above by one lookup per point. The search
//! scores the coarsest blocks of every rotation, then descends best first, pruning every
//! block whose bound does not beat the best pose found so far: the result is the exact
//! maximum of the score over the discretised window, not a local optimum.
//!
//! A second search over the same tree, excluding the best pose's neighbourhood, gives the
//! runner-up, searched only as far down as the margin that decides: a pair whose best is
//! not clearly above it (a symmetric room, a corridor) is reported ambiguous rather than
//! guessed.

use crate::model::{LineSegment, Pose2, pose2, wrap_angle, xyt};
use nalgebra::{Point2, Vector2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};

/// Parameters of the correlative search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GlobalParams {
    /// Half-width of the square window of translations around the centre, m.
    pub window_m: f64,
    /// Half-width of the window of rotations around the centre's heading, rad; π or more
    /// searches the full circle.
    pub angular_window_rad: f64,
    /// Cell size of the finest grid, m: the translation step of the search.
    pub resolution_m: f64,
    /// Rotation step, rad; `None`: the angle that moves the new scan's farthest scored
    /// point by one cell (Hess et al. eq. 7), at least `min_angular_step_rad`.
    pub angular_step_rad: Option<f64>,
    /// Floor of the automatic rotation step, rad: far outliers must not make it tiny.
    pub min_angular_step_rad: f64,
    /// σ of the Gaussian each reference point is spread by, m; `None`: the resolution
    /// (the range noise of any scanner we support is smaller than a cell).
    pub blur_m: Option<f64>,
    /// Number of coarser grids above the finest, each doubling the block width.
    pub depth: u32,
    /// Side of the voxels the new scan is thinned by before scoring, m.
    pub voxel_m: f64,
    /// At most this many of the new scan's (thinned) points are scored; evenly spaced.
    pub max_points: usize,
    /// What a new point costs where the reference scan's beams passed through (space seen
    /// free), in units of a perfect hit: negative evidence, which keeps a pose from laying
    /// the new scan's walls across the reference's open floor.
    pub free_penalty: f64,
    /// Lowest score accepted (mean over the scored points of the hit likelihood, less the
    /// free-space penalty; at most 1).
    pub min_score: f64,
    /// The match is ambiguous unless the best beats the runner-up by this many times
    /// √points worth of points (points × score difference): evidence grows with the
    /// points, so a margin in points, not a ratio, says whether the scene tells the two
    /// apart, and the chance agreement of two poses' sums of n per-point values grows
    /// like √n, so a 3600-beam scan needs a larger margin than a 180-beam one.
    pub min_margin: f64,
    /// At most this many distinct poses are reported: the best and its alternatives.
    pub candidates: usize,
    /// The runner-up is the best pose farther than this from the best in translation, m …
    pub distinct_m: f64,
    /// … or farther than this in rotation, rad.
    pub distinct_rad: f64,
}

/// The widest window searched, m: the search grows with its area, and a trolley or robot
/// between two stops of one survey is not farther apart than this.
pub const MAX_WINDOW_M: f64 = 50.0;

impl GlobalParams {
    /// Refuses parameters the search cannot honour (infinite or empty windows, sizes that
    /// overflow its integer grid and scores), naming the parameter.
    pub fn check(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "global search: {name} = {v} must be finite and positive"
                ))
            }
        };
        positive("window", self.window_m)?;
        if self.window_m > MAX_WINDOW_M {
            return Err(format!(
                "global search: window = {} m is wider than {MAX_WINDOW_M} m",
                self.window_m
            ));
        }
        positive("window angle", self.angular_window_rad)?;
        positive("resolution", self.resolution_m)?;
        positive("voxel", self.voxel_m)?;
        positive("min angular step", self.min_angular_step_rad)?;
        if let Some(step) = self.angular_step_rad {
            positive("angular step", step)?;
        }
        if let Some(blur) = self.blur_m {
            positive("blur", blur)?;
        }
        // Scores are summed in u32 at u16 scale per point, blocks are 2^depth cells in i32.
        if self.max_points == 0 || self.max_points > usize::from(u16::MAX) {
            return Err(format!(
                "global search: max points = {} must be 1 … {}",
                self.max_points,
                u16::MAX
            ));
        }
        if self.depth > 16 {
            return Err(format!(
                "global search: depth = {} must be at most 16",
                self.depth
            ));
        }
        if !(self.free_penalty.is_finite() && self.free_penalty >= 0.0) {
            return Err(format!(
                "global search: free penalty = {} must be finite and not negative",
                self.free_penalty
            ));
        }
        Ok(())
    }
}

impl Default for GlobalParams {
    fn default() -> Self {
        GlobalParams {
            window_m: 5.0,
            angular_window_rad: PI,
            resolution_m: 0.1,
            angular_step_rad: None,
            min_angular_step_rad: 0.2f64.to_radians(),
            blur_m: None,
            depth: 6,
            voxel_m: 0.1,
            max_points: 400,
            free_penalty: 2.0,
            min_score: 0.15,
            min_margin: 1.1,
            candidates: 4,
            distinct_m: 0.3,
            distinct_rad: 5f64.to_radians(),
        }
    }
}

/// The best pose of the window and how clearly it wins.
#[derive(Debug)]
pub struct GlobalMatch {
    /// Maps the new scan's frame into the reference's; on the search grid (one cell, one
    /// rotation step), to be refined by point-to-line matching.
    pub pose: Pose2,
    /// Mean over the scored points of the hit likelihood less the free-space penalty at
    /// `pose`, at most 1.
    pub score: f64,
    /// Best score of a pose farther than `distinct_m` or `distinct_rad` from `pose`; when
    /// none reaches `score − min_margin / √points`, that bound.
    pub runner_up: f64,
    /// That pose, when one reaches the bound.
    pub runner_up_pose: Option<Pose2>,
    /// A distinct pose (`runner_up_pose`) comes within `min_margin · √points` points'
    /// worth of score of the best: the scene does not tell the two apart.
    pub ambiguous: bool,
    /// Distinct poses after the best (the runner-up first where it is one), best first,
    /// scoring at least `min_score`: up to `candidates − 1`, each searched only when
    /// asked for (most pairs need none).
    pub alternatives: Alternatives,
    /// Number of the new scan's points scored.
    pub points: usize,
    /// Number of rotations searched.
    pub rotations: usize,
}

/// Where the search looks: translations of the new scan's origin in a rectangle of the
/// reference's frame, rotations in a set of intervals.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Lower and upper corners of the translations, m.
    pub lo: Vector2<f64>,
    pub hi: Vector2<f64>,
    /// Rotation intervals as (centre, half-width), rad; a half-width of π or more is the
    /// full turn.
    pub rotations: Vec<(f64, f64)>,
}

impl Window {
    /// The square of half-width `window_m` around `center`'s position and the rotations
    /// within `angular_window_rad` of its heading.
    pub fn around(center: &Pose2, p: &GlobalParams) -> Window {
        let [x, y, t] = xyt(center);
        let half = Vector2::repeat(p.window_m);
        Window {
            lo: Vector2::new(x, y) - half,
            hi: Vector2::new(x, y) + half,
            rotations: vec![(t, p.angular_window_rad)],
        }
    }

    /// The rotations searched at `step`, each interval sampled on its own grid about its
    /// centre, in increasing order with near-duplicates (closer than half a step) dropped.
    fn angles(&self, step: f64) -> Vec<f64> {
        let mut angles: Vec<f64> = Vec::new();
        for &(centre, half) in &self.rotations {
            if half >= PI {
                let n = (TAU / step).ceil() as usize;
                angles.extend((0..n).map(|k| wrap_angle(centre + TAU * k as f64 / n as f64)));
            } else {
                let n = (half / step).ceil() as i64;
                angles.extend((-n..=n).map(|k| wrap_angle(centre + k as f64 * step)));
            }
        }
        angles.sort_by(f64::total_cmp);
        let mut kept: Vec<f64> = Vec::with_capacity(angles.len());
        for a in angles {
            if kept.last().is_none_or(|&b| a - b >= 0.5 * step) {
                kept.push(a);
            }
        }
        // The circle closes: the last may duplicate the first.
        if kept.len() > 1 && kept[0] + TAU - kept[kept.len() - 1] < 0.5 * step {
            kept.pop();
        }
        kept
    }
}

/// Full scale of a grid cell's value.
const FULL: f64 = u16::MAX as f64;

/// The value pyramid of the reference scan. A cell's value v ∈ [−penalty, 1] (the hit
/// likelihood, 0 where nothing is known, −penalty where the reference saw free space) is
/// stored as (v + penalty) / (1 + penalty) at full scale: monotone, so max-pooling the
/// stored values still bounds the score from above.
struct Pyramid {
    /// Position of cell (0, 0)'s centre, m.
    origin: Vector2<f64>,
    resolution: f64,
    width: i32,
    height: i32,
    /// `levels[h][y·width + x]`: max of the finest grid over cells x‥x+2ʰ, y‥y+2ʰ.
    levels: Vec<Vec<u16>>,
    penalty: f64,
}

/// The grid over the points, the segments and the sensor's origin with `margin` cells
/// around: its origin, width and height.
fn extent(
    reference: &[Point2<f64>],
    segments: &[[Point2<f64>; 2]],
    resolution: f64,
    margin: i32,
) -> (Vector2<f64>, i32, i32) {
    let (mut lo, mut hi) = (Vector2::zeros(), Vector2::zeros());
    for p in reference.iter().chain(segments.iter().flatten()) {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    let origin = lo - Vector2::repeat(f64::from(margin) * resolution);
    let width = ((hi.x - lo.x) / resolution).ceil() as i32 + 1 + 2 * margin;
    let height = ((hi.y - lo.y) / resolution).ceil() as i32 + 1 + 2 * margin;
    (origin, width, height)
}

/// The next level of a max pyramid: each cell the max of `prev` over the cells `s` and
/// less to its right and above it (`unknown` beyond the grid), rows first.
fn coarser(prev: &[u16], width: i32, height: i32, s: i32, unknown: u16) -> Vec<u16> {
    let at = |g: &[u16], x: i32, y: i32| {
        if x < width && y < height {
            g[(y * width + x) as usize]
        } else {
            unknown
        }
    };
    let mut rows = vec![0u16; prev.len()];
    for y in 0..height {
        for x in 0..width {
            rows[(y * width + x) as usize] = at(prev, x, y).max(at(prev, x + s, y));
        }
    }
    let mut next = vec![0u16; prev.len()];
    for y in 0..height {
        for x in 0..width {
            next[(y * width + x) as usize] = at(&rows, x, y).max(at(&rows, x, y + s));
        }
    }
    next
}

/// The stored value of a cell's value `v` ∈ [−`penalty`, 1].
fn stored(v: f64, penalty: f64) -> u16 {
    (FULL * (v + penalty) / (1.0 + penalty)).round() as u16
}

impl Pyramid {
    /// `reference` and `segments` are in its sensor's frame: the beams start at the origin.
    fn new(
        reference: &[Point2<f64>],
        segments: &[[Point2<f64>; 2]],
        resolution: f64,
        blur: f64,
        depth: u32,
        penalty: f64,
    ) -> Self {
        let reach = (3.0 * blur / resolution).ceil() as i32;
        // Blocks start up to 2^depth − 1 cells below a point and still see it.
        let margin = (1 << depth) + reach + 1;
        let (origin, width, height) = extent(reference, segments, resolution, margin);
        let store = |v: f64| stored(v, penalty);
        let unknown = store(0.0);
        let mut base = vec![unknown; (width * height) as usize];
        let cell = |q: Vector2<f64>| {
            let c = (q - origin) / resolution;
            (c.y.round() as i32 * width + c.x.round() as i32) as usize
        };
        // Free up to the hit's neighbourhood; the hits below then overwrite what they reach.
        for p in reference.iter().filter(|p| p.coords.norm() > 3.0 * blur) {
            let free = p.coords.norm() - 3.0 * blur;
            let steps = (free / resolution).floor().max(0.0) as usize;
            let dir = p.coords.normalize() * resolution;
            for k in 0..=steps {
                base[cell(dir * k as f64)] = 0;
            }
        }
        let inv = 1.0 / (2.0 * blur * blur);
        // Each cell near a sample takes the likelihood of its distance to the segment the
        // sample lies on (a point is a segment of length zero).
        let mut spread = |a: Vector2<f64>, b: Vector2<f64>, along: Vector2<f64>| {
            let ab = b - a;
            let len2 = ab.norm_squared();
            let c = (along - origin) / resolution;
            let (cx, cy) = (c.x.round() as i32, c.y.round() as i32);
            for y in cy - reach..=cy + reach {
                for x in cx - reach..=cx + reach {
                    let q = origin + Vector2::new(f64::from(x), f64::from(y)) * resolution;
                    let t = if len2 > 0.0 {
                        ((q - a).dot(&ab) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let d = q - (a + ab * t);
                    let v = store((-d.norm_squared() * inv).exp());
                    let cell = &mut base[(y * width + x) as usize];
                    *cell = (*cell).max(v);
                }
            }
        };
        for p in reference {
            spread(p.coords, p.coords, p.coords);
        }
        for [a, b] in segments {
            let steps = ((b - a).norm() / resolution).ceil() as usize;
            for k in 0..=steps {
                let along = a.coords + (b - a) * (k as f64 / steps.max(1) as f64);
                spread(a.coords, b.coords, along);
            }
        }
        let mut levels = vec![base];
        for h in 1..=depth {
            let next = coarser(
                &levels[h as usize - 1],
                width,
                height,
                1 << (h - 1),
                unknown,
            );
            levels.push(next);
        }
        Pyramid {
            origin,
            resolution,
            width,
            height,
            levels,
            penalty,
        }
    }

    /// A sum of stored values over `n` points as a score, and back.
    fn score_of(&self, sum: u32, n: usize) -> f64 {
        (f64::from(sum) / FULL * (1.0 + self.penalty) - n as f64 * self.penalty) / n as f64
    }

    fn sum_of(&self, score: f64, n: usize) -> u32 {
        ((score + self.penalty) / (1.0 + self.penalty) * FULL * n as f64).ceil() as u32
    }

    /// The cell holding `p`.
    fn cell(&self, p: &Vector2<f64>) -> (i32, i32) {
        let c = (p - self.origin) / self.resolution;
        (c.x.round() as i32, c.y.round() as i32)
    }

    /// The stored value at `level` of cell (`x`, `y`). A cell beyond the grid reads its
    /// nearest border cell, which holds the unknown value at every level (the margin is
    /// wider than the coarsest block): the value it would have, without a branch.
    fn value(&self, g: &[u16], x: i32, y: i32) -> u16 {
        let (x, y) = (x.clamp(0, self.width - 1), y.clamp(0, self.height - 1));
        g[(y * self.width + x) as usize]
    }

    /// Upper bound (exact at level 0) of the summed stored values of `cells` shifted by any
    /// offset of the block starting at (`dx`, `dy`) at `level`.
    fn score(&self, cells: &[(i32, i32)], dx: i32, dy: i32, level: u32) -> u32 {
        let g = &self.levels[level as usize];
        cells
            .iter()
            .map(|&(x, y)| u32::from(self.value(g, x + dx, y + dy)))
            .sum()
    }

    /// [`Pyramid::score`] with its terms summed over each run of [`RUN`] points into `runs`.
    fn runs(&self, cells: &[(i32, i32)], dx: i32, dy: i32, level: u32, runs: &mut [u32]) -> u32 {
        let g = &self.levels[level as usize];
        for (r, c) in runs.iter_mut().zip(cells.chunks(RUN)) {
            *r = c
                .iter()
                .map(|&(x, y)| u32::from(self.value(g, x + dx, y + dy)))
                .sum();
        }
        runs.iter().sum()
    }

    /// [`Pyramid::runs`] of a block inside the block whose runs are `outer` (so each term is
    /// at most the outer one) and sum to `outer_sum`: stops as soon as the sum cannot exceed
    /// `floor`, since the points not yet read add at most their outer terms. `None` for such
    /// a block.
    #[allow(clippy::too_many_arguments)]
    fn runs_above(
        &self,
        cells: &[(i32, i32)],
        (dx, dy): (i32, i32),
        level: u32,
        (outer, outer_sum): (&[u32], u32),
        floor: u32,
        runs: &mut [u32],
    ) -> Option<u32> {
        let g = &self.levels[level as usize];
        let (mut sum, mut outer_left) = (0, outer_sum);
        for ((r, c), o) in runs.iter_mut().zip(cells.chunks(RUN)).zip(outer) {
            if sum + outer_left <= floor {
                return None;
            }
            *r = c
                .iter()
                .map(|&(x, y)| u32::from(self.value(g, x + dx, y + dy)))
                .sum();
            sum += *r;
            outer_left -= o;
        }
        (sum > floor).then_some(sum)
    }
}

/// Points read between two tests of a block's bound in [`Pyramid::runs_above`].
const RUN: usize = 32;

/// A block of 2^level × 2^level translations (offsets in cells) at one rotation.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    rotation: u32,
    dx: i32,
    dy: i32,
    score: u32,
    /// Where its runs are kept among its siblings' (a root's are not kept).
    slot: u8,
}

/// A candidate whose runs are not kept.
const NO_SLOT: u8 = u8::MAX;

/// The region around the best pose the runner-up must lie outside of.
struct Exclusion {
    rotation: f64,
    dx: i32,
    dy: i32,
    cells: f64,
    angle: f64,
}

impl Exclusion {
    /// Whether every translation of the block lies in the excluded region.
    fn covers(&self, angle: f64, dx: i32, dy: i32, width: i32) -> bool {
        if wrap_angle(angle - self.rotation).abs() > self.angle {
            return false;
        }
        let far = |a: i32, b: i32| f64::from((a - b).abs().max((a + width - 1 - b).abs()));
        far(dx, self.dx).hypot(far(dy, self.dy)) <= self.cells
    }
}

/// The search tree: rotations, the new scan's cells per rotation, the window.
struct Search {
    pyramid: Pyramid,
    angles: Vec<f64>,
    /// The new scan's points at each rotation, moved to the window's lower corner, as cells.
    cells: Vec<Vec<(i32, i32)>>,
    /// The window's lower corner (offset 0, 0), m.
    corner: Vector2<f64>,
    /// Offsets of the translation window from its lower corner, cells: 0 ..= this.
    extent: (i32, i32),
    /// Level of the coarsest blocks.
    depth: u32,
    /// The coarsest blocks of every rotation, best first.
    roots: Vec<Candidate>,
    /// Number of the new scan's points scored.
    points: usize,
}

/// What one pass of [`Search::descend_near`] has found so far: the best leaf, and every leaf
/// that may still turn out to be within the runner-up's margin of it, in the order visited.
#[derive(Default)]
struct Contenders {
    best: Option<Candidate>,
    near: Vec<Candidate>,
}

impl Search {
    /// The blocks of the coarsest level over every rotation, best first.
    fn scored_roots(&self) -> Vec<Candidate> {
        let depth = self.depth;
        let step = 1 << depth;
        let xs: Vec<i32> = (0..=self.extent.0).step_by(step as usize).collect();
        let ys: Vec<i32> = (0..=self.extent.1).step_by(step as usize).collect();
        let mut roots: Vec<Candidate> = (0..self.angles.len())
            .into_par_iter()
            .flat_map_iter(|r| {
                let xs = &xs;
                ys.iter().flat_map(move |&dy| {
                    xs.iter().map(move |&dx| Candidate {
                        rotation: r as u32,
                        dx,
                        dy,
                        score: self.pyramid.score(&self.cells[r], dx, dy, depth),
                        slot: NO_SLOT,
                    })
                })
            })
            .collect();
        // Stable: equal scores keep (rotation, dy, dx) order, so the result is deterministic.
        roots.sort_by_key(|c| std::cmp::Reverse(c.score));
        roots
    }

    /// The children of block `c` at `level` scoring more than `floor`, best first (stable,
    /// so ties keep the order of their offsets), their runs in `runs[level − 1]`.
    /// `runs[level]` holds the runs of `c`'s siblings, by slot; `c`'s own are computed here
    /// when it has none (a root).
    fn children(
        &self,
        c: &Candidate,
        level: u32,
        floor: u32,
        runs: &mut [Vec<u32>],
    ) -> Vec<Candidate> {
        let k = self.points.div_ceil(RUN);
        let half = 1 << (level - 1);
        let cells = &self.cells[c.rotation as usize];
        let (below, at) = runs.split_at_mut(level as usize);
        let outer = &mut at[0];
        let outer: &[u32] = if c.slot == NO_SLOT {
            outer.resize(k, 0);
            self.pyramid.runs(cells, c.dx, c.dy, level, outer);
            outer
        } else {
            &outer[usize::from(c.slot) * k..][..k]
        };
        let into = &mut below[level as usize - 1];
        into.resize(4 * k, 0);
        let mut children = Vec::with_capacity(4);
        for (slot, (ox, oy)) in [(0, 0), (half, 0), (0, half), (half, half)]
            .into_iter()
            .enumerate()
        {
            let (dx, dy) = (c.dx + ox, c.dy + oy);
            if dx > self.extent.0 || dy > self.extent.1 {
                continue;
            }
            let held = &mut into[slot * k..][..k];
            let found =
                self.pyramid
                    .runs_above(cells, (dx, dy), level - 1, (outer, c.score), floor, held);
            if let Some(score) = found {
                children.push(Candidate {
                    rotation: c.rotation,
                    dx,
                    dy,
                    score,
                    slot: slot as u8,
                });
            }
        }
        children.sort_by_key(|c| std::cmp::Reverse(c.score));
        children
    }

    /// Best-first descent below `candidates` (at `level`, sorted best first): the best
    /// leaf scoring more than `floor` outside every region of `exclude`.
    fn descend(
        &self,
        candidates: &[Candidate],
        level: u32,
        mut floor: u32,
        exclude: &[Exclusion],
        runs: &mut [Vec<u32>],
    ) -> Option<Candidate> {
        let mut best = None;
        for c in candidates {
            if c.score <= floor {
                break;
            }
            let angle = self.angles[c.rotation as usize];
            if exclude
                .iter()
                .any(|e| e.covers(angle, c.dx, c.dy, 1 << level))
            {
                continue;
            }
            if level == 0 {
                best = Some(*c);
                floor = c.score;
                continue;
            }
            let children = self.children(c, level, floor, runs);
            if let Some(b) = self.descend(&children, level - 1, floor, exclude, runs) {
                floor = b.score;
                best = Some(b);
            }
        }
        best
    }

    /// The same descent as [`Search::descend`] with no exclusion, pruning instead at
    /// `margin_floor(best so far)` so that every leaf the runner-up search would accept is
    /// visited too and kept in `found.near`. One pass then answers both questions: the
    /// tree is walked in the same order, so the best and the runner-up are the leaves the
    /// two separate searches would return.
    fn descend_near(
        &self,
        candidates: &[Candidate],
        level: u32,
        floor: u32,
        margin_floor: &dyn Fn(u32) -> u32,
        found: &mut Contenders,
        runs: &mut [Vec<u32>],
    ) {
        // The runner-up's floor follows the final best, which is above `floor` and at least
        // the best so far: pruning below the floor of that bound loses no runner-up, and
        // below the best so far no better best.
        let prune = |found: &Contenders| {
            let accept = found.best.map_or(floor, |b| b.score);
            accept.min(margin_floor(accept.max(floor + 1)))
        };
        for c in candidates {
            if c.score <= prune(found) {
                break;
            }
            if level == 0 {
                found.near.push(*c);
                if c.score > found.best.map_or(floor, |b| b.score) {
                    found.best = Some(*c);
                    let keep = margin_floor(c.score);
                    found.near.retain(|n| n.score > keep);
                }
                continue;
            }
            let children = self.children(c, level, prune(found), runs);
            self.descend_near(&children, level - 1, floor, margin_floor, found, runs);
        }
    }

    /// Of the leaves `near` (in the order visited), the highest scoring more than `floor`
    /// outside `exclusion`, the first of equals: the leaf the runner-up search's best-first
    /// walk would return.
    fn runner_up(
        &self,
        near: &[Candidate],
        exclusion: &Exclusion,
        floor: u32,
    ) -> Option<Candidate> {
        near.iter()
            .filter(|c| c.score > floor)
            .filter(|c| !exclusion.covers(self.angles[c.rotation as usize], c.dx, c.dy, 1))
            .fold(None, |top: Option<&Candidate>, c| match top {
                Some(t) if t.score >= c.score => Some(t),
                _ => Some(c),
            })
            .copied()
    }

    /// Room for the runs of one block's children at each level, filled as a descent goes.
    fn scratch(&self) -> Vec<Vec<u32>> {
        vec![Vec::new(); self.depth as usize + 1]
    }

    /// The floor a runner-up must clear to make `best` ambiguous: `min_margin` times √points
    /// worth of points below it.
    fn margin_floor(&self, best: u32, min_margin: f64) -> u32 {
        let n = self.points;
        let margin = min_margin * (n as f64).sqrt() / n as f64;
        let threshold = self.pyramid.score_of(best, n) - margin;
        self.pyramid.sum_of(threshold, n).saturating_sub(1)
    }

    /// The region around leaf `c` that a distinct pose lies outside of.
    fn exclusion(&self, c: &Candidate, cells: f64, angle: f64) -> Exclusion {
        Exclusion {
            rotation: self.angles[c.rotation as usize],
            dx: c.dx,
            dy: c.dy,
            cells,
            angle,
        }
    }

    /// The pose of leaf `c`.
    fn pose_of(&self, c: &Candidate) -> Pose2 {
        let res = self.pyramid.resolution;
        pose2(
            self.corner.x + f64::from(c.dx) * res,
            self.corner.y + f64::from(c.dy) * res,
            self.angles[c.rotation as usize],
        )
    }

    /// The mean score of leaf `c`.
    fn score_of(&self, c: &Candidate) -> f64 {
        self.pyramid.score_of(c.score, self.points)
    }
}

/// The distinct poses of a pair after its best, searched one at a time as they are asked
/// for: each is the best leaf scoring above `min_score` outside the neighbourhoods of all
/// found before it.
pub struct Alternatives {
    search: Search,
    excluded: Vec<Exclusion>,
    floor: u32,
    /// The runner-up, found with the best: the first alternative, where there is one.
    runner_up: Option<Candidate>,
    /// How many more may be given.
    left: usize,
    distinct_cells: f64,
    distinct_rad: f64,
}

impl Alternatives {
    fn exclude(&mut self, c: &Candidate) {
        let e = self
            .search
            .exclusion(c, self.distinct_cells, self.distinct_rad);
        self.excluded.push(e);
    }
}

impl Iterator for Alternatives {
    type Item = (Pose2, f64);

    fn next(&mut self) -> Option<(Pose2, f64)> {
        if self.left == 0 {
            return None;
        }
        let s = &self.search;
        let found = self.runner_up.take().or_else(|| {
            let mut runs = s.scratch();
            s.descend(&s.roots, s.depth, self.floor, &self.excluded, &mut runs)
        });
        let Some(c) = found else {
            self.left = 0;
            return None;
        };
        self.left -= 1;
        self.exclude(&c);
        Some((self.search.pose_of(&c), self.search.score_of(&c)))
    }
}

impl std::fmt::Debug for Alternatives {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Alternatives")
            .field("excluded", &self.excluded.len())
            .field("left", &self.left)
            .finish()
    }
}

/// The new scan's points thinned to one (the centroid) per voxel, then to at most `max`
/// evenly spaced; in voxel order, so the result does not depend on the input order.
pub fn thin(points: &[Point2<f64>], voxel: f64, max: usize) -> Vec<Point2<f64>> {
    let mut voxels: BTreeMap<(i64, i64), (Vector2<f64>, f64)> = BTreeMap::new();
    for p in points.iter().filter(|p| p.x.is_finite() && p.y.is_finite()) {
        let key = ((p.x / voxel).floor() as i64, (p.y / voxel).floor() as i64);
        let e = voxels.entry(key).or_insert((Vector2::zeros(), 0.0));
        e.0 += p.coords;
        e.1 += 1.0;
    }
    let all: Vec<Point2<f64>> = voxels.values().map(|(s, n)| Point2::from(s / *n)).collect();
    if all.len() <= max {
        return all;
    }
    (0..max).map(|k| all[k * all.len() / max]).collect()
}

/// The search over `window` of `points` against `reference` and its lines: the pyramid,
/// the rotations and the scored roots. `None` when either scan is empty or no rotation is
/// searched.
fn search_tree(
    reference: &[Point2<f64>],
    reference_lines: &[LineSegment],
    points: &[Point2<f64>],
    window: &Window,
    p: &GlobalParams,
) -> Option<Search> {
    let reference: Vec<Point2<f64>> = reference
        .iter()
        .filter(|q| q.x.is_finite() && q.y.is_finite())
        .copied()
        .collect();
    let points = thin(points, p.voxel_m, p.max_points);
    if reference.is_empty() || points.is_empty() {
        return None;
    }
    let res = p.resolution_m;
    let segments: Vec<[Point2<f64>; 2]> = reference_lines
        .iter()
        .map(|l| {
            [
                Point2::new(l.start.x, l.start.y),
                Point2::new(l.end.x, l.end.y),
            ]
        })
        .filter(|[a, b]| {
            a.coords
                .iter()
                .chain(b.coords.iter())
                .all(|v| v.is_finite())
        })
        .collect();
    let pyramid = Pyramid::new(
        &reference,
        &segments,
        res,
        p.blur_m.unwrap_or(res),
        p.depth,
        p.free_penalty,
    );
    let reach = points.iter().map(|q| q.coords.norm()).fold(0.0, f64::max);
    let step = p
        .angular_step_rad
        .unwrap_or_else(|| (res / reach.max(res)).max(p.min_angular_step_rad));
    let angles = window.angles(step);
    if angles.is_empty() {
        return None;
    }
    let corner = window.lo;
    let cells: Vec<Vec<(i32, i32)>> = angles
        .par_iter()
        .map(|&a| {
            let r = nalgebra::Rotation2::new(a);
            let mut cells: Vec<(i32, i32)> = points
                .iter()
                .map(|q| pyramid.cell(&(r * q.coords + corner)))
                .collect();
            // In the grid's memory order, so that a score walks its rows forwards (a sum:
            // the order changes nothing else).
            cells.sort_unstable_by_key(|&(x, y)| (y, x));
            cells
        })
        .collect();
    let span = (window.hi - window.lo).sup(&Vector2::zeros());
    let n = points.len();
    let mut search = Search {
        pyramid,
        angles,
        cells,
        corner,
        extent: ((span.x / res).ceil() as i32, (span.y / res).ceil() as i32),
        depth: p.depth,
        roots: Vec::new(),
        points: n,
    };
    search.roots = search.scored_roots();
    Some(search)
}

/// The pose within the window around `center` that best lays `points` (the new scan, its
/// own frame) onto `reference` (the reference scan, its frame) and the line segments
/// fitted to it, with its runner-up. `None` when either scan is empty or no pose reaches
/// `min_score`.
///
/// The segments matter where the reference's beams sample a surface sparsely (a wall seen
/// at a grazing angle, a scanner of 1° steps): between its points, a blob per point scores
/// the new scan's points on that wall as misses unless they fall on the same spots, which
/// only the reference's own viewpoint gives — a bias towards no motion that slides matches
/// along corridors.
pub fn global_match(
    reference: &[Point2<f64>],
    reference_lines: &[LineSegment],
    points: &[Point2<f64>],
    window: &Window,
    p: &GlobalParams,
) -> Option<GlobalMatch> {
    let search = search_tree(reference, reference_lines, points, window, p)?;
    let (res, n) = (p.resolution_m, search.points);
    let floor = search.pyramid.sum_of(p.min_score, n).saturating_sub(1);
    // Ambiguity asks whether a distinct pose comes within the margin of the best, so the
    // runner-up is searched down to that and no further, below `min_score` if need be: a
    // best that barely clears `min_score` is not ambiguous merely because nothing else does.
    let margin_floor = |best: u32| search.margin_floor(best, p.min_margin);
    let mut found = Contenders::default();
    let mut runs = search.scratch();
    search.descend_near(
        &search.roots,
        p.depth,
        floor,
        &margin_floor,
        &mut found,
        &mut runs,
    );
    let best = found.best?;
    let exclusion = search.exclusion(&best, p.distinct_m / res, p.distinct_rad);
    let second_floor = margin_floor(best.score);
    let second = search.runner_up(&found.near, &exclusion, second_floor);
    let score = search.score_of(&best);
    // Without a runner-up, the margin's own bound: nothing scored as high.
    let threshold = score - p.min_margin * (n as f64).sqrt() / n as f64;
    let runner_up = second.map_or(threshold, |c| search.score_of(&c));
    let runner_up_pose = second.as_ref().map(|c| search.pose_of(c));
    let pose = search.pose_of(&best);
    let rotations = search.angles.len();
    Some(GlobalMatch {
        pose,
        score,
        runner_up,
        runner_up_pose,
        // The runner-up search stops at the margin: finding one at all is the verdict
        // (the same integer comparison the search made, free of rounding at the bound).
        ambiguous: second.is_some(),
        // Further distinct poses above `min_score`, best first: the best may be a wrong
        // minimum that a test the score does not make (free space seen by both) rules out.
        alternatives: Alternatives {
            search,
            excluded: vec![exclusion],
            floor,
            runner_up: second,
            left: p.candidates.saturating_sub(1),
            distinct_cells: p.distinct_m / res,
            distinct_rad: p.distinct_rad,
        },
        points: n,
        rotations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A room's walls sampled with noise, and a few clutter points, in the sensor's frame.
    fn room(rng: &mut ChaCha8Rng, at: Vector2<f64>, heading: f64) -> Vec<Point2<f64>> {
        let corners = [(-3.0, -2.0), (4.0, -2.0), (4.0, 3.0), (-3.0, 3.0)];
        let mut world = Vec::new();
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            for s in 0..120 {
                let t = f64::from(s) / 120.0;
                world.push(Vector2::new(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
            }
        }
        for _ in 0..30 {
            world.push(Vector2::new(
                rng.random_range(-2.5..3.5),
                rng.random_range(-1.5..2.5),
            ));
        }
        let r = nalgebra::Rotation2::new(-heading);
        world
            .into_iter()
            .map(|q| {
                let noise =
                    Vector2::new(rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01));
                Point2::from(r * (q - at) + noise)
            })
            .collect()
    }

    fn tree(seed: u64) -> Search {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let reference = room(&mut rng, Vector2::new(0.0, 0.0), 0.0);
        let at = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let heading = rng.random_range(-PI..PI);
        let points = room(&mut rng, at, heading);
        let p = GlobalParams::default();
        search_tree(
            &reference,
            &[],
            &points,
            &Window::around(&Pose2::identity(), &p),
            &p,
        )
        .expect("a search")
    }

    #[test]
    fn pyramid_borders_hold_the_unknown_value_at_every_level() {
        let search = tree(1);
        let g = &search.pyramid;
        let unknown = stored(0.0, g.penalty);
        for (h, level) in g.levels.iter().enumerate() {
            for x in 0..g.width {
                for y in [0, g.height - 1] {
                    assert_eq!(
                        level[(y * g.width + x) as usize],
                        unknown,
                        "level {h} ({x}, {y})"
                    );
                }
            }
            for y in 0..g.height {
                for x in [0, g.width - 1] {
                    assert_eq!(
                        level[(y * g.width + x) as usize],
                        unknown,
                        "level {h} ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn a_block_read_in_runs_is_its_score_or_refused_below_the_floor() {
        let search = tree(2);
        let g = &search.pyramid;
        let k = search.points.div_ceil(RUN);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut refused, mut kept) = (0, 0);
        for _ in 0..2000 {
            let level = rng.random_range(1..=search.depth);
            let r = rng.random_range(0..search.angles.len());
            let cells = &search.cells[r];
            let (dx, dy) = (
                rng.random_range(-40..search.extent.0 + 40),
                rng.random_range(-40..search.extent.1 + 40),
            );
            let mut outer = vec![0; k];
            let outer_sum = g.runs(cells, dx, dy, level, &mut outer);
            assert_eq!(outer_sum, g.score(cells, dx, dy, level));
            let half = 1 << (level - 1);
            let (cx, cy) = (
                dx + half * rng.random_range(0..2),
                dy + half * rng.random_range(0..2),
            );
            let exact = g.score(cells, cx, cy, level - 1);
            assert!(
                exact <= outer_sum,
                "a block inside bounds more than its outer block"
            );
            let floor = exact + rng.random_range(0..2000) - 1000;
            let mut runs = vec![0; k];
            let got = g.runs_above(
                cells,
                (cx, cy),
                level - 1,
                (&outer, outer_sum),
                floor,
                &mut runs,
            );
            if exact > floor {
                assert_eq!(got, Some(exact));
                assert_eq!(runs.iter().sum::<u32>(), exact);
                kept += 1;
            } else {
                assert_eq!(got, None);
                refused += 1;
            }
        }
        assert!(
            refused > 100 && kept > 100,
            "{refused} refused, {kept} kept"
        );
    }

    #[test]
    fn one_pass_finds_what_the_separate_best_and_runner_up_searches_find() {
        let p = GlobalParams::default();
        let mut ambiguous = 0;
        for seed in 10..22 {
            let search = tree(seed);
            let n = search.points;
            let floor = search.pyramid.sum_of(p.min_score, n).saturating_sub(1);
            let margin_floor = |best: u32| search.margin_floor(best, p.min_margin);
            let mut runs = search.scratch();
            let first = search.descend(&search.roots, search.depth, floor, &[], &mut runs);
            let mut found = Contenders::default();
            search.descend_near(
                &search.roots,
                search.depth,
                floor,
                &margin_floor,
                &mut found,
                &mut runs,
            );
            let same = |a: Option<Candidate>, b: Option<Candidate>| {
                a.map(|c| (c.rotation, c.dx, c.dy, c.score))
                    == b.map(|c| (c.rotation, c.dx, c.dy, c.score))
            };
            assert!(same(first, found.best), "seed {seed}: best differs");
            let best = first.expect("the room matches");
            let exclusion = search.exclusion(&best, p.distinct_m / p.resolution_m, p.distinct_rad);
            let second_floor = margin_floor(best.score);
            let separate = search.descend(
                &search.roots,
                search.depth,
                second_floor,
                std::slice::from_ref(&exclusion),
                &mut runs,
            );
            let one_pass = search.runner_up(&found.near, &exclusion, second_floor);
            assert!(same(separate, one_pass), "seed {seed}: runner-up differs");
            ambiguous += usize::from(separate.is_some());
        }
        // A rectangle seen from inside has a half-turn twin: some seeds must have one.
        assert!(ambiguous > 0, "no seed exercised the runner-up");
    }
}
