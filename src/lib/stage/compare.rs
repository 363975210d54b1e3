//! `compare`: the placed survey against control points, a perimeter, truth poses or
//! ground-truth relations, as the report a client reads.

use super::write_json;
use crate::algo::compare::{self, Outline, Target, TruthPose};
use crate::error::{Error, Result};
use crate::io::mcap::{SurveyFile, topics};
use crate::io::path::write_file_atomic;
use crate::io::text::TextFile;
use crate::io::{Input, carmen, csv, gsi};
use crate::model::placed::Placed;
use crate::model::{ControlPoint, Features, Pose2};
use crate::report::{
    self, Adjustment, ControlSection, Header, PerimeterSection, PosesSection, RelationsSection,
    Report, StationMark, Tolerances, Verdict,
};
use crate::summary::Summary;
use std::path::Path;

/// What to compare with, the tolerances, and the report's header.
#[derive(Debug, Clone, Default)]
pub struct Params {
    pub compare: compare::Params,
    /// Control points: GSI-8/16 or CSV.
    pub control: Option<String>,
    /// Perimeter: GeoJSON or CSV.
    pub perimeter: Option<String>,
    /// Reference trajectory: CSV or a CARMEN log.
    pub truth_poses: Option<String>,
    /// Ground-truth relations between scans.
    pub relations: Option<String>,
    /// Seconds added to the survey's stamps to give the relations' clock.
    pub relations_offset: f64,
    /// A station matches a relation's time within this, s.
    pub relations_tolerance: f64,
    /// `adjust --report` JSON.
    pub adjust_report: Option<String>,
    pub max_error_m: Option<f64>,
    pub max_rmse_m: Option<f64>,
    pub project: Option<String>,
    pub client: Option<String>,
    pub surveyor: Option<String>,
}

/// The report, and what its user should be warned of about the references (the
/// tolerances' verdict is the report's own).
pub struct Compared {
    pub report: Report,
    pub warnings: Vec<String>,
}

/// Scores `survey` against every reference `params` names (or the survey's own
/// `/control` when it names none).
///
/// # Errors
/// A reference that does not read, nothing to compare with, or a comparison that cannot
/// be made (no datum, no relation matched).
pub fn compare(survey: &SurveyFile, params: &Params) -> Result<Compared> {
    let placed = survey.placed()?;
    let features: Vec<Features> = if survey.has_topic(topics::FEATURES) {
        survey.decode(topics::FEATURES)?
    } else {
        Vec::new()
    };
    let placed_plan = compare::PlacedPlan::new(&placed, &features);
    let plan = placed_plan.plan();
    let mut warnings = Vec::new();
    let mut r = blank_report(survey, &placed, params)?;
    if let Some((points, source)) = control_points(params, survey)? {
        let section = control_section(&points, source, &plan, params)?;
        warnings.extend(section_warnings(&section));
        r.unmatched_marks = unmatched_marks(&points, &section);
        r.control = Some(section);
    }
    if let Some(path) = &params.perimeter {
        let lines = read_outlines(path)?;
        r.outlines = closed_rings(&lines);
        r.perimeter = Some(PerimeterSection {
            source: path.clone(),
            outcome: compare::perimeter(&lines, &plan, &params.compare)?,
        });
    }
    if let Some(path) = &params.truth_poses {
        let truth = read_truth_poses(path)?;
        r.poses = Some(PosesSection {
            source: path.clone(),
            outcome: compare::poses(&truth, &placed.poses, plan.local, &params.compare)?,
        });
    }
    if let Some(path) = &params.relations {
        r.relations = Some(relations_section(path, params, &placed)?);
    }
    plot_in_truth_frame(&mut r, &placed_plan, &placed);
    r.adjustment = adjustment(params.adjust_report.as_deref())?;
    r.check();
    Ok(Compared {
        report: r,
        warnings,
    })
}

