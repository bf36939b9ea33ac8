//! A block sparse Cholesky factor of the smoother's information matrix that is refactored
//! only where an update changes it (the Bayes-tree idea of iSAM2, on a column factor).
//!
//! # Why only the top of the elimination tree changes
//!
//! Column `j` of `L` (one block column per variable) depends only on column `j` of `H` and on
//! the columns of `j`'s descendants in the elimination tree; a nonzero row of column `j` is an
//! ancestor of `j`. So when an update changes `H` only among a set `A` of variables (those of
//! new factors and of relinearized factors), the columns that change are exactly `A` and its
//! ancestors, the set `T`; every other column `R` keeps its values, including its rows in `T`
//! (`L_TR`). The new `T` columns are the factor of the Schur complement
//! `H_TT - L_TR L_TRᵀ`, with `T` eliminated after all of `R` in any order we like. That order
//! is a fresh AMD ordering of the Schur complement's pattern with the variables of the new
//! factors forced last, as iSAM2 does with CCOLAMD: the variables the next updates touch stay
//! near the root, so the next `T` is small.
//!
//! We write this factor by hand instead of calling faer's sparse Cholesky because faer factors
//! a whole matrix: splicing a refactored tail into its supernodal storage is not part of its
//! interface. Blocks are 3x3 (a landmark's 2x2 block padded with an identity pivot that no
//! other block couples to), so all arithmetic is on fixed-size nalgebra matrices.

use nalgebra::{Matrix3, Vector3};

use super::factor::Linearized;
use super::linear::LinearError;

const NONE: usize = usize::MAX;

/// The linearized factors the factor is built from, indexed like the smoother's.
#[derive(Debug, Clone, Copy)]
pub struct LinearFactors<'a> {
    /// Whitened linearization of each factor (all must be present for the variables refactored).
    pub lins: &'a [Option<Linearized>],
    /// Variable indices of each factor (the first `arity` are used).
    pub vars: &'a [[usize; 2]],
    /// Number of variables of each factor: 1 (a prior) or 2.
    pub arity: &'a [usize],
    /// Factors touching each variable.
    pub var_factors: &'a [Vec<usize>],
    /// Tangent dimension of each variable (2 or 3).
    pub dims: &'a [usize],
}

/// One block column of `L`: the diagonal block and the blocks below it, keyed by row variable.
#[derive(Debug, Clone, Default)]
struct Column {
    diag: Matrix3<f64>,
    rows: Vec<(usize, Matrix3<f64>)>,
}

/// What one refactorization did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refactor {
    /// Variables whose columns were (re)computed.
    pub eliminated: usize,
    /// Stored off-diagonal blocks of the whole factor afterwards.
    pub blocks: usize,
}

/// The block factor `H = L Lᵀ` with the forward-substituted right-hand side `y = L⁻¹ (-g)`.
#[derive(Debug, Clone, Default)]
pub struct PartialCholesky {
    /// Elimination position of each variable (monotonic counter; `NONE`: not in the factor).
    pos: Vec<usize>,
    next_pos: usize,
    /// Variables in the factor, in elimination order.
    order: Vec<usize>,
    cols: Vec<Column>,
    /// Per variable: the columns that have a block in its row.
    row_of: Vec<Vec<usize>>,
    /// Elimination-tree parent (`NONE`: a root or not in the factor).
    parent: Vec<usize>,
    y: Vec<Vector3<f64>>,
    blocks: usize,
}

impl PartialCholesky {
    /// Number of variables in the factor.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether no variable has been factored.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// Forgets the factor (the next refactorization then eliminates everything).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Stored off-diagonal blocks (a measure of fill).
    pub fn blocks(&self) -> usize {
        self.blocks
    }

