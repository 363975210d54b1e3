//! The sparse normal equations H·δ = −g of the adjustment and their Cholesky factor.
//!
//! Poses are ordered once by approximate minimum degree on the pose graph (3×3 blocks
//! kept together), H is assembled in that order, and faer's sparse LLᵀ (supernodal when
//! faer finds that cheaper) reuses one symbolic analysis for every iteration. For the
//! covariances a simplicial factor is made once at the end, because the marginals are
//! read column by column from it ([`super::marginals`]).

use super::graph::Linearized;
use crate::error::{Error, Result};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::linalg::{SupernodalThreshold, amd};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use nalgebra::{Matrix3, Vector3};

/// Where an observation's blocks go in H: for each involved pose its block (None when the
/// pose is held fixed) and the offsets of the blocks within their block columns.
#[derive(Debug, Clone, Copy)]
pub struct Slots {
    blocks: [Option<usize>; 2],
    /// Position of the diagonal block within its block column, per involved pose.
    diag: [usize; 2],
    /// Position of the off-diagonal block (row = smaller block) within the larger's column.
    off: usize,
}

/// The normal equations and their factor.
pub struct System {
    n: usize,
    /// Block of each pose, `None` if fixed.
    block_of: Vec<Option<usize>>,
    /// Per block column, the blocks with entries in it (ascending, ending with itself).
    neighbours: Vec<Vec<usize>>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    symbolic: SymbolicCholesky<usize>,
    /// The simplicial analysis and factor for the marginals, made on first use.
    simplicial: Option<(SymbolicCholesky<usize>, Vec<f64>)>,
    /// Upper triangle of H, in `col_ptr`/`row_idx` layout.
    pub h: Vec<f64>,
    /// The gradient Jᵀ·Ω·r.
    pub g: Vec<f64>,
    damped: Vec<f64>,
    l_values: Vec<f64>,
    factor_mem: MemBuffer,
    solve_mem: MemBuffer,
}

fn faer_error(e: impl std::fmt::Display) -> Error {
    Error::library("faer", format!("sparse Cholesky: {e}"))
}

