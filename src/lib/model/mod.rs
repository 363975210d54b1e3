//! The survey's plain data: what every stage reads and writes, with serde on the wire.

pub mod constraint;
pub mod control;
pub mod features;
pub mod gnss;
pub mod grid;
pub mod placed;
pub mod pose;
pub mod pose_graph;
pub mod raw;
pub mod relation;
pub mod scan;
pub mod station;
pub mod time;
pub mod world;

pub use constraint::{Constraint, ScanCovariance};
pub use control::ControlPoint;
pub use features::{Corner, Features, JumpEdge, LineSegment, Pole, Xy};
pub use gnss::{FixQuality, GnssFix, GnssHeading};
pub use grid::GridMessage;
pub use pose::{Cov3, FrameTransform, Pose2, PoseRecord, TruthPose, pose2, wrap_angle, xyt};
pub use raw::{Odometry, RawLine};
pub use relation::Relation;
pub use scan::Scan;
pub use station::Station;
