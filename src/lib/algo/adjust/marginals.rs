//! Covariances of the estimate from the sparse factor, without a dense inverse.
//!
//! Takahashi's recursion gives the entries of Z = H⁻¹ on the pattern of the Cholesky
//! factor L, which holds every 3×3 pose block and every block of a pair of poses that an
//! observation links: exactly what the pose covariances and the redundancy numbers need.

use nalgebra::Matrix3;

/// The entries of H⁻¹ on the pattern of L (lower triangle, by columns).
pub struct SparseInverse<'a> {
    col_ptr: &'a [usize],
    row_idx: &'a [usize],
    z: Vec<f64>,
}

impl<'a> SparseInverse<'a> {
    /// Runs the recursion on the factor L = (`col_ptr`, `row_idx`, `l`), each column sorted
    /// with its diagonal first.
    pub fn new(col_ptr: &'a [usize], row_idx: &'a [usize], l: &[f64]) -> Self {
        let n = col_ptr.len() - 1;
        let mut z = vec![0.0; l.len()];
        // Where each row of the current column's pattern sits, usize::MAX when absent.
        let mut pos = vec![usize::MAX; n];
        let mut acc: Vec<f64> = Vec::new();
        for j in (0..n).rev() {
            let (start, end) = (col_ptr[j], col_ptr[j + 1]);
            let rows = &row_idx[start + 1..end];
            let lj = &l[start + 1..end];
            acc.clear();
            acc.resize(rows.len(), 0.0);
            for (q, &r) in rows.iter().enumerate() {
                pos[r] = q;
            }
            // acc[i] = Σ_k L_kj·Z_ik over k in the pattern; each pair (i, k) is read once,
            // from column min(i, k), whose pattern holds the other (elimination-tree property).
            for (q, &k) in rows.iter().enumerate() {
                let (ks, ke) = (col_ptr[k], col_ptr[k + 1]);
                acc[q] += lj[q] * z[ks];
                for p in ks + 1..ke {
                    let r = row_idx[p];
                    let pr = pos[r];
                    if pr != usize::MAX {
                        acc[pr] += lj[q] * z[p];
                        acc[q] += lj[pr] * z[p];
                    }
                }
            }
            let d = l[start];
            let mut sum = 0.0;
            for q in 0..rows.len() {
                let zij = -acc[q] / d;
                z[start + 1 + q] = zij;
                sum += lj[q] * zij;
            }
            z[start] = (1.0 / d - sum) / d;
            for &r in rows {
                pos[r] = usize::MAX;
            }
        }
        SparseInverse {
            col_ptr,
            row_idx,
            z,
        }
    }

    /// Entry (i, j) of H⁻¹; `None` if it is not on the pattern of L.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        let (s, e) = (self.col_ptr[c], self.col_ptr[c + 1]);
        self.row_idx[s..e]
            .binary_search(&r)
            .ok()
            .map(|p| self.z[s + p])
    }

    /// The 3×3 block of H⁻¹ between blocks `a` and `b`.
    ///
    /// # Panics
    /// If the block is not on the pattern (the blocks are not linked by an observation).
    pub fn block(&self, a: usize, b: usize) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| {
            self.get(3 * a + r, 3 * b + c)
                .expect("linked blocks are on the pattern of L")
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::solver::System;
    use super::super::synthetic::{Spec, manhattan};
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn selected_inverse_matches_the_dense_inverse() {
        let (problem, _) = manhattan(&Spec {
            poses: 60,
            edges: 110,
            sigma_xy: 0.05,
            sigma_theta: 0.01,
            seed: 3,
            corridor: None,
        });
        let pairs = || problem.observations.iter().map(|o| o.poses());
        let mut system = System::new(problem.poses.len(), &problem.fixed, pairs()).unwrap();
        for o in &problem.observations {
            let (a, b) = o.poses();
            system.add(&o.linearize(&problem.poses), &system.slots(a, b), 1.0);
        }
        assert!(system.factor(0.0) && system.factor_simplicial().unwrap());
        let n = system.unknowns();
        // Dense H from solves with unit vectors: H⁻¹ column by column.
        let mut dense = DMatrix::zeros(n, n);
        for c in 0..n {
            let mut e = vec![0.0; n];
            e[c] = 1.0;
            system.solve(&mut e);
            dense.set_column(c, &nalgebra::DVector::from_vec(e));
        }
        let (col_ptr, row_idx, l) = system.factor_parts().unwrap();
        let inverse = SparseInverse::new(col_ptr, row_idx, l);
        let mut checked = 0;
        for c in 0..n {
            for &r in &row_idx[col_ptr[c]..col_ptr[c + 1]] {
                let z = inverse.get(r, c).unwrap();
                assert!(
                    (z - dense[(r, c)]).abs() < 1e-9 * dense[(c, c)].abs().max(1e-12),
                    "({r}, {c})"
                );
                checked += 1;
            }
        }
        assert!(checked > 3 * n, "the pattern holds more than the diagonal");
    }
}
