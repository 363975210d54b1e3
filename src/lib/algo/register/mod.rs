//! `stopgo register`: the rigid transform between pairs of stations, with its information
//! matrix and how it was found. Consecutive stations always, and every other pair whose
//! scans overlap, so that `adjust` can close loops.

pub mod features_match;
pub mod global;
pub mod network;
pub mod plicp;
pub mod prior;
pub mod search;

use crate::algo::features;
use crate::model::pose::mat3_to_array as mat3;
use crate::model::wrap_angle;
use crate::model::{Constraint, LineSegment, Pose2, Scan, ScanCovariance, Station, xyt};
use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use plicp::{
    LevelParams, Match, ScanPoint, SegmentIndex, Side, Weighting, match_level, orientation_spread,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::OnceLock;

/// How a pair is registered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// `plicp` from the prior when odometry or GNSS give one, else `global`.
    Auto,
    /// Point-to-line matching from the prior (seed 001).
    Plicp,
    /// Corner and jump-edge matching (seed 000), then `plicp`.
    Features,
    /// Correlative branch-and-bound search over a window, then `plicp`.
    Global,
}

/// Parameters of registration; defaults from seed 001's Table 1 where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    pub method: Method,
    /// The `global` search.
    pub global: global::GlobalParams,
    /// The `features` matcher.
    pub feature_match: features_match::FeatureParams,
    /// d_area of the first fine level, m (Table 1: 5 cm).
    pub d_area: f64,
    /// d_line of the first fine level, m (Table 1: 2 cm).
    pub d_line: f64,
    /// Pre-matching starts at this d_area, m, halving down to `d_area`: it absorbs the
    /// prior's error (odometry, GNSS), as seed 001's rough pre-matching step does.
    pub coarse_d_area: f64,
    /// How many times d_area and d_line are halved at most after the first fine level.
    pub halvings: u32,
    /// Segments shorter than this are not matched against, m.
    pub min_segment_length: f64,
    /// Halving stops when the remaining segments' orientation spread (smallest over
    /// largest eigenvalue of Σ len·n·nᵀ) falls below this.
    pub min_orientation_spread: f64,
    /// A pair is rejected when fewer of the new scan's points than this share match.
    pub min_inlier_ratio: f64,
    /// … or fewer correspondences than this.
    pub min_correspondences: usize,
    pub weighting: Weighting,
    pub max_iterations: u32,
    /// Convergence threshold of a Gauss-Newton step, m (rotation in m at 1 m) …
    pub tolerance: f64,
    /// … or of the correction still to come, in standard deviations of the estimate.
    pub step_sigma: f64,
    /// Pre-matching levels stop at a step below this share of their d_area: they only
    /// have to bring the pose well within the next level's reach.
    pub coarse_tolerance: f64,
    /// Range σ of beams whose scan carries none, m. `None`: estimated from each such scan's
    /// own segments (a single sweep carries no σ; a default that is not the scanner's would
    /// put a wrong scale into every segment's covariance).
    pub range_sigma: Option<f64>,
    /// A pose that puts more than this share of one scan's points where the other scan's
    /// beams passed (free space) is no hypothesis.
    pub max_free_share: f64,
    /// A beam that returned nothing saw free space up to this distance, m; `None`: 90 % of
    /// its scanner's maximum range, where nearly any surface returns (0: no-returns say
    /// nothing). With a scanner that reaches less than the rooms it surveys, most of what
    /// a station saw free is in such beams: a corner laid onto another room's corner
    /// shows only there.
    pub no_return_free_m: Option<f64>,
    /// A match whose position σ (largest axis) and heading σ are within these can place a
    /// station: m, rad; one looser in position, up to `max_weak_sigma_m`, only checks and
    /// adds to placements (a corridor); beyond, or looser in heading, it is no hypothesis.
    pub max_sigma_m: f64,
    pub max_sigma_rad: f64,
    pub max_weak_sigma_m: f64,
    /// Which pairs are registered.
    pub pairs: Pairs,
    /// With [`Pairs::Loops`] and no prior, surveys of up to this many stations have every
    /// pair searched.
    pub all_pairs_up_to: usize,
    /// At most this many pairs a station from the network's poses (the largest overlaps),
    /// and a move of the prior between two blocks.
    pub loop_partners: usize,
    /// … whose predicted overlap (share of one scan's points the other measured too) is at
    /// least this.
    pub loop_min_overlap: f64,
    /// σ of the network's relative pose as the prior of such a pair: m, rad.
    pub loop_prior_sigma_m: f64,
    pub loop_prior_sigma_rad: f64,
    /// To join blocks no move of the prior bridges, each station outside the largest is
    /// searched against this many stations of other blocks, those its descriptor ranks
    /// first.
    pub descriptor_partners: usize,
    /// … and at most this many of the search's poses are refined and tested for such a
    /// pair (`global.candidates` for the others). These pairs are guesses: in the
    /// 1100-station benchmark 3 % of them registered, and nearly all the rest went through
    /// every candidate to be refused by free space, twice as long as with two. A pair that
    /// does overlap is rarely alone: its blocks' neighbouring stations propose it again.
    pub descriptor_candidates: usize,
    /// Rounds of new pairs from the grown network, at most.
    pub rounds: u32,
    /// What the search without a prior looks at.
    pub search: search::SearchParams,
    /// How hypotheses must agree.
    pub network: network::GrowParams,
    /// Huber threshold of the distances, in σ.
    pub huber_k: Option<f64>,
    /// Line extraction (d_line is overridden per level).
    pub features: features::Params,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            method: Method::Auto,
            global: global::GlobalParams::default(),
            feature_match: features_match::FeatureParams::default(),
            d_area: 0.05,
            d_line: 0.02,
            coarse_d_area: 0.8,
            halvings: 3,
            min_segment_length: 0.2,
            min_orientation_spread: 0.02,
            min_inlier_ratio: 0.02,
            min_correspondences: 30,
            weighting: Weighting::Variance,
            max_iterations: 30,
            tolerance: 1e-7,
            step_sigma: 0.01,
            coarse_tolerance: 0.01,
            range_sigma: None,
            max_free_share: 0.015,
            no_return_free_m: None,
            max_sigma_m: 0.1,
            max_sigma_rad: 1f64.to_radians(),
            max_weak_sigma_m: 2.0,
            pairs: Pairs::Loops,
            all_pairs_up_to: 40,
            loop_partners: 8,
            loop_min_overlap: 0.2,
            loop_prior_sigma_m: 0.05,
            loop_prior_sigma_rad: 1f64.to_radians(),
            descriptor_partners: 5,
            descriptor_candidates: 2,
            rounds: 4,
            search: search::SearchParams::default(),
            network: network::GrowParams::default(),
            huber_k: Some(2.0),
            features: features::Params::default(),
        }
    }
}

/// A pose guess for a pair, how far off it may be, and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Prior {
    pub pose: Pose2,
    /// Covariance of (x, y, θ).
    pub covariance: Matrix3<f64>,
    /// `odometry` (one move), `chain` (moves summed, or carried across blocks), `gnss`,
    /// `network` (the network's poses), `global` and `features` (a search's seed), `identity`.
    pub source: &'static str,
}

impl Prior {
    /// Where pre-matching starts: three standard deviations of the prior at a typical
    /// range of 5 m, within [d_area, coarse_d_area].
    fn start_d_area(&self, p: &Params) -> f64 {
        let c = &self.covariance;
        let reach = 3.0 * ((c[(0, 0)] + c[(1, 1)]).sqrt() + 5.0 * c[(2, 2)].sqrt());
        reach.clamp(p.d_area, p.coarse_d_area)
    }
}

/// The covariance of composing a ∘ b from theirs (first-order SE(2) propagation).
pub fn compose_covariance(
    a: &Pose2,
    ca: &Matrix3<f64>,
    b: &Pose2,
    cb: &Matrix3<f64>,
) -> Matrix3<f64> {
    let [_, _, ta] = xyt(a);
    let [xb, yb, _] = xyt(b);
    let (s, c) = ta.sin_cos();
    let ja = Matrix3::new(
        1.0,
        0.0,
        -s * xb - c * yb,
        0.0,
        1.0,
        c * xb - s * yb,
        0.0,
        0.0,
        1.0,
    );
    let jb = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    ja * ca * ja.transpose() + jb * cb * jb.transpose()
}

/// Squared Mahalanobis distance between a match and its prior under both covariances:
/// a match far outside what the prior allows found a wrong minimum (a repeated
/// structure, a door seen as a wall).
fn prior_disagreement(m: &Match, prior: &Prior) -> f64 {
    let [x, y, t] = xyt(&m.pose);
    let [px, py, pt] = xyt(&prior.pose);
    let d = Vector3::new(x - px, y - py, wrap_angle(t - pt));
    let cov = m.covariance + prior.covariance;
    cov.try_inverse()
        .map_or(f64::INFINITY, |inv| (d.transpose() * inv * d)[0])
}