impl System {
    /// Builds the pattern for `n_poses` poses of which `fixed` are held, connected by
    /// observations over `pairs` (one or two poses each).
    ///
    /// # Errors
    /// When faer cannot analyse the pattern (out of memory, index overflow).
    pub fn new(
        n_poses: usize,
        fixed: &[bool],
        pairs: impl Iterator<Item = (usize, Option<usize>)> + Clone,
    ) -> Result<Self> {
        // Provisional numbering of the free poses, then AMD on their graph.
        let mut provisional = vec![usize::MAX; n_poses];
        let mut m = 0;
        for (p, slot) in provisional.iter_mut().enumerate() {
            if !fixed[p] {
                *slot = m;
                m += 1;
            }
        }
        let mut adjacency: Vec<Vec<usize>> = vec![Vec::new(); m];
        for (a, b) in pairs.clone() {
            if let Some(b) = b {
                let (fa, fb) = (provisional[a], provisional[b]);
                if fa != usize::MAX && fb != usize::MAX && fa != fb {
                    adjacency[fa.max(fb)].push(fa.min(fb));
                }
            }
        }
        let position = amd_order(&mut adjacency)?;
        let block_of: Vec<Option<usize>> = provisional
            .iter()
            .map(|&f| (f != usize::MAX).then(|| position[f]))
            .collect();
        let mut neighbours: Vec<Vec<usize>> = (0..m).map(|b| vec![b]).collect();
        for (a, b) in pairs {
            if let (Some(ba), Some(Some(bb))) = (block_of[a], b.map(|b| block_of[b])) {
                if ba != bb {
                    neighbours[ba.max(bb)].push(ba.min(bb));
                }
            }
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let n = 3 * m;
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (b, list) in neighbours.iter().enumerate() {
            for c in 0..3 {
                for &a in &list[..list.len() - 1] {
                    row_idx.extend(3 * a..3 * a + 3);
                }
                row_idx.extend(3 * b..=3 * b + c);
                col_ptr.push(row_idx.len());
            }
        }
        let symbolic = analyse(&col_ptr, &row_idx, SupernodalThreshold::AUTO)?;
        let factor_mem = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let solve_mem = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let nnz = row_idx.len();
        let l_len = symbolic.len_val();
        Ok(System {
            n,
            block_of,
            neighbours,
            col_ptr,
            row_idx,
            symbolic,
            simplicial: None,
            h: vec![0.0; nnz],
            g: vec![0.0; n],
            damped: vec![0.0; nnz],
            l_values: vec![0.0; l_len],
            factor_mem,
            solve_mem,
        })
    }

    /// Number of unknowns (3 per free pose).
    pub fn unknowns(&self) -> usize {
        self.n
    }

    /// Block of `pose`, `None` if it is fixed.
    pub fn block(&self, pose: usize) -> Option<usize> {
        self.block_of[pose]
    }

    fn position(&self, col_block: usize, row_block: usize) -> usize {
        self.neighbours[col_block]
            .binary_search(&row_block)
            .expect("block pair is in the pattern by construction")
    }

    /// Precomputes where an observation over `a` (and `b`) lands in H.
    pub fn slots(&self, a: usize, b: Option<usize>) -> Slots {
        let blocks = [self.block_of[a], b.and_then(|b| self.block_of[b])];
        let diag = blocks.map(|x| x.map_or(0, |x| self.neighbours[x].len() - 1));
        let off = match blocks {
            [Some(x), Some(y)] if x != y => self.position(x.max(y), x.min(y)),
            _ => 0,
        };
        Slots { blocks, diag, off }
    }

    /// Zeroes H and g.
    pub fn clear(&mut self) {
        self.h.fill(0.0);
        self.g.fill(0.0);
    }

    /// Adds one linearised observation with weight `w` (robust kernel) to H and g.
    pub fn add(&mut self, lin: &Linearized, slots: &Slots, w: f64) {
        let omega = lin.information * w;
        let count = if lin.binary { 2 } else { 1 };
        for u in 0..count {
            let Some(bu) = slots.blocks[u] else { continue };
            let ju = &lin.jacobians[u].1;
            let jt_omega = ju.transpose() * omega;
            self.put_diagonal(
                bu,
                slots.diag[u],
                &(jt_omega * ju),
                &(jt_omega * lin.residual),
            );
            if u == 1 {
                if let Some(b0) = slots.blocks[0].filter(|&b0| b0 != bu) {
                    // Rows of the smaller block, columns of the larger.
                    let (row_u, col_u) = if b0 < bu { (0, 1) } else { (1, 0) };
                    let jr = &lin.jacobians[row_u].1;
                    let jc = &lin.jacobians[col_u].1;
                    self.put_off_diagonal(b0.max(bu), slots.off, &(jr.transpose() * omega * jc));
                }
            }
        }
    }

    /// Adds `h` to the diagonal block of `pose` and `g` to its gradient (nothing when the
    /// pose is held).
    pub fn add_diagonal(&mut self, pose: usize, h: &Matrix3<f64>, g: &Vector3<f64>) {
        if let Some(b) = self.block_of[pose] {
            let diag = self.neighbours[b].len() - 1;
            self.put_diagonal(b, diag, h, g);
        }
    }

    /// Adds `h` (rows of pose `a`, columns of pose `b`) to H's block of the two poses
    /// (nothing when either is held). The two must be linked in the pattern.
    pub fn add_off_diagonal(&mut self, a: usize, b: usize, h: &Matrix3<f64>) {
        if let (Some(ba), Some(bb)) = (self.block_of[a], self.block_of[b]) {
            let (row, col, h) = if ba < bb {
                (ba, bb, *h)
            } else {
                (bb, ba, h.transpose())
            };
            let off = self.position(col, row);
            self.put_off_diagonal(col, off, &h);
        }
    }

    /// Adds the upper triangle of `h` to block `b`'s diagonal block (at `diag` within its
    /// column) and `g` to its gradient.
    fn put_diagonal(&mut self, b: usize, diag: usize, h: &Matrix3<f64>, g: &Vector3<f64>) {
        for r in 0..3 {
            self.g[3 * b + r] += g[r];
        }
        for c in 0..3 {
            let start = self.col_ptr[3 * b + c] + 3 * diag;
            for r in 0..=c {
                self.h[start + r] += h[(r, c)];
            }
        }
    }

    /// Adds `h` to the block at `off` within block column `col` (rows of a smaller block).
    fn put_off_diagonal(&mut self, col: usize, off: usize, h: &Matrix3<f64>) {
        for c in 0..3 {
            let start = self.col_ptr[3 * col + c] + 3 * off;
            for r in 0..3 {
                self.h[start + r] += h[(r, c)];
            }
        }
    }

    /// H's diagonal entry `c` (as damped, floored like in [`Self::factor`]).
    pub fn diagonal(&self, c: usize) -> f64 {
        self.h[self.col_ptr[c + 1] - 1].max(1e-12)
    }

    /// Factors H + λ·diag(H) (Levenberg-Marquardt with Marquardt's scaling; λ = 0 is
    /// Gauss-Newton). Returns false when it is not positive definite.
    pub fn factor(&mut self, lambda: f64) -> bool {
        self.damped.copy_from_slice(&self.h);
        if lambda > 0.0 {
            for c in 0..self.n {
                let d = self.col_ptr[c + 1] - 1; // the diagonal ends each column
                self.damped[d] += lambda * self.h[d].max(1e-12);
            }
        }
        let a = upper(self.n, &self.col_ptr, &self.row_idx, &self.damped);
        self.symbolic
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                a,
                Side::Upper,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut self.factor_mem),
                Default::default(),
            )
            .is_ok()
    }

    /// Solves with the last factor, in place.
    pub fn solve(&mut self, rhs: &mut [f64]) {
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, self.n, 1),
            Par::Seq,
            MemStack::new(&mut self.solve_mem),
        );
    }

    /// Factors H (undamped) for the marginals. Returns false when it is not positive
    /// definite.
    ///
    /// # Errors
    /// When faer cannot analyse the pattern.
    pub fn factor_simplicial(&mut self) -> Result<bool> {
        if self.simplicial.is_none() {
            let symbolic = analyse(
                &self.col_ptr,
                &self.row_idx,
                SupernodalThreshold::FORCE_SIMPLICIAL,
            )?;
            let len = symbolic.len_val();
            self.simplicial = Some((symbolic, vec![0.0; len]));
        }
        let (symbolic, values) = self.simplicial.as_mut().expect("made above");
        let mut mem = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let a = upper(self.n, &self.col_ptr, &self.row_idx, &self.h);
        Ok(symbolic
            .factorize_numeric_llt::<f64>(
                values,
                a,
                Side::Upper,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .is_ok())
    }

    /// The factor of [`Self::factor_simplicial`] (lower, by columns, diagonal first):
    /// column pointers, row indices and values; `None` before it ran.
    pub fn factor_parts(&self) -> Option<(&[usize], &[usize], &[f64])> {
        let (symbolic, values) = self.simplicial.as_ref()?;
        match symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(s) => Some((s.col_ptr(), s.row_idx(), values)),
            SymbolicCholeskyRaw::Supernodal(_) => None,
        }
    }
}

