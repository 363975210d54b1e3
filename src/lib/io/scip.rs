//! Hokuyo SCIP 2.0: captures of a URG/UTM scanner's serial replies, and the writers that
//! `simulate` uses to produce them.
//!
//! A reply is its command echo, a status line, then data lines, and ends with a blank line.
//! Every status, time stamp and data line ends in a checksum character (the 6-bit sum of
//! the line's bytes + 0x30), verified here. Values are 6-bit characters (+ 0x30), 2 per
//! value for `MS`/`GS`, 3 for `MD`/`GD`; `ME`/`GE` interleave 3-character range and
//! intensity.
//!
//! Capture files are our own convention around the sensor's bytes: lines starting with
//! `#` are comments, and `# host_ns=<u64>` just before a reply gives the host's arrival time
//! of that reply (nanoseconds since 1970), which becomes the scan's stamp; without it the
//! stamp is the sensor's 24-bit millisecond counter.
//!
//! Range codes below the sensor's minimum distance (`DMIN`; 0–19 are error codes) are no
//! return and become 0.0 m. With a cluster of k steps, a beam's bearing is the middle of
//! its k steps.

use super::text::{FieldError, Recovery, excerpt};
use crate::error::{Error, Result};
use crate::model::Scan;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::fmt::Write;

/// Longest data line of a reply (without its checksum).
const LINE_DATA: usize = 64;
/// The sensor's time stamp wraps at 24 bits of milliseconds.
pub const TIMESTAMP_MASK: u32 = 0x00FF_FFFF;

/// The scanner's geometry, from the `PP` reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Geometry {
    pub model: String,
    /// Shortest and longest valid range, mm.
    pub dmin_mm: u32,
    pub dmax_mm: u32,
    /// Steps per full turn.
    pub ares: u32,
    /// First and last measurable step.
    pub amin: u32,
    pub amax: u32,
    /// The step pointing straight ahead (the sensor's x axis).
    pub afrt: u32,
    /// Motor speed, revolutions per minute.
    pub scan_rpm: u32,
}

impl Default for Geometry {
    /// The URG-04LX, the most common SCIP 2.0 scanner.
    fn default() -> Self {
        Geometry {
            model: "URG-04LX".into(),
            dmin_mm: 20,
            dmax_mm: 5600,
            ares: 1024,
            amin: 44,
            amax: 725,
            afrt: 384,
            scan_rpm: 600,
        }
    }
}

impl Geometry {
    /// Bearing of `step`, rad, counter-clockwise from the front.
    pub fn angle_of_step(&self, step: f64) -> f64 {
        (step - f64::from(self.afrt)) * TAU / f64::from(self.ares)
    }
}

/// The sensor's identification, from the `VV` reply.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VersionInfo {
    pub vendor: String,
    pub product: String,
    pub firmware: String,
    pub protocol: String,
    pub serial: String,
}

/// One scan reply (`MD`, `MS`, `ME`, `GD`, `GS`, `GE`).
#[derive(Debug, Clone, PartialEq)]
pub struct ScanReply {
    /// Two letters: `M` or `G`, then `D`, `S` or `E`.
    pub command: String,
    pub start_step: u32,
    pub end_step: u32,
    pub cluster: u32,
    /// `M…` only: scans skipped between replies.
    pub scan_interval: u32,
    /// `M…` only: scans still to come (0 = endless).
    pub remaining: Option<u32>,
    /// `00` for `G…`, `99` for `M…` data.
    pub status: String,
    /// Sensor time, ms, 24 bits.
    pub timestamp_ms: u32,
    pub ranges_mm: Vec<u32>,
    /// `ME`/`GE` only.
    pub intensities: Vec<u32>,
}

impl ScanReply {
    /// Characters per value: 2 for `MS`/`GS`, else 3.
    fn chars(&self) -> usize {
        if self.command.ends_with('S') { 2 } else { 3 }
    }

    /// Beams a reply for this step range and cluster holds.
    pub fn beams(start: u32, end: u32, cluster: u32) -> usize {
        ((end.saturating_sub(start) + 1).div_ceil(cluster.max(1))) as usize
    }
}

