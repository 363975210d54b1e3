//! Time stamps: nanoseconds inside, `{sec, nsec}` on the wire as Foxglove expects.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The wire form of a time stamp, as in `foxglove.Time`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireTime {
    sec: u64,
    nsec: u32,
}

const NS_PER_S: u64 = 1_000_000_000;

/// Serialises nanoseconds as `{sec, nsec}`.
pub fn serialize<S: Serializer>(ns: &u64, s: S) -> Result<S::Ok, S::Error> {
    WireTime {
        sec: ns / NS_PER_S,
        nsec: (ns % NS_PER_S) as u32,
    }
    .serialize(s)
}

/// Reads `{sec, nsec}` back into nanoseconds, refusing `nsec` ≥ 1 s.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    let t = WireTime::deserialize(d)?;
    if u64::from(t.nsec) >= NS_PER_S {
        return Err(serde::de::Error::custom(format!(
            "nsec {} is not below 1e9",
            t.nsec
        )));
    }
    t.sec
        .checked_mul(NS_PER_S)
        .and_then(|s| s.checked_add(u64::from(t.nsec)))
        .ok_or_else(|| serde::de::Error::custom("time stamp overflows 64-bit nanoseconds"))
}

/// Seconds as a float, for reports and CSV.
pub fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Nanoseconds from float seconds, rounded; negative times clamp to zero.
pub fn from_seconds(s: f64) -> u64 {
    if s <= 0.0 {
        0
    } else {
        (s * 1e9).round() as u64
    }
}
