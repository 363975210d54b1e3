//! The adjustment of a survey: stations and the registration's constraints turned into a
//! [`Problem`], initial values chained along a spanning tree, the result as pose records.

use super::{Datum, Observation, Outcome, Params, Problem, control, scans, solve};
use crate::error::{Error, Result};
use crate::model::pose::{array_to_mat3, mat3_to_array};
use crate::model::{Constraint, PoseRecord, ScanCovariance, Station, pose2, xyt};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};

/// The stage's parameters: the engine's and the datum.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurveyParams {
    #[serde(flatten)]
    pub adjust: Params,
    /// Station id held fixed (the datum of the local frame); if unset, the first station of
    /// the largest block.
    pub fix: Option<u32>,
    /// Ignore what the stations' scans share among their constraints ([`scans`]).
    pub independent_constraints: bool,
}

/// The adjusted survey.
#[derive(Debug, Clone)]
pub struct SurveyOutcome {
    /// One per station, in the order of `/stations`.
    pub poses: Vec<PoseRecord>,
    pub outcome: Outcome,
    /// The station id of each pose index.
    pub station_ids: Vec<u32>,
    /// The constraints that became observations, by index into the input.
    pub constraints: Vec<usize>,
    /// How each station is held (in the order of `/stations`), from the constraints data
    /// snooping kept.
    pub control: Vec<control::Control>,
    /// Each block's datum station (block 0: the one held).
    pub datums: Vec<u32>,
    /// What the scans' shared error was modelled for.
    pub scan_errors: scans::Modelled,
    /// Per observation: its own share was raised to [`scans::LEAST_OWN_SHARE`].
    pub own_share_floored: Vec<bool>,
}

impl SurveyOutcome {
    /// The stations of block `b`, in station order.
    pub fn block_stations(&self, b: usize) -> Vec<u32> {
        self.poses
            .iter()
            .filter(|p| p.block as usize == b)
            .map(|p| p.station)
            .collect()
    }
}

/// A survey as the engine's problem, before it is solved.
#[derive(Debug, Clone)]
pub struct SurveyProblem {
    /// One pose per station (order of `/stations`), the blocks' datums fixed; initial
    /// values from the survey's poses (block 0) or chained along the constraints.
    pub problem: Problem,
    /// The constraints that became observations, by index into the input.
    pub constraints: Vec<usize>,
    /// (from, to) pose indices of each observation.
    pub edges: Vec<(usize, usize)>,
    /// Each station's block (0: the datum's).
    pub block: Vec<usize>,
    /// Each block's datum, a pose index.
    pub datums: Vec<usize>,
    /// Each station's scan covariance (zero where the survey has none).
    pub scans: Vec<Matrix3<f64>>,
    /// What the scans' shared error was modelled for.
    pub scan_errors: scans::Modelled,
    /// Per observation: its own share was raised to [`scans::LEAST_OWN_SHARE`].
    pub own_share_floored: Vec<bool>,
}