/// Where the segments leave a direction (nearly) unobserved, the scans say nothing along
/// it: the match takes the prior's value there, and where the prior is an observation
/// that nothing else in the network holds (one move of the odometry), its variance there
/// is the prior's, and the match stands for that move there. Any other prior (GNSS, which
/// `georef` adjusts as an observation of its own; a chain of moves; the network's own
/// poses; a search's seed; none) observes nothing the match may claim, and a direction
/// the scans do not observe at all gets [`plicp::UNOBSERVED_VARIANCE`].
fn defer_to_prior(mut m: Match, prior: &Prior) -> Match {
    if !m.degenerate {
        return m;
    }
    let unobserved = m.unobserved.take();
    let u = unobserved.unwrap_or_else(|| {
        // Compare translation and rotation at a typical range of 5 m.
        let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 5.0));
        let e = nalgebra::SymmetricEigen::new(s * m.covariance * s);
        let u = s.try_inverse().unwrap_or_else(Matrix3::identity)
            * e.eigenvectors.column(e.eigenvalues.imax());
        u / u.norm()
    });
    let [x, y, t] = xyt(&m.pose);
    let [px, py, pt] = xyt(&prior.pose);
    let toward = u * u.dot(&Vector3::new(px - x, py - y, wrap_angle(pt - t)));
    m.pose = crate::model::pose2(x + toward.x, y + toward.y, wrap_angle(t + toward.z));
    let along = (u.transpose() * prior.covariance * u)[0];
    let uu = u * u.transpose();
    m.carries_move = prior.source == "odometry";
    m.covariance = if m.carries_move {
        // What little the scans saw along u is given up with their value there.
        let across = Matrix3::identity() - uu;
        across * m.covariance * across + uu * along
    } else {
        let nothing = if unobserved.is_some() {
            plicp::UNOBSERVED_VARIANCE
        } else {
            0.0
        };
        m.covariance + uu * (along + nothing)
    };
    m
}

/// χ²₃ at 99.9 %.
const CHI2_3_999: f64 = 16.27;

/// The coarse levels match every 8th point of each scan, and the fine levels a finer one
/// follows every 4th: they only bring the pose within the next level's reach (every 8th
/// there costs the last level more iterations than it saves, and worse minima).
const COARSE_STRIDE: usize = 8;
const ROUGH_STRIDE: usize = 4;

/// What registration needs of one station, computed once.
struct Prepared {
    id: u32,
    stamp_ns: u64,
    points: Vec<ScanPoint>,
    /// The features at the first d_line: its segments, corners, jump edges and poles.
    features: crate::model::Features,
    /// The scan's clusters, from which the finer levels' segments are split.
    clustered: features::Clustered,
    /// Segments extracted with d_line halved 1, 2, … times, once a pair first reaches that
    /// level: a noisy scanner's pairs stop before d_area cuts into the noise, and extracting
    /// every level up front cost as much as the matching.
    finer: Vec<OnceLock<Vec<LineSegment>>>,
    /// The first level's segments indexed for the coarse levels (at `coarse_d_area`), and
    /// each level's for its own d_area: built when first needed, shared by all the pairs
    /// the station is in.
    coarse_index: OnceLock<Option<SegmentIndex>>,
    indexes: Vec<OnceLock<Option<SegmentIndex>>>,
    /// Typical point σ, m.
    sigma: f64,
    /// The points alone, for the correlative search.
    cloud: Vec<Point2<f64>>,
    /// What the search without a prior and the ranking of pairs use.
    normals: search::NormalHistogram,
    descriptor: search::Descriptor,
    /// The ranges measured bearing by bearing: what the station saw of another's points.
    polar: search::Polar,
    /// Longest range measured, m.
    reach: f64,
}

impl Prepared {
    /// The segments extracted with d_line halved `k` times.
    fn lines(&self, k: u32, p: &Params) -> &[LineSegment] {
        match k {
            0 => &self.features.lines,
            _ => self.finer[k as usize - 1]
                .get_or_init(|| self.clustered.lines(p.d_line / f64::from(1u32 << k))),
        }
    }

    /// The first level's segments for lookups within any coarse level's d_area.
    fn coarse_index(&self, p: &Params) -> Option<&SegmentIndex> {
        self.coarse_index
            .get_or_init(|| {
                SegmentIndex::new(&self.features.lines, p.min_segment_length, p.coarse_d_area)
            })
            .as_ref()
    }

    /// Level `k`'s segments for lookups within its d_area.
    fn index(&self, k: u32, p: &Params) -> Option<&SegmentIndex> {
        self.indexes[k as usize]
            .get_or_init(|| {
                let d_area = p.d_area / f64::from(1u32 << k);
                SegmentIndex::new(self.lines(k, p), p.min_segment_length, d_area)
            })
            .as_ref()
    }
}

/// The range σ a scan without one is first segmented with, m.
const PROVISIONAL_RANGE_SIGMA: f64 = 0.01;

/// A scan's beams and features with the range σ its own segments show, for a scan that
/// carries none: segmented with [`PROVISIONAL_RANGE_SIGMA`], scaled by the square root of
/// the beams' variance factor about their segments, segmented again with that (the split
/// thresholds follow σ), and scaled once more. A scan that carries σ is taken as it is.
fn clustered_with_own_sigma(scan: &Scan, fp: &features::Params, p: &Params) -> features::Clustered {
    let mut sigma = PROVISIONAL_RANGE_SIGMA;
    let mut clustered = features::Clustered::new(scan, sigma, fp);
    if !scan.range_sigma.is_empty() {
        return clustered;
    }
    for _ in 0..2 {
        let lines = clustered.features().lines;
        let Some(factor) = plicp::variance_factor(&lines, clustered.beams(), p.min_segment_length)
        else {
            break;
        };
        if !(factor.is_finite() && factor > 0.0) {
            break;
        }
        sigma *= factor.sqrt();
        clustered = features::Clustered::new(scan, sigma, fp);
    }
    clustered
}

/// The share of a scanner's maximum range up to which a beam without a return is free
/// space by default ([`Params::no_return_free_m`]).
const NO_RETURN_FREE_SHARE: f64 = 0.9;

fn prepare(station: &Station, p: &Params) -> Option<Prepared> {
    let scan = station.scan.as_ref()?;
    // PLICP matches the points themselves and the global search the segments' extents:
    // refitting the end lines only costs the short clusters of a real scan (Intel) the
    // lines they match with.
    let fp = features::Params {
        d_line: p.d_line,
        refit_ends: false,
        ..p.features.clone()
    };
    let clustered = match p.range_sigma {
        Some(sigma) => features::Clustered::new(scan, sigma, &fp),
        None => clustered_with_own_sigma(scan, &fp, p),
    };
    // The extractor's beams carry the σ rule and the beam directions.
    let points: Vec<ScanPoint> = clustered
        .beams()
        .iter()
        .map(|b| ScanPoint {
            p: Point2::new(b.x, b.y),
            var_range: b.sigma * b.sigma,
            beam: Vector2::new(b.ux, b.uy),
        })
        .collect();
    let mut sigmas: Vec<f64> = clustered.beams().iter().map(|b| b.sigma).collect();
    let middle = sigmas.len() / 2;
    let sigma = if sigmas.is_empty() {
        p.range_sigma.unwrap_or(PROVISIONAL_RANGE_SIGMA)
    } else {
        *sigmas.select_nth_unstable_by(middle, f64::total_cmp).1
    };
    let features = clustered.features();
    let cloud: Vec<Point2<f64>> = points.iter().map(|s| s.p).collect();
    let reach = cloud.iter().map(|q| q.coords.norm()).fold(0.0, f64::max);
    let no_returns: Vec<f64> = (0..scan.ranges.len())
        .filter(|&i| scan.is_no_return(i))
        .map(|i| scan.bearing(i))
        .collect();
    let no_return_reach = p
        .no_return_free_m
        .unwrap_or(NO_RETURN_FREE_SHARE * f64::from(scan.range_max));
    Some(Prepared {
        id: station.id,
        stamp_ns: station.start_ns,
        normals: search::NormalHistogram::new(&features.lines, &p.search),
        descriptor: search::Descriptor::new(&features.lines, &p.search),
        polar: search::Polar::new(&cloud, &no_returns, no_return_reach),
        cloud,
        reach,
        points,
        features,
        clustered,
        finer: (0..p.halvings).map(|_| OnceLock::new()).collect(),
        coarse_index: OnceLock::new(),
        indexes: (0..=p.halvings).map(|_| OnceLock::new()).collect(),
        sigma,
    })
}

fn level(p: &Params, d_area: f64) -> LevelParams {
    LevelParams {
        d_area,
        weighting: p.weighting,
        max_iterations: p.max_iterations,
        tolerance: p.tolerance,
        step_sigma: p.step_sigma,
        huber_k: p.huber_k,
    }
}

/// A pre-matching level's parameters: it stops at a step below `coarse_tolerance` of its
/// d_area, which brings the pose well within the next level's reach.
fn rough(p: &Params, d_area: f64) -> LevelParams {
    LevelParams {
        tolerance: p.tolerance.max(p.coarse_tolerance * d_area),
        ..level(p, d_area)
    }
}

/// Both sides of the match of `to` against `from` at level `k`: `to`'s points against
/// `from`'s segments, and `from`'s against `to`'s.
fn level_sides<'a>(
    from: &'a Prepared,
    to: &'a Prepared,
    k: u32,
    stride: usize,
    p: &Params,
) -> [Side<'a>; 2] {
    [
        Side {
            reference: from.index(k, p),
            points: &to.points,
            stride,
            reverse: false,
        },
        Side {
            reference: to.index(k, p),
            points: &from.points,
            stride,
            reverse: true,
        },
    ]
}

