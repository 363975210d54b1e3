//! CARMEN logs (`.clf`, `.log`, also gzipped), the text format of the classic SLAM data
//! sets: laser scans with the robot's pose (`FLASER`, `RLASER`, `ROBOTLASER1`), wheel
//! odometry (`ODOM`), simulator truth (`TRUEPOS`), parameters (`PARAM`) and `SYNC` marks;
//! and the writers `simulate` uses.
//!
//! Every message ends with `timestamp host logger_timestamp`. We take `timestamp`, the
//! IPC time at which the sending host produced the message: it is the one closest to the
//! measurement, while the logger's time is only when the line was written. Loggers write it
//! either as absolute Unix seconds or as seconds since the log start; both are kept as they
//! are, in nanoseconds (a relative log thus starts near 0 ns).
//!
//! `FLASER`/`RLASER` carry no scan geometry. As CARMEN does for SICK scanners, 180·k or
//! 180·k + 1 beams span 180° from −90° in steps of 1/k degree; any other count is taken
//! as spread evenly over 180°. Verified against data for k = 1 only: on the Intel log
//! (180 beams) the reader gives −90° and 1° steps (`tests/formats.rs`,
//! `intel_and_aces_logs`), and with that convention consecutive scans placed at their
//! corrected poses overlap better than with the mirrored one (+90°, −1°) in at least 90 %
//! of the pairs tested (`tests/features.rs`, `intel_beam_convention_fits_the_corrected_poses`).
//! The 1/2° and 1/4° (k = 2, 4) and the 180·k + 1 layouts follow CARMEN's SICK driver
//! but no real log of ours checks them.

use super::text::{FieldError, Recovery, excerpt, field};
use crate::error::Result;
use crate::model::time::from_seconds;
use crate::model::{Odometry, Scan};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt::Write;

/// How to read a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CarmenOptions {
    /// Skip bad lines and count them instead of stopping at the first.
    pub lenient: bool,
    /// Frame name given to the scans.
    pub frame_id: String,
}

impl Default for CarmenOptions {
    fn default() -> Self {
        CarmenOptions {
            lenient: false,
            frame_id: "laser".into(),
        }
    }
}

/// A laser scan with the poses logged beside it.
#[derive(Debug, Clone, PartialEq)]
pub struct CarmenScan {
    pub scan: Scan,
    /// (x, y, θ) of the laser in the log's world frame, m and rad.
    pub laser_pose: [f64; 3],
    /// (x, y, θ) of the robot (its odometry for `FLASER`), m and rad.
    pub robot_pose: [f64; 3],
    /// `FLASER`, `RLASER` or `ROBOTLASER1`.
    pub message: String,
    /// 1-based line in the log.
    pub line: u64,
}

/// What a log held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CarmenLog {
    pub scans: Vec<CarmenScan>,
    pub odometry: Vec<Odometry>,
    /// (stamp, true (x, y, θ)) from `TRUEPOS`.
    pub truepos: Vec<(u64, [f64; 3])>,
    pub params: BTreeMap<String, String>,
    /// (stamp, tag) from `SYNC`.
    pub syncs: Vec<(u64, String)>,
    /// Message types we do not decode (`NEFF`, `GPSNMEA`, …), counted.
    pub unknown: BTreeMap<String, u64>,
    /// Bad lines skipped in lenient mode, per reason.
    pub skipped: BTreeMap<String, u64>,
}

