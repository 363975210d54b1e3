//! Leica GSI-8 and GSI-16 total-station files: the ground truth `compare` checks a plan
//! against. One block (line) per measured point; each word is `WI` (2 digits), 4
//! information characters (the last is the unit digit), a sign and 8 (GSI-8) or 16
//! (GSI-16) data characters. GSI-16 blocks start with `*`.
//!
//! Decoded words: 11 point id, 21 Hz and 22 V angles, 31 slope and 32 horizontal
//! distance, 33 height difference, 81–83 target E/N/H, 84–86 station E/N/H, 87 reflector
//! height, 88 instrument height, 71 remark (code). Other words are kept raw.
//!
//! Unit digit: angles 2 = gon, 3 = decimal degrees (5 decimals each), 4 = sexagesimal
//! degrees `DDDMMSSs` (last digit 0.1″); lengths 0 = mm, 1 = 0.001 ft, 6 = 0.1 mm,
//! 7 = 0.0001 ft, 8 = 0.01 mm (international foot, 0.3048 m). Mil (5) is refused: its
//! resolution varies by instrument.

use super::text::{FieldError, Recovery, excerpt};
use crate::error::Result;
use crate::model::ControlPoint;
use std::f64::consts::PI;

const FOOT_M: f64 = 0.3048;

/// A word's value, decoded per its word index and unit digit.
#[derive(Debug, Clone, PartialEq)]
pub enum GsiValue {
    /// Point id or code, leading zeros removed.
    Text(String),
    /// Radians.
    Angle(f64),
    /// Metres.
    Length(f64),
    /// A word we do not decode: sign and data as written.
    Raw(String),
}

/// One word of a block.
#[derive(Debug, Clone, PartialEq)]
pub struct GsiWord {
    /// Word index (`11`, `21`, …).
    pub wi: u8,
    /// The 4 information characters (`.024`, `..46`, block number for word 11).
    pub info: String,
    pub value: GsiValue,
}

/// One block (a line): a measured or coordinated point.
#[derive(Debug, Clone, PartialEq)]
pub struct GsiBlock {
    /// 1-based line in the file.
    pub line: u64,
    /// 16 for GSI-16 (`*`), 8 for GSI-8.
    pub width: u8,
    pub words: Vec<GsiWord>,
}

impl GsiBlock {
    pub fn word(&self, wi: u8) -> Option<&GsiValue> {
        self.words.iter().find(|w| w.wi == wi).map(|w| &w.value)
    }

    /// Word 11, the point id.
    pub fn point_id(&self) -> Option<&str> {
        match self.word(11) {
            Some(GsiValue::Text(t)) => Some(t),
            _ => None,
        }
    }

    pub fn angle(&self, wi: u8) -> Option<f64> {
        match self.word(wi) {
            Some(GsiValue::Angle(a)) => Some(*a),
            _ => None,
        }
    }

    pub fn length(&self, wi: u8) -> Option<f64> {
        match self.word(wi) {
            Some(GsiValue::Length(l)) => Some(*l),
            _ => None,
        }
    }
}

fn is_angle(wi: u8) -> bool {
    matches!(wi, 21 | 22)
}

fn is_length(wi: u8) -> bool {
    matches!(wi, 31..=33 | 81..=88)
}

fn is_text(wi: u8) -> bool {
    matches!(wi, 11 | 71..=79)
}

/// Scale of one data unit, in radians or metres.
fn unit_scale(wi: u8, unit: char) -> Result<f64, FieldError> {
    let bad = || {
        FieldError::new(
            format!("a supported unit digit for word {wi}"),
            format!("'{unit}'"),
        )
    };
    if is_angle(wi) {
        match unit {
            '2' => Ok(PI / 200.0 * 1e-5),
            '3' => Ok(PI / 180.0 * 1e-5),
            // Sexagesimal is not a plain scale: handled in `decode_angle`.
            '4' => Ok(f64::NAN),
            _ => Err(bad()),
        }
    } else {
        match unit {
            '0' => Ok(1e-3),
            '1' => Ok(1e-3 * FOOT_M),
            '6' => Ok(1e-4),
            '7' => Ok(1e-4 * FOOT_M),
            '8' => Ok(1e-5),
            _ => Err(bad()),
        }
    }
}

