//! Sensor time → host time: the scanner stamps each scan with its own 24-bit millisecond
//! counter, the host knows only when the bytes arrived. Arrival = sensor instant mapped to
//! host time + a transfer delay that is never negative and often near its minimum.
//!
//! Method (Moon, Skelly & Towsley 1999, "Estimation and removal of clock skew from network
//! delay measurements"): the line `host = a + b·sensor` that lies below every
//! (sensor, arrival) pair and is as close to them as possible — minimise Σ(hᵢ − a − b·sᵢ)
//! subject to hᵢ ≥ a + b·sᵢ. The optimum is the edge of the pairs' lower convex hull (the
//! minimum-delay envelope) that spans the mean sensor time. Late arrivals (a busy USB bus,
//! a loaded host) only lie above the envelope and cannot pull it, which is what makes the
//! fit robust where least squares would be biased by every delay. The estimate maps to the
//! earliest possible arrival, so the constant part of the transfer delay stays in `a`.
//!
//! While the span of sensor times is short the hull's slope is poorly determined, so a
//! slope beyond ±[`MAX_DRIFT_PPM`] of nominal is replaced by the nominal slope bounded by
//! that drift and the offset refitted below all pairs.

use serde::{Deserialize, Serialize};

/// Drift a scanner's crystal can have, parts per million; slopes beyond are noise.
pub const MAX_DRIFT_PPM: f64 = 200.0;
/// The counter wraps at 2²⁴ ms (4.66 h).
const WRAP_MS: u64 = 1 << 24;
const NS_PER_MS: f64 = 1e6;

/// The mapping's state: the lower hull of (sensor ms, host ns − first host ns) pairs.
#[derive(Debug, Clone, Default)]
pub struct ClockMap {
    /// Host ns of the first pair: all host times are kept relative to it.
    origin_ns: u64,
    /// Unwrapping of the 24-bit counter.
    last_raw_ms: Option<u32>,
    wraps: u64,
    hull: Vec<(f64, f64)>,
    count: u64,
    sum_sensor_ms: f64,
    /// Every pair, for the delays above the envelope in the fit's summary.
    pairs: Vec<(f64, f64)>,
}

/// The fitted relation, for the recording's metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClockFit {
    /// Pairs used.
    pub pairs: u64,
    /// Host time (ns since 1970) at sensor time 0 of the unwrapped counter.
    pub offset_ns: f64,
    /// Host ns per sensor ms minus 1e6, in parts per million: negative when the sensor
    /// clock runs fast.
    pub drift_ppm: f64,
    /// Arrival delay above the envelope, ms: median and maximum (transfer jitter).
    pub delay_median_ms: f64,
    pub delay_max_ms: f64,
    /// Whether the slope was bounded by [`MAX_DRIFT_PPM`] (a short recording).
    pub slope_bounded: bool,
}

impl ClockMap {
    /// Unwraps a 24-bit counter reading into ms since the first one's epoch.
    pub fn unwrap_ms(&mut self, raw_ms: u32) -> f64 {
        let raw = raw_ms & (WRAP_MS as u32 - 1);
        if let Some(last) = self.last_raw_ms {
            // A step back by more than half the range is a wrap, a small one is jitter.
            if u64::from(last) > u64::from(raw) + WRAP_MS / 2 {
                self.wraps += 1;
            }
        }
        self.last_raw_ms = Some(raw);
        (self.wraps * WRAP_MS + u64::from(raw)) as f64
    }

    /// Adds one (unwrapped sensor ms, host arrival ns) pair.
    pub fn push(&mut self, sensor_ms: f64, host_ns: u64) {
        if self.count == 0 {
            self.origin_ns = host_ns;
        }
        let p = (sensor_ms, host_ns as f64 - self.origin_ns as f64);
        self.count += 1;
        self.sum_sensor_ms += sensor_ms;
        self.pairs.push(p);
        // Monotone chain: sensor time only grows, so the lower hull updates in amortised O(1).
        if self.hull.last().is_some_and(|&(s, _)| p.0 <= s) {
            // A repeated or stepped-back stamp: keep the earlier arrival of the two.
            let last = self.hull.len() - 1;
            if p.0 == self.hull[last].0 && p.1 < self.hull[last].1 {
                self.hull[last] = p;
            }
            return;
        }
        while self.hull.len() >= 2 {
            let (o, a) = (
                self.hull[self.hull.len() - 2],
                self.hull[self.hull.len() - 1],
            );
            let cross = (a.0 - o.0) * (p.1 - o.1) - (a.1 - o.1) * (p.0 - o.0);
            if cross <= 0.0 {
                self.hull.pop();
            } else {
                break;
            }
        }
        self.hull.push(p);
    }

