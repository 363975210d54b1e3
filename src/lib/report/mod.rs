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
use crate::algo::compare::{ControlOutcome, PerimeterOutcome, PosesOutcome, rms};
use crate::io::mcap::Provenance;
use serde::{Deserialize, Serialize};

/// The adjustment's own statistics, from `adjust --report` or the provenance.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Adjustment {
    pub s0: Option<f64>,
    /// The adjustment's sizes: observations, their components, unknowns, redundancy.
    pub counts: Option<crate::algo::adjust::Counts>,
    pub global_test_passed: Option<bool>,
}

impl Adjustment {
    /// Reads the fields it knows from an `adjust --report` or `georef --report` JSON
    /// value: those of the adjustment the stations' coordinates come from (`--walls`: its
    /// `walls`; a georef report's joint adjustment).
    pub fn from_report(v: &serde_json::Value) -> Self {
        let v = v.get("joint").filter(|j| j.is_object()).unwrap_or(v);
        let from = |key: &str| v.get(key).unwrap_or(v);
        let v = match v.get("stations_from").and_then(|s| s.as_str()) {
            Some("walls") => from("walls"),
            Some("adjustment") => from("adjustment"),
            _ => v,
        };
        Adjustment {
            s0: v.get("s0").and_then(|s| s.as_f64()),
            counts: v
                .get("counts")
                .and_then(|c| serde_json::from_value(c.clone()).ok()),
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
    /// No single constraint's loss would cut the station from the datum (in a CRS: its own
    /// GNSS antennas hold it, or the network does).
    #[serde(default)]
    pub controlled: bool,
}

/// Who and what the report is about: what a client's checker reads first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub project: Option<String>,
    pub client: Option<String>,
    pub surveyor: Option<String>,
    /// First and last record of the field work, UTC (ISO 8601).
    pub field_work: Option<[String; 2]>,
    /// The instruments as the data show them, one line each.
    pub instruments: Vec<String>,
    /// The stages the survey went through, in order.
    pub method: Vec<String>,
    /// The plan's coordinate reference system, or the local frame.
    pub crs: String,
    /// What the heights are, if any.
    #[serde(default)]
    pub heights: String,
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
    /// Why the check does not cover the survey, one sentence each.
    pub incomplete: Vec<String>,
}

/// What the report says of the survey against its tolerances.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every tolerance met by enough of the check points.
    #[default]
    Pass,
    /// A tolerance exceeded (blunders included).
    Fail,
    /// The tolerances met, but by too few of the check points, or with some hidden from
    /// the plan: nothing is said of the rest.
    Incomplete,
    /// No tolerance was given: figures only.
    NoTolerance,
}

impl Verdict {
    /// Whether the run ends with success (exit 0).
    pub fn accepted(self) -> bool {
        matches!(self, Verdict::Pass | Verdict::NoTolerance)
    }

    pub fn word(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "FAIL",
            Verdict::Incomplete => "incomplete",
            Verdict::NoTolerance => "no tolerance given",
        }
    }
}

/// Everything a report shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub survey: String,
    pub header: Header,
    pub frame: String,
    pub verdict: Verdict,
    /// The verdict is a pass.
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
    /// Control points no feature matched, in the truth frame, for the plot.
    #[serde(skip)]
    pub unmatched_marks: Vec<[f64; 2]>,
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

/// The least share of a section's check points that must be tested (matched, blunders
/// included) for its figures to stand for the survey: below it the check is incomplete
/// and does not pass, since a tolerance met by the points that matched says nothing of
/// the rest.
pub const MIN_TESTED_SHARE: f64 = 0.9;

impl Report {
    /// The datum the plan is drawn in: the control's, else the perimeter's, else the
    /// truth poses'. `None`: the plan's own frame.
    pub fn datum(&self) -> Option<&crate::algo::compare::Datum> {
        let control = self.control.as_ref().and_then(|c| c.outcome.datum.as_ref());
        let perimeter = || {
            self.perimeter
                .as_ref()
                .and_then(|p| p.outcome.datum.as_ref())
        };
        let poses = || self.poses.as_ref().and_then(|p| p.outcome.datum.as_ref());
        control.or_else(perimeter).or_else(poses)
    }

