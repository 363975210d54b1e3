//! The relative-pose metric of Kümmerle et al. (2009): for each ground-truth relation
//! between two scans, the error of the estimated relative pose, δ* ⊖ δ; reported as the
//! mean and standard deviation of its translation (m) and rotation (deg) over the
//! relations whose two scans are stations of the survey — the figures the SLAM benchmark
//! tables give (Cartographer on Intel: 0.0229 m, 0.453°).

use crate::model::Relation;
use crate::model::{Pose2, pose2, wrap_angle};
use serde::{Deserialize, Serialize};

/// Mean, standard deviation and largest of one error component.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
    pub max: f64,
}

impl Spread {
    fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Spread::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        Spread {
            mean,
            sd: var.sqrt(),
            max: v.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// One relation scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationError {
    pub station_i: u32,
    pub station_j: u32,
    /// |translation| of δ*⁻¹ ∘ δ, m, and |rotation|, deg.
    pub translation_m: f64,
    pub rotation_deg: f64,
}

/// The metric over the relations that could be scored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RelationsOutcome {
    /// Relations in the file, and those whose two scans are two stations of the survey.
    pub relations: usize,
    pub scored: usize,
    pub translation_m: Spread,
    pub rotation_deg: Spread,
    pub errors: Vec<RelationError>,
}

/// Scores `poses` (station, stamp in ns on the survey's clock, pose) against `relations`;
/// `offset_s` is added to the survey's stamps to give the relations' clock, and a scan
/// matches a relation's time within `tolerance_s`.
pub fn score(
    relations: &[Relation],
    poses: &[(u32, u64, Pose2)],
    offset_s: f64,
    tolerance_s: f64,
) -> RelationsOutcome {
    let mut by_time: Vec<(f64, u32, Pose2)> = poses
        .iter()
        .map(|&(s, t, p)| (t as f64 * 1e-9 + offset_s, s, p))
        .collect();
    by_time.sort_by(|a, b| a.0.total_cmp(&b.0));
    let find = |t: f64| {
        let k = by_time.partition_point(|e| e.0 < t);
        [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter_map(|i| by_time.get(i))
            .filter(|e| (e.0 - t).abs() <= tolerance_s)
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|e| (e.1, e.2))
    };
    let errors: Vec<RelationError> = relations
        .iter()
        .filter_map(|r| {
            let (si, pi) = find(r.t_i)?;
            let (sj, pj) = find(r.t_j)?;
            // Both ends on one station: the survey has one scan where the relation has two.
            if si == sj {
                return None;
            }
            let e = pose2(r.dx, r.dy, r.dyaw).inverse() * (pi.inverse() * pj);
            Some(RelationError {
                station_i: si,
                station_j: sj,
                translation_m: e.translation.vector.norm(),
                rotation_deg: wrap_angle(e.rotation.angle()).abs().to_degrees(),
            })
        })
        .collect();
    let t: Vec<f64> = errors.iter().map(|e| e.translation_m).collect();
    let r: Vec<f64> = errors.iter().map(|e| e.rotation_deg).collect();
    RelationsOutcome {
        relations: relations.len(),
        scored: errors.len(),
        translation_m: Spread::of(&t),
        rotation_deg: Spread::of(&r),
        errors,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trajectory_scores_zero_against_its_own_relations_and_its_error_otherwise() {
        let truth: Vec<(u32, u64, Pose2)> = (0..20)
            .map(|k| {
                let a = k as f64 * 0.3;
                (
                    k,
                    k as u64 * 1_000_000_000,
                    pose2(3.0 * a.cos(), 2.0 * a.sin(), a + 0.2),
                )
            })
            .collect();
        let offset = 1000.0;
        let relations: Vec<Relation> = (0..19)
            .map(|k| {
                let d = truth[k].2.inverse() * truth[k + 1].2;
                Relation {
                    t_i: k as f64 + offset,
                    t_j: (k + 1) as f64 + offset,
                    dx: d.translation.x,
                    dy: d.translation.y,
                    dyaw: d.rotation.angle(),
                }
            })
            .collect();
        let exact = score(&relations, &truth, offset, 1e-3);
        assert_eq!(exact.scored, 19);
        assert!(exact.translation_m.max < 1e-12 && exact.rotation_deg.max < 1e-9);
        // Every pose turned by 0.01 rad about its own origin: each relation is off by
        // that turn, and its translation by 0.01 of the step length.
        let turned: Vec<(u32, u64, Pose2)> = truth
            .iter()
            .enumerate()
            .map(|(k, &(s, t, p))| {
                (
                    s,
                    t,
                    p * pose2(0.0, 0.0, if k % 2 == 0 { 0.01 } else { 0.0 }),
                )
            })
            .collect();
        let off = score(&relations, &turned, offset, 1e-3);
        assert!((off.rotation_deg.mean - 0.01f64.to_degrees()).abs() < 1e-9);
        // Out of the clock's tolerance, nothing is scored.
        assert_eq!(score(&relations, &truth, offset + 0.5, 1e-3).scored, 0);
    }
}
