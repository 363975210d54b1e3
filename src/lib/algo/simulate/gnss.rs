//! GNSS receiver models: presets, time-correlated errors, outlier and float epochs.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// A GNSS receiver's error behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GnssModel {
    pub name: String,
    /// Horizontal standard deviation per axis (east, north), m.
    pub sigma_h: f64,
    /// Vertical standard deviation, m.
    pub sigma_v: f64,
    /// Correlation time of the error (first-order Gauss-Markov), s: consecutive epochs at
    /// 1 Hz are far from independent, so 600 epochs are not worth 600 measurements.
    pub correlation_s: f64,
    /// GGA quality indicator of a normal epoch (1 single, 2 DGPS, 4 RTK fixed, 5 float).
    pub quality: u8,
    pub satellites: u32,
    pub hdop: f64,
    /// Probability of an undetected multipath epoch: quality as usual, error 10× σ.
    pub outlier_prob: f64,
    /// Probability of an epoch that falls back to RTK float (quality 5, σ 0.15 m).
    pub float_prob: f64,
    /// Epochs per second.
    pub rate_hz: f64,
    /// Per-axis σ of the moving-baseline vector between two antennas of one receiver, m
    /// (what its HDT heading is computed from).
    pub baseline_sigma: f64,
}

/// The presets `--gnss` accepts (besides `none`).
pub const GNSS_PRESETS: &[&str] = &["rtk-fixed", "rtk-float", "dgps", "single"];

impl GnssModel {
    /// A named preset: `rtk-fixed` (σ_E = σ_N = 10 mm, σ_U = 20 mm), `rtk-float` (0.15 m),
    /// `dgps` (0.5 m), `single` (2.5 m).
    pub fn preset(name: &str) -> Option<Self> {
        let m = |h: f64, quality, sats, hdop| GnssModel {
            name: name.to_string(),
            sigma_h: h,
            sigma_v: 2.0 * h,
            correlation_s: 30.0,
            quality,
            satellites: sats,
            hdop,
            outlier_prob: 0.0,
            float_prob: 0.0,
            rate_hz: 1.0,
            baseline_sigma: 0.005,
        };
        Some(match name {
            "rtk-fixed" => m(0.010, 4, 18, 0.7),
            "rtk-float" => m(0.15, 5, 16, 0.8),
            "dgps" => m(0.5, 2, 12, 1.0),
            "single" => m(2.5, 1, 9, 1.4),
            _ => return None,
        })
    }
}

/// One simulated epoch's error and status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochError {
    /// East, north, up error, m.
    pub enu: [f64; 3],
    pub quality: u8,
    /// The σ the receiver reports (GST), m: horizontal per axis and vertical.
    pub reported_sigma_h: f64,
    pub reported_sigma_v: f64,
    /// Whether this epoch was made an outlier (for the truth record).
    pub outlier: bool,
}

/// The error process of one antenna: stationary Gauss-Markov with variance σ².
pub struct ErrorProcess {
    state: [f64; 3],
    started: bool,
}

impl ErrorProcess {
    pub fn new() -> Self {
        ErrorProcess {
            state: [0.0; 3],
            started: false,
        }
    }

    /// The next epoch `dt` seconds after the previous one.
    pub fn next(&mut self, model: &GnssModel, dt: f64, rng: &mut impl Rng) -> EpochError {
        let sigma = [model.sigma_h, model.sigma_h, model.sigma_v];
        let phi = if self.started && model.correlation_s > 0.0 {
            (-dt / model.correlation_s).exp()
        } else {
            0.0
        };
        let drive = (1.0 - phi * phi).sqrt();
        for (state, s) in self.state.iter_mut().zip(sigma) {
            let w: f64 = StandardNormal.sample(rng);
            *state = phi * *state + drive * s * w;
        }
        self.started = true;
        let mut e = EpochError {
            enu: self.state,
            quality: model.quality,
            reported_sigma_h: model.sigma_h,
            reported_sigma_v: model.sigma_v,
            outlier: false,
        };
        if rng.random::<f64>() < model.float_prob {
            let float = 0.15;
            for (k, s) in [float, float, 2.0 * float].into_iter().enumerate() {
                let w: f64 = StandardNormal.sample(rng);
                e.enu[k] += s * w;
            }
            e.quality = 5;
            e.reported_sigma_h = model.sigma_h.max(float);
            e.reported_sigma_v = model.sigma_v.max(2.0 * float);
            e.outlier = true;
        } else if rng.random::<f64>() < model.outlier_prob {
            for (k, s) in sigma.into_iter().enumerate() {
                let w: f64 = StandardNormal.sample(rng);
                e.enu[k] += 10.0 * s * w;
            }
            e.outlier = true;
        }
        e
    }
}

impl Default for ErrorProcess {
    fn default() -> Self {
        Self::new()
    }
}
