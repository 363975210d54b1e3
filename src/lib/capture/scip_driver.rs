//! The SCIP 2.0 driver of a Hokuyo-type laser scanner: switch to SCIP 2.0, identify (VV,
//! PP, II), laser on (BM), single (GD) or continuous (MD) scans, QT on exit. Replies are
//! decoded by [`crate::io::scip`], which checks the checksum of every line; a bad line
//! drops its reply and is counted, a sensor status code becomes a sentence that says what
//! the scanner reported.

use super::port::{Line, LineReader, now_ns};
use crate::error::{Error, Result};
use crate::io::scip::{self, Geometry, ScipOptions, VersionInfo};
use crate::model::Scan;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// How to scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ScanMode {
    /// One `GD` scan per request: scans only while the trolley rests.
    Gd,
    /// Continuous `MD` scans, cut into stations by time.
    Md,
}

/// One reply as it came over the wire.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Reply {
    /// Host time of the reply's first byte line, ns since 1970.
    pub arrival_ns: u64,
    pub lines: Vec<String>,
}

impl Reply {
    /// The status of the reply (second line without its checksum).
    pub fn status(&self) -> &str {
        self.lines.get(1).map_or("", |s| s.get(..2).unwrap_or(s))
    }
}

/// A decoded scan and the wire text it came from.
#[derive(Debug, Clone)]
pub enum ScanResult {
    /// The scan, stamped with the sensor's 24-bit counter (ms) for the clock mapping.
    Scan {
        scan: Scan,
        sensor_ms: u32,
        reply: Reply,
    },
    /// A reply dropped: a bad checksum or form (counted by reason).
    Bad { reason: String, reply: Reply },
    /// A sensor status other than data (an `MD` acknowledgement is not reported).
    Status { message: String, reply: Reply },
}

/// What a sensor status code means (SCIP 2.0 specification, Hokuyo 2006–2012).
pub fn status_message(command: &str, status: &str) -> String {
    let meaning = match (command, status) {
        (_, "00") => "command accepted",
        (_, "0E") | (_, "0e") => "command not defined (not a SCIP 2.0 sensor?)",
        ("BM", "01") => "the laser cannot be switched on: laser malfunction",
        ("BM", "02") => "the laser was already on",
        ("MD" | "GD" | "MS" | "GS", "01") => "start step is not a number",
        ("MD" | "GD" | "MS" | "GS", "02") => "end step is not a number",
        ("MD" | "GD" | "MS" | "GS", "03") => "cluster count is not a number",
        ("MD" | "GD" | "MS" | "GS", "04") => "end step out of range",
        ("MD" | "GD" | "MS" | "GS", "05") => "end step smaller than start step",
        ("MD" | "MS", "06") => "scan interval is not a number",
        ("MD" | "MS", "07") => "number of scans is not a number",
        (_, "10") => "the laser is off: switch it on with BM first",
        (_, "98") => "resuming after a laser malfunction was cleared",
        (_, s) if ("21".."50").contains(&s) => {
            "processing stopped to verify an error (the sensor checks itself)"
        }
        (_, s) if ("50".."98").contains(&s) => {
            "hardware trouble (motor speed, laser or optics): power-cycle, then call service"
        }
        _ => "unknown status",
    };
    format!("{command} status {status}: {meaning}")
}

/// A SCIP 2.0 scanner on an open port.
pub struct ScipDriver<P: Read + Write> {
    name: String,
    reader: LineReader<P>,
    pub version: VersionInfo,
    pub geometry: Geometry,
    /// The `II` reply's fields (state, motor speed, sensor time).
    pub state: BTreeMap<String, String>,
    frame_id: String,
    /// Replies of the identification (for the raw channel).
    pub setup_replies: Vec<Reply>,
}

/// How long a command may take to be answered.
const REPLY_TIMEOUT: Duration = Duration::from_millis(1500);