/// How to read a capture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ScipOptions {
    /// Skip bad replies and count them instead of stopping at the first.
    pub lenient: bool,
    /// Frame name given to the scans.
    pub frame_id: String,
    /// Geometry to use when the capture holds no `PP` reply.
    pub geometry: Option<Geometry>,
}

impl Default for ScipOptions {
    fn default() -> Self {
        ScipOptions {
            lenient: false,
            frame_id: "laser".into(),
            geometry: None,
        }
    }
}

/// One decoded scan.
#[derive(Debug, Clone, PartialEq)]
pub struct ScipScan {
    /// Host arrival time, from the capture's `# host_ns=` comment.
    pub host_ns: Option<u64>,
    /// Sensor time, ms (24-bit counter).
    pub timestamp_ms: u32,
    /// Ranges in m (no return = 0.0), stamped with `host_ns`, else the sensor time.
    pub scan: Scan,
}

/// What a capture held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScipLog {
    /// From the `PP` reply, if the capture has one.
    pub geometry: Option<Geometry>,
    /// From the `VV` reply.
    pub version: Option<VersionInfo>,
    pub scans: Vec<ScipScan>,
    /// Replies whose status was an error, by command and status (`MD 0E`).
    pub errors: BTreeMap<String, u64>,
    /// Replies to other commands (`BM`, `QT`, …), by command.
    pub other: BTreeMap<String, u64>,
    /// Bad replies skipped in lenient mode, per reason.
    pub skipped: BTreeMap<String, u64>,
}

/// The checksum character of `data`.
pub fn checksum(data: &str) -> char {
    let sum = data.bytes().fold(0u32, |a, b| a + u32::from(b));
    char::from((sum & 0x3F) as u8 + 0x30)
}

/// `value` in `chars` 6-bit characters, most significant first.
pub fn encode(value: u32, chars: usize) -> String {
    (0..chars)
        .rev()
        .map(|i| char::from(((value >> (6 * i)) & 0x3F) as u8 + 0x30))
        .collect()
}

/// The value of 6-bit characters; `None` if one is outside `0`…`o`.
pub fn decode(s: &[u8]) -> Option<u32> {
    s.iter().try_fold(0u32, |a, &b| {
        (0x30..0x70)
            .contains(&b)
            .then(|| (a << 6) | u32::from(b - 0x30))
    })
}

fn push_checked(out: &mut String, data: &str) {
    out.push_str(data);
    out.push(checksum(data));
    out.push('\n');
}

fn push_status(out: &mut String, echo: &str, status: &str) {
    out.push_str(echo);
    out.push('\n');
    push_checked(out, status);
}

fn push_fields(out: &mut String, fields: &[(&str, String)]) {
    for (k, v) in fields {
        let data = format!("{k}:{v}");
        out.push_str(&data);
        out.push(';');
        out.push(checksum(&data));
        out.push('\n');
    }
    out.push('\n');
}

/// The `VV` reply.
pub fn format_vv(v: &VersionInfo) -> String {
    let mut out = String::new();
    push_status(&mut out, "VV", "00");
    push_fields(
        &mut out,
        &[
            ("VEND", v.vendor.clone()),
            ("PROD", v.product.clone()),
            ("FIRM", v.firmware.clone()),
            ("PROT", v.protocol.clone()),
            ("SERI", v.serial.clone()),
        ],
    );
    out
}

/// The `PP` reply.
pub fn format_pp(g: &Geometry) -> String {
    let mut out = String::new();
    push_status(&mut out, "PP", "00");
    push_fields(
        &mut out,
        &[
            ("MODL", g.model.clone()),
            ("DMIN", g.dmin_mm.to_string()),
            ("DMAX", g.dmax_mm.to_string()),
            ("ARES", g.ares.to_string()),
            ("AMIN", g.amin.to_string()),
            ("AMAX", g.amax.to_string()),
            ("AFRT", g.afrt.to_string()),
            ("SCAN", g.scan_rpm.to_string()),
        ],
    );
    out
}

fn echo_of(r: &ScanReply) -> String {
    let mut echo = format!(
        "{}{:04}{:04}{:02}",
        r.command, r.start_step, r.end_step, r.cluster
    );
    if r.command.starts_with('M') {
        let _ = write!(
            echo,
            "{}{:02}",
            r.scan_interval,
            r.remaining.unwrap_or(0).min(99)
        );
    }
    echo
}

