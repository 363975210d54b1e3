//! The topic names of a survey file.

pub const SCAN: &str = "/scan";
pub const STATIONS: &str = "/stations";
pub const FEATURES: &str = "/features";
pub const CONSTRAINTS: &str = "/constraints";
pub const SCAN_COVARIANCE: &str = "/scan_covariance";
pub const POSES: &str = "/poses";
pub const TF: &str = "/tf";
pub const CONTROL: &str = "/control";
pub const ODOM: &str = "/odom";
pub const GRID: &str = "/grid";
/// Prefix of the per-antenna fix channels, `/gnss/<antenna>`.
pub const GNSS_PREFIX: &str = "/gnss/";
/// Prefix of the raw text channels, `/raw/<source>`.
pub const RAW_PREFIX: &str = "/raw/";

/// The fix channel of an antenna.
pub fn gnss(antenna: &str) -> String {
    format!("{GNSS_PREFIX}{antenna}")
}

/// The heading channel of a dual-antenna receiver whose primary antenna is `antenna`.
pub fn gnss_heading(antenna: &str) -> String {
    format!("{GNSS_PREFIX}{antenna}/heading")
}

/// Whether `topic` is `pattern`, or lies under it when `pattern` ends in `/`.
pub fn matches(pattern: &str, topic: &str) -> bool {
    if pattern.ends_with('/') {
        topic.starts_with(pattern)
    } else {
        topic == pattern
    }
}
