//! Laser scanner models: presets, beam layout, and the noise of a real sweep.

use super::world::BeamLayout;
use crate::model::Scan;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// A 2D laser scanner, described the way SCIP 2.0 describes one (`PP`), plus its noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserModel {
    /// Preset name, or `custom`.
    pub name: String,
    /// Steps per full turn (SCIP `ARES`).
    pub steps_per_turn: u32,
    /// First and last measured step (SCIP `AMIN`, `AMAX`).
    pub first_step: u32,
    pub last_step: u32,
    /// The step pointing along the sensor's x axis (SCIP `AFRT`).
    pub front_step: u32,
    /// Shortest and longest valid range, m.
    pub range_min: f64,
    pub range_max: f64,
    /// Range noise standard deviation, m.
    pub sigma: f64,
    /// Probability that a beam with a target in range returns nothing.
    pub dropout_prob: f64,
    /// Probability that a beam straddling a range jump returns a mixed pixel: a range
    /// between foreground and background.
    pub mixed_pixel_prob: f64,
    /// Time for one sweep, s.
    pub sweep_period_s: f64,
}

/// The presets `--laser` accepts.
pub const LASER_PRESETS: &[&str] = &["bosch-3600", "urg-04lx", "utm-30lx"];

impl LaserModel {
    /// A named preset:
    /// - `bosch-3600`: the prototype of seed 001: 3600 beams over 360°, 0.05–7.5 m, σ = 2 mm.
    /// - `urg-04lx`: Hokuyo URG-04LX: 682 beams over 240°, 0.02–5.6 m, σ = 10 mm.
    /// - `utm-30lx`: Hokuyo UTM-30LX: 1081 beams over 270°, 0.1–30 m, σ = 30 mm.
    pub fn preset(name: &str) -> Option<Self> {
        let m = |steps, first, last, front, rmin, rmax, sigma, period| LaserModel {
            name: name.to_string(),
            steps_per_turn: steps,
            first_step: first,
            last_step: last,
            front_step: front,
            range_min: rmin,
            range_max: rmax,
            sigma,
            dropout_prob: 0.002,
            mixed_pixel_prob: 0.5,
            sweep_period_s: period,
        };
        Some(match name {
            "bosch-3600" => m(3600, 0, 3599, 1800, 0.05, 7.5, 0.002, 1.0),
            "urg-04lx" => m(1024, 44, 725, 384, 0.02, 5.6, 0.010, 0.1),
            "utm-30lx" => m(1440, 0, 1080, 540, 0.1, 30.0, 0.030, 0.025),
            _ => return None,
        })
    }

    /// The same scanner with `beams` beams evenly over `fov_deg` degrees, centred on the
    /// x axis (a full turn when `fov_deg` is 360): a scanner no preset describes.
    ///
    /// # Errors
    /// When the layout is not 2 … 100 000 beams over 1 … 360°.
    pub fn with_layout(self, beams: u32, fov_deg: f64) -> Result<Self, String> {
        let layout_ok = (2..=100_000).contains(&beams) && (1.0..=360.0).contains(&fov_deg);
        if !layout_ok {
            return Err(format!(
                "a scanner of {beams} beams over {fov_deg}°: expected 2 … 100000 beams over 1 … 360°"
            ));
        }
        let full = fov_deg >= 360.0;
        // SCIP describes a layout in steps of a full turn: the step is the beam spacing.
        let spacing = if full {
            360.0 / f64::from(beams)
        } else {
            fov_deg / f64::from(beams - 1)
        };
        let steps_per_turn = (360.0 / spacing).round() as u32;
        let front = if full { beams / 2 } else { (beams - 1) / 2 };
        Ok(LaserModel {
            name: "custom".into(),
            steps_per_turn,
            first_step: 0,
            last_step: beams - 1,
            front_step: front,
            ..self
        })
    }

    /// Number of beams in a sweep.
    pub fn beams(&self) -> usize {
        (self.last_step - self.first_step + 1) as usize
    }

    /// Bearing increment, rad.
    pub fn angle_step(&self) -> f64 {
        TAU / f64::from(self.steps_per_turn)
    }

    /// Bearing of the first beam, rad.
    pub fn start_angle(&self) -> f64 {
        (f64::from(self.first_step) - f64::from(self.front_step)) * self.angle_step()
    }

    /// A sweep's ranges (m, 0 = no return) as the scan the scanner reports, in its frame.
    pub fn scan(&self, ranges: &[f64], stamp_ns: u64) -> Scan {
        Scan {
            stamp_ns,
            frame_id: "laser".into(),
            start_angle: self.start_angle(),
            angle_step: self.angle_step(),
            ranges: ranges.iter().map(|&r| r as f32).collect(),
            intensities: Vec::new(),
            range_min: self.range_min as f32,
            range_max: self.range_max as f32,
            range_sigma: Vec::new(),
        }
    }

    pub fn layout(&self) -> BeamLayout {
        BeamLayout {
            start_angle: self.start_angle(),
            angle_step: self.angle_step(),
            beams: self.beams(),
        }
    }

    /// A noisy sweep from exact ranges (m): mixed pixels at jumps, dropouts, Gaussian
    /// noise; no return (0) beyond the valid interval.
    pub fn sweep(&self, exact: &[f64], rng: &mut impl Rng) -> Vec<f64> {
        let normal = Normal::new(0.0, self.sigma).expect("σ is finite and ≥ 0");
        let mut r = exact.to_vec();
        // A beam's footprint straddles the edge between beams i and i+1 when they see
        // surfaces far apart; the return is then a mix of both.
        for i in 0..exact.len().saturating_sub(1) {
            let (a, b) = (exact[i], exact[i + 1]);
            if a.is_finite()
                && b.is_finite()
                && (a - b).abs() > 0.1 + 0.02 * a.min(b)
                && rng.random::<f64>() < self.mixed_pixel_prob
            {
                let mix = rng.random::<f64>();
                let k = if rng.random::<bool>() { i } else { i + 1 };
                r[k] = a.min(b) + mix * (a - b).abs();
            }
        }
        r.iter()
            .map(|&t| {
                if !t.is_finite() || t > self.range_max {
                    return 0.0;
                }
                if rng.random::<f64>() < self.dropout_prob {
                    return 0.0;
                }
                let noisy = t + normal.sample(rng);
                if noisy < self.range_min || noisy > self.range_max {
                    0.0
                } else {
                    noisy
                }
            })
            .collect()
    }
}
