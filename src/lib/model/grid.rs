//! An occupancy grid: the log-odds cells `grid` makes, what a cell is by thresholds on its
//! probability, and the grid as `foxglove.Grid` carries it, so Foxglove draws the map over
//! the scans.

use super::scan::{WireQuat, WireVec3};
use serde::{Deserialize, Serialize};

/// `foxglove.NumericType` of 32-bit floats.
pub const FLOAT32: u8 = 7;

/// The grid's placement: the lower-left corner of cell (0, 0), axes along the frame's.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GridPose {
    pub position: WireVec3,
    pub orientation: WireQuat,
}

/// One value per cell and where it sits in a cell's bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridField {
    pub name: String,
    pub offset: u32,
    /// A `foxglove.NumericType`.
    #[serde(rename = "type")]
    pub numeric_type: u8,
}

/// `foxglove.Grid` on `/grid`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridMessage {
    #[serde(with = "crate::model::time")]
    pub timestamp: u64,
    pub frame_id: String,
    pub pose: GridPose,
    pub column_count: u32,
    pub cell_size: CellSize,
    pub row_stride: u32,
    pub cell_stride: u32,
    pub fields: Vec<GridField>,
    /// Cells row-major from row 0, little-endian; base64 in JSON.
    #[serde(with = "base64_bytes")]
    pub data: Vec<u8>,
}

/// Cell size, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CellSize {
    pub x: f64,
    pub y: f64,
}

/// Log-odds of a probability.
pub fn log_odds(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

/// Probability of a log-odds.
pub fn probability(l: f64) -> f64 {
    1.0 / (1.0 + (-l).exp())
}

/// A finished grid. Row 0 is the southern (lowest y) row; cell (col, row) covers
/// `[x0 + col·res, x0 + (col+1)·res) × [y0 + row·res, …)`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Grid {
    /// Lower-left corner of cell (0, 0) in the survey's frame, m.
    pub origin: [f64; 2],
    /// Cell size, m.
    pub resolution: f64,
    pub width: usize,
    pub height: usize,
    /// Log-odds per cell, row-major from row 0; NaN where unknown.
    #[serde(skip)]
    pub log_odds: Vec<f32>,
}

/// What a cell is, by thresholds on its probability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Occupancy {
    Free,
    Occupied,
    Unknown,
}

impl Grid {
    /// Probability of cell `i`, `None` when unknown.
    pub fn probability(&self, i: usize) -> Option<f64> {
        let l = self.log_odds[i];
        (!l.is_nan()).then(|| probability(f64::from(l)))
    }

    /// Occupied above `occupied`, free below `free`, else unknown (map_server's trinary).
    pub fn classify(&self, i: usize, occupied: f64, free: f64) -> Occupancy {
        match self.probability(i) {
            Some(p) if p > occupied => Occupancy::Occupied,
            Some(p) if p < free => Occupancy::Free,
            _ => Occupancy::Unknown,
        }
    }

    /// Cell index of a point in the frame, if inside.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<usize> {
        let c = ((x - self.origin[0]) / self.resolution).floor();
        let r = ((y - self.origin[1]) / self.resolution).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height)
            .then(|| r as usize * self.width + c as usize)
    }
}

/// Probability thresholds that make a cell occupied or free (map_saver's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// Above: occupied.
    pub occupied: f64,
    /// Below: free.
    pub free: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            occupied: 0.65,
            free: 0.196,
        }
    }
}

mod base64_bytes {
    use base64::Engine;
    use base64::engine::general_purpose::STANDARD;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(b: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&STANDARD.encode(b))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = String::deserialize(d)?;
        STANDARD.decode(text).map_err(serde::de::Error::custom)
    }
}
