//! The JSON Schemas of our channels, compiled in from `schemas/` (file stem = schema name).

/// A schema: its name (as in MCAP) and its JSON text.
#[derive(Debug, Clone, Copy)]
pub struct SchemaDef {
    pub name: &'static str,
    pub text: &'static str,
}

macro_rules! schemas {
    ($($name:literal),* $(,)?) => {
        /// Every schema stopgo writes.
        pub const SCHEMAS: &[SchemaDef] = &[
            $(SchemaDef {
                name: $name,
                text: include_str!(concat!("../../../../schemas/", $name, ".json")),
            }),*
        ];
    };
}

schemas!(
    "foxglove.LaserScan",
    "foxglove.LocationFix",
    "foxglove.FrameTransform",
    "stopgo.Station",
    "stopgo.Features",
    "stopgo.Constraint",
    "stopgo.ScanCovariance",
    "stopgo.Pose",
    "stopgo.ControlPoint",
    "stopgo.RawLine",
    "stopgo.Odometry",
    "stopgo.GnssHeading",
    "foxglove.Grid",
);

/// The schema of that name, if we know it.
pub fn schema(name: &str) -> Option<&'static SchemaDef> {
    SCHEMAS.iter().find(|s| s.name == name)
}