impl<P: Read + Write> ScipDriver<P> {
    /// Switches to SCIP 2.0, identifies the sensor and switches the laser on.
    ///
    /// # Errors
    /// No SCIP reply (with a hint at the baud rate when bytes came but no text), a reply
    /// that fails its checksum, a status the sensor reports as an error.
    pub fn start(name: &str, port: P, baud: u32, frame_id: &str) -> Result<Self> {
        let mut d = ScipDriver {
            name: name.to_string(),
            reader: LineReader::new(port),
            version: VersionInfo::default(),
            geometry: Geometry::default(),
            state: BTreeMap::new(),
            frame_id: frame_id.to_string(),
            setup_replies: Vec::new(),
        };
        // A previous session may have left MD running: stop it and drop what is in flight.
        d.send("QT")?;
        d.drain(Duration::from_millis(100))?;
        let r = d.command("SCIP2.0").map_err(|e| match e {
            Error::File { message, .. } if message.starts_with("no reply") => {
                let (bytes, binary) = (d.reader.bytes, d.reader.binary_bytes);
                let hint = if bytes > 0 && binary * 4 >= bytes {
                    format!(
                        "{bytes} bytes came but not as SCIP text: wrong baud rate? ({baud} set; \
                         URG/UTM scanners use 115200 on USB, 19200 on RS-232)"
                    )
                } else if bytes > 0 {
                    format!("{bytes} bytes came but no SCIP 2.0 reply: is it a laser scanner? try --probe")
                } else {
                    format!("nothing came at {baud} baud: is it a SCIP 2.0 scanner, and powered?")
                };
                Error::file(name, format!("no reply to SCIP2.0 within 1.5 s: {hint}"))
            }
            e => e,
        })?;
        d.setup_replies.push(r);
        let vv = d.command("VV")?;
        let pp = d.command("PP")?;
        let ii = d.command("II")?;
        let log = d.decode(&[&vv, &pp])?;
        d.version = log.version.unwrap_or_default();
        d.geometry = log
            .geometry
            .ok_or_else(|| Error::file(name, "the PP reply gave no geometry"))?;
        d.state = fields(&ii);
        d.setup_replies.extend([vv, pp, ii]);
        let bm = d.command("BM")?;
        if !matches!(bm.status(), "00" | "02") {
            return Err(Error::file(name, status_message("BM", bm.status())));
        }
        d.setup_replies.push(bm);
        Ok(d)
    }

    fn send(&mut self, cmd: &str) -> Result<()> {
        let port = self.reader.get_mut();
        port.write_all(format!("{cmd}\n").as_bytes())
            .and_then(|()| port.flush())
            .map_err(|e| Error::io(&self.name, e))
    }

    fn drain(&mut self, quiet: Duration) -> Result<()> {
        let end = Instant::now() + quiet;
        while let Line::Text(_) = self
            .reader
            .read_line(end)
            .map_err(|e| Error::io(&self.name, e))?
        {}
        self.reader.clear();
        Ok(())
    }

    /// Reads one reply: lines up to the blank line that ends it.
    ///
    /// # Errors
    /// The device went away; `Ok(None)` when nothing complete came before `deadline`.
    pub fn read_reply(&mut self, deadline: Instant) -> Result<Option<Reply>> {
        let mut reply = Reply::default();
        loop {
            match self
                .reader
                .read_line(deadline)
                .map_err(|e| Error::io(&self.name, e))?
            {
                Line::Timeout => return Ok(None),
                Line::Text(t) if t.is_empty() => {
                    if !reply.lines.is_empty() {
                        return Ok(Some(reply));
                    }
                }
                Line::Text(t) => {
                    if reply.lines.is_empty() {
                        reply.arrival_ns = now_ns();
                    }
                    reply.lines.push(t);
                }
            }
        }
    }

