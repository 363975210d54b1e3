//! One antenna's rests as one Gauss-Markov series: the exact least-squares weight of all
//! its epochs, survey-wide, in observations of one or two stations.
//!
//! An antenna's error wanders with a correlation time of tens of seconds, and stations are
//! often only that far apart, so consecutive rests share most of their error. Their means
//! taken as independent tell the adjustment that n stations fix the frame √n times better
//! than they do. The dense covariance of every mean with every other would couple all the
//! stations; the epochs' errors, though, are a first-order Gauss-Markov process, whose
//! conditional on the epoch before is independent of everything earlier. With each epoch's
//! position yₖ = fₖ + Lₖ·uₖ (fₖ the antenna's true position at the epoch's station, Lₖ the
//! Cholesky factor of its reported 2 × 2 covariance, u a unit process with
//! uₖ = φₖ·uₖ₋₁ + √(1 − φₖ²)·wₖ, φₖ = exp(−Δt/τ)), the whitened innovations
//!
//!   wₖ ∝ (yₖ − fₖ) − Φₖ·(yₖ₋₁ − fₖ₋₁),   Φₖ = φₖ·Lₖ·Lₖ₋₁⁻¹,   information Σₖ⁻¹ / (1 − φₖ²)
//!
//! are independent. Within one rest
//! f is one point and every such term is unary; they add up to one observation of the rest
//! ([`Own`]). Between the last epoch of a rest and the first of the next the term is
//! binary ([`Link`]). The series' first epoch adds its own marginal Σ⁻¹. Together they are
//! the generalised least squares of all the epochs, with the sparsity of a chain. Epochs
//! not kept (moving, rejected, other stations) are skipped: a Gauss-Markov process stays
//! Markov on any subset of its times.

use super::mean::Epoch;
use nalgebra::{Matrix2, Vector2};

/// What a rest's own epochs say of the antenna's position there: `measured` with
/// `information`, as one observation of the station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Own {
    pub measured: Vector2<f64>,
    pub information: Matrix2<f64>,
}

/// The innovation from the last epoch of one rest (`from`, by index; the rest before,
/// unless every epoch of that one repeated a stamp already seen) to the first of the
/// next: f_to − Φ·f_from observed as `measured`, with `information`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    pub from: usize,
    pub transition: Matrix2<f64>,
    pub measured: Vector2<f64>,
    pub information: Matrix2<f64>,
}

/// The whitened series: for each rest its own observation (none when its epochs carry no
/// information of their own), and for each rest after the first the link from the rest
/// before (none where the correlation has died out: that rest then starts a new series).
#[derive(Debug, Clone, PartialEq)]
pub struct Whitened {
    pub own: Vec<Option<Own>>,
    pub links: Vec<Option<Link>>,
}

/// Below this correlation two epochs are taken as independent.
const NEGLIGIBLE: f64 = 1e-9;

/// An epoch's horizontal position reduced by `origin`, and the Cholesky factor of its
/// horizontal covariance.
fn point(e: &Epoch<3>, origin: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    let (sx, sy, c) = (e.sigma[0], e.sigma[1], e.correlation.clamp(-0.999, 0.999));
    let l = Matrix2::new(sx, 0.0, c * sy, (1.0 - c * c).sqrt() * sy);
    (Vector2::new(e.value[0], e.value[1]) - origin, l)
}

/// The correlation of two epochs `dt_s` apart, for correlation time `tau_s` (0: white).
fn correlation(dt_s: f64, tau_s: f64) -> f64 {
    if tau_s > 0.0 {
        (-dt_s / tau_s).exp()
    } else {
        0.0
    }
}

/// Sums of one rest's unary terms: Σ JᵀΩJ and Σ JᵀΩm.
#[derive(Default)]
struct Normal {
    h: Matrix2<f64>,
    g: Vector2<f64>,
}

impl Normal {
    fn add(&mut self, j: &Matrix2<f64>, omega: &Matrix2<f64>, m: &Vector2<f64>) {
        let jt_omega = j.transpose() * omega;
        self.h += jt_omega * j;
        self.g += jt_omega * m;
    }

