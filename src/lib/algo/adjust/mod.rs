//! Global least-squares adjustment of station poses on SE(2): every observation at once,
//! so drift along a chain of registrations is closed by the loops, with the statistics a
//! surveyor reads from any network adjustment.
//!
//! Gauss-Newton with Levenberg-Marquardt damping when a step fails, sparse Cholesky
//! ([`solver`]), an optional robust kernel while converging, then plain least squares with
//! Baarda's data snooping, and the global χ² test, redundancy numbers, normalised
//! residuals and pose covariances ([`marginals`], [`stats`]).

pub mod control;
pub mod graph;
pub mod lines;
pub mod marginals;
pub mod scans;
pub mod solver;
pub mod stats;
pub mod survey;
pub mod synthetic;

pub use crate::model::pose_graph::{Observation, Problem, Xyt};
pub use stats::Kernel;

use crate::error::{Error, Result};
use crate::model::pose::mat3_to_array;
use crate::model::wrap_angle;
use marginals::SparseInverse;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use solver::System;
use std::time::Instant;

/// How the adjustment runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Robust kernel while converging from the initial values (none, huber, cauchy).
    pub kernel: Kernel,
    /// Kernel width on the Mahalanobis norm √(rᵀΩr), in σ.
    pub kernel_width: f64,
    /// Most Gauss-Newton iterations per adjustment.
    pub max_iterations: u32,
    /// Stop when χ² decreases by less than this share of itself.
    pub relative_tolerance: f64,
    /// Stop when no pose moves by more than this (m, rad).
    pub step_tolerance: f64,
    /// Gauss-Newton steps without a new lowest cost before Levenberg-Marquardt takes over
    /// from the best poses (0: Levenberg-Marquardt from the start).
    pub watchdog: u32,
    /// Marquardt's initial λ (relative to diag(H)).
    pub lambda_initial: f64,
    /// Baarda data snooping after convergence: remove the worst observation while its
    /// |w| exceeds the critical value, and adjust again.
    pub snooping: bool,
    /// Significance level α₀ of the two-sided w-test (0.001 gives Baarda's 3.29).
    pub snooping_alpha: f64,
    /// Most observations data snooping may remove.
    pub max_rejections: usize,
    /// Significance level α of the two-sided global χ² test.
    pub global_alpha: f64,
    /// Eigenvalues of an information matrix below this share of its largest are raised
    /// to it (keeps nearly singular informations positive semi-definite).
    pub information_floor: f64,
    /// Compute the pose covariances and the per-observation statistics.
    pub statistics: bool,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            kernel: Kernel::Huber,
            kernel_width: 3.0,
            max_iterations: 100,
            relative_tolerance: 1e-12,
            step_tolerance: 1e-10,
            watchdog: 5,
            lambda_initial: 1e-4,
            snooping: true,
            snooping_alpha: 0.001,
            max_rejections: 100,
            global_alpha: 0.05,
            information_floor: 1e-14,
            statistics: true,
        }
    }
}

/// The datum the result is in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Datum {
    /// Held poses (the first station unless chosen): a local frame.
    Fixed { poses: Vec<usize> },
    /// Absolute observations (GNSS, headings, priors) fix the frame.
    Absolute,
}

/// What became of one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationStats {
    /// rᵀΩr at the solution.
    pub chi2: f64,
    /// Redundancy number tr(I − A·Q·Aᵀ): the share of the observation the network checks.
    pub redundancy: f64,
    /// Largest normalised residual (Baarda's w) of its components; `None` when nothing
    /// checks it.
    pub w: Option<f64>,
    /// The critical value |w| is tested against: α₀ shared by its components (Šidák), so
    /// an observation of 3 components is rejected as often as one of 1 by chance.
    pub critical: f64,
    /// Removed by data snooping.
    pub rejected: bool,
    /// The whitened directions nothing checks ([`stats::unchecked_directions`]): an error
    /// along one moves the unknowns and shows in no residual. Empty when it is inactive.
    #[serde(skip)]
    pub unchecked: Vec<Vector3<f64>>,
}

/// An observation removed by data snooping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rejection {
    /// Index into the problem's observations.
    pub observation: usize,
    /// Its w when it was removed.
    pub w: f64,
}