    /// Refactors the columns of `affected` (variables whose rows of `H` changed, and variables
    /// not yet in the factor) and of their ancestors; `last` (the variables of the new factors)
    /// are eliminated last.
    pub fn refactor(
        &mut self,
        sys: &LinearFactors<'_>,
        affected: &[usize],
        last: &[usize],
    ) -> Result<Refactor, LinearError> {
        let n = sys.dims.len();
        self.pos.resize(n, NONE);
        self.cols.resize_with(n, Column::default);
        self.row_of.resize_with(n, Vec::new);
        self.parent.resize(n, NONE);
        self.y.resize(n, Vector3::zeros());

        // T: the affected variables and their ancestors.
        let mut local = vec![NONE; n];
        let mut top: Vec<usize> = Vec::new();
        for &a in affected {
            let mut v = a;
            while v != NONE && local[v] == NONE {
                local[v] = top.len();
                top.push(v);
                v = self.parent[v];
            }
        }
        for &t in &top {
            self.blocks -= self.cols[t].rows.len();
            self.cols[t] = Column::default();
            self.pos[t] = NONE;
            self.parent[t] = NONE;
        }
        for &t in &top {
            self.row_of[t].retain(|&k| local[k] == NONE);
        }

        // The Schur complement H_TT - L_TR L_TRᵀ and its right-hand side, block-sparse over T.
        let m = top.len();
        let mut schur = Schur::new(m, top.iter().map(|&t| sys.dims[t]));
        for (lt, &t) in top.iter().enumerate() {
            for &f in &sys.var_factors[t] {
                let lin = sys.lins[f].as_ref().ok_or(LinearError::Unlinearized(f))?;
                let vars = &sys.vars[f][..sys.arity[f]];
                let p = usize::from(vars[0] != t);
                let jt = padded_jacobian(lin, p, sys.dims[t]);
                let e = padded_residual(lin);
                schur.diag[lt] += jt.transpose() * jt;
                schur.rhs[lt] -= jt.transpose() * e;
                if vars.len() == 2 {
                    let u = vars[1 - p];
                    if local[u] != NONE {
                        let ju = padded_jacobian(lin, 1 - p, sys.dims[u]);
                        schur.add(local[u], lt, &(ju.transpose() * jt));
                    }
                }
            }
        }
        let mut boundary: Vec<usize> = Vec::new();
        let mut seen = vec![false; n];
        for &t in &top {
            for &r in &self.row_of[t] {
                if !seen[r] {
                    seen[r] = true;
                    boundary.push(r);
                }
            }
        }
        for &r in &boundary {
            let col = &self.cols[r];
            let yr = self.y[r];
            let in_top: Vec<(usize, Matrix3<f64>)> = col
                .rows
                .iter()
                .filter(|(i, _)| local[*i] != NONE)
                .map(|(i, b)| (local[*i], *b))
                .collect();
            schur.subtract_outer(&in_top, &yr);
        }

        // Eliminate T in a fill-reducing order, new factors' variables last.
        let order = schur.ordering(last.iter().filter_map(|&v| {
            let l = local.get(v).copied().unwrap_or(NONE);
            (l != NONE).then_some(l)
        }))?;
        for &lp in &order {
            let p = top[lp];
            let diag = schur.diag[lp];
            let l = diag.cholesky().ok_or(LinearError::Indefinite)?.l();
            let rows: Vec<(usize, Matrix3<f64>)> = std::mem::take(&mut schur.adj[lp])
                .into_iter()
                .filter(|(i, _)| !schur.done[*i])
                .map(|(i, s_ip)| {
                    // L_ip = S_ip L_pp⁻ᵀ, i.e. L_pp L_ipᵀ = S_ipᵀ.
                    let lt = l
                        .solve_lower_triangular(&s_ip.transpose())
                        .unwrap_or_else(Matrix3::zeros);
                    (i, lt.transpose())
                })
                .collect();
            let yp = l
                .solve_lower_triangular(&schur.rhs[lp])
                .unwrap_or_else(Vector3::zeros);
            schur.done[lp] = true;
            schur.subtract_outer(&rows, &yp);
            self.pos[p] = self.next_pos;
            self.next_pos += 1;
            self.y[p] = yp;
            for &(i, _) in &rows {
                self.row_of[top[i]].push(p);
            }
            self.blocks += rows.len();
            self.cols[p] = Column {
                diag: l,
                rows: rows.into_iter().map(|(i, b)| (top[i], b)).collect(),
            };
        }
        for &v in top.iter().chain(&boundary) {
            self.parent[v] = self.cols[v]
                .rows
                .iter()
                .map(|(i, _)| *i)
                .min_by_key(|&i| self.pos[i])
                .unwrap_or(NONE);
        }
        self.order.retain(|&v| local[v] == NONE);
        self.order.extend(order.iter().map(|&lp| top[lp]));
        Ok(Refactor {
            eliminated: m,
            blocks: self.blocks,
        })
    }

    /// Back-substitution `δ = L⁻ᵀ y` for every variable in the factor, written at `offsets`.
    pub fn solve_delta(&self, dims: &[usize], offsets: &[usize], delta: &mut [f64]) {
        let mut x = vec![Vector3::zeros(); self.pos.len()];
        for &v in self.order.iter().rev() {
            x[v] = self.back_step(v, self.y[v], &x);
            let o = offsets[v];
            delta[o..o + dims[v]].copy_from_slice(&x[v].as_slice()[..dims[v]]);
        }
    }

