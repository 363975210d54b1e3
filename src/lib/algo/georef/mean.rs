//! The mean of a series of epochs over one station's rest (an antenna's fixes, a
//! receiver's headings), with gross epochs rejected and a covariance that stays honest
//! for time-correlated errors.
//!
//! RTK errors wander slowly (multipath, atmosphere): at 1 Hz with a 30 s correlation time,
//! 120 epochs are worth about 5 independent ones, and σ/√n would claim a precision four
//! times too good. The epochs' errors are modelled as a first-order Gauss-Markov process,
//! ρ(Δt) = exp(−|Δt|/τ), with the σ each epoch reports; the covariance of the weighted
//! mean is then the exact double sum Σᵢ Σⱼ wᵢ wⱼ σᵢ σⱼ ρ(tᵢ − tⱼ) / (Σ w)² per axis.

use crate::algo::adjust::stats::chi2_quantile;
use serde::{Deserialize, Serialize};

/// One epoch: time, value and the σ per axis it comes with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Epoch<const D: usize> {
    pub stamp_ns: u64,
    pub value: [f64; D],
    pub sigma: [f64; D],
    /// Correlation coefficient between the first two axes of the epoch's covariance.
    pub correlation: f64,
    /// Higher is better (the GGA fix quality's rank); only the best present is kept.
    pub quality: u8,
}

/// Why an epoch was left out of the mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    /// A worse fix quality than the best of the rest (an RTK float among fixed epochs).
    Quality,
    /// Too far from the median for its σ (multipath, a wrong fix).
    Outlier,
}

/// An epoch left out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rejected {
    #[serde(with = "crate::model::time")]
    pub stamp_ns: u64,
    pub reason: Reason,
    /// Its squared distance from the median in its σ (χ² with D degrees of freedom);
    /// `None` for an epoch left out for its quality.
    pub chi2: Option<f64>,
}

/// How the series is combined.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeanParams {
    /// Correlation time τ of the epochs' errors (Gauss-Markov), s; 0 for white noise.
    pub correlation_s: f64,
    /// Significance level of the outlier test per epoch (χ² of the distance from the
    /// median in the epoch's σ).
    pub alpha: f64,
}

impl Default for MeanParams {
    fn default() -> Self {
        MeanParams {
            correlation_s: 30.0,
            alpha: 0.001,
        }
    }
}

/// The mean and what went into it.
#[derive(Debug, Clone, PartialEq)]
pub struct Mean<const D: usize> {
    pub value: [f64; D],
    /// Row-major D×D covariance.
    pub covariance: Vec<f64>,
    pub used: usize,
    pub rejected: Vec<Rejected>,
    /// Epochs of the first axis' σ the mean is worth: σ̄² / var(mean).
    pub effective_epochs: f64,
    /// The epochs it is the mean of, in time order.
    pub kept: Vec<Epoch<D>>,
}

/// Median of a non-empty slice (sorted copy).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The epochs of the best fix quality within the χ² test of their median, and those
/// rejected, with why; `None` without epochs.
fn screened<'a, const D: usize>(
    epochs: &'a [Epoch<D>],
    params: &MeanParams,
) -> Option<(Vec<&'a Epoch<D>>, Vec<Rejected>)> {
    let best = epochs.iter().map(|e| e.quality).max()?;
    let mut rejected = Vec::new();
    let candidates: Vec<&Epoch<D>> = epochs
        .iter()
        .filter(|e| {
            let keep = e.quality == best;
            if !keep {
                rejected.push(Rejected {
                    stamp_ns: e.stamp_ns,
                    reason: Reason::Quality,
                    chi2: None,
                });
            }
            keep
        })
        .collect();
    let med: [f64; D] =
        std::array::from_fn(|k| median(&candidates.iter().map(|e| e.value[k]).collect::<Vec<_>>()));
    let limit = chi2_quantile(1.0 - params.alpha, D as f64);
    let mut kept = Vec::with_capacity(candidates.len());
    for e in candidates {
        // The median of a wandering process lies closer to each epoch than the process
        // mean does, so the test in the epoch's own σ is conservative.
        let chi2: f64 = (0..D)
            .map(|k| ((e.value[k] - med[k]) / e.sigma[k]).powi(2))
            .sum();
        if chi2 > limit {
            rejected.push(Rejected {
                stamp_ns: e.stamp_ns,
                reason: Reason::Outlier,
                chi2: Some(chi2),
            });
        } else {
            kept.push(e);
        }
    }
    Some((kept, rejected))
}

