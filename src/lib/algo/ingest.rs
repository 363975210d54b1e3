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

/// The share of the beams both sweeps returned on whose ranges agree within 5σ + 1 cm;
/// `None` when the sweeps are of different scanners or share no return.
fn agreement(a: &Scan, b: &Scan, p: &Params) -> Option<f64> {
    if a.ranges.len() != b.ranges.len() {
        return None;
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
    (both > 0).then(|| same as f64 / both as f64)
}

/// The two of time-ordered `readings` that tell whether the trolley moved between the
/// times `a` and `b`: the first and the last stamped within `[a, b]` when there are two,
/// else those at or just before each. A reading from before `a` can date from the arrival
/// (a 1 Hz receiver's last fix is up to a second old) and would cut a rest that began
/// between it and the sweep; but sweeps closer together than the readings have at most
/// one between them, and only the readings before them show a move.
///
/// With `Between::AtOrBefore` only the readings at or before each are used: a marker's
/// sweeps, which `capture` stamped at rest, keep the test they were recorded with.
fn readings_around<T>(
    readings: &[T],
    stamp: impl Fn(&T) -> u64,
    a: u64,
    b: u64,
    between: Between,
) -> Option<(&T, &T)> {
    let i = readings.partition_point(|r| stamp(r) < a);
    let j = readings.partition_point(|r| stamp(r) <= b);
    if between == Between::FirstAndLast && j >= i + 2 {
        return Some((&readings[i], &readings[j - 1]));
    }
    let at_or_before = |t: u64| {
        let k = readings.partition_point(|r| stamp(r) <= t);
        readings.get(k.checked_sub(1)?)
    };
    Some((at_or_before(a)?, at_or_before(b)?))
}

/// Which readings tell a move between two sweeps ([`readings_around`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Between {
    /// The first and the last between them where there are two.
    FirstAndLast,
    /// Those at or before each.
    AtOrBefore,
}

/// Whether odometry moved more than `rest_m` between two times.
pub fn odometry_moved(
    odometry: &[Odometry],
    a: u64,
    b: u64,
    rest_m: f64,
    between: Between,
) -> bool {
    readings_around(odometry, |o| o.stamp_ns, a, b, between)
        .is_some_and(|(oa, ob)| (ob.x - oa.x).hypot(ob.y - oa.y) > rest_m)
}

/// Why two consecutive sweeps cannot be of one rest, if they cannot.
fn moved_between(
    a: &Scan,
    b: &Scan,
    p: &Params,
    moved: &impl Fn(u64, u64) -> bool,
) -> Option<String> {
    if moved(a.stamp_ns, b.stamp_ns) {
        return Some("the odometry or the GNSS moved".into());
    }
    match agreement(a, b, p) {
        None => Some("they share no return".into()),
        Some(share) if share < p.agree_share => Some(format!(
            "{:.0} % of their beams agree (at rest: at least {:.0} %)",
            100.0 * share,
            100.0 * p.agree_share
        )),
        Some(_) => None,
    }
}

/// Rests cut from time-ordered sweeps, with a warning for each cut that the mode alone
/// would not have made.
pub struct Rests {
    /// Ranges of sweep indices, one a rest.
    pub rests: Vec<Range<usize>>,
    pub warnings: Vec<String>,
}

