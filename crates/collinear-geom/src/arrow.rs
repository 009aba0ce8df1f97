//! Problems whose normal matrix is block "arrowhead": a few shared unknowns, then blocks of
//! unknowns that each only a contiguous range of residual rows depends on.
//!
//! A calibration with a known target is the example: every residual depends on the camera's
//! intrinsics (the shared unknowns) and on the pose of its own image (a block of 6). `J^T J` is
//! then zero between different blocks,
//!
//! ```text
//!     [ U    W_1  W_2  ... ]        U   = J_s^T J_s        (shared x shared)
//! N = [ W_1' V_1           ]        W_b = J_s^T J_b        (shared x block, rows of b only)
//!     [ W_2'      V_2      ]        V_b = J_b^T J_b        (block x block, rows of b only)
//!     [ ...            ... ]
//! ```
//!
//! and `N x = g` is solved by eliminating the blocks, one small factorisation each: the Schur
//! complement `S = U - sum W_b V_b^-1 W_b'` is `shared x shared`, so a 20-image calibration
//! factorises nine or so unknowns instead of 129. The rows of the Jacobian are never scanned:
//! the layout says where the non-zero entries may be.

use nalgebra::{DMatrix, DVector};

use crate::error::{invalid, Result};
use crate::normal::{column_slice as column, dot};

/// Where the non-zero entries of an arrowhead problem's Jacobian may be (see the module doc).
///
/// Unknowns: `shared` first, then `block_rows.len()` blocks of `block_size`. The columns of
/// block `b` may be non-zero only in the rows `block_rows[b] = (start, end)`, and the row ranges
/// of different blocks are disjoint. The shared columns may be non-zero anywhere. A problem that
/// declares a layout must not write outside it: the entries there are taken as zero. The
/// products and solves below index by the layout: [`ArrowLayout::check`] it against the
/// problem's sizes first (the solver does).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ArrowLayout {
    /// Number of leading unknowns any row may depend on.
    pub shared: usize,
    /// Unknowns per block.
    pub block_size: usize,
    /// Rows `[start, end)` of each block (`(0, 0)` for a block no row depends on).
    pub block_rows: Vec<(usize, usize)>,
}

impl ArrowLayout {
    /// The layout of blocks `0..num_blocks` whose rows are given by `block_of_row` (the block
    /// each residual row depends on, `None` for a row of the shared unknowns only), or `None`
    /// when a block's rows are not contiguous (the layout cannot describe them) or a block index
    /// is not below `num_blocks`.
    pub fn from_row_blocks(
        shared: usize,
        block_size: usize,
        num_blocks: usize,
        block_of_row: impl IntoIterator<Item = Option<usize>>,
    ) -> Option<Self> {
        let mut block_rows = vec![(0, 0); num_blocks];
        let mut previous: Option<usize> = None;
        for (row, block) in block_of_row.into_iter().enumerate() {
            if let Some(b) = block {
                let range = block_rows.get_mut(b)?;
                if range.1 == 0 {
                    *range = (row, row + 1);
                } else if previous == Some(b) && range.1 == row {
                    range.1 = row + 1;
                } else {
                    return None;
                }
            }
            previous = block;
        }
        Some(Self {
            shared,
            block_size,
            block_rows,
        })
    }

    /// Number of unknowns, `shared + block_size * blocks`.
    pub fn num_params(&self) -> usize {
        self.shared + self.block_size * self.block_rows.len()
    }

    /// First column of block `b`.
    fn offset(&self, b: usize) -> usize {
        self.shared + self.block_size * b
    }

