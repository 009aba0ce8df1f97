//! Solvers of the reduced camera system `S dc = rhs` (symmetric positive definite).
//!
//! - Dense: S copied into a dense matrix, Cholesky `S = L L^T` (faer), O(n^3) but
//!   unbeatable for a few hundred camera parameters.
//! - Sparse: S as a compressed-column upper triangle whose pattern (and the map from S's
//!   block storage to it) is built once; faer's supernodal symbolic analysis is computed
//!   once, with the smaller-fill of two orderings (AMD, or a nested dissection of the
//!   camera-block graph), and only the numeric factorisation is repeated each iteration, into
//!   a factor and workspace allocated once.
//! - PCG: conjugate gradients on S with the block-Jacobi ("Schur-Jacobi") preconditioner
//!   `M = blockdiag(S_bb)^-1`, stopping at `|S x - rhs| <= tol |rhs|`. The product `S x` runs
//!   in parallel over a fixed number of block-row ranges (balanced by storage, chosen from the
//!   problem only), each into its own copy of the result; the copies are summed in range
//!   order, so the iterates do not depend on the thread count.
//!
//! faer is wrapped here only, since its API changes between 0.x releases.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::Solve;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, Side};
use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::structure::Structure;

/// One of the three reduced-system solvers, with its reusable analysis.
pub(crate) enum ReducedSolver {
    Dense,
    Sparse(Box<SparseSchurSolver>),
    Pcg { tol: f64, max_iter: usize },
}

/// Statistics of one linear solve.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SolveInfo {
    /// PCG iterations (0 for direct solvers).
    pub iterations: usize,
}

pub(crate) struct SparseSchurSolver {
    symbolic_mat: SymbolicSparseColMat<usize>,
    symbolic: SymbolicCholesky<usize>,
    /// Per block row of S, per stored value: its index in the CSC values (`usize::MAX` for
    /// the strictly lower part of diagonal blocks).
    map: Vec<Vec<usize>>,
    values: Vec<f64>,
    /// Values of the factor L and the scratch memory of the factorisation and of a
    /// one-column solve, allocated once and reused every iteration.
    l_values: Vec<f64>,
    scratch: MemBuffer,
    factored: bool,
}

impl SparseSchurSolver {
    pub fn new(st: &Structure) -> Result<Self, String> {
        let nb = st.blocks.len();
        let n = st.num_cam_params;
        // Block columns: for each b2 the rows b1 <= b2 that hold a block, in increasing b1.
        let mut cols: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nb];
        for (b1, row) in st.rows.iter().enumerate() {
            for rb in row {
                if let Some(c) = cols.get_mut(rb.b2) {
                    c.push((b1, rb.off));
                }
            }
        }
        let mut map: Vec<Vec<usize>> = st.row_len.iter().map(|&l| vec![usize::MAX; l]).collect();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (b2, list) in cols.iter_mut().enumerate() {
            list.sort_unstable();
            let n2 = st.blocks[b2].size;
            for c2 in 0..n2 {
                for &(b1, off) in list.iter() {
                    let (o1, n1) = (st.blocks[b1].offset, st.blocks[b1].size);
                    let last = if b1 == b2 { c2 + 1 } else { n1 };
                    for r1 in 0..last {
                        map[b1][off + r1 * n2 + c2] = row_idx.len();
                        row_idx.push(o1 + r1);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let nnz = row_idx.len();
        let symbolic_mat = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic = symbolic_analysis(st, &symbolic_mat)?;
        let par = faer::get_global_parallelism();
        let req = symbolic
            .factorize_numeric_llt_scratch::<f64>(par, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, par));
        let scratch = MemBuffer::try_new(req)
            .map_err(|e| format!("cannot allocate the sparse Cholesky workspace: {e:?}"))?;
        Ok(Self {
            l_values: vec![0.0; symbolic.len_val()],
            symbolic_mat,
            symbolic,
            map,
            values: vec![0.0; nnz],
            scratch,
            factored: false,
        })
    }

    fn factor(&mut self, rows: &[Vec<f64>]) -> Result<(), String> {
        self.factored = false;
        for (row, map) in rows.iter().zip(&self.map) {
            for (v, &k) in row.iter().zip(map) {
                if let Some(slot) = self.values.get_mut(k) {
                    *slot = *v;
                }
            }
        }
        let mat = SparseColMatRef::new(self.symbolic_mat.as_ref(), &self.values);
        let par = faer::get_global_parallelism();
        self.symbolic
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                mat,
                Side::Upper,
                Default::default(),
                par,
                MemStack::new(&mut self.scratch),
                Default::default(),
            )
            .map_err(|e| format!("sparse Cholesky of the reduced camera matrix failed: {e:?}"))?;
        self.factored = true;
        Ok(())
    }

    /// Solves `L L^T x = b` in place for every column of `b` (after [`Self::factor`]).
    fn solve_in_place(&mut self, b: &mut Mat<f64>) -> Result<(), String> {
        if !self.factored {
            return Err("no factorisation".into());
        }
        let par = faer::get_global_parallelism();
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.l_values);
        if b.ncols() == 1 {
            llt.solve_in_place_with_conj(
                Conj::No,
                b.as_mut(),
                par,
                MemStack::new(&mut self.scratch),
            );
        } else {
            let mut buf =
                MemBuffer::try_new(self.symbolic.solve_in_place_scratch::<f64>(b.ncols(), par))
                    .map_err(|e| format!("cannot allocate the sparse solve workspace: {e:?}"))?;
            llt.solve_in_place_with_conj(Conj::No, b.as_mut(), par, MemStack::new(&mut buf));
        }
        Ok(())
    }
}

