//! `stopgo register`: the rigid transform between pairs of stations, with its information
//! matrix and how it was found. Consecutive stations always, and every other pair whose
//! scans overlap, so that `adjust` can close loops.

pub mod features_match;
pub mod global;
pub mod plicp;
pub mod prior;

use crate::algo::features;
use crate::model::pose::mat3_to_array as mat3;
use crate::model::wrap_angle;
use crate::model::{Constraint, LineSegment, Pose2, Station, xyt};
use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use plicp::{
    LevelParams, Match, ScanPoint, SegmentIndex, Side, Weighting, match_level, orientation_spread,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

/// How a pair is registered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
    /// Range σ of beams whose scan carries none, m.
    pub range_sigma: f64,
    /// Non-consecutive pairs are tried when their stations are estimated this close, m.
    pub loop_distance: f64,
    /// At most this many non-consecutive partners per station (the nearest).
    pub loop_partners: usize,
    /// Non-consecutive pairs are tried only when the chained estimate between them is this
    /// certain (position σ, m): a vaguer prior lets repeated structure (parallel walls,
    /// door rows) pull the match into a false minimum that fits as well as the true one.
    pub loop_max_sigma: f64,
    /// Skip-one pairs (i → i + 2) are tried whatever their distance and certainty: they
    /// bridge a consecutive pair that failed. Off, they are tried as any other loop pair.
    pub skip_one: bool,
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
            range_sigma: 0.01,
            loop_distance: 5.0,
            loop_partners: 4,
            loop_max_sigma: 0.05,
            skip_one: true,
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
    /// `odometry`, `gnss`, `chain`, `identity`.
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
/// it: the match takes the prior's value there, and its variance there is the prior's.
/// The covariance says so instead of claiming what the scans cannot give.
fn defer_to_prior(mut m: Match, prior: &Prior) -> Match {
    if !m.degenerate {
        return m;
    }
    // Compare translation and rotation at a typical range of 5 m.
    let s = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 5.0));
    let e = nalgebra::SymmetricEigen::new(s * m.covariance * s);
    let k = e.eigenvalues.imax();
    let u = s.try_inverse().unwrap_or_else(Matrix3::identity) * e.eigenvectors.column(k);
    let u = u / u.norm();
    let [x, y, t] = xyt(&m.pose);
    let [px, py, pt] = xyt(&prior.pose);
    let toward = u * u.dot(&Vector3::new(px - x, py - y, wrap_angle(pt - t)));
    m.pose = crate::model::pose2(x + toward.x, y + toward.y, wrap_angle(t + toward.z));
    let along = (u.transpose() * prior.covariance * u)[0];
    m.covariance += u * u.transpose() * along;
    m
}

/// χ²₃ at 99.9 %.
const CHI2_3_999: f64 = 16.27;

/// The coarse levels match every 8th point of each scan, and the fine levels a finer one
/// follows every 4th: they only bring the pose within the next level's reach (every 8th
/// there costs the last level more iterations than it saves, and worse minima).
const COARSE_STRIDE: usize = 8;
const ROUGH_STRIDE: usize = 4;

/// A pair that could not be registered.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rejected {
    pub from: u32,
    pub to: u32,
    pub consecutive: bool,
    pub reason: String,
}

/// All constraints found and the pairs rejected.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    pub constraints: Vec<Constraint>,
    pub rejected: Vec<Rejected>,
}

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

