//! `plan`: the next stations that close the gaps of a survey so far (seed 001 §4), from
//! each placed station's scan and features.

use crate::algo::plan::explore::{Exploration, ExploreParams};
use crate::algo::plan::{self, View};
use crate::error::{Error, Result};
use crate::io::Output;
use crate::io::mcap::{SurveyFile, topics};
use crate::io::world::read_world;
use crate::model::Features;
use crate::model::grid::Thresholds;
use crate::model::placed::Placed;
use crate::report::plan::{exploration_geojson, plan_geojson, write_html, write_score_png};
use nalgebra::Point2;
use std::path::Path;

/// The maps beside the plan's GeoJSON: the score raster as a PNG, a page that shows it.
#[derive(Debug, Clone, Default)]
pub struct Maps<'a> {
    pub png: Option<&'a Path>,
    pub html: Option<&'a Path>,
}

impl Maps<'_> {
    fn write(&self, out: &plan::Outcome, thresholds: Thresholds) -> Result<()> {
        if let Some(png) = self.png {
            write_score_png(png, out, thresholds)?;
        }
        if let Some(html) = self.html {
            write_html(html, out, thresholds)?;
        }
        Ok(())
    }
}

/// The plan and the stations it could not use.
pub struct Planned {
    pub outcome: plan::Outcome,
    /// The survey's CRS, which the plan's coordinates are in.
    pub crs: Option<String>,
    /// What to warn of: stations without a pose or in another block, and placed stations
    /// without a scan or features.
    pub warnings: Vec<String>,
}

/// Plans the next stations from the last placed station of `survey`.
///
/// # Errors
/// No `/features`, no station to plan from, or a plan the parameters cannot make.
pub fn plan(survey: &SurveyFile, params: &plan::Params) -> Result<Planned> {
    let placed = survey.placed()?;
    let mut warnings: Vec<String> = placed.unplaced_warning("plan").into_iter().collect();
    if !survey.has_topic(topics::FEATURES) {
        return Err(Error::file(
            &survey.source,
            "no /features channel; run `stopgo features` before `register`",
        ));
    }
    let features: Vec<Features> = survey.decode(topics::FEATURES)?;
    let (views, unplannable) = views(&placed, &features);
    if !unplannable.is_empty() {
        warnings.push(format!(
            "plan: {} station(s) with a pose but no scan or features left out: {}",
            unplannable.len(),
            unplannable.join(", ")
        ));
    }
    let Some(last) = views.last() else {
        return Err(Error::file(
            &survey.source,
            "no station has a pose, a scan and features to plan from",
        ));
    };
    let outcome = plan::plan(&views, last.position(), params)
        .map_err(|e| Error::file(&survey.source, e.to_string()))?;
    Ok(Planned {
        outcome,
        crs: placed.crs.clone(),
        warnings,
    })
}

/// The view of each placed station that has a scan and features, and the names of those
/// that have not.
fn views<'a>(placed: &'a Placed, features: &'a [Features]) -> (Vec<View<'a>>, Vec<String>) {
    let mut unplannable = Vec::new();
    let views: Vec<View<'a>> = placed
        .pairs()
        .filter_map(|(s, p)| {
            let view = s.scan.as_ref().and_then(|scan| {
                let f = crate::model::features::of_station(features, s.id)?;
                Some(View {
                    pose: p.pose(),
                    scan,
                    features: f,
                })
            });
            if view.is_none() {
                unplannable.push(s.name.clone());
            }
            view
        })
        .collect();
    (views, unplannable)
}

impl Planned {
    /// Writes the plan as GeoJSON to `output`, and the maps asked for.
    ///
    /// # Errors
    /// When a file cannot be written.
    pub fn write(&self, output: &Output, maps: &Maps, thresholds: Thresholds) -> Result<()> {
        output.write_atomic(plan_geojson(&self.outcome, self.crs.as_deref())?.as_bytes())?;
        maps.write(&self.outcome, thresholds)
    }
}

/// A closed-loop exploration of the world in `world` from `start` (the planner's
/// validation), its visits written as GeoJSON to `output` and the last plan's maps; and
/// how long the exploration took, s.
///
/// # Errors
/// A world that does not read, an exploration the parameters cannot make, or a file
/// that cannot be written.
pub fn explore(
    world: &Path,
    start: Point2<f64>,
    params: &ExploreParams,
    output: &Output,
    maps: &Maps,
) -> Result<(Exploration, f64)> {
    let world = read_world(world, None)?;
    let t = std::time::Instant::now();
    let e = plan::explore::explore(&world, start, params)?;
    let seconds = t.elapsed().as_secs_f64();
    output.write_atomic(exploration_geojson(&e, world.crs.as_deref())?.as_bytes())?;
    maps.write(&e.last, params.plan.thresholds)?;
    Ok((e, seconds))
}
