//! The Gauss-Newton normal equations `H δ = -g` (`H = Σ AᵀA`, `g = Σ Aᵀb` over whitened
//! factor linearizations) stored as one sparse upper triangle, and their sparse Cholesky
//! factorization with faer.
//!
//! The sparsity pattern is built once per set of (variable, factor) structure; every factor
//! keeps the offsets of its blocks in the value array, so re-assembly after a relinearization is
//! a scatter with no searching. The symbolic factorization (fill-reducing ordering, elimination
//! tree, supernodes) depends only on that pattern and is reused for every numeric
//! factorization on it.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use super::factor::Linearized;

/// The linear system cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinearError {
    /// Some direction is unconstrained (a variable without enough factors, or the whole graph
    /// without a prior: the gauge is free).
    #[error("the linear system is not positive definite (an unconstrained variable, or no prior to fix the gauge)")]
    Indefinite,
    /// faer's symbolic factorization or AMD ordering failed (its error, formatted).
    #[error("sparse factorization failed: {0}")]
    Faer(String),
    /// A factor's linearization was asked for before it was computed (a smoother bug).
    #[error("factor {0} has no linearization to factor")]
    Unlinearized(usize),
}

/// Block-sparse normal equations on a fixed pattern.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    n: usize,
    offsets: Vec<usize>,
    dims: Vec<usize>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Upper triangle of H, column-major along `row_idx`.
    pub(crate) values: Vec<f64>,
    /// `-g`.
    pub(crate) rhs: Vec<f64>,
    diag_pos: Vec<usize>,
    /// Per factor: offset within each column of blocks (v0,v0), (min,max), (v1,v1).
    slots: Vec<[usize; 3]>,
}

impl NormalEquations {
    /// The pattern for variables of the given tangent dimensions and factors touching the
    /// given variable indices (one or two per factor).
    pub fn new(dims: &[usize], factor_vars: &[[usize; 2]], arity: &[usize]) -> Self {
        let nv = dims.len();
        let mut offsets = Vec::with_capacity(nv);
        let mut n = 0;
        for &d in dims {
            offsets.push(n);
            n += d;
        }
        let mut rows_of: Vec<Vec<usize>> = (0..nv).map(|c| vec![c]).collect();
        for (fv, &a) in factor_vars.iter().zip(arity) {
            if a == 2 {
                let (r, c) = (fv[0].min(fv[1]), fv[0].max(fv[1]));
                rows_of[c].push(r);
            }
        }
        // cum_of[c][k]: offset, within every scalar column of variable c, of the k-th row block
        // (sorted; the diagonal block is last and starts after all off-diagonal rows).
        let mut cum_of: Vec<Vec<usize>> = Vec::with_capacity(nv);
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        let mut diag_pos = Vec::with_capacity(n);
        col_ptr.push(0);
        for c in 0..nv {
            let rows = &mut rows_of[c];
            rows.sort_unstable();
            rows.dedup();
            let mut acc = 0;
            let mut cums = Vec::with_capacity(rows.len());
            for &r in rows.iter() {
                cums.push(acc);
                if r != c {
                    acc += dims[r];
                }
            }
            cum_of.push(cums);
            for k in 0..dims[c] {
                for &r in rows.iter().filter(|&&r| r != c) {
                    row_idx.extend(offsets[r]..offsets[r] + dims[r]);
                }
                row_idx.extend(offsets[c]..=offsets[c] + k);
                diag_pos.push(row_idx.len() - 1);
                col_ptr.push(row_idx.len());
            }
        }
        let cum = |r: usize, c: usize| -> usize {
            // Every (r, c) looked up here was inserted above, so the search succeeds.
            let k = rows_of[c].binary_search(&r).unwrap_or(0);
            cum_of[c][k]
        };
        let slots = factor_vars
            .iter()
            .zip(arity)
            .map(|(fv, &a)| {
                let s0 = cum(fv[0], fv[0]);
                if a == 2 {
                    let (r, c) = (fv[0].min(fv[1]), fv[0].max(fv[1]));
                    [s0, cum(r, c), cum(fv[1], fv[1])]
                } else {
                    [s0, 0, 0]
                }
            })
            .collect();
        let nnz = row_idx.len();
        Self {
            n,
            offsets,
            dims: dims.to_vec(),
            col_ptr,
            row_idx,
            values: vec![0.0; nnz],
            rhs: vec![0.0; n],
            diag_pos,
            slots,
        }
    }

    /// Scalar dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of stored entries of the upper triangle.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Scalar offset of variable `v`.
    pub fn offset(&self, v: usize) -> usize {
        self.offsets[v]
    }

    /// Whether two systems share a sparsity pattern (so a symbolic factorization carries over).
    pub fn same_pattern(&self, other: &NormalEquations) -> bool {
        self.col_ptr == other.col_ptr && self.row_idx == other.row_idx
    }

    /// Zeroes H and g.
    pub fn clear(&mut self) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
        self.rhs.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Adds factor `fi`'s linearization (it touches variables `vars[..arity]`).
    pub fn add(&mut self, fi: usize, vars: &[usize], lin: &Linearized) {
        let m = lin.dim;
        let slots = self.slots[fi];
        for p in 0..vars.len() {
            let vp = vars[p];
            let dp = self.dims[vp];
            let jp = &lin.jacobians[p];
            for i in 0..dp {
                let g: f64 = (0..m).map(|r| jp[(r, i)] * lin.residual[r]).sum();
                self.rhs[self.offsets[vp] + i] -= g;
            }
            for (q, &vq) in vars.iter().enumerate() {
                if vp > vq {
                    continue;
                }
                let jq = &lin.jacobians[q];
                let dq = self.dims[vq];
                let slot = if p == q {
                    if p == 0 {
                        slots[0]
                    } else {
                        slots[2]
                    }
                } else {
                    slots[1]
                };
                for k in 0..dq {
                    let base = self.col_ptr[self.offsets[vq] + k] + slot;
                    let imax = if p == q { k + 1 } else { dp };
                    for i in 0..imax {
                        let h: f64 = (0..m).map(|r| jp[(r, i)] * jq[(r, k)]).sum();
                        self.values[base + i] += h;
                    }
                }
            }
        }
    }

