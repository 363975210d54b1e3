//! A folder of raw logs read into one recording: every scan, fix, heading, odometry
//! reading and ground-truth point, whatever format each file is in.

use super::detect::{Format, detect};
use super::mcap::{ChannelInfo, Record, SurveyFile, topics};
use super::text::{Recovery, TextFile};
use super::{carmen, csv, gsi, nmea, ros, rosbag, scip};
use crate::error::{Error, Result};
use crate::model::{
    ControlPoint, FixQuality, GnssFix, GnssHeading, Odometry, RawLine, Scan, Station,
};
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
    /// Which odometry to read.
    pub odometry: OdometrySource,
}

/// Where the odometry comes from: a CARMEN log carries it twice, as the pose logged with
/// each scan (`FLASER`, `ROBOTLASER1`) and as the `ODOM` stream; a pose-corrected log has
/// the corrected pose in the first and the raw odometry in the second.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum OdometrySource {
    /// The poses logged with the scans where they are not all zero, else the odometry
    /// stream (ODOM lines, ROS odometry).
    #[default]
    Auto,
    /// The poses logged with the scans.
    Scans,
    /// The odometry stream.
    Stream,
    /// None: registration from the scans alone.
    None,
}

/// What the logs held, merged and in time order.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub scans: Vec<Scan>,
    pub odometry: Vec<Odometry>,
    pub fixes: BTreeMap<String, Vec<GnssFix>>,
    pub headings: BTreeMap<String, Vec<GnssHeading>>,
    /// (topic, lines) per file: NMEA text kept beside its decode.
    pub raw: Vec<(String, Vec<RawLine>)>,
    pub control: Vec<ControlPoint>,
    /// Station markers from a `capture` recording.
    pub markers: Vec<Station>,
    /// Where the odometry came from, per file that gave some: `FILE: scan records`, …
    pub odometry_sources: Vec<String>,
    /// Per file: its format and what it gave.
    pub files: Vec<(String, String)>,
    /// Records skipped in lenient mode: (file, reason) → count.
    pub skipped: BTreeMap<(String, String), u64>,
    pub warnings: Vec<String>,
    /// Some input was cut short (its data before the cut is kept): exit code 3.
    pub truncated: bool,
}

impl Recording {
    /// Records read: scans, odometry, fixes, headings, control points and markers.
    fn records(&self) -> usize {
        self.scans.len()
            + self.odometry.len()
            + self.fixes.values().map(Vec::len).sum::<usize>()
            + self.headings.values().map(Vec::len).sum::<usize>()
            + self.control.len()
            + self.markers.len()
    }

    /// Number of skipped records.
    pub fn dropped(&self) -> u64 {
        self.skipped.values().sum()
    }
}

/// The antenna of an NMEA or CSV fix file: `--gnss NAME=FILE`, else `gnss-NAME.*`, else `gnss`.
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
        let before = rec.records();
        read_file(&mut rec, name, bytes, options)?;
        if rec.records() == before {
            if options.format.is_some() {
                return Err(Error::file(
                    name,
                    "read in the format --format names, it gave no scans, fixes, headings, \
                     odometry or control points; is it in another format?",
                ));
            }
            rec.warnings.push(format!(
                "{name}: gave no scans, fixes, headings, odometry or control points"
            ));
            *rec.skipped
                .entry((name.clone(), "files that gave nothing".into()))
                .or_default() += 1;
        }
    }
    rec.scans.sort_by_key(|s| s.stamp_ns);
    rec.odometry.sort_by_key(|o| o.stamp_ns);
    for f in rec.fixes.values_mut() {
        f.sort_by_key(|x| x.stamp_ns);
    }
    Ok(rec)
}

