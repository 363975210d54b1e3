//! `export`: the survey's layers (walls, rooms, points, stations, features, poses…) in
//! its final frame, or carried into the frame of control points, for a writer of
//! `io::export`.

use crate::algo::compare::{self, Datum, PlacedPlan, Target};
use crate::error::{Error, Result};
use crate::io::export::{self, Format, Layer, LayerKind};
use crate::io::mcap::{SurveyFile, topics};
use crate::io::{Input, gsi};
use crate::model::Features;
use crate::model::placed::Placed;
use crate::report::layers;
use std::path::Path;

/// Which layers, how walls and points are drawn, and the control points whose frame the
/// layers go into.
#[derive(Debug, Clone)]
pub struct Params {
    pub layers: Vec<LayerKind>,
    pub drawing: layers::Params,
    /// Control points (GSI or CSV): a local survey is carried into their frame.
    pub datum: Option<String>,
}

/// The layers built, the stations they place, and how they got into the control's frame.
pub struct Exported {
    pub placed: Placed,
    pub layers: Vec<Layer>,
    /// The warning about stations left out (no pose, or a block apart from the datum's).
    pub left_out: Option<String>,
    /// The rigid fit to `Params::datum`'s control points.
    pub datum: Option<Datum>,
}

/// Builds the layers of `survey`.
///
/// # Errors
/// A channel that does not decode, `/features` missing where a layer or the datum needs
/// them, or control points that give no datum.
pub fn export(survey: &SurveyFile, params: &Params) -> Result<Exported> {
    let placed = survey.placed()?;
    let left_out = placed.unplaced_warning("export");
    let features = features_for(survey, &params.layers, params.datum.is_some())?;
    let (placed, datum) = match &params.datum {
        Some(control) => {
            let datum = control_datum(&survey.source, &placed, &features, control)?;
            (placed.carried(&datum.pose()), Some(datum))
        }
        None => (placed, None),
    };
    let layers = layers::build(&params.layers, &placed, &features, &params.drawing);
    Ok(Exported {
        placed,
        layers,
        left_out,
        datum,
    })
}

/// Writes the layers to `path` as `format`; a PNG may draw the walls of a `world` (a
/// simulator's GeoJSON) under them.
///
/// # Errors
/// When the world does not read, is given for another format than PNG, or the file cannot
/// be written.
pub fn write(
    path: &Path,
    exported: &Exported,
    format: Format,
    projected: bool,
    world: Option<&str>,
) -> Result<()> {
    match (world, format) {
        (Some(world), Format::Png) => {
            let crs = exported.placed.crs.as_deref();
            let world = crate::io::world::read_world(Path::new(world), crs)?;
            let underlay: Vec<[[f64; 2]; 2]> = world
                .walls
                .iter()
                .map(|w| [[w.a.x, w.a.y], [w.b.x, w.b.y]])
                .collect();
            export::write_png(path, &exported.layers, &underlay)
        }
        (Some(_), _) => Err(Error::file(
            path.display().to_string(),
            "--truth draws under a .png only",
        )),
        (None, _) => export::write(path, &exported.layers, format, projected),
    }
}

/// The survey's `/features`, where a layer or the fit to `--datum` needs them.
fn features_for(survey: &SurveyFile, kinds: &[LayerKind], to_datum: bool) -> Result<Vec<Features>> {
    let needing = kinds.iter().find(|k| k.needs_features());
    if needing.is_none() && !to_datum {
        return Ok(Vec::new());
    }
    if !survey.has_topic(topics::FEATURES) {
        return Err(Error::file(
            &survey.source,
            format!(
                "no /features channel, which the {}; run `stopgo features` before `register`",
                match needing {
                    Some(kind) => format!("{} layer needs", kind.name()),
                    None => "fit to --datum needs".to_string(),
                }
            ),
        ));
    }
    survey.decode(topics::FEATURES)
}

/// The rigid fit `compare` makes of the plan to the control points in `control` (its
/// datum); a survey with a CRS is refused.
fn control_datum(
    source: &str,
    placed: &Placed,
    features: &[Features],
    control: &str,
) -> Result<Datum> {
    if let Some(crs) = &placed.crs {
        return Err(Error::file(
            source,
            format!(
                "export --datum: the survey is already in {crs}; --datum carries a local plan into its control's frame"
            ),
        ));
    }
    let points = gsi::read_control_file(&Input::from_arg(control))?;
    let targets: Vec<Target> = points.iter().map(Target::from_control).collect();
    let plan = PlacedPlan::new(placed, features);
    let outcome = compare::control(&targets, &plan.plan(), &compare::Params::default(), None)
        .map_err(|e| Error::file(control, format!("export --datum: {e}")))?;
    outcome
        .datum
        .ok_or_else(|| Error::file(control, "export --datum: no datum was fitted"))
}