/// A scan reply with its data in 64-character lines, each with its checksum.
pub fn format_scan_reply(r: &ScanReply) -> String {
    let chars = r.chars();
    let with_intensity = r.command.ends_with('E');
    let mut data = String::with_capacity(r.ranges_mm.len() * chars * 2);
    for (i, &v) in r.ranges_mm.iter().enumerate() {
        data.push_str(&encode(v, chars));
        if with_intensity {
            data.push_str(&encode(r.intensities.get(i).copied().unwrap_or(0), chars));
        }
    }
    let mut out = String::with_capacity(data.len() + data.len() / LINE_DATA * 2 + 64);
    push_status(&mut out, &echo_of(r), &r.status);
    push_checked(&mut out, &encode(r.timestamp_ms & TIMESTAMP_MASK, 4));
    for chunk in data.as_bytes().chunks(LINE_DATA) {
        // The encoding is ASCII, so any byte boundary is a char boundary.
        push_checked(&mut out, std::str::from_utf8(chunk).unwrap_or_default());
    }
    out.push('\n');
    out
}

/// Reads a capture: `lines` are (1-based line number, text).
pub fn read<'a>(
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    options: &ScipOptions,
) -> Result<ScipLog> {
    let mut recovery = Recovery::new(name, options.lenient);
    let mut log = ScipLog::default();
    let mut replies = Vec::new();
    let mut block: Vec<(u64, &str)> = Vec::new();
    let mut host_ns = None;
    let mut last_line = 0;
    for (line, text) in lines {
        last_line = line;
        if block.is_empty() {
            if let Some(comment) = text.strip_prefix('#') {
                host_ns = host_ns_of(comment);
                continue;
            }
        }
        if text.is_empty() {
            if !block.is_empty() {
                match parse_reply(&block, &mut log) {
                    Ok(Some(r)) => replies.push((block[0].0, host_ns, r)),
                    Ok(None) => {}
                    Err((l, reason, e)) => recovery.field(l, reason, e)?,
                }
                block.clear();
                host_ns = None;
            }
            continue;
        }
        block.push((line, text));
    }
    if !block.is_empty() {
        recovery.bad(
            last_line,
            "reply cut short",
            "a blank line ending the reply",
            "end of file",
        )?;
    }
    let geometry = log.geometry.clone().or_else(|| options.geometry.clone());
    if !replies.is_empty() && geometry.is_none() {
        return Err(Error::file(
            name,
            "no PP reply gives the scanner geometry (pass it in the options)",
        ));
    }
    if let Some(g) = geometry {
        for (line, host_ns, r) in replies {
            match to_scan(&r, &g, host_ns, &options.frame_id) {
                Ok(scan) => log.scans.push(ScipScan {
                    host_ns,
                    timestamp_ms: r.timestamp_ms,
                    scan,
                }),
                Err(e) => recovery.field(line, "inconsistent reply", e)?,
            }
        }
    }
    log.skipped = recovery.skipped;
    Ok(log)
}

fn host_ns_of(comment: &str) -> Option<u64> {
    comment.trim().strip_prefix("host_ns=")?.trim().parse().ok()
}

type ReplyError = (u64, &'static str, FieldError);

/// A data line's payload after checking its checksum.
fn checked(line: u64, text: &str) -> Result<&str, ReplyError> {
    let bad = |e| (line, "checksum", e);
    let Some((i, sum)) = text.char_indices().last() else {
        return Err(bad(FieldError::new("data and a checksum", "empty line")));
    };
    let data = &text[..i];
    let want = checksum(data);
    if sum != want {
        return Err(bad(FieldError::new(
            format!("checksum '{want}'"),
            format!("'{sum}' in {}", excerpt(text)),
        )));
    }
    Ok(data)
}

fn number(
    line: u64,
    s: &str,
    range: std::ops::Range<usize>,
    what: &str,
) -> Result<u32, ReplyError> {
    s.get(range)
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| (line, "malformed echo", FieldError::new(what, excerpt(s))))
}