    /// Adds `lambda` to every diagonal entry (Levenberg-Marquardt damping, GTSAM's default
    /// `λ I`).
    pub fn add_diagonal(&mut self, lambda: f64) {
        for &p in &self.diag_pos {
            self.values[p] += lambda;
        }
    }

    /// `δᵀ H δ` from the stored upper triangle.
    pub fn quadratic_form(&self, x: &[f64]) -> f64 {
        let mut s = 0.0;
        for c in 0..self.n {
            for p in self.col_ptr[c]..self.col_ptr[c + 1] {
                let r = self.row_idx[p];
                let v = self.values[p] * x[r] * x[c];
                s += if r == c { v } else { 2.0 * v };
            }
        }
        s
    }

    fn symbolic_ref(&self) -> SymbolicSparseColMatRef<'_, usize> {
        SymbolicSparseColMatRef::new_checked(self.n, self.n, &self.col_ptr, None, &self.row_idx)
    }
}

/// How to order the elimination.
#[derive(Debug, Clone)]
pub enum Ordering {
    /// A fresh approximate-minimum-degree ordering of the current pattern.
    Amd,
    /// The matrix is already in elimination order (assembled permuted): no permutation.
    Identity,
    /// A given variable (block) order: `order[k]` is the variable eliminated k-th.
    Blocks(Vec<usize>),
}

/// A sparse Cholesky factor `P H Pᵀ = L Lᵀ` with its reusable symbolic part.
pub struct Cholesky {
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    buffer: MemBuffer,
    n: usize,
}

impl std::fmt::Debug for Cholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cholesky")
            .field("n", &self.n)
            .field("l_len", &self.l_values.len())
            .finish()
    }
}

impl Cholesky {
    /// The symbolic analysis of `ne`'s pattern with the given ordering.
    pub fn analyze(ne: &NormalEquations, ordering: &Ordering) -> Result<Self, LinearError> {
        let (fwd, inv);
        let ord = match ordering {
            Ordering::Amd => SymmetricOrdering::Amd,
            Ordering::Identity => SymmetricOrdering::Identity,
            Ordering::Blocks(order) => {
                let mut f = Vec::with_capacity(ne.n);
                for &v in order {
                    f.extend(ne.offsets[v]..ne.offsets[v] + ne.dims[v]);
                }
                let mut i = vec![0usize; ne.n];
                for (new, &old) in f.iter().enumerate() {
                    i[old] = new;
                }
                fwd = f;
                inv = i;
                SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&fwd, &inv, ne.n))
            }
        };
        let symbolic = factorize_symbolic_cholesky(
            ne.symbolic_ref(),
            Side::Upper,
            ord,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| LinearError::Faer(format!("{e:?}")))?;
        let scratch = symbolic
            .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(3, Par::Seq));
        Ok(Self {
            l_values: vec![0.0; symbolic.len_val()],
            buffer: MemBuffer::new(scratch),
            symbolic,
            n: ne.n,
        })
    }

    /// Stored length of the factor (a measure of fill).
    pub fn factor_len(&self) -> usize {
        self.symbolic.len_val()
    }

    /// The variable elimination order implied by the (scalar) permutation: each variable at
    /// the position of its first scalar.
    pub fn block_order(&self, ne: &NormalEquations) -> Vec<usize> {
        let nv = ne.dims.len();
        let mut first = vec![usize::MAX; nv];
        match self.symbolic.perm() {
            Some(p) => {
                let (fwd, _) = p.arrays();
                let mut var_of = vec![0usize; ne.n];
                for v in 0..nv {
                    var_of[ne.offsets[v]..ne.offsets[v] + ne.dims[v]].fill(v);
                }
                for (new, &old) in fwd.iter().enumerate() {
                    let v = var_of[old];
                    first[v] = first[v].min(new);
                }
            }
            None => first.iter_mut().enumerate().for_each(|(v, f)| *f = v),
        }
        let mut order: Vec<usize> = (0..nv).collect();
        order.sort_by_key(|&v| first[v]);
        order
    }

    /// Numeric factorization of `ne` (which must have the analyzed pattern).
    pub fn factorize(&mut self, ne: &NormalEquations) -> Result<(), LinearError> {
        let mat = SparseColMatRef::new(ne.symbolic_ref(), &ne.values);
        self.symbolic
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                mat,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.buffer),
                Default::default(),
            )
            .map(|_| ())
            .map_err(|_| LinearError::Indefinite)
    }

    /// Solves `H x = rhs` in place for `k` right-hand sides stored column-major in `rhs`.
    pub fn solve_in_place(&mut self, rhs: &mut [f64], k: usize) {
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.l_values);
        let stack_req = self.symbolic.solve_in_place_scratch::<f64>(k, Par::Seq);
        if k > 3 {
            let mut buf = MemBuffer::new(stack_req);
            let m = MatMut::from_column_major_slice_mut(rhs, self.n, k);
            llt.solve_in_place_with_conj(Conj::No, m, Par::Seq, MemStack::new(&mut buf));
        } else {
            let m = MatMut::from_column_major_slice_mut(rhs, self.n, k);
            llt.solve_in_place_with_conj(Conj::No, m, Par::Seq, MemStack::new(&mut self.buffer));
        }
    }
}