/// The global test of the a-posteriori variance factor against σ₀² = 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GlobalTest {
    /// Σ vᵀPv.
    pub statistic: f64,
    pub dof: usize,
    /// χ² quantiles at α/2 and 1 − α/2.
    pub lower: f64,
    pub upper: f64,
    pub passed: bool,
}

/// The sizes of the adjustment as a surveyor counts them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Observations kept (a relative pose is one), and removed by data snooping.
    pub observations: usize,
    pub rejected: usize,
    /// Their scalar components (3 for a relative pose, 2 for a lever arm, 1 for a heading).
    pub components: usize,
    /// Unknown pose parameters (3 per pose not held).
    pub unknowns: usize,
    /// Components less unknowns: the degrees of freedom of the global test.
    pub redundancy: usize,
}

/// The adjusted poses and the statistics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    /// The reports give the poses in a labelled station table instead, hence the default.
    #[serde(default)]
    pub poses: Vec<Xyt>,
    /// Covariance of each pose (σ₀ = 1, a priori), row-major, zero for held poses.
    #[serde(default)]
    pub covariances: Vec<[f64; 9]>,
    pub datum: Datum,
    /// Per observation, in the problem's order.
    pub observations: Vec<ObservationStats>,
    pub rejected: Vec<Rejection>,
    /// Σ rᵀΩr at the initial values and at the solution (rejected ones left out).
    pub initial_chi2: f64,
    pub final_chi2: f64,
    /// A-posteriori standard deviation of unit weight √(vᵀPv / f).
    pub s0: f64,
    pub global_test: Option<GlobalTest>,
    pub counts: Counts,
    /// Observation components whose information was clipped ([`Params::information_floor`]).
    pub clipped_informations: Vec<usize>,
    /// Gauss-Newton iterations, over all adjustments (data snooping repeats them).
    pub iterations: u32,
    pub converged: bool,
    /// Time of the optimisation, ms (with the symbolic analysis, without statistics).
    /// Not in the reports: a report is byte-identical for the same input; `-v` and
    /// `adjust --stats` print the times.
    #[serde(skip)]
    pub solve_ms: f64,
    /// Time of the covariances and statistics, ms (not in the reports either).
    #[serde(skip)]
    pub statistics_ms: f64,
}

/// One observation prepared for the engine.
struct Prepared {
    obs: Observation,
    slots: solver::Slots,
    whitener: Matrix3<f64>,
}

/// Adjusts `problem`.
///
/// Without absolute observations and held poses the first pose is held (local frame).
///
/// # Errors
/// When an observation names a pose that does not exist or links a pose to itself, when
/// some poses are not connected to the datum, or when the normal equations stay singular.
pub fn solve(problem: &Problem, params: &Params) -> Result<Outcome> {
    let (fixed, datum) = checked_datum(problem)?;
    let n = problem.poses.len();
    check_connected(n, &fixed, &problem.observations)?;
    let start = Instant::now();
    let mut system = System::new(
        n,
        &fixed,
        problem.observations.iter().map(Observation::poses),
    )?;
    let (prepared, clipped_informations) = prepare(&system, problem, params);
    let mut run = Run {
        active: vec![true; prepared.len()],
        poses: problem.poses.clone(),
        iterations: 0,
        converged: true,
        solve_ms: 0.0,
    };
    let initial_chi2 = chi2(&prepared, &run.active, &run.poses);
    if params.kernel != Kernel::None {
        // The robust start only brings the poses near; its convergence is not the result's.
        run.optimise(&mut system, &prepared, params, params.kernel)?;
        run.converged = true;
    }
    run.optimise(&mut system, &prepared, params, Kernel::None)?;
    run.solve_ms = start.elapsed().as_secs_f64() * 1e3;
    let tested = if params.statistics || params.snooping {
        test_and_snoop(&mut system, &prepared, &mut run, params)?
    } else {
        Tested {
            observations: Vec::new(),
            covariances: vec![[0.0; 9]; n],
            rejected: Vec::new(),
            statistics_ms: 0.0,
        }
    };
    let Run {
        active,
        mut poses,
        iterations,
        converged,
        solve_ms,
    } = run;
    let final_chi2 = chi2(&prepared, &active, &poses);
    let components: usize = prepared
        .iter()
        .zip(&active)
        .filter(|(_, a)| **a)
        .map(|(p, _)| p.obs.dim())
        .sum();
    let dof = components.saturating_sub(system.unknowns());
    let s0 = if dof > 0 {
        (final_chi2 / dof as f64).sqrt()
    } else {
        f64::NAN
    };
    for p in &mut poses {
        p[2] = wrap_angle(p[2]);
    }
    let counts = Counts {
        observations: active.iter().filter(|a| **a).count(),
        rejected: tested.rejected.len(),
        components,
        unknowns: system.unknowns(),
        redundancy: dof,
    };
    Ok(Outcome {
        poses,
        covariances: tested.covariances,
        datum,
        observations: tested.observations,
        rejected: tested.rejected,
        initial_chi2,
        final_chi2,
        s0,
        global_test: global_test(final_chi2, dof, params.global_alpha),
        counts,
        clipped_informations,
        iterations,
        converged,
        solve_ms,
        statistics_ms: tested.statistics_ms,
    })
}

