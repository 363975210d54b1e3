//! The adjustment with the walls as unknowns: every station's line segments are
//! observations of the wall faces they lie on, and the faces' lines are adjusted with the
//! poses.
//!
//! Why: a registration constraint is made of its two scans' range noise, so constraints
//! sharing a station are correlated, and how much depends on what the two partners see in
//! common; no one error term per scan models it (the loops close better than the
//! constraints say, s0 ≈ 0.8 on clean data). A segment's (α, r) is fitted to points of
//! its own, each beam in one segment only, so the segments of all stations are
//! independent observations and their covariances from the fit are the whole story. The
//! faces are found by [`walls::group`] at the poses of the constraints' adjustment.
//!
//! Model: a face is the line `x cos α + y sin α = r` in the survey frame (about an origin
//! near the stations, so that r stays small); station i at (x, y, θ) sees it at
//! α' = α − θ, r' = r − (x cos α + y sin α), with the normal flipped when the station is
//! on its other side (r' < 0: α' + π, −r'). Odometry-only constraints join as relative
//! poses. The datum station is held. Gauss-Newton on poses and faces together (each face
//! a block of the sparse Cholesky after the poses, ordered with them by AMD), then
//! Baarda's data snooping on the segments one at a time, the global test, redundancy
//! numbers and the poses' and faces' covariances from the sparse inverse.

use super::graph::Linearized;
use super::marginals::SparseInverse;
use super::solver::System;
use super::{
    Counts, GlobalTest, Observation, ObservationStats, Test, Xyt, critical_w, global_test,
    observation_test, stats,
};
use crate::algo::walls;
use crate::error::{Error, Result};
use crate::model::pose::mat3_to_array;
use crate::model::{Features, PoseRecord, wrap_angle};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::f64::consts::PI;

/// How the adjustment with the walls as unknowns runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// How segments are grouped into faces.
    pub faces: walls::Params,
    /// Baarda data snooping on the segments (and the other observations).
    pub snooping: bool,
    pub snooping_alpha: f64,
    pub max_rejections: usize,
    pub global_alpha: f64,
    /// Most Gauss-Newton iterations per adjustment.
    pub max_iterations: u32,
    /// A segment observes a line only when its points' misfit about it passes the χ² test
    /// at this level: a row of radiator columns or a curved face fitted as a line is not
    /// one wall seen from everywhere.
    pub straightness_alpha: f64,
}

impl Default for Params {
    fn default() -> Self {
        let engine = super::Params::default();
        Params {
            faces: walls::Params::default(),
            snooping: engine.snooping,
            snooping_alpha: engine.snooping_alpha,
            max_rejections: engine.max_rejections,
            global_alpha: engine.global_alpha,
            max_iterations: 50,
            straightness_alpha: 0.001,
        }
    }
}

/// An adjusted face.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaceLine {
    /// Normal direction, rad, and distance from the survey frame's origin, m.
    pub alpha: f64,
    pub r: f64,
    /// Covariance of (α, r), row-major.
    pub covariance: [f64; 4],
    /// Stations whose segments observe it (kept ones), ascending.
    pub stations: Vec<u32>,
}

/// What became of one segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sighting {
    pub station: u32,
    /// Index among the station's lines.
    pub line: u32,
    /// Index among the outcome's faces.
    pub face: usize,
    #[serde(flatten)]
    pub stats: ObservationStats,
}

/// The adjusted poses and faces with their statistics.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// In the order of the input poses; poses outside the problem keep their input values.
    pub poses: Vec<Xyt>,
    /// Covariance of each pose (σ₀ = 1), zero for the datum and poses outside the problem.
    pub covariances: Vec<[f64; 9]>,
    /// Whether the pose took part (block 0 of the constraints' adjustment).
    pub adjusted: Vec<bool>,
    /// Whether the pose is adjusted and no error that nothing checks moves it (a held pose
    /// is not: it is the datum).
    pub controlled: Vec<bool>,
    pub faces: Vec<FaceLine>,
    pub sightings: Vec<Sighting>,
    /// The observations of the poses besides the segments (odometry constraints; GNSS
    /// antennas and headings in `georef`), by the caller's index, and their statistics.
    pub pose_observations: Vec<(usize, ObservationStats)>,
    pub s0: f64,
    pub global_test: Option<GlobalTest>,
    pub counts: Counts,
    pub iterations: u32,
    pub converged: bool,
}

/// A segment as an observation of its face from its pose.
#[derive(Debug, Clone)]
struct Obs {
    pose: usize,
    face: usize,
    station: u32,
    line: u32,
    measured: Vector2<f64>,
    information: Matrix2<f64>,
    /// Ω = W·Wᵀ (W lower, Cholesky).
    root: Matrix2<f64>,
    /// The station sees the face's normal reversed.
    flipped: bool,
    /// Removed by data snooping.
    rejected: bool,
    /// Not rejected, and its face is seen from two stations.
    active: bool,
}

/// The residual (predicted − measured) of a sighting and its Jacobians with respect to the
/// pose (x, y, θ) and the face (α, r). `pose` is relative to the origin.
fn predict(
    obs: &Obs,
    pose: &Xyt,
    face: &Vector2<f64>,
) -> (Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>) {
    let (s, c) = face[0].sin_cos();
    let sign = if obs.flipped { -1.0 } else { 1.0 };
    let alpha = face[0] - pose[2] + if obs.flipped { PI } else { 0.0 };
    let r = sign * (face[1] - (pose[0] * c + pose[1] * s));
    let residual = Vector2::new(wrap_angle(alpha - obs.measured[0]), r - obs.measured[1]);
    let jp = Matrix2x3::new(0.0, 0.0, -1.0, -sign * c, -sign * s, 0.0);
    let jl = Matrix2::new(1.0, 0.0, sign * (pose[0] * s - pose[1] * c), sign);
    (residual, jp, jl)
}

