//! The presentation layer: what the stages make of the algorithms' outcomes for people
//! and other programs, written through `io`'s formats — the features as GeoJSON, the
//! export's layers, the plan's GeoJSON and maps, a simulation's instrument logs, the
//! adjustment's report, and (this module) the accuracy report of `stopgo compare`, one
//! data structure written three ways: JSON with stable keys (for scripts and CI),
//! Markdown (for a README or a ticket) and one self-contained HTML file with inline SVG
//! plots (for the client).

pub mod adjustment;
pub mod features;
pub mod html;
pub mod layers;
pub mod markdown;
pub mod plan;
pub mod simulation;

use crate::algo::compare::relations::RelationsOutcome;
use crate::algo::compare::{ControlOutcome, PerimeterOutcome, PosesOutcome};
use crate::io::mcap::Provenance;
use serde::{Deserialize, Serialize};

/// The adjustment's own statistics, from `adjust --report` or the provenance.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Adjustment {
    pub s0: Option<f64>,
    /// Σ of the observations' redundancy numbers (the degrees of freedom).
    pub redundancy: Option<f64>,
    pub observations: Option<usize>,
    pub rejected: Option<usize>,
    pub global_test_passed: Option<bool>,
}

impl Adjustment {
    /// Reads the fields it knows from an `adjust --report` JSON value.
    pub fn from_report(v: &serde_json::Value) -> Self {
        let obs = v.get("observations").and_then(|o| o.as_array());
        Adjustment {
            s0: v.get("s0").and_then(|s| s.as_f64()),
            redundancy: obs.map(|o| {
                o.iter()
                    .filter_map(|x| x.get("redundancy").and_then(|r| r.as_f64()))
                    .sum()
            }),
            observations: obs.map(Vec::len),
            rejected: v.get("rejected").and_then(|r| r.as_array()).map(Vec::len),
            global_test_passed: v
                .get("global_test")
                .and_then(|g| g.get("passed"))
                .and_then(|p| p.as_bool()),
        }
    }
}

/// A station of the plan as drawn: position (truth frame) and its 2×2 covariance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationMark {
    pub name: String,
    pub x: f64,
    pub y: f64,
    /// Row-major covariance of (x, y), m².
    pub covariance: [f64; 4],
}

/// Tolerances and their verdict.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// Largest allowed |d|, m.
    pub max_error_m: Option<f64>,
    /// Largest allowed RMSE, m.
    pub max_rmse_m: Option<f64>,
    /// What was exceeded, one sentence each.
    pub exceeded: Vec<String>,
}

/// Everything a report shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub survey: String,
    pub frame: String,
    pub pass: bool,
    pub tolerances: Tolerances,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlSection>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perimeter: Option<PerimeterSection>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub poses: Option<PosesSection>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relations: Option<RelationsSection>,
    pub adjustment: Adjustment,
    pub provenance: Vec<Provenance>,
    /// The plan's segments in the truth frame, for the plot (not in the JSON).
    #[serde(skip)]
    pub segments: Vec<[f64; 4]>,
    #[serde(skip)]
    pub stations: Vec<StationMark>,
    /// Truth outlines in order (perimeters), for the plot.
    #[serde(skip)]
    pub outlines: Vec<Vec<[f64; 2]>>,
}

/// `control.*`: the stable keys first, then the full outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlSection {
    pub n: usize,
    pub s0_m: Option<f64>,
    pub rmse_m: f64,
    pub max_m: f64,
    pub ce95_m: Option<f64>,
    pub mean_dx_m: Option<f64>,
    pub mean_dy_m: Option<f64>,
    pub source: String,
    #[serde(flatten)]
    pub outcome: ControlOutcome,
}

impl ControlSection {
    pub fn new(source: String, outcome: ControlOutcome) -> Self {
        let s = &outcome.stats;
        ControlSection {
            n: s.n,
            s0_m: s.s0_m,
            rmse_m: s.rmse_m,
            max_m: s.max_m,
            ce95_m: s.ce95_m,
            mean_dx_m: s.offset.as_ref().map(|o| o.dx_m),
            mean_dy_m: s.offset.as_ref().map(|o| o.dy_m),
            source,
            outcome,
        }
    }
}

/// `perimeter.*`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerimeterSection {
    pub source: String,
    #[serde(flatten)]
    pub outcome: PerimeterOutcome,
}

/// `poses.*`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosesSection {
    pub source: String,
    #[serde(flatten)]
    pub outcome: PosesOutcome,
}

/// The survey's relative poses against ground-truth relations between its scans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationsSection {
    pub source: String,
    #[serde(flatten)]
    pub outcome: RelationsOutcome,
}

/// The least share of a section's check points that must be matched for its figures to
/// stand for the survey: below it the check is incomplete and does not pass, since a
/// tolerance met by the few points that matched says nothing of the rest.
pub const MIN_MATCHED_SHARE: f64 = 0.5;

impl Report {
    /// Checks the tolerances against every section's max and RMSE, and every section's
    /// share of matched points against [`MIN_MATCHED_SHARE`], setting `pass`.
    pub fn check(&mut self) {
        let mut counts: Vec<(&str, usize, usize)> = Vec::new();
        if let Some(c) = &self.control {
            let o = &c.outcome;
            let matched = o.differences.len() + o.outliers.len();
            counts.push(("control points", matched, matched + o.unmatched.len()));
        }
        if let Some(p) = &self.perimeter {
            let o = &p.outcome;
            let matched = o.differences.len();
            counts.push(("perimeter vertices", matched, matched + o.unmatched.len()));
        }
        let mut incomplete: Vec<String> = counts
            .into_iter()
            .filter(|&(_, matched, all)| (matched as f64) < MIN_MATCHED_SHARE * all as f64)
            .map(|(what, matched, all)| {
                format!(
                    "incomplete: {matched} of {all} {what} matched, fewer than {:.0} %",
                    100.0 * MIN_MATCHED_SHARE
                )
            })
            .collect();
        let mut figures: Vec<(&str, f64, f64)> = Vec::new();
        if let Some(c) = &self.control {
            figures.push(("control points", c.max_m, c.rmse_m));
        }
        if let Some(p) = &self.perimeter {
            let r = p.outcome.differences.iter().map(|d| d.d * d.d).sum::<f64>()
                / p.outcome.differences.len().max(1) as f64;
            figures.push(("perimeter", p.outcome.max_m, r.sqrt()));
        }
        if let Some(p) = &self.poses {
            figures.push(("truth poses", p.outcome.ate_max_m, p.outcome.ate_rmse_m));
        }
        let t = &mut self.tolerances;
        t.exceeded.clear();
        t.exceeded.append(&mut incomplete);
        for (what, max, rmse) in figures {
            if let Some(m) = t.max_error_m.filter(|m| max > *m) {
                t.exceeded.push(format!(
                    "{what}: max {:.1} mm exceeds --max-error {:.1} mm",
                    max * 1e3,
                    m * 1e3
                ));
            }
            if let Some(m) = t.max_rmse_m.filter(|m| rmse > *m) {
                t.exceeded.push(format!(
                    "{what}: RMSE {:.1} mm exceeds --max-rmse {:.1} mm",
                    rmse * 1e3,
                    m * 1e3
                ));
            }
        }
        self.pass = t.exceeded.is_empty();
    }

    /// The JSON report.
    pub fn to_json(&self) -> String {
        // Plain data with finite numbers, which serde_json always writes.
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }
}

/// Millimetres with one decimal, or `–`.
pub fn mm(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{:.1}", v * 1e3))
}
