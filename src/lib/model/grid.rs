//! An occupancy grid as `foxglove.Grid` carries it, so Foxglove draws the map over the scans.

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
