//! Reading and writing files: MCAP surveys and, one module each, the instruments' formats.

pub mod carmen;
pub mod csv;
pub mod detect;
pub mod export;
pub mod g2o;
pub mod gsi;
pub mod logs;
pub mod mcap;
pub mod nmea;
pub mod path;
pub mod raster;
pub mod relations;
pub mod ros;
pub mod rosbag;
pub mod scip;
pub mod text;
pub mod world;

pub use path::{Files, Input, Output};