    /// Whether variable `v` is in the factor.
    pub fn contains(&self, v: usize) -> bool {
        self.pos.get(v).is_some_and(|&p| p != NONE)
    }

    /// `δ_v` alone (padded to 3): the rows of a column are its ancestors, so only the path
    /// from `v` to its root is back-substituted. For the newest pose, which the ordering keeps
    /// near the root, this is a few blocks.
    pub fn delta_of(&self, v: usize) -> Option<Vector3<f64>> {
        let path = self.path_to_root(v)?;
        let y: Vec<Vector3<f64>> = path.vars.iter().map(|&u| self.y[u]).collect();
        Some(self.back_substitute_path(&path, y))
    }

    /// `v` and its ancestors, bottom up (positions increase along it).
    fn path_to_root(&self, v: usize) -> Option<Path> {
        if !self.contains(v) {
            return None;
        }
        let mut vars = vec![v];
        let mut u = self.parent[v];
        while u != NONE {
            vars.push(u);
            u = self.parent[u];
        }
        let pos = vars.iter().map(|&u| self.pos[u]).collect();
        Some(Path { vars, pos })
    }

    /// `x_v` of `Lᵀ x = z` where `z` is zero off the path (`z[c]` for `path.vars[c]`).
    fn back_substitute_path(&self, path: &Path, z: Vec<Vector3<f64>>) -> Vector3<f64> {
        let mut x = z;
        for c in (0..path.vars.len()).rev() {
            let u = path.vars[c];
            x[c] = self.back_step_with(u, x[c], |i| {
                path.index(self.pos[i])
                    .map_or_else(Vector3::zeros, |k| x[k])
            });
        }
        x[0]
    }

    fn back_step(&self, v: usize, rhs: Vector3<f64>, x: &[Vector3<f64>]) -> Vector3<f64> {
        self.back_step_with(v, rhs, |i| x[i])
    }

    /// `x_v = L_vv⁻ᵀ (rhs - Σ_i L_ivᵀ x_i)`. The triangular solve cannot fail: the diagonal
    /// of a Cholesky factor is positive.
    fn back_step_with(
        &self,
        v: usize,
        rhs: Vector3<f64>,
        x: impl Fn(usize) -> Vector3<f64>,
    ) -> Vector3<f64> {
        let col = &self.cols[v];
        let mut r = rhs;
        for (i, b) in &col.rows {
            r -= b.transpose() * x(*i);
        }
        col.diag
            .transpose()
            .solve_upper_triangular(&r)
            .unwrap_or_else(Vector3::zeros)
    }

    /// The `d x d` diagonal block of `H⁻¹` for variable `v`, from `d` solves `H x = e_k`.
    /// Both triangular solves stay on the path from `v` to its root: `L⁻¹ e_k` is nonzero
    /// only there, and `x_v` needs only its ancestors.
    pub fn inverse_block(&self, v: usize, d: usize) -> Option<Matrix3<f64>> {
        let path = self.path_to_root(v)?;
        let mut out = Matrix3::zeros();
        for k in 0..d {
            let mut z = vec![Vector3::zeros(); path.vars.len()];
            z[0][k] = 1.0;
            for c in 0..path.vars.len() {
                let col = &self.cols[path.vars[c]];
                let zc = col
                    .diag
                    .solve_lower_triangular(&z[c])
                    .unwrap_or_else(Vector3::zeros);
                z[c] = zc;
                for (i, blk) in &col.rows {
                    if let Some(r) = path.index(self.pos[*i]) {
                        z[r] -= blk * zc;
                    }
                }
            }
            let x = self.back_substitute_path(&path, z);
            for r in 0..d {
                out[(r, k)] = x[r];
            }
        }
        Some((out + out.transpose()) * 0.5)
    }
}

/// A variable and its ancestors in the elimination tree, bottom up.
struct Path {
    vars: Vec<usize>,
    /// Elimination positions of `vars` (increasing).
    pos: Vec<usize>,
}

impl Path {
    /// The index in the path of the variable at elimination position `pos`.
    fn index(&self, pos: usize) -> Option<usize> {
        self.pos.binary_search(&pos).ok()
    }
}

/// A block-sparse symmetric matrix over the variables being eliminated, stored twice (each
/// off-diagonal block under both of its variables) so elimination finds a pivot's neighbours
/// directly.
struct Schur {
    diag: Vec<Matrix3<f64>>,
    /// `adj[k]`: blocks `(i, S_ik)` (rows of variable i, columns of variable k).
    adj: Vec<Vec<(usize, Matrix3<f64>)>>,
    rhs: Vec<Vector3<f64>>,
    /// Eliminated variables (their blocks left in neighbours' lists are dropped lazily).
    done: Vec<bool>,
    /// Scratch: position of each variable in the list being updated (`NONE` elsewhere).
    slot: Vec<usize>,
}