/// The perimeter's outlines from GeoJSON or CSV. The surveyed points themselves may sit
/// beside the outline as Point features (yard/raw/perimeter.geojson); the outline is what
/// is compared.
fn read_outlines(path: &str) -> Result<Vec<Outline>> {
    let text = TextFile::read(&Input::from_arg(path))?;
    let perimeters = if text.text.trim_start().starts_with('{') {
        let mut v: serde_json::Value = serde_json::from_str(&text.text)
            .map_err(|e| Error::file(&text.name, format!("not GeoJSON: {e}")))?;
        if let Some(f) = v.get_mut("features").and_then(|f| f.as_array_mut()) {
            f.retain(|f| f.pointer("/geometry/type").and_then(|t| t.as_str()) != Some("Point"));
        }
        csv::read_geojson_perimeters(&text.name, &v.to_string())?
    } else {
        csv::read_perimeters(&text.name, text.lines())?
    };
    Ok(perimeters
        .into_iter()
        .map(|p| Outline {
            id: p.id,
            vertices: p
                .vertices
                .iter()
                .map(|v| nalgebra::Point2::new(v[0], v[1]))
                .collect(),
            closed: p.closed,
        })
        .collect())
}

/// The reference trajectory: a CSV with a `station,` header, else a CARMEN log's laser
/// poses.
fn read_truth_poses(path: &str) -> Result<Vec<TruthPose>> {
    let text = TextFile::read(&Input::from_arg(path))?;
    let header = text
        .lines()
        .map(|(_, l)| l.trim())
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    if header.is_some_and(|h| h.starts_with("station,")) {
        return csv::read_truth_poses(&text.name, text.lines());
    }
    let log = carmen::read(&text.name, text.lines(), &carmen::CarmenOptions::default())?;
    Ok(log
        .scans
        .iter()
        .map(|s| TruthPose {
            name: String::new(),
            stamp_ns: s.scan.stamp_ns,
            x: s.laser_pose[0],
            y: s.laser_pose[1],
            heading: s.laser_pose[2],
        })
        .collect())
}

/// The report's header, frame and tolerances, before any section is scored.
fn blank_report(survey: &SurveyFile, placed: &Placed, params: &Params) -> Result<Report> {
    Ok(Report {
        survey: survey.source.clone(),
        header: header(&Summary::of(survey)?, params),
        frame: placed.frame().to_string(),
        verdict: Verdict::default(),
        pass: false,
        tolerances: Tolerances {
            max_error_m: params.max_error_m,
            max_rmse_m: params.max_rmse_m,
            ..Tolerances::default()
        },
        control: None,
        perimeter: None,
        poses: None,
        relations: None,
        adjustment: Adjustment::default(),
        provenance: survey.provenance()?,
        segments: Vec::new(),
        stations: Vec::new(),
        outlines: Vec::new(),
        unmatched_marks: Vec::new(),
    })
}

/// The control points to check against and where they came from: `--control`'s, else
/// the survey's own `/control` channel when nothing else is given to compare with.
fn control_points(
    params: &Params,
    survey: &SurveyFile,
) -> Result<Option<(Vec<ControlPoint>, String)>> {
    if let Some(p) = &params.control {
        return Ok(Some((
            gsi::read_control_file(&Input::from_arg(p))?,
            p.clone(),
        )));
    }
    if params.perimeter.is_some() || params.truth_poses.is_some() || params.relations.is_some() {
        return Ok(None);
    }
    if !survey.has_topic(topics::CONTROL) {
        return Err(Error::file(
            &survey.source,
            "compare: nothing to compare with: give --control, --perimeter, --truth-poses or --relations (the survey has no /control channel)",
        ));
    }
    Ok(Some((
        survey.decode(topics::CONTROL)?,
        format!("{} /control", survey.source),
    )))
}

/// The adjustment's figures from an `adjust --report` or `georef --report` JSON, if one
/// is given.
fn adjustment(path: Option<&str>) -> Result<Adjustment> {
    Ok(match path {
        Some(path) => {
            let bytes = Input::from_arg(path).read_all()?;
            let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| {
                Error::file(
                    path,
                    format!("not an `adjust --report` or `georef --report` JSON: {e}"),
                )
            })?;
            Adjustment::from_report(&v)
        }
        None => Adjustment::default(),
    })
}

/// Writes the report in each format given (JSON, Markdown, HTML), each file whole or not
/// at all.
///
/// # Errors
/// When a report cannot be rendered or written.
pub fn write_reports(
    r: &Report,
    json: Option<&str>,
    markdown: Option<&str>,
    html: Option<&str>,
) -> Result<()> {
    if let Some(p) = json {
        write_json(p, r)?;
    }
    if let Some(p) = markdown {
        write_file_atomic(Path::new(p), report::markdown::render(r).as_bytes())?;
    }
    if let Some(p) = html {
        write_file_atomic(Path::new(p), report::html::render(r)?.as_bytes())?;
    }
    Ok(())
}