    /// (a, b, bounded) of `host_rel = a + b·sensor`, or `None` before the first pair.
    fn line(&self) -> Option<(f64, f64, bool)> {
        let &(s0, h0) = self.hull.first()?;
        let mean = self.sum_sensor_ms / self.count as f64;
        let (anchor, slope) = if self.hull.len() < 2 {
            ((s0, h0), NS_PER_MS)
        } else {
            let i = self
                .hull
                .partition_point(|&(s, _)| s <= mean)
                .clamp(1, self.hull.len() - 1);
            let (p, q) = (self.hull[i - 1], self.hull[i]);
            (p, (q.1 - p.1) / (q.0 - p.0))
        };
        let bound = NS_PER_MS * MAX_DRIFT_PPM * 1e-6;
        let clamped = slope.clamp(NS_PER_MS - bound, NS_PER_MS + bound);
        if clamped == slope && self.hull.len() >= 2 {
            return Some((anchor.1 - slope * anchor.0, slope, false));
        }
        // The highest line of the bounded slope below every pair (a hull vertex holds it).
        let offset = self
            .hull
            .iter()
            .map(|&(s, h)| h - clamped * s)
            .fold(f64::INFINITY, f64::min);
        Some((offset, clamped, true))
    }

    /// Host time (ns since 1970) of an unwrapped sensor time, from the pairs so far.
    pub fn to_host(&self, sensor_ms: f64) -> Option<u64> {
        let (a, b, _) = self.line()?;
        let rel = a + b * sensor_ms;
        Some((self.origin_ns as f64 + rel).round().max(0.0) as u64)
    }

    /// The inverse: the sensor time (unwrapped ms) of a host time.
    pub fn to_sensor(&self, host_ns: u64) -> Option<f64> {
        let (a, b, _) = self.line()?;
        Some((host_ns as f64 - self.origin_ns as f64 - a) / b)
    }

    /// The fit so far.
    pub fn fit(&self) -> Option<ClockFit> {
        let (a, b, bounded) = self.line()?;
        let mut delays: Vec<f64> = self
            .pairs
            .iter()
            .map(|&(s, h)| (h - a - b * s) / NS_PER_MS)
            .collect();
        delays.sort_by(f64::total_cmp);
        Some(ClockFit {
            pairs: self.count,
            offset_ns: self.origin_ns as f64 + a,
            drift_ppm: (b / NS_PER_MS - 1.0) * 1e6,
            delay_median_ms: delays[delays.len() / 2],
            delay_max_ms: delays[delays.len() - 1],
            slope_bounded: bounded,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Exp};

    /// A sensor 80 ppm fast, 3 ms of fixed delay and exponential jitter (mean 2 ms, with
    /// 5 % of arrivals 20–50 ms late): the envelope recovers drift and the earliest arrival.
    #[test]
    fn recovers_drift_and_offset_despite_late_arrivals() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let jitter = Exp::new(0.5).unwrap();
        let host0 = 1_715_677_200_000_000_000u64;
        let drift = 80e-6;
        let mut map = ClockMap::default();
        // 10 minutes of scans at 40 Hz, sensor counter starting near its wrap.
        let start_ms = (1u32 << 24) - 60_000;
        for k in 0..24_000u64 {
            let sensor_true_ms = 25.0 * k as f64;
            let raw = start_ms.wrapping_add(sensor_true_ms as u32) & 0x00FF_FFFF;
            let s = map.unwrap_ms(raw);
            let late = if rng.random::<f64>() < 0.05 {
                rng.random_range(20.0..50.0)
            } else {
                0.0
            };
            let delay_ms = 3.0 + jitter.sample(&mut rng) + late;
            let host = host0 as f64 + (sensor_true_ms * (1.0 + drift) + delay_ms) * NS_PER_MS;
            map.push(s, host as u64);
        }
        let fit = map.fit().unwrap();
        assert!((fit.drift_ppm - 80.0).abs() < 1.0, "{fit:?}");
        assert!(!fit.slope_bounded);
        // The envelope sits at the minimum delay (3 ms), within the jitter's lower tail.
        let first = map.to_host(f64::from(start_ms)).unwrap();
        let err_ms = (first as f64 - host0 as f64) / NS_PER_MS - 3.0;
        assert!(err_ms.abs() < 0.1, "offset error {err_ms} ms");
        assert!(
            fit.delay_median_ms > 1.0 && fit.delay_median_ms < 2.0,
            "{fit:?}"
        );
    }

    #[test]
    fn to_sensor_inverts_to_host() {
        let mut map = ClockMap::default();
        for k in 0..100u64 {
            map.push(
                k as f64 * 100.0,
                5_000_000_000 + k * 100_004_000 + (k % 3) * 1_000_000,
            );
        }
        for s in [0.0, 1234.5, 9_999.0, 50_000.0] {
            let h = map.to_host(s).unwrap();
            assert!((map.to_sensor(h).unwrap() - s).abs() < 1e-3, "{s}");
        }
    }

    #[test]
    fn a_short_recording_keeps_the_nominal_rate() {
        let mut map = ClockMap::default();
        // Two scans 25 ms apart with 4 ms of jitter would give a 16 % slope.
        map.push(0.0, 1_000_000_000);
        map.push(25.0, 1_029_000_000);
        let fit = map.fit().unwrap();
        assert!(fit.slope_bounded);
        assert!(fit.drift_ppm.abs() <= MAX_DRIFT_PPM + 1e-9);
        assert!(map.to_host(0.0).unwrap() <= 1_000_000_000);
    }

    #[test]
    fn the_counter_wrap_is_unwrapped() {
        let mut map = ClockMap::default();
        assert_eq!(map.unwrap_ms(0x00FF_FFF0), f64::from(0x00FF_FFF0u32));
        assert_eq!(map.unwrap_ms(0x10), (WRAP_MS + 0x10) as f64);
    }
}
