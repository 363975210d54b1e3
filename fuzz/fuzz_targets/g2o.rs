//! Pose graphs as `adjust --g2o` reads them, and their conversion to a problem.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(graph) = stopgo::io::g2o::Graph::parse("fuzz", &text) {
        let _ = graph.to_problem();
    }
});
