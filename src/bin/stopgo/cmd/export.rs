//! `stopgo export`: one layer of the survey in its final frame (walls, points, stations,
//! trajectory, features, poses) written as GeoJSON, DXF, Shapefile, GeoPackage, CSV or g2o.

use crate::Outcome;
use crate::cli::{Context, NON_NEGATIVE, POSITIVE};
use clap::Args;
use std::path::Path;
use stopgo::algo::walls;
use stopgo::io::export::{Format, LayerKind};
use stopgo::io::mcap::SurveyFile;
use stopgo::io::{Files, Input};
use stopgo::report::layers::{AngleUnit, Params};
use stopgo::stage;

#[derive(Args)]
#[command(after_help = "Examples:\n  \
    stopgo export georef.mcap --layer walls -o walls.geojson     (WGS 84 lon/lat)\n  \
    stopgo export georef.mcap --layer stations -o stations.shp   (+ .shx .dbf .prj)\n  \
    stopgo export adjusted.mcap --layer poses -o poses.csv\n\n\
    stopgo export adjusted.mcap --layer walls -o walls.dxf --datum control.csv\n  \
    stopgo export adjusted.mcap --layer rooms,walls,openings -o plan.png --truth world.geojson\n\n\
    The format follows the extension of -o (.geojson .dxf .shp .gpkg .csv .g2o .png) unless \
    --format is given. Coordinates are the survey's CRS (or its local frame, or with \
    --datum the control points' frame); GeoJSON is WGS 84 unless --projected. CSV holds poses, points or faces, g2o poses. Stations without a \
    pose are left out (exit code 3).")]
pub struct ExportArgs {
    /// Survey file with `/stations` and `/poses` (`/features` for walls and features; `-` for stdin).
    #[arg(default_value = "-")]
    pub input: String,
    /// Which layer to write; a DXF takes several (`--layer walls,stations`), each on its
    /// own CAD layer.
    #[arg(long, value_enum, value_delimiter = ',', required = true)]
    pub layer: Vec<LayerKind>,
    /// Output file.
    #[arg(short, long)]
    pub output: String,
    /// Format, when the extension of -o does not say it.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// GeoJSON in the survey's CRS coordinates (named in a `crs` member) instead of WGS 84.
    #[arg(long)]
    pub projected: bool,
    /// Smallest spacing of the points layer, m (0 keeps every point).
    #[arg(value_parser = POSITIVE, long, default_value_t = Params::default().d_gap)]
    pub d_gap: f64,
    /// χ² bound (2 dof) on the (α, r) difference of two segments of one wall.
    #[arg(value_parser = POSITIVE, long, default_value_t = walls::Params::default().chi2)]
    pub wall_chi2: f64,
    /// Widest gap along a wall that no beam saw through and that is drawn closed, m.
    #[arg(value_parser = NON_NEGATIVE, long, default_value_t = walls::Params::default().max_gap)]
    pub wall_gap: f64,
    /// A return within this distance of a wall's line is on the wall, m (at least three
    /// times the scatter of the wall's points is used); a robot's map wants more.
    #[arg(value_parser = POSITIVE, long, default_value_t = walls::Params::default().on_wall)]
    pub wall_band: f64,
    /// Pieces of wall shorter than this go to the clutter layer, m.
    #[arg(value_parser = NON_NEGATIVE, long, default_value_t = walls::Params::default().min_length)]
    pub clutter_length: f64,
    /// Pieces of wall whose position is known worse than this (σ normal to the wall) go to
    /// the clutter layer, m.
    #[arg(value_parser = POSITIVE, long, default_value_t = walls::Params::default().max_sigma)]
    pub clutter_sigma: f64,
    /// Unit of the stations' azimuths (clockwise from grid north, or from the local
    /// frame's y axis): degrees or gon (400 to the turn).
    #[arg(long, value_enum, default_value = "deg")]
    pub angle_unit: AngleUnit,
    /// A world (GeoJSON, as `simulate` takes and writes it) whose walls a PNG draws
    /// under the plan, to see it against the truth.
    #[arg(long, value_name = "WORLD")]
    pub truth: Option<String>,
    /// Control points (GSI or CSV, as `compare --control` takes them): a survey in its
    /// local frame is written in their frame, by the rigid fit `compare` makes.
    #[arg(long, value_name = "CONTROL")]
    pub datum: Option<String>,
}

