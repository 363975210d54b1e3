//! GeoJSON as `simulate --world`, `plan --explore` and `compare --perimeter` read it.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = stopgo::io::world::parse_world("fuzz", &text, None);
    let _ = stopgo::io::csv::read_geojson_perimeters("fuzz", &text);
});
