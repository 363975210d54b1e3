//! NMEA 0183 from GNSS receivers: the sentences a survey needs (GGA, GST, RMC, ZDA for
//! position, precision and time; HDT, THS for dual-antenna heading; GSA, VTG read and
//! checked), with any talker, checksums verified; and the writers `simulate` uses.
//!
//! Every line is kept as a [`RawLine`], so nothing the receiver said is lost. Proprietary
//! (`$P…`) and unused sentences are counted by type, not decoded. Lines starting with
//! `#` (gpsd test-log comments) or `{` (gpsd's JSON replies in its regression logs) are
//! not NMEA and are skipped.
//!
//! Time: GGA gives the time of day, RMC or ZDA the date. A fix is stamped with the most
//! recent date before it (or the first one after, at the start of a file), moved by a day
//! when the time of day jumps by more than 12 h against that date's sentence — a midnight
//! rollover between them. Stamps are UTC nanoseconds since 1970.

use super::text::{FieldError, Recovery, excerpt, field};
use crate::error::{Error, Result};
use crate::model::gnss::{GnssHeading, covariance_type};
use crate::model::{FixQuality, GnssFix, RawLine};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// XOR of the bytes between `$` and `*`.
pub fn checksum(body: &str) -> u8 {
    body.bytes().fold(0, |a, b| a ^ b)
}

/// A complete sentence: `$`, body, `*`, checksum in upper-case hex, CR LF.
pub fn sentence(body: &str) -> String {
    format!("${body}*{:02X}\r\n", checksum(body))
}

/// How to read a log.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NmeaOptions {
    /// The antenna the log belongs to (`scanner`, `target`, …); names the fixes' frame.
    pub antenna: String,
    /// Skip bad sentences and count them instead of stopping at the first.
    pub lenient: bool,
}

/// What a log held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NmeaLog {
    /// One per GGA with a position, with the same epoch's GST precision when present.
    pub fixes: Vec<GnssFix>,
    /// One per epoch from HDT or THS (the first of them in an epoch).
    pub headings: Vec<GnssHeading>,
    /// Every line of the file, stamped with its epoch's time.
    pub raw: Vec<RawLine>,
    /// Proprietary and unused sentence types, and non-NMEA lines, by type.
    pub unknown: BTreeMap<String, u64>,
    /// Valid sentences that carry no usable data (GGA without position, THS invalid).
    pub dropped: BTreeMap<String, u64>,
    /// Bad sentences skipped in lenient mode, per reason.
    pub skipped: BTreeMap<String, u64>,
}

/// `GGA`: time, position, fix quality.
#[derive(Debug, Clone, PartialEq)]
pub struct Gga {
    /// Seconds since UTC midnight.
    pub time_of_day_s: f64,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// 0 none, 1 single, 2 DGPS, 4 RTK fixed, 5 RTK float, …
    pub quality: u8,
    pub satellites: u32,
    pub hdop: f64,
    /// Height above mean sea level (the geoid), m.
    pub altitude_msl_m: f64,
    /// Geoid height above the ellipsoid, m.
    pub geoid_separation_m: f64,
}

/// `GST`: pseudorange error statistics, 1σ, m.
#[derive(Debug, Clone, PartialEq)]
pub struct Gst {
    pub time_of_day_s: f64,
    pub rms_m: f64,
    pub sigma_major_m: f64,
    pub sigma_minor_m: f64,
    /// Orientation of the major axis, degrees from true north.
    pub orientation_deg: f64,
    pub sigma_lat_m: f64,
    pub sigma_lon_m: f64,
    pub sigma_alt_m: f64,
}

/// `RMC`: time, date, position, speed and course.
#[derive(Debug, Clone, PartialEq)]
pub struct Rmc {
    pub time_of_day_s: f64,
    /// (year, month, day), UTC.
    pub date: (i32, u32, u32),
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub speed_knots: f64,
    /// True course over ground, degrees.
    pub course_deg: f64,
    pub valid: bool,
}

/// `HDT`: true heading, degrees clockwise from north.
#[derive(Debug, Clone, PartialEq)]
pub struct Hdt {
    pub heading_deg: f64,
}

