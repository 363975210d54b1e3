//! `grid`: the occupancy grid of every placed station's beams, as a `/grid` channel or
//! for a raster writer.

use super::{Products, Stage, StageSpec};
use crate::algo::grid::{self, StationScan};
use crate::error::Result;
use crate::io::mcap::{SurveyFile, topics};
use crate::io::raster::{self, Values};
use crate::model::grid::Thresholds;
use crate::model::placed::Placed;
use serde::Serialize;

/// The grid's parameters and what its cells hold, as provenance records them.
#[derive(Debug, Clone, Serialize)]
pub struct Params {
    #[serde(flatten)]
    pub grid: grid::Params,
    pub values: Values,
    pub thresholds: Thresholds,
}

/// The placed stations and the grid of their beams.
pub struct Gridded {
    pub placed: Placed,
    pub outcome: grid::Outcome,
    /// The warning about stations left out (no pose, or a block apart from the datum's).
    pub left_out: Option<String>,
}

/// The grid of the beams of every station `survey` places.
///
/// # Errors
/// When the poses or stations do not decode, or the grid would be too large.
pub fn grid(survey: &SurveyFile, params: &grid::Params) -> Result<Gridded> {
    let placed = survey.placed()?;
    let left_out = placed.unplaced_warning("grid");
    let scans: Vec<StationScan<'_>> = placed
        .pairs()
        .filter_map(|(s, p)| {
            s.scan.as_ref().map(|scan| StationScan {
                pose: p.pose(),
                scan,
            })
        })
        .collect();
    let outcome = grid::build(&scans, params)?;
    Ok(Gridded {
        placed,
        outcome,
        left_out,
    })
}

impl Stage for Params {
    type Outcome = Gridded;

    fn spec(&self) -> Result<StageSpec> {
        Ok(StageSpec::new("grid", self)?.replacing(&[topics::GRID]))
    }

    fn run(&self, survey: &SurveyFile) -> Result<(Products, Gridded)> {
        let gridded = grid(survey, &self.grid)?;
        let placed = &gridded.placed;
        let stamp = placed.poses.iter().map(|p| p.stamp_ns).max().unwrap_or(0);
        let mut products = Products::new();
        products.push(
            topics::GRID,
            &raster::grid_message(&gridded.outcome.grid, placed.frame(), stamp),
        )?;
        products.dropped = placed.unplaced.len() as u64;
        Ok((products, gridded))
    }
}

impl Gridded {
    /// The line `grid` prints: the grid's size, beams and updates.
    pub fn summary(&self) -> String {
        let (o, g) = (&self.outcome, &self.outcome.grid);
        format!(
            "grid: {} × {} cells of {} m, {} beams, {} cell updates, {} cells known",
            g.width, g.height, g.resolution, o.rays, o.updates, o.known_cells
        )
    }
}
