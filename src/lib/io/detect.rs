//! Which instrument format a text is, from its content rather than its name: `ingest`
//! gets directories of logs whose extensions (`.log`, `.txt`) say little. The first
//! non-comment lines decide.

/// The formats we read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    Carmen,
    Scip,
    Nmea,
    Gsi,
    /// CSV with a header naming `id`, `x` and `y`.
    CsvPoints,
    /// CSV with a header naming `time` and `range_0`, or `time`, `angle` and `range`.
    CsvScans,
    /// CSV with a header naming `time`, `latitude` and `longitude`.
    CsvFixes,
    GeoJson,
}

/// CARMEN message types that open a line.
const CARMEN: &[&str] = &[
    "FLASER",
    "RLASER",
    "ROBOTLASER1",
    "ODOM",
    "TRUEPOS",
    "PARAM",
    "SYNC",
    "RAWLASER1",
];

/// How many significant lines are looked at.
const LINES: usize = 20;

/// The format of `text` (decompressed), or `None` when nothing we read matches.
pub fn detect(text: &str) -> Option<Format> {
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') && trimmed.contains("\"type\"") && !trimmed.contains("\"class\"") {
        return Some(Format::GeoJson);
    }
    for line in text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#') && !l.starts_with('{'))
        .take(LINES)
    {
        let first = line.split_ascii_whitespace().next().unwrap_or("");
        if CARMEN.contains(&first) {
            return Some(Format::Carmen);
        }
        if (line.starts_with('$') || line.starts_with('!')) && line.contains('*') {
            return Some(Format::Nmea);
        }
        if is_gsi_word(first) {
            return Some(Format::Gsi);
        }
        if matches!(
            line.get(..2),
            Some("MD" | "MS" | "ME" | "GD" | "GS" | "GE" | "PP" | "VV" | "II" | "BM")
        ) {
            return Some(Format::Scip);
        }
        let header: Vec<String> = line
            .split(',')
            .map(|f| f.trim().to_ascii_lowercase())
            .collect();
        let has = |cols: &[&str]| cols.iter().all(|c| header.iter().any(|h| h == c));
        if has(&["id", "x", "y"]) {
            return Some(Format::CsvPoints);
        }
        if has(&["time", "range_0"]) || has(&["time", "angle", "range"]) {
            return Some(Format::CsvScans);
        }
        if has(&["time", "latitude", "longitude"]) {
            return Some(Format::CsvFixes);
        }
    }
    None
}

/// `11....+…` or `*11….`: a GSI word of 8 or 16 data characters.
fn is_gsi_word(token: &str) -> bool {
    let t = token.strip_prefix('*').unwrap_or(token);
    let b = t.as_bytes();
    (t.len() == 15 || t.len() == 23)
        && b[..2].iter().all(u8::is_ascii_digit)
        && matches!(b[6], b'+' | b'-')
}