/// `THS`: true heading and its mode (`A` autonomous, `E` estimated, `M` manual,
/// `S` simulator, `V` not valid).
#[derive(Debug, Clone, PartialEq)]
pub struct Ths {
    pub heading_deg: f64,
    pub mode: char,
}

/// `ZDA`: time and date.
#[derive(Debug, Clone, PartialEq)]
pub struct Zda {
    pub time_of_day_s: f64,
    pub date: (i32, u32, u32),
}

/// `GSA`: fix type and dilutions of precision.
#[derive(Debug, Clone, PartialEq)]
pub struct Gsa {
    /// 1 no fix, 2 2D, 3 3D.
    pub fix_type: u8,
    pub satellites: Vec<u32>,
    pub pdop: Option<f64>,
    pub hdop: Option<f64>,
    pub vdop: Option<f64>,
}

/// `VTG`: course and speed over ground.
#[derive(Debug, Clone, PartialEq)]
pub struct Vtg {
    pub course_true_deg: Option<f64>,
    pub speed_knots: Option<f64>,
}

/// One decoded sentence.
#[derive(Debug, Clone, PartialEq)]
pub enum Sentence<'a> {
    Gga(Gga),
    Gst(Gst),
    Rmc(Rmc),
    Hdt(Hdt),
    Ths(Ths),
    Zda(Zda),
    Gsa(Gsa),
    Vtg(Vtg),
    /// A proprietary or unused sentence, by its type (`PSTI`, `GSV`, …), borrowed from
    /// the line so that the many unused sentences of a log cost no allocation.
    Other(&'a str),
}

/// Splits `$body*hh` into its fields after checking the checksum.
pub fn fields(line: &str) -> Result<Vec<&str>, FieldError> {
    let mut out = Vec::new();
    fields_into(line, &mut out)?;
    Ok(out)
}

/// As [`fields`], into a vector the caller reuses from line to line (no allocation per
/// line when reading a log).
pub fn fields_into<'a>(line: &'a str, out: &mut Vec<&'a str>) -> Result<(), FieldError> {
    let rest = line
        .strip_prefix('$')
        .ok_or_else(|| FieldError::new("a sentence starting with '$'", excerpt(line)))?;
    let (body, sum) = rest
        .rsplit_once('*')
        .ok_or_else(|| FieldError::new("'*' and a checksum", excerpt(line)))?;
    let sum = sum.trim_end();
    let given = u8::from_str_radix(sum, 16)
        .ok()
        .filter(|_| sum.len() == 2)
        .ok_or_else(|| FieldError::new("a two-digit hex checksum", format!("'{sum}'")))?;
    let computed = checksum(body);
    if given != computed {
        return Err(FieldError::new(
            format!("checksum {computed:02X}"),
            format!("{given:02X}"),
        ));
    }
    out.clear();
    out.extend(body.split(','));
    Ok(())
}

/// Decodes a sentence (its checksum already checked by [`fields`]).
pub fn decode<'a>(fields: &[&'a str]) -> Result<Sentence<'a>, FieldError> {
    let address = fields[0];
    if address.starts_with('P') || address.len() != 5 {
        return Ok(Sentence::Other(address));
    }
    Ok(match &address[2..] {
        "GGA" => Sentence::Gga(Gga::parse(fields)?),
        "GST" => Sentence::Gst(Gst::parse(fields)?),
        "RMC" => Sentence::Rmc(Rmc::parse(fields)?),
        "HDT" => Sentence::Hdt(Hdt {
            heading_deg: field(fields, 1, "heading, degrees")?,
        }),
        "THS" => Sentence::Ths(Ths {
            heading_deg: field(fields, 1, "heading, degrees")?,
            mode: single_char(fields, 2, "THS mode")?,
        }),
        "ZDA" => Sentence::Zda(Zda {
            time_of_day_s: time_of_day(fields, 1)?,
            date: (
                field(fields, 4, "year")?,
                field(fields, 3, "month")?,
                field(fields, 2, "day")?,
            ),
        }),
        "GSA" => Sentence::Gsa(Gsa::parse(fields)?),
        "VTG" => Sentence::Vtg(Vtg {
            course_true_deg: optional(fields, 1, "course, degrees")?,
            speed_knots: optional(fields, 5, "speed, knots")?,
        }),
        other => Sentence::Other(other),
    })
}

