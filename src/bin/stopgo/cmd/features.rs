//! `stopgo features`: jump edges, line segments, corners and poles of every station's scan,
//! written to `/features` (one `stopgo.Features` record per station).

use crate::Outcome;
use crate::cli::{Context, POSITIVE};
use clap::Args;
use std::path::PathBuf;
use stopgo::algo::features::{self, DEFAULT_RANGE_SIGMA};
use stopgo::io::{Files, Input, Output};
use stopgo::stage::features::{Params, summary, write_geojson};
use stopgo::stage::run_stage;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo features survey.mcap -o features.mcap\n  \
    stopgo features survey.mcap -o features.mcap --geojson features.geojson\n  \
    stopgo ingest raw/ | stopgo features --range-sigma 0.01 | stopgo register > reg.mcap")]
pub struct FeaturesArgs {
    /// Survey file with `/stations` (`-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Output survey file (`-` for stdout).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// Also write every station's features in its sensor frame as one GeoJSON
    /// FeatureCollection (property `station`), to look at.
    #[arg(long, value_name = "FILE")]
    pub geojson: Option<PathBuf>,
    /// Range σ, m, for scans without a per-beam σ (default: a bosch-class phase scanner).
    #[arg(value_parser = POSITIVE, long, value_name = "M", default_value_t = DEFAULT_RANGE_SIGMA)]
    pub range_sigma: f64,
    /// Extractor parameters as JSON (missing fields keep their defaults), e.g.
    /// '{"d_line":0.03}'.
    #[arg(long, value_name = "JSON")]
    pub params: Option<String>,
}

pub fn run(ctx: &Context, args: FeaturesArgs) -> anyhow::Result<Outcome> {
    let extractor: features::Params = match &args.params {
        Some(text) => serde_json::from_str(text)
            .map_err(|e| anyhow::anyhow!("--params: not valid extractor parameters: {e}"))?,
        None => features::Params::default(),
    };
    if !(args.range_sigma.is_finite() && args.range_sigma > 0.0) {
        anyhow::bail!("--range-sigma must be a positive number of metres");
    }
    let output = Output::from_arg(&args.output);
    super::check_binary_output(&output)?;
    let params = Params {
        range_sigma: args.range_sigma,
        extractor,
    };
    let side = Files::new().writes_if(args.geojson.as_ref());
    let input = Input::from_arg(&args.input);
    let (report, features) = run_stage(&input, &output, side, &params)?;
    ctx.info(&summary(&features));
    if let Some(path) = &args.geojson {
        write_geojson(path, &features)?;
    }
    Ok(super::finish(ctx, &report))
}