impl SparseSchurSolver {
    /// [`Self::solve_in_place`] with its own workspace, so that a factorisation can be shared.
    fn solve_shared(&self, b: &mut Mat<f64>) -> Result<(), String> {
        if !self.factored {
            return Err("no factorisation".into());
        }
        let par = faer::get_global_parallelism();
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.l_values);
        let mut buf =
            MemBuffer::try_new(self.symbolic.solve_in_place_scratch::<f64>(b.ncols(), par))
                .map_err(|e| format!("cannot allocate the sparse solve workspace: {e:?}"))?;
        llt.solve_in_place_with_conj(Conj::No, b.as_mut(), par, MemStack::new(&mut buf));
        Ok(())
    }
}

/// Pivots `L_kk^2` of the Jacobi-scaled S below this mean a numerically singular S: the
/// parameter is determined to less than about 1e-6 of its own scale by the others.
pub(crate) const MIN_RELATIVE_PIVOT: f64 = 1e-12;

/// A Cholesky factorisation of the undamped reduced camera matrix, kept for covariance
/// queries (solves through `&self`).
pub(crate) enum Factor {
    Dense(faer::linalg::solvers::Llt<f64>),
    Sparse(Box<SparseSchurSolver>),
}

impl Factor {
    /// Factors S densely (`dense`) or with the sparse supernodal Cholesky. An error means S
    /// is singular (a non-positive pivot; for the dense factor also a relative pivot below
    /// [`MIN_RELATIVE_PIVOT`]).
    pub fn new(st: &Structure, rows: &[Vec<f64>], dense: bool) -> Result<Factor, String> {
        if dense || st.num_cam_params == 0 {
            let m = dense_from_rows(st, rows);
            let llt = m
                .llt(Side::Lower)
                .map_err(|e| format!("non-positive pivot ({e:?})"))?;
            let l = llt.L();
            for k in 0..m.nrows() {
                let rel = l[(k, k)] * l[(k, k)] / m[(k, k)];
                if !(rel > MIN_RELATIVE_PIVOT) {
                    return Err(format!(
                        "relative pivot {rel:.1e} of camera-side parameter {k}"
                    ));
                }
            }
            Ok(Factor::Dense(llt))
        } else {
            let mut s = SparseSchurSolver::new(st)?;
            s.factor(rows)?;
            Ok(Factor::Sparse(Box::new(s)))
        }
    }