/// Pre-matching: the prior brought within d_area by coarse levels on sparse clouds, their
/// d_area halved from the prior's own reach.
fn pre_match(
    from: &Prepared,
    to: &Prepared,
    prior: &Prior,
    anchor: (&Pose2, &Matrix3<f64>),
    p: &Params,
) -> Result<Pose2, String> {
    let mut pose = prior.pose;
    let mut d = prior.start_d_area(p);
    while d > p.d_area * 1.001 {
        let coarse = [
            Side {
                reference: from.coarse_index(p),
                points: &to.points,
                stride: COARSE_STRIDE,
                reverse: false,
            },
            Side {
                reference: to.coarse_index(p),
                points: &from.points,
                stride: COARSE_STRIDE,
                reverse: true,
            },
        ];
        match match_level(&coarse, &pose, anchor, &rough(p, d), false) {
            Some(m) => pose = m.pose,
            None => return Err(format!("no overlap within {d} m of the prior")),
        }
        d *= 0.5;
    }
    Ok(pose)
}

/// Registers `to` against `from`, starting at `prior`: coarse levels on a sparse cloud,
/// then d_area and d_line halved while the segments still fix every direction.
fn match_pair(from: &Prepared, to: &Prepared, prior: &Prior, p: &Params) -> Result<Match, String> {
    let info = prior
        .covariance
        .try_inverse()
        .unwrap_or_else(Matrix3::zeros);
    let anchor = (&prior.pose, &info);
    let mut pose = pre_match(from, to, prior, anchor, p)?;
    let d_area = |k: u32| p.d_area / f64::from(1u32 << k);
    // Halving stops before the thresholds cut into the noise or leave a direction unfixed.
    let noisy = |k: u32| d_area(k) < 4.0 * to.sigma.max(from.sigma);
    let fixing = |k: u32| {
        let long: Vec<&LineSegment> = from
            .lines(k, p)
            .iter()
            .filter(|l| l.length() >= p.min_segment_length)
            .collect();
        long.len() >= 3 && orientation_spread(&long) >= p.min_orientation_spread
    };
    // A level that a finer one follows, like pre-matching, only has to bring the pose
    // well within the finer one's reach: it stops early, on every `ROUGH_STRIDE`-th point,
    // and reports nothing. The last level converges to its own minimum on every point.
    let fine = |k: u32, pose: &Pose2, is_rough: bool| {
        let (params, stride) = if is_rough {
            (rough(p, d_area(k)), ROUGH_STRIDE)
        } else {
            (level(p, d_area(k)), 1)
        };
        match_level(
            &level_sides(from, to, k, stride, p),
            pose,
            anchor,
            &params,
            !is_rough,
        )
    };
    let mut best: Option<(u32, plicp::Solved)> = None;
    for k in 0..=p.halvings {
        if best.is_some() && (noisy(k) || !fixing(k)) {
            break;
        }
        let finer_follows = k < p.halvings && !noisy(k + 1) && fixing(k + 1);
        match fine(k, &pose, finer_follows) {
            Some(m) => {
                pose = m.pose;
                best = Some((k, m));
            }
            None => match best {
                // The finer level found too few correspondences: the last one is the result,
                // converged after all.
                Some((last, _)) => {
                    best = fine(last, &pose, false).map(|m| (last, m));
                    break;
                }
                None => return Err("too few correspondences at d_area".into()),
            },
        }
    }
    let m = best.ok_or("no level matched")?.1.statistics();
    if m.inlier_ratio < p.min_inlier_ratio || m.correspondences < p.min_correspondences {
        return Err(format!(
            "overlap too small: {} correspondences, {:.0} % of the points",
            m.correspondences,
            100.0 * m.inlier_ratio
        ));
    }
    Ok(defer_to_prior(m, prior))
}

/// Where a pair's search starts: from the prior, or from nothing.
fn search_window(
    from: &Prepared,
    to: &Prepared,
    prior: Option<&Prior>,
    p: &Params,
) -> Option<global::Window> {
    match prior {
        Some(prior) => {
            // Three σ of the prior, within what the search can do.
            let c = &prior.covariance;
            let st = 3.0 * c[(0, 0)].max(c[(1, 1)]).sqrt();
            let sr = 3.0 * c[(2, 2)].sqrt();
            let g = global::GlobalParams {
                window_m: st.clamp(4.0 * p.global.resolution_m, global::MAX_WINDOW_M),
                angular_window_rad: sr
                    .clamp(p.search.rotation_half_width_rad, std::f64::consts::PI),
                ..p.global.clone()
            };
            Some(global::Window::around(&prior.pose, &g))
        }
        None => {
            let (lo, hi) = search::extent_window(&from.cloud, &p.search)?;
            let rotations = match search::rotation_candidates(&from.normals, &to.normals, &p.search)
            {
                Some(angles) => angles
                    .into_iter()
                    .map(|a| (a, p.search.rotation_half_width_rad))
                    .collect(),
                None => vec![(0.0, std::f64::consts::PI)],
            };
            Some(global::Window { lo, hi, rotations })
        }
    }
}

/// The correlative search over `window`, each pose it finds refined by `plicp`: the best,
/// and the runner-up where the search could not tell it from the best and it refines to a
/// distinct pose of its own.
fn global_hypotheses(
    from: &Prepared,
    to: &Prepared,
    window: &global::Window,
    p: &Params,
) -> Result<Vec<Match>, String> {
    let cloud = |q: &Prepared| q.points.iter().map(|s| s.p).collect::<Vec<_>>();
    let mut g = global::global_match(
        &cloud(from),
        from.lines(0, p),
        &cloud(to),
        window,
        &p.global,
    )
    .ok_or("global search found no pose scoring above its minimum")?;
    let step = p.global.resolution_m;
    let seeded = |pose| {
        let sigma_t = 2.0 * step;
        let sigma_r = (2.0 * step / 5.0).max(0.01);
        let seed = Prior {
            pose,
            covariance: Matrix3::from_diagonal(&Vector3::new(
                sigma_t * sigma_t,
                sigma_t * sigma_t,
                sigma_r * sigma_r,
            )),
            source: "global",
        };
        match_pair(from, to, &seed, p)
    };
    // The poses in order of score, each refined and tested: the first that holds is the
    // pair's (a wrong minimum that scores best is ruled out by the free space the other
    // scan saw); where the best holds and the search could not tell the runner-up from
    // it, the runner-up too if it holds and refines to a pose of its own (on the grid it is
    // often the best's shoulder, which refines back onto the best). Where none holds, the
    // first reason is the pair's.
    let mut found: Vec<Match> = Vec::new();
    let mut reason = None;
    let ambiguous = g.ambiguous;
    let poses = std::iter::once(g.pose).chain(g.alternatives.by_ref().map(|(pose, _)| pose));
    for (k, pose) in poses.enumerate() {
        let tried = seeded(pose).and_then(|m| match worth(from, to, &m, p) {
            Worth::Out(why) => Err(why),
            _ => Ok(m),
        });
        match tried {
            Ok(m) => {
                if found.iter().all(|f| distinct(&f.pose, &m.pose, &p.global)) {
                    found.push(m);
                }
            }
            Err(e) => {
                reason.get_or_insert(e);
            }
        }
        let runner_up_next = k == 0 && ambiguous && !found.is_empty();
        if !found.is_empty() && !runner_up_next {
            break;
        }
    }
    if found.is_empty() {
        return Err(reason.unwrap_or_else(|| "no pose registers".into()));
    }
    Ok(found)
}

/// Whether two poses of a pair are two minima, not one.
fn distinct(a: &Pose2, b: &Pose2, g: &global::GlobalParams) -> bool {
    let d = a.inverse() * b;
    d.translation.vector.norm() > g.distinct_m || d.rotation.angle().abs() > g.distinct_rad
}