pub fn run(ctx: &Context, args: ExportArgs) -> anyhow::Result<Outcome> {
    let path = Path::new(&args.output);
    let params = stage::export::Params {
        layers: args.layer.clone(),
        drawing: params_of(&args),
        datum: args.datum.clone(),
    };
    let format = format_of(&args, path, &params.layers)?;
    let input = Input::from_arg(&args.input);
    format
        .files(path)
        .iter()
        .fold(
            Files::new()
                .reads_input(&input)
                .reads_if(args.datum.as_ref())
                .reads_if(args.truth.as_ref()),
            |f, p| f.writes_path(p),
        )
        .check()?;
    let survey = SurveyFile::read(&input)?;
    let exported = stage::export::export(&survey, &params)?;
    if let Some(w) = &exported.left_out {
        ctx.warn(w);
    }
    if let (Some(datum), Some(control), false) = (&exported.datum, &args.datum, ctx.quiet) {
        eprintln!(
            "export: in the frame of {control}: {} points fitted, shift ({:.4}, {:.4}) m, rotation {:.5}°, s0 {}",
            datum.pairs,
            datum.tx_m,
            datum.ty_m,
            datum.rotation_deg,
            datum.s0.map_or("–".to_string(), |s| format!("{s:.2}"))
        );
    }
    let placed = &exported.placed;
    if placed.crs.is_none() && args.datum.is_none() && !ctx.quiet {
        eprintln!("export: the survey is in a local frame; coordinates are local metres");
    }
    if placed.crs.is_none() && format == Format::Shp {
        ctx.warn(&format!(
            "{}: a Shapefile cannot name a local engineering frame, so no .prj is written and a GIS will not know the coordinates' frame; a GeoPackage or a GeoJSON names it",
            args.output
        ));
    }
    stage::export::write(
        path,
        &exported,
        format,
        args.projected,
        args.truth.as_deref(),
    )?;
    if !ctx.quiet {
        let counts: Vec<String> = exported
            .layers
            .iter()
            .map(|l| format!("{} {}", l.features.len(), l.kind.name()))
            .collect();
        eprintln!(
            "export: {} features → {} ({}, {})",
            counts.join(" + "),
            args.output,
            format.name(),
            placed.frame()
        );
    }
    Ok(
        if exported.left_out.is_some() || survey.truncated.is_some() {
            Outcome::LostData
        } else {
            Outcome::Ok
        },
    )
}

/// The format `--format` names or the output's extension implies, once it is known to
/// hold the layers asked for.
fn format_of(args: &ExportArgs, path: &Path, kinds: &[LayerKind]) -> anyhow::Result<Format> {
    let format = match args.format {
        Some(f) => f,
        None => Format::from_path(path).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: unknown export format; use .geojson, .dxf, .shp, .gpkg, .csv, .g2o or .png, or --format",
                args.output
            )
        })?,
    };
    if let Some(kind) = kinds.iter().find(|k| !format.fits(**k)) {
        anyhow::bail!(
            "{}: a {} layer cannot be written as {}; CSV holds poses, points or faces, g2o poses",
            args.output,
            kind.name(),
            format.name()
        );
    }
    if kinds.len() > 1 && !matches!(format, Format::Dxf | Format::Png) {
        anyhow::bail!(
            "{}: {} layers given, and a {} file holds one; write one file per layer, or a .dxf or .png",
            args.output,
            kinds.len(),
            format.name()
        );
    }
    Ok(format)
}

/// The walls' and openings' parameters from the command line.
fn params_of(args: &ExportArgs) -> Params {
    Params {
        walls: walls::Params {
            chi2: args.wall_chi2,
            max_gap: args.wall_gap,
            on_wall: args.wall_band,
            min_length: args.clutter_length,
            max_sigma: args.clutter_sigma,
            ..walls::Params::default()
        },
        d_gap: args.d_gap,
        angle_unit: args.angle_unit,
        ..Params::default()
    }
}
