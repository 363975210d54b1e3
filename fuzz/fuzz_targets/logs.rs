//! Every raw-log reader behind `ingest` (CARMEN, SCIP 2.0, NMEA 0183, GSI, the CSV forms,
//! ROS 1 bags, gzip), detected from the bytes as `ingest` does, strict and lenient, and
//! each format forced on them as `--format` does.
#![no_main]

use libfuzzer_sys::fuzz_target;
use stopgo::io::detect::Format;
use stopgo::io::logs::{LogOptions, read_logs};

const FORMATS: [Format; 7] = [
    Format::Carmen,
    Format::Scip,
    Format::Nmea,
    Format::Gsi,
    Format::CsvPoints,
    Format::CsvScans,
    Format::CsvFixes,
];

fuzz_target!(|data: &[u8]| {
    let inputs = [("fuzz".to_string(), data.to_vec())];
    for lenient in [false, true] {
        let detected = LogOptions {
            lenient,
            ..LogOptions::default()
        };
        let _ = read_logs(&inputs, &detected);
    }
    // The first byte picks the forced format, so one run stays one reader's work.
    let format = FORMATS[data.first().map_or(0, |b| *b as usize) % FORMATS.len()];
    let forced = LogOptions {
        format: Some(format),
        lenient: true,
        ..LogOptions::default()
    };
    let _ = read_logs(&inputs, &forced);
});
