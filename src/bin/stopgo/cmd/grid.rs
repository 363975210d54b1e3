//! `stopgo grid`: the occupancy grid of every station's beams in the final frame, written as
//! GeoTIFF, ROS map_server PGM + YAML, a PNG preview, or a `foxglove.Grid` channel.

use crate::Outcome;
use crate::cli::{Bounds, Context, NON_NEGATIVE, OPEN_PROBABILITY, PROBABILITY};
use clap::Args;
use std::path::Path;
use stopgo::algo::grid;
use stopgo::io::mcap::SurveyFile;
use stopgo::io::raster::{self, Values};
use stopgo::io::{Files, Input, Output};
use stopgo::model::grid::Thresholds;
use stopgo::stage::grid::{Gridded, Params};
use stopgo::stage::{self, run_stage};

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo grid georef.mcap -o plan.tif --resolution 0.02\n  \
    stopgo grid adjusted.mcap -o map.yaml          (writes map.yaml and map.pgm)\n  \
    stopgo grid adjusted.mcap -o preview.png\n  \
    stopgo grid adjusted.mcap -o with-grid.mcap    (adds /grid as foxglove.Grid)\n\n\
    The format follows the extension of -o. Beams are placed by /poses; stations without a \
    pose are left out (exit code 3).")]
pub struct GridArgs {
    /// Survey file with `/stations` and `/poses` (`-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Output: `.tif`, `.yaml` (+ `.pgm`), `.png` or `.mcap`.
    #[arg(short, long)]
    pub output: String,
    /// Cell size, m.
    #[arg(value_parser = Bounds::closed(0.001, 1000.0), long, default_value_t = grid::Params::default().resolution)]
    pub resolution: f64,
    /// What GeoTIFF cells hold.
    #[arg(long, value_enum, default_value_t = Values::Probability)]
    pub values: Values,
    /// Occupancy probability of a beam's end cell.
    #[arg(value_parser = OPEN_PROBABILITY, long, default_value_t = grid::Params::default().p_hit)]
    pub p_hit: f64,
    /// Occupancy probability of a cell a beam passes.
    #[arg(value_parser = OPEN_PROBABILITY, long, default_value_t = grid::Params::default().p_miss)]
    pub p_miss: f64,
    /// Probability above which a cell is occupied (trinary outputs).
    #[arg(value_parser = PROBABILITY, long, default_value_t = Thresholds::default().occupied)]
    pub occupied: f64,
    /// Probability below which a cell is free (trinary outputs).
    #[arg(value_parser = PROBABILITY, long, default_value_t = Thresholds::default().free)]
    pub free: f64,
    /// Along a beam without a return, mark the cells free up to this distance, m (0:
    /// none). A no-return also comes from dark, glancing or mirroring surfaces and from
    /// dropouts: state how far it vouches for free space.
    #[arg(value_parser = NON_NEGATIVE, long, value_name = "M", default_value_t = grid::Params::default().no_return_free_m)]
    pub no_return_free: f64,
}

pub fn run(ctx: &Context, args: GridArgs) -> anyhow::Result<Outcome> {
    let params = Params {
        grid: grid::Params {
            resolution: args.resolution,
            p_hit: args.p_hit,
            p_miss: args.p_miss,
            no_return_free_m: args.no_return_free,
            ..grid::Params::default()
        },
        values: args.values,
        thresholds: Thresholds {
            occupied: args.occupied,
            free: args.free,
        },
    };
    let path = Path::new(&args.output);
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if !["tif", "tiff", "yaml", "yml", "png", "mcap"].contains(&ext.as_str()) {
        anyhow::bail!(
            "{}: unknown grid format `.{ext}`; use .tif, .yaml, .png or .mcap",
            args.output
        );
    }
    let input = Input::from_arg(&args.input);
    let image = ["yaml", "yml"]
        .contains(&ext.as_str())
        .then(|| raster::ros_map_image(path));
    Files::new()
        .reads_input(&input)
        .writes_path(path)
        .writes_if(image)
        .check()?;
    if ext == "mcap" {
        let output = Output::from_arg(&args.output);
        let (report, gridded) = run_stage(&input, &output, Files::new(), &params)?;
        let lost = said(ctx, &gridded);
        let outcome = super::finish(ctx, &report);
        return Ok(if lost { Outcome::LostData } else { outcome });
    }
    let survey = SurveyFile::read(&input)?;
    let gridded = stage::grid::grid(&survey, &params.grid)?;
    let lost = said(ctx, &gridded);
    let (crs, g) = (gridded.placed.crs.as_deref(), &gridded.outcome.grid);
    match ext.as_str() {
        "tif" | "tiff" => {
            if crs.is_none() {
                ctx.warn("grid: the survey is in a local frame; the GeoTIFF has no CRS");
            }
            raster::write_geotiff(path, g, params.values, params.thresholds, crs)?
        }
        "yaml" | "yml" => raster::write_ros_map(path, g, params.thresholds)?,
        _ => raster::write_png(path, g, params.thresholds)?,
    }
    Ok(if lost || survey.truncated.is_some() {
        Outcome::LostData
    } else {
        Outcome::Ok
    })
}

/// Warns of the stations left out and says the grid's line (unless quiet); whether
/// stations were left out.
fn said(ctx: &Context, gridded: &Gridded) -> bool {
    if let Some(w) = &gridded.left_out {
        ctx.warn(w);
    }
    if !ctx.quiet {
        eprintln!("{}", gridded.summary());
    }
    gridded.left_out.is_some()
}