impl Gga {
    fn parse(f: &[&str]) -> Result<Self, FieldError> {
        let quality: u8 = field(f, 6, "fix quality 0–9")?;
        Ok(Gga {
            time_of_day_s: time_of_day(f, 1)?,
            latitude_deg: angle(f, 2, 'N', 'S', 2)?.unwrap_or(f64::NAN),
            longitude_deg: angle(f, 4, 'E', 'W', 3)?.unwrap_or(f64::NAN),
            quality,
            satellites: optional(f, 7, "satellite count")?.unwrap_or(0),
            hdop: optional(f, 8, "HDOP")?.unwrap_or(f64::NAN),
            altitude_msl_m: optional(f, 9, "altitude, m")?.unwrap_or(f64::NAN),
            geoid_separation_m: optional(f, 11, "geoid separation, m")?.unwrap_or(0.0),
        })
    }

    /// The sentence body (without `$`, checksum) for `talker` (`GP`, `GN`, …).
    pub fn to_sentence(&self, talker: &str) -> String {
        sentence(&format!(
            "{talker}GGA,{},{},{},{},{:02},{:.1},{:.3},M,{:.3},M,,",
            format_time(self.time_of_day_s),
            format_lat(self.latitude_deg),
            format_lon(self.longitude_deg),
            self.quality,
            self.satellites,
            self.hdop,
            self.altitude_msl_m,
            self.geoid_separation_m,
        ))
    }
}

impl Gst {
    fn parse(f: &[&str]) -> Result<Self, FieldError> {
        Ok(Gst {
            time_of_day_s: time_of_day(f, 1)?,
            rms_m: optional(f, 2, "RMS, m")?.unwrap_or(f64::NAN),
            sigma_major_m: optional(f, 3, "σ major, m")?.unwrap_or(f64::NAN),
            sigma_minor_m: optional(f, 4, "σ minor, m")?.unwrap_or(f64::NAN),
            orientation_deg: optional(f, 5, "orientation, degrees")?.unwrap_or(f64::NAN),
            sigma_lat_m: field(f, 6, "σ latitude, m")?,
            sigma_lon_m: field(f, 7, "σ longitude, m")?,
            sigma_alt_m: field(f, 8, "σ altitude, m")?,
        })
    }

    pub fn to_sentence(&self, talker: &str) -> String {
        sentence(&format!(
            "{talker}GST,{},{:.4},{:.4},{:.4},{:.1},{:.4},{:.4},{:.4}",
            format_time(self.time_of_day_s),
            self.rms_m,
            self.sigma_major_m,
            self.sigma_minor_m,
            self.orientation_deg,
            self.sigma_lat_m,
            self.sigma_lon_m,
            self.sigma_alt_m,
        ))
    }
}

impl Rmc {
    fn parse(f: &[&str]) -> Result<Self, FieldError> {
        let date: &str = f
            .get(9)
            .ok_or_else(|| FieldError::new("date ddmmyy (field 9)", "end of line"))?;
        let num = |s: &str| s.parse::<u32>().ok();
        let parsed = (date.len() == 6)
            .then(|| Some((num(&date[4..6])?, num(&date[2..4])?, num(&date[0..2])?)))
            .flatten();
        let (yy, month, day) =
            parsed.ok_or_else(|| FieldError::new("date ddmmyy", format!("'{date}'")))?;
        // Two-digit years: 80–99 are 19xx (GPS began 1980), the rest 20xx.
        let year = if yy >= 80 { 1900 } else { 2000 } + yy as i32;
        Ok(Rmc {
            time_of_day_s: time_of_day(f, 1)?,
            date: (year, month, day),
            latitude_deg: angle(f, 3, 'N', 'S', 2)?.unwrap_or(f64::NAN),
            longitude_deg: angle(f, 5, 'E', 'W', 3)?.unwrap_or(f64::NAN),
            speed_knots: optional(f, 7, "speed, knots")?.unwrap_or(f64::NAN),
            course_deg: optional(f, 8, "course, degrees")?.unwrap_or(f64::NAN),
            valid: single_char(f, 2, "status A or V")? == 'A',
        })
    }

