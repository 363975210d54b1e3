//! `stopgo register`: pairwise station-to-station transforms → `/constraints`.

use super::{check_binary_output, finish};
use crate::Outcome;
use crate::cli::Context;
use clap::Args;
use stopgo::algo::register::{self, Prior, prior};
use stopgo::io::mcap::topics;
use stopgo::io::{Input, Output};
use stopgo::model::{GnssHeading, Odometry, Station};
use stopgo::stage::{Products, StageSpec, run_stage};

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
    /// Survey with /stations (`-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Output survey (`-` for stdout).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// d_area of the first fine level, m (seed 001: 0.05).
    #[arg(long, default_value_t = 0.05)]
    pub d_area: f64,
    /// d_line of the first fine level, m (seed 001: 0.02).
    #[arg(long, default_value_t = 0.02)]
    pub d_line: f64,
    /// Pre-matching d_area, m: how far off the prior may be.
    #[arg(long, default_value_t = 0.8)]
    pub coarse_d_area: f64,
    /// Weights: `variance` (inverse variance of each distance) or `length` (seed 001 eq. 7).
    #[arg(long, default_value = "variance", value_parser = ["variance", "length"])]
    pub weighting: String,
    /// Range σ for scans that carry none, m.
    #[arg(long, default_value_t = 0.01)]
    pub range_sigma: f64,
    /// Try non-consecutive pairs whose stations lie within this distance, m.
    #[arg(long, default_value_t = 5.0)]
    pub loop_distance: f64,
    /// Do not use odometry or GNSS as priors.
    #[arg(long)]
    pub no_prior: bool,
    /// `auto`: plicp from the prior where odometry or GNSS give one, else `global`;
    /// `plicp`: from the prior (or identity) only; `features`: corners and jump edges
    /// matched first (seed 000); `global`: correlative search over the window first.
    #[arg(long, default_value = "auto", value_parser = ["auto", "plicp", "features", "global"])]
    pub method: String,
    /// Half-width of the `global` search's window of translations about the prior, m (at
    /// most 50). Used by `global`, and by `auto` for pairs without a prior.
    #[arg(long, default_value_t = 5.0)]
    pub window: f64,
    /// Half-width of the `global` search's window of rotations, degrees (180: full turn).
    #[arg(long, default_value_t = 180.0)]
    pub window_angle: f64,
}

pub fn run(ctx: &Context, a: RegisterArgs) -> anyhow::Result<Outcome> {
    let output = Output::from_arg(&a.output);
    check_binary_output(&output)?;
    let params = register::Params {
        d_area: a.d_area,
        d_line: a.d_line,
        coarse_d_area: a.coarse_d_area,
        weighting: if a.weighting == "length" {
            register::plicp::Weighting::Length
        } else {
            register::plicp::Weighting::Variance
        },
        range_sigma: a.range_sigma,
        loop_distance: a.loop_distance,
        method: match a.method.as_str() {
            "plicp" => register::Method::Plicp,
            "features" => register::Method::Features,
            "global" => register::Method::Global,
            _ => register::Method::Auto,
        },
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
    let spec = StageSpec::new("register", &params).replacing(&[topics::CONSTRAINTS]);
    let mut rejected_consecutive = 0u64;
    let report = run_stage(&Input::from_arg(&a.input), &output, spec, |survey| {
        let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
        let odometry: Vec<Odometry> = survey.decode(topics::ODOM)?;
        let gnss = survey.gnss()?;
        let guesses: Vec<Option<stopgo::model::Pose2>>;
        let source: &'static str;
        if a.no_prior {
            guesses = vec![None; stations.len()];
            source = "identity";
        } else if !odometry.is_empty() {
            guesses = prior::odometry_poses(&stations, &odometry);
            source = "odometry";
        } else if let Some((antenna, fixes)) = gnss.iter().next() {
            let headings: Vec<GnssHeading> = survey.decode(&topics::gnss_heading(antenna))?;
            let target = gnss.iter().nth(1).map(|(_, f)| f.as_slice());
            guesses = prior::gnss_poses(&stations, fixes, target, &headings);
            source = "gnss";
        } else {
            guesses = vec![None; stations.len()];
            source = "identity";
        }
        let outcome = register::register(
            &stations,
            |i, j| match prior::relative(&guesses, i, j) {
                Some(pose) => Prior {
                    covariance: if source == "gnss" {
                        prior::gnss_covariance()
                    } else {
                        prior::odometry_covariance(&pose)
                    },
                    pose,
                    source,
                },
                None => Prior {
                    pose: stopgo::model::Pose2::identity(),
                    covariance: prior::unknown_covariance(),
                    source: "identity",
                },
            },
            &params,
        );
        let mut products = Products::new();
        products.extend(topics::CONSTRAINTS, &outcome.constraints)?;
        for r in &outcome.rejected {
            let msg = format!("pair {}→{} rejected: {}", r.from, r.to, r.reason);
            if r.consecutive {
                rejected_consecutive += 1;
                products.warnings.push(msg);
            } else {
                ctx.info(&msg);
            }
        }
        // Only a failed consecutive pair loses data; loop candidates are tries.
        products.dropped = rejected_consecutive;
        ctx.info(&format!(
            "{} constraints ({} pairs rejected), priors from {source}",
            outcome.constraints.len(),
            outcome.rejected.len()
        ));
        Ok(products)
    })?;
    Ok(finish(ctx, &report))
}