/// Decodes one reply; scan data is returned, other replies go into `log`.
fn parse_reply(block: &[(u64, &str)], log: &mut ScipLog) -> Result<Option<ScanReply>, ReplyError> {
    let (echo_line, echo) = block[0];
    let cmd = echo.get(..2).unwrap_or(echo);
    let Some(&(status_line, status_text)) = block.get(1) else {
        return Err((
            echo_line,
            "reply cut short",
            FieldError::new("a status line", "the end of the reply"),
        ));
    };
    let status = checked(status_line, status_text)?;
    match cmd {
        "PP" | "VV" => {
            let kv = parameters(&block[2..])?;
            if cmd == "PP" {
                log.geometry = Some(geometry_of(&kv, echo_line)?);
            } else {
                let get = |k: &str| kv.get(k).map(|(_, v)| v.clone()).unwrap_or_default();
                log.version = Some(VersionInfo {
                    vendor: get("VEND"),
                    product: get("PROD"),
                    firmware: get("FIRM"),
                    protocol: get("PROT"),
                    serial: get("SERI"),
                });
            }
            Ok(None)
        }
        "MD" | "MS" | "ME" | "GD" | "GS" | "GE" => scan_reply(block, cmd, status, log),
        other => {
            *log.other.entry(other.to_string()).or_default() += 1;
            Ok(None)
        }
    }
}

/// The `KEY:value;checksum` lines of a PP or VV reply, by key, each with its line.
fn parameters(lines: &[(u64, &str)]) -> Result<BTreeMap<String, (u64, String)>, ReplyError> {
    let mut kv = BTreeMap::new();
    for &(l, t) in lines {
        let (data, _) = t.rsplit_once(';').ok_or_else(|| {
            (
                l,
                "malformed field",
                FieldError::new("KEY:value;checksum", excerpt(t)),
            )
        })?;
        let sum = t[data.len() + 1..].chars().next();
        if sum != Some(checksum(data)) {
            return Err((
                l,
                "checksum",
                FieldError::new(format!("checksum '{}'", checksum(data)), excerpt(t)),
            ));
        }
        let (k, v) = data.split_once(':').ok_or_else(|| {
            (
                l,
                "malformed field",
                FieldError::new("KEY:value", excerpt(t)),
            )
        })?;
        kv.insert(k.to_string(), (l, v.to_string()));
    }
    Ok(kv)
}

/// A scan reply's echo, time stamp and data; a sensor error goes into `log`, an
/// acknowledgement of an `M…` command is passed over.
fn scan_reply(
    block: &[(u64, &str)],
    cmd: &str,
    status: &str,
    log: &mut ScipLog,
) -> Result<Option<ScanReply>, ReplyError> {
    let (echo_line, echo) = block[0];
    let status_line = block[1].0;
    let is_m = cmd.starts_with('M');
    let data_status = if is_m { "99" } else { "00" };
    if status != data_status {
        // `00` on `M…` acknowledges the command; anything else is a sensor error.
        if !(is_m && status == "00" && block.len() == 2) {
            *log.errors.entry(format!("{cmd} {status}")).or_default() += 1;
        }
        return Ok(None);
    }
    let mut r = ScanReply {
        command: cmd.to_string(),
        start_step: number(echo_line, echo, 2..6, "start step")?,
        end_step: number(echo_line, echo, 6..10, "end step")?,
        cluster: number(echo_line, echo, 10..12, "cluster count")?,
        scan_interval: if is_m {
            number(echo_line, echo, 12..13, "scan interval")?
        } else {
            0
        },
        remaining: if is_m {
            Some(number(echo_line, echo, 13..15, "number of scans")?)
        } else {
            None
        },
        status: status.to_string(),
        timestamp_ms: 0,
        ranges_mm: Vec::new(),
        intensities: Vec::new(),
    };
    let Some(&(ts_line, ts_text)) = block.get(2) else {
        return Err((
            status_line,
            "reply cut short",
            FieldError::new("a time stamp line", "the end of the reply"),
        ));
    };
    let ts = checked(ts_line, ts_text)?;
    r.timestamp_ms = decode(ts.as_bytes())
        .filter(|_| ts.len() == 4)
        .ok_or_else(|| {
            (
                ts_line,
                "malformed time stamp",
                FieldError::new("4 time stamp characters", excerpt(ts_text)),
            )
        })?;
    let chars = r.chars();
    let with_intensity = cmd.ends_with('E');
    let beams = ScanReply::beams(r.start_step, r.end_step, r.cluster);
    r.ranges_mm.reserve(beams);
    let left_over = decode_beams(&mut r, &block[3..], chars, with_intensity)?;
    let last = block[block.len() - 1].0;
    if left_over > 0 || r.ranges_mm.len() != beams {
        return Err((
            last,
            "wrong beam count",
            FieldError::new(
                format!(
                    "{beams} beams for steps {}–{} by {}",
                    r.start_step, r.end_step, r.cluster
                ),
                format!("{} beams and {left_over} characters", r.ranges_mm.len()),
            ),
        ));
    }
    Ok(Some(r))
}