    /// Checks the layout against a problem of `m` residuals and `n` unknowns: the sizes add
    /// up, every range lies inside `0..m`, and the ranges do not overlap.
    pub fn check(&self, m: usize, n: usize) -> Result<()> {
        if self.num_params() != n {
            return Err(invalid(format!(
                "the arrow layout has {} unknowns ({} shared + {} blocks of {}) but the problem has {n}",
                self.num_params(),
                self.shared,
                self.block_rows.len(),
                self.block_size
            )));
        }
        let mut ranges: Vec<(usize, usize)> = self
            .block_rows
            .iter()
            .copied()
            .filter(|(s, e)| s < e)
            .collect();
        if let Some(&(s, e)) = self.block_rows.iter().find(|(s, e)| s > e || *e > m) {
            return Err(invalid(format!(
                "arrow layout row range {s}..{e} does not lie inside the {m} residuals"
            )));
        }
        ranges.sort_unstable();
        if let Some(w) = ranges.windows(2).find(|w| w[1].0 < w[0].1) {
            return Err(invalid(format!(
                "arrow layout row ranges {}..{} and {}..{} overlap",
                w[0].0, w[0].1, w[1].0, w[1].1
            )));
        }
        Ok(())
    }

    /// Whether every non-zero entry of `j` lies inside the layout (for tests of a problem's
    /// declared layout; the solver never scans).
    pub fn holds(&self, j: &DMatrix<f64>) -> bool {
        (0..self.block_rows.len()).all(|b| {
            let (s, e) = self.block_rows[b];
            (self.offset(b)..self.offset(b) + self.block_size).all(|c| {
                let column = column(j, c);
                column[..s].iter().chain(&column[e..]).all(|&v| v == 0.0)
            })
        })
    }

    /// `J^T J`, dense, with the zero blocks between different blocks left zero.
    pub fn normal_matrix(&self, j: &DMatrix<f64>) -> DMatrix<f64> {
        let n = j.ncols();
        let mut normal = DMatrix::zeros(n, n);
        let mut set = |a: usize, b: usize, value: f64| {
            normal[(a, b)] = value;
            normal[(b, a)] = value;
        };
        for a in 0..self.shared {
            for b in a..self.shared {
                set(a, b, dot(column(j, a), column(j, b)));
            }
        }
        for (block, &(s, e)) in self.block_rows.iter().enumerate() {
            let first = self.offset(block);
            for c in first..first + self.block_size {
                let col_c = &column(j, c)[s..e];
                for a in 0..self.shared {
                    set(a, c, dot(&column(j, a)[s..e], col_c));
                }
                for d in c..first + self.block_size {
                    set(c, d, dot(col_c, &column(j, d)[s..e]));
                }
            }
        }
        normal
    }

    /// `J^T r`.
    pub fn gradient(&self, j: &DMatrix<f64>, r: &DVector<f64>) -> DVector<f64> {
        let r = r.as_slice();
        let mut gradient = DVector::zeros(j.ncols());
        for a in 0..self.shared {
            gradient[a] = dot(column(j, a), r);
        }
        for (block, &(s, e)) in self.block_rows.iter().enumerate() {
            let first = self.offset(block);
            for c in first..first + self.block_size {
                gradient[c] = dot(&column(j, c)[s..e], &r[s..e]);
            }
        }
        gradient
    }

    /// Sets to zero every entry of `j` the layout allows to be non-zero.
    pub fn clear(&self, j: &mut DMatrix<f64>) {
        let m = j.nrows();
        let data = j.as_mut_slice();
        data[..self.shared * m].fill(0.0);
        for (block, &(s, e)) in self.block_rows.iter().enumerate() {
            let first = self.offset(block);
            for c in first..first + self.block_size {
                data[c * m + s..c * m + e].fill(0.0);
            }
        }
    }

