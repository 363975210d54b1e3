//! `ingest`: raw logs from the field → one survey, cut into stations.

use super::{Products, StageSpec};
use crate::algo::ingest::{self, StationMode};
use crate::error::Result;
use crate::io::detect::Format;
use crate::io::logs::{LogOptions, OdometrySource, Recording, read_logs};
use crate::io::mcap::topics;
use crate::model::Station;
use serde::Serialize;
use std::collections::BTreeMap;

/// How the logs are read and cut into stations; provenance records all but the CRS and
/// the antennas by file, which the arguments it records already say.
#[derive(Debug, Clone, Serialize)]
pub struct Params {
    pub stations: StationMode,
    /// The format forced on every text input, as given (`carmen`, `csv-scans`, …).
    pub format: Option<String>,
    /// The `--gnss NAME=FILE` given.
    pub gnss: Vec<String>,
    pub odometry: OdometrySource,
    pub lenient: bool,
    #[serde(rename = "params")]
    pub cut: ingest::Params,
    /// The CRS the survey will be georeferenced in.
    #[serde(skip)]
    pub crs: Option<String>,
    /// Antenna names by input.
    #[serde(skip)]
    pub antennas: BTreeMap<String, String>,
}

/// What was read, for the command to say.
pub struct Ingested {
    /// Each file and what it held.
    pub files: Vec<(String, String)>,
    pub stations: usize,
    pub scans: usize,
    /// An input ended early; what it had was kept.
    pub truncated: bool,
}

impl Params {
    /// The stage's name and parameters, with the inputs' names.
    ///
    /// # Errors
    /// When the parameters do not serialise.
    pub fn spec(&self, inputs: Vec<String>) -> Result<StageSpec> {
        Ok(StageSpec::new("ingest", self)?.inputs(inputs))
    }

    /// Reads the logs (name and bytes each), cuts the stations and returns the survey's
    /// channels.
    ///
    /// # Errors
    /// A log that does not read (unless lenient), or stations that cannot be cut.
    pub fn run(&self, inputs: &[(String, Vec<u8>)]) -> Result<(Products, Ingested)> {
        let options = LogOptions {
            format: self.format.as_deref().map(forced_format),
            antennas: self.antennas.clone(),
            lenient: self.lenient,
            odometry: self.odometry,
        };
        let rec = read_logs(inputs, &options)?;
        let first_antenna = rec.fixes.values().next().map(Vec::as_slice).unwrap_or(&[]);
        let (stations, cut_warnings) = ingest::stations_of(
            &rec.scans,
            &self.stations,
            &rec.markers,
            &rec.odometry,
            first_antenna,
            &self.cut,
        )?;
        let mut products = products_of(&rec, &stations, self.crs.as_deref())?;
        products.warnings.extend(cut_warnings);
        let ingested = Ingested {
            files: rec.files,
            stations: stations.len(),
            scans: rec.scans.len(),
            truncated: rec.truncated,
        };
        Ok((products, ingested))
    }
}

/// The format `--format` names.
fn forced_format(name: &str) -> Format {
    match name {
        "carmen" => Format::Carmen,
        "scip" => Format::Scip,
        "nmea" => Format::Nmea,
        "gsi" => Format::Gsi,
        "csv-scans" => Format::CsvScans,
        "csv-fixes" => Format::CsvFixes,
        _ => Format::CsvPoints,
    }
}

/// The recording's channels, its odometry source and CRS, and what reading it dropped.
fn products_of(rec: &Recording, stations: &[Station], crs: Option<&str>) -> Result<Products> {
    let mut products = Products::new();
    products.extend(topics::SCAN, &rec.scans)?;
    products.extend(topics::STATIONS, stations)?;
    for (antenna, fixes) in &rec.fixes {
        products.extend(&topics::gnss(antenna), fixes)?;
    }
    for (antenna, headings) in &rec.headings {
        products.extend(&topics::gnss_heading(antenna), headings)?;
    }
    products.extend(topics::ODOM, &rec.odometry)?;
    if !rec.odometry_sources.is_empty() {
        products.set_survey("odometry", rec.odometry_sources.join("; "));
    }
    products.extend(topics::CONTROL, &rec.control)?;
    for (topic, lines) in &rec.raw {
        products.extend(topic, lines)?;
    }
    if let Some(crs) = crs {
        products.set_survey("crs", crs.to_string());
    }
    products.dropped = rec.dropped();
    for ((file, reason), n) in &rec.skipped {
        products
            .warnings
            .push(format!("{file}: skipped {n} records: {reason}"));
    }
    products.warnings.extend(rec.warnings.iter().cloned());
    Ok(products)
}