    /// Sends a command and returns its reply (the first one echoing it).
    fn command(&mut self, cmd: &str) -> Result<Reply> {
        self.send(cmd)?;
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            match self.read_reply(deadline)? {
                None => return Err(Error::file(&self.name, format!("no reply to {cmd}"))),
                Some(r) if r.lines[0].starts_with(cmd) => return Ok(r),
                Some(_) => {}
            }
        }
    }

    fn decode(&self, replies: &[&Reply]) -> Result<scip::ScipLog> {
        let mut text = String::new();
        for r in replies {
            for l in &r.lines {
                text.push_str(l);
                text.push('\n');
            }
            text.push('\n');
        }
        scip::read(
            &self.name,
            crate::io::text::numbered(&text),
            &ScipOptions {
                lenient: true,
                frame_id: self.frame_id.clone(),
                geometry: Some(self.geometry.clone()),
            },
        )
    }

    /// The scan command over the whole field of view.
    fn scan_command(&self, mode: ScanMode, cluster: u32, skip: u32) -> String {
        let (a, b) = (self.geometry.amin, self.geometry.amax);
        match mode {
            ScanMode::Gd => format!("GD{a:04}{b:04}{cluster:02}"),
            ScanMode::Md => format!("MD{a:04}{b:04}{cluster:02}{}00", skip.min(9)),
        }
    }

    /// Requests one `GD` scan.
    ///
    /// # Errors
    /// The device went away.
    pub fn single(&mut self, cluster: u32) -> Result<Option<ScanResult>> {
        let cmd = self.scan_command(ScanMode::Gd, cluster, 0);
        self.send(&cmd)?;
        let deadline = Instant::now() + REPLY_TIMEOUT;
        match self.read_reply(deadline)? {
            Some(r) => self.classify(r).map(Some),
            None => Ok(None),
        }
    }

    /// Starts continuous `MD` scans; read them with [`Self::next`].
    ///
    /// # Errors
    /// The device went away.
    pub fn start_continuous(&mut self, cluster: u32, skip: u32) -> Result<()> {
        let cmd = self.scan_command(ScanMode::Md, cluster, skip);
        self.send(&cmd)
    }

    /// The next reply of a continuous scan, `None` before `deadline`.
    ///
    /// # Errors
    /// The device went away.
    pub fn next(&mut self, deadline: Instant) -> Result<Option<ScanResult>> {
        loop {
            let Some(r) = self.read_reply(deadline)? else {
                return Ok(None);
            };
            // `MD` acknowledges with `00` and no data before the stream starts.
            if r.lines.len() == 2 && r.status() == "00" {
                continue;
            }
            return self.classify(r).map(Some);
        }
    }

    fn classify(&self, reply: Reply) -> Result<ScanResult> {
        let log = self.decode(&[&reply])?;
        if let Some((reason, _)) = log.skipped.iter().next() {
            return Ok(ScanResult::Bad {
                reason: reason.clone(),
                reply,
            });
        }
        if let Some(s) = log.scans.into_iter().next() {
            return Ok(ScanResult::Scan {
                sensor_ms: s.timestamp_ms,
                scan: s.scan,
                reply,
            });
        }
        let cmd = reply.lines[0].get(..2).unwrap_or_default().to_string();
        Ok(ScanResult::Status {
            message: status_message(&cmd, reply.status()),
            reply,
        })
    }

    /// Stops scanning and switches the laser off (`QT`), returning its reply; a gone
    /// device is not an error here.
    pub fn quit(&mut self) -> Option<Reply> {
        self.send("QT").ok()?;
        let deadline = Instant::now() + Duration::from_millis(300);
        // Scans of a running `MD` may still be in flight before the reply.
        while let Ok(Some(r)) = self.read_reply(deadline) {
            if r.lines[0] == "QT" {
                return Some(r);
            }
        }
        None
    }
}

/// `KEY:value` fields of a VV/PP/II reply (checksums were checked by the decoder for
/// VV/PP; II is informational).
fn fields(r: &Reply) -> BTreeMap<String, String> {
    r.lines
        .iter()
        .skip(2)
        .filter_map(|l| {
            let (data, _) = l.rsplit_once(';')?;
            let (k, v) = data.split_once(':')?;
            Some((k.to_string(), v.to_string()))
        })
        .collect()
}
