//! `stopgo capture`: recording a stop-and-go survey from the instruments over serial —
//! a SCIP 2.0 laser scanner and NMEA GNSS receivers — into a survey file that `ingest
//! --stations markers` and every later stage read. Also the device emulators that let it
//! run, and be tested, without hardware.
//!
//! Unlike the stages, capture streams: it writes to its output as data arrive, in small
//! chunks flushed at least once a second, because a recording in the field must survive a
//! cut cable or a flat battery; the file is finalised at the end, and an unfinalised one
//! is still read up to its last complete chunk.

pub mod clock;
pub mod emulator;
pub mod nmea_receiver;
pub mod port;
pub mod probe;
pub mod scip_driver;
pub mod session;

pub use port::DeviceSpec;
pub use session::{CaptureOutcome, CaptureParams, Control, Key, Status, record};
