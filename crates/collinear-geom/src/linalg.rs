//! Checked linear-algebra helpers shared by the estimators.
//!
//! nalgebra's plain `svd()` loops forever on NaN input and panics when sorting NaN singular
//! values, so every decomposition here checks finiteness first and bounds its iterations.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Vector2, Vector3};

use crate::error::{degenerate, non_finite, GeomError, Result};

/// Iteration cap for the SVD; the Golub-Kahan sweep converges in a few per singular value.
const SVD_MAX_ITERATIONS: usize = 10_000;

pub(crate) fn all_finite<'a>(values: impl IntoIterator<Item = &'a f64>) -> bool {
    values.into_iter().all(|v| v.is_finite())
}

pub(crate) fn check_finite_points3(points: &[Vector3<f64>], what: &str) -> Result<()> {
    if points.iter().all(|p| all_finite(p.iter())) {
        Ok(())
    } else {
        Err(non_finite(format!("{what} contain NaN or infinity")))
    }
}

pub(crate) fn check_finite_points2(points: &[Vector2<f64>], what: &str) -> Result<()> {
    if points.iter().all(|p| all_finite(p.iter())) {
        Ok(())
    } else {
        Err(non_finite(format!("{what} contain NaN or infinity")))
    }
}

/// The SVD of a 3x3 matrix, singular values in descending order: `(U, sigma, V^T)`.
pub(crate) fn svd3(m: &Matrix3<f64>) -> Result<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    if !all_finite(m.iter()) {
        return Err(non_finite("matrix passed to the SVD"));
    }
    let svd = m
        .try_svd(true, true, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or(GeomError::NoConvergence {
            iterations: SVD_MAX_ITERATIONS,
        })?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(non_finite("SVD returned no singular vectors"));
    };
    let s = svd.singular_values;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
    let mut u_sorted = Matrix3::zeros();
    let mut v_t_sorted = Matrix3::zeros();
    let mut s_sorted = Vector3::zeros();
    for (dst, &src) in order.iter().enumerate() {
        u_sorted.set_column(dst, &u.column(src));
        v_t_sorted.set_row(dst, &v_t.row(src));
        s_sorted[dst] = s[src];
    }
    Ok((u_sorted, s_sorted, v_t_sorted))
}

/// The unit vector `x` minimising `|A x|`, with all singular values of `A` in descending order.
///
/// `A` with fewer rows than columns is padded with zero rows, because a thin SVD would not
/// contain the null space.
pub(crate) fn null_vector(a: &DMatrix<f64>) -> Result<(DVector<f64>, Vec<f64>)> {
    if !all_finite(a.iter()) {
        return Err(non_finite("design matrix of a linear estimate"));
    }
    let (rows, cols) = a.shape();
    if cols == 0 {
        return Err(degenerate("empty design matrix"));
    }
    let padded = if rows < cols {
        let mut p = DMatrix::zeros(cols, cols);
        p.view_mut((0, 0), (rows, cols)).copy_from(a);
        p
    } else {
        a.clone()
    };
    let svd = padded
        .try_svd(false, true, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or(GeomError::NoConvergence {
            iterations: SVD_MAX_ITERATIONS,
        })?;
    let Some(v_t) = svd.v_t else {
        return Err(non_finite("SVD returned no singular vectors"));
    };
    let s = svd.singular_values;
    let k = s.imin();
    let x: DVector<f64> = v_t.row(k).transpose();
    let mut sorted: Vec<f64> = s.iter().copied().collect();
    sorted.sort_by(|a, b| b.total_cmp(a));
    Ok((x, sorted))
}

/// Hartley normalisation of 2D points: `T` moves the centroid to the origin and scales the mean
/// distance to sqrt(2). Returns `(T, T * p)`.
pub(crate) fn normalize_points2(
    points: &[Vector2<f64>],
) -> Result<(Matrix3<f64>, Vec<Vector2<f64>>)> {
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector2::zeros(), |acc, p| acc + p) / n;
    let mean_dist = points.iter().map(|p| (p - centroid).norm()).sum::<f64>() / n;
    if !(mean_dist.is_finite() && mean_dist > 0.0) {
        return Err(degenerate(
            "all 2D points coincide; spread the points over the image",
        ));
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    let t = Matrix3::new(
        s,
        0.0,
        -s * centroid.x,
        0.0,
        s,
        -s * centroid.y,
        0.0,
        0.0,
        1.0,
    );
    let normalized = points.iter().map(|p| (p - centroid) * s).collect();
    Ok((t, normalized))
}

/// Hartley normalisation of 3D points: centroid to the origin, mean distance sqrt(3).
pub(crate) fn normalize_points3(
    points: &[Vector3<f64>],
) -> Result<(Matrix4<f64>, Vec<Vector3<f64>>)> {
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |acc, p| acc + p) / n;
    let mean_dist = points.iter().map(|p| (p - centroid).norm()).sum::<f64>() / n;
    if !(mean_dist.is_finite() && mean_dist > 0.0) {
        return Err(degenerate("all 3D points coincide; use distinct points"));
    }
    let s = 3f64.sqrt() / mean_dist;
    let mut t = Matrix4::identity() * s;
    t[(3, 3)] = 1.0;
    t.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-centroid * s));
    let normalized = points.iter().map(|p| (p - centroid) * s).collect();
    Ok((t, normalized))
}

/// Singular values (descending) of the centred scatter of 3D points: their spread along the
/// principal axes, used to detect collinear (second ~ 0) and coplanar (third ~ 0) sets.
pub(crate) fn principal_spread(points: &[Vector3<f64>]) -> Result<Vector3<f64>> {
    let n = points.len().max(1) as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |acc, p| acc + p) / n;
    let scatter = points.iter().fold(Matrix3::zeros(), |acc, p| {
        let d = p - centroid;
        acc + d * d.transpose()
    });
    let (_, s, _) = svd3(&scatter)?;
    Ok(s.map(|v| (v.max(0.0) / n).sqrt()))
}
