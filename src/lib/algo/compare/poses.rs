//! The check against a reference trajectory: each station matched by name or time, a rigid
//! fit, the absolute and relative pose errors.

use super::datum::robust_limit;
use super::{Align, Datum, Params, rms};
use crate::algo::georef::helmert;
use crate::error::{Error, Result};
use crate::model::{Pose2, PoseRecord, pose2, wrap_angle, xyt};
use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

pub use crate::model::TruthPose;

/// One station's pose error (plan − truth after the datum).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseError {
    pub station: String,
    pub x: f64,
    pub y: f64,
    pub dx: f64,
    pub dy: f64,
    pub dheading_deg: f64,
}

/// The comparison with a reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosesOutcome {
    pub errors: Vec<PoseError>,
    pub unmatched: Vec<String>,
    pub datum: Option<Datum>,
    /// Stations the datum was fitted without: beyond 3 robust σ of its residuals. Their
    /// errors are in `errors` and the figures all the same.
    #[serde(default)]
    pub left_out: Vec<String>,
    /// Absolute trajectory error: √(mean |Δp|²), m.
    pub ate_rmse_m: f64,
    pub ate_max_m: f64,
    pub heading_rmse_deg: f64,
    /// Relative pose error between consecutive stations: RMSE of the translation (m) and
    /// rotation (deg) of (T_iᵀ T_i+1)_plan against the truth's.
    pub rpe_rmse_m: Option<f64>,
    pub rpe_heading_rmse_deg: Option<f64>,
}

/// Whether two station names are the same station: equal, or equal but for the zero
/// padding of their number (`S01` and `S1`: the simulator pads, `ingest` does not).
fn same_station(a: &str, b: &str) -> bool {
    let split = |n: &str| {
        let digits = n.len() - n.trim_end_matches(|c: char| c.is_ascii_digit()).len();
        let (prefix, number) = n.split_at(n.len() - digits);
        (
            prefix.to_string(),
            number.trim_start_matches('0').to_string(),
        )
    };
    // A reference without names (a CARMEN log's poses) is matched by time.
    !a.is_empty() && (a == b || split(a) == split(b))
}

/// Each station paired with its reference pose (by name, else by time), and the names of
/// those that have none.
fn matched<'a>(
    truth: &'a [TruthPose],
    plan: &'a [PoseRecord],
    params: &Params,
) -> (Vec<(&'a TruthPose, &'a PoseRecord)>, Vec<String>) {
    let tol = (params.time_tolerance * 1e9) as u64;
    let mut pairs: Vec<(&TruthPose, &PoseRecord)> = Vec::new();
    let mut unmatched = Vec::new();
    for p in plan {
        let t = truth
            .iter()
            .find(|t| same_station(&t.name, &p.name))
            .or_else(|| {
                truth
                    .iter()
                    .min_by_key(|t| t.stamp_ns.abs_diff(p.stamp_ns))
                    .filter(|t| t.stamp_ns.abs_diff(p.stamp_ns) <= tol)
            });
        match t {
            Some(t) => pairs.push((t, p)),
            None => unmatched.push(p.name.clone()),
        }
    }
    (pairs, unmatched)
}

/// The rigid fit of the stations onto their reference poses, every station weighted
/// alike.
fn trajectory_datum(pairs: &[(&TruthPose, &PoseRecord)]) -> Result<Datum> {
    let hp: Vec<helmert::Pair> = pairs
        .iter()
        .map(|(t, p)| helmert::Pair {
            local: Vector2::new(p.x, p.y),
            grid: Vector2::new(t.x, t.y),
            covariance: Matrix2::identity(),
        })
        .collect();
    let fit = helmert::fit(&hp, Some(1.0)).ok_or_else(|| {
        Error::data(
            "compare",
            "too few distinct stations to align the truth poses",
        )
    })?;
    Ok(Datum {
        tx_m: fit.tx,
        ty_m: fit.ty,
        rotation_deg: fit.rotation.to_degrees(),
        sigma: [0.0; 3],
        s0: fit.s0,
        dof: fit.dof,
        pairs: hp.len(),
    })
}