/// Reads one input into `rec`.
fn read_file(rec: &mut Recording, name: &String, bytes: &[u8], options: &LogOptions) -> Result<()> {
    if bytes.starts_with(b"\x89MCAP") {
        return read_mcap(rec, name, bytes, options);
    }
    if bytes.starts_with(rosbag::MAGIC) {
        return read_bag(rec, name, bytes, options);
    }
    let text = read_text(rec, name, bytes, options)?;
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
        Format::Carmen => read_carmen(rec, name, &text, options)?,
        Format::Scip => read_scip(rec, name, &text, options)?,
        Format::Nmea => read_nmea(rec, name, &text, options)?,
        Format::Gsi => {
            let blocks = recovering(rec, name, options, |r| gsi::read(r, text.lines()))?;
            let points = gsi::to_control_points(&blocks);
            let n = points.len();
            rec.control.extend(points);
            format!("GSI: {n} control points")
        }
        Format::CsvPoints => {
            let points = recovering(rec, name, options, |r| {
                csv::read_control_points(r, text.lines())
            })?;
            let n = points.len();
            rec.control.extend(points);
            format!("CSV: {n} control points")
        }
        Format::CsvScans => {
            let scans = recovering(rec, name, options, |r| {
                csv::read_scans(r, text.lines(), "laser")
            })?;
            let n = scans.len();
            rec.scans.extend(scans);
            format!("CSV: {n} scans")
        }
        Format::CsvFixes => {
            let antenna = antenna_name(name, options);
            let fixes = recovering(rec, name, options, |r| {
                csv::read_fixes(r, text.lines(), &antenna)
            })?;
            let summary = format!("CSV ({antenna}): {} fixes", fixes.len());
            rec.fixes.entry(antenna).or_default().extend(fixes);
            summary
        }
        Format::GeoJson => {
            return Err(Error::file(
                name,
                "GeoJSON (a world or perimeter) is ground truth for `simulate` or `compare`, not a log to ingest",
            ));
        }
    };
    rec.files.push((name.clone(), summary));
    Ok(())
}

/// A text input, gunzipped; its lines that are not UTF-8 (blanked when lenient) and a
/// damaged gzip's warning go into `rec`.
fn read_text(
    rec: &mut Recording,
    name: &str,
    bytes: &[u8],
    options: &LogOptions,
) -> Result<TextFile> {
    let text = if options.lenient {
        TextFile::from_bytes_lenient(name.to_string(), bytes.to_vec())?
    } else {
        TextFile::from_bytes(name.to_string(), bytes.to_vec())?
    };
    if text.lines_not_utf8 > 0 {
        *rec.skipped
            .entry((name.to_string(), "lines that are not UTF-8 text".into()))
            .or_default() += text.lines_not_utf8;
    }
    if let Some(w) = &text.warning {
        rec.warnings.push(w.clone());
        rec.truncated = true;
    }
    Ok(text)
}

/// Runs a reader of records that recovers from bad ones when lenient, counting what it
/// skipped.
fn recovering<T>(
    rec: &mut Recording,
    name: &str,
    options: &LogOptions,
    read: impl FnOnce(&mut Recovery) -> Result<T>,
) -> Result<T> {
    let mut recovery = Recovery::new(name, options.lenient);
    let read = read(&mut recovery)?;
    count_skipped(rec, name, &recovery.skipped);
    Ok(read)
}

/// A CARMEN log's scans and the odometry chosen by `options.odometry`; its summary line.
fn read_carmen(
    rec: &mut Recording,
    name: &str,
    text: &TextFile,
    options: &LogOptions,
) -> Result<String> {
    let log = carmen::read(
        name,
        text.lines(),
        &carmen::CarmenOptions {
            lenient: options.lenient,
            ..Default::default()
        },
    )?;
    count_skipped(rec, name, &log.skipped);
    // FLASER and ROBOTLASER1 carry the robot's pose at each scan.
    let with_scans: Vec<Odometry> = log
        .scans
        .iter()
        .map(|s| Odometry {
            stamp_ns: s.scan.stamp_ns,
            x: s.robot_pose[0],
            y: s.robot_pose[1],
            theta: s.robot_pose[2],
        })
        .collect();
    let messages: std::collections::BTreeSet<&str> =
        log.scans.iter().map(|s| s.message.as_str()).collect();
    let scans_label = format!(
        "the poses of the {} records",
        messages.into_iter().collect::<Vec<_>>().join(", ")
    );
    let source = match options.odometry {
        OdometrySource::Auto if moves(&with_scans) => OdometrySource::Scans,
        OdometrySource::Auto => OdometrySource::Stream,
        other => other,
    };
    match source {
        OdometrySource::Scans => {
            add_odometry(rec, name, &scans_label, with_scans);
        }
        OdometrySource::Stream => {
            add_odometry(rec, name, "the ODOM lines", log.odometry.clone());
        }
        _ => {}
    }
    let n = log.scans.len();
    rec.scans.extend(log.scans.into_iter().map(|s| s.scan));
    Ok(format!(
        "CARMEN: {n} scans, {} odometry readings",
        log.odometry.len()
    ))
}

