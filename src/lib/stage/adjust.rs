//! `adjust`: the stations' least-squares adjustment from the registration's constraints
//! (and, with the walls as unknowns, from the segments) → `/poses` and `/tf`; and the
//! adjustment of a g2o pose graph on its own.

use super::{Products, Stage, StageSpec, id_list, write_json};
use crate::algo::adjust::survey::{SurveyOutcome, SurveyParams, adjust_survey};
use crate::algo::adjust::{self, lines};
use crate::error::{Error, Result};
use crate::io::g2o::Graph;
use crate::io::mcap::{SurveyFile, topics};
use crate::io::path::write_file_atomic;
use crate::model::{Constraint, Features, FrameTransform, PoseRecord, ScanCovariance, Station};
use serde::Serialize;
use std::path::Path;

/// Rejected constraints named in the warning; the report has the rest.
const REJECTIONS_LISTED: usize = 5;

/// The walls' adjustment refines the constraints': a station it moves farther than this
/// squared Mahalanobis distance of the constraints' covariance (10σ in 3-D; sound surveys
/// reach 20) had its faces grouped at poses too far off to group them.
const WALLS_AGREEMENT_GATE: f64 = 100.0;

/// Why the walls' poses cannot be believed: the station they move farthest from the
/// constraints' adjustment, when beyond [`WALLS_AGREEMENT_GATE`].
fn walls_disagreement(constraints: &SurveyOutcome, walls: &lines::Outcome) -> Option<String> {
    let (m2, p, d) = constraints
        .poses
        .iter()
        .zip(walls.poses.iter().zip(&walls.adjusted))
        .filter(|(_, (_, adjusted))| **adjusted)
        .filter_map(|(p, (w, _))| {
            let d = nalgebra::Vector3::new(
                w[0] - p.x,
                w[1] - p.y,
                crate::model::wrap_angle(w[2] - p.theta),
            );
            let information = p.cov().try_inverse()?;
            Some(((d.transpose() * information * d)[0], p, d))
        })
        .max_by(|a, b| a.0.total_cmp(&b.0))?;
    (m2 > WALLS_AGREEMENT_GATE).then(|| {
        format!(
            "the walls move station {} by {:.3} m and {:.2}° from the constraints' adjustment, {m2:.0} in squared Mahalanobis distance of its covariance (at most {WALLS_AGREEMENT_GATE}): its faces were grouped at poses too far off to group them",
            p.name,
            d.xy().norm(),
            d[2].to_degrees()
        )
    })
}

/// Which adjustment places the stations.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// The walls where the survey has segments and their adjustment can be made (every
    /// station determined, a solvable network); else the constraints, with a warning
    /// saying why.
    Auto,
    /// The wall faces as unknowns, the segments on `/features` observing them; an error
    /// where they do not determine a station.
    Walls,
    /// The registration's constraints alone (the segments' adjustment is not tried).
    Constraints,
}

/// The adjustment's parameters, and which adjustment places the stations, as provenance
/// records them.
#[derive(Debug, Clone, Serialize)]
pub struct Params {
    #[serde(flatten)]
    pub survey: SurveyParams,
    pub model: Model,
}

/// The constraints' adjustment, the constraints it read, and the walls' adjustment.
pub struct Outcome {
    pub adjustment: SurveyOutcome,
    pub constraints: Vec<Constraint>,
    pub walls: Option<lines::Outcome>,
    /// Why `auto` kept the constraints' adjustment.
    pub walls_declined: Option<String>,
}

impl Stage for Params {
    type Outcome = Outcome;

    fn spec(&self) -> Result<StageSpec> {
        Ok(StageSpec::new("adjust", self)?.replacing(&[topics::POSES, topics::TF]))
    }