/// The rigid fit of the stations onto their reference poses, refitted without the
/// stations beyond 3 robust σ of its residuals (and beyond 3 × the σ floor, so that
/// exact data lose none) until none is left out anew: one station placed metres off
/// must not turn the rest. Returns the datum and the stations it leaves out, in order.
fn robust_trajectory_datum(
    pairs: &[(&TruthPose, &PoseRecord)],
    params: &Params,
) -> Result<(Datum, Vec<usize>)> {
    let mut kept = vec![true; pairs.len()];
    let mut rounds = params.iterations.max(1);
    loop {
        let subset: Vec<(&TruthPose, &PoseRecord)> = (0..pairs.len())
            .filter(|&k| kept[k])
            .map(|k| pairs[k])
            .collect();
        let datum = trajectory_datum(&subset)?;
        let t = datum.pose();
        let d: Vec<f64> = pairs
            .iter()
            .map(|(r, p)| {
                (t * nalgebra::Point2::new(p.x, p.y) - nalgebra::Point2::new(r.x, r.y)).norm()
            })
            .collect();
        let kept_d: Vec<f64> = (0..pairs.len())
            .filter(|&k| kept[k])
            .map(|k| d[k])
            .collect();
        let limit = robust_limit(&kept_d).max(3.0 * params.sigma_floor);
        let next: Vec<bool> = d.iter().map(|&e| e <= limit).collect();
        rounds -= 1;
        // Two stations fix a rigid datum; fewer inliers than that is no consensus.
        if next == kept || next.iter().filter(|&&k| k).count() < 2 || rounds == 0 {
            let left_out = (0..pairs.len()).filter(|&k| !kept[k]).collect();
            return Ok((datum, left_out));
        }
        kept = next;
    }
}

