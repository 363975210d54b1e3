//! `stopgo grid`: the occupancy grid of every station's beams in the final frame, written as
//! GeoTIFF, ROS map_server PGM + YAML, a PNG preview, or a `foxglove.Grid` channel.

use crate::Outcome;
use crate::cli::{Bounds, Context, OPEN_PROBABILITY, PROBABILITY};
use clap::Args;
use serde::Serialize;
use std::path::Path;
use stopgo::algo::grid::{self, Params, StationScan};
use stopgo::io::mcap::{SurveyFile, topics};
use stopgo::io::raster::{self, Values};
use stopgo::io::{Files, Input, Output};
use stopgo::model::grid::Thresholds;
use stopgo::model::placed::Placed;
use stopgo::stage::{Products, StageSpec, run_stage};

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
    #[arg(value_parser = Bounds::closed(0.001, 1000.0), long, default_value_t = Params::default().resolution)]
    pub resolution: f64,
    /// What GeoTIFF cells hold.
    #[arg(long, value_enum, default_value_t = Values::Probability)]
    pub values: Values,
    /// Occupancy probability of a beam's end cell.
    #[arg(value_parser = OPEN_PROBABILITY, long, default_value_t = Params::default().p_hit)]
    pub p_hit: f64,
    /// Occupancy probability of a cell a beam passes.
    #[arg(value_parser = OPEN_PROBABILITY, long, default_value_t = Params::default().p_miss)]
    pub p_miss: f64,
    /// Probability above which a cell is occupied (trinary outputs).
    #[arg(value_parser = PROBABILITY, long, default_value_t = Thresholds::default().occupied)]
    pub occupied: f64,
    /// Probability below which a cell is free (trinary outputs).
    #[arg(value_parser = PROBABILITY, long, default_value_t = Thresholds::default().free)]
    pub free: f64,
}

#[derive(Serialize)]
struct Recorded<'a> {
    #[serde(flatten)]
    grid: &'a Params,
    values: Values,
    thresholds: Thresholds,
}

fn build(placed: &Placed, params: &Params) -> stopgo::Result<grid::Outcome> {
    let scans: Vec<StationScan<'_>> = placed
        .pairs()
        .filter_map(|(s, p)| {
            s.scan.as_ref().map(|scan| StationScan {
                pose: p.pose(),
                scan,
            })
        })
        .collect();
    grid::build(&scans, params)
}

pub fn run(ctx: &Context, args: GridArgs) -> anyhow::Result<Outcome> {
    let params = Params {
        resolution: args.resolution,
        p_hit: args.p_hit,
        p_miss: args.p_miss,
        ..Params::default()
    };
    let thresholds = Thresholds {
        occupied: args.occupied,
        free: args.free,
    };
    let values = args.values;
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
        return grid_channel(ctx, &input, &args.output, &params, values, thresholds);
    }
    let survey = SurveyFile::read(&input)?;
    let (placed, lost, o) = placed_grid(ctx, &survey, &params)?;
    match ext.as_str() {
        "tif" | "tiff" => {
            if placed.crs.is_none() {
                ctx.warn("grid: the survey is in a local frame; the GeoTIFF has no CRS");
            }
            raster::write_geotiff(path, &o.grid, values, thresholds, placed.crs.as_deref())?
        }
        "yaml" | "yml" => raster::write_ros_map(path, &o.grid, thresholds)?,
        _ => raster::write_png(path, &o.grid, thresholds)?,
    }
    Ok(if lost || survey.truncated.is_some() {
        Outcome::LostData
    } else {
        Outcome::Ok
    })
}

/// The survey with its grid added as a `/grid` channel.
fn grid_channel(
    ctx: &Context,
    input: &Input,
    output: &str,
    params: &Params,
    values: Values,
    thresholds: Thresholds,
) -> anyhow::Result<Outcome> {
    let spec = StageSpec::new(
        "grid",
        &Recorded {
            grid: params,
            values,
            thresholds,
        },
    )?
    .replacing(&[topics::GRID]);
    let output = Output::from_arg(output);
    let (stage_report, lost) = run_stage(input, &output, Files::new(), spec, |survey| {
        let (placed, lost, o) = placed_grid(ctx, survey, params)?;
        let stamp = placed.poses.iter().map(|p| p.stamp_ns).max().unwrap_or(0);
        let mut products = Products::new();
        products.push(
            topics::GRID,
            &raster::grid_message(&o.grid, placed.frame(), stamp),
        )?;
        products.dropped = placed.unplaced.len() as u64;
        Ok((products, lost))
    })?;
    let outcome = super::finish(ctx, &stage_report);
    Ok(if lost { Outcome::LostData } else { outcome })
}

/// The survey's placed stations and the grid of their beams, said on stderr; whether
/// stations without a pose were left out (and warned of).
fn placed_grid(
    ctx: &Context,
    survey: &SurveyFile,
    params: &Params,
) -> stopgo::Result<(Placed, bool, grid::Outcome)> {
    let placed = survey.placed()?;
    let lost = placed
        .unplaced_warning("grid")
        .inspect(|w| ctx.warn(w))
        .is_some();
    let o = build(&placed, params)?;
    if !ctx.quiet {
        let g = &o.grid;
        eprintln!(
            "grid: {} × {} cells of {} m, {} beams, {} cell updates, {} cells known",
            g.width, g.height, g.resolution, o.rays, o.updates, o.known_cells
        );
    }
    Ok((placed, lost, o))
}