impl Schur {
    fn new(m: usize, dims: impl Iterator<Item = usize>) -> Self {
        let diag = dims
            .map(|d| {
                // The padding pivot of a 2-dimensional variable.
                let mut b = Matrix3::zeros();
                for k in d..3 {
                    b[(k, k)] = 1.0;
                }
                b
            })
            .collect();
        Self {
            diag,
            adj: vec![Vec::new(); m],
            rhs: vec![Vector3::zeros(); m],
            done: vec![false; m],
            slot: vec![NONE; m],
        }
    }

    /// `S_ik += b` in the list of `k` only (the caller adds `S_ki += bᵀ` from the other side).
    fn add(&mut self, i: usize, k: usize, b: &Matrix3<f64>) {
        Self::add_one(&mut self.adj[k], i, b);
    }

    fn add_one(list: &mut Vec<(usize, Matrix3<f64>)>, i: usize, b: &Matrix3<f64>) {
        match list.iter_mut().find(|(j, _)| *j == i) {
            Some((_, s)) => *s += b,
            None => list.push((i, *b)),
        }
    }

    /// `S -= C Cᵀ` and `rhs -= C y` for a column `C` of blocks `(i, C_i)` (the update of
    /// one elimination step). Each updated list is scattered into `slot` first, so a pivot with
    /// `d` neighbours costs `O(d²)` block products and no searching.
    fn subtract_outer(&mut self, col: &[(usize, Matrix3<f64>)], y: &Vector3<f64>) {
        for (i, ci) in col {
            self.rhs[*i] -= ci * y;
            self.diag[*i] -= ci * ci.transpose();
        }
        if col.len() < 2 {
            return;
        }
        for (k, ck) in col {
            let done = &self.done;
            let list = &mut self.adj[*k];
            list.retain(|(j, _)| !done[*j]);
            for (p, (j, _)) in list.iter().enumerate() {
                self.slot[*j] = p;
            }
            for (i, ci) in col {
                if i == k {
                    continue;
                }
                let b = ci * ck.transpose();
                match self.slot[*i] {
                    NONE => {
                        self.slot[*i] = list.len();
                        list.push((*i, -b));
                    }
                    p => list[p].1 -= b,
                }
            }
            for (j, _) in list.iter() {
                self.slot[*j] = NONE;
            }
        }
    }

    /// AMD on the block pattern, then the `last` variables moved to the end (in AMD order).
    fn ordering(&self, last: impl Iterator<Item = usize>) -> Result<Vec<usize>, LinearError> {
        let m = self.diag.len();
        let mut col_ptr = Vec::with_capacity(m + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0usize);
        for (k, list) in self.adj.iter().enumerate() {
            let mut rows: Vec<usize> = list.iter().map(|(i, _)| *i).collect();
            rows.push(k);
            rows.sort_unstable();
            rows.dedup();
            row_idx.extend(rows);
            col_ptr.push(row_idx.len());
        }
        let mut perm = vec![0usize; m];
        let mut perm_inv = vec![0usize; m];
        if m > 0 {
            let pattern =
                faer::sparse::SymbolicSparseColMatRef::new_checked(m, m, &col_ptr, None, &row_idx);
            let req = faer::sparse::linalg::amd::order_scratch::<usize>(m, row_idx.len());
            let mut buf = faer::dyn_stack::MemBuffer::new(req);
            faer::sparse::linalg::amd::order(
                &mut perm,
                &mut perm_inv,
                pattern,
                Default::default(),
                faer::dyn_stack::MemStack::new(&mut buf),
            )
            .map_err(LinearError::Ordering)?;
        }
        let mut is_last = vec![false; m];
        for l in last {
            is_last[l] = true;
        }
        let (mut first, tail): (Vec<usize>, Vec<usize>) =
            perm.into_iter().partition(|&v| !is_last[v]);
        first.extend(tail);
        Ok(first)
    }
}

fn padded_jacobian(lin: &Linearized, p: usize, d: usize) -> Matrix3<f64> {
    let mut j = Matrix3::zeros();
    for r in 0..lin.dim {
        for c in 0..d {
            j[(r, c)] = lin.jacobians[p][(r, c)];
        }
    }
    j
}

fn padded_residual(lin: &Linearized) -> Vector3<f64> {
    let mut e = Vector3::zeros();
    for r in 0..lin.dim {
        e[r] = lin.residual[r];
    }
    e
}
