//! `stopgo ingest` end to end, as a user runs it: the real binary on the Intel log
//! (910 scans, 14 541 odometry lines, gzipped), one station per scan, survey written.

use crate::harness::{best_of, report_time};
use std::process::Command;
use std::time::Duration;

/// Issue 4: "ingesting the Intel log end to end takes well under a second".
const BUDGET: Duration = Duration::from_millis(500);

pub fn intel_per_scan() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let log = root.join("sample-data/real/carmen/intel-corrected.log.gz");
    let dir = std::env::temp_dir().join(format!("stopgo-bench-ingest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let out = dir.join("intel.mcap");
    let (t, ok) = best_of(3, || {
        Command::new(env!("CARGO_BIN_EXE_stopgo"))
            .args(["-q", "ingest", "--stations", "per-scan"])
            .arg(&log)
            .arg("-o")
            .arg(&out)
            .status()
            .expect("runs stopgo")
            .success()
    });
    assert!(ok, "stopgo ingest failed");
    std::fs::remove_dir_all(&dir).ok();
    report_time(
        "ingest: Intel log, per-scan stations, end to end",
        t,
        BUDGET,
    );
}
