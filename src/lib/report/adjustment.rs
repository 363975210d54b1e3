//! The reports of `stopgo adjust` and `stopgo georef`: the engine's statistics with every
//! observation named by its stations and kind, each station's coordinates with their σ,
//! 95 % ellipse and how the network holds it, and the blocks the network falls into.

use crate::algo::adjust::lines;
use crate::algo::adjust::survey::SurveyOutcome;
use crate::algo::georef;
use crate::model::pose::ellipse95;
use crate::model::{Constraint, PoseRecord};
use nalgebra::Matrix2;
use serde_json::{Map, Value, json};
use std::collections::BTreeMap;

/// The report of `adjust` as JSON; `constraints` are the survey's, in the order the
/// adjustment read them; `walls`, the adjustment with the walls as unknowns when it gave
/// the stations' coordinates.
pub fn survey_report(
    result: &SurveyOutcome,
    constraints: &[Constraint],
    walls: Option<&lines::Outcome>,
    walls_declined: Option<&str>,
) -> serde_json::Result<Value> {
    let mut v = serde_json::to_value(&result.outcome)?;
    name_observations(&mut v, |k| {
        let c = &constraints[result.constraints[k]];
        let floored = result.own_share_floored.get(k).copied().unwrap_or(false);
        json!({"from": c.from, "to": c.to, "kind": c.method, "own_share_floored": floored})
    });
    let stations: Vec<Value> = result
        .poses
        .iter()
        .zip(&result.control)
        .map(|(p, c)| {
            let mut row = station_row(p);
            row.insert("block".into(), c.block.into());
            row.insert("constraints".into(), c.constraints.into());
            row.insert("on_loop".into(), c.on_loop.into());
            row.insert("controlled".into(), c.controlled.into());
            row.insert(
                "datum".into(),
                (result.datums.get(c.block) == Some(&p.station)).into(),
            );
            Value::Object(row)
        })
        .collect();
    let blocks: Vec<Value> = result
        .datums
        .iter()
        .enumerate()
        .map(|(b, datum)| json!({"block": b, "datum": datum, "stations": result.block_stations(b)}))
        .collect();
    if let Some(m) = v.as_object_mut() {
        m.insert(
            "scan_errors".into(),
            serde_json::to_value(result.scan_errors)?,
        );
        // The poses are in the station table, labelled.
        m.remove("poses");
        m.remove("covariances");
        m.insert("stations".into(), Value::Array(stations));
        m.insert("blocks".into(), Value::Array(blocks));
        // Which adjustment the station table's coordinates and covariances come from.
        m.insert(
            "stations_from".into(),
            if walls.is_some() {
                "walls"
            } else {
                "constraints"
            }
            .into(),
        );
        if let Some(w) = walls {
            let label = |k: usize| {
                let c = &constraints[k];
                json!({"from": c.from, "to": c.to, "kind": c.method})
            };
            m.insert("walls".into(), walls_report(w, "odometry", label)?);
        }
        if let Some(why) = walls_declined {
            m.insert("walls_declined".into(), why.into());
        }
    }
    Ok(v)
}

/// The adjustment with the walls as unknowns: its statistics, the faces, every segment
/// named by its station and line, and its other observations under `others`, each named
/// by `label` of its index (an object: stations and kind).
fn walls_report(
    w: &lines::Outcome,
    others: &str,
    label: impl Fn(usize) -> Value,
) -> serde_json::Result<Value> {
    let observations: Vec<Value> = w
        .pose_observations
        .iter()
        .map(|(k, stats)| {
            let mut row = serde_json::to_value(stats)?;
            if let (Some(m), Value::Object(fields)) = (row.as_object_mut(), label(*k)) {
                m.extend(fields);
            }
            Ok(row)
        })
        .collect::<serde_json::Result<_>>()?;
    Ok(json!({
        "s0": w.s0,
        "global_test": w.global_test,
        "counts": w.counts,
        "iterations": w.iterations,
        "converged": w.converged,
        "faces": w.faces,
        "segments": w.sightings,
        others: observations,
    }))
}

