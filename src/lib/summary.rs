//! What `stopgo info` shows: a survey file's channels, stations, scans, GNSS and history.

use crate::error::Result;
use crate::io::mcap::{Provenance, Record, SurveyFile, topics};
use crate::model::{ControlPoint, FixQuality, PoseRecord, Scan, Station, time};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One channel's line in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelSummary {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: u64,
}

/// The summary of a survey file; `--json` prints it as it serialises.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub file: String,
    pub channels: Vec<ChannelSummary>,
    /// From the first to the last message, s.
    pub time_span_s: f64,
    /// Log time of the first message, s.
    pub start_s: Option<f64>,
    /// Number of stations.
    pub stations: usize,
    /// Number of scans on `/scan`.
    pub scans: usize,
    /// Sweeps fused per station, in station order.
    pub scans_per_station: Vec<u32>,
    /// Fewest and most beams in a scan.
    pub beams_per_scan: Option<[usize; 2]>,
    /// Antenna → fix quality → number of fixes.
    pub gnss: BTreeMap<String, BTreeMap<String, u64>>,
    /// `None` while the survey is in a local frame.
    pub crs: Option<String>,
    /// Where the odometry came from (set by ingest), if any was read.
    pub odometry: Option<String>,
    /// Of the adjusted stations (`/poses`): how many blocks they fall into, and how many
    /// of the datum's block hang on a single constraint.
    pub blocks: Option<usize>,
    pub uncontrolled: Option<usize>,
    pub provenance: Vec<Provenance>,
    /// Set when the file was cut short.
    pub truncated: Option<String>,
}

impl Summary {
    /// Summarises a survey file.
    ///
    /// # Errors
    /// When one of its known channels does not decode.
    pub fn of(file: &SurveyFile) -> Result<Self> {
        let counts = file.message_counts();
        let channels = file
            .channels
            .iter()
            .zip(&counts)
            .map(|(c, &n)| ChannelSummary {
                topic: c.topic.clone(),
                schema: c.schema_name.clone(),
                encoding: c.message_encoding.clone(),
                messages: n,
            })
            .collect();
        // Control points are timeless (log time 0); they do not belong in the time span.
        let timed = file
            .messages
            .iter()
            .filter(|m| file.channels[m.channel].schema_name != <ControlPoint as Record>::SCHEMA);
        let first = timed.clone().map(|m| m.log_time).min();
        let last = timed.map(|m| m.log_time).max();
        let stations: Vec<Station> = file.decode(topics::STATIONS)?;
        let scans: Vec<Scan> = file.decode(topics::SCAN)?;
        let beams = scans
            .iter()
            .chain(stations.iter().filter_map(|s| s.scan.as_ref()))
            .map(|s| s.ranges.len());
        let beams_per_scan = beams.clone().min().zip(beams.max()).map(|(a, b)| [a, b]);
        let mut gnss = BTreeMap::new();
        for (antenna, fixes) in file.gnss()? {
            let mut by_quality = BTreeMap::new();
            for q in FixQuality::ALL {
                let n = fixes.iter().filter(|f| f.quality == q).count() as u64;
                if n > 0 {
                    by_quality.insert(q.as_str().to_string(), n);
                }
            }
            gnss.insert(antenna, by_quality);
        }
        let poses: Vec<PoseRecord> = file.decode(topics::POSES)?;
        // Stations that a registration placed; a georeferenced survey has one frame.
        let (blocks, uncontrolled) = if poses.iter().any(|p| p.constraints > 0) {
            let blocks = poses
                .iter()
                .map(|p| p.block as usize + 1)
                .max()
                .unwrap_or(0);
            let datum_block = poses.iter().filter(|p| p.block == 0);
            // The datum itself is held, not controlled.
            let uncontrolled = datum_block
                .filter(|p| !p.controlled)
                .count()
                .saturating_sub(1);
            (Some(blocks), Some(uncontrolled))
        } else {
            (None, None)
        };
        Ok(Summary {
            file: file.source.clone(),
            channels,
            time_span_s: match (first, last) {
                (Some(a), Some(b)) => time::seconds(b - a),
                _ => 0.0,
            },
            start_s: first.map(time::seconds),
            stations: stations.len(),
            scans: scans.len(),
            scans_per_station: stations.iter().map(|s| s.scans_fused).collect(),
            beams_per_scan,
            gnss,
            crs: file.crs(),
            odometry: file.survey_metadata().get("odometry").cloned(),
            blocks,
            uncontrolled,
            provenance: file.provenance()?,
            truncated: file.truncated.clone(),
        })
    }

