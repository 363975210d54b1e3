//! `features`: every station's jump edges, segments, corners and poles → `/features`.

use super::{Products, Stage, StageSpec};
use crate::algo::features;
use crate::error::Result;
use crate::io::mcap::{SurveyFile, topics};
use crate::model::{Features, Station};
use serde::Serialize;

/// The extractor's parameters and the range σ of scans that carry none, as provenance
/// records them.
#[derive(Debug, Clone, Serialize)]
pub struct Params {
    pub range_sigma: f64,
    #[serde(flatten)]
    pub extractor: features::Params,
}

impl Stage for Params {
    type Outcome = Vec<Features>;

    fn spec(&self) -> Result<StageSpec> {
        Ok(StageSpec::new("features", self)?.replacing(&[topics::FEATURES]))
    }

    fn run(&self, survey: &SurveyFile) -> Result<(Products, Vec<Features>)> {
        let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
        let outcome = features::extract_stations(&stations, self.range_sigma, &self.extractor);
        let mut products = Products::new();
        products.extend(topics::FEATURES, &outcome.features)?;
        if !outcome.skipped.is_empty() {
            products.dropped = outcome.skipped.len() as u64;
            products.warnings.push(format!(
                "features: stations without a scan, skipped: {}",
                outcome
                    .skipped
                    .iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        if stations.is_empty() {
            products
                .warnings
                .push(format!("features: {} has no stations", survey.source));
        }
        Ok((products, outcome.features))
    }
}

/// The line `-v` prints: stations, lines and corners.
pub fn summary(features: &[Features]) -> String {
    format!(
        "features: {} stations, {} lines, {} corners",
        features.len(),
        features.iter().map(|f| f.lines.len()).sum::<usize>(),
        features.iter().map(|f| f.corners.len()).sum::<usize>()
    )
}

/// Writes every station's features in its sensor frame as one GeoJSON FeatureCollection.
///
/// # Errors
/// When the file cannot be written.
pub fn write_geojson(path: &std::path::Path, features: &[Features]) -> Result<()> {
    let text = crate::report::features::geojson(features)?;
    crate::io::path::write_file_atomic(path, text.as_bytes())
}