    /// `b <- S^-1 b`.
    pub fn solve(&self, b: &mut Mat<f64>) -> Result<(), String> {
        if b.nrows() == 0 || b.ncols() == 0 {
            return Ok(());
        }
        match self {
            Factor::Dense(llt) => {
                llt.solve_in_place(b.as_mut());
                Ok(())
            }
            Factor::Sparse(s) => s.solve_shared(b),
        }
    }
}

/// The undetermined directions of S: eigenvectors of the Jacobi-scaled dense S whose
/// eigenvalue is below `1e-10` of the largest, each as its significant `(parameter, weight)`
/// components (|weight| > 0.1, largest first). Empty when S is too large to decompose
/// densely (more than `max_params` parameters).
pub(crate) fn null_directions(
    st: &Structure,
    rows: &[Vec<f64>],
    max_params: usize,
) -> Vec<Vec<(usize, f64)>> {
    let n = st.num_cam_params;
    if n == 0 || n > max_params {
        return Vec::new();
    }
    let m = dense_from_rows(st, rows);
    let d: Vec<f64> = (0..n).map(|k| m[(k, k)].abs().max(1e-300).sqrt()).collect();
    let scaled = DMatrix::from_fn(n, n, |i, j| m[(i, j)] / (d[i] * d[j]));
    let eig = nalgebra::SymmetricEigen::new(scaled);
    let top = eig.eigenvalues.amax().max(1e-300);
    let mut out = Vec::new();
    for (k, &ev) in eig.eigenvalues.iter().enumerate() {
        if ev < 1e-10 * top {
            let v = eig.eigenvectors.column(k);
            let mut parts: Vec<(usize, f64)> = v
                .iter()
                .enumerate()
                .filter(|(_, w)| w.abs() > 0.1)
                .map(|(i, w)| (i, *w))
                .collect();
            parts.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
            out.push(parts);
        }
    }
    out
}

/// Symbolic Cholesky analysis of the reduced camera matrix. Two fill-reducing orderings are
/// analysed and the one with the smaller factor is kept (both are functions of the structure
/// only): faer's AMD on the scalar pattern, and a nested dissection of the camera-block graph
/// ([`block_nested_dissection`]), which on grid-like camera graphs (large surveys, aerial
/// blocks) gives far less fill than minimum degree.
fn symbolic_analysis(
    st: &Structure,
    mat: &SymbolicSparseColMat<usize>,
) -> Result<SymbolicCholesky<usize>, String> {
    let analyse = |ord: SymmetricOrdering<'_, usize>| {
        factorize_symbolic_cholesky(mat.as_ref(), Side::Upper, ord, Default::default())
            .map_err(|e| format!("symbolic Cholesky analysis failed: {e:?}"))
    };
    let amd = analyse(SymmetricOrdering::Amd)?;
    if st.blocks.len() < ND_MIN_BLOCKS {
        return Ok(amd);
    }
    let order = block_nested_dissection(st);
    let mut fwd = Vec::with_capacity(st.num_cam_params);
    for &b in &order {
        let cb = &st.blocks[b];
        fwd.extend(cb.offset..cb.offset + cb.size);
    }
    let mut inv = vec![0; fwd.len()];
    for (i, &f) in fwd.iter().enumerate() {
        inv[f] = i;
    }
    if fwd.len() != st.num_cam_params {
        return Ok(amd);
    }
    let perm = PermRef::new_checked(&fwd, &inv, fwd.len());
    let nd = analyse(SymmetricOrdering::Custom(perm))?;
    Ok(if nd.len_val() < amd.len_val() {
        nd
    } else {
        amd
    })
}

/// Nested dissection is tried from this many camera blocks on.
const ND_MIN_BLOCKS: usize = 64;
/// Parts of at most this many parameters are not dissected further.
const ND_LEAF_PARAMS: usize = 64;