    fn run(&self, survey: &SurveyFile) -> Result<(Products, Outcome)> {
        let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
        let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS)?;
        let initial: Vec<PoseRecord> = if survey.has_topic(topics::POSES) {
            survey.decode(topics::POSES)?
        } else {
            Vec::new()
        };
        // Empty for a survey registered before the scans' covariances were recorded.
        let scan_covariances: Vec<ScanCovariance> = survey.decode(topics::SCAN_COVARIANCE)?;
        let mut adjustment = adjust_survey(
            &stations,
            &constraints,
            &initial,
            &scan_covariances,
            &self.survey,
        )?;
        let features: Vec<Features> = if self.model == Model::Constraints {
            Vec::new()
        } else {
            survey.decode(topics::FEATURES)?
        };
        let refined = || {
            lines::refine(
                &adjustment,
                &constraints,
                &features,
                &lines::Params::default(),
            )
        };
        let walls_tried =
            self.model != Model::Constraints && features.iter().any(|f| !f.lines.is_empty());
        let mut disagreement = None;
        let (walls, walls_declined) = match self.model {
            Model::Constraints => (None, None),
            Model::Walls => {
                let w = refined().map_err(|e| {
                    e.with_hint("--model auto keeps the constraints' adjustment where the walls cannot place a station")
                })?;
                disagreement = walls_disagreement(&adjustment, &w);
                (Some(w), None)
            }
            // A survey without segments has no walls to try: nothing to warn of.
            Model::Auto if !walls_tried => (
                None,
                Some("the survey has no line segments (/features)".to_string()),
            ),
            Model::Auto => match refined() {
                Ok(w) => match walls_disagreement(&adjustment, &w) {
                    Some(why) => (None, Some(why)),
                    None => (Some(w), None),
                },
                Err(Error::Data { message, .. }) => (None, Some(message)),
                Err(e) => return Err(e),
            },
        };
        if let Some(w) = &walls {
            // The walls' adjustment says what it checks: a station the constraints hold
            // across a bridge can be checked through faces other stations see.
            for (k, (p, control)) in adjustment
                .poses
                .iter_mut()
                .zip(&mut adjustment.control)
                .enumerate()
            {
                let (x, c) = (w.poses[k], w.covariances[k]);
                (p.x, p.y, p.theta, p.covariance) = (x[0], x[1], x[2], c);
                if w.adjusted[k] {
                    (p.controlled, control.controlled) = (w.controlled[k], w.controlled[k]);
                }
            }
        }
        let mut products = Products::new();
        products.extend(topics::POSES, &adjustment.poses)?;
        let tf: Vec<FrameTransform> = adjustment.poses.iter().map(FrameTransform::of).collect();
        products.extend(topics::TF, &tf)?;
        warnings(&adjustment, &constraints, &mut products);
        if let Some(w) = &walls {
            walls_warnings(w, &mut products);
        }
        if let Some(why) = disagreement {
            products
                .warnings
                .push(format!("adjust --model walls: {why}"));
        }
        if let (Some(why), true) = (&walls_declined, walls_tried) {
            products.warnings.push(format!(
                "adjust: the stations come from the constraints' adjustment, not the walls': {why}"
            ));
        }
        Ok((
            products,
            Outcome {
                adjustment,
                constraints,
                walls,
                walls_declined,
            },
        ))
    }
}

