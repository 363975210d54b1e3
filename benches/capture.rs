//! `capture` must keep up with the scanner: a UTM-30LX sends 40 scans/s, and each one is
//! decoded (checksums), clock-mapped and serialised on the recording thread.

use crate::harness::{best_of, report_time};
use std::time::Duration;
use stopgo::capture::clock::ClockMap;
use stopgo::io::scip::{self, ScipOptions};
use stopgo::io::text::numbered;

/// A tenth of the 25 ms between two scans, so the loop never falls behind.
const PER_SCAN_BUDGET: Duration = Duration::from_micros(2500);

pub fn scan() {
    let p =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sample-data/yard/raw/laser.scip");
    let text = std::fs::read_to_string(p).expect("sample data is present");
    let log = scip::read("bench", numbered(&text), &Default::default()).expect("parses");
    let geometry = log.geometry.expect("a PP reply");
    // One reply as the driver sees it: from the first scan echo to its blank line.
    let start = text.find("\nGD").expect("a GD reply") + 1;
    let end = start + text[start..].find("\n\n").expect("a blank line") + 2;
    let reply = &text[start..end];
    let options = ScipOptions {
        lenient: true,
        geometry: Some(geometry),
        ..Default::default()
    };
    const N: u64 = 400;
    let (t, bytes) = best_of(3, || {
        let mut clock = ClockMap::default();
        let mut bytes = 0;
        for k in 0..N {
            let mut got = scip::read("bench", numbered(reply), &options).expect("decodes");
            let s = got.scans.pop().expect("one scan");
            let ms = clock.unwrap_ms(s.timestamp_ms.wrapping_add(25 * k as u32));
            clock.push(ms, 1_000_000_000 + k * 25_000_000);
            let mut scan = s.scan;
            scan.stamp_ns = clock.to_host(ms).expect("a pair");
            bytes += serde_json::to_vec(&scan).expect("serialises").len();
        }
        bytes
    });
    assert!(bytes > 0);
    report_time(
        "capture: decode + clock-map + serialise one 1081-beam scan",
        t / N as u32,
        PER_SCAN_BUDGET,
    );
}
