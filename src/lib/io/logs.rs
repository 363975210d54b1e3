//! A folder of raw logs read into one recording: every scan, fix, heading, odometry
//! reading and ground-truth point, whatever format each file is in.

use super::detect::{Format, detect};
use super::mcap::{SurveyFile, topics};
use super::text::TextFile;
use super::{carmen, csv, gsi, nmea, scip};
use crate::error::{Error, Result};
use crate::model::{ControlPoint, GnssFix, GnssHeading, Odometry, RawLine, Scan, Station};
use std::collections::BTreeMap;
use std::path::Path;

/// How the logs are read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LogOptions {
    /// Force one format for every text file (else detected from content).
    pub format: Option<Format>,
    /// Antenna names by file name, from `--gnss NAME=FILE`.
    pub antennas: BTreeMap<String, String>,
    /// Skip bad records instead of stopping, and count them.
    pub lenient: bool,
    /// Treat every log as carrying no odometry.
    pub ignore_odometry: bool,
}

/// What the logs held, merged and in time order.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub scans: Vec<Scan>,
    pub odometry: Vec<Odometry>,
    pub fixes: BTreeMap<String, Vec<GnssFix>>,
    pub headings: BTreeMap<String, Vec<GnssHeading>>,
    /// (topic, line): NMEA text kept beside its decode.
    pub raw: Vec<(String, RawLine)>,
    pub control: Vec<ControlPoint>,
    /// Station markers from a `capture` recording.
    pub markers: Vec<Station>,
    /// Per file: its format and what it gave.
    pub files: Vec<(String, String)>,
    /// Records skipped in lenient mode: (file, reason) → count.
    pub skipped: BTreeMap<(String, String), u64>,
    pub warnings: Vec<String>,
}

impl Recording {
    /// Number of skipped records.
    pub fn dropped(&self) -> u64 {
        self.skipped.values().sum()
    }
}

/// The antenna of an NMEA file: `--gnss NAME=FILE`, else `gnss-NAME.*`, else `gnss`.
fn antenna_name(path: &str, options: &LogOptions) -> String {
    if let Some(n) = options.antennas.get(path) {
        return n.clone();
    }
    let file = Path::new(path)
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    file.strip_prefix("gnss-")
        .and_then(|rest| rest.split('.').next())
        .filter(|n| !n.is_empty())
        .unwrap_or("gnss")
        .to_string()
}

fn count_skipped(rec: &mut Recording, file: &str, skipped: &BTreeMap<String, u64>) {
    for (reason, n) in skipped {
        *rec.skipped
            .entry((file.to_string(), reason.clone()))
            .or_default() += n;
    }
}