    /// Checks the tolerances against every section's max and RMSE (a control section's
    /// blunders included: leaving a point out never turns a fail into a pass), and every
    /// section's coverage (the share of points tested against [`MIN_TESTED_SHARE`],
    /// points hidden from the plan, a perimeter the plan does not reach), setting the
    /// verdict.
    pub fn check(&mut self) {
        let t = &mut self.tolerances;
        t.exceeded.clear();
        t.incomplete.clear();
        let mut figures: Vec<(&str, f64, f64)> = Vec::new();
        if let Some(c) = &self.control {
            let o = &c.outcome;
            let tested: Vec<f64> = o
                .differences
                .iter()
                .chain(&o.outliers)
                .map(|d| d.d)
                .collect();
            let all = tested.len() + o.not_in_plan.len() + o.unmatched.len();
            if (tested.len() as f64) < MIN_TESTED_SHARE * all as f64 {
                t.incomplete.push(format!(
                    "incomplete: {} of {all} control points tested ({:.0} %), fewer than {:.0} %: {} not in the plan, {} unmatched",
                    tested.len(),
                    100.0 * tested.len() as f64 / all.max(1) as f64,
                    100.0 * MIN_TESTED_SHARE,
                    o.not_in_plan.len(),
                    o.unmatched.len()
                ));
            }
            figures.push((
                "control points",
                max_abs(&tested),
                rms(tested.iter().copied()).unwrap_or(0.0),
            ));
        }
        if let Some(p) = &self.perimeter {
            let o = &p.outcome;
            let matched = o.differences.len();
            let all = matched + o.unmatched.len();
            if (matched as f64) < MIN_TESTED_SHARE * all as f64 {
                t.incomplete.push(format!(
                    "incomplete: {matched} of {all} perimeter vertices matched, fewer than {:.0} %",
                    100.0 * MIN_TESTED_SHARE
                ));
            }
            if let Some(m) = t.max_error_m.filter(|m| o.hausdorff_m > *m) {
                t.incomplete.push(format!(
                    "incomplete: the plan does not reach the whole perimeter (Hausdorff distance {:.3} m, more than --max-error {:.1} mm)",
                    o.hausdorff_m,
                    m * 1e3
                ));
            }
            let r = rms(o.differences.iter().map(|d| d.d)).unwrap_or(0.0);
            figures.push(("perimeter", o.max_m, r));
        }
        if let Some(p) = &self.poses {
            figures.push(("truth poses", p.outcome.ate_max_m, p.outcome.ate_rmse_m));
        }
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
        self.verdict = if !t.exceeded.is_empty() {
            Verdict::Fail
        } else if !t.incomplete.is_empty() {
            Verdict::Incomplete
        } else if t.max_error_m.is_none() && t.max_rmse_m.is_none() {
            Verdict::NoTolerance
        } else {
            Verdict::Pass
        };
        self.pass = self.verdict == Verdict::Pass;
    }
}

/// Millimetres with one decimal, or `–`.
pub fn mm(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{:.1}", v * 1e3))
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

#[cfg(test)]
mod tests {
    use crate::report::Adjustment;
    use serde_json::json;

    fn statistics(s0: f64, passed: bool) -> serde_json::Value {
        json!({"s0": s0, "global_test": {"passed": passed}})
    }

    /// The figures are those of the adjustment the stations came from, whichever stage
    /// wrote the report.
    #[test]
    fn a_report_gives_the_statistics_of_the_adjustment_that_placed_the_stations() {
        let mut adjust = statistics(0.8, false);
        assert_eq!(Adjustment::from_report(&adjust).s0, Some(0.8));
        adjust["walls"] = statistics(1.0, true);
        adjust["stations_from"] = "constraints".into();
        assert_eq!(Adjustment::from_report(&adjust).s0, Some(0.8));
        adjust["stations_from"] = "walls".into();
        let walls = Adjustment::from_report(&adjust);
        assert_eq!(
            (walls.s0, walls.global_test_passed),
            (Some(1.0), Some(true))
        );
        let mut georef = json!({
            "crs": "EPSG:32633",
            "joint": {"adjustment": statistics(0.9, true), "stations_from": "adjustment"},
        });
        assert_eq!(Adjustment::from_report(&georef).s0, Some(0.9));
        georef["joint"]["walls"] = statistics(1.1, false);
        georef["joint"]["stations_from"] = "walls".into();
        let walls = Adjustment::from_report(&georef);
        assert_eq!(
            (walls.s0, walls.global_test_passed),
            (Some(1.1), Some(false))
        );
    }
}