fn decode_word(token: &str) -> Result<GsiWord, FieldError> {
    let bad = || FieldError::new("a GSI word WWiiii±data", excerpt(token));
    let t = token.strip_prefix('*').unwrap_or(token);
    if !t.is_ascii() || t.len() < 8 {
        return Err(bad());
    }
    let wi: u8 = t[..2].parse().map_err(|_| bad())?;
    let info = t[2..6].to_string();
    let sign = &t[6..7];
    let data = &t[7..];
    if !matches!(sign, "+" | "-") || !(data.len() == 8 || data.len() == 16) {
        return Err(bad());
    }
    let negative = sign == "-";
    let unit = info.chars().nth(3).unwrap_or('.');
    let value = if is_text(wi) {
        let id = data.trim_start_matches('0');
        GsiValue::Text(if id.is_empty() { "0" } else { id }.to_string())
    } else if is_angle(wi) || is_length(wi) {
        let n: u64 = data
            .parse()
            .map_err(|_| FieldError::new(format!("digits in word {wi}"), format!("'{data}'")))?;
        let scale = unit_scale(wi, unit)?;
        let v = if scale.is_nan() {
            // DDDMMSSs
            let tenth_s = n % 1000;
            let min = (n / 1000) % 100;
            let deg = n / 100_000;
            (deg as f64 + min as f64 / 60.0 + tenth_s as f64 / 36_000.0) * PI / 180.0
        } else {
            n as f64 * scale
        };
        let v = if negative { -v } else { v };
        if is_angle(wi) {
            GsiValue::Angle(v)
        } else {
            GsiValue::Length(v)
        }
    } else {
        GsiValue::Raw(format!("{sign}{data}"))
    };
    Ok(GsiWord { wi, info, value })
}

/// Reads a GSI file: `lines` are (1-based line number, text). Blank lines are skipped; a
/// malformed block stops the read or, lenient, is skipped and counted in `recovery`.
pub fn read<'a>(
    recovery: &mut Recovery,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
) -> Result<Vec<GsiBlock>> {
    let mut blocks = Vec::new();
    for (line, text) in lines {
        let t = text.trim();
        if t.is_empty() {
            continue;
        }
        let words = match t
            .split_ascii_whitespace()
            .map(decode_word)
            .collect::<Result<Vec<_>, _>>()
        {
            Ok(words) => words,
            Err(e) => {
                recovery.field(line, "malformed GSI blocks", e)?;
                continue;
            }
        };
        blocks.push(GsiBlock {
            line,
            width: if t.starts_with('*') { 16 } else { 8 },
            words,
        });
    }
    Ok(blocks)
}

/// The blocks with target coordinates (words 81, 82, optional 83) as control points;
/// the code is word 71 when present.
pub fn to_control_points(blocks: &[GsiBlock]) -> Vec<ControlPoint> {
    blocks
        .iter()
        .filter_map(|b| {
            Some(ControlPoint {
                id: b.point_id().unwrap_or("").to_string(),
                x: b.length(81)?,
                y: b.length(82)?,
                z: b.length(83),
                sigma_x: 0.0,
                sigma_y: 0.0,
                sigma_z: None,
                code: match b.word(71) {
                    Some(GsiValue::Text(t)) => t.clone(),
                    _ => String::new(),
                },
            })
        })
        .collect()
}

/// A GSI-16 block (with newline) that [`read`] reads back to the same values, to the
/// resolution of each word's unit.
pub fn format_gsi16_block(block: &GsiBlock) -> String {
    let mut out = String::from("*");
    for w in &block.words {
        let unit = w.info.chars().nth(3).unwrap_or('0');
        let (sign, data) = match &w.value {
            GsiValue::Text(t) => ('+', format!("{t:0>16}")),
            GsiValue::Raw(r) => (
                r.chars().next().unwrap_or('+'),
                format!("{:0>16}", r.get(1..).unwrap_or("")),
            ),
            GsiValue::Angle(v) | GsiValue::Length(v) => {
                let sign = if *v < 0.0 { '-' } else { '+' };
                let a = v.abs();
                let n = match unit_scale(w.wi, unit) {
                    Ok(s) if s.is_nan() => {
                        let tenth_s_total = (a * 180.0 / PI * 36_000.0).round() as u64;
                        let deg = tenth_s_total / 36_000;
                        let min = tenth_s_total % 36_000 / 600;
                        let tenth_s = tenth_s_total % 600;
                        deg * 100_000 + min * 1000 + tenth_s
                    }
                    Ok(s) => (a / s).round() as u64,
                    // The reader refused nothing it decoded, so the unit is valid here.
                    Err(_) => 0,
                };
                (sign, format!("{n:016}"))
            }
        };
        out.push_str(&format!("{:02}{:.4}{sign}{data} ", w.wi, w.info));
    }
    out.pop();
    out.push('\n');
    out
}

/// The control points of a file as `compare --control` and `export --datum` take it: Leica
/// GSI (a first line starting `*` or `11`), else CSV with columns `id,x,y` and optional
/// `z,sigma_x,sigma_y,sigma_z,code`.
pub fn read_control_file(
    input: &crate::io::Input,
) -> crate::error::Result<Vec<crate::model::ControlPoint>> {
    use crate::io::text::{Recovery, TextFile};
    let text = TextFile::read(input)?;
    let first = text
        .lines()
        .map(|(_, l)| l.trim())
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    let is_gsi = first.is_some_and(|l| l.starts_with('*') || l.starts_with("11"));
    let mut recovery = Recovery::strict(&text.name);
    Ok(if is_gsi {
        to_control_points(&read(&mut recovery, text.lines())?)
    } else {
        crate::io::csv::read_control_points(&mut recovery, text.lines())?
    })
}
