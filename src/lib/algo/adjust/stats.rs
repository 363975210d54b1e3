//! The statistics of a network adjustment (Niemeier, *Ausgleichungsrechnung*): robust
//! kernels for reweighting, the distributions behind the global χ² test and Baarda's
//! w-test, and the whitening of an observation that both tests read.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

/// Robust kernel on the Mahalanobis norm s = √(rᵀΩr) of an observation.
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// Plain least squares.
    None,
    /// Quadratic up to the width, linear beyond.
    #[default]
    Huber,
    /// Logarithmic: large residuals lose almost all weight.
    Cauchy,
}

impl Kernel {
    /// ρ(s²), the kernel's cost of a squared norm, for width `k` (in σ).
    pub fn cost(self, s2: f64, k: f64) -> f64 {
        match self {
            Kernel::None => s2,
            Kernel::Huber => {
                let s = s2.sqrt();
                if s <= k { s2 } else { 2.0 * k * s - k * k }
            }
            Kernel::Cauchy => k * k * (s2 / (k * k)).ln_1p(),
        }
    }

    /// The IRLS weight ρ'(s²) for width `k`.
    pub fn weight(self, s2: f64, k: f64) -> f64 {
        match self {
            Kernel::None => 1.0,
            Kernel::Huber => {
                let s = s2.sqrt();
                if s <= k { 1.0 } else { k / s }
            }
            Kernel::Cauchy => 1.0 / (1.0 + s2 / (k * k)),
        }
    }
}

/// An information matrix split as Ω = Wᵀ·W (W = Λ^½·Uᵀ from its eigen-decomposition),
/// so e = W·r has unit covariance. Eigenvalues below `floor`·λ_max are clipped to it:
/// a nearly singular information (INTEL's edge 160→161) keeps its strong directions and
/// stays positive semi-definite instead of turning indefinite by rounding.
pub fn whitener(information: &Matrix3<f64>, dim: usize, floor: f64) -> (Matrix3<f64>, bool) {
    let mut w = Matrix3::zeros();
    let sub = information.view((0, 0), (dim, dim)).clone_owned();
    let eig = SymmetricEigen::new(sub);
    let max = eig.eigenvalues.max().max(0.0);
    let mut clipped = false;
    for k in 0..dim {
        let mut lambda = eig.eigenvalues[k];
        if lambda < floor * max {
            lambda = floor * max;
            clipped = true;
        }
        let root = lambda.sqrt();
        for c in 0..dim {
            w[(k, c)] = root * eig.eigenvectors[(c, k)];
        }
    }
    (w, clipped)
}

/// Rebuilds Ω = Wᵀ·W from a whitener.
pub fn information_of(w: &Matrix3<f64>) -> Matrix3<f64> {
    w.transpose() * w
}

/// A whitened direction's redundancy at or below this checks nothing: nothing in the
/// network would show its error (a bridge of the constraints' graph has 0 to rounding).
pub const UNCHECKED_REDUNDANCY: f64 = 1e-6;

/// The whitened directions of an observation that nothing checks: the eigenvectors of its
/// redundancy block R = I − A·Q·Aᵀ (the first `dim` rows and columns of `redundancy`)
/// whose eigenvalue is at most [`UNCHECKED_REDUNDANCY`]. A direction, not a component:
/// a corridor's unchecked axis lies along no whitened axis of a move taken at an angle to
/// it.
pub fn unchecked_directions(redundancy: &Matrix3<f64>, dim: usize) -> Vec<Vector3<f64>> {
    let block = Matrix3::from_fn(|i, j| match (i < dim && j < dim, i == j) {
        (true, _) => 0.5 * (redundancy[(i, j)] + redundancy[(j, i)]),
        (false, true) => 1.0,
        (false, false) => 0.0,
    });
    let e = SymmetricEigen::new(block);
    (0..3)
        .filter(|&k| e.eigenvalues[k] <= UNCHECKED_REDUNDANCY)
        .map(|k| e.eigenvectors.column(k).into_owned())
        .collect()
}