/// The stations and constraints as a problem. Initial values come from `initial` where a
/// station of the datum's block has one, else from chaining constraints from each block's
/// datum: `fix` (a station id) or the first station of the largest block. With `scans`,
/// a constraint measured by the scans keeps its own part of the covariance, one that is
/// not (odometry) gets theirs added ([`scans`]).
///
/// # Errors
/// When there are no stations, a constraint names a station that is not in `stations`
/// or links one to itself, or the held station does not exist.
pub fn survey_problem(
    stations: &[Station],
    constraints: &[Constraint],
    initial: &[PoseRecord],
    scan_covariances: &[ScanCovariance],
    fix: Option<u32>,
) -> Result<SurveyProblem> {
    if stations.is_empty() {
        return Err(Error::data("adjust", "the survey has no stations"));
    }
    let index: HashMap<u32, usize> = stations
        .iter()
        .enumerate()
        .map(|(k, s)| (s.id, k))
        .collect();
    let datum = fix
        .map(|id| {
            index
                .get(&id)
                .copied()
                .ok_or_else(|| Error::parameter("--fix", format!("{id}: no such station")))
        })
        .transpose()?;
    let by_station = scans::by_station(scan_covariances);
    let scan_of = |id: u32| by_station.get(&id).copied().unwrap_or_else(Matrix3::zeros);
    let Relatives {
        observations,
        own_share_floored,
        used,
        links,
    } = relatives(stations.len(), constraints, &index, &scan_of)?;
    // A network that falls apart is adjusted block by block, each held at its own first
    // station (the datum's block at the datum): one solve, independent blocks.
    let edges: Vec<(usize, usize)> = observations
        .iter()
        .map(|o| {
            let (a, b) = o.poses();
            (a, b.expect("relative observations"))
        })
        .collect();
    let (block, datums) = control::blocks(stations.len(), &edges, datum);
    let mut poses: Vec<Option<[f64; 3]>> = vec![None; stations.len()];
    for p in initial {
        if let Some(&k) = index.get(&p.station) {
            // Initial values from another frame would be wrong for another block.
            if block[k] == 0 {
                poses[k] = Some([p.x, p.y, p.theta]);
            }
        }
    }
    let mut fixed = vec![false; stations.len()];
    for &d in &datums {
        if poses[d].is_none() {
            poses[d] = Some([0.0, 0.0, 0.0]);
        }
        fixed[d] = true;
        chain_initial_values(&mut poses, &links, &observations, d);
    }
    Ok(SurveyProblem {
        problem: Problem {
            poses: poses.iter().map(|p| p.unwrap_or([0.0; 3])).collect(),
            fixed,
            observations,
        },
        constraints: used,
        edges,
        block,
        datums,
        scans: stations.iter().map(|s| scan_of(s.id)).collect(),
        scan_errors: scans::Modelled {
            stations: stations
                .iter()
                .filter(|s| by_station.contains_key(&s.id))
                .count(),
            own_share_floored: own_share_floored.iter().filter(|&&f| f).count(),
        },
        own_share_floored,
    })
}

/// The constraints as relative observations, with what [`survey_problem`] keeps of each.
struct Relatives {
    observations: Vec<Observation>,
    /// Whether the constraint's own share of its covariance was floored ([`scans`]).
    own_share_floored: Vec<bool>,
    /// The constraint each observation stands for.
    used: Vec<usize>,
    /// Each station's neighbours: (station, observation, whether it is the `from` end).
    links: Vec<Vec<(usize, usize, bool)>>,
}

/// Each constraint between stations of `index` as a relative observation whose
/// information has the scans' shared error (`scan_of`) taken out.
fn relatives(
    stations: usize,
    constraints: &[Constraint],
    index: &HashMap<u32, usize>,
    scan_of: &dyn Fn(u32) -> Matrix3<f64>,
) -> Result<Relatives> {
    let mut own_share_floored = Vec::with_capacity(constraints.len());
    let mut observations = Vec::with_capacity(constraints.len());
    let mut used = Vec::with_capacity(constraints.len());
    let mut links: Vec<Vec<(usize, usize, bool)>> = vec![Vec::new(); stations];
    for (k, c) in constraints.iter().enumerate() {
        let lookup =
            |id: u32| {
                index.get(&id).copied().ok_or_else(|| {
                Error::data("adjust", format!(
                    "constraint {k} ({} → {}) names station {id}, which is not on /stations",
                    c.from, c.to
                ))
            })
            };
        let (from, to) = (lookup(c.from)?, lookup(c.to)?);
        if from == to {
            return Err(Error::data(
                "adjust",
                format!("constraint {k} links station {} to itself", c.from),
            ));
        }
        links[from].push((to, observations.len(), true));
        links[to].push((from, observations.len(), false));
        let measured = [c.x, c.y, c.theta];
        let (information, floored) = scans::information(
            &c.information_matrix(),
            &measured,
            &scan_of(c.from),
            &scan_of(c.to),
            c.correspondences > 0,
        );
        own_share_floored.push(floored);
        observations.push(Observation::Relative {
            from,
            to,
            measured,
            information,
        });
        used.push(k);
    }
    Ok(Relatives {
        observations,
        own_share_floored,
        used,
        links,
    })
}

