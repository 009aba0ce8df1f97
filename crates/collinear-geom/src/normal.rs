//! Normal equations `J^T J`, `J^T r` of Jacobians with block structure, found by scanning.
//!
//! In a calibration or a small bundle adjustment, the residual rows of one image touch only the
//! shared unknowns, that image's pose and (when estimated) the target points it sees. With the
//! rows grouped by image, each pose column is non-zero on one contiguous block of rows, while a
//! point column has a few non-zero rows scattered over all images. [`ColumnSupport`] records
//! for every column the row range `[start, end)` outside which it is exactly zero and, for a
//! *scattered* column (fewer than half of the rows of its range non-zero), the list of its
//! non-zero rows. The entries of `J^T J` are then:
//!
//! - two banded columns: a dot product over the intersection of their ranges (empty for two
//!   different poses);
//! - a scattered and a banded column: a sum over the scattered column's rows inside the
//!   banded one's range;
//! - two scattered columns: accumulated row by row over the scattered entries of each row.
//!
//! For 20 images of 70 points this forms the normal matrix with about 1/40 of the dense work
//! (1/100 with the 210 point coordinates), without the caller describing any structure. Every
//! entry is a sum over rows in increasing order, so the result equals the dense product up to
//! the rounding of a different summation order.

use nalgebra::{DMatrix, DVector};

/// Where the non-zero entries of each column of a matrix are (see the module header).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ColumnSupport {
    rows: usize,
    ranges: Vec<(usize, usize)>,
    /// Non-zero rows (increasing) of each scattered column; `None` for a banded one.
    scattered: Vec<Option<Vec<usize>>>,
    /// Per row, the scattered columns (increasing) that are non-zero in it: CSR offsets into
    /// `row_columns`, `rows + 1` entries (empty when no column is scattered).
    row_offsets: Vec<usize>,
    row_columns: Vec<usize>,
}

impl ColumnSupport {
    /// Scans `j` (column-major, so each column is one contiguous pass). A column of zeros gets
    /// the empty range `(0, 0)`.
    pub fn of(j: &DMatrix<f64>) -> Self {
        let rows = j.nrows();
        let ranges: Vec<(usize, usize)> = (0..j.ncols())
            .map(|c| non_zero_range(column_slice(j, c)))
            .collect();
        let scattered: Vec<Option<Vec<usize>>> = ranges
            .iter()
            .enumerate()
            .map(|(c, &(start, end))| {
                let column = &column_slice(j, c)[start..end];
                let count = column.iter().filter(|&&v| v != 0.0).count();
                (2 * count < end - start)
                    .then(|| (start..end).filter(|&i| column[i - start] != 0.0).collect())
            })
            .collect();
        let (row_offsets, row_columns) = rows_of_scattered(rows, &scattered);
        Self {
            rows,
            ranges,
            scattered,
            row_offsets,
            row_columns,
        }
    }

    /// Row range `[start, end)` of column `c` (empty for a zero column or `c` out of range).
    pub fn range(&self, c: usize) -> (usize, usize) {
        self.ranges.get(c).copied().unwrap_or((0, 0))
    }

    /// Columns that may be non-zero in `row`, increasing: the banded columns whose range
    /// contains it and the scattered columns that are non-zero there.
    pub fn columns_of_row(&self, row: usize) -> Vec<usize> {
        let mut columns: Vec<usize> = self
            .ranges
            .iter()
            .zip(&self.scattered)
            .enumerate()
            .filter(|(_, (&(start, end), rows))| rows.is_none() && start <= row && row < end)
            .map(|(c, _)| c)
            .collect();
        columns.extend_from_slice(self.scattered_in_row(row));
        columns.sort_unstable();
        columns
    }

