//! Parsing throughput of the text formats, on one core, from memory: the real CARMEN and
//! NMEA logs repeated to a large text, so the figure is the parser's, not the disk's.

use crate::harness::{best_of, report_rate};
use stopgo::io::text::{TextFile, numbered};
use stopgo::io::{Input, carmen, nmea};

/// Size of the repeated text, bytes.
const TARGET_BYTES: usize = 64 << 20;
/// Throughput floor from issue 4, MB/s.
const FLOOR_MB_S: f64 = 100.0;

fn repeated(path: &str) -> String {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let one = TextFile::read(&Input::Path(p))
        .expect("sample data is present")
        .text;
    one.repeat(TARGET_BYTES.div_ceil(one.len()))
}

fn rate(bytes: usize, secs: f64) -> f64 {
    bytes as f64 / secs / 1e6
}

pub fn carmen_parse() {
    let text = repeated("sample-data/real/carmen/intel-corrected.log.gz");
    let (t, log) = best_of(3, || {
        carmen::read("bench", numbered(&text), &Default::default()).expect("parses")
    });
    assert!(!log.scans.is_empty());
    report_rate(
        "formats: CARMEN (Intel) parse",
        rate(text.len(), t.as_secs_f64()),
        FLOOR_MB_S,
        "MB/s",
    );
}

pub fn nmea_parse() {
    let text = repeated("sample-data/real/nmea/skytraq-PX1172RH_DS.log");
    let (t, log) = best_of(3, || {
        nmea::read("bench", numbered(&text), &Default::default()).expect("parses")
    });
    assert!(!log.fixes.is_empty());
    report_rate(
        "formats: NMEA (SkyTraq, every line kept) parse",
        rate(text.len(), t.as_secs_f64()),
        FLOOR_MB_S,
        "MB/s",
    );
}