/// The control points against the plan, judged by the check's tolerance.
fn control_section(
    points: &[ControlPoint],
    source: String,
    plan: &compare::Plan,
    params: &Params,
) -> Result<ControlSection> {
    let targets: Vec<Target> = points.iter().map(Target::from_control).collect();
    let o = compare::control(&targets, plan, &params.compare, params.max_error_m)?;
    Ok(ControlSection::new(source, o))
}

/// A warning for the control points unmatched, those left out as blunders and those the
/// plan does not show.
fn section_warnings(section: &ControlSection) -> Vec<String> {
    let o = &section.outcome;
    let mut warnings = Vec::new();
    if !o.unmatched.is_empty() {
        warnings.push(format!(
            "compare: {} control points unmatched: {}",
            o.unmatched.len(),
            o.unmatched
                .iter()
                .map(|u| format!("{} ({})", u.id, u.reason()))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    for (list, what) in [
        (
            &o.outliers,
            "are blunders (beyond 3 robust σ), left out of the figures but not of the verdict",
        ),
        (
            &o.not_in_plan,
            "are not in the plan (behind the feature they matched, as its station saw it), so the check is incomplete",
        ),
    ] {
        if !list.is_empty() {
            warnings.push(format!(
                "compare: {} control points {what}: {}",
                list.len(),
                list.iter()
                    .map(|d| format!("{} ({:.1} mm)", d.id, d.d * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }
    warnings
}

/// Where the control points no plan feature matched stand, to draw them.
fn unmatched_marks(points: &[ControlPoint], control: &ControlSection) -> Vec<[f64; 2]> {
    points
        .iter()
        .map(Target::from_control)
        .filter(|t| control.outcome.unmatched.iter().any(|u| u.id == t.id))
        .map(|t| [t.position.x, t.position.y])
        .collect()
}

/// Each outline's vertices, a closed one's ring ending where it began, to draw.
fn closed_rings(lines: &[Outline]) -> Vec<Vec<[f64; 2]>> {
    lines
        .iter()
        .map(|l| {
            let mut v: Vec<[f64; 2]> = l.vertices.iter().map(|p| [p.x, p.y]).collect();
            if l.closed && v.first() != v.last() {
                if let Some(f) = v.first().copied() {
                    v.push(f)
                }
            }
            v
        })
        .collect()
}

/// The ground-truth relations scored against the stations' relative poses.
fn relations_section(path: &str, params: &Params, placed: &Placed) -> Result<RelationsSection> {
    let text = TextFile::read(&Input::from_arg(path))?;
    let relations = crate::io::relations::parse(&text.name, &text.text)?;
    let stamped: Vec<(u32, u64, Pose2)> = placed
        .pairs()
        .map(|(s, p)| (s.id, s.start_ns, p.pose()))
        .collect();
    let o = compare::relations::score(
        &relations,
        &stamped,
        params.relations_offset,
        params.relations_tolerance,
    );
    if o.scored == 0 {
        return Err(Error::file(
            path,
            format!(
                "none of its {} relations has both scans among the survey's stations (check --relations-offset)",
                o.relations
            ),
        ));
    }
    Ok(RelationsSection {
        source: path.to_string(),
        outcome: o,
    })
}

/// The plan's segments and stations (with their covariances turned) in the truth's
/// frame, where the report draws them.
fn plot_in_truth_frame(r: &mut Report, placed_plan: &compare::PlacedPlan, placed: &Placed) {
    let t = r
        .datum()
        .map(compare::Datum::pose)
        .unwrap_or_else(Pose2::identity);
    let rot = t.rotation.to_rotation_matrix().into_inner();
    r.segments = placed_plan
        .segments
        .iter()
        .map(|s| {
            let (a, b) = (t * s.start, t * s.end);
            [a.x, a.y, b.x, b.y]
        })
        .collect();
    r.stations = placed
        .poses
        .iter()
        .map(|p| {
            let c = p.cov();
            let c2 = rot * c.fixed_view::<2, 2>(0, 0) * rot.transpose();
            let q = t * nalgebra::Point2::new(p.x, p.y);
            StationMark {
                name: p.name.clone(),
                x: q.x,
                y: q.y,
                covariance: [c2[(0, 0)], c2[(0, 1)], c2[(1, 0)], c2[(1, 1)]],
                controlled: p.controlled,
            }
        })
        .collect();
}

/// The figures of each section, a line each.
pub fn figures(r: &Report) -> Vec<String> {
    let mut lines = Vec::new();
    if let Some(c) = &r.control {
        let s = &c.outcome.stats;
        lines.push(format!(
            "compare: {} control points matched ({} corners, {} walls), {} unmatched; s0 = {} mm, RMSE = {} mm, max = {} mm ({}), CE95 = {} mm",
            s.n,
            s.corners,
            s.walls,
            c.outcome.unmatched.len(),
            report::mm(s.s0_m),
            report::mm(Some(s.rmse_m)),
            report::mm(Some(s.max_m)),
            s.max_id,
            report::mm(s.ce95_m)
        ));
    }
    if let Some(p) = &r.perimeter {
        let o = &p.outcome;
        lines.push(format!(
            "compare: perimeter: {} vertices, mean {} mm, max {} mm, Hausdorff {} mm, area difference {:+.3} m² of {:.3} m², {:.3} %",
            o.differences.len(),
            report::mm(Some(o.mean_m)),
            report::mm(Some(o.max_m)),
            report::mm(Some(o.hausdorff_m)),
            o.area_difference_m2,
            o.area_m2,
            o.percent
        ));
    }
    if let Some(rel) = &r.relations {
        let o = &rel.outcome;
        lines.push(format!(
            "compare: relations: {} of {} scored, translation {:.4} ± {:.4} m, rotation {:.3} ± {:.3}°",
            o.scored,
            o.relations,
            o.translation_m.mean,
            o.translation_m.sd,
            o.rotation_deg.mean,
            o.rotation_deg.sd
        ));
    }
    if let Some(p) = &r.poses {
        let o = &p.outcome;
        lines.push(format!(
            "compare: truth poses: {} stations, ATE RMSE {} mm, heading RMSE {:.4}°",
            o.errors.len(),
            report::mm(Some(o.ate_rmse_m)),
            o.heading_rmse_deg
        ));
    }
    lines
}

/// The report's header: field work, instruments and method from the survey's records and
/// provenance; project, client and surveyor as given.
fn header(summary: &Summary, params: &Params) -> Header {
    let iso = |s: f64| {
        chrono::DateTime::from_timestamp(s.floor() as i64, 0)
            .map(|t| t.format("%Y-%m-%dT%H:%M:%SZ").to_string())
    };
    let field_work = summary
        .start_s
        .and_then(|start| Some([iso(start)?, iso(start + summary.time_span_s)?]));
    let mut instruments = Vec::new();
    if let Some(beams) = summary.beams_text() {
        instruments.push(format!(
            "2D laser scanner: {} scans of {beams} beams at {} stations",
            summary.scans, summary.stations
        ));
    }
    for (antenna, qualities) in &summary.gnss {
        instruments.push(format!(
            "GNSS antenna `{antenna}`: {}",
            crate::summary::qualities_text(qualities)
        ));
    }
    if let Some(o) = &summary.odometry {
        instruments.push(format!("odometry: {o}"));
    }
    Header {
        project: params.project.clone(),
        client: params.client.clone(),
        surveyor: params.surveyor.clone(),
        field_work,
        instruments,
        method: summary
            .provenance
            .iter()
            .map(|p| format!("{} {}", p.stage, p.version))
            .collect(),
        crs: match &summary.crs {
            // The realisation is the GNSS corrections' (the RTK network's), which no NMEA
            // sentence carries.
            Some(crs) => format!(
                "{}; realisation: that of the GNSS corrections used (not recorded in the data)",
                crate::geo::describe(crs).unwrap_or_else(|| crs.clone())
            ),
            None => "local engineering frame (not georeferenced), metres".into(),
        },
        heights: match &summary.crs {
            Some(_) => "ellipsoidal heights of the scanner from GNSS (no geoid model applied); \
                        the plan is 2-D"
                .into(),
            None => "none: a 2-D plan".into(),
        },
    }
}