    pub fn to_sentence(&self, talker: &str) -> String {
        let (y, m, d) = self.date;
        sentence(&format!(
            "{talker}RMC,{},{},{},{},{:.3},{:.2},{:02}{:02}{:02},,,{}",
            format_time(self.time_of_day_s),
            if self.valid { 'A' } else { 'V' },
            format_lat(self.latitude_deg),
            format_lon(self.longitude_deg),
            self.speed_knots,
            self.course_deg,
            d,
            m,
            y.rem_euclid(100),
            if self.valid { 'R' } else { 'N' },
        ))
    }
}

impl Hdt {
    pub fn to_sentence(&self, talker: &str) -> String {
        sentence(&format!("{talker}HDT,{:.3},T", self.heading_deg))
    }
}

impl Ths {
    pub fn to_sentence(&self, talker: &str) -> String {
        sentence(&format!(
            "{talker}THS,{:.3},{}",
            self.heading_deg, self.mode
        ))
    }
}

impl Zda {
    pub fn to_sentence(&self, talker: &str) -> String {
        let (y, m, d) = self.date;
        sentence(&format!(
            "{talker}ZDA,{},{d:02},{m:02},{y:04},00,00",
            format_time(self.time_of_day_s)
        ))
    }
}

impl Gsa {
    fn parse(f: &[&str]) -> Result<Self, FieldError> {
        let mut satellites = Vec::new();
        for i in 3..15 {
            if let Some(prn) = optional(f, i, "satellite number")? {
                satellites.push(prn);
            }
        }
        Ok(Gsa {
            fix_type: field(f, 2, "fix type 1–3")?,
            satellites,
            pdop: optional(f, 15, "PDOP")?,
            hdop: optional(f, 16, "HDOP")?,
            vdop: optional(f, 17, "VDOP")?,
        })
    }
}

fn single_char(f: &[&str], i: usize, what: &str) -> Result<char, FieldError> {
    let s = f.get(i).copied().unwrap_or("");
    let mut chars = s.chars();
    match (chars.next(), chars.next()) {
        (Some(c), None) => Ok(c),
        _ => Err(FieldError::new(what.to_string(), format!("'{s}'"))),
    }
}

/// An optional numeric field: empty is `None`.
fn optional<T: std::str::FromStr>(
    f: &[&str],
    i: usize,
    what: &str,
) -> Result<Option<T>, FieldError> {
    match f.get(i) {
        None | Some(&"") => Ok(None),
        Some(_) => field(f, i, what).map(Some),
    }
}

/// `hhmmss.sss` → seconds since midnight.
fn time_of_day(f: &[&str], i: usize) -> Result<f64, FieldError> {
    let s = f.get(i).copied().unwrap_or("");
    let bad = || FieldError::new("time hhmmss.ss", format!("'{s}'"));
    if s.len() < 6 || !s.is_char_boundary(6) || !s[..6].bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let h: f64 = s[0..2].parse().map_err(|_| bad())?;
    let m: f64 = s[2..4].parse().map_err(|_| bad())?;
    let sec: f64 = s[4..].parse().map_err(|_| bad())?;
    if h >= 24.0 || m >= 60.0 || sec >= 61.0 {
        return Err(bad());
    }
    Ok(h * 3600.0 + m * 60.0 + sec)
}