    /// `J^T J` of the matrix this support was taken from (or of one with the same zeros).
    ///
    /// Returns the dense product of the matching shape when `j` does not have the scanned
    /// shape, so a wrong call is slow, never wrong.
    pub fn normal_matrix(&self, j: &DMatrix<f64>) -> DMatrix<f64> {
        if !self.fits(j) {
            return j.tr_mul(j);
        }
        let n = j.ncols();
        let mut normal = DMatrix::zeros(n, n);
        for a in 0..n {
            let (sa, ea) = self.ranges[a];
            let col_a = column_slice(j, a);
            for b in a..n {
                let (sb, eb) = self.ranges[b];
                let (lo, hi) = (sa.max(sb), ea.min(eb));
                if lo >= hi {
                    continue;
                }
                let col_b = column_slice(j, b);
                let value = match (&self.scattered[a], &self.scattered[b]) {
                    (None, None) => dot(&col_a[lo..hi], &col_b[lo..hi]),
                    (Some(rows), None) => gather_dot(rows, lo, hi, col_a, col_b),
                    (None, Some(rows)) => gather_dot(rows, lo, hi, col_a, col_b),
                    // Accumulated row by row below.
                    (Some(_), Some(_)) => continue,
                };
                normal[(a, b)] = value;
                normal[(b, a)] = value;
            }
        }
        for row in 0..self.rows {
            let columns = self.scattered_in_row(row);
            for (p, &a) in columns.iter().enumerate() {
                let value_a = j[(row, a)];
                for &b in &columns[p..] {
                    normal[(a, b)] += value_a * j[(row, b)];
                }
            }
        }
        for a in 0..n {
            for b in a + 1..n {
                if self.scattered[a].is_some() && self.scattered[b].is_some() {
                    normal[(b, a)] = normal[(a, b)];
                }
            }
        }
        normal
    }

    /// `J^T r` of the matrix this support was taken from; dense when the shapes do not match.
    pub fn gradient(&self, j: &DMatrix<f64>, r: &DVector<f64>) -> DVector<f64> {
        if !self.fits(j) || r.len() != j.nrows() {
            return j.tr_mul(r);
        }
        let r = r.as_slice();
        DVector::from_iterator(
            j.ncols(),
            (0..j.ncols()).map(|c| {
                let (s, e) = self.ranges[c];
                let column = column_slice(j, c);
                match &self.scattered[c] {
                    None => dot(&column[s..e], &r[s..e]),
                    Some(rows) => gather_dot(rows, s, e, column, r),
                }
            }),
        )
    }

    /// Sets to zero every entry of `j` this support may hold non-zero, which makes a matrix
    /// that had this support entirely zero (cheaper than clearing all of it). False, and `j`
    /// unchanged, when `j` does not have the scanned shape.
    pub fn clear(&self, j: &mut DMatrix<f64>) -> bool {
        if !self.fits(j) {
            return false;
        }
        let m = self.rows;
        let data = j.as_mut_slice();
        for (c, (&(start, end), rows)) in self.ranges.iter().zip(&self.scattered).enumerate() {
            let column = &mut data[c * m..(c + 1) * m];
            match rows {
                None => column[start..end].fill(0.0),
                Some(rows) => rows.iter().for_each(|&i| column[i] = 0.0),
            }
        }
        true
    }

    fn scattered_in_row(&self, row: usize) -> &[usize] {
        match (self.row_offsets.get(row), self.row_offsets.get(row + 1)) {
            (Some(&start), Some(&end)) => &self.row_columns[start..end],
            _ => &[],
        }
    }

    fn fits(&self, j: &DMatrix<f64>) -> bool {
        j.nrows() == self.rows && j.ncols() == self.ranges.len()
    }
}

/// CSR of the scattered columns by row: offsets (`rows + 1`, or none when nothing is
/// scattered) and the column indices, increasing within each row.
fn rows_of_scattered(rows: usize, scattered: &[Option<Vec<usize>>]) -> (Vec<usize>, Vec<usize>) {
    if scattered.iter().all(Option::is_none) {
        return (Vec::new(), Vec::new());
    }
    let mut offsets = vec![0usize; rows + 1];
    for list in scattered.iter().flatten() {
        for &i in list {
            offsets[i + 1] += 1;
        }
    }
    for i in 0..rows {
        offsets[i + 1] += offsets[i];
    }
    let mut next = offsets.clone();
    let mut columns = vec![0usize; offsets[rows]];
    // Columns visited in increasing order, so each row's list comes out sorted.
    for (c, list) in scattered.iter().enumerate() {
        for &i in list.iter().flatten() {
            columns[next[i]] = c;
            next[i] += 1;
        }
    }
    (offsets, columns)
}

/// `sum a[i] b[i]` over the rows `i` of `rows` (increasing) that lie in `[lo, hi)`.
fn gather_dot(rows: &[usize], lo: usize, hi: usize, a: &[f64], b: &[f64]) -> f64 {
    let first = rows.partition_point(|&i| i < lo);
    rows[first..]
        .iter()
        .take_while(|&&i| i < hi)
        .map(|&i| a[i] * b[i])
        .sum()
}

