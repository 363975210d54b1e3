//! One GNSS receiver streaming NMEA 0183: every line stamped on arrival and kept raw, the
//! lines grouped into epochs (a GGA starts one, a pause ends it) and each epoch decoded
//! by [`crate::io::nmea`] — checksums checked, GST σ joined to its GGA, the date carried
//! from the last RMC/ZDA — as soon as it is complete.

use super::port::{Line, LineReader, now_ns};
use crate::io::nmea::{self, NmeaOptions};
use crate::model::{GnssFix, GnssHeading, RawLine};
use std::collections::BTreeMap;
use std::io::Read;
use std::time::{Duration, Instant};

/// A pause this long ends an epoch (receivers send an epoch's sentences back to back).
pub const EPOCH_PAUSE: Duration = Duration::from_millis(60);

/// What one epoch gave.
#[derive(Debug, Clone, Default)]
pub struct Epoch {
    pub fixes: Vec<GnssFix>,
    pub headings: Vec<GnssHeading>,
    /// Every line, stamped with its host arrival time.
    pub raw: Vec<RawLine>,
    /// Sentences dropped, by reason (`checksum`, `malformed sentence`, …).
    pub skipped: BTreeMap<String, u64>,
}

/// The receiver's reader state.
pub struct NmeaReceiver<R: Read> {
    antenna: String,
    source: String,
    reader: LineReader<R>,
    lines_read: u64,
    /// (arrival ns, line number, text) of the epoch being collected.
    pending: Vec<(u64, u64, String)>,
    /// Lines of `pending` that came before the first valid sentence: the tail of whatever
    /// was on the wire when the port opened. Kept raw, not decoded nor counted as bad.
    unsynced: usize,
    /// The last date sentence, prepended to epochs that carry none.
    last_date: Option<String>,
    /// Valid sentences seen (for `--probe` and the wrong-baud diagnosis).
    pub sentences: BTreeMap<String, u64>,
}

impl<R: Read> NmeaReceiver<R> {
    pub fn new(antenna: &str, source: &str, port: R) -> Self {
        NmeaReceiver {
            antenna: antenna.to_string(),
            source: source.to_string(),
            reader: LineReader::new(port),
            lines_read: 0,
            pending: Vec::new(),
            unsynced: 0,
            last_date: None,
            sentences: BTreeMap::new(),
        }
    }

    /// Bytes received, and how many of them were not text.
    pub fn bytes(&self) -> (u64, u64) {
        (self.reader.bytes, self.reader.binary_bytes)
    }

    /// Reads until an epoch is complete or `deadline` passes.
    ///
    /// # Errors
    /// The device went away.
    pub fn next_epoch(&mut self, deadline: Instant) -> std::io::Result<Option<Epoch>> {
        loop {
            let wait = if self.pending.is_empty() {
                deadline
            } else {
                (Instant::now() + EPOCH_PAUSE).min(deadline)
            };
            match self.reader.read_line(wait)? {
                Line::Timeout if self.pending.is_empty() => return Ok(None),
                Line::Timeout => return Ok(Some(self.finish_epoch())),
                Line::Text(t) => {
                    self.lines_read += 1;
                    let t = t.trim().to_string();
                    if t.is_empty() {
                        continue;
                    }
                    let kind = nmea::fields(&t)
                        .ok()
                        .and_then(|f| f.first().map(|a| a.get(2..).unwrap_or(a).to_string()));
                    if let Some(k) = &kind {
                        *self.sentences.entry(k.clone()).or_default() += 1;
                    } else if self.sentences.is_empty() {
                        self.unsynced += 1;
                    }
                    let starts_epoch = kind.as_deref() == Some("GGA")
                        && self.pending.iter().any(|(_, _, l)| is_type(l, "GGA"));
                    let done = starts_epoch.then(|| self.finish_epoch());
                    if matches!(kind.as_deref(), Some("RMC" | "ZDA")) {
                        self.last_date = Some(t.clone());
                    }
                    self.pending.push((now_ns(), self.lines_read, t));
                    if done.is_some() {
                        return Ok(done);
                    }
                }
            }
        }
    }

    fn finish_epoch(&mut self) -> Epoch {
        let lines = std::mem::take(&mut self.pending);
        let unsynced = std::mem::take(&mut self.unsynced).min(lines.len());
        let has_date = lines
            .iter()
            .any(|(_, _, l)| is_type(l, "RMC") || is_type(l, "ZDA"));
        let mut text = String::new();
        if let (false, Some(d)) = (has_date, &self.last_date) {
            text.push_str(d);
            text.push('\n');
        }
        for (_, _, l) in &lines[unsynced..] {
            text.push_str(l);
            text.push('\n');
        }
        let options = NmeaOptions {
            antenna: self.antenna.clone(),
            lenient: true,
        };
        let mut epoch = Epoch::default();
        match nmea::read(&self.source, crate::io::text::numbered(&text), &options) {
            Ok(log) => {
                epoch.fixes = log.fixes;
                epoch.headings = log.headings;
                epoch.skipped = log.skipped;
            }
            // Lenient reading fails only on file-level problems; count them as the epoch's.
            Err(e) => {
                epoch.skipped.insert(e.to_string(), lines.len() as u64);
            }
        }
        epoch.raw = lines
            .into_iter()
            .map(|(stamp_ns, line, text)| RawLine {
                stamp_ns,
                source: self.source.as_str().into(),
                line,
                text,
            })
            .collect();
        epoch
    }
}

fn is_type(line: &str, kind: &str) -> bool {
    line.get(3..6) == Some(kind)
}
