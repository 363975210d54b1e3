//! Turning a recording into stations: where the trolley rested, and one scan per rest
//! fused from its sweeps.

use crate::error::{Error, Result};
use crate::model::{GnssFix, Odometry, Scan, Station};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// How the recording is cut into stations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StationMode {
    /// Rest detected from consecutive sweeps that agree within noise and odometry at rest.
    Auto,
    /// Every sweep is a station (continuous robot logs).
    PerScan,
    /// The station markers recorded by `capture`.
    Markers,
    /// A new station wherever consecutive sweeps are more than this many seconds apart.
    Gap(f64),
}

impl std::str::FromStr for StationMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(StationMode::Auto),
            "per-scan" => Ok(StationMode::PerScan),
            "markers" => Ok(StationMode::Markers),
            _ => s
                .strip_prefix("gap=")
                .and_then(|g| g.parse::<f64>().ok())
                .filter(|g| *g > 0.0)
                .map(StationMode::Gap)
                .ok_or_else(|| format!("`{s}`: expected auto, per-scan, markers or gap=SECONDS")),
        }
    }
}

/// Parameters of rest detection and fusion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Range σ assumed for the agreement test when sweeps carry none, m.
    pub range_sigma: f64,
    /// Two sweeps are of one rest when at least this share of the beams both see agree
    /// within 5σ + 1 cm.
    pub agree_share: f64,
    /// Odometry moving more than this between two sweeps means the trolley moved, m.
    pub odometry_rest_m: f64,
    /// Sweeps further apart in time than this never share a rest, s.
    pub max_gap_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            range_sigma: 0.03,
            agree_share: 0.9,
            odometry_rest_m: 0.01,
            max_gap_s: 600.0,
        }
    }
}

fn agree(a: &Scan, b: &Scan, p: &Params) -> bool {
    if a.ranges.len() != b.ranges.len() {
        return false;
    }
    let tol = 5.0 * p.range_sigma + 0.01;
    let (mut both, mut same) = (0usize, 0usize);
    for i in 0..a.ranges.len() {
        if a.is_valid(i) && b.is_valid(i) {
            both += 1;
            if f64::from((a.ranges[i] - b.ranges[i]).abs()) <= tol {
                same += 1;
            }
        }
    }
    both > 0 && same as f64 >= p.agree_share * both as f64
}

/// The odometry reading at or just before `t`.
fn odometry_at(odometry: &[Odometry], t: u64) -> Option<&Odometry> {
    let i = odometry.partition_point(|o| o.stamp_ns <= t);
    odometry.get(i.checked_sub(1)?)
}

/// Whether odometry moved more than `rest_m` between two times.
pub fn odometry_moved(odometry: &[Odometry], a: u64, b: u64, rest_m: f64) -> bool {
    match (odometry_at(odometry, a), odometry_at(odometry, b)) {
        (Some(oa), Some(ob)) => (ob.x - oa.x).hypot(ob.y - oa.y) > rest_m,
        _ => false,
    }
}

/// Cuts time-ordered sweeps into rests: ranges of sweep indices. In `auto` mode,
/// `moved(t_a, t_b)` tells whether other sensors (odometry, GNSS) saw the trolley move
/// between two sweeps: sweeps alone cannot tell a move along a corridor from a rest.
pub fn cut(
    scans: &[Scan],
    mode: &StationMode,
    p: &Params,
    moved: impl Fn(u64, u64) -> bool,
) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    let mut start = 0;
    for i in 1..=scans.len() {
        let split = i == scans.len() || {
            let (a, b) = (&scans[i - 1], &scans[i]);
            let dt = b.stamp_ns.saturating_sub(a.stamp_ns) as f64 * 1e-9;
            match mode {
                StationMode::PerScan | StationMode::Markers => true,
                StationMode::Gap(g) => dt > *g,
                StationMode::Auto => {
                    dt > p.max_gap_s || moved(a.stamp_ns, b.stamp_ns) || !agree(a, b, p)
                }
            }
        };
        if split && i > start {
            out.push(start..i);
            start = i;
        }
    }
    out
}

/// Median of χ²_d / d, the factor between the median of sample variances with d degrees
/// of freedom and σ² (exact for d = 1, 2; Wilson-Hilferty beyond).
fn chi2_median_over_dof(d: usize) -> f64 {
    match d {
        1 => 0.454_936,
        2 => std::f64::consts::LN_2,
        _ => (1.0 - 2.0 / (9.0 * d as f64)).powi(3),
    }
}