/// `(d)ddmm.mmmm` + hemisphere → signed degrees; empty fields are `None` (no fix).
fn angle(
    f: &[&str],
    i: usize,
    pos: char,
    neg: char,
    deg_digits: usize,
) -> Result<Option<f64>, FieldError> {
    let s = f.get(i).copied().unwrap_or("");
    let hemi = f.get(i + 1).copied().unwrap_or("");
    if s.is_empty() && hemi.is_empty() {
        return Ok(None);
    }
    let what = if deg_digits == 2 {
        "latitude ddmm.mmmm"
    } else {
        "longitude dddmm.mmmm"
    };
    let bad = || FieldError::new(what, format!("'{s}'"));
    // Split at the minutes so the degrees stay exact (the minutes carry the decimals).
    let dot = s.find('.').unwrap_or(s.len());
    if dot < 3 || !s.is_char_boundary(dot - 2) {
        return Err(bad());
    }
    let d: f64 = s[..dot - 2].parse().map_err(|_| bad())?;
    let m: f64 = s[dot - 2..].parse().map_err(|_| bad())?;
    if m >= 60.0 || d > if deg_digits == 2 { 90.0 } else { 180.0 } {
        return Err(bad());
    }
    let v = d + m / 60.0;
    match hemi.chars().next() {
        Some(c) if c == pos && hemi.len() == 1 => Ok(Some(v)),
        Some(c) if c == neg && hemi.len() == 1 => Ok(Some(-v)),
        _ => Err(FieldError::new(
            format!("hemisphere {pos} or {neg}"),
            format!("'{hemi}'"),
        )),
    }
}

/// `hhmmss.ss`, rounded to the centisecond.
fn format_time(t: f64) -> String {
    let cs = ((t * 100.0).round() as i64).rem_euclid(86_400 * 100);
    let (s, c) = (cs / 100, cs % 100);
    format!("{:02}{:02}{:02}.{c:02}", s / 3600, s / 60 % 60, s % 60)
}

/// Degrees as `d…dmm.mmmmmmmm,H`, rounded in integers so no carry can reach 60 minutes.
fn format_angle(v: f64, deg_digits: usize, pos: char, neg: char) -> String {
    const UNITS_PER_MIN: u64 = 100_000_000;
    let u = (v.abs() * 60.0 * UNITS_PER_MIN as f64).round() as u64;
    let d = u / (60 * UNITS_PER_MIN);
    let rem = u % (60 * UNITS_PER_MIN);
    format!(
        "{d:0deg_digits$}{:02}.{:08},{}",
        rem / UNITS_PER_MIN,
        rem % UNITS_PER_MIN,
        if v < 0.0 { neg } else { pos }
    )
}

fn format_lat(v: f64) -> String {
    format_angle(v, 2, 'N', 'S')
}

fn format_lon(v: f64) -> String {
    format_angle(v, 3, 'E', 'W')
}

/// Days from 1970-01-01 to a proleptic Gregorian date (H. Hinnant's algorithm).
pub fn days_from_civil(y: i32, m: u32, d: u32) -> i64 {
    let y = i64::from(y) - i64::from(m <= 2);
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = i64::from(m);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Standard deviation of one pseudorange (UERE), m, by fix quality: with HDOP it gives the
/// approximate horizontal σ when no GST is logged. Typical receiver figures, deliberately
/// on the cautious side.
pub fn uere_m(quality: FixQuality) -> f64 {
    match quality {
        FixQuality::None => 10.0,
        FixQuality::Single => 3.0,
        FixQuality::Dgps => 0.7,
        FixQuality::RtkFloat => 0.3,
        FixQuality::RtkFixed => 0.015,
    }
}

/// Ratio of vertical to horizontal σ assumed without GST (VDOP ≈ 1.5–2 × HDOP).
const VERTICAL_OVER_HORIZONTAL: f64 = 2.0;

/// Our quality from the GGA indicator (3 PPS counts as DGPS; 6 dead reckoning, 7 manual
/// and 8 simulated are no measured fix).
pub fn fix_quality(indicator: u8) -> FixQuality {
    match indicator {
        1 => FixQuality::Single,
        2 | 3 => FixQuality::Dgps,
        4 => FixQuality::RtkFixed,
        5 => FixQuality::RtkFloat,
        _ => FixQuality::None,
    }
}

/// One decoded line, before the epochs are put together.
struct Item<'a> {
    line: u64,
    text: &'a str,
    sentence: Option<Sentence<'a>>,
}