    /// Solves `a x = rhs` for a symmetric `a` with this layout's zero pattern (a normal matrix,
    /// damped or not), by eliminating the blocks of the Jacobi-scaled system (the elimination
    /// [`ArrowLayout::inverse_blocks`] uses): with `E_b = V_b^-1 W_b'` and the Schur complement
    /// `S`,
    ///
    /// ```text
    /// x_s = S^-1 (rhs_s - sum_b E_b' rhs_b),   x_b = V_b^-1 rhs_b - E_b x_s.
    /// ```
    ///
    /// `None` when `a` is not positive definite (a block or the Schur complement has no
    /// Cholesky factor) or the solution is not finite. A nearly singular `a` can pass with a
    /// huge solution, as with any Cholesky.
    pub fn solve(&self, a: &DMatrix<f64>, rhs: &DVector<f64>) -> Option<DVector<f64>> {
        let (k, size) = (self.shared, self.block_size);
        let elimination = self.scaled_elimination(a)?;
        let d = &elimination.scales;
        let g = DVector::from_fn(rhs.len(), |i, _| rhs[i] / d[i]);
        let mut reduced = g.rows(0, k).into_owned();
        for (block, (_, e)) in elimination.blocks.iter().enumerate() {
            reduced -= e.transpose() * g.rows(self.offset(block), size);
        }
        let shared = &elimination.schur_inverse * reduced;
        let mut x = DVector::zeros(a.nrows());
        x.rows_mut(0, k).copy_from(&shared);
        for (block, (v_inv, e)) in elimination.blocks.iter().enumerate() {
            let first = self.offset(block);
            x.rows_mut(first, size)
                .copy_from(&(v_inv * g.rows(first, size) - e * &shared));
        }
        for (value, scale) in x.iter_mut().zip(d) {
            *value /= scale;
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }

    /// The blocks of `a^-1` that the covariance of one row group needs, for a symmetric
    /// positive definite `a` with this layout's zero pattern: shared x shared, and per block
    /// shared x block and block x block ([`ArrowInverse`]). The full inverse is never formed:
    /// with `E_b = V_b^-1 W_b'` and the Schur complement `S`,
    ///
    /// ```text
    /// (a^-1)_ss = S^-1,   (a^-1)_sb = -S^-1 E_b',   (a^-1)_bb = V_b^-1 + E_b S^-1 E_b'.
    /// ```
    ///
    /// It works on the Jacobi-scaled `D^-1 a D^-1`, `D = diag(sqrt(a_ii))` (the same zero
    /// pattern): unknowns in different units spread the diagonal over many orders of
    /// magnitude. `None` when `a` is not positive definite.
    pub fn inverse_blocks(&self, a: &DMatrix<f64>) -> Option<ArrowInverse> {
        let elimination = self.scaled_elimination(a)?;
        let d = &elimination.scales;
        let unscale = |m: DMatrix<f64>, r0: usize, c0: usize| {
            DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| {
                m[(i, j)] / (d[r0 + i] * d[c0 + j])
            })
        };
        let s_inv = &elimination.schur_inverse;
        let mut cross = Vec::with_capacity(elimination.blocks.len());
        let mut diagonal = Vec::with_capacity(elimination.blocks.len());
        for (block, (v_inv, e)) in elimination.blocks.iter().enumerate() {
            let first = self.offset(block);
            let s_inv_et = s_inv * e.transpose();
            diagonal.push(unscale(v_inv + e * &s_inv_et, first, first));
            cross.push(unscale(-s_inv_et, 0, first));
        }
        let shared = unscale(elimination.schur_inverse, 0, 0);
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        (finite(&shared) && cross.iter().all(finite) && diagonal.iter().all(finite)).then_some(
            ArrowInverse {
                shared,
                cross,
                diagonal,
            },
        )
    }

    /// The shared x shared block of `a^-1` alone (the covariance block of the shared unknowns,
    /// up to the variance factor): [`ArrowLayout::inverse_blocks`]`.shared` without the blocks'
    /// parts.
    pub fn shared_inverse(&self, a: &DMatrix<f64>) -> Option<DMatrix<f64>> {
        let elimination = self.scaled_elimination(a)?;
        let d = &elimination.scales;
        let s_inv = &elimination.schur_inverse;
        let shared = DMatrix::from_fn(self.shared, self.shared, |i, j| {
            s_inv[(i, j)] / (d[i] * d[j])
        });
        shared.iter().all(|v| v.is_finite()).then_some(shared)
    }