/// Fuses the sweeps of one rest beam by beam.
///
/// The scanner's σ is estimated once for the station, robustly: the median of the
/// per-beam sample variances, scaled by the median of χ²/dof (mixed pixels and outliers
/// do not inflate it as a mean would). Returns more than 4σ from a beam's median are then
/// rejected and the rest averaged; each beam's σ is that σ over √(returns used). A beam
/// is kept only if at least half of the sweeps returned on it.
pub fn fuse(sweeps: &[Scan]) -> Scan {
    let first = &sweeps[0];
    let n = first.ranges.len();
    let returns = |i: usize| -> Vec<f64> {
        let mut v: Vec<f64> = sweeps
            .iter()
            .filter(|s| s.ranges.len() == n && s.is_valid(i))
            .map(|s| f64::from(s.ranges[i]))
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let per_beam: Vec<Vec<f64>> = (0..n).map(returns).collect();
    let mut scaled_variances: Vec<f64> = per_beam
        .iter()
        .filter(|v| v.len() >= 2)
        .map(|v| {
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
            var / chi2_median_over_dof(v.len() - 1)
        })
        .collect();
    let sigma = if scaled_variances.is_empty() {
        None
    } else {
        let mid = scaled_variances.len() / 2;
        let (_, m, _) = scaled_variances.select_nth_unstable_by(mid, f64::total_cmp);
        Some(m.sqrt())
    };
    let mut ranges = vec![0.0f32; n];
    let mut range_sigma = Vec::with_capacity(if sigma.is_some() { n } else { 0 });
    for (i, v) in per_beam.iter().enumerate() {
        let keep = !v.is_empty() && 2 * v.len() >= sweeps.len();
        let (mean, used) = if keep {
            let median = v[v.len() / 2];
            // A floor of 1 mm keeps returns that differ only by rounding.
            let limit = 4.0 * sigma.unwrap_or(0.0).max(1e-3);
            let inliers: Vec<f64> = v
                .iter()
                .copied()
                .filter(|x| (x - median).abs() <= limit)
                .collect();
            (
                inliers.iter().sum::<f64>() / inliers.len() as f64,
                inliers.len(),
            )
        } else {
            (0.0, 0)
        };
        ranges[i] = mean as f32;
        if let Some(s) = sigma {
            range_sigma.push(if used > 0 {
                (s / (used as f64).sqrt()) as f32
            } else {
                0.0
            });
        }
    }
    Scan {
        ranges,
        range_sigma,
        intensities: Vec::new(),
        ..first.clone()
    }
}

/// Stations from cut rests: ids in order, names `S1`, `S2`, … unless given.
pub fn stations(scans: &[Scan], rests: &[Range<usize>], names: &[String]) -> Vec<Station> {
    rests
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let sweeps = &scans[r.clone()];
            Station {
                id: k as u32,
                name: names
                    .get(k)
                    .cloned()
                    .unwrap_or_else(|| format!("S{}", k + 1)),
                start_ns: sweeps[0].stamp_ns,
                end_ns: sweeps[sweeps.len() - 1].stamp_ns,
                scans_fused: sweeps.len() as u32,
                scan: Some(fuse(sweeps)),
            }
        })
        .collect()
}

/// The fix at or just before `t`.
fn fix_at(fixes: &[GnssFix], t: u64) -> Option<&GnssFix> {
    let i = fixes.partition_point(|f| f.stamp_ns <= t);
    fixes.get(i.checked_sub(1)?)
}

/// Whether an antenna's fixes moved between two times by more than their noise allows
/// (5σ of each plus 2 cm).
pub fn gnss_moved(fixes: &[GnssFix], a: u64, b: u64) -> bool {
    let (Some(fa), Some(fb)) = (fix_at(fixes, a), fix_at(fixes, b)) else {
        return false;
    };
    let (m, n) = crate::algo::simulate::radii(fa.latitude);
    let dn = (fb.latitude - fa.latitude).to_radians() * m;
    let de = (fb.longitude - fa.longitude).to_radians() * n * fa.latitude.to_radians().cos();
    let sigma = |f: &GnssFix| {
        let (e, n) = f.sigma_en();
        e.max(n)
    };
    de.hypot(dn) > 5.0 * (sigma(fa) + sigma(fb)) + 0.02
}

/// The stations of a recording, cut as `mode` says: at the markers `capture` recorded
/// (`Markers`; an error without them), or at the rests its sweeps show, where neither the
/// odometry nor the first antenna's fixes moved.
///
/// # Errors
/// `Markers` on a recording that holds none.
pub fn stations_of(
    scans: &[Scan],
    mode: &StationMode,
    markers: &[Station],
    odometry: &[Odometry],
    fixes: &[GnssFix],
    p: &Params,
) -> Result<Vec<Station>> {
    if *mode == StationMode::Markers {
        if markers.is_empty() {
            return Err(Error::parameter(
                "--stations markers",
                "the inputs hold no station markers",
            ));
        }
        return Ok(stations_from_markers(scans, markers));
    }
    let rests = cut(scans, mode, p, |ta, tb| {
        odometry_moved(odometry, ta, tb, p.odometry_rest_m) || gnss_moved(fixes, ta, tb)
    });
    Ok(stations(scans, &rests, &[]))
}

/// Stations from `capture`'s markers: each marker's sweeps fused, its id and name kept.
/// A marker with no sweep inside its interval stays a bare marker.
pub fn stations_from_markers(scans: &[Scan], markers: &[Station]) -> Vec<Station> {
    markers
        .iter()
        .map(|m| {
            let lo = scans.partition_point(|s| s.stamp_ns < m.start_ns);
            let hi = scans.partition_point(|s| s.stamp_ns <= m.end_ns);
            let sweeps = &scans[lo..hi];
            Station {
                scans_fused: sweeps.len() as u32,
                scan: (!sweeps.is_empty()).then(|| fuse(sweeps)),
                ..m.clone()
            }
        })
        .collect()
}
