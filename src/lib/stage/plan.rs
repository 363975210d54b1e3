//! `plan`: the next stations that close the gaps of a survey so far (seed 001 §4), from
//! each placed station's scan and features.

use crate::algo::plan::{self, View};
use crate::error::{Error, Result};
use crate::io::mcap::{SurveyFile, topics};
use crate::model::Features;
use crate::model::placed::Placed;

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