/// Each line with its sentence decoded: none for blank lines, comments and gpsd's JSON
/// (counted in `unknown`), nor for a bad sentence, which `recovery` counts or refuses.
fn sentences<'a>(
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    recovery: &mut Recovery,
    unknown: &mut BTreeMap<String, u64>,
) -> Result<Vec<Item<'a>>> {
    let mut items = Vec::new();
    let mut split = Vec::new();
    for (line, text) in lines {
        let t = text.trim();
        let sentence = if t.is_empty() {
            None
        } else if t.starts_with('#') || t.starts_with('{') {
            if t.starts_with('{') {
                *unknown.entry("gpsd-json".into()).or_default() += 1;
            }
            None
        } else {
            match fields_into(t, &mut split).and_then(|()| decode(&split)) {
                Ok(s) => Some(s),
                Err(e) => {
                    let reason = if e.expected.starts_with("checksum") {
                        "checksum"
                    } else {
                        "malformed sentence"
                    };
                    recovery.field(line, reason, e)?;
                    None
                }
            }
        };
        items.push(Item {
            line,
            text,
            sentence,
        });
    }
    Ok(items)
}

/// Reads a log: `lines` are (1-based line number, text) as [`super::text::numbered`] gives.
pub fn read<'a>(
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    options: &NmeaOptions,
) -> Result<NmeaLog> {
    let mut recovery = Recovery::new(name, options.lenient);
    let mut log = NmeaLog::default();
    let items = sentences(lines, &mut recovery, &mut log.unknown)?;
    let stamps = epoch_stamps(name, &items, &mut recovery)?;
    let source: std::sync::Arc<str> = name.into();
    log.raw.reserve(items.len());
    for (i, item) in items.iter().enumerate() {
        let stamp_ns = stamps[i].unwrap_or(0);
        log.raw.push(RawLine {
            stamp_ns,
            source: source.clone(),
            line: item.line,
            text: item.text.to_string(),
        });
        match &item.sentence {
            Some(Sentence::Gga(g)) => {
                if g.latitude_deg.is_nan() || g.longitude_deg.is_nan() {
                    *log.dropped
                        .entry("GGA without position".into())
                        .or_default() += 1;
                    continue;
                }
                let Some(stamp_ns) = stamps[i] else {
                    recovery.bad(item.line, "no date", "a date from RMC or ZDA", "none")?;
                    continue;
                };
                let gst = matching_gst(&items, i, g.time_of_day_s);
                log.fixes
                    .push(to_fix(g, gst, stamp_ns, &options.antenna, item.text));
            }
            Some(Sentence::Hdt(h)) => {
                push_heading(&mut log, stamps[i], &options.antenna, h.heading_deg, "HDT")
            }
            Some(Sentence::Ths(t)) if t.mode == 'V' => {
                *log.dropped.entry("THS not valid".into()).or_default() += 1;
            }
            Some(Sentence::Ths(t)) => {
                push_heading(&mut log, stamps[i], &options.antenna, t.heading_deg, "THS")
            }
            Some(Sentence::Other(kind)) => match log.unknown.get_mut(*kind) {
                Some(n) => *n += 1,
                None => {
                    log.unknown.insert(kind.to_string(), 1);
                }
            },
            _ => {}
        }
    }
    log.skipped = recovery.skipped;
    Ok(log)
}

/// Keeps the first heading of an epoch (THS and HDT often both give it).
fn push_heading(log: &mut NmeaLog, stamp: Option<u64>, antenna: &str, deg: f64, kind: &str) {
    let Some(stamp_ns) = stamp else {
        *log.dropped
            .entry(format!("{kind} before any time"))
            .or_default() += 1;
        return;
    };
    if log.headings.last().is_some_and(|h| h.stamp_ns == stamp_ns) {
        return;
    }
    log.headings.push(GnssHeading {
        stamp_ns,
        antenna: antenna.to_string(),
        heading_deg: deg,
        sigma_deg: None,
        sentence: kind.to_string(),
    });
}

/// The GST of the same epoch near item `i` (receivers send it just before or after GGA).
fn matching_gst<'s>(items: &'s [Item], i: usize, tod: f64) -> Option<&'s Gst> {
    const WINDOW: usize = 16;
    let lo = i.saturating_sub(WINDOW);
    let hi = (i + WINDOW).min(items.len());
    items[lo..hi].iter().find_map(|it| match &it.sentence {
        Some(Sentence::Gst(g)) if (g.time_of_day_s - tod).abs() < 1e-6 => Some(g),
        _ => None,
    })
}