/// The epochs' inverse-variance weighted mean and its covariance (row-major), the
/// epochs correlated in time with `params.correlation_s`.
fn correlated_mean<const D: usize>(
    kept: &[&Epoch<D>],
    params: &MeanParams,
) -> ([f64; D], Vec<f64>) {
    let rho = |a: &Epoch<D>, b: &Epoch<D>| {
        if params.correlation_s > 0.0 {
            let dt = (a.stamp_ns.abs_diff(b.stamp_ns)) as f64 * 1e-9;
            (-dt / params.correlation_s).exp()
        } else if a.stamp_ns == b.stamp_ns {
            1.0
        } else {
            0.0
        }
    };
    let mut value = [0.0; D];
    let mut covariance = vec![0.0; D * D];
    let weights: Vec<[f64; D]> = kept
        .iter()
        .map(|e| std::array::from_fn(|k| 1.0 / (e.sigma[k] * e.sigma[k])))
        .collect();
    let totals: [f64; D] = std::array::from_fn(|k| weights.iter().map(|w| w[k]).sum());
    for k in 0..D {
        value[k] = kept
            .iter()
            .zip(&weights)
            .map(|(e, w)| w[k] * e.value[k])
            .sum::<f64>()
            / totals[k];
    }
    for (i, a) in kept.iter().enumerate() {
        for (j, b) in kept.iter().enumerate() {
            let r = rho(a, b);
            if r < 1e-12 {
                continue;
            }
            for p in 0..D {
                for q in 0..D {
                    // Cross-axis covariance of epoch i with epoch j: the two epochs' axis
                    // correlations averaged, scaled by the time correlation.
                    let c = match (p, q) {
                        _ if p == q => 1.0,
                        (0, 1) | (1, 0) => 0.5 * (a.correlation + b.correlation),
                        _ => 0.0,
                    };
                    covariance[p * D + q] +=
                        weights[i][p] * weights[j][q] * a.sigma[p] * b.sigma[q] * r * c;
                }
            }
        }
    }
    for p in 0..D {
        for q in 0..D {
            covariance[p * D + q] /= totals[p] * totals[q];
        }
    }
    (value, covariance)
}

/// The mean of `epochs`, or `None` when none survives the tests.
pub fn mean<const D: usize>(epochs: &[Epoch<D>], params: &MeanParams) -> Option<Mean<D>> {
    let (kept, mut rejected) = screened(epochs, params)?;
    if kept.is_empty() {
        return None;
    }
    rejected.sort_by_key(|r| r.stamp_ns);
    let (value, covariance) = correlated_mean(&kept, params);
    let mean_var = kept.iter().map(|e| e.sigma[0] * e.sigma[0]).sum::<f64>() / kept.len() as f64;
    let mut kept: Vec<Epoch<D>> = kept.into_iter().copied().collect();
    kept.sort_by_key(|e| e.stamp_ns);
    Some(Mean {
        value,
        effective_epochs: mean_var / covariance[0],
        covariance,
        used: kept.len(),
        rejected,
        kept,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(n: usize, sigma: f64) -> Vec<Epoch<1>> {
        (0..n)
            .map(|i| Epoch {
                stamp_ns: i as u64 * 1_000_000_000,
                value: [if i % 2 == 0 { sigma } else { -sigma }],
                sigma: [sigma],
                correlation: 0.0,
                quality: 4,
            })
            .collect()
    }

    #[test]
    fn white_noise_gives_sigma_over_root_n() {
        let m = mean(
            &series(100, 0.01),
            &MeanParams {
                correlation_s: 0.0,
                ..MeanParams::default()
            },
        )
        .unwrap();
        assert!((m.covariance[0].sqrt() - 0.001).abs() < 1e-12);
        assert!((m.effective_epochs - 100.0).abs() < 1e-9);
    }

    #[test]
    fn correlated_epochs_are_worth_fewer() {
        let m = mean(&series(120, 0.01), &MeanParams::default()).unwrap();
        // Continuous limit of a Gauss-Markov mean over T = 120 s, τ = 30 s:
        // var = 2σ²(τ/T)(1 − (τ/T)(1 − e^{−T/τ})) → n_eff ≈ 2.7.
        let (t, tau) = (120.0f64, 30.0f64);
        let r = tau / t;
        let n_eff = 1.0 / (2.0 * r * (1.0 - r * (1.0 - (-t / tau).exp())));
        assert!(
            (m.effective_epochs - n_eff).abs() < 0.5,
            "{} vs {n_eff}",
            m.effective_epochs
        );
    }

    #[test]
    fn a_worse_quality_and_a_gross_epoch_are_left_out() {
        let mut s = series(30, 0.01);
        s[3].quality = 2;
        s[3].value = [5.0];
        s[7].value = [0.2];
        let m = mean(&s, &MeanParams::default()).unwrap();
        assert_eq!(m.used, 28);
        assert_eq!(m.rejected.len(), 2);
        assert_eq!(m.rejected[0].reason, Reason::Quality);
        assert_eq!(m.rejected[1].reason, Reason::Outlier);
        assert_eq!(m.rejected[1].stamp_ns, 7_000_000_000);
    }
}