/// `[start, end)` of the non-zero entries of `column`; `(0, 0)` when there are none.
fn non_zero_range(column: &[f64]) -> (usize, usize) {
    // Blocks tested without early exit, as an OR of the bit patterns without the sign bit
    // (so -0.0 is zero and NaN is not), vectorise; only the boundary blocks are searched.
    const BLOCK: usize = 32;
    let any = |block: &[f64]| block.iter().fold(0u64, |acc, &v| acc | (v.to_bits() << 1)) != 0;
    let Some(first_block) = column.chunks(BLOCK).position(any) else {
        return (0, 0);
    };
    let last_block = column.chunks(BLOCK).rposition(any).unwrap_or(first_block);
    let first = first_block * BLOCK;
    let start = column[first..]
        .iter()
        .position(|&v| v != 0.0)
        .map_or(first, |i| first + i);
    let last = last_block * BLOCK;
    let end = column[last..]
        .iter()
        .take(BLOCK)
        .rposition(|&v| v != 0.0)
        .map_or(last + 1, |i| last + i + 1);
    (start, end)
}

/// Column `c` of a column-major matrix as a slice.
pub(crate) fn column_slice(j: &DMatrix<f64>, c: usize) -> &[f64] {
    let m = j.nrows();
    &j.as_slice()[c * m..(c + 1) * m]
}