/// Reads a log: `lines` are (1-based line number, text).
pub fn read<'a>(
    name: &str,
    lines: impl IntoIterator<Item = (u64, &'a str)>,
    options: &CarmenOptions,
) -> Result<CarmenLog> {
    let mut recovery = Recovery::new(name, options.lenient);
    let mut log = CarmenLog::default();
    let mut f: Vec<&str> = Vec::with_capacity(512);
    for (line, text) in lines {
        f.clear();
        f.extend(text.split_ascii_whitespace());
        let Some(&kind) = f.first() else { continue };
        if kind.starts_with('#') {
            continue;
        }
        let decoded = match kind {
            "FLASER" | "RLASER" => flaser(&f, &options.frame_id).map(|(scan, lp, rp)| {
                log.scans.push(CarmenScan {
                    scan,
                    laser_pose: lp,
                    robot_pose: rp,
                    message: kind.to_string(),
                    line,
                })
            }),
            "ROBOTLASER1" => robotlaser1(&f, &options.frame_id).map(|(scan, lp, rp)| {
                log.scans.push(CarmenScan {
                    scan,
                    laser_pose: lp,
                    robot_pose: rp,
                    message: kind.to_string(),
                    line,
                })
            }),
            "ODOM" => odom(&f).map(|o| log.odometry.push(o)),
            "TRUEPOS" => truepos(&f).map(|t| log.truepos.push(t)),
            "PARAM" => param(&f).map(|(k, v)| {
                log.params.insert(k, v);
            }),
            "SYNC" => sync(&f).map(|s| log.syncs.push(s)),
            other => {
                *log.unknown.entry(other.to_string()).or_default() += 1;
                Ok(())
            }
        };
        if let Err(mut e) = decoded {
            e.found = format!("{} in {}", e.found, excerpt(text));
            recovery.field(line, &format!("malformed {kind}"), e)?;
        }
    }
    log.skipped = recovery.skipped;
    mark_no_return(&mut log.scans);
    Ok(log)
}

/// Readings of one exact value, at the top of the log's FLASER scans, at least this many
/// times, are the scanner's no-echo code (a SICK LMS logs 81.83 m), not a range.
const NO_RETURN_REPEATS: usize = 10;

/// FLASER logs no maximum range: each scan's is the longest reading of the log that is a
/// measurement. A value that tops the log and repeats exactly is the scanner's no-echo
/// code; its beams fall outside `range_max`, so no stage draws them as a surface or
/// carves free space to them.
fn mark_no_return(scans: &mut [CarmenScan]) {
    let flaser = |s: &CarmenScan| s.message != "ROBOTLASER1";
    let readings = || {
        scans
            .iter()
            .filter(|s| flaser(s))
            .flat_map(|s| s.scan.ranges.iter().copied())
            .filter(|r| r.is_finite())
    };
    let top = readings().fold(0.0f32, f32::max);
    let repeats = readings().filter(|&r| r == top).count();
    let max = if repeats >= NO_RETURN_REPEATS {
        readings().filter(|&r| r < top).fold(0.0f32, f32::max)
    } else {
        top
    };
    for s in scans.iter_mut().filter(|s| flaser(s)) {
        s.scan.range_max = max;
    }
}

fn pose_at(f: &[&str], i: usize, what: &str) -> Result<[f64; 3], FieldError> {
    Ok([
        field(f, i, &format!("{what} x, m"))?,
        field(f, i + 1, &format!("{what} y, m"))?,
        field(f, i + 2, &format!("{what} θ, rad"))?,
    ])
}

/// The IPC timestamp of a message whose last three fields are `timestamp host logger_ts`.
fn stamp(f: &[&str], expected_len: usize) -> Result<u64, FieldError> {
    if f.len() != expected_len {
        return Err(FieldError::new(
            format!("{expected_len} fields"),
            format!("{}", f.len()),
        ));
    }
    field::<f64>(f, expected_len - 1, "logger timestamp, s")?;
    let t = f[expected_len - 3];
    seconds_to_ns(t).ok_or_else(|| FieldError::new("a timestamp ≥ 0 s", format!("'{t}'")))
}

/// Decimal seconds to ns without going through f64, which at Unix-epoch magnitudes
/// resolves only ~0.2 µs.
fn seconds_to_ns(s: &str) -> Option<u64> {
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    if int.is_empty() && frac.is_empty() {
        return None;
    }
    let digits = |t: &str| t.bytes().all(|b| b.is_ascii_digit());
    if !digits(int) || !digits(frac) {
        // Exponent notation and the like: rare, so the float path is good enough.
        let v: f64 = s.parse().ok()?;
        return (v.is_finite() && v >= 0.0).then(|| from_seconds(v));
    }
    let whole: u64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    let mut ns = 0u64;
    for i in 0..9 {
        ns = ns * 10 + frac.as_bytes().get(i).map_or(0, |b| u64::from(b - b'0'));
    }
    whole.checked_mul(1_000_000_000)?.checked_add(ns)
}