fn prepare(station: &Station, p: &Params) -> Option<Prepared> {
    let scan = station.scan.as_ref()?;
    let fp = features::Params {
        d_line: p.d_line,
        ..p.features.clone()
    };
    let clustered = features::Clustered::new(scan, p.range_sigma, &fp);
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
        p.range_sigma
    } else {
        *sigmas.select_nth_unstable_by(middle, f64::total_cmp).1
    };
    Some(Prepared {
        id: station.id,
        stamp_ns: station.start_ns,
        points,
        features: clustered.features(),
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

/// Registers `to` against `from`, starting at `prior`: coarse levels on a sparse cloud,
/// then d_area and d_line halved while the segments still fix every direction.
fn match_pair(from: &Prepared, to: &Prepared, prior: &Prior, p: &Params) -> Result<Match, String> {
    let mut pose = prior.pose;
    let info = prior
        .covariance
        .try_inverse()
        .unwrap_or_else(Matrix3::zeros);
    let anchor = (&prior.pose, &info);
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
        let sides = [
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
        ];
        match_level(&sides, pose, anchor, &params, !is_rough)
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
    let m = defer_to_prior(m, prior);
    let m2 = prior_disagreement(&m, prior);
    if m2 > CHI2_3_999 {
        return Err(format!(
            "the match contradicts its {} prior (Mahalanobis² {m2:.0} > {CHI2_3_999})",
            prior.source
        ));
    }
    Ok(m)
}

/// Registers a pair by `p.method`: a search without prior (`global`, `features`) first
/// where asked, or in `auto` where the prior is no more than a guess, then `plicp`.
fn match_with_method(
    from: &Prepared,
    to: &Prepared,
    prior: &Prior,
    p: &Params,
) -> Result<(Match, &'static str), String> {
    let method = match p.method {
        // No prior: search.
        Method::Auto if prior.source == "identity" => Method::Global,
        Method::Auto => Method::Plicp,
        m => m,
    };
    let refine = |pose: Pose2, sigma_t: f64, sigma_r: f64, source: &'static str| Prior {
        pose,
        covariance: Matrix3::from_diagonal(&Vector3::new(
            sigma_t * sigma_t,
            sigma_t * sigma_t,
            sigma_r * sigma_r,
        )),
        source,
    };
    match method {
        Method::Auto | Method::Plicp => match_pair(from, to, prior, p).map(|m| (m, "plicp")),
        Method::Global => {
            let cloud = |q: &Prepared| q.points.iter().map(|s| s.p).collect::<Vec<_>>();
            let g = global::global_match(
                &cloud(from),
                from.lines(0, p),
                &cloud(to),
                &prior.pose,
                &p.global,
            )
            .ok_or("global search found no pose scoring above its minimum")?;
            let step = p.global.resolution_m;
            let seeded = |pose| {
                let seed = refine(pose, 2.0 * step, (2.0 * step / 5.0).max(0.01), "global");
                match_pair(from, to, &seed, p)
            };
            // Where the best itself does not register, that is the reason, ambiguous or not.
            let best = seeded(g.pose)?;
            if g.ambiguous {
                // On the grid, the runner-up is often the best's own shoulder (a few cells
                // or degrees past the excluded neighbourhood, where near points still fit):
                // refined, it comes back to the best, and then there is one pose, not two.
                // A runner-up that point-to-line matching cannot register from (too little
                // overlap, or it walks off its seed) is no minimum of the fit: no alternative.
                let one_pose = match g.runner_up_pose.map(seeded) {
                    Some(Ok(b)) => {
                        let d = best.pose.inverse() * b.pose;
                        d.translation.vector.norm() <= p.global.distinct_m
                            && d.rotation.angle().abs() <= p.global.distinct_rad
                    }
                    Some(Err(_)) | None => true,
                };
                if !one_pose {
                    return Err(format!(
                        "ambiguous: best score {:.3} vs runner-up {:.3} at a distinct pose",
                        g.score, g.runner_up
                    ));
                }
            }
            Ok((best, "global+plicp"))
        }
        Method::Features => {
            let f = features_match::feature_match(
                &from.features,
                &to.features,
                &prior.pose,
                &p.feature_match,
            )
            .ok_or("too few corners and jump edges pair up")?;
            let seed = refine(f.pose, 0.02 + 3.0 * f.rms, 0.01, "features");
            match_pair(from, to, &seed, p).map(|m| (m, "features+plicp"))
        }
    }
}

/// A constraint that is only the prior (odometry), for a pair the scans could not register.
fn prior_constraint(from: &Prepared, to: &Prepared, prior: &Prior) -> Constraint {
    let m = Match {
        pose: prior.pose,
        covariance: prior.covariance,
        iterations: 0,
        correspondences: 0,
        inlier_ratio: 0.0,
        rms: 0.0,
        s0: 1.0,
        degenerate: false,
    };
    constraint(from, to, &m, prior.source)
}

fn constraint(from: &Prepared, to: &Prepared, m: &Match, method: &str) -> Constraint {
    let [x, y, theta] = xyt(&m.pose);
    // The match's covariance is of (x, y, θ) in `from`'s frame; a constraint's information
    // is of the error in the measurement's own frame, as g2o and the adjustment define it
    // (T ∘ exp(ε)): ε_xy = Rᵀ·δ_xy.
    let (s, c) = theta.sin_cos();
    let j = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    let info = (j * m.covariance * j.transpose())
        .try_inverse()
        .unwrap_or_else(nalgebra::Matrix3::zeros);
    Constraint {
        stamp_ns: to.stamp_ns,
        from: from.id,
        to: to.id,
        x,
        y,
        theta,
        information: mat3(&(0.5 * (info + info.transpose()))),
        method: method.to_string(),
        iterations: m.iterations,
        inlier_ratio: m.inlier_ratio,
        rms: m.rms,
        s0: m.s0,
        correspondences: m.correspondences as u32,
        degenerate: m.degenerate,
    }
}

/// A registered pair (its constraint and match) or why it was rejected.
type PairResult = Result<(Constraint, Match), String>;

/// Registers the stations: consecutive pairs from `prior(i, j)`, then the overlapping
/// non-consecutive pairs from the poses and covariances chained along the consecutive ones.
pub fn register(
    stations: &[Station],
    prior: impl Fn(usize, usize) -> Prior + Sync,
    p: &Params,
) -> Outcome {
    let prepared: Vec<Option<Prepared>> = stations.par_iter().map(|s| prepare(s, p)).collect();
    let mut out = Outcome::default();
    let run = |i: usize, j: usize, guess: &Prior| -> PairResult {
        let (Some(a), Some(b)) = (&prepared[i], &prepared[j]) else {
            return Err("a station has no scan".into());
        };
        let (m, method) = match_with_method(a, b, guess, p)?;
        Ok((constraint(a, b, &m, method), m))
    };
    let consecutive: Vec<(usize, Prior, PairResult)> = (1..stations.len())
        .into_par_iter()
        .map(|j| {
            let guess = prior(j - 1, j);
            let r = run(j - 1, j, &guess);
            (j, guess, r)
        })
        .collect();
    // Each step of the chain: the match where it succeeded, else its prior.
    let mut steps: Vec<(Pose2, Matrix3<f64>)> = vec![(Pose2::identity(), Matrix3::zeros())];
    for (j, guess, r) in consecutive {
        steps.push(match r {
            Ok((c, m)) => {
                out.constraints.push(c);
                (m.pose, m.covariance)
            }
            Err(reason) => {
                out.rejected.push(Rejected {
                    from: stations[j - 1].id,
                    to: stations[j].id,
                    consecutive: true,
                    reason,
                });
                // Wheel odometry is a measurement in its own right: with its honest
                // covariance it keeps the network connected where the scans could not.
                if guess.source == "odometry" {
                    if let (Some(a), Some(b)) = (&prepared[j - 1], &prepared[j]) {
                        out.constraints.push(prior_constraint(a, b, &guess));
                    }
                }
                (guess.pose, guess.covariance)
            }
        });
    }
    let mut poses = vec![Pose2::identity(); stations.len()];
    for j in 1..stations.len() {
        poses[j] = poses[j - 1] * steps[j].0;
    }
    let chained = |i: usize, j: usize| -> Prior {
        let (mut pose, mut cov) = (Pose2::identity(), Matrix3::zeros());
        for (step, step_cov) in &steps[i + 1..=j] {
            cov = compose_covariance(&pose, &cov, step, step_cov);
            pose *= step;
        }
        Prior {
            pose,
            covariance: cov,
            source: "chain",
        }
    };
    let mut loops = Vec::new();
    for i in 0..stations.len() {
        let pi = Point2::from(poses[i].translation.vector);
        let mut near: Vec<(f64, usize)> = (i + 2..stations.len())
            .map(|j| ((Point2::from(poses[j].translation.vector) - pi).norm(), j))
            .filter(|(d, _)| *d <= p.loop_distance)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut partners: Vec<usize> = near.iter().take(p.loop_partners).map(|&(_, j)| j).collect();
        if p.skip_one && i + 2 < stations.len() && !partners.contains(&(i + 2)) {
            partners.push(i + 2);
        }
        loops.extend(partners.into_iter().map(|j| (i, j)));
    }
    let loops: Vec<(usize, usize, Prior)> = loops
        .into_iter()
        .map(|(i, j)| (i, j, chained(i, j)))
        // Skip-one pairs always: they bridge a consecutive pair that failed.
        .filter(|(i, j, c)| {
            (p.skip_one && *j == i + 2)
                || (c.covariance[(0, 0)] + c.covariance[(1, 1)]).sqrt() <= p.loop_max_sigma
        })
        .collect();
    let results: Vec<(usize, usize, PairResult)> = loops
        .into_par_iter()
        .map(|(i, j, c)| (i, j, run(i, j, &c)))
        .collect();
    for (i, j, r) in results {
        match r {
            Ok((c, _)) => out.constraints.push(c),
            Err(reason) => out.rejected.push(Rejected {
                from: stations[i].id,
                to: stations[j].id,
                consecutive: false,
                reason,
            }),
        }
    }
    out
}