/// What the adjustment dropped or cannot vouch for, a warning each: the constraints data
/// snooping rejected (the largest |w| first; the report lists every one), blocks no
/// observation ties together, and stations a single constraint holds.
fn warnings(result: &SurveyOutcome, constraints: &[Constraint], products: &mut Products) {
    let rejected = result
        .outcome
        .rejected
        .iter()
        .map(|r| {
            let c = &constraints[result.constraints[r.observation]];
            (r.w, format!("{} → {} (w = {:.2})", c.from, c.to, r.w))
        })
        .collect();
    products
        .warnings
        .extend(rejection_warning("adjust", "constraint", rejected));
    products.dropped = result.outcome.rejected.len() as u64;
    if result.datums.len() > 1 {
        let names: Vec<String> = (0..result.datums.len())
            .map(|b| format!("block {b} [{}]", id_list(&result.block_stations(b))))
            .collect();
        products.warnings.push(format!(
            "adjust: the constraints fall into {} blocks that no observation ties together: {}; each is adjusted in its own frame (frame_id local, local-block-1, …), held at its first station",
            result.datums.len(),
            names.join("; ")
        ));
        products.dropped += result.poses.iter().filter(|p| p.block != 0).count() as u64;
    }
    let uncontrolled: Vec<u32> = result
        .poses
        .iter()
        .zip(&result.control)
        .filter(|(p, c)| p.block == 0 && !c.controlled && p.station != result.datums[0])
        .map(|(p, _)| p.station)
        .collect();
    if !uncontrolled.is_empty() {
        products.warnings.push(format!(
            "adjust: stations {} are uncontrolled: each hangs on an observation whose error nothing would show",
            id_list(&uncontrolled)
        ));
    }
}

/// The observations data snooping rejected, largest |w| first, the first
/// [`REJECTIONS_LISTED`] named (`(w, name)` each); `None` when there are none.
fn rejection_warning(stage: &str, kind: &str, mut rejected: Vec<(f64, String)>) -> Option<String> {
    if rejected.is_empty() {
        return None;
    }
    rejected.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    let shown: Vec<&str> = rejected
        .iter()
        .take(REJECTIONS_LISTED)
        .map(|r| r.1.as_str())
        .collect();
    let more = rejected.len().saturating_sub(REJECTIONS_LISTED);
    Some(format!(
        "{stage}: {} {kind}{} rejected by data snooping: {}{}",
        rejected.len(),
        if rejected.len() == 1 { "" } else { "s" },
        shown.join(", "),
        if more > 0 {
            format!(", and {more} more (--report lists them all)")
        } else {
            String::new()
        }
    ))
}

/// The segments data snooping rejected in the adjustment with the walls as unknowns.
fn walls_warnings(w: &lines::Outcome, products: &mut Products) {
    let rejected = w
        .sightings
        .iter()
        .filter(|s| s.stats.rejected)
        .map(|s| {
            let w = s.stats.w.unwrap_or(0.0);
            (
                w,
                format!("station {} line {} (w = {w:.2})", s.station, s.line),
            )
        })
        .collect();
    products
        .warnings
        .extend(rejection_warning("adjust --walls", "segment", rejected));
}

/// Writes the statistics (s0, global test, per observation and pose) as JSON.
///
/// # Errors
/// When the report cannot be built or written.
pub fn write_report(path: &str, outcome: &Outcome) -> Result<()> {
    let v = crate::report::adjustment::survey_report(
        &outcome.adjustment,
        &outcome.constraints,
        outcome.walls.as_ref(),
        outcome.walls_declined.as_deref(),
    )
    .map_err(|e| Error::library("serde_json", format!("{path}: {e}")))?;
    write_json(path, &v)
}

