//! A 2D laser scan in the sensor frame, as `foxglove.LaserScan` carries it.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// One sweep of a 2D laser scanner.
///
/// Beam `i` points at `start_angle + i·angle_step` (radians, counter-clockwise from the
/// sensor's x axis). A range outside `[range_min, range_max]` (0 by convention) is "no return".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "ScanWire", try_from = "ScanWire")]
pub struct Scan {
    /// Time of the first beam, ns.
    pub stamp_ns: u64,
    pub frame_id: String,
    /// Bearing of beam 0, rad.
    pub start_angle: f64,
    /// Bearing increment between beams, rad (negative for clockwise scanners).
    pub angle_step: f64,
    /// Ranges, m; f32 carries 0.5 µm at 8 m, far below any scanner's noise.
    pub ranges: Vec<f32>,
    /// Intensities, instrument units; empty when the scanner gives none.
    pub intensities: Vec<f32>,
    /// Shortest valid range, m.
    pub range_min: f32,
    /// Longest valid range, m.
    pub range_max: f32,
    /// Per-beam range standard deviation, m, from fusing several sweeps at a station;
    /// empty when unknown (then the instrument's σ applies).
    pub range_sigma: Vec<f32>,
}

impl Scan {
    /// Whether beam `i` returned a usable range.
    pub fn is_valid(&self, i: usize) -> bool {
        let r = self.ranges[i];
        r.is_finite() && r >= self.range_min && r <= self.range_max && r > 0.0
    }

    /// Whether beam `i` is no return: 0 (the readers' no return: nothing within range, a
    /// dropout, or a SCIP error code) or beyond `range_max` (a SICK's no-echo code), as
    /// against a return below `range_min`.
    pub fn is_no_return(&self, i: usize) -> bool {
        let r = self.ranges[i];
        r == 0.0 || !r.is_finite() || r > self.range_max
    }

    /// Bearing of beam `i`, rad.
    pub fn bearing(&self, i: usize) -> f64 {
        self.start_angle + self.angle_step * i as f64
    }

    /// Bearing of the last beam, rad.
    pub fn end_angle(&self) -> f64 {
        self.bearing(self.ranges.len().saturating_sub(1))
    }

    /// The valid beams as `(beam index, point in the sensor frame)`.
    pub fn points(&self) -> impl Iterator<Item = (usize, Point2<f64>)> + '_ {
        (0..self.ranges.len())
            .filter(|&i| self.is_valid(i))
            .map(|i| {
                let (s, c) = self.bearing(i).sin_cos();
                let r = f64::from(self.ranges[i]);
                (i, Point2::new(r * c, r * s))
            })
    }
}

/// Identity pose of the scan's origin, required by `foxglove.LaserScan`.
#[derive(Serialize, Deserialize)]
pub(crate) struct WirePose {
    pub position: WireVec3,
    pub orientation: WireQuat,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WireVec3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WireQuat {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl WirePose {
    pub(crate) fn identity() -> Self {
        WirePose {
            position: WireVec3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            },
            orientation: WireQuat::yaw(0.0),
        }
    }
}

impl WireQuat {
    /// The quaternion of a rotation by `theta` about z.
    pub fn yaw(theta: f64) -> Self {
        let (s, c) = (theta / 2.0).sin_cos();
        WireQuat {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// The `foxglove.LaserScan` field names plus ours (`angle_step`, valid interval, σ).
#[derive(Serialize, Deserialize)]
struct ScanWire {
    #[serde(with = "crate::model::time")]
    timestamp: u64,
    frame_id: String,
    pose: WirePose,
    start_angle: f64,
    end_angle: f64,
    angle_step: f64,
    ranges: Vec<f32>,
    #[serde(default)]
    intensities: Vec<f32>,
    range_min: f32,
    range_max: f32,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    range_sigma: Vec<f32>,
}

impl From<Scan> for ScanWire {
    fn from(s: Scan) -> Self {
        ScanWire {
            timestamp: s.stamp_ns,
            end_angle: s.end_angle(),
            frame_id: s.frame_id,
            pose: WirePose::identity(),
            start_angle: s.start_angle,
            angle_step: s.angle_step,
            ranges: s.ranges,
            intensities: s.intensities,
            range_min: s.range_min,
            range_max: s.range_max,
            range_sigma: s.range_sigma,
        }
    }
}

impl TryFrom<ScanWire> for Scan {
    type Error = String;
    fn try_from(w: ScanWire) -> Result<Self, String> {
        if !w.intensities.is_empty() && w.intensities.len() != w.ranges.len() {
            return Err(format!(
                "{} intensities for {} ranges",
                w.intensities.len(),
                w.ranges.len()
            ));
        }
        if !w.range_sigma.is_empty() && w.range_sigma.len() != w.ranges.len() {
            return Err(format!(
                "{} range sigmas for {} ranges",
                w.range_sigma.len(),
                w.ranges.len()
            ));
        }
        if !(w.angle_step.is_finite() && w.start_angle.is_finite()) {
            return Err("start_angle and angle_step must be finite".into());
        }
        Ok(Scan {
            stamp_ns: w.timestamp,
            frame_id: w.frame_id,
            start_angle: w.start_angle,
            angle_step: w.angle_step,
            ranges: w.ranges,
            intensities: w.intensities,
            range_min: w.range_min,
            range_max: w.range_max,
            range_sigma: w.range_sigma,
        })
    }
}
