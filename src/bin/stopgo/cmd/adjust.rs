//! `stopgo adjust`: global least-squares adjustment of the stations from the registration's
//! constraints, or of any g2o pose graph.

use crate::Outcome;
use crate::cli::{Context, OPEN_PROBABILITY, POSITIVE, PROBABILITY};
use clap::Args;
use stopgo::algo::adjust::survey::SurveyParams;
use stopgo::algo::adjust::{Kernel, Params};
use stopgo::io::{Files, Input, Output};
use stopgo::stage::adjust::Model;
use stopgo::stage::{self, run_stage};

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
    /// Which adjustment places the stations. `walls` adjusts again with the wall faces as
    /// unknowns: each station's straight line segments (`/features`) are independent
    /// observations of the faces they lie on, found at the constraints' adjustment;
    /// odometry joins; it needs every station to see walls in two directions or to have
    /// odometry. `auto` takes the walls where they determine every station and else the
    /// constraints, with a warning; `constraints` never tries the walls.
    #[arg(long, value_enum, default_value_t = Model::Auto)]
    pub model: Model,
    /// The same as `--model walls`.
    #[arg(long, conflicts_with = "model")]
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
    let params = stage::adjust::Params {
        survey: params(&args),
        model: if args.walls { Model::Walls } else { args.model },
    };
    let side = Files::new().writes_if(args.report.as_ref());
    let input = Input::from_arg(&args.input);
    let (report, outcome) = run_stage(&input, &output, side, &params)?;
    let o = &outcome.adjustment.outcome;
    if !ctx.quiet {
        eprintln!("{}", stage::adjust::summary(&outcome.adjustment));
    }
    ctx.info(&format!(
        "adjust: χ² {:.3} → {:.3}, solve {:.1} ms, statistics {:.1} ms",
        o.initial_chi2, o.final_chi2, o.solve_ms, o.statistics_ms
    ));
    if let Some(w) = &outcome.walls {
        if !ctx.quiet {
            eprintln!(
                "{}",
                stage::adjust::walls_summary("adjust", w, "odometry constraints")
            );
        }
    }
    if let Some(path) = &args.report {
        stage::adjust::write_report(path, &outcome)?;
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

fn run_g2o(ctx: &Context, args: &AdjustArgs, path: &str) -> anyhow::Result<Outcome> {
    Files::new()
        .reads(path)
        .writes_if(args.out_g2o.as_ref())
        .writes_if(args.report.as_ref())
        .check()?;
    let params = Params {
        kernel: args.kernel.unwrap_or(Kernel::None),
        kernel_width: args.kernel_width,
        snooping: args.snoop,
        snooping_alpha: args.alpha,
        information_floor: args.information_floor,
        statistics: args.report.is_some(),
        ..Params::default()
    };
    let o = stage::adjust::adjust_g2o(
        path,
        &params,
        args.out_g2o.as_deref(),
        args.report.as_deref(),
    )?;
    for w in o.warnings(path, &params) {
        ctx.warn(&w);
    }
    if args.stats {
        println!("{}", o.stats());
    }
    Ok(if o.adjustment.rejected.is_empty() {
        Outcome::Ok
    } else {
        Outcome::LostData
    })
}
