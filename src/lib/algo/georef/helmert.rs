//! The plane Helmert transformation of local points onto grid points, weighted by each
//! grid point's covariance: rigid with the scale held (the projection's ground-to-grid
//! factor), or a similarity with the scale free, which then checks that factor.
//!
//! grid = t + s·R(φ)·local. With a = s cos φ, b = s sin φ the similarity is linear in
//! (tx, ty, a, b); the rigid fit is Gauss-Newton in (tx, ty, φ) from the similarity's φ.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// One point pair: local (ground units) and grid with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    pub local: Vector2<f64>,
    pub grid: Vector2<f64>,
    pub covariance: Matrix2<f64>,
}

/// A fitted transformation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fit {
    /// Whether the scale was estimated.
    pub similarity: bool,
    pub tx: f64,
    pub ty: f64,
    /// Rotation φ, rad.
    pub rotation: f64,
    pub scale: f64,
    /// Covariance of (tx, ty, φ) for the rigid fit, of (tx, ty, φ, s) for the similarity;
    /// row-major, a priori (σ₀ = 1).
    pub covariance: Vec<f64>,
    /// Σ vᵀ C⁻¹ v.
    pub chi2: f64,
    pub dof: usize,
    /// √(χ²/dof); `None` without redundancy.
    pub s0: Option<f64>,
    /// grid − transformed local, per pair, m.
    pub residuals: Vec<[f64; 2]>,
}

impl Fit {
    /// The transformation applied to a local point.
    pub fn apply(&self, local: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.rotation.sin_cos();
        Vector2::new(
            self.tx + self.scale * (c * local.x - s * local.y),
            self.ty + self.scale * (s * local.x + c * local.y),
        )
    }

    /// The local point a grid point comes from (the inverse transformation).
    pub fn invert(&self, grid: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.rotation.sin_cos();
        let d = (grid - Vector2::new(self.tx, self.ty)) / self.scale;
        Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }
}

/// Weighted least squares over 2-row blocks: returns the solution and N⁻¹.
fn solve(
    rows: &[(DMatrix<f64>, Vector2<f64>, Matrix2<f64>)],
    n: usize,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let mut normal = DMatrix::zeros(n, n);
    let mut rhs = DVector::zeros(n);
    for (a, l, w) in rows {
        let w = DMatrix::from_column_slice(2, 2, w.as_slice());
        let atw = a.transpose() * &w;
        normal += &atw * a;
        rhs += &atw * DVector::from_column_slice(l.as_slice());
    }
    let inverse = normal.clone().try_inverse()?;
    Some((&inverse * rhs, inverse))
}

fn finish(pairs: &[Pair], mut fit: Fit, weights: &[Matrix2<f64>]) -> Fit {
    fit.residuals = pairs
        .iter()
        .map(|p| {
            let v = p.grid - fit.apply(&p.local);
            [v.x, v.y]
        })
        .collect();
    fit.chi2 = fit
        .residuals
        .iter()
        .zip(weights)
        .map(|(v, w)| {
            let v = Vector2::new(v[0], v[1]);
            v.dot(&(w * v))
        })
        .sum();
    fit.s0 = (fit.dof > 0).then(|| (fit.chi2 / fit.dof as f64).sqrt());
    fit
}