/// A SCIP 2.0 log's scans, its sensor errors as warnings; its summary line.
fn read_scip(
    rec: &mut Recording,
    name: &str,
    text: &TextFile,
    options: &LogOptions,
) -> Result<String> {
    let log = scip::read(
        name,
        text.lines(),
        &scip::ScipOptions {
            lenient: options.lenient,
            ..Default::default()
        },
    )?;
    count_skipped(rec, name, &log.skipped);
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
    Ok(format!("SCIP 2.0: {n} scans"))
}

/// An NMEA log's fixes and headings under its antenna's name, and its raw sentences; its
/// summary line.
fn read_nmea(
    rec: &mut Recording,
    name: &str,
    text: &TextFile,
    options: &LogOptions,
) -> Result<String> {
    let antenna = antenna_name(name, options);
    let log = nmea::read(
        name,
        text.lines(),
        &nmea::NmeaOptions {
            antenna: antenna.clone(),
            lenient: options.lenient,
        },
    )?;
    count_skipped(rec, name, &log.skipped);
    let source = Path::new(name)
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| name.to_string());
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
    rec.raw.push((topic, log.raw));
    Ok(summary)
}

/// Whether odometry readings ever leave the origin (a hand-pushed trolley logs zeros).
fn moves(odometry: &[Odometry]) -> bool {
    odometry
        .iter()
        .any(|o| o.x != 0.0 || o.y != 0.0 || o.theta != 0.0)
}

/// One file's odometry, unless it is all zero, with where it came from.
fn add_odometry(rec: &mut Recording, file: &str, source: &str, odometry: Vec<Odometry>) {
    if moves(&odometry) {
        rec.odometry_sources
            .push(format!("{file}: {} readings, {source}", odometry.len()));
        rec.odometry.extend(odometry);
    }
}

/// A log's odometry stream, unless `--odometry` asked for none (or for the scan records'
/// poses, which a stream does not have).
fn add_stream(rec: &mut Recording, file: &str, odometry: Vec<Odometry>, options: &LogOptions) {
    if matches!(
        options.odometry,
        OdometrySource::Auto | OdometrySource::Stream
    ) {
        add_odometry(rec, file, "the odometry messages", odometry);
    }
}

/// A ROS 1 bag: scans, fixes (antenna = the fix's frame), odometry.
fn read_bag(rec: &mut Recording, name: &str, bytes: &[u8], options: &LogOptions) -> Result<()> {
    let bag = rosbag::read(name, bytes, options.lenient)?;
    if let Some(t) = &bag.truncated {
        rec.warnings.push(format!("{name}: {t}"));
        rec.truncated = true;
    }
    count_skipped(rec, name, &bag.skipped);
    let mut summary = format!(
        "ROS bag: {} scans, {} fixes, {} odometry readings",
        bag.scans.len(),
        bag.fixes.len(),
        bag.odometry.len()
    );
    for (topic, n) in &bag.ignored {
        summary.push_str(&format!("; {topic}: {n} messages not decoded"));
    }
    for (reason, n) in &bag.dropped {
        summary.push_str(&format!("; {n} {reason}"));
    }
    rec.scans.extend(bag.scans);
    for f in bag.fixes {
        rec.fixes.entry(f.antenna.clone()).or_default().push(f);
    }
    add_stream(rec, name, bag.odometry, options);
    rec.files.push((name.to_string(), summary));
    Ok(())
}

/// Which channels of an MCAP we read, by message encoding and schema name.
#[derive(Debug, Clone, Copy)]
enum McapChannel {
    /// ROS 2: `sensor_msgs/msg/LaserScan`, `…/NavSatFix`, `nav_msgs/msg/Odometry`, `/tf`.
    Cdr(ros::MessageType),
    /// `foxglove.LaserScan` in JSON (ours, or Foxglove's without our extra fields).
    Scan,
    /// `foxglove.LocationFix` in JSON (ours, or Foxglove's).
    Fix,
    Station,
    Odometry,
}

