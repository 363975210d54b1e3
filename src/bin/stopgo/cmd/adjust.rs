//! `stopgo adjust`: global least-squares adjustment of the stations from the registration's
//! constraints, or of any g2o pose graph.

use crate::Outcome;
use crate::cli::{Context, OPEN_PROBABILITY, POSITIVE, PROBABILITY};
use clap::Args;
use stopgo::algo::adjust::survey::{SurveyParams, adjust_survey};
use stopgo::algo::adjust::{self, Kernel, Params, lines};
use stopgo::io::g2o::Graph;
use stopgo::io::mcap::topics;
use stopgo::io::path::write_file_atomic;
use stopgo::io::{Files, Input, Output};
use stopgo::model::{Constraint, Features, FrameTransform, PoseRecord, ScanCovariance, Station};
use stopgo::stage::{Products, StageSpec, run_stage};

/// Rejected constraints named in the warning; the report has the rest.
const REJECTIONS_LISTED: usize = 5;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo register survey.mcap | stopgo adjust -o adjusted.mcap --report adjust.json\n  \
    stopgo adjust --fix 3 --kernel cauchy registered.mcap -o adjusted.mcap\n  \
    stopgo adjust --g2o input_M3500_g2o.g2o --out-g2o m3500-opt.g2o --stats\n\n\
    The stage reads /stations and /constraints (initial values from /poses when present, \
    else chained along the constraints), writes /poses and /tf with covariances, and exits \
    with 3 when data snooping rejected constraints.\n\
    g2o mode runs plain Gauss-Newton (no kernel, no data snooping unless asked).")]
pub struct AdjustArgs {
    /// Survey file (`-` for stdin).
    #[arg(default_value = "-", conflicts_with = "g2o")]
    pub input: String,
    /// Output survey (`-` for stdout).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// Station id to hold fixed (default: the first station).
    #[arg(long, value_name = "STATION")]
    pub fix: Option<u32>,
    /// Robust kernel while converging [default: huber; none in g2o mode].
    #[arg(long, value_enum)]
    pub kernel: Option<Kernel>,
    /// Kernel width, in σ of the Mahalanobis norm.
    #[arg(value_parser = POSITIVE, long, default_value_t = Params::default().kernel_width)]
    pub kernel_width: f64,
    /// Significance level of Baarda's w-test.
    #[arg(value_parser = OPEN_PROBABILITY, long, default_value_t = Params::default().snooping_alpha)]
    pub alpha: f64,
    /// Eigenvalues of an information below this share of its largest are raised to it.
    #[arg(value_parser = PROBABILITY, long, value_name = "RATIO", default_value_t = Params::default().information_floor)]
    pub information_floor: f64,
    /// Keep every observation (no data snooping).
    #[arg(long)]
    pub no_snooping: bool,
    /// Treat the constraints as independent, as g2o does: the error each station's scan
    /// shares among its constraints (`/scan_covariance`) is neither taken out of them nor
    /// added to the poses. Loops then close better than the constraints say (s0 below 1)
    /// and the poses' covariances are too small.
    #[arg(long)]
    pub independent_constraints: bool,
    /// Adjust again with the wall faces as unknowns: each station's straight line
    /// segments (`/features`) are independent observations of the faces they lie on,
    /// found at the constraints' adjustment; odometry joins; the stations' coordinates and
    /// covariances come from this adjustment. Needs every station to see walls in two
    /// directions or to have odometry.
    #[arg(long)]
    pub walls: bool,
    /// Write the statistics (s0, global test, per observation and pose) as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<String>,
    /// Adjust a g2o pose graph instead of a survey.
    #[arg(long, value_name = "IN.g2o")]
    pub g2o: Option<String>,
    /// Where to write the optimised g2o graph.
    #[arg(long, value_name = "OUT.g2o", requires = "g2o")]
    pub out_g2o: Option<String>,
    /// Data-snoop the g2o graph too.
    #[arg(long, requires = "g2o")]
    pub snoop: bool,
    /// Print one JSON object with the solver's figures on stdout (g2o mode).
    #[arg(long, requires = "g2o")]
    pub stats: bool,
}