/// A fill-reducing order of the camera blocks by nested dissection of the block graph
/// (blocks adjacent when S holds a block between them): each connected part is split by a
/// level set of a breadth-first search from a pseudo-peripheral block (the level at half the
/// parameter weight), the two sides are ordered recursively and the separator last.
/// Deterministic; a function of the structure only.
fn block_nested_dissection(st: &Structure) -> Vec<usize> {
    let nb = st.blocks.len();
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nb];
    for (b1, row) in st.rows.iter().enumerate() {
        for rb in row {
            if rb.b2 != b1 && rb.b2 < nb {
                adj[b1].push(rb.b2);
                adj[rb.b2].push(b1);
            }
        }
    }
    let weight: Vec<usize> = st.blocks.iter().map(|b| b.size.max(1)).collect();
    // Per block: the id of the part it belongs to now, and its BFS level.
    let mut part = vec![0usize; nb];
    let mut level = vec![usize::MAX; nb];
    let mut next_part = 1;
    let mut order = Vec::with_capacity(nb);
    // Work list of parts; a separator is pushed as `Emit` so that it lands after both sides.
    enum Job {
        Split(Vec<usize>),
        Emit(Vec<usize>),
    }
    let mut jobs = vec![Job::Split((0..nb).collect())];
    // BFS over the blocks of part `id` from `root`; returns the visit order and levels.
    let bfs = |root: usize, id: usize, part: &[usize], level: &mut [usize]| -> Vec<usize> {
        let mut queue = vec![root];
        level[root] = 0;
        let mut head = 0;
        while let Some(&u) = queue.get(head) {
            head += 1;
            for &v in &adj[u] {
                if part[v] == id && level[v] == usize::MAX {
                    level[v] = level[u] + 1;
                    queue.push(v);
                }
            }
        }
        queue
    };
    while let Some(job) = jobs.pop() {
        let nodes = match job {
            Job::Emit(sep) => {
                order.extend(sep);
                continue;
            }
            Job::Split(nodes) => nodes,
        };
        let total: usize = nodes.iter().map(|&b| weight[b]).sum();
        if total <= ND_LEAF_PARAMS || nodes.len() < 4 {
            order.extend(nodes);
            continue;
        }
        let id = next_part;
        next_part += 1;
        for &b in &nodes {
            part[b] = id;
            level[b] = usize::MAX;
        }
        // Connected component of the first block, from a pseudo-peripheral root.
        let mut root = nodes[0];
        let mut visit = bfs(root, id, &part, &mut level);
        for _ in 0..4 {
            let last = visit.last().copied().unwrap_or(root);
            let ecc = level[last];
            for &b in &visit {
                level[b] = usize::MAX;
            }
            let cand = bfs(last, id, &part, &mut level);
            let new_ecc = cand.last().map_or(0, |&b| level[b]);
            root = last;
            visit = cand;
            if new_ecc <= ecc {
                break;
            }
        }
        let _ = root;
        if visit.len() < nodes.len() {
            // Several components: dissect the rest separately, then this one.
            let rest: Vec<usize> = nodes
                .iter()
                .copied()
                .filter(|&b| level[b] == usize::MAX)
                .collect();
            jobs.push(Job::Split(rest));
            jobs.push(Job::Split(visit));
            continue;
        }
        let depth = visit.last().map_or(0, |&b| level[b]);
        if depth < 2 {
            order.extend(nodes);
            continue;
        }
        // Separator level: where the weight of the levels before it reaches half.
        let mut lw = vec![0usize; depth + 1];
        for &b in &visit {
            lw[level[b]] += weight[b];
        }
        let mut acc = 0;
        let mut m = 1;
        for (l, &w) in lw.iter().enumerate() {
            if acc + w > total / 2 {
                m = l;
                break;
            }
            acc += w;
        }
        let m = m.clamp(1, depth - 1);
        let (mut a, mut sep, mut b) = (Vec::new(), Vec::new(), Vec::new());
        for &u in &visit {
            match level[u].cmp(&m) {
                std::cmp::Ordering::Less => a.push(u),
                std::cmp::Ordering::Equal => sep.push(u),
                std::cmp::Ordering::Greater => b.push(u),
            }
        }
        // Separator blocks without a neighbour beyond the separator join the near side.
        let (keep, to_a): (Vec<usize>, Vec<usize>) = sep
            .into_iter()
            .partition(|&u| adj[u].iter().any(|&v| part[v] == id && level[v] > m));
        a.extend(to_a);
        a.sort_unstable();
        b.sort_unstable();
        let mut keep = keep;
        keep.sort_unstable();
        jobs.push(Job::Emit(keep));
        jobs.push(Job::Split(b));
        jobs.push(Job::Split(a));
    }
    order
}

