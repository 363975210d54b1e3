//! Feature extraction: one 3600-beam scan on one core, and a survey's stations in parallel.

use crate::harness::{best_of, report_time};
use std::f64::consts::{PI, TAU};
use std::time::Duration;
use stopgo::algo::features::{Params, extract, extract_stations};
use stopgo::model::{Scan, Station};

/// A 3600-beam full-turn scan of a 6 m × 4 m room with a round pillar, deterministic noise
/// of about 2 mm (a fixed pattern: no random generator needed for timing).
fn room_scan(n: usize) -> Scan {
    let walls: Vec<(f64, f64)> = [2.3, 1.6, 3.7, 2.4]
        .iter()
        .enumerate()
        .map(|(k, &r)| (0.3 + k as f64 * PI / 2.0, r))
        .collect();
    let (cx, cy, rad) = (1.2, 0.5, 0.15);
    let step = TAU / n as f64;
    let ranges = (0..n)
        .map(|i| {
            let (s, c) = (-PI + step * i as f64).sin_cos();
            let mut t = walls
                .iter()
                .filter_map(|&(a, r)| {
                    let un = c * a.cos() + s * a.sin();
                    (un > 1e-9).then(|| r / un)
                })
                .fold(f64::INFINITY, f64::min);
            let uc = c * cx + s * cy;
            let disc = uc * uc - (cx * cx + cy * cy - rad * rad);
            if disc >= 0.0 && uc > disc.sqrt() {
                t = t.min(uc - disc.sqrt());
            }
            let noise = 0.002 * ((i * 7919 % 1000) as f64 / 500.0 - 1.0) * 1.7;
            (t + noise) as f32
        })
        .collect();
    Scan {
        stamp_ns: 0,
        frame_id: "laser".into(),
        start_angle: -PI,
        angle_step: step,
        ranges,
        intensities: Vec::new(),
        range_min: 0.05,
        range_max: 30.0,
        range_sigma: Vec::new(),
    }
}

pub fn one_scan() {
    let scan = room_scan(3600);
    let params = Params::default();
    let (t, f) = best_of(200, || extract(&scan, 0.002, &params));
    assert!(f.lines.len() >= 4, "the room's walls were not found");
    report_time(
        "features: one 3600-beam scan, one core",
        t,
        Duration::from_micros(200),
    );
}

pub fn survey() {
    let stations: Vec<Station> = (0..200u32)
        .map(|id| Station {
            id,
            name: format!("S{id}"),
            start_ns: u64::from(id),
            end_ns: u64::from(id),
            scans_fused: 1,
            scan: Some(room_scan(3600)),
        })
        .collect();
    let params = Params::default();
    let (t, out) = best_of(5, || extract_stations(&stations, 0.002, &params));
    assert_eq!(out.features.len(), stations.len());
    // The single-scan budget, shared over the machine's cores.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as u32;
    report_time(
        "features: 200 stations of 3600 beams, all cores",
        t,
        Duration::from_micros(200) * 200 / cores,
    );
}