/// Cuts time-ordered sweeps into rests. `moved(t_a, t_b)` tells whether other sensors
/// (odometry, GNSS) saw the trolley move between two sweeps: sweeps alone cannot tell a
/// move along a corridor from a rest. `gap=` cuts where the sweeps are further apart in
/// time, and also wherever they show the trolley moved: a dwell longer than the move
/// between two stations would otherwise fuse two set-ups into one scan, a station that
/// is no place at all.
pub fn cut(
    scans: &[Scan],
    mode: &StationMode,
    p: &Params,
    moved: impl Fn(u64, u64) -> bool,
) -> Rests {
    let mut out = Rests {
        rests: Vec::new(),
        warnings: Vec::new(),
    };
    let since_start = |s: &Scan| s.stamp_ns.saturating_sub(scans[0].stamp_ns) as f64 * 1e-9;
    let mut start = 0;
    for i in 1..=scans.len() {
        let split = i == scans.len() || {
            let (a, b) = (&scans[i - 1], &scans[i]);
            let dt = b.stamp_ns.saturating_sub(a.stamp_ns) as f64 * 1e-9;
            match mode {
                StationMode::PerScan | StationMode::Markers => true,
                StationMode::Gap(g) if dt > *g => true,
                StationMode::Gap(g) => match moved_between(a, b, p, &moved) {
                    Some(why) => {
                        out.warnings.push(format!(
                            "--stations gap={g}: the sweeps at {:.1} s and {:.1} s are {dt:.1} s \
                             apart, but {why}: a new station starts at {:.1} s",
                            since_start(a),
                            since_start(b),
                            since_start(b)
                        ));
                        true
                    }
                    None => false,
                },
                StationMode::Auto => dt > p.max_gap_s || moved_between(a, b, p, &moved).is_some(),
            }
        };
        if split && i > start {
            out.rests.push(start..i);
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

/// Whether an antenna's fixes moved between two times by more than their noise allows
/// (5σ of each plus 2 cm).
pub fn gnss_moved(fixes: &[GnssFix], a: u64, b: u64, between: Between) -> bool {
    let Some((fa, fb)) = readings_around(fixes, |f| f.stamp_ns, a, b, between) else {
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
/// odometry nor the first antenna's fixes moved. The warnings name the cuts the mode
/// alone would not have made.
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
) -> Result<(Vec<Station>, Vec<String>)> {
    let moved = |between| {
        move |ta, tb| {
            odometry_moved(odometry, ta, tb, p.odometry_rest_m, between)
                || gnss_moved(fixes, ta, tb, between)
        }
    };
    if *mode == StationMode::Markers {
        if markers.is_empty() {
            return Err(Error::parameter(
                "--stations markers",
                "the inputs hold no station markers",
            ));
        }
        return Ok(stations_from_markers(
            scans,
            markers,
            p,
            moved(Between::AtOrBefore),
        ));
    }
    let moved = moved(Between::FirstAndLast);
    let cut = cut(scans, mode, p, moved);
    Ok((stations(scans, &cut.rests, &[]), cut.warnings))
}

/// Stations from `capture`'s markers: each marker's sweeps fused, its id and name kept.
/// A marker with no sweep inside its interval stays a bare marker. Where its sweeps show
/// the trolley moved during the marker, only its longest rest (the first of equals) is
/// fused, and a warning says so: sweeps of two places fused are no scan of either.
fn stations_from_markers(
    scans: &[Scan],
    markers: &[Station],
    p: &Params,
    moved: impl Fn(u64, u64) -> bool,
) -> (Vec<Station>, Vec<String>) {
    let mut warnings = Vec::new();
    let stations = markers
        .iter()
        .map(|m| {
            let lo = scans.partition_point(|s| s.stamp_ns < m.start_ns);
            let hi = scans.partition_point(|s| s.stamp_ns <= m.end_ns);
            let mut sweeps = &scans[lo..hi];
            let rests = cut(sweeps, &StationMode::Auto, p, &moved).rests;
            if rests.len() > 1 {
                let longest = rests
                    .iter()
                    .rev()
                    .max_by_key(|r| r.len())
                    .cloned()
                    .unwrap_or(0..sweeps.len());
                warnings.push(format!(
                    "station {}: its sweeps show the trolley moved during it ({} rests); \
                     fused its longest rest, {} of {} sweeps",
                    m.name,
                    rests.len(),
                    longest.len(),
                    sweeps.len()
                ));
                sweeps = &sweeps[longest];
            }
            Station {
                scans_fused: sweeps.len() as u32,
                scan: (!sweeps.is_empty()).then(|| fuse(sweeps)),
                ..m.clone()
            }
        })
        .collect();
    (stations, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sweep of 5 beams at `t` seconds, every range `r` m plus 0.1 m a beam.
    fn sweep(t: f64, r: f32) -> Scan {
        Scan {
            stamp_ns: (t * 1e9) as u64,
            frame_id: "laser".into(),
            start_angle: 0.0,
            angle_step: 0.1,
            ranges: (0..5).map(|k| r + 0.1 * k as f32).collect(),
            intensities: Vec::new(),
            range_min: 0.1,
            range_max: 30.0,
            range_sigma: Vec::new(),
        }
    }

    /// A bare marker from 0 s to `end_s`.
    fn marker(id: u32, name: &str, end_s: u64) -> Station {
        Station {
            id,
            name: name.into(),
            start_ns: 0,
            end_ns: end_s * 1_000_000_000,
            scans_fused: 0,
            scan: None,
        }
    }

    #[test]
    fn a_marker_the_trolley_moved_in_fuses_its_longest_rest_only() {
        // Two sweeps at one place, then three at another 2 m further, one marker round all.
        let scans: Vec<Scan> = [(0.0, 1.0), (1.0, 1.0), (2.0, 3.0), (3.0, 3.0), (4.0, 3.0)]
            .iter()
            .map(|&(t, r)| sweep(t, r))
            .collect();
        let (stations, warnings) =
            stations_from_markers(&scans, &[marker(7, "P7", 4)], &Params::default(), |_, _| {
                false
            });
        assert_eq!(stations.len(), 1);
        assert_eq!(stations[0].id, 7, "the marker's id is kept");
        assert_eq!(stations[0].scans_fused, 3);
        let fused = stations[0].scan.as_ref().unwrap();
        assert!((fused.ranges[0] - 3.0).abs() < 1e-6, "{:?}", fused.ranges);
        assert_eq!(
            warnings,
            [
                "station P7: its sweeps show the trolley moved during it (2 rests); fused its \
              longest rest, 3 of 5 sweeps"
            ]
        );
    }

    /// A fix at `t` s, `north_m` north of 45° N, σ 10 mm.
    fn fix(t: f64, north_m: f64) -> GnssFix {
        let (m, _) = crate::algo::simulate::radii(45.0);
        let mut covariance = [0.0; 9];
        (covariance[0], covariance[4], covariance[8]) = (1e-4, 1e-4, 4e-4);
        GnssFix {
            stamp_ns: (t * 1e9) as u64,
            antenna: "scanner".into(),
            latitude: 45.0 + (north_m / m).to_degrees(),
            longitude: 10.0,
            altitude: 100.0,
            position_covariance: covariance,
            position_covariance_type: crate::model::gnss::covariance_type::DIAGONAL_KNOWN,
            quality: crate::model::gnss::FixQuality::RtkFixed,
            satellites: 18,
            hdop: None,
            sentence: String::new(),
        }
    }

    /// The stations `--stations auto` cuts from `scans` with the GNSS `fixes`, and the
    /// warnings.
    fn auto_rests(scans: &[Scan], fixes: &[GnssFix]) -> (Vec<Station>, Vec<String>) {
        stations_of(
            scans,
            &StationMode::Auto,
            &[],
            &[],
            fixes,
            &Params::default(),
        )
        .unwrap()
    }

    #[test]
    fn a_rest_starts_with_its_first_sweep_whatever_the_fix_before_it() {
        // The trolley arrives at 56.3 s; the 1 Hz fix at 56 s is still 0.4 m short of the
        // station, the sweeps at 56.8, 61.3 and 65.8 s and the fixes from 57 s are at rest.
        let mut fixes = vec![fix(55.0, -1.2), fix(56.0, -0.4)];
        fixes.extend((57..67).map(|t| fix(f64::from(t), 0.0)));
        let scans: Vec<Scan> = [56.8, 61.3, 65.8].iter().map(|&t| sweep(t, 2.0)).collect();
        let (stations, warnings) = auto_rests(&scans, &fixes);
        assert_eq!(stations.len(), 1, "{stations:?}");
        assert_eq!(stations[0].scans_fused, 3);
        assert!(warnings.is_empty(), "{warnings:?}");
        // A move between two sweeps is still seen.
        fixes.extend((67..72).map(|t| fix(f64::from(t), 3.0)));
        let scans: Vec<Scan> = [56.8, 61.3, 65.8, 70.3]
            .iter()
            .map(|&t| sweep(t, 2.0))
            .collect();
        let (stations, _) = auto_rests(&scans, &fixes);
        assert_eq!(stations.len(), 2, "{stations:?}");
    }

    #[test]
    fn a_move_shows_between_sweeps_faster_than_the_fixes() {
        // A 10 Hz scanner whose sweeps all look alike (a corridor) and 1 Hz fixes: at rest
        // for 3 s, then moving 0.5 m/s for 4 s, then at rest again.
        let north = |t: f64| 0.5 * (t - 3.0).clamp(0.0, 4.0);
        let fixes: Vec<GnssFix> = (0..11)
            .map(|t| fix(f64::from(t), north(f64::from(t))))
            .collect();
        let scans: Vec<Scan> = (0..100)
            .map(|k| sweep(0.05 + 0.1 * f64::from(k), 2.0))
            .collect();
        let (stations, _) = auto_rests(&scans, &fixes);
        let longest = stations.iter().map(|s| s.scans_fused).max().unwrap();
        assert!(stations.len() >= 3 && longest <= 40, "{stations:?}");
    }

    #[test]
    fn a_marker_at_rest_fuses_every_sweep_without_a_warning() {
        let scans: Vec<Scan> = (0..4).map(|k| sweep(f64::from(k), 2.0)).collect();
        let (stations, warnings) =
            stations_from_markers(&scans, &[marker(0, "S1", 3)], &Params::default(), |_, _| {
                false
            });
        assert_eq!(stations[0].scans_fused, 4);
        assert!(warnings.is_empty(), "{warnings:?}");
    }
}