    fn own(&self) -> Option<Own> {
        let covariance = self.h.try_inverse()?;
        (self.h.determinant() > 0.0).then(|| Own {
            measured: covariance * self.g,
            information: self.h,
        })
    }
}

/// The series of `rests` (each the kept epochs of one rest, in time order; the rests in
/// time order), positions reduced by `origin`, correlation time `tau_s`.
pub fn whitened(rests: &[&[Epoch<3>]], tau_s: f64, origin: &Vector2<f64>) -> Whitened {
    let mut own = Vec::with_capacity(rests.len());
    let mut links = Vec::with_capacity(rests.len());
    // The epoch before, across rests: its position, factor, stamp and rest.
    let mut previous: Option<(Vector2<f64>, Matrix2<f64>, u64, usize)> = None;
    for (r, rest) in rests.iter().enumerate() {
        let mut normal = Normal::default();
        let mut link = None;
        let mut first_of_rest = true;
        for e in rest.iter() {
            let (z, l) = point(e, origin);
            let sigma_inv = (l * l.transpose())
                .try_inverse()
                .unwrap_or_else(Matrix2::zeros);
            let phi = match previous {
                // A repeated stamp adds nothing the epoch before did not say.
                Some((_, _, t, _)) if t >= e.stamp_ns => continue,
                Some((_, _, t, _)) => correlation((e.stamp_ns - t) as f64 * 1e-9, tau_s),
                None => 0.0,
            };
            match previous {
                Some((z0, l0, _, from)) if phi > NEGLIGIBLE => {
                    let transition = phi * l * l0.try_inverse().unwrap_or_else(Matrix2::zeros);
                    let information = sigma_inv / (1.0 - phi * phi);
                    let measured = z - transition * z0;
                    if first_of_rest && r > 0 {
                        link = Some(Link {
                            from,
                            transition,
                            measured,
                            information,
                        });
                    } else {
                        normal.add(&(Matrix2::identity() - transition), &information, &measured);
                    }
                }
                // The series starts here (or starts again): the epoch's marginal.
                _ => normal.add(&Matrix2::identity(), &sigma_inv, &z),
            }
            previous = Some((z, l, e.stamp_ns, r));
            first_of_rest = false;
        }
        own.push(normal.own());
        if r > 0 {
            links.push(link);
        }
    }
    Whitened { own, links }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Three rests of 8, 1 and 12 epochs at 1 Hz, 20 s apart, each epoch with its own σ
    /// and axis correlation, values anywhere.
    fn rests(rng: &mut ChaCha8Rng) -> Vec<Vec<Epoch<3>>> {
        let mut t = 100.0;
        [8, 1, 12]
            .iter()
            .map(|&n| {
                t += 20.0;
                (0..n)
                    .map(|_| {
                        t += 1.0;
                        Epoch {
                            stamp_ns: (t * 1e9) as u64,
                            value: [
                                rng.random_range(-1.0..1.0),
                                rng.random_range(-1.0..1.0),
                                0.0,
                            ],
                            sigma: [
                                rng.random_range(0.008..0.02),
                                rng.random_range(0.008..0.02),
                                0.03,
                            ],
                            correlation: rng.random_range(-0.4..0.4),
                            quality: 4,
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// The dense generalised least squares of every epoch, rest positions as unknowns:
    /// (AᵀC⁻¹A, AᵀC⁻¹z) with Cov(εₐ, ε_b) = Lₐ·exp(−|Δt|/τ)·L_bᵀ.
    fn dense(rests: &[Vec<Epoch<3>>], tau: f64) -> (DMatrix<f64>, DVector<f64>) {
        let epochs: Vec<(usize, &Epoch<3>)> = rests
            .iter()
            .enumerate()
            .flat_map(|(r, es)| es.iter().map(move |e| (r, e)))
            .collect();
        let n = epochs.len();
        let origin = Vector2::zeros();
        let mut c = DMatrix::zeros(2 * n, 2 * n);
        let mut a = DMatrix::zeros(2 * n, 2 * rests.len());
        let mut z = DVector::zeros(2 * n);
        for (i, (ri, ei)) in epochs.iter().enumerate() {
            let (zi, li) = point(ei, &origin);
            z.fixed_rows_mut::<2>(2 * i).copy_from(&zi);
            a.fixed_view_mut::<2, 2>(2 * i, 2 * ri)
                .copy_from(&Matrix2::identity());
            for (j, (_, ej)) in epochs.iter().enumerate() {
                let (_, lj) = point(ej, &origin);
                let dt = ei.stamp_ns.abs_diff(ej.stamp_ns) as f64 * 1e-9;
                c.fixed_view_mut::<2, 2>(2 * i, 2 * j)
                    .copy_from(&(li * (-dt / tau).exp() * lj.transpose()));
            }
        }
        let c_inv = c.try_inverse().unwrap();
        (a.transpose() * &c_inv * &a, a.transpose() * &c_inv * z)
    }

    /// The chain's observations assembled into the same normal equations.
    fn assembled(w: &Whitened, rests: usize) -> (DMatrix<f64>, DVector<f64>) {
        let mut h = DMatrix::zeros(2 * rests, 2 * rests);
        let mut g = DVector::zeros(2 * rests);
        for (r, o) in w.own.iter().enumerate() {
            let o = o.unwrap_or(Own {
                measured: Vector2::zeros(),
                information: Matrix2::zeros(),
            });
            let mut hv = h.fixed_view_mut::<2, 2>(2 * r, 2 * r);
            hv += o.information;
            let mut gv = g.fixed_rows_mut::<2>(2 * r);
            gv += o.information * o.measured;
        }
        for (k, l) in w.links.iter().enumerate() {
            let l = l.unwrap();
            assert_eq!(l.from, k);
            // Residual f_to − Φ·f_from − m: Jacobian (−Φ, I) on (from, to).
            let mut j = DMatrix::zeros(2, 2 * rests);
            j.fixed_view_mut::<2, 2>(0, 2 * l.from)
                .copy_from(&(-l.transition));
            j.fixed_view_mut::<2, 2>(0, 2 * (k + 1))
                .copy_from(&Matrix2::identity());
            let omega = DMatrix::from_column_slice(2, 2, l.information.as_slice());
            let m = DVector::from_column_slice(l.measured.as_slice());
            h += j.transpose() * &omega * &j;
            g += j.transpose() * &omega * m;
        }
        (h, g)
    }

    #[test]
    fn the_chain_is_the_dense_least_squares_of_every_epoch() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for tau in [5.0, 30.0, 120.0] {
            let rests = rests(&mut rng);
            let slices: Vec<&[Epoch<3>]> = rests.iter().map(Vec::as_slice).collect();
            let w = whitened(&slices, tau, &Vector2::zeros());
            // The one-epoch rest has no information of its own: its link carries it.
            assert!(w.own[1].is_none());
            let (h, g) = assembled(&w, rests.len());
            let (hd, gd) = dense(&rests, tau);
            let scale = hd.amax();
            assert!((&h - &hd).amax() < 1e-9 * scale, "τ {tau}: {h} vs {hd}");
            let x = h.clone().cholesky().unwrap().solve(&g);
            let xd = hd.cholesky().unwrap().solve(&gd);
            assert!((&x - &xd).amax() < 1e-9, "τ {tau}: {x} vs {xd}");
        }
    }

    #[test]
    fn rests_beyond_the_correlation_are_independent_means() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let rests = rests(&mut rng);
        let slices: Vec<&[Epoch<3>]> = rests.iter().map(Vec::as_slice).collect();
        // τ 0.5 s: epochs 1 s apart share 13.5 %, rests 20 s apart nothing.
        let w = whitened(&slices, 0.5, &Vector2::zeros());
        assert!(w.links.iter().all(Option::is_none));
        let single = w.own[1].unwrap();
        let (z, l) = point(&rests[1][0], &Vector2::zeros());
        assert!((single.measured - z).norm() < 1e-12);
        let sigma = l * l.transpose();
        assert!((single.information * sigma - Matrix2::identity()).norm() < 1e-9);
    }
}