/// The poses held and the datum, after checking that every observation names poses of
/// the problem and no observation links a pose to itself. Without absolute observations
/// and held poses the first pose is held.
fn checked_datum(problem: &Problem) -> Result<(Vec<bool>, Datum)> {
    let n = problem.poses.len();
    if n == 0 {
        return Err(Error::data("adjust", "no poses to adjust"));
    }
    let mut fixed = problem.fixed.clone();
    fixed.resize(n, false);
    for (k, o) in problem.observations.iter().enumerate() {
        let (a, b) = o.poses();
        if a >= n || b.is_some_and(|b| b >= n) {
            return Err(Error::data(
                "adjust",
                format!(
                    "observation {k} names pose {} of {n}",
                    a.max(b.unwrap_or(0))
                ),
            ));
        }
        if b == Some(a) {
            return Err(Error::data(
                "adjust",
                format!("observation {k} links pose {a} to itself"),
            ));
        }
    }
    let absolute = problem.observations.iter().any(Observation::is_absolute);
    let datum = if !fixed.iter().any(|&f| f) && !absolute {
        fixed[0] = true;
        Datum::Fixed { poses: vec![0] }
    } else if absolute {
        Datum::Absolute
    } else {
        Datum::Fixed {
            poses: (0..n).filter(|&p| fixed[p]).collect(),
        }
    };
    Ok((fixed, datum))
}

/// Each observation whitened (its information floored where it claims more than
/// `params.information_floor` allows: those are listed) with its slots in the system.
fn prepare(system: &System, problem: &Problem, params: &Params) -> (Vec<Prepared>, Vec<usize>) {
    let mut clipped_informations = Vec::new();
    let prepared = problem
        .observations
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let (a, b) = o.poses();
            let (w, clipped) = stats::whitener(&o.information(), o.dim(), params.information_floor);
            if clipped {
                clipped_informations.push(k);
            }
            let mut obs = o.clone();
            set_information(&mut obs, &stats::information_of(&w));
            Prepared {
                slots: system.slots(a, b),
                whitener: w,
                obs,
            }
        })
        .collect();
    (prepared, clipped_informations)
}

/// The state of an adjustment between its steps.
struct Run {
    /// The observations not rejected.
    active: Vec<bool>,
    poses: Vec<Xyt>,
    iterations: u32,
    converged: bool,
    solve_ms: f64,
}

impl Run {
    fn optimise(
        &mut self,
        system: &mut System,
        prepared: &[Prepared],
        params: &Params,
        kernel: Kernel,
    ) -> Result<()> {
        let (iterations, converged) = optimise(
            system,
            prepared,
            &self.active,
            &mut self.poses,
            params,
            kernel,
        )?;
        self.iterations += iterations;
        self.converged &= converged;
        Ok(())
    }
}

/// What the statistics at the solution give: each observation's test, the poses'
/// covariances, and the observations data snooping rejected, in order.
struct Tested {
    observations: Vec<ObservationStats>,
    covariances: Vec<[f64; 9]>,
    rejected: Vec<Rejection>,
    statistics_ms: f64,
}