/// The largest normalised residual of one observation: wᵢ = eᵢ / √(Rᵢᵢ) per whitened
/// component, with R = I − A·Q·Aᵀ its redundancy matrix. Returns the redundancy number
/// tr(R) and the w of largest magnitude (`None` when no component is controlled).
pub fn normalized_residual(
    whitened_residual: &Vector3<f64>,
    redundancy_diag: &Vector3<f64>,
    dim: usize,
) -> (f64, Option<f64>) {
    let mut r_sum = 0.0;
    let mut worst: Option<f64> = None;
    for c in 0..dim {
        let r = redundancy_diag[c];
        r_sum += r;
        if r > UNCHECKED_REDUNDANCY {
            let w = -whitened_residual[c] / r.sqrt();
            if worst.is_none_or(|x| w.abs() > x.abs()) {
                worst = Some(w);
            }
        }
    }
    (r_sum, worst)
}

/// ln Γ(x), Lanczos (g = 7, n = 9), for x > 0.
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let mut a = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised lower incomplete gamma function P(a, x).
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_front = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // Series.
        let (mut term, mut sum, mut n) = (1.0 / a, 1.0 / a, a);
        while term.abs() > sum.abs() * 1e-16 {
            n += 1.0;
            term *= x / n;
            sum += term;
        }
        (sum.ln() + ln_front).exp()
    } else {
        // Continued fraction for Q (Lentz).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        1.0 - (ln_front.exp() * h)
    }
}

/// The χ² distribution's CDF with `dof` degrees of freedom.
pub fn chi2_cdf(x: f64, dof: f64) -> f64 {
    gamma_p(0.5 * dof, 0.5 * x)
}

/// The χ² quantile: the x with CDF(x) = p.
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, dof.max(1.0));
    while chi2_cdf(hi, dof) < p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The standard normal quantile Φ⁻¹(p) (Acklam, refined by one Halley step).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    // Φ(x) = ½·P(½, x²/2)·sign + ½ gives the error for one Halley step.
    let phi = 0.5 + 0.5 * x.signum() * gamma_p(0.5, 0.5 * x * x);
    let e = phi - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (0.5 * x * x).exp();
    x - u / (1.0 + 0.5 * x * u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distributions_match_tabulated_values() {
        // χ²₀.₉₅ quantiles from standard tables.
        for (dof, q) in [(1.0, 3.841_459), (10.0, 18.307_038), (100.0, 124.342_113)] {
            assert!((chi2_quantile(0.95, dof) - q).abs() < 1e-5, "dof {dof}");
        }
        assert!((chi2_cdf(2.0, 2.0) - (1.0 - (-1.0f64).exp())).abs() < 1e-14);
        // Baarda's critical value for α₀ = 0.001, and the 97.5 % point.
        assert!((normal_quantile(1.0 - 0.0005) - 3.290_527).abs() < 1e-6);
        assert!((normal_quantile(0.975) - 1.959_964).abs() < 1e-6);
        assert!((normal_quantile(0.1) + 1.281_552).abs() < 1e-6);
    }

    #[test]
    fn kernel_weights_are_the_derivative_of_their_cost() {
        for kernel in [Kernel::None, Kernel::Huber, Kernel::Cauchy] {
            for s2 in [0.3, 2.0, 9.0, 100.0] {
                let h = 1e-6;
                let d = (kernel.cost(s2 + h, 2.0) - kernel.cost(s2 - h, 2.0)) / (2.0 * h);
                assert!((d - kernel.weight(s2, 2.0)).abs() < 1e-6, "{kernel:?} {s2}");
            }
        }
    }

    #[test]
    fn whitener_reproduces_the_information() {
        let omega = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let (w, clipped) = whitener(&omega, 3, 1e-12);
        assert!(!clipped);
        assert!((information_of(&w) - omega).abs().max() < 1e-12);
    }
}