fn ranges(f: &[&str], from: usize, n: usize) -> Result<Vec<f32>, FieldError> {
    (from..from + n)
        .map(|i| field::<f32>(f, i, "range, m"))
        .collect()
}

/// The beam spacing of a `FLASER` of `n` beams over 180° (see the module doc).
pub fn flaser_angle_step(n: usize) -> f64 {
    let k = n / 180;
    if k > 0 && (n % 180 == 0 || n % 180 == 1) {
        PI / (180 * k) as f64
    } else {
        PI / (n.max(2) - 1) as f64
    }
}

type Decoded = (Scan, [f64; 3], [f64; 3]);

/// `FLASER n r1 … rn x y θ odom_x odom_y odom_θ timestamp host logger_ts`.
fn flaser(f: &[&str], frame_id: &str) -> Result<Decoded, FieldError> {
    let n: usize = field(f, 1, "number of readings")?;
    if n > 100_000 {
        return Err(FieldError::new("at most 100000 readings", n.to_string()));
    }
    let stamp_ns = stamp(f, n + 11)?;
    let r = ranges(f, 2, n)?;
    let laser = pose_at(f, 2 + n, "laser")?;
    let robot = pose_at(f, 5 + n, "odometry")?;
    let scan = Scan {
        stamp_ns,
        frame_id: frame_id.to_string(),
        start_angle: -FRAC_PI_2,
        angle_step: flaser_angle_step(n),
        ranges: r,
        intensities: Vec::new(),
        range_min: 0.0,
        // FLASER logs no maximum range: set from the whole log (`mark_no_return`).
        range_max: f32::INFINITY,
        range_sigma: Vec::new(),
    };
    Ok((scan, laser, robot))
}

/// `ROBOTLASER1 type start fov res max_range accuracy remission_mode n r… m rem… laser_xyθ
/// robot_xyθ tv rv forward_safety side_safety turn_axis timestamp host logger_ts`.
fn robotlaser1(f: &[&str], frame_id: &str) -> Result<Decoded, FieldError> {
    let start: f64 = field(f, 2, "start angle, rad")?;
    let res: f64 = field(f, 4, "angular resolution, rad")?;
    let max_range: f32 = field(f, 5, "maximum range, m")?;
    let n: usize = field(f, 8, "number of readings")?;
    if n > 100_000 {
        return Err(FieldError::new("at most 100000 readings", n.to_string()));
    }
    let r = ranges(f, 9, n)?;
    let m: usize = field(f, 9 + n, "number of remissions")?;
    if m != 0 && m != n {
        return Err(FieldError::new(
            format!("0 or {n} remissions"),
            m.to_string(),
        ));
    }
    let rem = (10 + n..10 + n + m)
        .map(|i| field::<f32>(f, i, "remission"))
        .collect::<Result<Vec<_>, _>>()?;
    let p = 10 + n + m;
    let stamp_ns = stamp(f, p + 14)?;
    let laser = pose_at(f, p, "laser")?;
    let robot = pose_at(f, p + 3, "robot")?;
    let scan = Scan {
        stamp_ns,
        frame_id: frame_id.to_string(),
        start_angle: start,
        angle_step: res,
        ranges: r,
        intensities: rem,
        range_min: 0.0,
        range_max: max_range,
        range_sigma: Vec::new(),
    };
    Ok((scan, laser, robot))
}

/// `ODOM x y θ tv rv accel timestamp host logger_ts`.
fn odom(f: &[&str]) -> Result<Odometry, FieldError> {
    let stamp_ns = stamp(f, 10)?;
    let [x, y, theta] = pose_at(f, 1, "odometry")?;
    for i in 4..7 {
        field::<f64>(f, i, "velocity or acceleration")?;
    }
    Ok(Odometry {
        stamp_ns,
        x,
        y,
        theta,
    })
}

