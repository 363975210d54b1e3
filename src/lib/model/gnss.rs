//! GNSS position fixes, as `foxglove.LocationFix` carries them.

use serde::{Deserialize, Serialize};

/// Fix quality, from the GGA quality indicator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FixQuality {
    None,
    Single,
    Dgps,
    RtkFloat,
    RtkFixed,
}

impl FixQuality {
    /// All qualities, worst first (for tables).
    pub const ALL: [FixQuality; 5] = [
        FixQuality::None,
        FixQuality::Single,
        FixQuality::Dgps,
        FixQuality::RtkFloat,
        FixQuality::RtkFixed,
    ];

    /// The name used on the wire and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            FixQuality::None => "none",
            FixQuality::Single => "single",
            FixQuality::Dgps => "dgps",
            FixQuality::RtkFloat => "rtk-float",
            FixQuality::RtkFixed => "rtk-fixed",
        }
    }
}

/// How much the covariance of a fix is known, as in `foxglove.LocationFix`.
pub mod covariance_type {
    pub const UNKNOWN: u8 = 0;
    pub const APPROXIMATED: u8 = 1;
    pub const DIAGONAL_KNOWN: u8 = 2;
    pub const KNOWN: u8 = 3;
}

/// One GNSS epoch of one antenna.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssFix {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    /// The antenna's name (`scanner`, `target`, …); also the Foxglove frame.
    #[serde(rename = "frame_id")]
    pub antenna: String,
    /// Degrees, WGS 84 (or the receiver's datum).
    pub latitude: f64,
    /// Degrees.
    pub longitude: f64,
    /// Ellipsoidal height, m.
    pub altitude: f64,
    /// East-north-up covariance, m², row-major 3×3.
    pub position_covariance: [f64; 9],
    /// One of [`covariance_type`].
    pub position_covariance_type: u8,
    pub quality: FixQuality,
    /// Satellites used.
    pub satellites: u32,
    /// Horizontal dilution of precision, when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hdop: Option<f64>,
    /// The sentence(s) it was decoded from, for traceability.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub sentence: String,
}

impl GnssFix {
    /// Horizontal standard deviations (east, north), m.
    pub fn sigma_en(&self) -> (f64, f64) {
        (
            self.position_covariance[0].max(0.0).sqrt(),
            self.position_covariance[4].max(0.0).sqrt(),
        )
    }
}

/// A dual-antenna (or INS) heading of one epoch (`stopgo.GnssHeading` on
/// `/gnss/<antenna>/heading`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssHeading {
    #[serde(rename = "timestamp", with = "crate::model::time")]
    pub stamp_ns: u64,
    /// The receiver's (primary antenna's) name.
    #[serde(rename = "frame_id")]
    pub antenna: String,
    /// True heading, degrees clockwise from north, [0, 360).
    pub heading_deg: f64,
    /// Standard deviation, degrees, when the receiver gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_deg: Option<f64>,
    /// The sentence type it was decoded from (`HDT`, `THS`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub sentence: String,
}
