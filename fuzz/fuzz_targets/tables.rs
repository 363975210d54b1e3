//! The small tables users write by hand: station lists, waypoints, CSV perimeters and
//! the relations files of `compare --relations`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = stopgo::io::world::parse_stations("fuzz", &text, 60.0);
    let _ = stopgo::io::world::parse_waypoints("fuzz", &text);
    let _ = stopgo::io::csv::read_perimeters("fuzz", stopgo::io::text::numbered(&text));
    let _ = stopgo::io::relations::parse("fuzz", &text);
});