/// The observations' statistics and the poses' covariances from the factor at the
/// solution; with snooping, the worst observation beyond its critical value is rejected
/// and the adjustment run again, one at a time, up to `params.max_rejections`.
fn test_and_snoop(
    system: &mut System,
    prepared: &[Prepared],
    run: &mut Run,
    params: &Params,
) -> Result<Tested> {
    let mut tested = Tested {
        observations: Vec::new(),
        covariances: vec![[0.0; 9]; run.poses.len()],
        rejected: Vec::new(),
        statistics_ms: 0.0,
    };
    loop {
        let t = Instant::now();
        // The factor of H at the solution (undamped).
        linearise(system, prepared, &run.active, &run.poses, Kernel::None, 1.0);
        if !system.factor_simplicial()? {
            return Err(singular());
        }
        let (col_ptr, row_idx, l) = system.factor_parts().expect("factored above");
        let inverse = SparseInverse::new(col_ptr, row_idx, l);
        tested.observations = observation_statistics(
            prepared,
            &run.active,
            &run.poses,
            system,
            &inverse,
            params.snooping_alpha,
        );
        for (p, cov) in tested.covariances.iter_mut().enumerate() {
            *cov = mat3_to_array(
                &system
                    .block(p)
                    .map_or(Matrix3::zeros(), |b| inverse.block(b, b)),
            );
        }
        tested.statistics_ms += t.elapsed().as_secs_f64() * 1e3;
        let worst = tested
            .observations
            .iter()
            .enumerate()
            .filter(|(k, _)| run.active[*k])
            .filter_map(|(k, s)| s.w.map(|w| (k, w, w.abs() / s.critical)))
            .max_by(|a, b| a.2.total_cmp(&b.2));
        match worst {
            Some((k, w, ratio))
                if params.snooping
                    && ratio > 1.0
                    && tested.rejected.len() < params.max_rejections =>
            {
                run.active[k] = false;
                tested.rejected.push(Rejection { observation: k, w });
                let t = Instant::now();
                run.optimise(system, prepared, params, Kernel::None)?;
                run.solve_ms += t.elapsed().as_secs_f64() * 1e3;
            }
            _ => break,
        }
    }
    for r in &tested.rejected {
        tested.observations[r.observation].rejected = true;
    }
    Ok(tested)
}

/// The critical |w| of an observation of `dim` components at the two-sided level `alpha`
/// shared by them (Šidák).
fn critical_w(alpha: f64, dim: usize) -> f64 {
    stats::normal_quantile(1.0 - 0.5 * (1.0 - (1.0 - alpha).powf(1.0 / dim as f64)))
}

/// The global test of the a-posteriori variance factor at `alpha`: χ² of the residuals
/// within its two-sided bounds for `dof` degrees of freedom; `None` without redundancy.
fn global_test(chi2: f64, dof: usize, alpha: f64) -> Option<GlobalTest> {
    (dof > 0).then(|| {
        let lower = stats::chi2_quantile(0.5 * alpha, dof as f64);
        let upper = stats::chi2_quantile(1.0 - 0.5 * alpha, dof as f64);
        GlobalTest {
            statistic: chi2,
            dof,
            lower,
            upper,
            passed: (lower..=upper).contains(&chi2),
        }
    })
}

fn singular() -> Error {
    Error::data(
        "adjust",
        "the normal equations are singular (a pose is not determined by the observations)",
    )
}

fn set_information(obs: &mut Observation, omega: &Matrix3<f64>) {
    match obs {
        Observation::Relative { information, .. } | Observation::Prior { information, .. } => {
            *information = *omega
        }
        Observation::LeverArm { information, .. }
        | Observation::LeverArmLink { information, .. } => {
            *information = omega.fixed_view::<2, 2>(0, 0).into_owned()
        }
        Observation::Heading { information, .. } => *information = omega[(0, 0)],
    }
}

/// Every pose must reach a held pose or an absolutely observed one through observations.
fn check_connected(n: usize, fixed: &[bool], observations: &[Observation]) -> Result<()> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut anchored = fixed.to_vec();
    for o in observations {
        match o.poses() {
            (a, Some(b)) => {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra] = rb;
            }
            (a, None) => anchored[a] = true,
        }
    }
    let mut root_anchored = vec![false; n];
    for (p, _) in anchored.iter().enumerate().filter(|(_, a)| **a) {
        let r = root(&mut parent, p);
        root_anchored[r] = true;
    }
    let loose: Vec<usize> = (0..n)
        .filter(|&p| !root_anchored[root(&mut parent, p)])
        .collect();
    if loose.is_empty() {
        Ok(())
    } else {
        let shown: Vec<String> = loose.iter().take(10).map(|p| p.to_string()).collect();
        Err(Error::data(
            "adjust",
            format!(
                "{} poses are not connected to the datum by any observation (poses {}{})",
                loose.len(),
                shown.join(", "),
                if loose.len() > 10 { ", …" } else { "" }
            ),
        ))
    }
}