/// The data lines' beams appended to `r` (`chars` characters a range, as many again for
/// an intensity); the characters left over after the last whole beam.
fn decode_beams(
    r: &mut ScanReply,
    lines: &[(u64, &str)],
    chars: usize,
    with_intensity: bool,
) -> Result<usize, ReplyError> {
    let per_beam = if with_intensity { 2 * chars } else { chars };
    let mut carry: Vec<u8> = Vec::with_capacity(per_beam);
    for &(l, t) in lines {
        let data = checked(l, t)?;
        for &b in data.as_bytes() {
            carry.push(b);
            if carry.len() == per_beam {
                let v = decode(&carry[..chars]);
                let i = if with_intensity {
                    decode(&carry[chars..])
                } else {
                    Some(0)
                };
                let (Some(v), Some(i)) = (v, i) else {
                    return Err((
                        l,
                        "malformed data",
                        FieldError::new("6-bit characters 0…o", excerpt(t)),
                    ));
                };
                r.ranges_mm.push(v);
                if with_intensity {
                    r.intensities.push(i);
                }
                carry.clear();
            }
        }
    }
    Ok(carry.len())
}

fn geometry_of(kv: &BTreeMap<String, (u64, String)>, line: u64) -> Result<Geometry, ReplyError> {
    let num = |k: &str| -> Result<u32, ReplyError> {
        let (l, v) = kv.get(k).ok_or_else(|| {
            (
                line,
                "malformed PP",
                FieldError::new(format!("a {k} field"), "none"),
            )
        })?;
        v.parse().map_err(|_| {
            (
                *l,
                "malformed PP",
                FieldError::new(format!("{k} as an integer"), format!("'{v}'")),
            )
        })
    };
    let g = Geometry {
        model: kv.get("MODL").map(|(_, v)| v.clone()).unwrap_or_default(),
        dmin_mm: num("DMIN")?,
        dmax_mm: num("DMAX")?,
        ares: num("ARES")?,
        amin: num("AMIN")?,
        amax: num("AMAX")?,
        afrt: num("AFRT")?,
        scan_rpm: num("SCAN")?,
    };
    if g.ares == 0 || g.amin > g.amax {
        return Err((
            line,
            "malformed PP",
            FieldError::new("ARES > 0 and AMIN ≤ AMAX", format!("{g:?}")),
        ));
    }
    Ok(g)
}

fn to_scan(
    r: &ScanReply,
    g: &Geometry,
    host_ns: Option<u64>,
    frame_id: &str,
) -> Result<Scan, FieldError> {
    if r.start_step < g.amin || r.end_step > g.amax || r.cluster == 0 {
        return Err(FieldError::new(
            format!("steps within {}–{} and a cluster ≥ 1", g.amin, g.amax),
            format!("steps {}–{} by {}", r.start_step, r.end_step, r.cluster),
        ));
    }
    let step = TAU / f64::from(g.ares);
    let first_mid = f64::from(r.start_step) + f64::from(r.cluster - 1) / 2.0;
    let ranges = r
        .ranges_mm
        .iter()
        .map(|&mm| {
            if mm < g.dmin_mm {
                0.0
            } else {
                mm as f32 / 1000.0
            }
        })
        .collect();
    Ok(Scan {
        stamp_ns: host_ns.unwrap_or(u64::from(r.timestamp_ms) * 1_000_000),
        frame_id: frame_id.to_string(),
        start_angle: g.angle_of_step(first_mid),
        angle_step: step * f64::from(r.cluster),
        ranges,
        intensities: r.intensities.iter().map(|&i| i as f32).collect(),
        range_min: g.dmin_mm as f32 / 1000.0,
        range_max: g.dmax_mm as f32 / 1000.0,
        range_sigma: Vec::new(),
    })
}