/// Dot product with four accumulators, so that the loop vectorises.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (a[..len].chunks_exact(4), b[..len].chunks_exact(4));
    let tail: f64 = a
        .remainder()
        .iter()
        .zip(b.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0f64; 4];
    for (x, y) in a.zip(b) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// A calibration-shaped Jacobian: `shared` full columns, then 6 columns per block of
    /// `rows_per_block` rows, plus an all-zero column and a pose column with interior zeros.
    fn block_jacobian(shared: usize, blocks: usize, rows_per_block: usize) -> DMatrix<f64> {
        let mut rng = StdRng::seed_from_u64(7);
        let m = blocks * rows_per_block;
        let n = shared + 6 * blocks + 1;
        let mut j = DMatrix::zeros(m, n);
        for r in 0..m {
            for c in 0..shared {
                j[(r, c)] = rng.random_range(-1.0..1.0);
            }
            let block = r / rows_per_block;
            for c in 0..6 {
                // Column 2 of each pose is zero on every third row, inside its range.
                if c != 2 || r % 3 != 0 {
                    j[(r, shared + 6 * block + c)] = rng.random_range(-1e3..1e3);
                }
            }
        }
        j
    }

    /// The blocked search against a plain scan, for every placement of one or two non-zeros
    /// (NaN counts as non-zero) in columns of lengths around the block size.
    #[test]
    fn non_zero_range_matches_a_plain_scan() {
        let plain = |c: &[f64]| match c.iter().position(|&v| v != 0.0) {
            Some(s) => (s, c.iter().rposition(|&v| v != 0.0).unwrap() + 1),
            None => (0, 0),
        };
        for len in [0, 1, 7, 31, 32, 33, 70] {
            assert_eq!(non_zero_range(&vec![0.0; len]), (0, 0));
            for a in 0..len {
                for b in a..len {
                    let mut c = vec![0.0; len];
                    c[a] = f64::NAN;
                    c[b] = -2.0;
                    // Negative zeros are zeros.
                    c.iter_mut().filter(|v| **v == 0.0).for_each(|v| *v = -0.0);
                    assert_eq!(non_zero_range(&c), plain(&c), "len {len}, {a}..{b}");
                }
            }
        }
    }

    /// [`block_jacobian`] with `points` columns appended as a target fit has them: point p is
    /// seen (non-zero) in rows `2 k, 2 k + 1` of every block whose k-th observation it is.
    fn with_point_columns(j: &DMatrix<f64>, points: usize, rows_per_block: usize) -> DMatrix<f64> {
        let mut rng = StdRng::seed_from_u64(11);
        let (m, n) = j.shape();
        let mut out = j.clone().resize_horizontally(n + 3 * points, 0.0);
        for r in 0..m {
            let point = (r % rows_per_block) / 2 % points;
            for axis in 0..3 {
                out[(r, n + 3 * point + axis)] = rng.random_range(-5.0..5.0);
            }
        }
        out
    }

    #[test]
    fn ranges_bound_the_non_zero_rows() {
        let j = block_jacobian(3, 4, 5);
        let support = ColumnSupport::of(&j);
        assert_eq!(support.range(0), (0, 20));
        assert_eq!(support.range(3 + 6), (5, 10));
        assert_eq!(support.range(3 + 6 * 3 + 2), (16, 20));
        assert_eq!(support.range(j.ncols() - 1), (0, 0));
        assert_eq!(support.range(999), (0, 0));
        assert_eq!(
            support.columns_of_row(7),
            vec![0, 1, 2, 9, 10, 11, 12, 13, 14]
        );
    }

    /// Equal to the dense products to rounding (relative to the magnitude of the terms summed).
    #[test]
    fn normal_equations_equal_the_dense_products() {
        let j = block_jacobian(9, 20, 70);
        let r = DVector::from_fn(j.nrows(), |i, _| ((i * 37) % 11) as f64 - 5.0);
        let support = ColumnSupport::of(&j);
        let dense_n = j.tr_mul(&j);
        let dense_g = j.tr_mul(&r);
        let abs = j.abs();
        let scale_n = abs.tr_mul(&abs);
        let scale_g = abs.tr_mul(&r.abs());
        let n = support.normal_matrix(&j);
        let g = support.gradient(&j, &r);
        for (value, (expected, scale)) in n.iter().zip(dense_n.iter().zip(scale_n.iter())) {
            assert!(
                (value - expected).abs() <= 1e-14 * scale,
                "{value} vs {expected}"
            );
        }
        for (value, (expected, scale)) in g.iter().zip(dense_g.iter().zip(scale_g.iter())) {
            assert!(
                (value - expected).abs() <= 1e-14 * scale,
                "{value} vs {expected}"
            );
        }
        // Blocks of two different poses are exactly zero.
        assert_eq!(n[(9, 9 + 6)], 0.0);
        assert_eq!(n, n.transpose());
    }

    /// With scattered (target point) columns: the same products, and their row lists.
    #[test]
    fn scattered_columns_give_the_dense_products() {
        let j = with_point_columns(&block_jacobian(9, 20, 70), 35, 70);
        let support = ColumnSupport::of(&j);
        let first_point = 9 + 6 * 20 + 1;
        assert_eq!(support.range(first_point), (0, 19 * 70 + 2));
        // The point columns take the scattered path, the pose columns the banded one.
        assert_eq!(
            support.scattered[first_point].as_ref().map(Vec::len),
            Some(40)
        );
        assert!(support.scattered[9].is_none() && support.scattered[0].is_none());
        let row_columns = support.columns_of_row(71);
        let expected: Vec<usize> = (0..9)
            .chain(9 + 6..9 + 12)
            .chain(first_point..first_point + 3)
            .collect();
        assert_eq!(row_columns, expected);
        let r = DVector::from_fn(j.nrows(), |i, _| ((i * 13) % 7) as f64 - 3.0);
        let abs = j.abs();
        let (scale_n, scale_g) = (abs.tr_mul(&abs), abs.tr_mul(&r.abs()));
        let (n, dense_n) = (support.normal_matrix(&j), j.tr_mul(&j));
        for (value, (expected, scale)) in n.iter().zip(dense_n.iter().zip(scale_n.iter())) {
            assert!(
                (value - expected).abs() <= 1e-14 * scale,
                "{value} vs {expected}"
            );
        }
        let (g, dense_g) = (support.gradient(&j, &r), j.tr_mul(&r));
        for (value, (expected, scale)) in g.iter().zip(dense_g.iter().zip(scale_g.iter())) {
            assert!(
                (value - expected).abs() <= 1e-14 * scale,
                "{value} vs {expected}"
            );
        }
        assert_eq!(n, n.transpose());
    }

    #[test]
    fn clear_zeroes_exactly_the_support() {
        for mut j in [
            block_jacobian(4, 5, 9),
            with_point_columns(&block_jacobian(4, 5, 9), 3, 9),
        ] {
            let support = ColumnSupport::of(&j);
            assert!(support.clear(&mut j));
            assert!(j.iter().all(|&v| v == 0.0));
            let mut other = DMatrix::from_element(3, 3, 1.0);
            assert!(!support.clear(&mut other));
            assert!(other.iter().all(|&v| v == 1.0));
        }
    }

    #[test]
    fn mismatched_shapes_fall_back_to_the_dense_products() {
        let j = block_jacobian(2, 3, 4);
        let other = DMatrix::from_fn(5, 3, |r, c| (r + 2 * c) as f64);
        let support = ColumnSupport::of(&j);
        assert_eq!(support.normal_matrix(&other), other.tr_mul(&other));
        let r = DVector::from_element(5, 2.0);
        assert_eq!(support.gradient(&other, &r), other.tr_mul(&r));
        let empty = DMatrix::<f64>::zeros(0, 0);
        assert_eq!(
            ColumnSupport::of(&empty).normal_matrix(&empty).shape(),
            (0, 0)
        );
    }
}