fn dense_from_rows(st: &Structure, rows: &[Vec<f64>]) -> Mat<f64> {
    let n = st.num_cam_params;
    let mut m = Mat::<f64>::zeros(n, n);
    for (b1, row) in rows.iter().enumerate() {
        let (o1, n1) = (st.blocks[b1].offset, st.blocks[b1].size);
        for rb in &st.rows[b1] {
            let (o2, n2) = (st.blocks[rb.b2].offset, st.blocks[rb.b2].size);
            for r in 0..n1 {
                for c in 0..n2 {
                    let v = row[rb.off + r * n2 + c];
                    m[(o1 + r, o2 + c)] = v;
                    m[(o2 + c, o1 + r)] = v;
                }
            }
        }
    }
    m
}

/// Block-row ranges of the parallel `S x`: at most this many.
const MATVEC_CHUNKS: usize = 8;

/// Boundaries of at most [`MATVEC_CHUNKS`] consecutive block-row ranges with about equal
/// storage (a function of the structure only).
fn matvec_bounds(st: &Structure) -> Vec<usize> {
    let total: usize = st.row_len.iter().sum();
    let nb = st.row_len.len();
    let chunks = MATVEC_CHUNKS.min(nb).max(1);
    let mut bounds = vec![0];
    let mut acc = 0;
    for (b, &l) in st.row_len.iter().enumerate() {
        acc += l;
        let k = bounds.len();
        if k < chunks && acc * chunks >= total * k {
            bounds.push(b + 1);
        }
    }
    if bounds.last() != Some(&nb) {
        bounds.push(nb);
    }
    bounds
}

/// `y = S x` in parallel: each range of block rows `bounds[c]..bounds[c + 1]` writes its
/// upper and mirrored lower products into `part[c]`, then the parts are summed in order.
fn matvec_par(
    st: &Structure,
    rows: &[Vec<f64>],
    x: &[f64],
    y: &mut [f64],
    bounds: &[usize],
    part: &mut [f64],
) {
    let n = y.len();
    if n == 0 {
        return;
    }
    part.par_chunks_mut(n)
        .zip(bounds.par_windows(2))
        .for_each(|(p, w)| matvec_rows(st, rows, w[0]..w[1], x, p));
    let nparts = bounds.len().saturating_sub(1);
    y.par_chunks_mut(256).enumerate().for_each(|(c, yc)| {
        let base = c * 256;
        for (i, v) in yc.iter_mut().enumerate() {
            let mut acc = 0.0;
            for k in 0..nparts {
                acc += part[k * n + base + i];
            }
            *v = acc;
        }
    });
}

/// `y = sum over block rows b1 in range of (S_b1 x + mirrored lower part)`.
fn matvec_rows(
    st: &Structure,
    rows: &[Vec<f64>],
    range: std::ops::Range<usize>,
    x: &[f64],
    y: &mut [f64],
) {
    y.fill(0.0);
    for (b1, row) in rows.iter().enumerate().take(range.end).skip(range.start) {
        let (o1, n1) = (st.blocks[b1].offset, st.blocks[b1].size);
        for rb in &st.rows[b1] {
            let (o2, n2) = (st.blocks[rb.b2].offset, st.blocks[rb.b2].size);
            for r in 0..n1 {
                let blk = &row[rb.off + r * n2..rb.off + (r + 1) * n2];
                let mut acc = 0.0;
                for c in 0..n2 {
                    acc += blk[c] * x[o2 + c];
                }
                y[o1 + r] += acc;
                if rb.b2 != b1 {
                    let xr = x[o1 + r];
                    for c in 0..n2 {
                        y[o2 + c] += blk[c] * xr;
                    }
                }
            }
        }
    }
}