    /// The block elimination of the Jacobi-scaled `a`: its scales, `S^-1`, and per block
    /// `V_b^-1` and `E_b = V_b^-1 W_b'` (all scaled).
    fn scaled_elimination(&self, a: &DMatrix<f64>) -> Option<Elimination> {
        let (k, size) = (self.shared, self.block_size);
        let d = jacobi_scales(a);
        let scaled = |rows: usize, cols: usize, r0: usize, c0: usize| {
            DMatrix::from_fn(rows, cols, |i, j| {
                a[(r0 + i, c0 + j)] / (d[r0 + i] * d[c0 + j])
            })
        };
        let mut schur = scaled(k, k, 0, 0);
        let mut blocks = Vec::with_capacity(self.block_rows.len());
        for block in 0..self.block_rows.len() {
            let first = self.offset(block);
            let v_inv = scaled(size, size, first, first).cholesky()?.inverse();
            let w = scaled(k, size, 0, first);
            let e = &v_inv * w.transpose();
            schur -= &w * &e;
            blocks.push((v_inv, e));
        }
        let schur_inverse = if k == 0 {
            DMatrix::zeros(0, 0)
        } else {
            schur.cholesky()?.inverse()
        };
        Some(Elimination {
            scales: d,
            schur_inverse,
            blocks,
        })
    }
}

/// See [`ArrowLayout::scaled_elimination`].
struct Elimination {
    scales: Vec<f64>,
    schur_inverse: DMatrix<f64>,
    blocks: Vec<(DMatrix<f64>, DMatrix<f64>)>,
}

/// The blocks of the inverse of an arrowhead matrix that [`ArrowLayout::inverse_blocks`]
/// computes, in the matrix's units.
#[derive(Clone, Debug)]
pub struct ArrowInverse {
    /// shared x shared.
    pub shared: DMatrix<f64>,
    /// shared x block, per block.
    pub cross: Vec<DMatrix<f64>>,
    /// block x block, per block.
    pub diagonal: Vec<DMatrix<f64>>,
}

