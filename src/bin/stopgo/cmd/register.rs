//! `stopgo register`: pairwise station-to-station transforms → `/constraints`.

use super::{check_binary_output, finish};
use crate::Outcome;
use crate::cli::{Bounds, Context, NON_NEGATIVE, POSITIVE};
use clap::Args;
use stopgo::algo::register::{self, prior};
use stopgo::io::{Files, Input, Output};
use stopgo::stage::register::{Params, summary, write_g2o, write_report};
use stopgo::stage::run_stage;

#[derive(Args)]
#[command(
    after_help = "Priors: wheel odometry (/odom) when the survey has it, else GNSS \
    (the scanner antenna's mean position per station, heading from HDT/THS or the arm's \
    second antenna), else none (identity).\n\n\
Examples:\n  \
    stopgo register features.mcap -o constraints.mcap\n  \
    stopgo ingest raw/* | stopgo features | stopgo register | stopgo info -\n  \
    stopgo register --weighting length --d-area 0.05 --d-line 0.02 in.mcap -o out.mcap\n  \
    stopgo register --no-prior --method global --window 5 in.mcap -o out.mcap"
)]
pub struct RegisterArgs {
    /// Survey with /stations and their /scan (`-` for stdin). /features is not read: the
    /// segments are extracted from the beams again at each level of the d_line schedule.
    #[arg(default_value = "-")]
    pub input: String,
    /// Output survey (`-` for stdout).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// d_area of the first fine level, m (seed 001: 0.05).
    #[arg(value_parser = POSITIVE, long, default_value_t = 0.05)]
    pub d_area: f64,
    /// d_line of the first fine level, m (seed 001: 0.02).
    #[arg(value_parser = POSITIVE, long, default_value_t = 0.02)]
    pub d_line: f64,
    /// Pre-matching d_area, m: how far off the prior may be.
    #[arg(value_parser = POSITIVE, long, default_value_t = 0.8)]
    pub coarse_d_area: f64,
    /// Weights: `variance` (inverse variance of each distance) or `length` (seed 001 eq. 7).
    #[arg(long, value_enum, default_value_t = register::plicp::Weighting::Variance)]
    pub weighting: register::plicp::Weighting,
    /// Range σ for scans that carry none, m (a single sweep carries none). Without it,
    /// each such scan's σ is estimated from the beams' scatter about its own segments.
    #[arg(value_parser = POSITIVE, long)]
    pub range_sigma: Option<f64>,
    /// A beam that returned nothing counts as free space up to M m in the free-space test
    /// of a pose (0: no-returns say nothing). Default: 90 % of the scanner's maximum range.
    #[arg(value_parser = NON_NEGATIVE, long, value_name = "M")]
    pub no_return_free: Option<f64>,
    /// Which pairs to register: `consecutive`, `skip-one` (and i → i + 2), `loops` (also
    /// every pair the network's poses say overlap, and the pairs that could join its
    /// blocks; without a prior, every pair of a survey of up to 40 stations), `all`.
    #[arg(long, value_enum, default_value_t = register::Pairs::Loops)]
    pub pairs: register::Pairs,
    /// Odometry noise σ_xy = T + T/m·d and σ_θ = R + R/rad·|turn| + R/m·d, as
    /// T,T/m,R,R/rad,R/m (m, rad); default: the model's shape scaled to the survey's own
    /// matches.
    #[arg(long, value_name = "T,T/m,R,R/rad,R/m")]
    pub odometry_sigma: Option<String>,
    /// Write the network as JSON: each station's block and the constraints that hold it,
    /// every rejected pair and hypothesis with why.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<String>,
    /// Write the constraints on their own as a g2o pose graph: `EDGE_SE2` with their
    /// information, `VERTEX_SE2` at the poses chained along them from each block's first
    /// station (not adjusted), `FIX` on those.
    #[arg(long, value_name = "FILE.g2o")]
    pub g2o: Option<String>,
    /// Do not use odometry or GNSS as priors.
    #[arg(long)]
    pub no_prior: bool,
    /// `auto`: plicp from the prior where odometry or GNSS give one, else `global`;
    /// `plicp`: from the prior (or identity) only; `features`: corners and jump edges
    /// matched first (seed 000); `global`: correlative search over the window first.
    #[arg(long, value_enum, default_value_t = register::Method::Auto)]
    pub method: register::Method,
    /// Half-width of the `global` search's window of translations about the prior, m (at
    /// most 50). Used by `global`, and by `auto` for pairs without a prior.
    #[arg(value_parser = POSITIVE, long, default_value_t = 5.0)]
    pub window: f64,
    /// Half-width of the `global` search's window of rotations, degrees (180: full turn).
    #[arg(value_parser = Bounds::above(0.0, 180.0), long, default_value_t = 180.0)]
    pub window_angle: f64,
}

fn noise_model(text: &str) -> anyhow::Result<prior::NoiseModel> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 5 && v.iter().all(|x| x.is_finite() && *x >= 0.0))
        .ok_or_else(|| {
            anyhow::anyhow!("--odometry-sigma {text}: expected five numbers ≥ 0, T,T/m,R,R/rad,R/m")
        })?;
    if v[0] == 0.0 || v[2] == 0.0 {
        anyhow::bail!("--odometry-sigma {text}: the constant terms T and R must be positive");
    }
    Ok(prior::NoiseModel {
        translation_m: v[0],
        translation_per_m: v[1],
        rotation_rad: v[2],
        rotation_per_rad: v[3],
        rotation_per_m: v[4],
    })
}

pub fn run(ctx: &Context, a: RegisterArgs) -> anyhow::Result<Outcome> {
    let output = Output::from_arg(&a.output);
    check_binary_output(&output)?;
    let params = Params {
        register: params(&a)?,
        no_prior: a.no_prior,
        odometry_noise: a.odometry_sigma.as_deref().map(noise_model).transpose()?,
    };
    let side = Files::new()
        .writes_if(a.report.as_ref())
        .writes_if(a.g2o.as_ref());
    let (report, outcome) = run_stage(&Input::from_arg(&a.input), &output, side, &params)?;
    ctx.info(&summary(&outcome, &params, a.report.is_some()));
    if let Some(path) = &a.g2o {
        write_g2o(path, &outcome)?;
    }
    if let Some(path) = &a.report {
        write_report(path, &outcome)?;
    }
    Ok(finish(ctx, &report))
}

/// The library's parameters from the command line.
fn params(a: &RegisterArgs) -> anyhow::Result<register::Params> {
    let params = register::Params {
        d_area: a.d_area,
        d_line: a.d_line,
        coarse_d_area: a.coarse_d_area,
        weighting: a.weighting,
        range_sigma: a.range_sigma,
        no_return_free_m: a.no_return_free,
        pairs: a.pairs,
        method: a.method,
        global: register::global::GlobalParams {
            window_m: a.window,
            angular_window_rad: a.window_angle.to_radians(),
            ..Default::default()
        },
        ..Default::default()
    };
    params.global.check().map_err(|e| {
        anyhow::anyhow!(
            "--window {} / --window-angle {}: {e}",
            a.window,
            a.window_angle
        )
    })?;
    Ok(params)
}
