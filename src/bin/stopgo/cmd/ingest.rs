//! `stopgo ingest`: raw logs from the field → one survey file, cut into stations.

use super::{check_binary_output, finish};
use crate::Outcome;
use crate::cli::{Context, POSITIVE};
use anyhow::Context as _;
use clap::Args;
use std::collections::BTreeMap;
use std::path::Path;
use stopgo::algo::ingest::{self, StationMode};
use stopgo::io::logs::OdometrySource;
use stopgo::io::path::same_file;
use stopgo::io::{Files, Input, Output};
use stopgo::stage::ingest::Params;
use stopgo::stage::write_new;

#[derive(Args)]
#[command(
    after_help = "Formats are detected from content: CARMEN (.clf/.log, gzipped too), \
    Hokuyo SCIP 2.0 captures, NMEA 0183, Leica GSI-8/16, CSV control points, CSV scans \
    (time,start_angle,angle_step,range_0,… or time,angle,range) and fixes \
    (time,latitude,longitude,height,quality[,sigma_e,sigma_n,sigma_u]), ROS 1 bags \
    (LaserScan, NavSatFix, Odometry, /tf), and survey MCAP recordings from `stopgo capture`.\n\n\
Examples:\n  \
    stopgo ingest raw/laser.scip raw/gnss-scanner.nmea raw/gnss-target.nmea -o survey.mcap\n  \
    stopgo ingest --stations per-scan intel.log.gz -o intel.mcap\n  \
    stopgo ingest --gnss rover=rx1.txt laser.clf rx1.txt | stopgo info -"
)]
pub struct IngestArgs {
    /// Raw log files (`-` for one on stdin).
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Output survey (`-` for stdout).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// Force the format of every text input.
    #[arg(long, value_parser = ["carmen", "scip", "nmea", "gsi", "csv", "csv-scans", "csv-fixes"])]
    pub format: Option<String>,
    /// How to cut stations: auto, per-scan, markers, gap=SECONDS.
    #[arg(long, default_value = "auto")]
    pub stations: StationMode,
    /// Name the antenna of an NMEA file: NAME=FILE (repeatable).
    #[arg(long = "gnss", value_name = "NAME=FILE")]
    pub gnss: Vec<String>,
    /// Which odometry to read: `auto` (the poses logged with the scans, FLASER or
    /// ROBOTLASER1, where they move, else the odometry stream: ODOM lines, ROS odometry),
    /// `scans`, `stream`, or `none` (register from the scans alone).
    #[arg(long, value_enum, default_value_t = OdometrySource::Auto)]
    pub odometry: OdometrySource,
    /// The same as `--odometry none`.
    #[arg(long, conflicts_with = "odometry")]
    pub ignore_odometry: bool,
    /// Range σ of the scanner for rest detection, m.
    #[arg(value_parser = POSITIVE, long, default_value_t = 0.03)]
    pub range_sigma: f64,
    /// Skip malformed records instead of stopping; count them and exit 3.
    #[arg(long)]
    pub lenient: bool,
    /// The CRS the survey will be georeferenced in (recorded in its metadata).
    #[arg(long)]
    pub crs: Option<String>,
}

pub fn run(ctx: &Context, a: IngestArgs) -> anyhow::Result<Outcome> {
    let output = Output::from_arg(&a.output);
    check_binary_output(&output)?;
    let (inputs, antennas) = inputs_and_antennas(&a)?;
    inputs
        .iter()
        .map(|i| Input::from_arg(i))
        .fold(Files::new().writes(&output), |f, i| f.reads_input(&i))
        .check()?;
    let params = Params {
        stations: a.stations.clone(),
        format: a.format.clone(),
        gnss: a.gnss.clone(),
        odometry: if a.ignore_odometry {
            OdometrySource::None
        } else {
            a.odometry
        },
        lenient: a.lenient,
        cut: ingest::Params {
            range_sigma: a.range_sigma,
            ..Default::default()
        },
        crs: a.crs.clone(),
        antennas,
    };
    let bar = ctx.bar(inputs.len() as u64, "reading");
    let inputs: Vec<(String, Vec<u8>)> = inputs
        .iter()
        .map(|i| {
            let input = Input::from_arg(i);
            bar.inc(1);
            Ok((input.name(), input.read_all()?))
        })
        .collect::<stopgo::Result<_>>()?;
    bar.finish_and_clear();
    let (products, ingested) = params.run(&inputs)?;
    for (file, what) in &ingested.files {
        ctx.info(&format!("{file}: {what}"));
    }
    let mut report = write_new(&output, &params.spec(a.inputs.clone())?, products)?;
    report.input_truncated = ingested.truncated;
    ctx.info(&format!(
        "{} stations from {} scans → {output}",
        ingested.stations, ingested.scans
    ));
    Ok(finish(ctx, &report))
}

/// The files to read and the antenna each `--gnss NAME=FILE` names, by input.
fn inputs_and_antennas(a: &IngestArgs) -> anyhow::Result<(Vec<String>, BTreeMap<String, String>)> {
    // A `--gnss NAME=FILE` whose file is not among the inputs is read as one more input:
    // naming a file to read is the user's intent, and skipping it would lose its fixes.
    let mut inputs = a.inputs.clone();
    let mut antennas = BTreeMap::new();
    for g in &a.gnss {
        let (name, file) = g
            .split_once('=')
            .with_context(|| format!("--gnss {g}: expected NAME=FILE"))?;
        let given = inputs
            .iter()
            .find(|i| *i != "-" && same_file(Path::new(i), Path::new(file)))
            .cloned();
        let input = given.unwrap_or_else(|| {
            inputs.push(file.to_string());
            file.to_string()
        });
        antennas.insert(input, name.to_string());
    }
    Ok((inputs, antennas))
}