/// The Jacobi scaling `D = diag(sqrt(a_ii))` of a symmetric matrix, 1 where a diagonal entry is
/// not positive and finite: `D^-1 a D^-1` has a unit diagonal, so unknowns in very different
/// units (a focal length in pixels beside a distortion coefficient of r^6) do not make a
/// factorisation fail that the scaled problem would pass.
pub fn jacobi_scales(a: &DMatrix<f64>) -> Vec<f64> {
    (0..a.nrows())
        .map(|i| {
            let v = a[(i, i)];
            if v > 0.0 && v.is_finite() {
                v.sqrt()
            } else {
                1.0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random Jacobian with the layout's zero pattern: 3 shared unknowns, 4 blocks of 2 over
    /// rows 0..5, 5..9, (none), 11..16; rows 9..11 depend on the shared unknowns only.
    fn fixture() -> (ArrowLayout, DMatrix<f64>) {
        let layout = ArrowLayout {
            shared: 3,
            block_size: 2,
            block_rows: vec![(0, 5), (5, 9), (0, 0), (11, 16)],
        };
        let mut seed = 7u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut j = DMatrix::zeros(16, layout.num_params());
        for c in 0..3 {
            for r in 0..16 {
                j[(r, c)] = next();
            }
        }
        for (b, &(s, e)) in layout.block_rows.iter().enumerate() {
            for c in 3 + 2 * b..5 + 2 * b {
                for r in s..e {
                    j[(r, c)] = next();
                }
            }
        }
        (layout, j)
    }

    #[test]
    fn products_equal_the_dense_ones() {
        let (layout, j) = fixture();
        layout.check(16, 11).unwrap();
        assert!(layout.holds(&j));
        let r = DVector::from_fn(16, |i, _| (i as f64 * 0.37).sin());
        let dense = j.tr_mul(&j);
        assert!((layout.normal_matrix(&j) - &dense).amax() < 1e-14);
        assert!((layout.gradient(&j, &r) - j.tr_mul(&r)).amax() < 1e-14);
        let mut cleared = j.clone();
        layout.clear(&mut cleared);
        assert_eq!(cleared.amax(), 0.0);
    }

    #[test]
    fn solve_equals_the_dense_solve() {
        let (layout, j) = fixture();
        // Damped as Levenberg-Marquardt damps it; block 2 has no rows, so only its damping
        // keeps it definite.
        let mut a = layout.normal_matrix(&j);
        for i in 0..a.nrows() {
            a[(i, i)] += 0.1;
        }
        let rhs = DVector::from_fn(11, |i, _| 1.0 + i as f64);
        let expected = a.clone().cholesky().unwrap().solve(&rhs);
        let x = layout.solve(&a, &rhs).unwrap();
        assert!((x - expected).amax() < 1e-10);
    }

    #[test]
    fn inverse_blocks_equal_those_of_the_dense_inverse() {
        let (layout, j) = fixture();
        let mut a = layout.normal_matrix(&j);
        for i in 0..a.nrows() {
            a[(i, i)] += 0.1;
        }
        // Unknowns in very different units: the scaling must undo it.
        let units = DMatrix::from_fn(11, 11, |i, j| {
            if i == j {
                10f64.powi(i as i32 - 5)
            } else {
                0.0
            }
        });
        let a = &units * a * &units;
        let dense = a.clone().cholesky().unwrap().inverse();
        let blocks = layout.inverse_blocks(&a).unwrap();
        // Each entry against its own scale sqrt(inv_ii inv_jj): the units spread the entries
        // over 20 orders of magnitude, so one absolute bound would check only the largest.
        let close = |x: &DMatrix<f64>, r0: usize, c0: usize| {
            (0..x.nrows()).all(|i| {
                (0..x.ncols()).all(|j| {
                    let (r, c) = (r0 + i, c0 + j);
                    let scale = (dense[(r, r)] * dense[(c, c)]).sqrt();
                    (x[(i, j)] - dense[(r, c)]).abs() <= 1e-9 * scale
                })
            })
        };
        assert!(close(&blocks.shared, 0, 0));
        assert!(close(&layout.shared_inverse(&a).unwrap(), 0, 0));
        for b in 0..4 {
            assert!(close(&blocks.cross[b], 0, 3 + 2 * b), "cross {b}");
            assert!(
                close(&blocks.diagonal[b], 3 + 2 * b, 3 + 2 * b),
                "diagonal {b}"
            );
        }
        // Block 2 has no rows and no damping once the damping is removed: not definite.
        assert!(layout.inverse_blocks(&layout.normal_matrix(&j)).is_none());
    }

    #[test]
    fn a_singular_block_or_complement_is_refused() {
        let (layout, j) = fixture();
        let a = layout.normal_matrix(&j);
        // Block 2 has no rows and no damping: V_2 = 0.
        assert!(layout.solve(&a, &DVector::zeros(11)).is_none());
        // A shared unknown no row depends on: U, and so S, has an exact zero pivot (a copied
        // column would leave a pivot that rounding makes positive or negative).
        let mut copy = j.clone();
        copy.column_mut(1).fill(0.0);
        let mut a = layout.normal_matrix(&copy);
        for i in 3..a.nrows() {
            a[(i, i)] += 0.1;
        }
        assert!(layout.solve(&a, &DVector::zeros(11)).is_none());
    }

    #[test]
    fn layouts_are_built_from_contiguous_rows_and_checked() {
        let rows = [Some(0), Some(0), None, Some(2), Some(2)];
        let layout = ArrowLayout::from_row_blocks(1, 6, 3, rows).unwrap();
        assert_eq!(layout.block_rows, vec![(0, 2), (0, 0), (3, 5)]);
        // Block 0 again after another block: not contiguous.
        assert!(ArrowLayout::from_row_blocks(1, 6, 3, [Some(0), Some(1), Some(0)]).is_none());
        // A block index past the count.
        assert!(ArrowLayout::from_row_blocks(1, 6, 1, [Some(1)]).is_none());
        assert!(layout.check(5, 19).is_ok());
        assert!(layout.check(5, 18).is_err());
        assert!(layout.check(4, 19).is_err());
        let overlapping = ArrowLayout {
            shared: 0,
            block_size: 1,
            block_rows: vec![(0, 3), (2, 4)],
        };
        assert!(overlapping.check(4, 2).is_err());
        // A non-zero outside its block's rows is caught by `holds`.
        let (layout, mut j) = fixture();
        j[(6, 3)] = 1.0;
        assert!(!layout.holds(&j));
    }
}