/// The line of the constraints' adjustment: stations, constraints, iterations, s0, the
/// global test and the datum.
pub fn summary(result: &SurveyOutcome) -> String {
    let o = &result.outcome;
    let held = match &o.datum {
        adjust::Datum::Fixed { poses } => format!(
            "local frame, station {} held",
            poses
                .iter()
                .map(|&p| result.station_ids[p].to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        adjust::Datum::Absolute => "frame of the absolute observations".into(),
    };
    format!(
        "adjust: {} stations, {} constraints, {} iterations, s0 = {:.3}, global test {}; {held}",
        result.poses.len(),
        o.observations.len(),
        o.iterations,
        o.s0,
        global_test_text(o.global_test.as_ref())
    )
}

/// The line of `stage`'s adjustment with the walls as unknowns; `others` names what its
/// other observations are.
pub fn walls_summary(stage: &str, w: &lines::Outcome, others: &str) -> String {
    format!(
        "{stage} --walls: {} segments on {} faces, {} {others}, {} iterations, s0 = {:.3}, global test {}; the stations' coordinates are this adjustment's",
        w.sightings.iter().filter(|s| !s.stats.rejected).count(),
        w.faces.len(),
        w.pose_observations.len(),
        w.iterations,
        w.s0,
        global_test_text(w.global_test.as_ref()),
    )
}

fn global_test_text(test: Option<&adjust::GlobalTest>) -> String {
    match test {
        Some(t) if t.passed => "passed".into(),
        Some(t) => format!(
            "failed (χ² = {:.1} outside [{:.1}, {:.1}])",
            t.statistic, t.lower, t.upper
        ),
        None => "not possible (no redundancy)".into(),
    }
}

/// A g2o pose graph read from `path` and its adjustment.
pub struct G2oOutcome {
    pub graph: Graph,
    pub adjustment: adjust::Outcome,
}

/// Adjusts the g2o pose graph in `path`; `out` and `report` receive the optimised graph
/// and the statistics when given.
///
/// # Errors
/// A file that does not read or parse, a graph the solver refuses, or an output that
/// cannot be written.
pub fn adjust_g2o(
    path: &str,
    params: &adjust::Params,
    out: Option<&str>,
    report: Option<&str>,
) -> Result<G2oOutcome> {
    let text = crate::io::text::read_text(path)?;
    let graph = Graph::parse(path, &text)?;
    let adjustment =
        adjust::solve(&graph.to_problem(), params).map_err(|e| Error::file(path, e.to_string()))?;
    if let Some(out) = out {
        write_file_atomic(Path::new(out), graph.to_text(&adjustment.poses).as_bytes())?;
    }
    if let Some(report) = report {
        write_json(report, &adjustment)?;
    }
    Ok(G2oOutcome { graph, adjustment })
}

impl G2oOutcome {
    /// What the solver did to the graph that its user should know: edges whose
    /// information was nearly singular, and no convergence.
    pub fn warnings(&self, path: &str, params: &adjust::Params) -> Vec<String> {
        let o = &self.adjustment;
        let mut warnings = Vec::new();
        if !o.clipped_informations.is_empty() {
            let shown: Vec<String> = o
                .clipped_informations
                .iter()
                .take(5)
                .map(|&k| {
                    let e = &self.graph.edges[k];
                    format!("line {} ({} → {})", e.line, e.from, e.to)
                })
                .collect();
            warnings.push(format!(
                "{path}: {} edges have a nearly singular information, their weakest directions raised to {:e} of their strongest: {}{}",
                o.clipped_informations.len(),
                params.information_floor,
                shown.join(", "),
                if o.clipped_informations.len() > 5 { ", …" } else { "" }
            ));
        }
        if !o.converged {
            warnings.push(format!(
                "{path}: not converged after {} iterations",
                o.iterations
            ));
        }
        warnings
    }

    /// The solver's figures as one JSON object (`adjust --g2o --stats`).
    pub fn stats(&self) -> serde_json::Value {
        let o = &self.adjustment;
        serde_json::json!({
            "vertices": self.graph.vertices.len(),
            "edges": self.graph.edges.len(),
            "initial_chi2": o.initial_chi2,
            "final_chi2": o.final_chi2,
            "iterations": o.iterations,
            "solve_ms": o.solve_ms,
            "converged": o.converged,
            "s0": o.s0,
            "rejected": o.rejected.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn provenance_records_which_adjustment_places_the_stations() {
        for (model, name) in [
            (Model::Auto, "auto"),
            (Model::Walls, "walls"),
            (Model::Constraints, "constraints"),
        ] {
            let params = Params {
                survey: SurveyParams::default(),
                model,
            };
            let recorded = params.spec().unwrap().parameters;
            assert_eq!(recorded["model"], name);
            assert!(recorded.get("kernel").is_some(), "{recorded}");
        }
    }
}
