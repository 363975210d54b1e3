//! Poles: small round clusters (trees, columns, posts) fitted as circles — an algebraic
//! (Kåsa) fit refined by Gauss-Newton on the geometric residuals, with the centre's
//! covariance propagated from the range noise.

use super::{Beam, Params};
use crate::model::{Pole, Xy};
use nalgebra::{Matrix3, Vector3};

/// The circle through `pts` relative to their centroid `(ox, oy)`: (cx, cy, R).
fn kasa(pts: &[Beam], ox: f64, oy: f64) -> Option<Vector3<f64>> {
    // Minimises Σ (x² + y² + D x + E y + F)², linear in (D, E, F).
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for p in pts {
        let (x, y) = (p.x - ox, p.y - oy);
        let row = Vector3::new(x, y, 1.0);
        a += row * row.transpose();
        b -= row * (x * x + y * y);
    }
    let s = a.lu().solve(&b)?;
    let (cx, cy) = (-s[0] / 2.0, -s[1] / 2.0);
    let r2 = cx * cx + cy * cy - s[2];
    (r2 > 0.0).then(|| Vector3::new(cx, cy, r2.sqrt()))
}

/// The cluster `pts` as a pole, if it is small, round and bulges towards the sensor.
pub fn fit(pts: &[Beam], params: &Params) -> Option<Pole> {
    let n = pts.len();
    if n < params.pole_min_points.max(4) {
        return None;
    }
    // Small: every point within a diameter of the first (checked before any fitting).
    let (first, d2) = (&pts[0], (2.0 * params.pole_max_radius).powi(2));
    if pts
        .iter()
        .any(|p| (p.x - first.x).powi(2) + (p.y - first.y).powi(2) > d2)
    {
        return None;
    }
    let ox = pts.iter().map(|p| p.x).sum::<f64>() / n as f64;
    let oy = pts.iter().map(|p| p.y).sum::<f64>() / n as f64;
    let mut c = kasa(pts, ox, oy)?;
    for _ in 0..10 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for p in pts {
            let (dx, dy) = (p.x - ox - c[0], p.y - oy - c[1]);
            let d = dx.hypot(dy);
            let j = Vector3::new(-dx / d, -dy / d, -1.0);
            jtj += j * j.transpose();
            jtr += j * (d - c[2]);
        }
        let step = jtj.lu().solve(&jtr)?;
        c -= step;
        if step.norm() < 1e-9 {
            break;
        }
    }
    let radius = c[2];
    if !(params.pole_min_radius..=params.pole_max_radius).contains(&radius) {
        return None;
    }
    let (cx, cy) = (c[0] + ox, c[1] + oy);
    // The sensor sees the near side of a pole: its centre lies beyond the points.
    let mean_range = pts.iter().map(|p| p.range).sum::<f64>() / n as f64;
    if cx.hypot(cy) <= mean_range {
        return None;
    }
    // Sandwich covariance of the unweighted fit: ∂dᵢ/∂ρᵢ = uᵢ·eᵢ (beam · radial direction).
    let (mut jtj, mut meat) = (Matrix3::zeros(), Matrix3::zeros());
    let (mut ss, mut sigma2) = (0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p.x - cx, p.y - cy);
        let d = dx.hypot(dy);
        let j = Vector3::new(-dx / d, -dy / d, -1.0);
        let g = (p.ux * dx + p.uy * dy) / d;
        jtj += j * j.transpose();
        meat += j * j.transpose() * (g * g * p.sigma * p.sigma);
        ss += (d - radius).powi(2);
        sigma2 += p.sigma * p.sigma;
    }
    if (ss / n as f64).sqrt() > params.pole_max_rms_sigma * (sigma2 / n as f64).sqrt() {
        return None;
    }
    let bread = jtj.try_inverse()?;
    let cov = bread * meat * bread;
    Some(Pole {
        center: Xy { x: cx, y: cy },
        radius,
        covariance: [cov[(0, 0)], cov[(0, 1)], cov[(1, 0)], cov[(1, 1)]],
        points: n as u32,
    })
}