/// The matrix with `values` on the pattern (its upper triangle by columns), as faer reads it.
fn upper<'a>(
    n: usize,
    col_ptr: &'a [usize],
    row_idx: &'a [usize],
    values: &'a [f64],
) -> SparseColMatRef<'a, usize, f64> {
    SparseColMatRef::new(
        SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx),
        values,
    )
}

/// The symbolic analysis of the pattern, in the given (already fill-reducing) order.
fn analyse(
    col_ptr: &[usize],
    row_idx: &[usize],
    threshold: SupernodalThreshold,
) -> Result<SymbolicCholesky<usize>> {
    let n = col_ptr.len() - 1;
    let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
    factorize_symbolic_cholesky(
        pattern,
        Side::Upper,
        SymmetricOrdering::Identity,
        CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: threshold,
            ..Default::default()
        },
    )
    .map_err(faer_error)
}

/// AMD on a graph given as, per vertex, some of its neighbours (each edge once).
/// Returns the new position of each vertex.
fn amd_order(adjacency: &mut [Vec<usize>]) -> Result<Vec<usize>> {
    let m = adjacency.len();
    let mut col_ptr = Vec::with_capacity(m + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0);
    for (v, list) in adjacency.iter_mut().enumerate() {
        list.sort_unstable();
        list.dedup();
        row_idx.extend(list.iter().copied());
        row_idx.push(v);
        col_ptr.push(row_idx.len());
    }
    let mut fwd = vec![0usize; m];
    let mut inv = vec![0usize; m];
    if m > 0 {
        let pattern = SymbolicSparseColMatRef::new_checked(m, m, &col_ptr, None, &row_idx);
        let mut mem = MemBuffer::new(amd::order_scratch::<usize>(m, row_idx.len()));
        amd::order(
            &mut fwd,
            &mut inv,
            pattern,
            amd::Control::default(),
            MemStack::new(&mut mem),
        )
        .map_err(faer_error)?;
    }
    Ok(inv)
}
