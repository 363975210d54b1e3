//! Instrument text logs: read a file or stdin whole, gunzip it when its first bytes are the
//! gzip magic, and hand the format readers numbered lines; plus the strict/lenient policy
//! every reader shares.
//!
//! A gzip stream cut short (a logger killed mid-write) still yields every complete line
//! before the cut, with a warning, because the recorded data before it is sound.

use super::path::Input;
use crate::error::{Error, Result};
use flate2::read::MultiGzDecoder;
use std::collections::BTreeMap;
use std::io::Read;

/// The first two bytes of every gzip member.
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// A text log held in memory.
#[derive(Debug, Clone)]
pub struct TextFile {
    /// The name used in messages (path or `<stdin>`).
    pub name: String,
    pub text: String,
    /// Set when the input was damaged but its readable part was kept (truncated gzip).
    pub warning: Option<String>,
    /// Lines that were not UTF-8, blanked by [`TextFile::from_bytes_lenient`].
    pub lines_not_utf8: u64,
}

impl TextFile {
    /// Reads `input`, gunzipping it if it is gzip.
    pub fn read(input: &Input) -> Result<Self> {
        Self::from_bytes(input.name(), input.read_all()?)
    }

    /// Decodes bytes already read: gunzip by magic, then UTF-8.
    ///
    /// # Errors
    /// At the first line that is not UTF-8, naming it.
    pub fn from_bytes(name: String, bytes: Vec<u8>) -> Result<Self> {
        Self::decode(name, bytes, false)
    }

    /// As [`TextFile::from_bytes`], but a line that is not UTF-8 is blanked (so the other
    /// lines keep their numbers) and counted in [`TextFile::lines_not_utf8`].
    pub fn from_bytes_lenient(name: String, bytes: Vec<u8>) -> Result<Self> {
        Self::decode(name, bytes, true)
    }

    fn decode(name: String, bytes: Vec<u8>, lenient: bool) -> Result<Self> {
        let (bytes, warning) = if bytes.starts_with(&GZIP_MAGIC) {
            gunzip(&name, &bytes)?
        } else {
            (bytes, None)
        };
        let (text, lines_not_utf8) = match String::from_utf8(bytes) {
            Ok(text) => (text, 0),
            Err(e) if lenient => blank_lines_not_utf8(e.as_bytes()),
            Err(e) => {
                let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
                let line = 1 + valid.iter().filter(|&&b| b == b'\n').count() as u64;
                return Err(Error::parse(
                    name,
                    line,
                    "UTF-8 text",
                    "bytes that are not UTF-8 (--lenient skips such lines)",
                ));
            }
        };
        Ok(TextFile {
            name,
            text,
            warning,
            lines_not_utf8,
        })
    }

    /// The lines, numbered from 1, without their line ending.
    pub fn lines(&self) -> impl Iterator<Item = (u64, &str)> {
        numbered(&self.text)
    }
}