/// The hypotheses of one pair by `p.method` (see [`Method`]), with how each was found.
/// With a prior, `plicp` starts from it; where the match fails or contradicts the prior
/// (a wrong minimum, or a poor prior), the correlative search over the prior's own
/// uncertainty adds what it finds, and the network decides.
fn pair_hypotheses(
    from: &Prepared,
    to: &Prepared,
    prior: Option<&Prior>,
    p: &Params,
) -> Result<Vec<(Match, &'static str)>, String> {
    let identity = Prior {
        pose: Pose2::identity(),
        covariance: prior::unknown_covariance(),
        source: "identity",
    };
    match (p.method, prior) {
        (Method::Plicp, _) => {
            match_pair(from, to, prior.unwrap_or(&identity), p).map(|m| vec![(m, "plicp")])
        }
        (Method::Features, _) => {
            let start = prior.unwrap_or(&identity);
            let f = features_match::feature_match(
                &from.features,
                &to.features,
                &start.pose,
                &p.feature_match,
            )
            .ok_or("too few corners and jump edges pair up")?;
            let sigma_t = 0.02 + 3.0 * f.rms;
            let seed = Prior {
                pose: f.pose,
                covariance: Matrix3::from_diagonal(&Vector3::new(
                    sigma_t * sigma_t,
                    sigma_t * sigma_t,
                    1e-4,
                )),
                source: "features",
            };
            match_pair(from, to, &seed, p).map(|m| vec![(m, "features+plicp")])
        }
        (Method::Global, _) | (Method::Auto, None) => {
            let window = search_window(from, to, prior, p).ok_or("a scan has no points")?;
            global_hypotheses(from, to, &window, p)
                .map(|ms| ms.into_iter().map(|m| (m, "global+plicp")).collect())
        }
        (Method::Auto, Some(prior)) => {
            let direct = match_pair(from, to, prior, p);
            if let Ok(m) = &direct {
                if prior_disagreement(m, prior) <= CHI2_3_999 {
                    return Ok(vec![(m.clone(), "plicp")]);
                }
            }
            let window = search_window(from, to, Some(prior), p).ok_or("a scan has no points")?;
            let searched = global_hypotheses(from, to, &window, p);
            let mut found: Vec<(Match, &'static str)> = Vec::new();
            if let Ok(m) = direct {
                found.push((m, "plicp"));
            }
            for m in searched.iter().flatten() {
                if found
                    .iter()
                    .all(|(f, _)| distinct(&f.pose, &m.pose, &p.global))
                {
                    found.push((m.clone(), "global+plicp"));
                }
            }
            if found.is_empty() {
                return Err(searched.err().unwrap_or_else(|| "no match".into()));
            }
            Ok(found)
        }
    }
}

/// The information of a relative pose measured with `covariance` (of (x, y, θ) in the
/// `from` frame) as the error in the measurement's own frame, as g2o and the adjustment
/// define it (T ∘ exp(ε)): ε_xy = Rᵀ·δ_xy.
pub fn measurement_information(pose: &Pose2, covariance: &Matrix3<f64>) -> Matrix3<f64> {
    let theta = pose.rotation.angle();
    let (s, c) = theta.sin_cos();
    let j = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    inverse_psd(&(j * covariance * j.transpose()))
}

/// The inverse of a covariance matrix through its eigenvalues: an unobserved direction
/// (a corridor's axis, variance 10¹²) gets an information of nothing, where a plain
/// inverse loses the well observed ones to rounding and can come out indefinite; what is
/// not positive counts as nothing.
fn inverse_psd(m: &Matrix3<f64>) -> Matrix3<f64> {
    let inverse = plicp::eigen_inverse(&(0.5 * (m + m.transpose())), 0.0);
    0.5 * (inverse + inverse.transpose())
}

fn constraint(from: &Prepared, to: &Prepared, m: &Match, method: &str) -> Constraint {
    let [x, y, theta] = xyt(&m.pose);
    Constraint {
        stamp_ns: to.stamp_ns,
        from: from.id,
        to: to.id,
        x,
        y,
        theta,
        information: mat3(&measurement_information(&m.pose, &m.covariance)),
        method: method.to_string(),
        iterations: m.iterations,
        inlier_ratio: m.inlier_ratio,
        rms: m.rms,
        s0: m.s0,
        correspondences: m.correspondences as u32,
        degenerate: m.degenerate,
    }
}

/// Which pairs of stations are registered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Pairs {
    /// Each station with the next.
    Consecutive,
    /// … and with the one after.
    SkipOne,
    /// … and every pair the network's poses say overlap, and, to join blocks: the pairs a
    /// move of the prior between two blocks says overlap, and where no such pair is left,
    /// those the descriptor ranks first; without a prior in a small survey, every pair.
    Loops,
    /// Every pair of stations.
    All,
}

/// Where a survey's priors come from and how far off they may be.
#[derive(Debug, Clone, PartialEq)]
pub struct Priors {
    /// Each station's pose in the prior's frame (odometry or local east-north), if known.
    pub poses: Vec<Option<Pose2>>,
    pub source: PriorSource,
    /// The odometry's noise; `None`: estimated from the survey (see [`prior::NoiseModel`]).
    pub noise: Option<prior::NoiseModel>,
}

impl Priors {
    /// No prior at all: every pair is searched.
    pub fn none(stations: usize) -> Self {
        Priors {
            poses: vec![None; stations],
            source: PriorSource::None,
            noise: None,
        }
    }

    fn between(&self, i: usize, j: usize, noise: &prior::NoiseModel) -> Option<Prior> {
        let pose = prior::relative(&self.poses, i, j)?;
        let (covariance, source) = match self.source {
            PriorSource::None => return None,
            PriorSource::Gnss => (prior::gnss_covariance(), "gnss"),
            // Only a single move is an observation of its own: a longer one is the sum of
            // moves the consecutive pairs observe already.
            PriorSource::Odometry if j == i + 1 => (noise.covariance(&pose), "odometry"),
            PriorSource::Odometry => (noise.covariance(&pose), "chain"),
        };
        Some(Prior {
            pose,
            covariance,
            source,
        })
    }
}

/// The sensor behind the priors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PriorSource {
    None,
    Odometry,
    Gnss,
}

/// A pair that gave no constraint, or a hypothesis the network did not accept.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rejected {
    pub from: u32,
    pub to: u32,
    pub consecutive: bool,
    /// `registration`: the scans gave no pose; `network`: the pose contradicts the others;
    /// `unused`: it links stations nothing else placed.
    pub stage: &'static str,
    pub reason: String,
}

/// How a station is held in the network.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationNetwork {
    pub station: u32,
    /// Its block: 0 is the largest; stations of different blocks share no frame.
    pub block: usize,
    /// Agreeing constraints that placed it.
    pub support: usize,
    /// Its constraints in the output.
    pub constraints: usize,
    /// Two disjoint sets of constraints would place it differently.
    pub ambiguous: bool,
}

/// All constraints found, the pairs rejected, and how each station is held.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    pub constraints: Vec<Constraint>,
    /// What each station's scan alone says of its pose: the error its constraints share.
    pub scan_covariances: Vec<ScanCovariance>,
    pub rejected: Vec<Rejected>,
    pub stations: Vec<StationNetwork>,
    /// Number of blocks (1: one connected network).
    pub blocks: usize,
    /// The odometry noise used (given, or estimated from the survey).
    pub noise: Option<prior::NoiseModel>,
    /// Pairs registered.
    pub pairs_tried: usize,
}

/// One pair's result.
struct PairRecord {
    i: usize,
    j: usize,
    /// Each match, how it was found, and whether it is strong enough to place a station.
    found: Result<Vec<(Match, &'static str, bool)>, String>,
}

/// Registers the pairs in parallel, in the order given.
fn register_pairs(
    prepared: &[Option<Prepared>],
    pairs: &[(usize, usize, Option<Prior>)],
    p: &Params,
) -> Vec<PairRecord> {
    pairs
        .par_iter()
        .map(|(i, j, prior)| {
            let found = match (&prepared[*i], &prepared[*j]) {
                (Some(a), Some(b)) => pair_hypotheses(a, b, prior.as_ref(), p).and_then(|found| {
                    let mut why = String::new();
                    let kept: Vec<_> = found
                        .into_iter()
                        .filter(|(m, _)| match worth(a, b, m, p) {
                            Worth::Out(reason) => {
                                why = reason;
                                false
                            }
                            _ => true,
                        })
                        .map(|(m, how)| {
                            let strong = worth(a, b, &m, p) == Worth::Strong;
                            (m, how, strong)
                        })
                        .collect();
                    if kept.is_empty() { Err(why) } else { Ok(kept) }
                }),
                _ => Err("a station has no scan".into()),
            };
            PairRecord {
                i: *i,
                j: *j,
                found,
            }
        })
        .collect()
}

/// A pose the correlative search found where the odometry, at the noise the survey itself
/// shows, says the station cannot be (beyond χ²₃ at 99.9 %) is kept as a hypothesis but
/// made weak: it may be accepted where the strong ones place the station, never place it.
/// The search runs with the odometry's noise as guessed before it was estimated, wide
/// enough to reach the next door of a corridor, and an alias there that scores best
/// placed a run of stations one door period off, which the loop pairs registered from
/// those poses then confirmed.
fn demote_aliases(
    records: Vec<PairRecord>,
    priors: &Priors,
    noise: &prior::NoiseModel,
) -> Vec<PairRecord> {
    if priors.source != PriorSource::Odometry {
        return records;
    }
    records
        .into_iter()
        .map(|mut r| {
            if let (Ok(found), Some(prior)) = (&mut r.found, priors.between(r.i, r.j, noise)) {
                for (m, how, strong) in found.iter_mut() {
                    if *how == "global+plicp" && prior_disagreement(m, &prior) > CHI2_3_999 {
                        *strong = false;
                    }
                }
            }
            r
        })
        .collect()
}

/// The hypotheses (one per match) and the odometry's, in a fixed order.
struct Hypotheses {
    list: Vec<network::Hypothesis>,
    /// Per hypothesis: the match and how it was found.
    matches: Vec<(Match, &'static str)>,
    /// Pairs tried, with their registration failures.
    tried: BTreeMap<(usize, usize), Option<String>>,
}

impl Hypotheses {
    fn add(&mut self, records: Vec<PairRecord>) {
        for r in records {
            let pair = self.tried.len();
            match r.found {
                Ok(found) => {
                    self.tried.insert((r.i, r.j), None);
                    for (m, how, strong) in found {
                        self.list.push(network::Hypothesis {
                            from: r.i,
                            to: r.j,
                            pose: m.pose,
                            covariance: m.covariance,
                            pair,
                            weight: m.correspondences as f64 * m.inlier_ratio,
                            strong,
                            measured: true,
                        });
                        self.matches.push((m, how));
                    }
                }
                Err(reason) => {
                    self.tried.insert((r.i, r.j), Some(reason));
                }
            }
        }
    }