    /// Beams per scan: `1081`, or `682–726` when scans differ.
    pub fn beams_text(&self) -> Option<String> {
        self.beams_per_scan.map(|[a, b]| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}–{b}")
            }
        })
    }

    /// The summary as text, one screen, like `gdalinfo`.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "File:      {}", self.file);
        if let Some(t) = &self.truncated {
            let _ = writeln!(s, "Warning:   {t}");
        }
        let _ = writeln!(
            s,
            "CRS:       {}",
            self.crs.as_deref().unwrap_or("local (not georeferenced)")
        );
        let _ = writeln!(
            s,
            "Time:      {:.3} s from {}",
            self.time_span_s,
            self.start_s.map_or("-".into(), |t| format!("{t:.3} s"))
        );
        let _ = write!(s, "Stations:  {}", self.stations);
        if !self.scans_per_station.is_empty() {
            let min = self.scans_per_station.iter().min().unwrap_or(&0);
            let max = self.scans_per_station.iter().max().unwrap_or(&0);
            if min == max {
                let _ = write!(s, " ({min} sweeps fused each)");
            } else {
                let _ = write!(s, " ({min}–{max} sweeps fused)");
            }
        }
        s.push('\n');
        let _ = write!(s, "Scans:     {}", self.scans);
        if let Some(beams) = self.beams_text() {
            let same = matches!(self.beams_per_scan, Some([a, b]) if a == b);
            let each = if same { " each" } else { "" };
            let _ = write!(s, ", {beams} beams{each}");
        }
        s.push('\n');
        if let Some(o) = &self.odometry {
            let _ = writeln!(s, "Odometry:  {o}");
        }
        if let (Some(b), Some(u)) = (self.blocks, self.uncontrolled) {
            let _ = writeln!(
                s,
                "Network:   {b} block{}{}; {u} station{} uncontrolled (joined by a single constraint)",
                if b == 1 { "" } else { "s" },
                if b > 1 { " that share no frame" } else { "" },
                if u == 1 { "" } else { "s" }
            );
        }
        if !self.gnss.is_empty() {
            let _ = writeln!(s, "GNSS:");
            for (antenna, q) in &self.gnss {
                let _ = writeln!(s, "  {antenna:<12} {}", qualities_text(q));
            }
        }
        self.write_channels(&mut s);
        self.write_provenance(&mut s);
        s
    }

    /// The channels, one line each: topic, messages, schema and encoding.
    fn write_channels(&self, s: &mut String) {
        let _ = writeln!(s, "Channels:");
        let width = self
            .channels
            .iter()
            .map(|c| c.topic.len())
            .max()
            .unwrap_or(0);
        for c in &self.channels {
            let _ = writeln!(
                s,
                "  {:<width$}  {:>7} msgs  {} ({})",
                c.topic, c.messages, c.schema, c.encoding
            );
        }
    }

    /// The stages that made the file, one line each, their parameters cut short.
    fn write_provenance(&self, s: &mut String) {
        let _ = writeln!(s, "Provenance:");
        if self.provenance.is_empty() {
            let _ = writeln!(s, "  (none)");
        }
        for (i, p) in self.provenance.iter().enumerate() {
            // One line a stage: the full parameters are in `--json`.
            let mut params = p.parameters.to_string();
            if params.chars().count() > 60 {
                params = params.chars().take(59).collect::<String>() + "…";
            }
            let _ = writeln!(
                s,
                "  {}. {} {} <- {}  {params}",
                i + 1,
                p.stage,
                p.version,
                p.inputs.join(", ")
            );
        }
    }
}

/// An antenna's fixes by quality: `922 rtk-fixed, 3 rtk-float`.
pub fn qualities_text(qualities: &BTreeMap<String, u64>) -> String {
    qualities
        .iter()
        .map(|(k, n)| format!("{n} {k}"))
        .collect::<Vec<_>>()
        .join(", ")
}