impl McapChannel {
    fn of(c: &ChannelInfo) -> Option<Self> {
        Some(
            match (c.message_encoding.as_str(), c.schema_name.as_str()) {
                ("cdr", name) => McapChannel::Cdr(ros::MessageType::from_name(name)?),
                ("json", n) if n == <Scan as Record>::SCHEMA => McapChannel::Scan,
                ("json", n) if n == <GnssFix as Record>::SCHEMA => McapChannel::Fix,
                ("json", n) if n == <Station as Record>::SCHEMA => McapChannel::Station,
                ("json", n) if n == <Odometry as Record>::SCHEMA => McapChannel::Odometry,
                _ => return None,
            },
        )
    }
}

/// `foxglove.LaserScan` as Foxglove writes it: no step, no valid interval; a NaN range
/// may arrive as `null`.
#[derive(serde::Deserialize)]
struct FoxgloveScan {
    #[serde(with = "crate::model::time")]
    timestamp: u64,
    frame_id: String,
    start_angle: f64,
    end_angle: f64,
    ranges: Vec<Option<f32>>,
    #[serde(default)]
    intensities: Vec<f32>,
}

impl FoxgloveScan {
    /// Evenly spread beams from start to end; valid ranges are (0, longest return].
    fn into_scan(self) -> std::result::Result<Scan, String> {
        let ranges: Vec<f32> = self
            .ranges
            .iter()
            .map(|r| r.filter(|r| r.is_finite() && *r > 0.0).unwrap_or(0.0))
            .collect();
        if !self.intensities.is_empty() && self.intensities.len() != ranges.len() {
            return Err("as many intensities as ranges".into());
        }
        let n = ranges.len();
        Ok(Scan {
            stamp_ns: self.timestamp,
            frame_id: self.frame_id,
            start_angle: self.start_angle,
            angle_step: if n > 1 {
                (self.end_angle - self.start_angle) / (n - 1) as f64
            } else {
                0.0
            },
            range_max: ranges.iter().copied().fold(0.0, f32::max),
            ranges,
            intensities: self.intensities,
            range_min: 0.0,
            range_sigma: Vec::new(),
        })
    }
}

/// `foxglove.LocationFix` as Foxglove writes it: it carries no fix quality, so it is read
/// as `single`; its covariance carries the precision.
#[derive(serde::Deserialize)]
struct FoxgloveFix {
    #[serde(with = "crate::model::time")]
    timestamp: u64,
    frame_id: String,
    latitude: f64,
    longitude: f64,
    altitude: f64,
    position_covariance: [f64; 9],
    position_covariance_type: u8,
}

/// Ours first (full fields, validated), else Foxglove's own form.
fn json_record<T: serde::de::DeserializeOwned, F: serde::de::DeserializeOwned>(
    data: &[u8],
    convert: impl Fn(F) -> std::result::Result<T, String>,
) -> std::result::Result<T, String> {
    serde_json::from_slice::<T>(data).or_else(|_| {
        serde_json::from_slice::<F>(data)
            .map_err(|e| e.to_string())
            .and_then(convert)
    })
}

/// The antenna of fixes on `topic`: `/gnss/NAME` names it, else the fix's frame.
fn antenna_of(topic: &str, frame: &str) -> String {
    match topic.strip_prefix(topics::GNSS_PREFIX) {
        Some(name) if !name.is_empty() && !name.contains('/') => name.to_string(),
        _ if !frame.is_empty() => frame.to_string(),
        _ => "gnss".to_string(),
    }
}