/// Station names from a file: one per line, or the `name` column of a CSV; blank lines
/// and `#` comments are skipped.
///
/// # Errors
/// When the file cannot be read or names no station.
pub fn read_station_names(path: &str) -> Result<Vec<String>> {
    let text = read_text(path)?;
    let mut lines = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .peekable();
    let csv = lines
        .peek()
        .is_some_and(|h| h.split(',').next().map(str::trim) == Some("name"));
    if csv {
        lines.next();
    }
    let names: Vec<String> = lines
        .map(|l| {
            if csv {
                l.split(',').next().unwrap_or(l).trim().to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    if names.is_empty() {
        return Err(Error::file(path, "no station names in it"));
    }
    Ok(names)
}

/// A text file whole (gunzipped when it is gzip), its first line that is not UTF-8
/// named in the error.
///
/// # Errors
/// When the file cannot be read, or is not UTF-8 text.
pub fn read_text(path: impl AsRef<std::path::Path>) -> Result<String> {
    TextFile::read(&Input::Path(path.as_ref().to_path_buf())).map(|t| t.text)
}

/// `bytes` as text with each line that is not UTF-8 left empty, and how many were.
fn blank_lines_not_utf8(bytes: &[u8]) -> (String, u64) {
    let mut text = String::with_capacity(bytes.len());
    let mut blanked = 0;
    for line in bytes.split_inclusive(|&b| b == b'\n') {
        match std::str::from_utf8(line) {
            Ok(l) => text.push_str(l),
            Err(_) => {
                blanked += 1;
                if line.ends_with(b"\n") {
                    text.push('\n');
                }
            }
        }
    }
    (text, blanked)
}

/// Lines of `text` numbered from 1, with `\n` or `\r\n` removed.
pub fn numbered(text: &str) -> impl Iterator<Item = (u64, &str)> {
    text.lines().zip(1u64..).map(|(l, n)| (n, l))
}

/// Decompresses a whole gzip file; a cut-short stream keeps its complete lines and warns.
fn gunzip(name: &str, bytes: &[u8]) -> Result<(Vec<u8>, Option<String>)> {
    let mut out = Vec::with_capacity(bytes.len() * 4);
    match MultiGzDecoder::new(bytes).read_to_end(&mut out) {
        Ok(_) => Ok((out, None)),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            // The last line is likely cut too: keep only whole lines.
            let keep = out.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            out.truncate(keep);
            let lines = out.iter().filter(|&&b| b == b'\n').count();
            let warning = format!(
                "{name}: the gzip stream ends early (truncated file); kept the {lines} complete lines before the cut"
            );
            Ok((out, Some(warning)))
        }
        Err(e) => Err(Error::file(
            name,
            format!("not a readable gzip stream: {e}"),
        )),
    }
}

/// What a reader does with a bad record: stop (strict) or skip and count it (lenient).
#[derive(Debug)]
pub struct Recovery<'a> {
    name: &'a str,
    lenient: bool,
    /// Whether the user could have asked for leniency (`ingest --lenient`), so a strict
    /// error says how to skip.
    offers_lenient: bool,
    /// Skipped records per reason.
    pub skipped: BTreeMap<String, u64>,
}

impl<'a> Recovery<'a> {
    /// For a command with `--lenient`: strict or lenient as the user chose.
    pub fn new(name: &'a str, lenient: bool) -> Self {
        Recovery {
            name,
            lenient,
            offers_lenient: true,
            skipped: BTreeMap::new(),
        }
    }

    /// For a file that must be whole (control points, perimeters to compare with).
    pub fn strict(name: &'a str) -> Self {
        Recovery {
            offers_lenient: false,
            ..Recovery::new(name, false)
        }
    }

    /// Strict: the parse error for `line`. Lenient: counts `reason` and returns `Ok`.
    pub fn bad(&mut self, line: u64, reason: &str, expected: &str, found: &str) -> Result<()> {
        if self.lenient {
            *self.skipped.entry(reason.to_string()).or_default() += 1;
            Ok(())
        } else {
            let hint = if self.offers_lenient {
                " (--lenient skips such records)"
            } else {
                ""
            };
            Err(Error::Parse {
                path: self.name.to_string(),
                line,
                expected: expected.to_string(),
                found: format!("{}{hint}", crate::error::shortened(found)),
            })
        }
    }

    /// As [`Recovery::bad`] for a [`FieldError`].
    pub fn field(&mut self, line: u64, reason: &str, e: FieldError) -> Result<()> {
        self.bad(line, reason, &e.expected, &e.found)
    }

    /// The file's name, for as long as the name itself lives (not only this borrow).
    pub fn name(&self) -> &'a str {
        self.name
    }

    pub fn is_lenient(&self) -> bool {
        self.lenient
    }
}

/// A field that does not parse: what was expected, what was found (without file and line,
/// which the caller adds).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    pub expected: String,
    pub found: String,
}

impl FieldError {
    pub fn new(expected: impl Into<String>, found: impl Into<String>) -> Self {
        FieldError {
            expected: expected.into(),
            found: found.into(),
        }
    }
}

/// Parses field `i` of `fields` as `T`, naming it `what` in the error.
pub fn field<T: std::str::FromStr>(fields: &[&str], i: usize, what: &str) -> Result<T, FieldError> {
    let f = fields
        .get(i)
        .ok_or_else(|| FieldError::new(format!("{what} (field {i})"), "end of line"))?;
    f.parse()
        .map_err(|_| FieldError::new(what.to_string(), format!("'{f}'")))
}

/// A line quoted, and shortened, for an error message.
pub fn excerpt(line: &str) -> String {
    format!("'{}'", crate::error::shortened(line))
}