/// The problem being solved.
struct Problem {
    /// Station id of each pose.
    ids: Vec<u32>,
    poses: Vec<Xyt>,
    held: Vec<bool>,
    faces: Vec<Vector2<f64>>,
    obs: Vec<Obs>,
    /// The other observations of the poses: the caller's index, the observation, active.
    others: Vec<(usize, Observation, bool)>,
}

impl Problem {
    /// The faces with sightings from at least two stations; the others' sightings are
    /// set inactive (they would only determine their own face).
    fn live_faces(&mut self) -> Vec<bool> {
        let mut stations: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); self.faces.len()];
        for o in self.obs.iter().filter(|o| !o.rejected) {
            stations[o.face].insert(o.pose);
        }
        let live: Vec<bool> = stations.iter().map(|s| s.len() >= 2).collect();
        for o in &mut self.obs {
            o.active = !o.rejected && live[o.face];
        }
        live
    }

    /// The normal equations' pattern. Each live face is an unknown block of its own after
    /// the poses, (α, r) and a third component held at zero by a unit diagonal: eliminating
    /// the faces first would couple every pair of stations that see one face, and a
    /// corridor's walls are seen by all of them.
    fn system(&self, live: &[bool]) -> Result<System> {
        let n = self.poses.len();
        let held: Vec<bool> = self
            .held
            .iter()
            .copied()
            .chain(live.iter().map(|l| !l))
            .collect();
        // Rejected sightings too: their tests need the pose–face covariance.
        let sightings: BTreeSet<(usize, usize)> = self
            .obs
            .iter()
            .filter(|o| live[o.face])
            .map(|o| (o.pose, n + o.face))
            .collect();
        let pairs = (0..held.len())
            .map(|b| (b, None))
            .chain(sightings.iter().map(|&(p, f)| (p, Some(f))))
            // Rejected ones too, for the same reason.
            .chain(self.others.iter().map(|(_, o, _)| o.poses()));
        System::new(held.len(), &held, pairs)
    }

    /// The block of face `f` in the normal equations.
    fn face_block(&self, f: usize) -> usize {
        self.poses.len() + f
    }

    /// Σ eᵀΩe of the active observations.
    fn cost(&self) -> f64 {
        let lines: f64 = self
            .obs
            .iter()
            .filter(|o| o.active)
            .map(|o| {
                let (e, _, _) = predict(o, &self.poses[o.pose], &self.faces[o.face]);
                e.dot(&(o.information * e))
            })
            .sum();
        let others: f64 = self
            .others
            .iter()
            .filter(|o| o.2)
            .map(|(_, o, _)| o.chi2(&self.poses))
            .sum();
        lines + others
    }

    /// Assembles the normal equations of poses and live faces into `system`.
    fn assemble(&self, system: &mut System, live: &[bool]) {
        system.clear();
        for o in self.obs.iter().filter(|o| o.active) {
            let (e, jp, jl) = predict(o, &self.poses[o.pose], &self.faces[o.face]);
            // The face's Jacobian padded to its block's third, held component.
            let jf = Matrix2x3::new(jl[(0, 0)], jl[(0, 1)], 0.0, jl[(1, 0)], jl[(1, 1)], 0.0);
            let (jpt_w, jft_w) = (
                jp.transpose() * o.information,
                jf.transpose() * o.information,
            );
            let face = self.face_block(o.face);
            system.add_diagonal(o.pose, &(jpt_w * jp), &(jpt_w * e));
            system.add_diagonal(face, &(jft_w * jf), &(jft_w * e));
            system.add_off_diagonal(o.pose, face, &(jpt_w * jf));
        }
        let held_component = Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, 1.0));
        for f in (0..self.faces.len()).filter(|&f| live[f]) {
            system.add_diagonal(self.face_block(f), &held_component, &Vector3::zeros());
        }
        for (_, o, active) in &self.others {
            if *active {
                let lin: Linearized = o.linearize(&self.poses);
                let (a, b) = o.poses();
                system.add(&lin, &system.slots(a, b), 1.0);
            }
        }
    }

    /// Gauss-Newton with step halving to the least-squares solution.
    fn optimise(
        &mut self,
        system: &mut System,
        live: &[bool],
        max_iterations: u32,
    ) -> Result<(u32, bool)> {
        let mut cost = self.cost();
        for it in 1..=max_iterations {
            self.assemble(system, live);
            if !system.factor(0.0) {
                return Err(self.singular());
            }
            let mut step: Vec<f64> = system.g.iter().map(|g| -g).collect();
            system.solve(&mut step);
            let block_step = |block: usize| {
                system.block(block).map_or(Vector3::zeros(), |b| {
                    Vector3::new(step[3 * b], step[3 * b + 1], step[3 * b + 2])
                })
            };
            let face_step: Vec<Vector2<f64>> = (0..self.faces.len())
                .map(|f| block_step(self.face_block(f)).xy())
                .collect();
            let pose_steps: Vec<Vector3<f64>> = (0..self.poses.len()).map(block_step).collect();
            let (poses0, faces0) = (self.poses.clone(), self.faces.clone());
            let mut scale = 1.0;
            let mut new_cost = f64::INFINITY;
            for _ in 0..10 {
                for ((p, p0), s) in self.poses.iter_mut().zip(&poses0).zip(&pose_steps) {
                    *p = [
                        p0[0] + scale * s[0],
                        p0[1] + scale * s[1],
                        wrap_angle(p0[2] + scale * s[2]),
                    ];
                }
                for ((f, f0), s) in self.faces.iter_mut().zip(&faces0).zip(&face_step) {
                    *f = f0 + scale * s;
                }
                new_cost = self.cost();
                if new_cost <= cost * (1.0 + 1e-12) {
                    break;
                }
                scale *= 0.5;
            }
            if new_cost > cost * (1.0 + 1e-12) {
                self.poses = poses0;
                self.faces = faces0;
                return Ok((it, true));
            }
            let largest = pose_steps
                .iter()
                .flat_map(|s| s.iter().copied())
                .chain(face_step.iter().flat_map(|s| s.iter().copied()))
                .fold(0.0f64, |m, v| m.max((scale * v).abs()));
            let decrease = cost - new_cost;
            cost = new_cost;
            if largest < 1e-10 || decrease <= 1e-12 * cost {
                return Ok((it, true));
            }
        }
        Ok((max_iterations, false))
    }
}