    /// A prior as a hypothesis of its own (odometry is a measurement in its own right):
    /// it keeps the network connected where the scans could not register.
    fn add_prior(&mut self, i: usize, j: usize, prior: &Prior) {
        let pair = usize::MAX - self.list.len();
        self.list.push(network::Hypothesis {
            from: i,
            to: j,
            pose: prior.pose,
            covariance: prior.covariance,
            pair,
            // Less than any match: the scans win a tie.
            weight: 0.5,
            strong: true,
            measured: false,
        });
        self.matches.push((
            Match {
                pose: prior.pose,
                covariance: prior.covariance,
                iterations: 0,
                correspondences: 0,
                inlier_ratio: 0.0,
                rms: 0.0,
                s0: 1.0,
                degenerate: false,
                unobserved: None,
                carries_move: false,
            },
            prior.source,
        ));
    }
}

/// The share of `b`'s scan points that `a` measured too, with `b` at `pose` in `a`'s
/// frame: a station's ranges are compared, bearing by bearing, with the distances of the
/// other's points.
fn predicted_overlap(a: &Prepared, b: &Prepared, pose: &Pose2) -> f64 {
    a.polar.share_measured(&b.cloud, pose)
}

/// Points of a scan the free-space test of a pair looks at, and of a placement against
/// every placed station: a pair's pose is decided by it, a placement only has to show a
/// gross misplacement, and is tested against every station it might see.
const PAIR_TEST_POINTS: usize = 1024;
const NETWORK_TEST_POINTS: usize = 256;

/// Fewer conflicting bearings than this are no conflict: a thin post seen from afar, or
/// missed between two beams, spans one or two.
const MIN_CONFLICT_BEARINGS: usize = 3;

/// How much of what `b` saw lands, with `b` at `pose` in `a`'s frame, where `a` saw free
/// space, and the same the other way round: the larger of the two. A right pose puts no
/// surface where a beam passed; a wrong one that lays a room onto another of like shape
/// cannot help it, if only through a doorway.
///
/// Measured in `a`'s bearings: the share of the half-degree bearings in which `a` sees
/// `b`'s points that hold a conflicting run of them (a point and the next or the one before
/// in scan order): an isolated point is a mixed pixel or noise, a run is a surface, and a
/// thin post that `a` saw from afar in one bearing, or missed between two beams, weighs one
/// bearing however many of `b`'s points it holds from close by.
fn free_space_conflict(a: &Prepared, b: &Prepared, pose: &Pose2, points: usize) -> f64 {
    let share = |a: &Prepared, b: &Prepared, pose: &Pose2| {
        // A dense scan is thinned to about `points` in scan order: runs remain runs.
        let stride = (b.cloud.len() / points.max(1)).max(1);
        let looks: Vec<(usize, bool)> = b
            .cloud
            .iter()
            .step_by(stride)
            .map(|q| a.polar.look(&(pose * q)))
            .collect();
        let n = looks.len();
        let mut seen = vec![false; search::POLAR_BINS];
        let mut conflicting = vec![false; search::POLAR_BINS];
        for k in 0..n {
            let (bin, free) = looks[k];
            seen[bin] = true;
            if free && ((k > 0 && looks[k - 1].1) || (k + 1 < n && looks[k + 1].1)) {
                conflicting[bin] = true;
            }
        }
        let count = |v: &[bool]| v.iter().filter(|&&b| b).count();
        let (seen, conflicting) = (count(&seen), count(&conflicting));
        if seen == 0 || conflicting < MIN_CONFLICT_BEARINGS {
            0.0
        } else {
            conflicting as f64 / seen as f64
        }
    };
    share(a, b, pose).max(share(b, a, &pose.inverse()))
}

/// Poses around `pose` that a relative pose of covariance `cov` reaches within the
/// network's `gate` (χ²₃): a lattice 1 σ apart along the covariance's principal axes,
/// nearest first.
fn poses_within(pose: &Pose2, cov: &Matrix3<f64>, gate: f64) -> Vec<Pose2> {
    let e = nalgebra::SymmetricEigen::new(*cov);
    let axes: Vec<Vector3<f64>> = (0..3)
        .map(|k| e.eigenvectors.column(k) * e.eigenvalues[k].max(0.0).sqrt())
        .collect();
    let reach = gate.sqrt().floor() as i32;
    let mut steps: Vec<[i32; 3]> = Vec::new();
    for i in -reach..=reach {
        for j in -reach..=reach {
            for k in -reach..=reach {
                let d2 = f64::from(i * i + j * j + k * k);
                if d2 > 0.0 && d2 <= gate {
                    steps.push([i, j, k]);
                }
            }
        }
    }
    steps.sort_by_key(|s| s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    let [x, y, t] = xyt(pose);
    steps
        .iter()
        .map(|s| {
            let d =
                axes[0] * f64::from(s[0]) + axes[1] * f64::from(s[1]) + axes[2] * f64::from(s[2]);
            crate::model::pose2(x + d.x, y + d.y, wrap_angle(t + d.z))
        })
        .collect()
}

/// What a match is worth as a hypothesis.
#[derive(Debug, Clone, PartialEq)]
enum Worth {
    /// Every direction fixed to within `max_sigma_m` and `max_sigma_rad`: it can place a
    /// station.
    Strong,
    /// A direction the scans saw too little of (a corridor, parallel walls) is looser,
    /// within `max_weak_sigma_m`: it checks and adds to a placement, but places nothing.
    Weak,
    /// No hypothesis: why.
    Out(String),
}

/// How far a match's covariance and the free space both scans saw let it be believed.
fn worth(a: &Prepared, b: &Prepared, m: &Match, p: &Params) -> Worth {
    let c = &m.covariance;
    let sigma_xy = (0.5 * (c[(0, 0)] + c[(1, 1)])
        + (0.25 * (c[(0, 0)] - c[(1, 1)]).powi(2) + c[(0, 1)].powi(2)).sqrt())
    .sqrt();
    let sigma_theta = c[(2, 2)].sqrt();
    if !(sigma_xy <= p.max_weak_sigma_m && sigma_theta <= p.max_sigma_rad) {
        return Worth::Out(format!(
            "too weak: σ {sigma_xy:.3} m, {:.2}° (at most {} m, {:.2}°): the scans leave a direction unobserved",
            sigma_theta.to_degrees(),
            p.max_weak_sigma_m,
            p.max_sigma_rad.to_degrees()
        ));
    }
    let conflict = free_space_conflict(a, b, &m.pose, PAIR_TEST_POINTS);
    if conflict > p.max_free_share {
        return Worth::Out(format!(
            "{:.0} % of one scan's points lie where the other saw free space (at most {:.0} %)",
            100.0 * conflict,
            100.0 * p.max_free_share
        ));
    }
    if sigma_xy <= p.max_sigma_m {
        Worth::Strong
    } else {
        Worth::Weak
    }
}

/// Pairs within each block the placements say overlap and that were not tried, with the
/// placements' relative pose as their prior: the largest predicted overlaps first, until a
/// station has `loop_partners` accepted constraints (more add little but time).
fn loop_pairs(
    prepared: &[Option<Prepared>],
    grown: &network::Grown,
    hyps: &Hypotheses,
    p: &Params,
) -> Vec<(usize, usize, Option<Prior>)> {
    let n = prepared.len();
    let place = &grown.placements;
    let tried = &hyps.tried;
    let mut have = vec![0usize; n];
    for (h, v) in hyps.list.iter().zip(&grown.verdicts) {
        if *v == network::Verdict::Accepted {
            have[h.from] += 1;
            have[h.to] += 1;
        }
    }
    let candidates: Vec<(usize, usize, f64)> = (0..n)
        .into_par_iter()
        .flat_map_iter(|i| {
            let mut near: Vec<(usize, usize, f64)> = (i + 1..n)
                .filter(|&j| place[i].block == place[j].block && !tried.contains_key(&(i, j)))
                .filter_map(|j| {
                    let (a, b) = (prepared[i].as_ref()?, prepared[j].as_ref()?);
                    let rel = place[i].pose.inverse() * place[j].pose;
                    if rel.translation.vector.norm() > a.reach + b.reach {
                        return None;
                    }
                    let overlap =
                        predicted_overlap(a, b, &rel).min(predicted_overlap(b, a, &rel.inverse()));
                    (overlap >= p.loop_min_overlap).then_some((i, j, overlap))
                })
                .collect();
            near.sort_by(|a, b| b.2.total_cmp(&a.2).then(a.1.cmp(&b.1)));
            near.truncate(p.loop_partners.saturating_sub(have[i]));
            near
        })
        .collect();
    candidates
        .into_iter()
        .map(|(i, j, _)| {
            let pose = place[i].pose.inverse() * place[j].pose;
            let prior = Prior {
                pose,
                covariance: Matrix3::from_diagonal(&Vector3::new(
                    p.loop_prior_sigma_m.powi(2),
                    p.loop_prior_sigma_m.powi(2),
                    p.loop_prior_sigma_rad.powi(2),
                )),
                source: "network",
            };
            (i, j, Some(prior))
        })
        .collect()
}

/// Pairs across the blocks that a move of the prior (odometry, GNSS) joins, with the move
/// as their prior.
///
/// Where a move's own pair gave no match, its station was placed by the odometry alone,
/// and such a placement is refused when it puts surfaces where a placed station saw free
/// space: the odometry is a few centimetres and degrees off, the scans are not. That
/// refusal says the two stations saw the same surfaces. So the move carries each block's
/// frame into the other's, and the stations the two blocks have in view of each other
/// are registered with that prediction as their prior, its uncertainty the move's:
/// narrow searches, where the descriptor's partners would be searched over the scans'
/// whole extent. The largest predicted overlaps first, `loop_partners` per move.
fn bridging_pairs(
    prepared: &[Option<Prepared>],
    grown: &network::Grown,
    moves: &[(usize, usize, Prior)],
    tried: &BTreeMap<(usize, usize), Option<String>>,
    p: &Params,
) -> Vec<(usize, usize, Option<Prior>)> {
    let place = &grown.placements;
    let n = prepared.len();
    let none = Matrix3::zeros();
    let mut best: BTreeMap<(usize, usize), (f64, Prior)> = BTreeMap::new();
    for (i, j, odometry) in moves {
        let (i, j) = (*i, *j);
        let (a_block, b_block) = (place[i].block, place[j].block);
        let Some(moved_to) = prepared[j].as_ref() else {
            continue;
        };
        if a_block == b_block {
            continue;
        }
        // Stations of j's block near j, each as the move predicts it in i's frame.
        let mut found: Vec<(f64, usize, usize, Prior)> = (0..n)
            .into_par_iter()
            .filter_map(|k| {
                let jk = place[j].pose.inverse() * place[k].pose;
                (place[k].block == b_block && jk.translation.vector.norm() <= moved_to.reach)
                    .then_some((k, jk))
            })
            .flat_map_iter(|(k, jk)| {
                let at = odometry.pose * jk;
                let at_covariance =
                    compose_covariance(&odometry.pose, &odometry.covariance, &jk, &none);
                (0..n)
                    .filter(move |&a| place[a].block == a_block)
                    .filter_map(move |a| {
                        let (pa, pk) = (prepared[a].as_ref()?, prepared[k].as_ref()?);
                        let ai = place[a].pose.inverse() * place[i].pose;
                        let rel = ai * at;
                        if rel.translation.vector.norm() > pa.reach + pk.reach
                            || tried.contains_key(&(a.min(k), a.max(k)))
                        {
                            return None;
                        }
                        let overlap = predicted_overlap(pa, pk, &rel).min(predicted_overlap(
                            pk,
                            pa,
                            &rel.inverse(),
                        ));
                        if overlap < p.loop_min_overlap {
                            return None;
                        }
                        let covariance = compose_covariance(&ai, &none, &at, &at_covariance);
                        let prior = if a < k {
                            Prior {
                                pose: rel,
                                covariance,
                                source: "chain",
                            }
                        } else {
                            Prior {
                                pose: rel.inverse(),
                                covariance: network::inverse_covariance(&rel, &covariance),
                                source: "chain",
                            }
                        };
                        Some((overlap, a.min(k), a.max(k), prior))
                    })
            })
            .collect();
        found.sort_by(|x, y| y.0.total_cmp(&x.0).then((x.1, x.2).cmp(&(y.1, y.2))));
        for (overlap, a, k, prior) in found.into_iter().take(p.loop_partners) {
            let entry = best.entry((a, k)).or_insert((overlap, prior.clone()));
            if overlap > entry.0 {
                *entry = (overlap, prior);
            }
        }
    }
    best.into_iter()
        .map(|((a, k), (_, prior))| (a, k, Some(prior)))
        .collect()
}

/// Pairs that could join the blocks: for each station outside the largest block and
/// outside `skipped`, the stations of other blocks its descriptor ranks first, not yet
/// tried.
fn joining_pairs(
    prepared: &[Option<Prepared>],
    grown: &network::Grown,
    tried: &BTreeMap<(usize, usize), Option<String>>,
    skipped: &BTreeSet<usize>,
    p: &Params,
) -> Vec<(usize, usize, Option<Prior>)> {
    let n = prepared.len();
    let place = &grown.placements;
    let mut pairs: Vec<(usize, usize)> = (0..n)
        .into_par_iter()
        .filter(|&i| place[i].block != 0 && !skipped.contains(&place[i].block))
        .flat_map_iter(|i| {
            let mut ranked: Vec<(f64, usize)> = (0..n)
                .filter(|&j| place[j].block != place[i].block)
                .filter(|&j| !tried.contains_key(&(i.min(j), i.max(j))))
                .filter_map(|j| {
                    let (a, b) = (prepared[i].as_ref()?, prepared[j].as_ref()?);
                    Some((a.descriptor.similarity(&b.descriptor), j))
                })
                .collect();
            ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            ranked
                .into_iter()
                .take(p.descriptor_partners)
                .map(move |(_, j)| (i.min(j), i.max(j)))
        })
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    pairs.into_iter().map(|(i, j)| (i, j, None)).collect()
}

/// Registers the stations (see the module doc): the pairs the walk and the priors
/// suggest, then the network grown from them decides which to believe; with
/// [`Pairs::Loops`], the pairs its poses say overlap and those that could join its blocks
/// are registered in turn, and the network grown again, until nothing new is found.
pub fn register(stations: &[Station], priors: &Priors, p: &Params) -> Outcome {
    let n = stations.len();
    let prepared: Vec<Option<Prepared>> = stations.par_iter().map(|s| prepare(s, p)).collect();
    let mut hyps = Hypotheses {
        list: Vec::new(),
        matches: Vec::new(),
        tried: BTreeMap::new(),
    };
    let has_prior = priors.source != PriorSource::None;
    let initial = initial_pairs(n, p, has_prior);
    // The odometry's noise: given, or estimated from the consecutive pairs' matches.
    let default_noise = priors.noise.clone().unwrap_or_default();
    let with_prior = |list: &[(usize, usize)], noise: &prior::NoiseModel| {
        list.iter()
            .map(|&(i, j)| (i, j, priors.between(i, j, noise)))
            .collect::<Vec<_>>()
    };
    let records = register_pairs(&prepared, &with_prior(&initial, &default_noise), p);
    let noise = if priors.source == PriorSource::Odometry && priors.noise.is_none() {
        let residuals: Vec<(Pose2, Pose2)> = records
            .iter()
            .filter(|r| r.j == r.i + 1)
            .filter_map(|r| {
                let (m, _, _) = r.found.as_ref().ok()?.first()?;
                // A corridor's match copies the move along its axis: zero errors there
                // would shrink the estimate.
                if m.carries_move {
                    return None;
                }
                Some((prior::relative(&priors.poses, r.i, r.j)?, m.pose))
            })
            .collect();
        prior::NoiseModel::estimate(&residuals)
    } else {
        default_noise
    };
    hyps.add(demote_aliases(records, priors, &noise));
    let moves: Vec<(usize, usize, Prior)> = (1..n)
        .filter_map(|j| Some((j - 1, j, priors.between(j - 1, j, &noise)?)))
        .collect();
    for (i, j, prior) in &moves {
        hyps.add_prior(*i, *j, prior);
    }
    // Placed stations must not see through each other's surfaces; those that see each
    // other's agree with a placement silently.
    let check = |a: usize,
                 pa: &Pose2,
                 b: usize,
                 pb: &Pose2,
                 tolerance: &dyn Fn() -> Option<Matrix3<f64>>| {
        match (&prepared[a], &prepared[b]) {
            (Some(sa), Some(sb)) => seen(sa, pa, sb, pb, tolerance, p),
            _ => network::Seen::Overlap(0.0),
        }
    };
    let mut grown = network::grow(n, &hyps.list, &p.network, &check);
    if p.pairs == Pairs::Loops {
        let guesses = Params {
            global: global::GlobalParams {
                candidates: p.descriptor_candidates.min(p.global.candidates),
                ..p.global.clone()
            },
            ..p.clone()
        };
        for _ in 0..p.rounds {
            let loops = loop_pairs(&prepared, &grown, &hyps, p);
            let (joining, bridges) = if grown.blocks > 1 {
                // The odometry's bridges first: the descriptor's wide searches only for
                // the blocks no bridge is left to try for.
                let bridges = bridging_pairs(&prepared, &grown, &moves, &hyps.tried, p);
                let bridged: BTreeSet<usize> = bridges
                    .iter()
                    .flat_map(|&(a, b, _)| [grown.placements[a].block, grown.placements[b].block])
                    .collect();
                let joining = joining_pairs(&prepared, &grown, &hyps.tried, &bridged, p);
                (joining, bridges)
            } else {
                (Vec::new(), Vec::new())
            };
            if loops.is_empty() && joining.is_empty() && bridges.is_empty() {
                break;
            }
            let mut records = register_pairs(&prepared, &loops, p);
            records.extend(register_pairs(&prepared, &joining, &guesses));
            records.extend(register_pairs(&prepared, &bridges, p));
            hyps.add(records);
            grown = network::grow(n, &hyps.list, &p.network, &check);
        }
    }
    outcome(
        stations,
        &prepared,
        &hyps,
        &grown,
        Some(noise).filter(|_| priors.source == PriorSource::Odometry),
        p,
    )
}

/// The pairs registered first: consecutive (and skip-one) stations, or every pair, as
/// `p.pairs` says; every pair of a small survey without a prior.
fn initial_pairs(n: usize, p: &Params, has_prior: bool) -> Vec<(usize, usize)> {
    let mut initial: Vec<(usize, usize)> = match p.pairs {
        Pairs::Consecutive => (1..n).map(|j| (j - 1, j)).collect(),
        Pairs::SkipOne | Pairs::Loops => (1..n)
            .map(|j| (j - 1, j))
            .chain((2..n).map(|j| (j - 2, j)))
            .collect(),
        Pairs::All => (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect(),
    };
    // Without a prior a small survey is searched pair by pair: it costs seconds, and no
    // ranking can be surer than the search itself.
    if p.pairs == Pairs::Loops && !has_prior && n <= p.all_pairs_up_to {
        initial = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
    }
    initial.sort_unstable();
    initial.dedup();
    initial
}

/// What stations a (at `pa`) and b (at `pb`) make of each other: a conflict where one's
/// points lie in the other's free space beyond what the priors between them allow
/// (`tolerance`), else their predicted overlap.
fn seen(
    sa: &Prepared,
    pa: &Pose2,
    sb: &Prepared,
    pb: &Pose2,
    tolerance: &dyn Fn() -> Option<Matrix3<f64>>,
    p: &Params,
) -> network::Seen {
    let rel = pa.inverse() * pb;
    if rel.translation.vector.norm() > sa.reach + sb.reach {
        return network::Seen::Overlap(0.0);
    }
    let conflict = free_space_conflict(sa, sb, &rel, NETWORK_TEST_POINTS);
    if conflict > p.max_free_share {
        let free_nearby = tolerance().is_some_and(|cov| {
            poses_within(&rel, &cov, p.network.gate)
                .iter()
                .any(|q| free_space_conflict(sa, sb, q, NETWORK_TEST_POINTS) <= p.max_free_share)
        });
        // Nothing said either way: the priors between the two allow a pose that agrees.
        if free_nearby {
            return network::Seen::Overlap(0.0);
        }
        return network::Seen::Conflict(format!(
            "{:.0} % of one scan's points lie where the other saw free space",
            100.0 * conflict
        ));
    }
    network::Seen::Overlap(predicted_overlap(sa, sb, &rel).min(predicted_overlap(
        sb,
        sa,
        &rel.inverse(),
    )))
}

/// The constraints the network accepted (a prior only where no match of its pair was),
/// every pair and hypothesis that gave none with why, and each station's place.
fn outcome(
    stations: &[Station],
    prepared: &[Option<Prepared>],
    hyps: &Hypotheses,
    grown: &network::Grown,
    noise: Option<prior::NoiseModel>,
    p: &Params,
) -> Outcome {
    let id = |k: usize| stations[k].id;
    let mut out = Outcome {
        blocks: grown.blocks,
        noise,
        pairs_tried: hyps.tried.len(),
        ..Outcome::default()
    };
    // Each pair's accepted match. A prior the network accepted where a match holds the move
    // too adds nothing, except the odometry: it is an observation of its own and observes
    // what the match barely does, unless the two contradict each other. A match that
    // carries the move (a corridor's, along its axis) holds it already: written beside
    // it, the odometry would count twice there.
    let matched: BTreeMap<(usize, usize), &Match> = hyps
        .list
        .iter()
        .zip(&grown.verdicts)
        .zip(&hyps.matches)
        .filter(|((_, v), (m, _))| **v == network::Verdict::Accepted && m.correspondences > 0)
        .map(|((h, _), (m, _))| ((h.from, h.to), m))
        .collect();
    let written = |h: &network::Hypothesis, verdict: &network::Verdict, m: &Match, how: &str| {
        let own_match = matched.get(&(h.from, h.to));
        if how == "odometry" {
            let agrees = own_match.is_some_and(|own| {
                !own.carries_move
                    && network::disagreement(&own.pose, &own.covariance, &h.pose, &h.covariance)
                        <= p.network.gate
            });
            if agrees {
                return true;
            }
        }
        *verdict == network::Verdict::Accepted && (m.correspondences > 0 || own_match.is_none())
    };
    let mut per_station = vec![0usize; stations.len()];
    let mut matched_poses = Vec::new();
    for ((h, verdict), (m, how)) in hyps.list.iter().zip(&grown.verdicts).zip(&hyps.matches) {
        let consecutive = h.to == h.from + 1;
        match verdict {
            _ if written(h, verdict, m, how) => {
                let (Some(a), Some(b)) = (&prepared[h.from], &prepared[h.to]) else {
                    continue;
                };
                per_station[h.from] += 1;
                per_station[h.to] += 1;
                if m.correspondences > 0 {
                    matched_poses.push((h.from, h.to, m.pose));
                }
                out.constraints.push(constraint(a, b, m, how));
            }
            // A prior the pair's own match stands for.
            network::Verdict::Accepted => {}
            network::Verdict::Rejected(reason) | network::Verdict::Unused(reason) => {
                out.rejected.push(Rejected {
                    from: id(h.from),
                    to: id(h.to),
                    consecutive,
                    stage: if matches!(verdict, network::Verdict::Rejected(_)) {
                        "network"
                    } else {
                        "unused"
                    },
                    reason: format!("{how}: {reason}"),
                });
            }
        }
    }
    out.rejected.extend(registration_failures(stations, hyps));
    out.scan_covariances = scan_covariances(prepared, &matched_poses, p);
    out.stations = station_rows(stations, grown, &per_station);
    out
}

/// The pairs whose registration gave no pose, with why.
fn registration_failures<'a>(
    stations: &'a [Station],
    hyps: &'a Hypotheses,
) -> impl Iterator<Item = Rejected> + 'a {
    hyps.tried.iter().filter_map(|(&(i, j), failure)| {
        failure.as_ref().map(|reason| Rejected {
            from: stations[i].id,
            to: stations[j].id,
            consecutive: j == i + 1,
            stage: "registration",
            reason: reason.clone(),
        })
    })
}

/// Each station's row of the network: its block, support, constraints written and
/// whether it could be placed two ways.
fn station_rows(
    stations: &[Station],
    grown: &network::Grown,
    constraints: &[usize],
) -> Vec<StationNetwork> {
    grown
        .placements
        .iter()
        .enumerate()
        .map(|(k, pl)| StationNetwork {
            station: stations[k].id,
            block: pl.block,
            support: pl.support,
            constraints: constraints[k],
            ambiguous: pl.ambiguous,
        })
        .collect()
}

/// Each station's scan covariance from the overlaps of its matched constraints (`from`,
/// `to`, pose of `to` in `from`): a station's beams that the match at that pose uses, at
/// the first level's d_area, where the scans' segments meet.
fn scan_covariances(
    prepared: &[Option<Prepared>],
    matched: &[(usize, usize, Pose2)],
    p: &Params,
) -> Vec<ScanCovariance> {
    let level = level(p, p.d_area);
    let used: Vec<[(usize, Vec<bool>); 2]> = matched
        .par_iter()
        .filter_map(|&(i, j, pose)| {
            let (a, b) = (prepared[i].as_ref()?, prepared[j].as_ref()?);
            let sides = level_sides(a, b, 0, 1, p);
            let [of_to, of_from] =
                <[Vec<bool>; 2]>::try_from(plicp::correspondences(&sides, &pose, &level)).ok()?;
            Some([(j, of_to), (i, of_from)])
        })
        .collect();
    let mut overlaps: Vec<Vec<Vec<bool>>> = vec![Vec::new(); prepared.len()];
    for (station, mask) in used.into_iter().flatten() {
        overlaps[station].push(mask);
    }
    prepared
        .iter()
        .zip(&overlaps)
        .filter_map(|(s, overlaps)| {
            let s = s.as_ref()?;
            let (covariance, lines) = plicp::shared_covariance(
                &s.features.lines,
                s.clustered.beams(),
                p.min_segment_length,
                overlaps,
            );
            Some(ScanCovariance {
                stamp_ns: s.stamp_ns,
                station: s.id,
                covariance: mat3(&covariance),
                lines,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::simulate::laser::LaserModel;
    use crate::model::world::{Wall, World};
    use rand::SeedableRng;

    /// One sweep of the UTM-30LX from inside a 6 × 4 m room with range noise `sigma`, as
    /// the simulator makes it, without σ (a single sweep carries none).
    fn room_sweep(sigma: f64) -> Scan {
        room_sweep_at(&Pose2::identity(), sigma)
    }

    /// The same sweep from `at` in the room.
    fn room_sweep_at(at: &Pose2, sigma: f64) -> Scan {
        let corner = |x, y| Point2::new(x, y);
        let c = [
            corner(-3.0, -2.0),
            corner(3.0, -2.0),
            corner(3.0, 2.0),
            corner(-3.0, 2.0),
        ];
        let world = World {
            walls: (0..4)
                .map(|k| Wall {
                    a: c[k],
                    b: c[(k + 1) % 4],
                })
                .collect(),
            obstacles: Vec::new(),
            crs: None,
            perimeter: Vec::new(),
        };
        let laser = LaserModel {
            sigma,
            ..LaserModel::preset("utm-30lx").unwrap()
        };
        let exact = world.cast(at, &laser.layout());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        laser.scan(&laser.sweep(&exact, &mut rng), 0)
    }

    #[test]
    fn the_poses_a_prior_allows_fill_its_gate_nearest_first() {
        let nominal = crate::model::pose2(2.0, -1.0, 0.3);
        let cov = Matrix3::new(0.04, 0.01, 0.001, 0.01, 0.02, -0.0005, 0.001, -0.0005, 1e-4);
        let information = cov.try_inverse().unwrap();
        let poses = poses_within(&nominal, &cov, 16.27);
        // Every lattice point 0 < i² + j² + k² ≤ 16 of steps −4…4.
        let expected = (-4i32..=4)
            .flat_map(|i| {
                (-4i32..=4).flat_map(move |j| (-4i32..=4).map(move |k| i * i + j * j + k * k))
            })
            .filter(|&d| d > 0 && d <= 16)
            .count();
        assert_eq!(poses.len(), expected);
        let [x0, y0, t0] = xyt(&nominal);
        let mut last = 0.0;
        for q in &poses {
            let [x, y, t] = xyt(q);
            let d = Vector3::new(x - x0, y - y0, wrap_angle(t - t0));
            let m2 = (d.transpose() * information * d)[0];
            // Whole σ steps along the principal axes, within the gate, nearest first.
            assert!((m2 - m2.round()).abs() < 1e-6 && m2 <= 16.27 + 1e-9, "{m2}");
            assert!(m2 >= last - 1e-9);
            last = m2;
        }
        assert!((last - 16.0).abs() < 1e-6);
    }

    #[test]
    fn a_corridor_s_unobserved_axis_gets_no_information_and_the_rest_stays_exact() {
        // A corridor at 30°: 1 km along it (what a match reports for a direction it does
        // not observe), 1 mm across, 0.1 mrad in heading.
        let (s, c) = 30f64.to_radians().sin_cos();
        let r = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let covariance = r * Matrix3::from_diagonal(&Vector3::new(1e6, 1e-6, 1e-8)) * r.transpose();
        let information = inverse_psd(&covariance);
        let (along, across) = (Vector3::new(c, s, 0.0), Vector3::new(-s, c, 0.0));
        assert!(nalgebra::SymmetricEigen::new(information).eigenvalues.min() >= 0.0);
        assert!((information * along).norm() < 1e-6, "{information}");
        let seen = (across.transpose() * information * across)[0];
        assert!((seen / 1e6 - 1.0).abs() < 1e-3, "{seen}");
        assert!((information[(2, 2)] / 1e8 - 1.0).abs() < 1e-3);
    }

    #[test]
    fn a_corridor_match_takes_one_odometry_move_along_its_axis_and_nothing_from_other_priors() {
        // A corridor at 30°: the scans fix 20 µm across it and 0.001° in heading, and say
        // nothing along it.
        let (s, c) = 30f64.to_radians().sin_cos();
        let r = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        let along = Vector3::new(c, s, 0.0);
        let matched = Match {
            pose: crate::model::pose2(1.0, 0.5, 0.01),
            covariance: r
                * Matrix3::from_diagonal(&Vector3::new(0.0, 4e-10, 3e-10))
                * r.transpose(),
            iterations: 3,
            correspondences: 2000,
            inlier_ratio: 0.9,
            rms: 0.002,
            s0: 1.0,
            degenerate: true,
            unobserved: Some(along),
            carries_move: false,
        };
        // The odometry has the station 3 cm further along, 1 cm aside, σ 2 cm.
        let moved = along * 0.03 + Vector3::new(-s, c, 0.0) * 0.01;
        let prior = |source| Prior {
            pose: crate::model::pose2(1.0 + moved.x, 0.5 + moved.y, 0.012),
            covariance: Matrix3::from_diagonal(&Vector3::new(4e-4, 4e-4, 1e-4)),
            source,
        };
        let taken = defer_to_prior(matched.clone(), &prior("odometry"));
        let [x, y, t] = xyt(&taken.pose);
        // Along the axis the odometry's value, across and in heading the scans'.
        assert!((x - (1.0 + 0.03 * c)).abs() < 1e-12 && (y - (0.5 + 0.03 * s)).abs() < 1e-12);
        assert!((t - 0.01).abs() < 1e-15, "{t}");
        let local = r.transpose() * taken.covariance * r;
        assert!((local[(0, 0)] - 4e-4).abs() < 1e-15, "{local}");
        assert!((local[(1, 1)] - 4e-10).abs() < 1e-18, "{local}");
        assert!((local[(2, 2)] - 3e-10).abs() < 1e-18, "{local}");
        assert!(taken.covariance.cholesky().is_some(), "positive definite");
        assert!(taken.unobserved.is_none() && taken.carries_move);
        // A chain of moves, GNSS or a seed observes nothing the match may claim.
        for source in ["chain", "gnss", "network", "identity"] {
            let kept = defer_to_prior(matched.clone(), &prior(source));
            let local = r.transpose() * kept.covariance * r;
            assert!(local[(0, 0)] > 1e5, "{source}: {local}");
            assert!(!kept.carries_move, "{source}");
        }
    }

    #[test]
    fn a_scan_without_sigma_gets_the_sigma_its_segments_show() {
        let p = Params::default();
        let fp = features::Params {
            d_line: p.d_line,
            ..p.features.clone()
        };
        for truth in [0.002, 0.02] {
            let c = clustered_with_own_sigma(&room_sweep(truth), &fp, &p);
            let mut sigmas: Vec<f64> = c.beams().iter().map(|b| b.sigma).collect();
            sigmas.sort_by(f64::total_cmp);
            let median = sigmas[sigmas.len() / 2];
            // 1440 beams on four walls: the estimate is good to a few per cent.
            assert!(
                (median / truth - 1.0).abs() < 0.1,
                "σ {truth} estimated as {median}"
            );
        }
    }

    /// Four stations in one room, split by the network into blocks {0, 2} and {1, 3}, and
    /// the odometry's move 0 → 1 between them.
    #[test]
    fn a_move_between_two_blocks_carries_one_block_s_frame_into_the_other_s() {
        let p = Params {
            range_sigma: Some(0.002),
            ..Params::default()
        };
        let truth = [
            crate::model::pose2(-1.5, -0.5, 0.0),
            crate::model::pose2(1.5, 0.5, 0.8),
            crate::model::pose2(0.0, 1.0, -0.5),
            crate::model::pose2(2.0, -1.0, 2.0),
        ];
        let prepared: Vec<Option<Prepared>> = truth
            .iter()
            .enumerate()
            .map(|(k, at)| {
                let station = Station {
                    id: k as u32,
                    name: format!("S{k}"),
                    start_ns: k as u64,
                    end_ns: k as u64,
                    scans_fused: 1,
                    scan: Some(room_sweep_at(at, 0.002)),
                };
                prepare(&station, &p)
            })
            .collect();
        let relative = |a: usize, b: usize| truth[a].inverse() * truth[b];
        let placement = |block, pose| network::Placement {
            block,
            pose,
            support: 1,
            ambiguous: false,
        };
        let grown = network::Grown {
            placements: vec![
                placement(0, Pose2::identity()),
                placement(1, Pose2::identity()),
                placement(0, relative(0, 2)),
                placement(1, relative(1, 3)),
            ],
            verdicts: Vec::new(),
            blocks: 2,
        };
        let sigma = Matrix3::from_diagonal(&Vector3::new(0.02f64.powi(2), 0.02f64.powi(2), 1e-4));
        let odometry = |i, j| Prior {
            pose: relative(i, j),
            covariance: sigma,
            source: "odometry",
        };
        let tried = BTreeMap::from([((0, 1), None)]);
        let pairs = bridging_pairs(&prepared, &grown, &[(0, 1, odometry(0, 1))], &tried, &p);
        let found: Vec<(usize, usize)> = pairs.iter().map(|&(a, b, _)| (a, b)).collect();
        // Every pair across the blocks but the move's own, tried already.
        assert_eq!(found, vec![(0, 3), (1, 2), (2, 3)]);
        for (a, b, prior) in &pairs {
            let prior = prior.as_ref().expect("a bridge has a prior");
            let off = relative(*a, *b).inverse() * prior.pose;
            assert!(off.translation.vector.norm() < 1e-9, "{a} → {b}: {off:?}");
            assert!(off.rotation.angle().abs() < 1e-9);
            // The move's uncertainty, carried to the pair: never surer than the move.
            let e = prior.covariance.symmetric_eigenvalues();
            assert!(e.min() > 0.0 && prior.covariance[(2, 2)] >= 1e-4 * (1.0 - 1e-9));
        }
        // A move within one block bridges nothing.
        let within = bridging_pairs(&prepared, &grown, &[(0, 2, odometry(0, 2))], &tried, &p);
        assert!(within.is_empty());
    }
}
