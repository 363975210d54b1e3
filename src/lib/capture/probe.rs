//! `--probe`: what is on a serial port? Listens for NMEA (receivers talk unasked), then
//! asks for SCIP 2.0 identification, at the given baud rate or at the common ones.

use super::nmea_receiver::NmeaReceiver;
use super::port::DeviceSpec;
use super::scip_driver::ScipDriver;
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Baud rates tried when none is given, most likely first.
pub const COMMON_BAUDS: [u32; 8] = [
    115_200, 19_200, 38_400, 9_600, 57_600, 230_400, 460_800, 4_800,
];

/// What was found.
#[derive(Debug, Clone, PartialEq)]
pub enum Probe {
    Scanner {
        baud: u32,
        version: crate::io::scip::VersionInfo,
        geometry: crate::io::scip::Geometry,
    },
    Receiver {
        baud: u32,
        /// Valid sentences heard, by type.
        sentences: BTreeMap<String, u64>,
        /// The last fix: (quality, satellites).
        fix: Option<(crate::model::FixQuality, u32)>,
    },
}

impl std::fmt::Display for Probe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Probe::Scanner {
                baud,
                version: v,
                geometry: g,
            } => {
                writeln!(f, "SCIP 2.0 laser scanner at {baud} baud")?;
                writeln!(f, "  vendor   {}", v.vendor)?;
                writeln!(f, "  product  {}", v.product)?;
                writeln!(f, "  firmware {}", v.firmware)?;
                writeln!(f, "  serial   {}", v.serial)?;
                write!(
                    f,
                    "  model {}: {}–{} mm, steps {}–{} of {} (front {}), {} rpm",
                    g.model, g.dmin_mm, g.dmax_mm, g.amin, g.amax, g.ares, g.afrt, g.scan_rpm
                )
            }
            Probe::Receiver {
                baud,
                sentences,
                fix,
            } => {
                writeln!(f, "NMEA 0183 GNSS receiver at {baud} baud")?;
                let list: Vec<String> = sentences.iter().map(|(k, n)| format!("{k}×{n}")).collect();
                writeln!(f, "  sentences {}", list.join(" "))?;
                match fix {
                    Some((q, sats)) => {
                        write!(f, "  last fix  {} with {sats} satellites", q.as_str())
                    }
                    None => write!(f, "  no position fix yet"),
                }
            }
        }
    }
}

/// Identifies the device on `path`; `baud` `None` tries [`COMMON_BAUDS`].
///
/// # Errors
/// The port cannot be opened, or nothing answered at any rate tried.
pub fn probe(path: &str, baud: Option<u32>, listen: Duration) -> Result<Probe> {
    let bauds: Vec<u32> = baud.map_or(COMMON_BAUDS.to_vec(), |b| vec![b]);
    for &b in &bauds {
        let spec = DeviceSpec {
            path: path.to_string(),
            baud: b,
        };
        let mut rx = NmeaReceiver::new("probe", path, spec.open()?);
        let end = Instant::now() + listen;
        let mut fix = None;
        while Instant::now() < end {
            match rx.next_epoch(end) {
                Ok(Some(e)) => {
                    if let Some(x) = e.fixes.last() {
                        fix = Some((x.quality, x.satellites));
                    }
                }
                Ok(None) => break,
                Err(e) => return Err(Error::io(path, e)),
            }
        }
        if !rx.sentences.is_empty() {
            return Ok(Probe::Receiver {
                baud: b,
                sentences: rx.sentences,
                fix,
            });
        }
        drop(rx);
        if let Ok(mut d) = ScipDriver::start(path, spec.open()?, b, "laser") {
            let _ = d.quit();
            return Ok(Probe::Scanner {
                baud: b,
                version: d.version.clone(),
                geometry: d.geometry.clone(),
            });
        }
    }
    let tried: Vec<String> = bauds.iter().map(u32::to_string).collect();
    Err(Error::file(
        path,
        format!(
            "no NMEA sentence and no SCIP 2.0 reply at {} baud",
            tried.join(", ")
        ),
    ))
}