/// Faces closer than this in direction do not fix a station along them.
const DISTINCT_DIRECTIONS: f64 = 20.0 * PI / 180.0;

impl Problem {
    /// The free stations that neither another observation (odometry, GNSS) nor two faces
    /// at least [`DISTINCT_DIRECTIONS`] apart determine.
    fn undetermined(&self) -> Vec<u32> {
        let mut directions: Vec<Vec<f64>> = vec![Vec::new(); self.poses.len()];
        for o in self.obs.iter().filter(|o| o.active) {
            directions[o.pose].push(self.faces[o.face][0]);
        }
        (0..self.poses.len())
            .filter(|&p| !self.held[p])
            .filter(|&p| {
                !self
                    .others
                    .iter()
                    .any(|(_, o, a)| *a && (o.poses().0 == p || o.poses().1 == Some(p)))
            })
            .filter(|&p| {
                let d = &directions[p];
                !d.iter().any(|a| {
                    d.iter().any(|b| {
                        let apart = wrap_angle(a - b).abs();
                        apart.min(PI - apart) >= DISTINCT_DIRECTIONS
                    })
                })
            })
            .map(|p| self.ids[p])
            .collect()
    }

    fn singular(&self) -> Error {
        let weak = self.undetermined();
        let which = if weak.is_empty() {
            "the faces and the other observations leave the network's shape undetermined"
                .to_string()
        } else {
            format!(
                "stations {} see no two walls at least 20° apart and have no odometry or GNSS",
                weak.iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        Error::data(
            "adjust",
            format!("the walls do not determine every station: {which}"),
        )
    }
}

/// Adjusts the poses of block 0 with the wall faces as unknowns, from `initial` (the
/// constraints' adjustment: poses, covariances for grouping) and the stations' segments.
/// `others` are the other observations of the poses (by the caller's index, with pose
/// indices into `initial`, in its frame): odometry constraints as relative poses, GNSS
/// antennas and headings as absolute ones. The pose `datum` is held; without one the
/// absolute observations give the frame.
///
/// # Errors
/// When the stations have no segments, or the normal equations are singular (a station
/// sees too few walls and nothing else observes it). The errors are `adjust`'s; another
/// stage that calls it names itself ([`Error::for_stage`]).
pub fn adjust(
    initial: &[PoseRecord],
    features: &[Features],
    others: &[(usize, Observation)],
    datum: Option<usize>,
    params: &Params,
) -> Result<Outcome> {
    if features.iter().all(|f| f.lines.is_empty()) {
        return Err(Error::data(
            "adjust",
            "--walls needs the stations' line segments (/features): run `stopgo features` before `register`",
        ));
    }
    let in_problem: Vec<bool> = initial.iter().map(|p| p.block == 0).collect();
    let block0: Vec<PoseRecord> = initial.iter().filter(|p| p.block == 0).cloned().collect();
    let grouped = walls::group(&block0, features, &params.faces);
    let origin = grouped.origin;
    let (faces, obs) = sightings(&grouped, initial, features, params);
    let held: Vec<bool> = (0..initial.len())
        .map(|k| !in_problem[k] || Some(k) == datum)
        .collect();
    let poses: Vec<Xyt> = initial
        .iter()
        .map(|p| [p.x - origin.x, p.y - origin.y, p.theta])
        .collect();
    let mut problem = Problem {
        ids: initial.iter().map(|p| p.station).collect(),
        poses,
        held,
        faces,
        obs,
        others: others
            .iter()
            .filter(|(_, o)| match o.poses() {
                (a, Some(b)) => in_problem[a] && in_problem[b],
                (a, None) => in_problem[a],
            })
            .map(|(k, o)| (*k, moved_to(o, &origin), true))
            .collect(),
    };
    let mut iterations = 0;
    let mut converged;
    let mut rejected = 0usize;
    loop {
        let live = problem.live_faces();
        if !problem.undetermined().is_empty() {
            return Err(problem.singular());
        }
        let mut system = problem.system(&live)?;
        let (it, ok) = problem.optimise(&mut system, &live, params.max_iterations)?;
        iterations += it;
        converged = ok;
        let mut tested = statistics(&problem, &mut system, &live, params.snooping_alpha)?;
        let worst = tested
            .worst
            .take()
            .filter(|w| params.snooping && w.1 > 1.0 && rejected < params.max_rejections);
        match worst {
            Some((Worst::Sighting(k), _)) => problem.obs[k].rejected = true,
            Some((Worst::Other(k), _)) => problem.others[k].2 = false,
            None => {
                // Only the last round's solution is reported, so only it is checked.
                let controlled = controlled(&problem, &mut system, &tested)?;
                return Ok(finish(
                    problem, tested, controlled, live, iterations, converged, &origin, initial,
                    in_problem, params,
                ));
            }
        }
        rejected += 1;
    }
}

/// An observation of the poses in the frame whose origin is `origin` (of the caller's
/// frame): the problem's poses are reduced to the faces' origin, absolute positions with
/// them; relative poses and headings do not depend on it.
fn moved_to(o: &Observation, origin: &nalgebra::Point2<f64>) -> Observation {
    let mut o = o.clone();
    match &mut o {
        Observation::LeverArm { measured, .. } => *measured -= origin.coords,
        // p_to − Φ·p_from with both points moved by the origin.
        Observation::LeverArmLink {
            measured,
            transition,
            ..
        } => *measured -= (Matrix2::identity() - *transition) * origin.coords,
        Observation::Prior { measured, .. } => {
            measured[0] -= origin.x;
            measured[1] -= origin.y;
        }
        Observation::Relative { .. } | Observation::Heading { .. } => {}
    }
    o
}

/// The faces of `grouped` that fuse to a line, as unknowns (α, r), and each station's
/// sighting of them that is long and straight enough, as an observation of its pose.
fn sightings(
    grouped: &walls::Grouped,
    initial: &[PoseRecord],
    features: &[Features],
    params: &Params,
) -> (Vec<Vector2<f64>>, Vec<Obs>) {
    let index_of = |station: u32| initial.iter().position(|p| p.station == station);
    let mut faces = Vec::with_capacity(grouped.faces.len());
    let mut obs = Vec::new();
    for members in &grouped.faces {
        let Some((alpha, r)) = walls::fused_line(&grouped.segments, members) else {
            continue;
        };
        let face = faces.len();
        faces.push(Vector2::new(alpha, r));
        for &m in members {
            let s = &grouped.segments[m];
            let (Some(pose), Some(f)) = (
                index_of(s.station),
                crate::model::features::of_station(features, s.station),
            ) else {
                continue;
            };
            let l = &f.lines[s.line];
            let dof = f64::from(l.points.saturating_sub(2).max(1));
            // A segment shorter than a wall piece the plan draws is clutter there, and
            // here it is mostly the arc of a column or a post between two jumps: its
            // line depends on where it is seen from.
            if l.length() < params.faces.min_length
                || l.misfit
                    .is_some_and(|m| m > stats::chi2_quantile(1.0 - params.straightness_alpha, dof))
            {
                continue;
            }
            let Some(information) = Matrix2::from_row_slice(&l.covariance).try_inverse() else {
                continue;
            };
            let Some(root) = information.cholesky().map(|c| c.l()) else {
                continue;
            };
            let p = &initial[pose];
            let predicted = wrap_angle(alpha - p.theta - l.alpha);
            obs.push(Obs {
                pose,
                face,
                station: s.station,
                line: s.line as u32,
                measured: Vector2::new(l.alpha, l.r),
                information,
                root,
                flipped: predicted.abs() > 0.5 * PI,
                rejected: false,
                active: true,
            });
        }
    }
    (faces, obs)
}

enum Worst {
    Sighting(usize),
    Other(usize),
}

struct Tested {
    sightings: Vec<ObservationStats>,
    others: Vec<ObservationStats>,
    poses: Vec<Matrix3<f64>>,
    faces: Vec<Matrix2<f64>>,
    /// The observation with the largest |w| / critical among the active ones.
    worst: Option<(Worst, f64)>,
}

/// A sighting's χ², redundancy number and w, from the covariance of its prediction
/// (`q`: the inverse's blocks).
fn sighting_stats(
    problem: &Problem,
    o: &Obs,
    q: &dyn Fn(usize, usize) -> Matrix3<f64>,
    poses: &[Matrix3<f64>],
    faces: &[Matrix2<f64>],
    critical: f64,
) -> ObservationStats {
    let (e, jp, jl) = predict(o, &problem.poses[o.pose], &problem.faces[o.face]);
    let chi2 = e.dot(&(o.information * e));
    let qpl: Matrix3x2<f64> = q(o.pose, problem.face_block(o.face))
        .fixed_view::<3, 2>(0, 0)
        .into_owned();
    let cross = jp * qpl * jl.transpose();
    let qy = jp * poses[o.pose] * jp.transpose()
        + cross
        + cross.transpose()
        + jl * faces[o.face] * jl.transpose();
    // Whitened: e_w = Wᵀe (Ω = W·Wᵀ), R = I ∓ Wᵀ·Q_ŷ·W.
    let wq = o.root.transpose() * qy * o.root;
    let sign = if o.active { -1.0 } else { 1.0 };
    let ew = o.root.transpose() * e;
    let diag = Vector3::new(1.0 + sign * wq[(0, 0)], 1.0 + sign * wq[(1, 1)], 0.0);
    let (redundancy, w) = stats::normalized_residual(&Vector3::new(ew[0], ew[1], 0.0), &diag, 2);
    ObservationStats {
        chi2,
        redundancy,
        w,
        critical,
        rejected: o.rejected,
        unchecked: if o.active {
            let mut r = Matrix3::zeros();
            r.fixed_view_mut::<2, 2>(0, 0)
                .copy_from(&(Matrix2::identity() - wq));
            stats::unchecked_directions(&r, 2)
        } else {
            Vec::new()
        },
    }
}

/// Redundancy numbers, normalised residuals and covariances at the solution.
fn statistics(problem: &Problem, system: &mut System, live: &[bool], alpha: f64) -> Result<Tested> {
    problem.assemble(system, live);
    if !system.factor_simplicial()? {
        return Err(problem.singular());
    }
    let (col_ptr, row_idx, l) = system.factor_parts().expect("factored above");
    let inverse = SparseInverse::new(col_ptr, row_idx, l);
    let q = |a: usize, b: usize| match (system.block(a), system.block(b)) {
        (Some(x), Some(y)) => inverse.block(x, y),
        _ => Matrix3::zeros(),
    };
    let poses: Vec<Matrix3<f64>> = (0..problem.poses.len()).map(|p| q(p, p)).collect();
    let faces: Vec<Matrix2<f64>> = (0..problem.faces.len())
        .map(|f| {
            let b = problem.face_block(f);
            q(b, b).fixed_view::<2, 2>(0, 0).into_owned()
        })
        .collect();
    let critical2 = critical_w(alpha, 2);
    let mut worst: Option<(Worst, f64)> = None;
    let mut sightings = Vec::with_capacity(problem.obs.len());
    for (k, o) in problem.obs.iter().enumerate() {
        let stats = sighting_stats(problem, o, &q, &poses, &faces, critical2);
        let w = stats.w;
        if o.active {
            if let Some(w) = w {
                let ratio = w.abs() / critical2;
                if worst.as_ref().is_none_or(|x| ratio > x.1) {
                    worst = Some((Worst::Sighting(k), ratio));
                }
            }
        }
        sightings.push(stats);
    }
    let mut others = Vec::with_capacity(problem.others.len());
    for (k, (_, o, active)) in problem.others.iter().enumerate() {
        let (whitener, _) = stats::whitener(&o.information(), o.dim(), 1e-14);
        let critical = critical_w(alpha, o.dim());
        let test = Test {
            whitener: &whitener,
            active: *active,
            critical,
        };
        let tested = observation_test(o, &test, &problem.poses, system, &inverse);
        if let (true, Some(w)) = (*active, tested.w) {
            let ratio = w.abs() / critical;
            if worst.as_ref().is_none_or(|x| ratio > x.1) {
                worst = Some((Worst::Other(k), ratio));
            }
        }
        others.push(ObservationStats {
            rejected: !active,
            ..tested
        });
    }
    Ok(Tested {
        sightings,
        others,
        poses,
        faces,
        worst,
    })
}

/// Per pose, whether it is adjusted and no observation direction that nothing checks
/// ([`stats::unchecked_directions`]) moves it: one σ of error along such a direction
/// would shift it by more than a thousandth of its own σ in some coordinate. With constraints alone this is the bridge test of
/// [`super::control`]; with the faces as unknowns it holds a station checked through faces
/// that other stations see as controlled, whatever the constraints' graph says. Each
/// unchecked direction costs one solve; a network that checks everything costs none.
fn controlled(problem: &Problem, system: &mut System, tested: &Tested) -> Result<Vec<bool>> {
    let (sightings, others, poses) = (&tested.sightings, &tested.others, &tested.poses);
    // vᵀ·(whitened Jacobian) of each unchecked direction v, as (system index, value).
    let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
    let mut push = |blocks: &[(Option<usize>, Vector3<f64>)]| {
        rows.push(
            blocks
                .iter()
                .filter_map(|(b, j)| b.map(|b| (b, j)))
                .flat_map(|(b, j)| (0..3).map(move |i| (3 * b + i, j[i])))
                .collect(),
        );
    };
    for (o, s) in problem.obs.iter().zip(sightings) {
        if !o.active || s.unchecked.is_empty() {
            continue;
        }
        let (_, jp, jl) = predict(o, &problem.poses[o.pose], &problem.faces[o.face]);
        let (wp, wl) = (o.root.transpose() * jp, o.root.transpose() * jl);
        for v in &s.unchecked {
            let v = v.xy();
            let face = wl.transpose() * v;
            push(&[
                (system.block(o.pose), wp.transpose() * v),
                (
                    system.block(problem.face_block(o.face)),
                    Vector3::new(face[0], face[1], 0.0),
                ),
            ]);
        }
    }
    for ((_, o, active), s) in problem.others.iter().zip(others) {
        if !*active || s.unchecked.is_empty() {
            continue;
        }
        let lin = o.linearize(&problem.poses);
        let (whitener, _) = stats::whitener(&o.information(), o.dim(), 1e-14);
        let count = if lin.binary { 2 } else { 1 };
        for v in &s.unchecked {
            let blocks: Vec<(Option<usize>, Vector3<f64>)> = lin.jacobians[..count]
                .iter()
                .map(|(pose, j)| (system.block(*pose), (whitener * j).transpose() * v))
                .collect();
            push(&blocks);
        }
    }
    let mut moved = vec![false; problem.poses.len()];
    if !rows.is_empty() && !system.factor(0.0) {
        return Err(problem.singular());
    }
    for row in rows {
        let mut x = vec![0.0; system.g.len()];
        for (i, v) in row {
            x[i] += v;
        }
        system.solve(&mut x);
        for (p, m) in moved.iter_mut().enumerate() {
            if let Some(b) = system.block(p) {
                *m |= (0..3).any(|i| x[3 * b + i].abs() > 1e-3 * poses[p][(i, i)].sqrt());
            }
        }
    }
    Ok((0..problem.poses.len())
        .map(|p| system.block(p).is_some() && !moved[p])
        .collect())
}

/// The live faces back in the survey frame's origin, with their covariances and the
/// stations that saw them; each face's number among the live ones (`usize::MAX` for a
/// dead one).
fn live_faces_in_survey_frame(
    problem: &Problem,
    tested: &Tested,
    live: &[bool],
    origin: &nalgebra::Point2<f64>,
) -> (Vec<usize>, Vec<FaceLine>) {
    let mut number = vec![usize::MAX; live.len()];
    let mut faces = Vec::new();
    for (f, &is_live) in live.iter().enumerate() {
        if !is_live {
            continue;
        }
        number[f] = faces.len();
        let x = problem.faces[f];
        // Back to the survey frame's origin.
        let (s, c) = x[0].sin_cos();
        let r = x[1] + origin.x * c + origin.y * s;
        let j = Matrix2::new(1.0, 0.0, -origin.x * s + origin.y * c, 1.0);
        let cov = j * tested.faces[f] * j.transpose();
        let stations: BTreeSet<u32> = problem
            .obs
            .iter()
            .filter(|o| o.active && o.face == f)
            .map(|o| o.station)
            .collect();
        faces.push(FaceLine {
            alpha: wrap_angle(x[0]),
            r,
            covariance: [cov[(0, 0)], cov[(0, 1)], cov[(1, 0)], cov[(1, 1)]],
            stations: stations.into_iter().collect(),
        });
    }
    (number, faces)
}

#[allow(clippy::too_many_arguments)]
fn finish(
    problem: Problem,
    tested: Tested,
    controlled: Vec<bool>,
    live: Vec<bool>,
    iterations: u32,
    converged: bool,
    origin: &nalgebra::Point2<f64>,
    initial: &[PoseRecord],
    adjusted: Vec<bool>,
    params: &Params,
) -> Outcome {
    let components = 2 * problem.obs.iter().filter(|o| o.active).count()
        + problem
            .others
            .iter()
            .filter(|o| o.2)
            .map(|o| o.1.dim())
            .sum::<usize>();
    let free = problem.held.iter().filter(|h| !**h).count();
    let live_count = live.iter().filter(|l| **l).count();
    let unknowns = 3 * free + 2 * live_count;
    let redundancy = components.saturating_sub(unknowns);
    let chi2 = problem.cost();
    let observations = problem.obs.iter().filter(|o| o.active).count()
        + problem.others.iter().filter(|o| o.2).count();
    let rejected = problem.obs.iter().filter(|o| o.rejected).count()
        + problem.others.iter().filter(|o| !o.2).count();
    let (number, faces) = live_faces_in_survey_frame(&problem, &tested, &live, origin);
    let sightings = problem
        .obs
        .iter()
        .zip(tested.sightings)
        .filter(|(o, _)| number[o.face] != usize::MAX)
        .map(|(o, stats)| Sighting {
            station: o.station,
            line: o.line,
            face: number[o.face],
            stats,
        })
        .collect();
    Outcome {
        poses: problem
            .poses
            .iter()
            .zip(initial)
            .zip(&adjusted)
            .map(|((p, i), &a)| {
                if a {
                    [p[0] + origin.x, p[1] + origin.y, p[2]]
                } else {
                    [i.x, i.y, i.theta]
                }
            })
            .collect(),
        covariances: tested.poses.iter().map(mat3_to_array).collect(),
        controlled,
        adjusted,
        faces,
        sightings,
        pose_observations: problem
            .others
            .iter()
            .map(|o| o.0)
            .zip(tested.others)
            .collect(),
        s0: if redundancy > 0 {
            (chi2 / redundancy as f64).sqrt()
        } else {
            f64::NAN
        },
        global_test: global_test(chi2, redundancy, params.global_alpha),
        counts: Counts {
            observations,
            rejected,
            components,
            unknowns,
            redundancy,
        },
        iterations,
        converged,
    }
}

/// [`adjust`] after the constraints' adjustment `survey`: its poses as initial values and
/// for grouping, its datum held, the scan-free constraints of `constraints` as odometry
/// (by their index in `constraints`).
///
/// # Errors
/// As [`adjust`].
pub fn refine(
    survey: &super::survey::SurveyOutcome,
    constraints: &[crate::model::Constraint],
    features: &[Features],
    params: &Params,
) -> Result<Outcome> {
    let index_of = |id: u32| survey.poses.iter().position(|p| p.station == id);
    let odometry: Vec<(usize, Observation)> = constraints
        .iter()
        .enumerate()
        .filter(|(_, c)| c.correspondences == 0)
        .filter_map(|(k, c)| {
            Some((
                k,
                Observation::Relative {
                    from: index_of(c.from)?,
                    to: index_of(c.to)?,
                    measured: [c.x, c.y, c.theta],
                    information: c.information_matrix(),
                },
            ))
        })
        .collect();
    let datum = index_of(survey.datums[0]).expect("the datum is a station");
    adjust(&survey.poses, features, &odometry, Some(datum), params)
}

#[cfg(test)]
mod tests {
    use super::super::synthetic::{segment_seen, survey_poses};
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A 10 × 6 m room, and a 10 cm wall across it from x = 6 to 10, its south face at
    /// y = 2.45 and its north face at 2.55: (from, to).
    const WALLS: [([f64; 2], [f64; 2]); 6] = [
        ([0.0, 0.0], [10.0, 0.0]),
        ([10.0, 0.0], [10.0, 6.0]),
        ([10.0, 6.0], [0.0, 6.0]),
        ([0.0, 6.0], [0.0, 0.0]),
        ([6.0, 2.45], [10.0, 2.45]),
        ([6.0, 2.55], [10.0, 2.55]),
    ];
    const STATIONS: [Xyt; 6] = [
        [2.0, 1.5, 0.3],
        [5.0, 1.2, -1.0],
        [8.0, 1.6, 2.0],
        [8.0, 4.5, -2.5],
        [5.0, 4.8, 1.2],
        [2.0, 4.4, 0.0],
    ];

    /// Every station sees the room's walls and the cross wall's face on its side, from
    /// initial poses `offset` off in x, y and θ (the datum exact) with `variance` each
    /// (which sets how far apart the grouping lets two segments of one face be).
    fn survey(draw: u64, offset: f64, variance: f64) -> (Vec<PoseRecord>, Vec<Features>) {
        let mut rng = ChaCha8Rng::seed_from_u64(draw);
        let features = STATIONS
            .iter()
            .enumerate()
            .map(|(k, p)| Features {
                stamp_ns: k as u64,
                station: k as u32,
                jump_edges: Vec::new(),
                // The cross wall's face on the station's side.
                lines: WALLS
                    .iter()
                    .enumerate()
                    .filter(|(w, _)| *w != if p[1] < 2.5 { 5 } else { 4 })
                    .map(|(_, &w)| segment_seen(p, w, &mut rng))
                    .collect(),
                corners: Vec::new(),
                poles: Vec::new(),
            })
            .collect();
        let initial = survey_poses(&STATIONS, offset, variance);
        (initial, features)
    }

    #[test]
    fn jacobians_match_finite_differences() {
        for flipped in [false, true] {
            let obs = Obs {
                pose: 0,
                face: 0,
                station: 0,
                line: 0,
                measured: Vector2::new(0.4, 2.0),
                information: Matrix2::identity(),
                root: Matrix2::identity(),
                flipped,
                rejected: false,
                active: true,
            };
            let (pose, face) = ([1.2, -0.7, 0.3], Vector2::new(0.9, 3.1));
            let (_, jp, jl) = predict(&obs, &pose, &face);
            let h = 1e-7;
            for k in 0..3 {
                let (mut a, mut b) = (pose, pose);
                a[k] += h;
                b[k] -= h;
                let d = (predict(&obs, &a, &face).0 - predict(&obs, &b, &face).0) / (2.0 * h);
                assert!(
                    (d - jp.column(k)).norm() < 1e-6,
                    "pose {k}, flipped {flipped}: {d} vs {}",
                    jp.column(k)
                );
            }
            for k in 0..2 {
                let (mut a, mut b) = (face, face);
                a[k] += h;
                b[k] -= h;
                let d = (predict(&obs, &pose, &a).0 - predict(&obs, &pose, &b).0) / (2.0 * h);
                assert!(
                    (d - jl.column(k)).norm() < 1e-6,
                    "face {k}, flipped {flipped}"
                );
            }
        }
    }

    /// Over 200 noisy draws of one survey, from initial poses 1 mm and 1 mrad off: the
    /// poses' Mahalanobis² against the truth averages 3 and the global test passes at its
    /// nominal rate (95 %).
    #[test]
    fn recovers_the_poses_with_honest_statistics() {
        let draws = 200;
        let (mut passed, mut m2, mut n) = (0, 0.0, 0);
        for draw in 0..draws {
            let (initial, features) = survey(draw, 0.001, 1e-6);
            // Without data snooping, which would reject 0.1 % of good segments and bias
            // the test low (the blunder test below checks it).
            let params = Params {
                snooping: false,
                ..Params::default()
            };
            let o = adjust(&initial, &features, &[], Some(0), &params).unwrap();
            assert!(o.converged);
            assert_eq!(o.faces.len(), WALLS.len());
            // 5 free poses and 6 faces, each station seeing 5 faces.
            assert_eq!(o.counts.unknowns, 5 * 3 + 6 * 2);
            // A segment the grouping's χ² gate leaves out (1 % by chance) observes nothing.
            assert!(o.counts.components >= 6 * 5 * 2 - 4, "{:?}", o.counts);
            passed += usize::from(o.global_test.as_ref().unwrap().passed);
            for (k, truth) in STATIONS.iter().enumerate().skip(1) {
                let p = &o.poses[k];
                let e = Vector3::new(
                    p[0] - truth[0],
                    p[1] - truth[1],
                    wrap_angle(p[2] - truth[2]),
                );
                let q = Matrix3::from_row_slice(&o.covariances[k]);
                m2 += e.dot(&(q.try_inverse().unwrap() * e));
                n += 1;
            }
        }
        let mean = m2 / n as f64;
        let rate = passed as f64 / draws as f64;
        assert!((2.7..=3.3).contains(&mean), "mean Mahalanobis² {mean:.2}");
        assert!(
            (0.90..=0.99).contains(&rate),
            "global test passed {rate:.2}"
        );
    }

    #[test]
    fn a_blunder_is_rejected_and_named() {
        // The south wall fixes station 3's y with the north wall and the cross wall: a
        // blunder there is located. (Its x rests on the east and west walls alone, so a
        // blunder on either gives both the same |w|: detected, not located.)
        let (mut located, mut false_alarms, mut passed) = (0, 0, 0);
        for draw in 1..=10 {
            let (initial, mut features) = survey(draw, 0.001, 2.5e-5);
            // 20σ of the segment, within the grouping's gate (the poses' σ is 5 mm and
            // 5 mrad), which still keeps the cross wall's two faces, 10 cm apart, apart.
            features[3].lines[0].r += 0.02;
            let o = adjust(&initial, &features, &[], Some(0), &Params::default()).unwrap();
            let rejected: Vec<(u32, u32)> = o
                .sightings
                .iter()
                .filter(|s| s.stats.rejected)
                .map(|s| (s.station, s.line))
                .collect();
            located += usize::from(rejected.contains(&(3, 0)));
            false_alarms += usize::from(rejected.len() > 1);
            passed += usize::from(o.global_test.unwrap().passed);
        }
        assert_eq!(located, 10, "the blunder rejected in every draw");
        // About 60 segments a draw tested at a family-wise 5 %.
        assert!(false_alarms <= 2, "{false_alarms} draws rejected more");
        assert!(
            passed >= 8,
            "the global test passed {passed} of 10 once it was out"
        );
    }

    /// `b` in `a`'s frame.
    fn relative(a: &Xyt, b: &Xyt) -> Xyt {
        let (s, c) = a[2].sin_cos();
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        [c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[2] - a[2])]
    }

    /// A station is controlled when any error that would move it shows in a residual:
    /// every station that sees faces the others see too is; one held by an odometry move
    /// alone, which nothing else checks, is not, nor one whose position along the walls
    /// it sees only that move gives (the move 5 → 4 is in station 4's frame, turned 1.2
    /// rad from the walls: its unchecked direction lies on none of its whitened axes, and
    /// a test of each axis alone calls station 5 controlled); nor is the datum, which is
    /// held.
    #[test]
    fn a_station_one_move_alone_holds_is_uncontrolled_those_the_faces_check_are() {
        let (initial, mut features) = survey(5, 0.0, 1e-6);
        let o = adjust(&initial, &features, &[], Some(0), &Params::default()).unwrap();
        assert_eq!(o.controlled, vec![false, true, true, true, true, true]);
        let odometry = [(
            0,
            Observation::Relative {
                from: 5,
                to: 4,
                measured: relative(&STATIONS[5], &STATIONS[4]),
                information: Matrix3::identity() * 1e6,
            },
        )];
        // Station 5 sees the south wall, the north wall and the cross wall's north face
        // (lines 0, 2 and 4): walls along x only.
        let along_x: Vec<_> = [0, 2, 4]
            .iter()
            .map(|&k| features[5].lines[k].clone())
            .collect();
        features[5].lines = along_x;
        let o = adjust(&initial, &features, &odometry, Some(0), &Params::default()).unwrap();
        assert_eq!(o.controlled, vec![false, true, true, true, true, false]);
        features[5].lines.clear();
        let o = adjust(&initial, &features, &odometry, Some(0), &Params::default()).unwrap();
        assert_eq!(o.controlled, vec![false, true, true, true, true, false]);
    }

    #[test]
    fn a_wrong_odometry_constraint_is_rejected_and_still_tested() {
        // Station 1 → 2 by odometry, 5 cm off with a claimed σ of 1 mm: rejected, and
        // still tested afterwards.
        let (initial, features) = survey(3, 0.0, 1e-6);
        let mut measured = relative(&STATIONS[1], &STATIONS[2]);
        measured[0] += 0.05;
        let odometry = [(
            0,
            Observation::Relative {
                from: 1,
                to: 2,
                measured,
                information: Matrix3::identity() * 1e6,
            },
        )];
        let o = adjust(&initial, &features, &odometry, Some(0), &Params::default()).unwrap();
        let (k, stats) = &o.pose_observations[0];
        assert_eq!(*k, 0);
        assert!(stats.rejected, "{stats:?}");
        assert!(stats.w.is_some_and(|w| w.abs() > 10.0), "{stats:?}");
        assert!(o.global_test.unwrap().passed);
    }

    /// With antennas on every station and one heading, no datum is held and the result is
    /// in their frame: the same survey far from the origin (E 558 km, N 4219 km, as a UTM
    /// grid has it) gives the same poses moved by the same shift, within 2σ of the truth.
    #[test]
    fn absolute_observations_give_the_frame_far_from_the_origin() {
        let (initial, features) = survey(5, 0.002, 1e-6);
        let gnss = |shift: [f64; 2]| -> Vec<(usize, Observation)> {
            let mut o: Vec<(usize, Observation)> = STATIONS
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    // 1 mm off in a pattern, σ 2 mm.
                    let e = 0.001 * [1.0, -1.0, 0.5, 0.0, -0.5, 1.0][k];
                    (
                        k,
                        Observation::LeverArm {
                            pose: k,
                            lever: Vector2::new(0.3, 0.0),
                            measured: Vector2::new(
                                p[0] + 0.3 * p[2].cos() + shift[0] + e,
                                p[1] + 0.3 * p[2].sin() + shift[1] - e,
                            ),
                            information: Matrix2::identity() / 4e-6,
                        },
                    )
                })
                .collect();
            o.push((
                STATIONS.len(),
                Observation::Heading {
                    pose: 2,
                    measured: STATIONS[2][2] + 2e-4,
                    information: 1.0 / 1e-6,
                },
            ));
            o
        };
        let moved = |shift: [f64; 2]| -> Vec<PoseRecord> {
            initial
                .iter()
                .map(|p| PoseRecord {
                    x: p.x + shift[0],
                    y: p.y + shift[1],
                    ..p.clone()
                })
                .collect()
        };
        let near = adjust(
            &moved([0.0; 2]),
            &features,
            &gnss([0.0; 2]),
            None,
            &Params::default(),
        )
        .unwrap();
        let shift = [558_000.0, 4_219_000.0];
        let far = adjust(
            &moved(shift),
            &features,
            &gnss(shift),
            None,
            &Params::default(),
        )
        .unwrap();
        assert_eq!(near.pose_observations.len(), STATIONS.len() + 1);
        for (k, truth) in STATIONS.iter().enumerate() {
            let (a, b) = (near.poses[k], far.poses[k]);
            assert!(
                (b[0] - shift[0] - a[0]).abs() < 1e-6 && (b[1] - shift[1] - a[1]).abs() < 1e-6,
                "station {k}: {a:?} near, {b:?} far"
            );
            assert!((b[2] - a[2]).abs() < 1e-9);
            let q = Matrix3::from_row_slice(&near.covariances[k]);
            for (axis, e) in [
                a[0] - truth[0],
                a[1] - truth[1],
                wrap_angle(a[2] - truth[2]),
            ]
            .into_iter()
            .enumerate()
            {
                let sigma = q[(axis, axis)].sqrt();
                assert!(sigma > 0.0, "station {k} is free, not held");
                assert!(
                    e.abs() < 2.0 * sigma.max(1e-4),
                    "station {k} axis {axis}: {e} vs σ {sigma}"
                );
            }
        }
        // 6 antennas (2 components) and a heading beside the segments; 6 free poses.
        assert_eq!(near.counts.unknowns, 6 * 3 + 6 * 2);
        assert!(near.global_test.is_some_and(|t| t.passed));
    }

    #[test]
    fn a_station_seeing_parallel_walls_only_is_named() {
        let (initial, mut features) = survey(3, 0.0, 1e-6);
        // Station 4 keeps only the room's south and north walls.
        features[4].lines = vec![features[4].lines[0].clone(), features[4].lines[2].clone()];
        let e = adjust(&initial, &features, &[], Some(0), &Params::default()).unwrap_err();
        assert!(e.to_string().contains("stations 4 see no two walls"), "{e}");
    }
}