fn to_fix(g: &Gga, gst: Option<&Gst>, stamp_ns: u64, antenna: &str, text: &str) -> GnssFix {
    let quality = fix_quality(g.quality);
    let (cov, kind) = match gst {
        Some(s) => (
            [
                s.sigma_lon_m.powi(2),
                s.sigma_lat_m.powi(2),
                s.sigma_alt_m.powi(2),
            ],
            covariance_type::DIAGONAL_KNOWN,
        ),
        None if g.hdop.is_finite() => {
            // HDOP·UERE is the horizontal radial σ, shared equally by east and north.
            let var_h = (g.hdop * uere_m(quality)).powi(2) / 2.0;
            let var_v = 2.0 * var_h * VERTICAL_OVER_HORIZONTAL.powi(2);
            ([var_h, var_h, var_v], covariance_type::APPROXIMATED)
        }
        None => ([0.0; 3], covariance_type::UNKNOWN),
    };
    GnssFix {
        stamp_ns,
        antenna: antenna.to_string(),
        latitude: g.latitude_deg,
        longitude: g.longitude_deg,
        altitude: g.altitude_msl_m + g.geoid_separation_m,
        position_covariance: [
            cov[0], 0.0, 0.0, //
            0.0, cov[1], 0.0, //
            0.0, 0.0, cov[2],
        ],
        position_covariance_type: kind,
        quality,
        satellites: g.satellites,
        hdop: g.hdop.is_finite().then_some(g.hdop),
        sentence: text.trim().to_string(),
    }
}

/// The UTC stamp of every item: its own time of day (or the last one before it) on the
/// date in force. `None` before any time of day, or with no date in the whole file.
fn epoch_stamps(name: &str, items: &[Item], recovery: &mut Recovery) -> Result<Vec<Option<u64>>> {
    // (time of day, day number) of the most recent date sentence at each item.
    let mut date_at: Vec<Option<(f64, i64)>> = Vec::with_capacity(items.len());
    let mut current = None;
    for it in items {
        match &it.sentence {
            Some(Sentence::Rmc(r)) => current = date_ref(r.time_of_day_s, r.date),
            Some(Sentence::Zda(z)) => current = date_ref(z.time_of_day_s, z.date),
            _ => {}
        }
        date_at.push(current);
    }
    let first = date_at.iter().flatten().next().copied();
    if first.is_none()
        && items
            .iter()
            .any(|it| matches!(it.sentence, Some(Sentence::Gga(_))))
    {
        // Without a date, a time of day names no instant: that is a file-level problem.
        if !recovery.is_lenient() {
            return Err(Error::file(
                name,
                "no RMC or ZDA sentence gives the date, so the GGA times of day cannot be stamped",
            ));
        }
    }
    let mut stamps = Vec::with_capacity(items.len());
    let mut last = None;
    for (it, date) in items.iter().zip(&date_at) {
        let tod = match &it.sentence {
            Some(Sentence::Gga(g)) => Some(g.time_of_day_s),
            Some(Sentence::Rmc(r)) => Some(r.time_of_day_s),
            Some(Sentence::Zda(z)) => Some(z.time_of_day_s),
            Some(Sentence::Gst(g)) => Some(g.time_of_day_s),
            _ => None,
        };
        if let (Some(tod), Some((ref_tod, day))) = (tod, date.or(first)) {
            let shift = if tod - ref_tod > 43_200.0 {
                -1
            } else if ref_tod - tod > 43_200.0 {
                1
            } else {
                0
            };
            // Integer days plus the time of day in ns keeps the stamp exact to the ns.
            let ns = (day + shift) * 86_400_000_000_000 + (tod * 1e9).round() as i64;
            last = u64::try_from(ns).ok();
        }
        stamps.push(last);
    }
    // Lines before the first time of day belong to the first epoch.
    let first_stamp = stamps.iter().flatten().next().copied();
    for s in stamps.iter_mut() {
        if s.is_some() {
            break;
        }
        *s = first_stamp;
    }
    Ok(stamps)
}

fn date_ref(tod: f64, (y, m, d): (i32, u32, u32)) -> Option<(f64, i64)> {
    ((1..=12).contains(&m) && (1..=31).contains(&d)).then(|| (tod, days_from_civil(y, m, d)))
}
