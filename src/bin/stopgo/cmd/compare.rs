//! `stopgo compare`: the placed survey against control points, a perimeter or truth poses;
//! JSON / Markdown / HTML reports; exit code 3 when a tolerance is exceeded.

use crate::Outcome;
use crate::cli::{Context, FINITE, POSITIVE};
use clap::Args;
use stopgo::algo::compare::{self, Align, Outline, Params, Target, TruthPose};
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::io::path::write_file_atomic;
use stopgo::io::text::TextFile;
use stopgo::io::{Files, Input, carmen, csv, gsi};
use stopgo::model::{ControlPoint, Features};
use stopgo::report::{
    self, Adjustment, ControlSection, Header, PerimeterSection, PosesSection, RelationsSection,
    Report, StationMark, Tolerances, Verdict,
};
use stopgo::summary::Summary;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo compare adjusted.mcap --control control.gsi --report report.html --max-error 0.006\n  \
    stopgo compare georef.mcap --perimeter perimeter.geojson --align none --json report.json\n  \
    stopgo compare adjusted.mcap --truth-poses truth-poses.csv --markdown report.md\n\n\
    Without --control, the survey's own /control channel (from ingest) is used. Exit code 3 \
    when --max-error or --max-rmse is exceeded.")]
pub struct CompareArgs {
    /// Survey file with `/poses` and `/features` (`-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Control points: GSI-8/16 or CSV (`id,x,y[,…,code]`; code `wall` or a corner).
    #[arg(long)]
    pub control: Option<String>,
    /// Perimeter: GeoJSON Polygon/LineString or CSV `id,x,y`.
    #[arg(long)]
    pub perimeter: Option<String>,
    /// Reference trajectory: CSV `station,time,x,y,heading` or a CARMEN log (laser poses).
    #[arg(long)]
    pub truth_poses: Option<String>,
    /// Ground-truth relations between scans (Kümmerle et al. 2009): lines
    /// `t_i t_j dx dy dz roll pitch yaw`; the relative poses of the stations at those times
    /// are scored (mean ± σ of the translation and rotation errors).
    #[arg(long, value_name = "FILE")]
    pub relations: Option<String>,
    /// Seconds added to the survey's time stamps to give the relations' clock.
    #[arg(value_parser = FINITE, long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub relations_offset: f64,
    /// A station matches a relation's time within this, s (Intel's corrected log meets
    /// the relations' clock to within ±5 ms).
    #[arg(value_parser = POSITIVE, long, default_value_t = 0.005)]
    pub relations_tolerance: f64,
    /// Datum transformation plan → truth.
    #[arg(long, value_enum, default_value_t = Align::Auto)]
    pub align: Align,
    /// HTML report.
    #[arg(long)]
    pub report: Option<String>,
    /// JSON report (stable keys).
    #[arg(long)]
    pub json: Option<String>,
    /// Markdown report.
    #[arg(long)]
    pub markdown: Option<String>,
    /// Project named in the report's header.
    #[arg(long)]
    pub project: Option<String>,
    /// Client named in the report's header.
    #[arg(long)]
    pub client: Option<String>,
    /// Surveyor named in the report's header.
    #[arg(long)]
    pub surveyor: Option<String>,
    /// `adjust --report` JSON, for the adjustment's s0, redundancy and rejections.
    #[arg(long)]
    pub adjust_report: Option<String>,
    /// Largest allowed difference, m (exit 3 beyond).
    #[arg(value_parser = POSITIVE, long)]
    pub max_error: Option<f64>,
    /// Largest allowed RMSE, m (exit 3 beyond).
    #[arg(value_parser = POSITIVE, long)]
    pub max_rmse: Option<f64>,
    /// Largest distance of a control point to its match, m.
    #[arg(value_parser = POSITIVE, long, default_value_t = Params::default().match_radius)]
    pub match_radius: f64,
}