pub fn run(ctx: &Context, args: AdjustArgs) -> anyhow::Result<Outcome> {
    if let Some(path) = args.g2o.clone() {
        return run_g2o(ctx, &args, &path);
    }
    let output = Output::from_arg(&args.output);
    super::check_binary_output(&output)?;
    let params = params(&args);
    let spec = StageSpec::new("adjust", &params)?.replacing(&[topics::POSES, topics::TF]);
    let side = Files::new().writes_if(args.report.as_ref());
    let input = Input::from_arg(&args.input);
    let (report, (result, constraints, walls)) =
        run_stage(&input, &output, side, spec, |survey| {
            let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
            let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS)?;
            let initial: Vec<PoseRecord> = if survey.has_topic(topics::POSES) {
                survey.decode(topics::POSES)?
            } else {
                Vec::new()
            };
            // Empty for a survey registered before the scans' covariances were recorded.
            let scan_covariances: Vec<ScanCovariance> = survey.decode(topics::SCAN_COVARIANCE)?;
            let mut result = adjust_survey(
                &stations,
                &constraints,
                &initial,
                &scan_covariances,
                &params,
            )?;
            let walls = if args.walls {
                let features: Vec<Features> = survey.decode(topics::FEATURES)?;
                let w = lines::refine(&result, &constraints, &features, &lines::Params::default())?;
                for (p, (x, c)) in result
                    .poses
                    .iter_mut()
                    .zip(w.poses.iter().zip(&w.covariances))
                {
                    (p.x, p.y, p.theta, p.covariance) = (x[0], x[1], x[2], *c);
                }
                Some(w)
            } else {
                None
            };
            let mut products = Products::new();
            products.extend(topics::POSES, &result.poses)?;
            let tf: Vec<FrameTransform> = result.poses.iter().map(FrameTransform::of).collect();
            products.extend(topics::TF, &tf)?;
            warnings(&result, &constraints, &mut products);
            if let Some(w) = &walls {
                walls_warnings(w, &mut products);
            }
            Ok((products, (result, constraints, walls)))
        })?;
    summary(ctx, &result);
    if let Some(w) = &walls {
        walls_summary(ctx, w);
    }
    if let Some(path) = &args.report {
        let v = stopgo::report::adjustment::survey_report(&result, &constraints, walls.as_ref())?;
        let text = serde_json::to_string_pretty(&v)? + "\n";
        write_file_atomic(std::path::Path::new(path), text.as_bytes())?;
    }
    Ok(super::finish(ctx, &report))
}

/// The library's parameters from the command line.
fn params(args: &AdjustArgs) -> SurveyParams {
    SurveyParams {
        adjust: Params {
            kernel: args.kernel.unwrap_or(Kernel::Huber),
            kernel_width: args.kernel_width,
            snooping: !args.no_snooping,
            snooping_alpha: args.alpha,
            information_floor: args.information_floor,
            ..Params::default()
        },
        fix: args.fix,
        independent_constraints: args.independent_constraints,
    }
}

