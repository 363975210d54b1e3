//! Survey files: MCAP with JSON messages, each channel described by a JSON Schema of ours.

mod read;
mod schemas;
pub mod topics;
mod write;

pub use read::{ChannelInfo, MetadataEntry, Provenance, StoredMessage, SurveyFile};
pub use schemas::{SCHEMAS, SchemaDef, schema};
pub use write::SurveyWriter;

use crate::model;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Schema encoding of every channel we write.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every channel we write.
pub const MESSAGE_ENCODING: &str = "json";
/// Name of the metadata record each stage appends.
pub const PROVENANCE: &str = "stopgo.provenance";
/// Name of the metadata record with survey-wide facts (CRS, instruments, lever arms).
pub const SURVEY_METADATA: &str = "stopgo.survey";

/// A message type with its schema name and its time on the MCAP log clock.
pub trait Record: Serialize + DeserializeOwned {
    const SCHEMA: &'static str;
    fn log_time(&self) -> u64;
}

macro_rules! record {
    ($t:ty, $schema:literal, |$s:ident| $time:expr) => {
        impl Record for $t {
            const SCHEMA: &'static str = $schema;
            fn log_time(&self) -> u64 {
                let $s = self;
                $time
            }
        }
    };
}

record!(model::Scan, "foxglove.LaserScan", |s| s.stamp_ns);
record!(model::GnssFix, "foxglove.LocationFix", |s| s.stamp_ns);
record!(model::GnssHeading, "stopgo.GnssHeading", |s| s.stamp_ns);
record!(model::FrameTransform, "foxglove.FrameTransform", |s| s
    .timestamp);
record!(model::Station, "stopgo.Station", |s| s.start_ns);
record!(model::Features, "stopgo.Features", |s| s.stamp_ns);
record!(model::Constraint, "stopgo.Constraint", |s| s.stamp_ns);
record!(model::ScanCovariance, "stopgo.ScanCovariance", |s| s
    .stamp_ns);
record!(model::PoseRecord, "stopgo.Pose", |s| s.stamp_ns);
record!(model::ControlPoint, "stopgo.ControlPoint", |_s| 0);
record!(model::RawLine, "stopgo.RawLine", |s| s.stamp_ns);
record!(model::Odometry, "stopgo.Odometry", |s| s.stamp_ns);
record!(model::GridMessage, "foxglove.Grid", |s| s.timestamp);