/// An MCAP: a `capture` recording or survey (our JSON channels), a Foxglove recording
/// (`foxglove.LaserScan` / `foxglove.LocationFix` in JSON) or a ROS 2 recording (CDR).
/// Channels of other schemas are listed as not read.
fn read_mcap(rec: &mut Recording, name: &str, bytes: &[u8], options: &LogOptions) -> Result<()> {
    let file = SurveyFile::from_bytes(name, bytes)?;
    if let Some(t) = &file.truncated {
        rec.warnings.push(format!("{name}: {t}"));
        rec.truncated = true;
    }
    if let Some(c) = file
        .channels
        .iter()
        .find(|c| c.message_encoding == "protobuf")
    {
        return Err(Error::file(
            name,
            format!(
                "channel {} is protobuf ({}), which stopgo does not read; record it as JSON \
                 or ROS 2 CDR",
                c.topic, c.schema_name
            ),
        ));
    }
    let kinds: Vec<Option<McapChannel>> = file.channels.iter().map(McapChannel::of).collect();
    let mut index = vec![0u64; file.channels.len()];
    let mut skipped = BTreeMap::new();
    let mut ignored: BTreeMap<&str, u64> = BTreeMap::new();
    let mut odometry = Vec::new();
    let (n_scans, n_markers) = (rec.scans.len(), rec.markers.len());
    for m in &file.messages {
        let channel = &file.channels[m.channel];
        let record = index[m.channel];
        index[m.channel] += 1;
        let Some(kind) = kinds[m.channel] else {
            *ignored.entry(&channel.topic).or_default() += 1;
            continue;
        };
        let decoded = decode_message(rec, kind, &channel.topic, &m.data, &mut odometry);
        if let Err(e) = decoded {
            if !options.lenient {
                return Err(Error::Record {
                    path: name.to_string(),
                    channel: channel.topic.clone(),
                    record,
                    message: format!(
                        "does not fit {} ({}): {e}",
                        channel.schema_name, channel.message_encoding
                    ),
                });
            }
            *skipped
                .entry(format!("undecodable {}", channel.schema_name))
                .or_default() += 1;
        }
    }
    // A capture's headings and raw instrument text travel on with its decode.
    for topic in file.topics_under(topics::GNSS_PREFIX) {
        if let Some(antenna) = topic[topics::GNSS_PREFIX.len()..].strip_suffix("/heading") {
            let headings: Vec<GnssHeading> = file.decode(&topic)?;
            rec.headings
                .entry(antenna.to_string())
                .or_default()
                .extend(headings);
            ignored.remove(topic.as_str());
        }
    }
    for topic in file.topics_under(topics::RAW_PREFIX) {
        let lines: Vec<RawLine> = file.decode(&topic)?;
        ignored.remove(topic.as_str());
        rec.raw.push((topic, lines));
    }
    count_skipped(rec, name, &skipped);
    let mut summary = format!(
        "MCAP: {} scans, {} odometry readings, {} markers",
        rec.scans.len() - n_scans,
        odometry.len(),
        rec.markers.len() - n_markers
    );
    add_stream(rec, name, odometry, options);
    for (topic, n) in ignored {
        summary.push_str(&format!("; {topic}: {n} messages not read"));
    }
    rec.files.push((name.to_string(), summary));
    Ok(())
}

/// One message of a channel stopgo reads, into `rec` (odometry into `odometry`, whose
/// source is chosen once the file is read); the decoder's complaint if it does not fit.
fn decode_message(
    rec: &mut Recording,
    kind: McapChannel,
    topic: &str,
    data: &[u8],
    odometry: &mut Vec<Odometry>,
) -> std::result::Result<(), String> {
    match kind {
        McapChannel::Cdr(t) => ros::Reader::cdr(data)
            .and_then(|mut r| t.decode(&mut r))
            .map(|d| match d {
                ros::Decodable::Scan(s) => rec.scans.push(s),
                ros::Decodable::Fix(Some(mut f)) => {
                    f.antenna = antenna_of(topic, &f.antenna);
                    rec.fixes.entry(f.antenna.clone()).or_default().push(f);
                }
                ros::Decodable::Fix(None) => {}
                ros::Decodable::Odometry(o) => odometry.extend(o),
            }),
        McapChannel::Scan => json_record(data, FoxgloveScan::into_scan).map(|s| rec.scans.push(s)),
        McapChannel::Fix => json_record(data, |f: FoxgloveFix| {
            Ok(GnssFix {
                stamp_ns: f.timestamp,
                antenna: f.frame_id,
                latitude: f.latitude,
                longitude: f.longitude,
                altitude: f.altitude,
                position_covariance: f.position_covariance,
                position_covariance_type: f.position_covariance_type,
                quality: FixQuality::Single,
                satellites: 0,
                hdop: None,
                sentence: String::new(),
            })
        })
        .map(|mut f: GnssFix| {
            f.antenna = antenna_of(topic, &f.antenna);
            rec.fixes.entry(f.antenna.clone()).or_default().push(f);
        }),
        McapChannel::Station => serde_json::from_slice::<Station>(data)
            .map(|s| rec.markers.push(s))
            .map_err(|e| e.to_string()),
        McapChannel::Odometry => serde_json::from_slice::<Odometry>(data)
            .map(|o| odometry.push(o))
            .map_err(|e| e.to_string()),
    }
}