/// What the adjustment dropped or cannot vouch for, a warning each: the constraints data
/// snooping rejected (the largest |w| first; the report lists every one), blocks no
/// observation ties together, and stations a single constraint holds.
fn warnings(
    result: &stopgo::algo::adjust::survey::SurveyOutcome,
    constraints: &[Constraint],
    products: &mut Products,
) {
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
            .map(|b| format!("block {b} [{}]", super::id_list(&result.block_stations(b))))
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
            "adjust: stations {} are uncontrolled: each hangs on a constraint whose error nothing would show",
            super::id_list(&uncontrolled)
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

/// The line of the adjustment with the walls as unknowns on stderr (unless quiet).
fn walls_summary(ctx: &Context, w: &lines::Outcome) {
    if !ctx.quiet {
        let test = global_test_text(w.global_test.as_ref());
        eprintln!(
            "adjust --walls: {} segments on {} faces, {} odometry constraints, {} iterations, s0 = {:.3}, global test {test}; the stations' coordinates are this adjustment's",
            w.sightings.iter().filter(|s| !s.stats.rejected).count(),
            w.faces.len(),
            w.odometry.len(),
            w.iterations,
            w.s0,
        );
    }
}

/// The adjustment's line on stderr (unless quiet) and its χ² and times with `-v`.
fn summary(ctx: &Context, result: &stopgo::algo::adjust::survey::SurveyOutcome) {
    let o = &result.outcome;
    if !ctx.quiet {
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
        eprintln!(
            "adjust: {} stations, {} constraints, {} iterations, s0 = {:.3}, global test {}; {held}",
            result.poses.len(),
            o.observations.len(),
            o.iterations,
            o.s0,
            global_test_text(o.global_test.as_ref())
        );
    }
    ctx.info(&format!(
        "adjust: χ² {:.3} → {:.3}, solve {:.1} ms, statistics {:.1} ms",
        o.initial_chi2, o.final_chi2, o.solve_ms, o.statistics_ms
    ));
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

fn write_report(path: &str, o: &adjust::Outcome) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(o)? + "\n";
    write_file_atomic(std::path::Path::new(path), text.as_bytes())?;
    Ok(())
}

fn run_g2o(ctx: &Context, args: &AdjustArgs, path: &str) -> anyhow::Result<Outcome> {
    Files::new()
        .reads(path)
        .writes_if(args.out_g2o.as_ref())
        .writes_if(args.report.as_ref())
        .check()?;
    let text = stopgo::io::text::read_text(path)?;
    let graph = Graph::parse(path, &text)?;
    let params = Params {
        kernel: args.kernel.unwrap_or(Kernel::None),
        kernel_width: args.kernel_width,
        snooping: args.snoop,
        snooping_alpha: args.alpha,
        information_floor: args.information_floor,
        statistics: args.report.is_some(),
        ..Params::default()
    };
    let o = adjust::solve(&graph.to_problem(), &params)
        .map_err(|e| stopgo::Error::file(path, e.to_string()))?;
    if !o.clipped_informations.is_empty() {
        let shown: Vec<String> = o
            .clipped_informations
            .iter()
            .take(5)
            .map(|&k| {
                let e = &graph.edges[k];
                format!("line {} ({} → {})", e.line, e.from, e.to)
            })
            .collect();
        ctx.warn(&format!(
            "{path}: {} edges have a nearly singular information, their weakest directions raised to {:e} of their strongest: {}{}",
            o.clipped_informations.len(),
            params.information_floor,
            shown.join(", "),
            if o.clipped_informations.len() > 5 { ", …" } else { "" }
        ));
    }
    if !o.converged {
        ctx.warn(&format!(
            "{path}: not converged after {} iterations",
            o.iterations
        ));
    }
    if let Some(out) = &args.out_g2o {
        write_file_atomic(
            std::path::Path::new(out),
            graph.to_text(&o.poses).as_bytes(),
        )?;
    }
    if let Some(report) = &args.report {
        write_report(report, &o)?;
    }
    if args.stats {
        let stats = serde_json::json!({
            "vertices": graph.vertices.len(),
            "edges": graph.edges.len(),
            "initial_chi2": o.initial_chi2,
            "final_chi2": o.final_chi2,
            "iterations": o.iterations,
            "solve_ms": o.solve_ms,
            "converged": o.converged,
            "s0": o.s0,
            "rejected": o.rejected.len(),
        });
        println!("{stats}");
    }
    Ok(if o.rejected.is_empty() {
        Outcome::Ok
    } else {
        Outcome::LostData
    })
}