/// Fits `pairs`; the scale is free when `scale` is `None`, else held at it. `None` when
/// there are too few pairs or they are all at one point.
pub fn fit(pairs: &[Pair], scale: Option<f64>) -> Option<Fit> {
    let unknowns = if scale.is_some() { 3 } else { 4 };
    if 2 * pairs.len() < unknowns {
        return None;
    }
    let weights: Vec<Matrix2<f64>> = pairs
        .iter()
        .map(|p| p.covariance.try_inverse())
        .collect::<Option<_>>()?;
    let rows: Vec<_> = pairs
        .iter()
        .zip(&weights)
        .map(|(p, w)| {
            let (x, y) = (p.local.x, p.local.y);
            let a = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, x, -y, 0.0, 1.0, y, x]);
            (a, p.grid, *w)
        })
        .collect();
    let (sol, inv) = solve(&rows, 4)?;
    let (a, b) = (sol[2], sol[3]);
    let s = a.hypot(b);
    if s == 0.0 {
        return None;
    }
    let mut fit = Fit {
        similarity: true,
        tx: sol[0],
        ty: sol[1],
        rotation: b.atan2(a),
        scale: s,
        covariance: Vec::new(),
        chi2: 0.0,
        dof: 2 * pairs.len() - unknowns,
        s0: None,
        residuals: Vec::new(),
    };
    match scale {
        None => {
            // (tx, ty, a, b) → (tx, ty, φ, s).
            let mut j = DMatrix::zeros(4, 4);
            j[(0, 0)] = 1.0;
            j[(1, 1)] = 1.0;
            j[(2, 2)] = -b / (s * s);
            j[(2, 3)] = a / (s * s);
            j[(3, 2)] = a / s;
            j[(3, 3)] = b / s;
            fit.covariance = (&j * inv * j.transpose()).transpose().as_slice().to_vec();
        }
        Some(k) => {
            fit.similarity = false;
            fit.scale = k;
            fit.covariance = rigid_iterations(pairs, &weights, &mut fit)?;
        }
    }
    Some(finish(pairs, fit, &weights))
}

/// Gauss-Newton on (tx, ty, φ) with the scale held at `fit.scale`, from the similarity's
/// values in `fit`: the covariance of (tx, ty, φ), row by row.
fn rigid_iterations(pairs: &[Pair], weights: &[Matrix2<f64>], fit: &mut Fit) -> Option<Vec<f64>> {
    let k = fit.scale;
    let mut inverse = DMatrix::zeros(3, 3);
    for _ in 0..10 {
        let (sn, cs) = fit.rotation.sin_cos();
        let rows: Vec<_> = pairs
            .iter()
            .zip(weights)
            .map(|(p, w)| {
                let (x, y) = (p.local.x, p.local.y);
                let a = DMatrix::from_row_slice(
                    2,
                    3,
                    &[
                        1.0,
                        0.0,
                        -k * (sn * x + cs * y),
                        0.0,
                        1.0,
                        k * (cs * x - sn * y),
                    ],
                );
                (a, p.grid - fit.apply(&p.local), *w)
            })
            .collect();
        let (step, inv) = solve(&rows, 3)?;
        fit.tx += step[0];
        fit.ty += step[1];
        fit.rotation += step[2];
        inverse = inv;
        if step.norm() < 1e-12 {
            break;
        }
    }
    Some(inverse.transpose().as_slice().to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_similarity_and_its_inverse() {
        let truth = Fit {
            similarity: true,
            tx: 558_000.0,
            ty: 4_219_000.0,
            rotation: 0.7,
            scale: 0.99964,
            covariance: Vec::new(),
            chi2: 0.0,
            dof: 0,
            s0: None,
            residuals: Vec::new(),
        };
        let pairs: Vec<Pair> = [(0.0, 0.0), (10.0, 3.0), (-4.0, 8.0), (6.0, -7.0)]
            .iter()
            .map(|&(x, y)| {
                let local = Vector2::new(x, y);
                Pair {
                    local,
                    grid: truth.apply(&local),
                    covariance: Matrix2::identity() * 1e-4,
                }
            })
            .collect();
        for scale in [None, Some(truth.scale)] {
            let f = fit(&pairs, scale).unwrap();
            assert!((f.tx - truth.tx).abs() < 1e-6 && (f.ty - truth.ty).abs() < 1e-6);
            assert!((f.rotation - truth.rotation).abs() < 1e-10);
            assert!((f.scale - truth.scale).abs() < 1e-10);
            assert!(f.chi2 < 1e-10);
            let p = Vector2::new(3.0, -2.0);
            assert!((f.invert(&f.apply(&p)) - p).norm() < 1e-9);
        }
    }
}
