//! The report of `stopgo adjust` on a survey: the engine's statistics with every
//! observation named by its stations and kind, each station's coordinates with their σ,
//! 95 % ellipse and how the network holds it, and the blocks the network falls into.

use crate::algo::adjust::survey::SurveyOutcome;
use crate::model::Constraint;
use crate::model::pose::ellipse95;
use nalgebra::Matrix2;
use serde_json::{Value, json};

/// The report as JSON; `constraints` are the survey's, in the order the adjustment read them.
pub fn survey_report(
    result: &SurveyOutcome,
    constraints: &[Constraint],
) -> serde_json::Result<Value> {
    let o = &result.outcome;
    let mut v = serde_json::to_value(o)?;
    let named = |k: usize| {
        let c = &constraints[result.constraints[k]];
        (c.from, c.to, c.method.as_str())
    };
    if let Some(list) = v.get_mut("observations").and_then(Value::as_array_mut) {
        for (k, entry) in list.iter_mut().enumerate() {
            let (from, to, kind) = named(k);
            if let Some(m) = entry.as_object_mut() {
                m.insert("from".into(), from.into());
                m.insert("to".into(), to.into());
                m.insert("kind".into(), kind.into());
            }
        }
    }
    if let Some(list) = v.get_mut("rejected").and_then(Value::as_array_mut) {
        for entry in list.iter_mut() {
            let Some(k) = entry.get("observation").and_then(Value::as_u64) else {
                continue;
            };
            let (from, to, kind) = named(k as usize);
            if let Some(m) = entry.as_object_mut() {
                m.insert("from".into(), from.into());
                m.insert("to".into(), to.into());
                m.insert("kind".into(), kind.into());
            }
        }
    }
    if let Some(m) = v.as_object_mut() {
        m.insert(
            "scan_errors".into(),
            serde_json::to_value(result.scan_errors)?,
        );
    }
    let stations: Vec<Value> = result
        .poses
        .iter()
        .zip(&result.control)
        .map(|(p, c)| {
            let cov = p.cov();
            let (a, b, dir) = ellipse95(&Matrix2::new(
                cov[(0, 0)],
                cov[(0, 1)],
                cov[(1, 0)],
                cov[(1, 1)],
            ));
            json!({
                "station": p.station,
                "name": p.name,
                "block": c.block,
                "frame_id": p.frame_id,
                "x_m": p.x,
                "y_m": p.y,
                "heading_rad": p.theta,
                "sigma_x_m": cov[(0, 0)].max(0.0).sqrt(),
                "sigma_y_m": cov[(1, 1)].max(0.0).sqrt(),
                "covariance_xy_m2": cov[(0, 1)],
                "sigma_heading_rad": cov[(2, 2)].max(0.0).sqrt(),
                "ellipse_95": {"semi_major_m": a, "semi_minor_m": b, "direction_rad": dir},
                "constraints": c.constraints,
                "on_loop": c.on_loop,
                "controlled": c.controlled,
                "datum": result.datums.get(c.block) == Some(&p.station),
            })
        })
        .collect();
    let blocks: Vec<Value> = result
        .datums
        .iter()
        .enumerate()
        .map(|(b, datum)| {
            let ids: Vec<u32> = result
                .poses
                .iter()
                .filter(|p| p.block as usize == b)
                .map(|p| p.station)
                .collect();
            json!({"block": b, "datum": datum, "stations": ids})
        })
        .collect();
    if let Some(m) = v.as_object_mut() {
        // The poses are in the station table, labelled.
        m.remove("poses");
        m.remove("covariances");
        m.insert("stations".into(), Value::Array(stations));
        m.insert("blocks".into(), Value::Array(blocks));
    }
    Ok(v)
}