fn chi2(prepared: &[Prepared], active: &[bool], poses: &[Xyt]) -> f64 {
    prepared
        .iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .map(|(p, _)| p.obs.chi2(poses))
        .sum()
}

fn cost(prepared: &[Prepared], active: &[bool], poses: &[Xyt], kernel: Kernel, k: f64) -> f64 {
    prepared
        .iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .map(|(p, _)| kernel.cost(p.obs.chi2(poses), k))
        .sum()
}

/// Assembles H and g at `poses`, each observation reweighted by the kernel.
fn linearise(
    system: &mut System,
    prepared: &[Prepared],
    active: &[bool],
    poses: &[Xyt],
    kernel: Kernel,
    k: f64,
) {
    system.clear();
    for (p, _) in prepared.iter().zip(active).filter(|(_, a)| **a) {
        let lin = p.obs.linearize(poses);
        let s2 = lin.residual.dot(&(lin.information * lin.residual));
        system.add(&lin, &p.slots, kernel.weight(s2, k));
    }
}

/// Solves H_λ·δ = −g and writes the stepped poses into `trial`. Returns the largest
/// component of δ, or `None` when H_λ is not positive definite.
fn try_step(
    system: &mut System,
    lambda: f64,
    poses: &[Xyt],
    trial: &mut [Xyt],
    step: &mut [f64],
) -> Option<f64> {
    if !system.factor(lambda) {
        return None;
    }
    for (s, g) in step.iter_mut().zip(&system.g) {
        *s = -g;
    }
    system.solve(step);
    let mut max_step: f64 = 0.0;
    for (p, pose) in trial.iter_mut().enumerate() {
        *pose = poses[p];
        if let Some(b) = system.block(p) {
            for c in 0..3 {
                pose[c] += step[3 * b + c];
                max_step = max_step.max(step[3 * b + c].abs());
            }
        }
    }
    Some(max_step)
}

/// Gauss-Newton, watched: full steps are taken even when the cost rises for a while
/// (far from the optimum a stiff graph such as INTEL climbs before it falls), but after
/// [`Params::watchdog`] steps without a new best the best poses are restored and
/// Levenberg-Marquardt (Nielsen's λ update) takes over, accepting only steps that lower
/// the cost. Returns the iterations and whether it converged. Long because both methods
/// share one state (the best poses, λ, ν, the trial step) across the switch: split, each
/// half would take all of it.
fn optimise(
    system: &mut System,
    prepared: &[Prepared],
    active: &[bool],
    poses: &mut Vec<Xyt>,
    params: &Params,
    kernel: Kernel,
) -> Result<(u32, bool)> {
    let k = params.kernel_width;
    let mut current = cost(prepared, active, poses, kernel, k);
    let mut best = (current, poses.clone());
    let mut strikes = 0;
    let mut gauss_newton = params.watchdog > 0;
    let mut lambda = params.lambda_initial;
    // Nielsen's factor by which λ grows on successive failures.
    let mut nu = 2.0;
    let mut step = vec![0.0; system.unknowns()];
    let mut trial = poses.clone();
    let converged = |decrease: f64, current: f64, max_step: f64| {
        (0.0..=params.relative_tolerance * current).contains(&decrease)
            || max_step < params.step_tolerance
    };
    for it in 1..=params.max_iterations {
        linearise(system, prepared, active, poses, kernel, k);
        if gauss_newton {
            if let Some(max_step) = try_step(system, 0.0, poses, &mut trial, &mut step) {
                let new = cost(prepared, active, &trial, kernel, k);
                if new.is_finite() {
                    std::mem::swap(poses, &mut trial);
                    current = new;
                    if new <= best.0 {
                        let decrease = best.0 - new;
                        best = (new, poses.clone());
                        strikes = 0;
                        if converged(decrease, new, max_step) {
                            return Ok((it, true));
                        }
                    } else {
                        strikes += 1;
                    }
                    if strikes < params.watchdog {
                        continue;
                    }
                }
            }
            // Back to the best poses, on to Levenberg-Marquardt.
            gauss_newton = false;
            poses.clone_from(&best.1);
            current = best.0;
            linearise(system, prepared, active, poses, kernel, k);
        }
        let mut factored = false;
        let (new, max_step, gain) = loop {
            if let Some(max_step) = try_step(system, lambda, poses, &mut trial, &mut step) {
                factored = true;
                let new = cost(prepared, active, &trial, kernel, k);
                if new <= current || max_step < params.step_tolerance {
                    // Gain ratio: actual against predicted decrease −2gᵀδ − δᵀHδ, which
                    // with H_λ·δ = −g is −gᵀδ + λ·δᵀ·diag(H)·δ (Marquardt's scaling).
                    let mut predicted = 0.0;
                    for (c, (s, g)) in step.iter().zip(&system.g).enumerate() {
                        predicted += -g * s + lambda * system.diagonal(c) * s * s;
                    }
                    break (
                        new,
                        max_step,
                        (current - new) / predicted.max(f64::MIN_POSITIVE),
                    );
                }
            }
            lambda *= nu;
            nu *= 2.0;
            if lambda > 1e12 {
                // No damped step lowers the cost: a minimum to working precision.
                return if factored {
                    Ok((it, true))
                } else {
                    Err(singular())
                };
            }
        };
        std::mem::swap(poses, &mut trial);
        let decrease = current - new;
        current = new;
        nu = 2.0;
        lambda = (lambda * (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0)).max(1e-12);
        if converged(decrease, current, max_step) {
            return Ok((it, true));
        }
    }
    Ok((params.max_iterations, false))
}