/// Compares the plan's station poses with a reference trajectory: each station by its
/// name, else by time.
pub fn poses(
    truth: &[TruthPose],
    plan: &[PoseRecord],
    local: bool,
    params: &Params,
) -> Result<PosesOutcome> {
    let (pairs, unmatched) = matched(truth, plan, params);
    if pairs.is_empty() {
        return Err(Error::data(
            "compare",
            "no station of the plan is in the truth poses (by name or time)",
        ));
    }
    let helmert = match params.align {
        Align::Auto => local,
        Align::Helmert => true,
        Align::None => false,
    };
    let (datum, left_out) = if helmert {
        let (d, out) = robust_trajectory_datum(&pairs, params)?;
        (Some(d), out)
    } else {
        (None, Vec::new())
    };
    let t = datum
        .as_ref()
        .map(Datum::pose)
        .unwrap_or_else(Pose2::identity);
    let placed: Vec<Pose2> = pairs.iter().map(|(_, p)| t * p.pose()).collect();
    let reference: Vec<Pose2> = pairs
        .iter()
        .map(|(r, _)| pose2(r.x, r.y, r.heading))
        .collect();
    let errors: Vec<PoseError> = pairs
        .iter()
        .zip(placed.iter().zip(&reference))
        .map(|((r, p), (e, g))| {
            let [ex, ey, eh] = xyt(e);
            PoseError {
                station: p.name.clone(),
                x: r.x,
                y: r.y,
                dx: ex - g.translation.x,
                dy: ey - g.translation.y,
                dheading_deg: wrap_angle(eh - r.heading).to_degrees(),
            }
        })
        .collect();
    let rel: Vec<(f64, f64)> = (1..placed.len())
        .map(|i| {
            let e = placed[i - 1].inverse() * placed[i];
            let g = reference[i - 1].inverse() * reference[i];
            let d = g.inverse() * e;
            (
                d.translation.vector.norm(),
                wrap_angle(d.rotation.angle()).to_degrees(),
            )
        })
        .collect();
    Ok(PosesOutcome {
        ate_rmse_m: rms(errors.iter().map(|e| e.dx.hypot(e.dy))).unwrap_or(0.0),
        ate_max_m: errors.iter().map(|e| e.dx.hypot(e.dy)).fold(0.0, f64::max),
        heading_rmse_deg: rms(errors.iter().map(|e| e.dheading_deg)).unwrap_or(0.0),
        rpe_rmse_m: rms(rel.iter().map(|r| r.0)),
        rpe_heading_rmse_deg: rms(rel.iter().map(|r| r.1)),
        left_out: left_out.iter().map(|&k| pairs[k].1.name.clone()).collect(),
        errors,
        unmatched,
        datum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(name: &str, stamp_ns: u64, x: f64) -> PoseRecord {
        PoseRecord {
            stamp_ns,
            station: 0,
            name: name.to_string(),
            frame_id: "local".to_string(),
            x,
            y: 0.0,
            theta: 0.0,
            covariance: [0.0; 9],
            block: 0,
            constraints: 0,
            controlled: false,
        }
    }

    fn truth(name: &str, stamp_ns: u64, x: f64) -> TruthPose {
        TruthPose {
            name: name.to_string(),
            stamp_ns,
            x,
            y: 0.0,
            heading: 0.0,
        }
    }

    #[test]
    fn station_names_match_up_to_the_zero_padding_of_their_number() {
        assert!(same_station("S01", "S1"));
        assert!(same_station("S010", "S10"));
        assert!(same_station("S0", "S00"));
        assert!(!same_station("S1", "S10"));
        assert!(!same_station("P1", "S1"));
        assert!(!same_station("", ""));
        assert!(same_station("corner", "corner"));
    }

    #[test]
    fn every_station_is_matched_by_its_name_or_else_by_its_time() {
        let second = 1_000_000_000;
        let plan = [
            record("S1", 0, 0.0),
            record("S10", 10 * second, 1.0),
            record("X", 20 * second, 2.0),
            record("Y", 90 * second, 3.0),
        ];
        // Names padded as the simulator writes them, times off by more than the tolerance
        // except for the third station's, and the fourth's nowhere.
        let reference = [
            truth("S01", 3 * second, 0.0),
            truth("S010", 15 * second, 1.0),
            truth("T3", 20 * second + second / 10, 2.0),
        ];
        let params = Params {
            align: Align::None,
            ..Params::default()
        };
        let o = poses(&reference, &plan, false, &params).unwrap();
        assert_eq!(o.unmatched, vec!["Y".to_string()]);
        assert_eq!(o.errors.len(), 3);
        assert!(
            o.errors.iter().all(|e| e.dx.abs() < 1e-12),
            "{:?}",
            o.errors
        );
    }

    #[test]
    fn a_local_trajectory_is_carried_onto_its_truth_by_the_datum_with_no_error_left() {
        let datum = pose2(250.0, -40.0, 1.1);
        let local = [
            (0.0, 0.0, 0.0),
            (5.0, 0.0, 0.5),
            (5.0, 3.0, 2.0),
            (0.0, 3.0, -2.5),
        ];
        let plan: Vec<PoseRecord> = local
            .iter()
            .enumerate()
            .map(|(k, &(x, y, theta))| PoseRecord {
                y,
                theta,
                ..record(&format!("S{k}"), k as u64, x)
            })
            .collect();
        let truth: Vec<TruthPose> = local
            .iter()
            .enumerate()
            .map(|(k, &(x, y, theta))| {
                let p = datum * pose2(x, y, theta);
                TruthPose {
                    name: format!("S{k}"),
                    stamp_ns: k as u64,
                    x: p.translation.x,
                    y: p.translation.y,
                    heading: p.rotation.angle(),
                }
            })
            .collect();
        let o = poses(&truth, &plan, true, &Params::default()).unwrap();
        let d = o.datum.expect("a local plan gets a datum");
        assert!(
            (d.tx_m - 250.0).abs() < 1e-9 && (d.ty_m + 40.0).abs() < 1e-9,
            "{d:?}"
        );
        assert!((d.rotation_deg - 1.1f64.to_degrees()).abs() < 1e-9);
        assert!(o.ate_rmse_m < 1e-9 && o.heading_rmse_deg < 1e-9);
        assert!(o.rpe_rmse_m.unwrap() < 1e-9);
        assert!(o.unmatched.is_empty());
    }

    #[test]
    fn a_station_placed_metres_off_is_left_out_of_the_datum_and_turns_nothing() {
        let datum = pose2(10.0, 20.0, 0.3);
        let truth: Vec<TruthPose> = (0..8)
            .map(|k| {
                let p = datum * pose2(k as f64 * 2.0, (k % 2) as f64 * 3.0, 0.0);
                TruthPose {
                    name: format!("S{k}"),
                    stamp_ns: k,
                    x: p.translation.x,
                    y: p.translation.y,
                    heading: p.rotation.angle(),
                }
            })
            .collect();
        let mut plan: Vec<PoseRecord> = (0..8)
            .map(|k| PoseRecord {
                y: (k % 2) as f64 * 3.0,
                ..record(&format!("S{k}"), k, k as f64 * 2.0)
            })
            .collect();
        // Station S5 placed 9.8 m off, as a wrong constraint would.
        plan[5].x += 9.0;
        plan[5].y -= 4.0;
        let o = poses(&truth, &plan, true, &Params::default()).unwrap();
        assert_eq!(o.left_out, ["S5"]);
        let d = o.datum.unwrap();
        assert!(
            (d.tx_m - 10.0).abs() < 1e-9 && (d.ty_m - 20.0).abs() < 1e-9,
            "{d:?}"
        );
        assert!((d.rotation_deg - 0.3f64.to_degrees()).abs() < 1e-9);
        for e in o.errors.iter().filter(|e| e.station != "S5") {
            assert!(e.dx.hypot(e.dy) < 1e-9, "{e:?}");
        }
        // The figures still count the station: the check is of every station.
        assert!((o.ate_max_m - 9f64.hypot(4.0)).abs() < 1e-9);
    }
}
