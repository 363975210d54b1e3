//! `georef`: the adjusted survey in a projected CRS from the GNSS antennas at their lever
//! arms and the dual-antenna headings → `/poses` and `/tf` in the CRS.

use super::{Products, Stage, StageSpec, write_json};
use crate::algo::georef::{self, Input, Params};
use crate::error::{Error, Result};
use crate::io::mcap::{SurveyFile, topics};
use crate::model::{
    Constraint, Features, FrameTransform, GnssFix, GnssHeading, PoseRecord, ScanCovariance, Station,
};

/// Survey-metadata key of the instruments (lever arms) as JSON.
const INSTRUMENTS_KEY: &str = "instruments";

impl Stage for Params {
    type Outcome = georef::Outcome;

    fn spec(&self) -> Result<StageSpec> {
        Ok(StageSpec::new("georef", self)?.replacing(&[topics::POSES, topics::TF]))
    }

    fn run(&self, survey: &SurveyFile) -> Result<(Products, georef::Outcome)> {
        let params = with_survey_instruments(survey, self)?;
        let data = Decoded::of(survey, self.walls)?;
        let outcome = georef::georef(&data.input(), &params)?;
        let products = products(&outcome, &params)?;
        Ok((products, outcome))
    }
}

/// The parameters with the survey's own instrument record, where none was given.
fn with_survey_instruments(survey: &SurveyFile, params: &Params) -> Result<Params> {
    let mut params = params.clone();
    if params.instruments.antennas.is_empty() {
        if let Some(text) = survey.survey_metadata().get(INSTRUMENTS_KEY) {
            params.instruments = serde_json::from_str(text).map_err(|e| {
                Error::file(
                    &survey.source,
                    format!(
                        "metadata stopgo.survey/{INSTRUMENTS_KEY} is not an instrument record: {e}"
                    ),
                )
            })?;
        }
    }
    Ok(params)
}

/// What georeferencing reads from the survey, owned; the local poses checked to be
/// `adjust`'s, not a georeferenced survey's.
struct Decoded {
    stations: Vec<Station>,
    constraints: Vec<Constraint>,
    local: Vec<PoseRecord>,
    fixes: Vec<GnssFix>,
    headings: Vec<GnssHeading>,
    scans: Vec<ScanCovariance>,
    features: Vec<Features>,
}

impl Decoded {
    /// `features`: whether the stations' features are read (for the walls).
    fn of(survey: &SurveyFile, features: bool) -> Result<Self> {
        let stations: Vec<Station> = survey.decode(topics::STATIONS)?;
        let constraints: Vec<Constraint> = survey.decode(topics::CONSTRAINTS)?;
        let local: Vec<PoseRecord> = survey.decode(topics::POSES)?;
        // `adjust` writes each block of a survey that fell apart in a frame of its own.
        if let Some(p) = local
            .iter()
            .find(|p| !crate::model::pose::is_block_frame(&p.frame_id))
        {
            return Err(Error::file(
                &survey.source,
                format!(
                    "/poses are in frame `{}`, not a local frame of `stopgo adjust` (`local`, `local-block-N`): georeference the adjusted survey, not a georeferenced one",
                    p.frame_id
                ),
            ));
        }
        let gnss = survey.gnss()?;
        let fixes: Vec<GnssFix> = gnss.into_values().flatten().collect();
        let mut headings: Vec<GnssHeading> = Vec::new();
        for t in survey.topics_under(topics::GNSS_PREFIX) {
            if t.ends_with("/heading") {
                headings.extend(survey.decode::<GnssHeading>(&t)?);
            }
        }
        // Empty for a survey registered before the scans' covariances were recorded.
        let scans: Vec<ScanCovariance> = survey.decode(topics::SCAN_COVARIANCE)?;
        let features = if features {
            survey.decode(topics::FEATURES)?
        } else {
            Vec::new()
        };
        Ok(Decoded {
            stations,
            constraints,
            local,
            fixes,
            headings,
            scans,
            features,
        })
    }

    fn input(&self) -> Input<'_> {
        Input {
            scans: &self.scans,
            stations: &self.stations,
            constraints: &self.constraints,
            local: &self.local,
            fixes: &self.fixes,
            headings: &self.headings,
            features: &self.features,
        }
    }
}

/// The georeferenced poses, their transforms at the stations' heights, the CRS and the
/// instruments used, and the warnings.
fn products(outcome: &georef::Outcome, params: &Params) -> Result<Products> {
    let mut products = Products::new();
    products.extend(topics::POSES, &outcome.poses)?;
    let tf: Vec<FrameTransform> = outcome
        .poses
        .iter()
        .zip(&outcome.heights)
        .map(|(p, h)| {
            let mut t = FrameTransform::of(p);
            t.translation.z = *h;
            t
        })
        .collect();
    products.extend(topics::TF, &tf)?;
    products.set_survey("crs", outcome.crs.clone());
    products.set_survey(
        INSTRUMENTS_KEY,
        serde_json::to_string(&params.instruments).map_err(|e| Error::library("serde_json", e))?,
    );
    products.warnings.extend(outcome.warnings.iter().cloned());
    if let Some(j) = &outcome.joint {
        products.dropped = j.rejected_count() as u64;
    }
    Ok(products)
}

/// Writes everything (means, rejected epochs, fits, residuals, statistics) as JSON.
///
/// # Errors
/// When the report cannot be built or written.
pub fn write_report(path: &str, outcome: &georef::Outcome) -> Result<()> {
    let report = crate::report::adjustment::georef_report(outcome)
        .map_err(|e| Error::library("serde_json", format!("{path}: {e}")))?;
    write_json(path, &report)
}