/// Adjusts the stations' poses from the constraints ([`survey_problem`], then the engine).
///
/// # Errors
/// As [`survey_problem`], or when the engine fails.
pub fn adjust_survey(
    stations: &[Station],
    constraints: &[Constraint],
    initial: &[PoseRecord],
    scan_covariances: &[ScanCovariance],
    params: &SurveyParams,
) -> Result<SurveyOutcome> {
    let SurveyProblem {
        problem,
        constraints: used,
        edges,
        block,
        datums,
        scans: scan,
        scan_errors,
        own_share_floored,
    } = survey_problem(
        stations,
        constraints,
        initial,
        if params.independent_constraints {
            &[]
        } else {
            scan_covariances
        },
        params.fix,
    )?;
    let mut outcome = solve(&problem, &params.adjust)?;
    if params.adjust.statistics {
        for (k, cov) in outcome.covariances.iter_mut().enumerate() {
            let datum = match outcome.datum {
                Datum::Fixed { .. } => Some(datums[block[k]]),
                Datum::Absolute => None,
            };
            if datum == Some(k) {
                continue;
            }
            let datum = datum.map(|d| (&outcome.poses[d], &scan[d]));
            let added = scans::pose_covariance(&outcome.poses[k], &scan[k], datum);
            *cov = mat3_to_array(&(array_to_mat3(cov) + added));
        }
    }
    let kept: Vec<(usize, usize)> = edges
        .iter()
        .enumerate()
        .filter(|(k, _)| !outcome.observations.get(*k).is_some_and(|o| o.rejected))
        .map(|(_, e)| *e)
        .collect();
    let control = control::control(stations.len(), &kept, &block, &datums);
    let frame_of = |b: usize| match (&outcome.datum, b) {
        (Datum::Absolute, _) => "absolute".to_string(),
        (Datum::Fixed { .. }, b) => crate::model::pose::block_frame(b),
    };
    let records = stations
        .iter()
        .zip(outcome.poses.iter().zip(&outcome.covariances))
        .zip(&control)
        .map(|((s, (p, cov)), c)| PoseRecord {
            stamp_ns: s.start_ns,
            station: s.id,
            name: s.name.clone(),
            frame_id: frame_of(c.block),
            x: p[0],
            y: p[1],
            theta: p[2],
            covariance: *cov,
            block: c.block as u32,
            constraints: c.constraints as u32,
            controlled: c.controlled,
        })
        .collect();
    Ok(SurveyOutcome {
        poses: records,
        outcome,
        station_ids: stations.iter().map(|s| s.id).collect(),
        constraints: used,
        control,
        datums: datums.iter().map(|&d| stations[d].id).collect(),
        scan_errors,
        own_share_floored,
    })
}

/// Breadth-first from the datum: every station without a value gets the first neighbour's
/// value composed with their constraint (`pose_to = pose_from ∘ T`, or its inverse).
fn chain_initial_values(
    poses: &mut [Option<[f64; 3]>],
    links: &[Vec<(usize, usize, bool)>],
    observations: &[Observation],
    datum: usize,
) {
    let mut seen = vec![false; poses.len()];
    let mut queue = VecDeque::from([datum]);
    seen[datum] = true;
    while let Some(a) = queue.pop_front() {
        let pa = poses[a].expect("queued stations have a value");
        let pa = pose2(pa[0], pa[1], pa[2]);
        for &(b, k, forward) in &links[a] {
            if seen[b] {
                continue;
            }
            seen[b] = true;
            if poses[b].is_none() {
                let Observation::Relative { measured: m, .. } = observations[k] else {
                    continue;
                };
                let t = pose2(m[0], m[1], m[2]);
                let pb = if forward { pa * t } else { pa * t.inverse() };
                poses[b] = Some(xyt(&pb));
            }
            queue.push_back(b);
        }
    }
}