/// The report of `georef` as JSON: its outcome, the joint adjustment's observations
/// named, and a station table in the CRS. A station is `controlled` when a GNSS antenna
/// mean at it entered the result (its coordinates are then checked by an observation of
/// the CRS itself, not only carried there by the registration) or the local network
/// controls it.
pub fn georef_report(o: &georef::Outcome) -> serde_json::Result<Value> {
    let mut v = serde_json::to_value(o)?;
    if let Some(j) = &o.joint {
        let label = |k: usize| {
            j.observed
                .get(k)
                .and_then(|label| serde_json::to_value(label).ok())
                .unwrap_or(Value::Null)
        };
        if let Some(adjustment) = v.pointer_mut("/joint/adjustment") {
            name_observations(adjustment, label);
            if let Some(m) = adjustment.as_object_mut() {
                // Reduced by `origin`: `joint.poses` has them in the CRS, labelled.
                m.remove("poses");
                m.remove("covariances");
            }
        }
        if let Some(m) = v.pointer_mut("/joint").and_then(Value::as_object_mut) {
            // Which adjustment `poses`, `residuals` and the station table come from.
            m.insert(
                "stations_from".into(),
                if j.walls.is_some() {
                    "walls"
                } else {
                    "adjustment"
                }
                .into(),
            );
            if let Some(w) = &j.walls {
                m.insert("walls".into(), walls_report(w, "observations", label)?);
            }
        }
    }
    let mut antennas: BTreeMap<u32, Vec<&str>> = BTreeMap::new();
    for m in o.positions.iter().filter(|m| m.used > 0) {
        antennas.entry(m.station).or_default().push(&m.antenna);
    }
    let stations: Vec<Value> = o
        .poses
        .iter()
        .zip(&o.heights)
        .map(|(p, h)| {
            let used = antennas.get(&p.station).cloned().unwrap_or_default();
            let mut row = station_row(p);
            row.insert("height_ellipsoidal_m".into(), (*h).into());
            row.insert("controlled".into(), p.controlled.into());
            row.insert("gnss_antennas".into(), used.into());
            Value::Object(row)
        })
        .collect();
    if let Some(m) = v.as_object_mut() {
        m.insert("stations".into(), Value::Array(stations));
    }
    Ok(v)
}

/// Adds each observation's label (`label(k)`, an object) to its entry in the engine's
/// `observations` and to its `rejected` entries, which refer to it by index.
fn name_observations(outcome: &mut Value, label: impl Fn(usize) -> Value) {
    let merge = |entry: &mut Value, k: usize| {
        if let (Some(m), Value::Object(fields)) = (entry.as_object_mut(), label(k)) {
            m.extend(fields);
        }
    };
    if let Some(list) = outcome
        .get_mut("observations")
        .and_then(Value::as_array_mut)
    {
        for (k, entry) in list.iter_mut().enumerate() {
            merge(entry, k);
        }
    }
    if let Some(list) = outcome.get_mut("rejected").and_then(Value::as_array_mut) {
        for entry in list.iter_mut() {
            if let Some(k) = entry.get("observation").and_then(Value::as_u64) {
                merge(entry, k as usize);
            }
        }
    }
}

/// A station's coordinates with their σ, covariance and 95 % ellipse.
fn station_row(p: &PoseRecord) -> Map<String, Value> {
    let cov = p.cov();
    let (a, b, dir) = ellipse95(&Matrix2::new(
        cov[(0, 0)],
        cov[(0, 1)],
        cov[(1, 0)],
        cov[(1, 1)],
    ));
    let row = json!({
        "station": p.station,
        "name": p.name,
        "frame_id": p.frame_id,
        "x_m": p.x,
        "y_m": p.y,
        "heading_rad": p.theta,
        "sigma_x_m": cov[(0, 0)].max(0.0).sqrt(),
        "sigma_y_m": cov[(1, 1)].max(0.0).sqrt(),
        "covariance_xy_m2": cov[(0, 1)],
        "sigma_heading_rad": cov[(2, 2)].max(0.0).sqrt(),
        "ellipse_95": {"semi_major_m": a, "semi_minor_m": b, "direction_rad": dir},
    });
    match row {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}