/// `TRUEPOS true_x true_y true_θ odom_x odom_y odom_θ timestamp host logger_ts`.
fn truepos(f: &[&str]) -> Result<(u64, [f64; 3]), FieldError> {
    let stamp_ns = stamp(f, 10)?;
    pose_at(f, 4, "odometry")?;
    Ok((stamp_ns, pose_at(f, 1, "true pose")?))
}

/// `PARAM name value… host logger_ts` (older logs: `PARAM name value`).
fn param(f: &[&str]) -> Result<(String, String), FieldError> {
    let name = f
        .get(1)
        .ok_or_else(|| FieldError::new("a parameter name", "end of line"))?;
    let value_end = if f.len() >= 5 { f.len() - 2 } else { f.len() };
    if value_end < 3 {
        return Err(FieldError::new("a parameter value", "end of line"));
    }
    Ok((name.to_string(), f[2..value_end].join(" ")))
}

/// `SYNC tag timestamp host logger_ts`.
fn sync(f: &[&str]) -> Result<(u64, String), FieldError> {
    let stamp_ns = stamp(f, 5)?;
    Ok((stamp_ns, f[1].to_string()))
}

/// The trailing `timestamp host logger_ts` of every message.
fn push_tail(s: &mut String, timestamp: f64, host: &str, logger_ts: f64) {
    let _ = writeln!(s, "{timestamp:.6} {host} {logger_ts:.6}");
}

fn push_pose(s: &mut String, p: [f64; 3]) {
    let _ = write!(s, "{:.6} {:.6} {:.6} ", p[0], p[1], p[2]);
}

fn push_ranges(s: &mut String, ranges_m: &[f64]) {
    let _ = write!(s, "{} ", ranges_m.len());
    for r in ranges_m {
        // 0.1 mm: well below a 2 mm scanner σ, so printing adds no visible noise.
        let _ = write!(s, "{r:.4} ");
    }
}

/// A `FLASER` line (with its newline); ranges with 4 decimals.
pub fn format_flaser(
    ranges_m: &[f64],
    laser_pose: [f64; 3],
    odom_pose: [f64; 3],
    timestamp_s: f64,
    host: &str,
    logger_ts: f64,
) -> String {
    let mut s = String::with_capacity(16 + 8 * ranges_m.len());
    s.push_str("FLASER ");
    push_ranges(&mut s, ranges_m);
    push_pose(&mut s, laser_pose);
    push_pose(&mut s, odom_pose);
    push_tail(&mut s, timestamp_s, host, logger_ts);
    s
}

/// A `ROBOTLASER1` line (laser type 0, no remissions, robot at rest).
#[allow(clippy::too_many_arguments)] // the message's own fields, in its order
pub fn format_robotlaser1(
    start_angle: f64,
    fov: f64,
    angular_res: f64,
    max_range: f64,
    accuracy: f64,
    ranges_m: &[f64],
    laser_pose: [f64; 3],
    robot_pose: [f64; 3],
    timestamp_s: f64,
    host: &str,
    logger_ts: f64,
) -> String {
    let mut s = String::with_capacity(96 + 8 * ranges_m.len());
    let _ = write!(
        s,
        "ROBOTLASER1 0 {start_angle:.9} {fov:.9} {angular_res:.9} {max_range:.3} {accuracy:.4} 0 "
    );
    push_ranges(&mut s, ranges_m);
    s.push_str("0 ");
    push_pose(&mut s, laser_pose);
    push_pose(&mut s, robot_pose);
    s.push_str("0 0 0 0 0 ");
    push_tail(&mut s, timestamp_s, host, logger_ts);
    s
}

/// An `ODOM` line.
#[allow(clippy::too_many_arguments)] // the message's own fields, in its order
pub fn format_odom(
    x: f64,
    y: f64,
    theta: f64,
    tv: f64,
    rv: f64,
    accel: f64,
    timestamp_s: f64,
    host: &str,
    logger_ts: f64,
) -> String {
    let mut s = String::from("ODOM ");
    push_pose(&mut s, [x, y, theta]);
    let _ = write!(s, "{tv:.6} {rv:.6} {accel:.6} ");
    push_tail(&mut s, timestamp_s, host, logger_ts);
    s
}