fn outlines(path: &str) -> anyhow::Result<Vec<Outline>> {
    let text = TextFile::read(&Input::from_arg(path))?;
    let perimeters = if text.text.trim_start().starts_with('{') {
        // The surveyed points themselves may sit beside the outline as Point features
        // (yard/raw/perimeter.geojson); the outline is what is compared.
        let mut v: serde_json::Value = serde_json::from_str(&text.text)
            .map_err(|e| anyhow::anyhow!("{}: not GeoJSON: {e}", text.name))?;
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

fn truth_poses(path: &str) -> anyhow::Result<Vec<TruthPose>> {
    let text = TextFile::read(&Input::from_arg(path))?;
    let header = text
        .lines()
        .map(|(_, l)| l.trim())
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    if header.is_some_and(|h| h.starts_with("station,")) {
        let mut out = Vec::new();
        for (line, l) in text
            .lines()
            .skip_while(|(_, l)| !l.trim().starts_with("station,"))
            .skip(1)
        {
            if l.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = l.split(',').map(str::trim).collect();
            let num = |i: usize, what: &str| -> anyhow::Result<f64> {
                f.get(i)
                    .and_then(|v| v.parse::<f64>().ok())
                    .ok_or_else(|| stopgo::Error::parse(&text.name, line, what, l).into())
            };
            out.push(TruthPose {
                name: f[0].to_string(),
                stamp_ns: stopgo::model::time::from_seconds(num(1, "time, s")?),
                x: num(2, "x, m")?,
                y: num(3, "y, m")?,
                heading: num(4, "heading, rad")?,
            });
        }
        return Ok(out);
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

pub fn run(ctx: &Context, args: CompareArgs) -> anyhow::Result<Outcome> {
    let params = Params {
        align: args.align,
        match_radius: args.match_radius,
        ..Params::default()
    };
    let input = Input::from_arg(&args.input);
    Files::new()
        .reads_input(&input)
        .reads_if(args.control.as_ref())
        .reads_if(args.perimeter.as_ref())
        .reads_if(args.truth_poses.as_ref())
        .reads_if(args.relations.as_ref())
        .reads_if(args.adjust_report.as_ref())
        .writes_if(args.report.as_ref())
        .writes_if(args.json.as_ref())
        .writes_if(args.markdown.as_ref())
        .check()?;
    let survey = SurveyFile::read(&input)?;
    let placed = survey.placed()?;
    let features: Vec<Features> = if survey.has_topic(topics::FEATURES) {
        survey.decode(topics::FEATURES)?
    } else {
        Vec::new()
    };
    let placed_plan = compare::PlacedPlan::new(&placed, &features);
    let plan = placed_plan.plan();
    let (control, control_source) = control_points(&args, &survey)?;
    let mut r = blank_report(&survey, &placed, &args)?;
    if let Some(points) = &control {
        r.control = Some(control_section(
            ctx,
            points,
            control_source,
            &plan,
            &params,
        )?);
        r.unmatched_marks = unmatched_marks(points, r.control.as_ref());
    }
    if let Some(path) = &args.perimeter {
        let lines = outlines(path)?;
        r.outlines = closed_rings(&lines);
        r.perimeter = Some(PerimeterSection {
            source: path.clone(),
            outcome: compare::perimeter(&lines, &plan, &params)?,
        });
    }
    if let Some(path) = &args.truth_poses {
        let truth = truth_poses(path)?;
        let o = compare::poses(&truth, &placed.poses, plan.local, &params)?;
        r.poses = Some(PosesSection {
            source: path.clone(),
            outcome: o,
        });
    }
    if let Some(path) = &args.relations {
        r.relations = Some(relations_section(path, &args, &placed)?);
    }
    plot_in_truth_frame(&mut r, &placed_plan, &placed);
    r.adjustment = adjustment(args.adjust_report.as_deref())?;
    r.check();
    write_reports(&r, &args)?;
    if !ctx.quiet {
        print_figures(&r);
    }
    for e in r.tolerances.exceeded.iter().chain(&r.tolerances.incomplete) {
        ctx.warn(&format!("compare: {e}"));
    }
    Ok(if r.verdict.accepted() {
        Outcome::Ok
    } else {
        Outcome::LostData
    })
}

/// The report's header, frame and tolerances, before any section is scored.
fn blank_report(
    survey: &SurveyFile,
    placed: &stopgo::model::placed::Placed,
    args: &CompareArgs,
) -> anyhow::Result<Report> {
    Ok(Report {
        survey: survey.source.clone(),
        header: header(&Summary::of(survey)?, args),
        frame: placed.frame().to_string(),
        verdict: Verdict::default(),
        pass: false,
        tolerances: Tolerances {
            max_error_m: args.max_error,
            max_rmse_m: args.max_rmse,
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

/// The control points to check against: `--control`'s, else the survey's own `/control`
/// channel when nothing else is given to compare with; and where they came from.
fn control_points(
    args: &CompareArgs,
    survey: &SurveyFile,
) -> anyhow::Result<(Option<Vec<ControlPoint>>, Option<String>)> {
    let mut source = args.control.clone();
    let mut control: Option<Vec<ControlPoint>> = match &args.control {
        Some(p) => Some(gsi::read_control_file(&Input::from_arg(p))?),
        None => None,
    };
    if control.is_none()
        && args.perimeter.is_none()
        && args.truth_poses.is_none()
        && args.relations.is_none()
    {
        if !survey.has_topic(topics::CONTROL) {
            anyhow::bail!(
                "{}: compare: nothing to compare with: give --control, --perimeter, --truth-poses or --relations (the survey has no /control channel)",
                survey.source
            );
        }
        control = Some(survey.decode(topics::CONTROL)?);
        source = Some(format!("{} /control", survey.source));
    }
    Ok((control, source))
}

/// The adjustment's figures from an `adjust --report` JSON, if one is given.
fn adjustment(path: Option<&str>) -> anyhow::Result<Adjustment> {
    Ok(match path {
        Some(path) => {
            let bytes = Input::from_arg(path).read_all()?;
            let v: serde_json::Value = serde_json::from_slice(&bytes)
                .map_err(|e| anyhow::anyhow!("{path}: not an `adjust --report` JSON: {e}"))?;
            Adjustment::from_report(&v)
        }
        None => Adjustment::default(),
    })
}

/// The report in each format asked for, each file written whole or not at all.
fn write_reports(r: &Report, args: &CompareArgs) -> anyhow::Result<()> {
    if let Some(p) = &args.json {
        write_file_atomic(std::path::Path::new(p), r.to_json().as_bytes())?;
    }
    if let Some(p) = &args.markdown {
        write_file_atomic(
            std::path::Path::new(p),
            report::markdown::render(r).as_bytes(),
        )?;
    }
    if let Some(p) = &args.report {
        write_file_atomic(std::path::Path::new(p), report::html::render(r)?.as_bytes())?;
    }
    Ok(())
}

/// The control points against the plan, with a warning for those unmatched, those
/// left out as blunders and those the plan does not show.
fn control_section(
    ctx: &Context,
    points: &[ControlPoint],
    source: Option<String>,
    plan: &compare::Plan,
    params: &Params,
) -> anyhow::Result<ControlSection> {
    let targets: Vec<Target> = points.iter().map(Target::from_control).collect();
    let o = compare::control(&targets, plan, params)?;
    if !o.unmatched.is_empty() {
        ctx.warn(&format!(
            "compare: {} control points unmatched: {}",
            o.unmatched.len(),
            o.unmatched.join(", ")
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
            ctx.warn(&format!(
                "compare: {} control points {what}: {}",
                list.len(),
                list.iter()
                    .map(|d| format!("{} ({:.1} mm)", d.id, d.d * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }
    Ok(ControlSection::new(source.unwrap_or_default(), o))
}

/// Where the control points no plan feature matched stand, to draw them.
fn unmatched_marks(points: &[ControlPoint], control: Option<&ControlSection>) -> Vec<[f64; 2]> {
    let Some(c) = control else {
        return Vec::new();
    };
    points
        .iter()
        .map(Target::from_control)
        .filter(|t| c.outcome.unmatched.contains(&t.id))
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
fn relations_section(
    path: &str,
    args: &CompareArgs,
    placed: &stopgo::model::placed::Placed,
) -> anyhow::Result<RelationsSection> {
    if !(args.relations_offset.is_finite() && args.relations_tolerance > 0.0) {
        anyhow::bail!("--relations-offset must be finite and --relations-tolerance positive");
    }
    let text = TextFile::read(&Input::from_arg(path))?;
    let relations = stopgo::io::relations::parse(&text.name, &text.text)?;
    let stamped: Vec<(u32, u64, stopgo::model::Pose2)> = placed
        .pairs()
        .map(|(s, p)| (s.id, s.start_ns, p.pose()))
        .collect();
    let o = compare::relations::score(
        &relations,
        &stamped,
        args.relations_offset,
        args.relations_tolerance,
    );
    if o.scored == 0 {
        anyhow::bail!(
            "{path}: none of its {} relations has both scans among the survey's stations (check --relations-offset)",
            o.relations
        );
    }
    Ok(RelationsSection {
        source: path.to_string(),
        outcome: o,
    })
}

/// The plan's segments and stations (with their covariances turned) in the truth's
/// frame, where the report draws them.
fn plot_in_truth_frame(
    r: &mut Report,
    placed_plan: &compare::PlacedPlan,
    placed: &stopgo::model::placed::Placed,
) {
    let t = r
        .datum()
        .map(compare::Datum::pose)
        .unwrap_or_else(stopgo::model::Pose2::identity);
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

/// The figures of each section, a line each, on stderr.
fn print_figures(r: &Report) {
    if let Some(c) = &r.control {
        let s = &c.outcome.stats;
        eprintln!(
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
        );
    }
    if let Some(p) = &r.perimeter {
        let o = &p.outcome;
        eprintln!(
            "compare: perimeter: {} vertices, mean {} mm, max {} mm, Hausdorff {} mm, area difference {:+.3} m² of {:.3} m², {:.3} %",
            o.differences.len(),
            report::mm(Some(o.mean_m)),
            report::mm(Some(o.max_m)),
            report::mm(Some(o.hausdorff_m)),
            o.area_difference_m2,
            o.area_m2,
            o.percent
        );
    }
    if let Some(rel) = &r.relations {
        let o = &rel.outcome;
        eprintln!(
            "compare: relations: {} of {} scored, translation {:.4} ± {:.4} m, rotation {:.3} ± {:.3}°",
            o.scored,
            o.relations,
            o.translation_m.mean,
            o.translation_m.sd,
            o.rotation_deg.mean,
            o.rotation_deg.sd
        );
    }
    if let Some(p) = &r.poses {
        let o = &p.outcome;
        eprintln!(
            "compare: truth poses: {} stations, ATE RMSE {} mm, heading RMSE {:.4}°",
            o.errors.len(),
            report::mm(Some(o.ate_rmse_m)),
            o.heading_rmse_deg
        );
    }
}

/// The report's header: field work, instruments and method from the survey's records and
/// provenance; project, client and surveyor as given.
fn header(summary: &Summary, args: &CompareArgs) -> Header {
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
            stopgo::summary::qualities_text(qualities)
        ));
    }
    if let Some(o) = &summary.odometry {
        instruments.push(format!("odometry: {o}"));
    }
    Header {
        project: args.project.clone(),
        client: args.client.clone(),
        surveyor: args.surveyor.clone(),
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
                stopgo::geo::describe(crs).unwrap_or_else(|| crs.clone())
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