fn pcg(
    st: &Structure,
    rows: &[Vec<f64>],
    rhs: &[f64],
    out: &mut [f64],
    tol: f64,
    max_iter: usize,
) -> Result<SolveInfo, String> {
    let n = rhs.len();
    // Block-Jacobi preconditioner: the inverse of each diagonal block of S.
    let mut precond = Vec::with_capacity(st.blocks.len());
    for (b, row) in rows.iter().enumerate() {
        let nb = st.blocks[b].size;
        let d = DMatrix::from_row_slice(nb, nb, &row[..nb * nb]);
        let inv = d.cholesky().map(|c| c.inverse()).ok_or_else(|| {
            format!("diagonal block {b} of the reduced camera matrix is not positive definite")
        })?;
        precond.push(inv);
    }
    let apply_m = |r: &[f64], z: &mut [f64]| {
        for (b, inv) in precond.iter().enumerate() {
            let (o, nb) = (st.blocks[b].offset, st.blocks[b].size);
            for i in 0..nb {
                let mut acc = 0.0;
                for k in 0..nb {
                    acc += inv[(i, k)] * r[o + k];
                }
                z[o + i] = acc;
            }
        }
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    out.fill(0.0);
    let mut r = rhs.to_vec();
    let mut z = vec![0.0; n];
    let mut q = vec![0.0; n];
    apply_m(&r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let norm_b = dot(rhs, rhs).sqrt();
    if norm_b == 0.0 {
        return Ok(SolveInfo::default());
    }
    let bounds = matvec_bounds(st);
    let mut part = vec![0.0; n * bounds.len().saturating_sub(1)];
    for it in 0..max_iter {
        matvec_par(st, rows, &p, &mut q, &bounds, &mut part);
        let pq = dot(&p, &q);
        if !(pq > 0.0) {
            return Err("PCG: the reduced camera matrix is not positive definite".into());
        }
        let alpha = rz / pq;
        for i in 0..n {
            out[i] += alpha * p[i];
            r[i] -= alpha * q[i];
        }
        if dot(&r, &r).sqrt() <= tol * norm_b {
            return Ok(SolveInfo { iterations: it + 1 });
        }
        apply_m(&r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    Ok(SolveInfo {
        iterations: max_iter,
    })
}

impl ReducedSolver {
    /// Solves `S out = rhs`; an error means S is not (numerically) positive definite.
    pub fn solve(
        &mut self,
        st: &Structure,
        rows: &[Vec<f64>],
        rhs: &[f64],
        out: &mut [f64],
    ) -> Result<SolveInfo, String> {
        if rhs.is_empty() {
            return Ok(SolveInfo::default());
        }
        match self {
            ReducedSolver::Dense => {
                let m = dense_from_rows(st, rows);
                let llt = m.llt(Side::Lower).map_err(|e| {
                    format!("dense Cholesky of the reduced camera matrix failed: {e:?}")
                })?;
                let mut b = Mat::<f64>::from_fn(rhs.len(), 1, |i, _| rhs[i]);
                llt.solve_in_place(&mut b);
                for (i, o) in out.iter_mut().enumerate() {
                    *o = b[(i, 0)];
                }
                Ok(SolveInfo::default())
            }
            ReducedSolver::Sparse(s) => {
                s.factor(rows)?;
                let mut b = Mat::<f64>::from_fn(rhs.len(), 1, |i, _| rhs[i]);
                s.solve_in_place(&mut b)?;
                for (i, o) in out.iter_mut().enumerate() {
                    *o = b[(i, 0)];
                }
                Ok(SolveInfo::default())
            }
            ReducedSolver::Pcg { tol, max_iter } => pcg(st, rows, rhs, out, *tol, *max_iter),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::structure::ObsRef;

    /// The parallel product equals the dense one, for every thread count alike.
    #[test]
    fn parallel_matvec_equals_dense_product() {
        // 3 intrinsics blocks (sizes 3, 2, 4), 12 poses, 30 points seen by 3 poses each.
        let obs: Vec<ObsRef> = (0..30)
            .flat_map(|j| {
                (0..3).map(move |k| ObsRef {
                    intrinsics: (j + k) % 3,
                    pose: (j * 5 + k * 7) % 12,
                    point: j,
                })
            })
            .collect();
        let st = Structure::new(&[3, 2, 4], &[true; 3], &[true; 12], &[true; 30], &obs, true);
        let mut v = 0.37f64;
        let mut next = || {
            v = (v * 9301.0 + 49297.0) % 233280.0 / 233280.0;
            v - 0.5
        };
        let rows: Vec<Vec<f64>> = st
            .row_len
            .iter()
            .map(|&l| (0..l).map(|_| next()).collect())
            .collect();
        // Symmetric diagonal blocks, as in S.
        let mut rows = rows;
        for (b, row) in rows.iter_mut().enumerate() {
            let n = st.blocks[b].size;
            for r in 0..n {
                for c in 0..r {
                    row[r * n + c] = row[c * n + r];
                }
            }
        }
        let n = st.num_cam_params;
        let x: Vec<f64> = (0..n).map(|_| next()).collect();
        let dense = dense_from_rows(&st, &rows);
        let bounds = matvec_bounds(&st);
        assert!(bounds.len() > 2, "{bounds:?}");
        let mut results = Vec::new();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut y = vec![0.0; n];
            let mut part = vec![0.0; n * (bounds.len() - 1)];
            pool.install(|| matvec_par(&st, &rows, &x, &mut y, &bounds, &mut part));
            for i in 0..n {
                let want: f64 = (0..n).map(|k| dense[(i, k)] * x[k]).sum();
                assert!((y[i] - want).abs() < 1e-12, "{i}: {} vs {want}", y[i]);
            }
            results.push(y);
        }
        assert_eq!(results[0], results[1]);
        assert_eq!(results[0], results[2]);
    }

    /// Nested dissection of a grid of poses is a permutation of the blocks, and the sparse
    /// solver built on the better ordering solves S exactly.
    #[test]
    fn nested_dissection_is_a_permutation_and_solves() {
        // 1 intrinsics block, a 10 x 10 grid of poses, points seen by 2 x 2 pose squares.
        let g = 10;
        let mut obs = Vec::new();
        for i in 0..g - 1 {
            for j in 0..g - 1 {
                let point = obs.len() / 4;
                for (di, dj) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    obs.push(ObsRef {
                        intrinsics: 0,
                        pose: (i + di) * g + j + dj,
                        point,
                    });
                }
            }
        }
        let np = obs.len() / 4;
        let st = Structure::new(
            &[3],
            &[true],
            &vec![true; g * g],
            &vec![true; np],
            &obs,
            false,
        );
        let mut order = block_nested_dissection(&st);
        assert_eq!(order.len(), st.blocks.len());
        order.sort_unstable();
        assert!(order.iter().enumerate().all(|(i, &b)| i == b));
        // A diagonally dominant S with the structure's pattern.
        let mut rows: Vec<Vec<f64>> = st.row_len.iter().map(|&l| vec![0.0; l]).collect();
        for (b1, row) in rows.iter_mut().enumerate() {
            let n1 = st.blocks[b1].size;
            for rb in &st.rows[b1] {
                let n2 = st.blocks[rb.b2].size;
                for r in 0..n1 {
                    for c in 0..n2 {
                        row[rb.off + r * n2 + c] = if rb.b2 == b1 {
                            if r == c {
                                100.0
                            } else {
                                0.1
                            }
                        } else {
                            0.01 * ((r + 2 * c + b1) % 5) as f64
                        };
                    }
                }
            }
        }
        let n = st.num_cam_params;
        let rhs: Vec<f64> = (0..n).map(|i| (i % 7) as f64 - 3.0).collect();
        let mut out = vec![0.0; n];
        let mut solver = ReducedSolver::Sparse(Box::new(SparseSchurSolver::new(&st).unwrap()));
        solver.solve(&st, &rows, &rhs, &mut out).unwrap();
        let dense = dense_from_rows(&st, &rows);
        for i in 0..n {
            let got: f64 = (0..n).map(|k| dense[(i, k)] * out[k]).sum();
            assert!((got - rhs[i]).abs() < 1e-9, "{i}: {got} vs {}", rhs[i]);
        }
    }
}