/// Redundancy numbers and normalised residuals from the sparse inverse.
fn observation_statistics(
    prepared: &[Prepared],
    active: &[bool],
    poses: &[Xyt],
    system: &System,
    inverse: &SparseInverse,
    alpha: f64,
) -> Vec<ObservationStats> {
    let critical: Vec<f64> = (1..=3).map(|dim| critical_w(alpha, dim)).collect();
    prepared
        .iter()
        .zip(active)
        .map(|(p, &is_active)| {
            let test = Test {
                whitener: &p.whitener,
                active: is_active,
                critical: critical[p.obs.dim() - 1],
            };
            observation_test(&p.obs, &test, poses, system, inverse)
        })
        .collect()
}

/// How one observation is tested: its information split as Ω = WᵀW, whether it took
/// part, and the |w| it is tested against.
struct Test<'a> {
    whitener: &'a Matrix3<f64>,
    active: bool,
    critical: f64,
}

/// One observation's χ², redundancy number and largest w at `poses`, from the sparse
/// inverse of the solution's normal equations.
fn observation_test(
    obs: &Observation,
    test: &Test<'_>,
    poses: &[Xyt],
    system: &System,
    inverse: &SparseInverse,
) -> ObservationStats {
    let lin = obs.linearize(poses);
    let chi2 = lin.residual.dot(&(lin.information * lin.residual));
    let e = test.whitener * lin.residual;
    // A·Q·Aᵀ over the observation's free poses.
    let count = if lin.binary { 2 } else { 1 };
    let blocks: Vec<(usize, Matrix3<f64>)> = lin.jacobians[..count]
        .iter()
        .filter_map(|(pose, j)| system.block(*pose).map(|b| (b, test.whitener * j)))
        .collect();
    let mut aqa = Matrix3::zeros();
    for (bu, au) in &blocks {
        for (bv, av) in &blocks {
            aqa += au * inverse.block(*bu, *bv) * av.transpose();
        }
    }
    let dim = obs.dim();
    // An inactive observation is predicted, not checked: R = I + A·Q·Aᵀ.
    let sign = if test.active { -1.0 } else { 1.0 };
    let diag = Vector3::from_fn(|c, _| {
        if c < dim {
            1.0 + sign * aqa[(c, c)]
        } else {
            0.0
        }
    });
    let (redundancy, w) = stats::normalized_residual(&e, &diag, dim);
    ObservationStats {
        chi2,
        redundancy,
        w,
        critical: test.critical,
        rejected: false,
        unchecked: if test.active {
            stats::unchecked_directions(&(Matrix3::identity() - aqa), dim)
        } else {
            Vec::new()
        },
    }
}