/// Reads every input (name, bytes) into one recording.
///
/// # Errors
/// The first malformed record (unless lenient), an unknown format, an unusable MCAP.
pub fn read_logs(inputs: &[(String, Vec<u8>)], options: &LogOptions) -> Result<Recording> {
    let mut rec = Recording::default();
    for (name, bytes) in inputs {
        if bytes.starts_with(b"\x89MCAP") {
            read_mcap(&mut rec, name, bytes)?;
            continue;
        }
        let text = TextFile::from_bytes(name.clone(), bytes.clone())?;
        if let Some(w) = &text.warning {
            rec.warnings.push(w.clone());
        }
        let format = options
            .format
            .or_else(|| detect(&text.text))
            .ok_or_else(|| {
                Error::file(
                    name,
                    "not a format stopgo reads (CARMEN, SCIP 2.0, NMEA 0183, GSI, CSV points, \
                 GeoJSON, MCAP); give --format to force one",
                )
            })?;
        let summary = match format {
            Format::Carmen => {
                let log = carmen::read(
                    name,
                    text.lines(),
                    &carmen::CarmenOptions {
                        lenient: options.lenient,
                        ..Default::default()
                    },
                )?;
                count_skipped(&mut rec, name, &log.skipped);
                let mut odometry = log.odometry.clone();
                if odometry.is_empty() {
                    // FLASER carries the robot's odometry at each scan.
                    odometry = log
                        .scans
                        .iter()
                        .map(|s| Odometry {
                            stamp_ns: s.scan.stamp_ns,
                            x: s.robot_pose[0],
                            y: s.robot_pose[1],
                            theta: s.robot_pose[2],
                        })
                        .collect();
                }
                // All-zero poses: a hand-pushed trolley, no odometry at all.
                let has_odometry = odometry
                    .iter()
                    .any(|o| o.x != 0.0 || o.y != 0.0 || o.theta != 0.0);
                if has_odometry && !options.ignore_odometry {
                    rec.odometry.extend(odometry);
                }
                let n = log.scans.len();
                rec.scans.extend(log.scans.into_iter().map(|s| s.scan));
                format!(
                    "CARMEN: {n} scans, {} odometry readings",
                    log.odometry.len()
                )
            }
            Format::Scip => {
                let log = scip::read(
                    name,
                    text.lines(),
                    &scip::ScipOptions {
                        lenient: options.lenient,
                        ..Default::default()
                    },
                )?;
                count_skipped(&mut rec, name, &log.skipped);
                for (status, n) in &log.errors {
                    rec.warnings
                        .push(format!("{name}: {n} replies with status {status}"));
                }
                let n = log.scans.len();
                if log.scans.iter().any(|s| s.host_ns.is_none()) {
                    rec.warnings.push(format!(
                        "{name}: replies without `# host_ns=` lines carry only the scanner's own clock"
                    ));
                }
                rec.scans.extend(log.scans.into_iter().map(|s| s.scan));
                format!("SCIP 2.0: {n} scans")
            }
            Format::Nmea => {
                let antenna = antenna_name(name, options);
                let log = nmea::read(
                    name,
                    text.lines(),
                    &nmea::NmeaOptions {
                        antenna: antenna.clone(),
                        lenient: options.lenient,
                    },
                )?;
                count_skipped(&mut rec, name, &log.skipped);
                let source = Path::new(name)
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_else(|| name.clone());
                let topic = format!("{}{source}", topics::RAW_PREFIX);
                let summary = format!(
                    "NMEA ({antenna}): {} fixes, {} headings, {} unknown sentences",
                    log.fixes.len(),
                    log.headings.len(),
                    log.unknown.values().sum::<u64>()
                );
                rec.fixes
                    .entry(antenna.clone())
                    .or_default()
                    .extend(log.fixes);
                if !log.headings.is_empty() {
                    rec.headings
                        .entry(antenna)
                        .or_default()
                        .extend(log.headings);
                }
                rec.raw
                    .extend(log.raw.into_iter().map(|l| (topic.clone(), l)));
                summary
            }
            Format::Gsi => {
                let blocks = gsi::read(name, text.lines())?;
                let points = gsi::to_control_points(&blocks);
                let n = points.len();
                rec.control.extend(points);
                format!("GSI: {n} control points")
            }
            Format::CsvPoints => {
                let points = csv::read_control_points(name, text.lines())?;
                let n = points.len();
                rec.control.extend(points);
                format!("CSV: {n} control points")
            }
            Format::GeoJson => {
                return Err(Error::file(
                    name,
                    "GeoJSON (a world or perimeter) is ground truth for `simulate` or `compare`, not a log to ingest",
                ));
            }
        };
        rec.files.push((name.clone(), summary));
    }
    rec.scans.sort_by_key(|s| s.stamp_ns);
    rec.odometry.sort_by_key(|o| o.stamp_ns);
    for f in rec.fixes.values_mut() {
        f.sort_by_key(|x| x.stamp_ns);
    }
    Ok(rec)
}

/// A survey MCAP (a `capture` recording): its scans, fixes, markers and odometry.
fn read_mcap(rec: &mut Recording, name: &str, bytes: &[u8]) -> Result<()> {
    let file = SurveyFile::from_bytes(name, bytes)?;
    if let Some(t) = &file.truncated {
        rec.warnings.push(format!("{name}: {t}"));
    }
    if file
        .channels
        .iter()
        .any(|c| c.message_encoding == "cdr" || c.message_encoding == "protobuf")
    {
        return Err(Error::file(
            name,
            "ROS 2 (CDR) and protobuf MCAP channels are not read yet; convert them to \
             foxglove JSON channels first",
        ));
    }
    let scans: Vec<Scan> = file.decode(topics::SCAN)?;
    let n = scans.len();
    rec.scans.extend(scans);
    rec.markers
        .extend(file.decode::<Station>(topics::STATIONS)?);
    rec.odometry.extend(file.decode::<Odometry>(topics::ODOM)?);
    for (antenna, fixes) in file.gnss()? {
        rec.fixes.entry(antenna).or_default().extend(fixes);
    }
    // A capture's headings and raw instrument text travel on with its decode.
    for topic in file.topics_under(topics::GNSS_PREFIX) {
        if let Some(antenna) = topic[topics::GNSS_PREFIX.len()..].strip_suffix("/heading") {
            let headings: Vec<GnssHeading> = file.decode(&topic)?;
            rec.headings
                .entry(antenna.to_string())
                .or_default()
                .extend(headings);
        }
    }
    for topic in file.topics_under(topics::RAW_PREFIX) {
        let lines: Vec<RawLine> = file.decode(&topic)?;
        rec.raw
            .extend(lines.into_iter().map(|l| (topic.clone(), l)));
    }
    rec.files.push((
        name.to_string(),
        format!("MCAP: {n} scans, {} markers", rec.markers.len()),
    ));
    Ok(())
}
