//! `stopgo compare`: the placed survey against control points, a perimeter or truth poses;
//! JSON / Markdown / HTML reports; exit code 3 when a tolerance is exceeded.

use crate::Outcome;
use crate::cli::{Context, FINITE, POSITIVE};
use clap::Args;
use stopgo::algo::compare::{self, Align};
use stopgo::io::mcap::SurveyFile;
use stopgo::io::{Files, Input};
use stopgo::stage::compare::{Params, compare, figures, write_reports};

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
    /// `adjust --report` or `georef --report` JSON, for the s0, redundancy and rejections
    /// of the adjustment that gave the stations' coordinates.
    #[arg(long)]
    pub adjust_report: Option<String>,
    /// Largest allowed difference, m (exit 3 beyond).
    #[arg(value_parser = POSITIVE, long)]
    pub max_error: Option<f64>,
    /// Largest allowed RMSE, m (exit 3 beyond).
    #[arg(value_parser = POSITIVE, long)]
    pub max_rmse: Option<f64>,
    /// Largest distance of a control point to its match, m.
    #[arg(value_parser = POSITIVE, long, default_value_t = compare::Params::default().match_radius)]
    pub match_radius: f64,
}

pub fn run(ctx: &Context, args: CompareArgs) -> anyhow::Result<Outcome> {
    if !(args.relations_offset.is_finite() && args.relations_tolerance > 0.0) {
        anyhow::bail!("--relations-offset must be finite and --relations-tolerance positive");
    }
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
    let compared = compare(&survey, &params(&args))?;
    let r = &compared.report;
    for w in &compared.warnings {
        ctx.warn(w);
    }
    write_reports(
        r,
        args.json.as_deref(),
        args.markdown.as_deref(),
        args.report.as_deref(),
    )?;
    if !ctx.quiet {
        for line in figures(r) {
            eprintln!("{line}");
        }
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

/// The stage's parameters from the command line.
fn params(args: &CompareArgs) -> Params {
    Params {
        compare: compare::Params {
            align: args.align,
            match_radius: args.match_radius,
            ..compare::Params::default()
        },
        control: args.control.clone(),
        perimeter: args.perimeter.clone(),
        truth_poses: args.truth_poses.clone(),
        relations: args.relations.clone(),
        relations_offset: args.relations_offset,
        relations_tolerance: args.relations_tolerance,
        adjust_report: args.adjust_report.clone(),
        max_error_m: args.max_error,
        max_rmse_m: args.max_rmse,
        project: args.project.clone(),
        client: args.client.clone(),
        surveyor: args.surveyor.clone(),
    }
}
