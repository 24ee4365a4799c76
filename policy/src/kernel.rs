//! The three products of a linear layer, routed by size.
//!
//! With row-major buffers, `x [batch x in]`, `W [out x in]`, `dy [batch x out]`:
//! - forward: `y = x W^T + b`
//! - input gradient: `dx[:, cols] = dy W[:, cols]`
//! - parameter gradient: `dW += dy^T x`, `db += sum over rows of dy`
//! - partial forward: `y += x W[:, cols]^T` for `x [batch x cols.len()]`, the product with
//!   some input columns only (the set policy feeds its pooled columns once per batch instead
//!   of once per row, [`crate::SetPolicy`])
//!
//! When a product has more than [`SMALL_BATCH_ROWS`] rows and every dimension exceeds
//! [`GEMM_THRESHOLD`], it goes to nalgebra's `gemm`, which hands it to `matrixmultiply` (packed,
//! register-blocked, AVX-512/AVX2 chosen at run time). Smaller products (batch 1 to 24, or the
//! 3-wide action and 1-wide value layers) use the
//! hand-written loops here and in [`crate::simd`]. The threshold is nalgebra's own: below it,
//! nalgebra falls back to its generic loops, which are slow and, for the strided views used here,
//! read out of bounds (nalgebra 0.35 `axcpy_uninit` iterates over the raw strided slice length;
//! it segfaulted in the kernel measurement), so they are never reached from this module.

use std::ops::Range;

use nalgebra::{DMatrixView, DMatrixViewMut};

use crate::simd::{self, SimdLevel};

/// Every dimension of a product must exceed this for the nalgebra/matrixmultiply path
/// (nalgebra 0.35 `blas_uninit::gemm_uninit`'s `SMALL_DIM`).
pub const GEMM_THRESHOLD: usize = 5;

/// Batches up to this many rows take the row kernels even where the other dimensions are
/// large: below it the gemm's packing of the weight matrix on every call costs more than the
/// product (the team's batched passes of 6 UAVs, 6 and 24 rows, measured faster on the row
/// kernels; minibatches of 32 and more stay on the gemm).
pub const SMALL_BATCH_ROWS: usize = 24;

/// Which kernels a network's products may take.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum Route {
    /// By size: large batches to the gemm, the rest to the row kernels (the default).
    #[default]
    Auto,
    /// The row kernels at every batch size: no gemm, so no allocation per product
    /// (`matrixmultiply` allocates its packing buffer on every call). For an owner whose steady
    /// state must not allocate (the groundstation's CP); the row kernels treat rows one after
    /// another, so the bits equal [`Route::Auto`]'s up to [`SMALL_BATCH_ROWS`] rows and differ
    /// from the gemm's in rounding beyond.
    Rows,
}

/// `dims` = `[batch, inner, outer]`.
fn use_gemm(route: Route, dims: [usize; 3]) -> bool {
    route == Route::Auto && dims[0] > SMALL_BATCH_ROWS && dims.iter().all(|&d| d > GEMM_THRESHOLD)
}

/// `y = x W^T + b`; `x [batch x n_in]`, `w [n_out x n_in]`, `b [n_out]`, `y [batch x n_out]`.
#[allow(clippy::too_many_arguments)] // BLAS-style: operands, sizes, route, output.
pub(crate) fn linear_forward(
    route: Route,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    y: &mut [f32],
) {
    if use_gemm(route, [batch, n_in, n_out]) {
        assert_eq!(b.len(), n_out);
        for row in y.chunks_exact_mut(n_out) {
            row.copy_from_slice(b);
        }
        // Column-major views: Y^T [out x batch] += W [out x in] * X^T [in x batch].
        let wv = DMatrixView::from_slice_with_strides(w, n_out, n_in, n_in, 1);
        let xv = DMatrixView::from_slice(x, n_in, batch);
        let mut yv = DMatrixViewMut::from_slice(y, n_out, batch);
        yv.gemm(1.0, &wv, &xv, 1.0);
    } else {
        simd::forward_rows(SimdLevel::detect(), x, w, b, batch, n_in, n_out, y);
    }
}

/// `y += x W[:, cols]^T`, accumulating into `y [batch x n_out]`; `x [batch x cols.len()]`,
/// `w [n_out x n_in]`.
#[allow(clippy::too_many_arguments)] // BLAS-style: three operands, three sizes, a range, output.
pub(crate) fn linear_accumulate_cols(
    route: Route,
    x: &[f32],
    w: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    cols: Range<usize>,
    y: &mut [f32],
) {
    let nc = cols.len();
    assert!(
        cols.end <= n_in && w.len() == n_in * n_out,
        "partial forward columns out of range"
    );
    assert!(
        x.len() == batch * nc && y.len() == batch * n_out,
        "partial forward buffer lengths"
    );
    if nc == 0 {
        return;
    }
    if use_gemm(route, [batch, nc, n_out]) {
        // Y^T [out x batch] += A [out x nc] * X^T [nc x batch], A(o, i) = W[o, cols.start + i];
        // the view ends at the last used weight, so it never reads past `w`.
        let a = DMatrixView::from_slice_with_strides(&w[cols.start..], n_out, nc, n_in, 1);
        let xv = DMatrixView::from_slice(x, nc, batch);
        let mut yv = DMatrixViewMut::from_slice(y, n_out, batch);
        yv.gemm(1.0, &a, &xv, 1.0);
    } else {
        // four rows at a time share each weight row's loads, with the bits of one at a time
        let level = SimdLevel::detect();
        let mut xq = x.chunks_exact(4 * nc);
        let mut yq = y.chunks_exact_mut(4 * n_out);
        for (x4, y4) in (&mut xq).zip(&mut yq) {
            let rows = [
                &x4[..nc],
                &x4[nc..2 * nc],
                &x4[2 * nc..3 * nc],
                &x4[3 * nc..],
            ];
            for (o, wr) in w.chunks_exact(n_in).enumerate() {
                let d = simd::dot4(level, rows, &wr[cols.clone()]);
                for (r, d) in d.into_iter().enumerate() {
                    y4[r * n_out + o] += d;
                }
            }
        }
        let rest = xq.remainder().chunks_exact(nc);
        for (xr, yr) in rest.zip(yq.into_remainder().chunks_exact_mut(n_out)) {
            for (yv, wr) in yr.iter_mut().zip(w.chunks_exact(n_in)) {
                *yv += simd::dot(xr, &wr[cols.clone()]);
            }
        }
    }
}

/// `dx = dy W[:, cols]`, overwriting `dx [batch x cols.len()]`; `dy [batch x n_out]`.
#[allow(clippy::too_many_arguments)] // BLAS-style: operands, sizes, range, route, output.
pub(crate) fn linear_backward_input(
    route: Route,
    dy: &[f32],
    w: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    cols: Range<usize>,
    dx: &mut [f32],
) {
    let nc = cols.len();
    assert!(
        cols.end <= n_in && w.len() == n_in * n_out,
        "input gradient columns out of range"
    );
    assert!(
        dy.len() == batch * n_out && dx.len() == batch * nc,
        "input gradient buffer lengths"
    );
    if nc == 0 {
        return;
    }
    if use_gemm(route, [batch, nc, n_out]) {
        // DX^T [nc x batch] = A [nc x out] * DY^T [out x batch], A(i, o) = W[o, cols.start + i].
        let a = DMatrixView::from_slice_with_strides(&w[cols.start..], nc, n_out, 1, n_in);
        let dyv = DMatrixView::from_slice(dy, n_out, batch);
        let mut dxv = DMatrixViewMut::from_slice(dx, nc, batch);
        dxv.gemm(1.0, &a, &dyv, 0.0);
    } else {
        simd::input_grad_rows(SimdLevel::detect(), dy, w, (n_in, n_out), cols, dx);
    }
}

/// `dw += dy^T x`, `db += sum_rows dy`; `dw [n_out x n_in]`, `db [n_out]`.
#[allow(clippy::too_many_arguments)] // BLAS-style: operands, sizes, route, outputs.
pub(crate) fn linear_backward_params(
    route: Route,
    x: &[f32],
    dy: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    dw: &mut [f32],
    db: &mut [f32],
) {
    assert!(
        x.len() == batch * n_in
            && dy.len() == batch * n_out
            && dw.len() == n_in * n_out
            && db.len() == n_out,
        "parameter gradient buffer lengths"
    );
    for gr in dy.chunks_exact(n_out) {
        db.iter_mut().zip(gr).for_each(|(d, g)| *d += g);
    }
    if use_gemm(route, [batch, n_in, n_out]) {
        // dW^T [in x out] (= dw read column-major) += X^T [in x batch] * DY [batch x out].
        let xv = DMatrixView::from_slice(x, n_in, batch);
        let dyv = DMatrixView::from_slice_with_strides(dy, batch, n_out, n_out, 1);
        let mut dwv = DMatrixViewMut::from_slice(dw, n_in, n_out);
        dwv.gemm(1.0, &xv, &dyv, 1.0);
    } else {
        simd::outer_rows(SimdLevel::detect(), x, dy, (n_in, n_out), dw);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::random_vec;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The partial forward's loops (four rows at a time, then the rest) give each row's own
    /// dot products, accumulated once, to the bit.
    #[test]
    fn partial_forward_loops_match_one_row_at_a_time_to_the_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (n_in, n_out, cols) = (40, 9, 7..37);
        let w = random_vec(&mut rng, n_in * n_out, 1.0);
        for batch in 1..=SMALL_BATCH_ROWS {
            let x = random_vec(&mut rng, batch * cols.len(), 1.0);
            let y0 = random_vec(&mut rng, batch * n_out, 1.0);
            let mut got = y0.clone();
            linear_accumulate_cols(
                Route::Auto,
                &x,
                &w,
                batch,
                n_in,
                n_out,
                cols.clone(),
                &mut got,
            );
            for r in 0..batch {
                for o in 0..n_out {
                    let xr = &x[r * cols.len()..(r + 1) * cols.len()];
                    let want = y0[r * n_out + o] + simd::dot(xr, &w[o * n_in..][cols.clone()]);
                    assert_eq!(
                        got[r * n_out + o].to_bits(),
                        want.to_bits(),
                        "batch {batch}"
                    );
                }
            }
        }
    }

    /// The row kernels treat rows one after another: over many rows, [`Route::Rows`] gives
    /// the bits of the same rows in batches the default route sends to the loops.
    #[test]
    fn rows_route_equals_small_batches_to_the_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (batch, n_in, n_out) = (3 * SMALL_BATCH_ROWS + 5, 40, 30);
        let x = random_vec(&mut rng, batch * n_in, 1.0);
        let w = random_vec(&mut rng, n_in * n_out, 0.5);
        let b = random_vec(&mut rng, n_out, 0.5);
        let dy = random_vec(&mut rng, batch * n_out, 1.0);
        let mut whole = vec![0.0; batch * n_out];
        linear_forward(Route::Rows, &x, &w, &b, batch, n_in, n_out, &mut whole);
        let (mut dw, mut db) = (vec![0.0; n_in * n_out], vec![0.0; n_out]);
        linear_backward_params(Route::Rows, &x, &dy, batch, n_in, n_out, &mut dw, &mut db);
        let mut dx = vec![0.0; batch * n_in];
        linear_backward_input(Route::Rows, &dy, &w, batch, n_in, n_out, 0..n_in, &mut dx);
        let (mut dw2, mut db2) = (vec![0.0; n_in * n_out], vec![0.0; n_out]);
        let step = SMALL_BATCH_ROWS;
        for start in (0..batch).step_by(step) {
            let rows = step.min(batch - start);
            let (xs, dys) = (
                &x[start * n_in..(start + rows) * n_in],
                &dy[start * n_out..(start + rows) * n_out],
            );
            let mut y = vec![0.0; rows * n_out];
            linear_forward(Route::Auto, xs, &w, &b, rows, n_in, n_out, &mut y);
            assert_eq!(y, whole[start * n_out..(start + rows) * n_out]);
            linear_backward_params(Route::Auto, xs, dys, rows, n_in, n_out, &mut dw2, &mut db2);
            let mut d = vec![0.0; rows * n_in];
            linear_backward_input(Route::Auto, dys, &w, rows, n_in, n_out, 0..n_in, &mut d);
            assert_eq!(d, dx[start * n_in..(start + rows) * n_in]);
        }
        assert_eq!((dw, db), (dw2, db2));
    }

    /// Both paths (gemm and loops, by size or with [`Route::Rows`]) agree with an f64 reference
    /// for all four products.
    #[test]
    fn products_match_reference_on_both_routes() {
        for route in [Route::Auto, Route::Rows] {
            products_match_reference(route);
        }
    }

    fn products_match_reference(route: Route) {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &(batch, n_in, n_out) in &[
            (1, 9, 7),
            (8, 9, 7),
            (16, 40, 3),
            (7, 6, 6),
            (12, 30, 20),
            (40, 9, 7),
            (25, 30, 20),
        ] {
            let x = random_vec(&mut rng, batch * n_in, 1.0);
            let w = random_vec(&mut rng, n_in * n_out, 0.5);
            let b = random_vec(&mut rng, n_out, 0.5);
            let dy = random_vec(&mut rng, batch * n_out, 1.0);
            let mut y = vec![0.0; batch * n_out];
            linear_forward(route, &x, &w, &b, batch, n_in, n_out, &mut y);
            for r in 0..batch {
                for o in 0..n_out {
                    let e: f64 = f64::from(b[o])
                        + (0..n_in)
                            .map(|i| f64::from(x[r * n_in + i] * w[o * n_in + i]))
                            .sum::<f64>();
                    assert!((f64::from(y[r * n_out + o]) - e).abs() < 1e-4);
                }
            }
            let cols = 1..n_in - 1;
            let mut dx = vec![0.0; batch * cols.len()];
            linear_backward_input(route, &dy, &w, batch, n_in, n_out, cols.clone(), &mut dx);
            for r in 0..batch {
                for (j, i) in cols.clone().enumerate() {
                    let e: f64 = (0..n_out)
                        .map(|o| f64::from(dy[r * n_out + o] * w[o * n_in + i]))
                        .sum();
                    assert!((f64::from(dx[r * cols.len() + j]) - e).abs() < 1e-4);
                }
            }
            let xc = random_vec(&mut rng, batch * cols.len(), 1.0);
            let mut acc = y.clone();
            linear_accumulate_cols(route, &xc, &w, batch, n_in, n_out, cols.clone(), &mut acc);
            for r in 0..batch {
                for o in 0..n_out {
                    let e: f64 = f64::from(y[r * n_out + o])
                        + cols
                            .clone()
                            .enumerate()
                            .map(|(j, i)| f64::from(xc[r * cols.len() + j] * w[o * n_in + i]))
                            .sum::<f64>();
                    assert!((f64::from(acc[r * n_out + o]) - e).abs() < 1e-4);
                }
            }
            let mut dw = vec![1.0; n_in * n_out];
            let mut db = vec![1.0; n_out];
            linear_backward_params(route, &x, &dy, batch, n_in, n_out, &mut dw, &mut db);
            for o in 0..n_out {
                let e: f64 = 1.0
                    + (0..batch)
                        .map(|r| f64::from(dy[r * n_out + o]))
                        .sum::<f64>();
                assert!((f64::from(db[o]) - e).abs() < 1e-4);
                for i in 0..n_in {
                    let e: f64 = 1.0
                        + (0..batch)
                            .map(|r| f64::from(dy[r * n_out + o] * x[r * n_in + i]))
                            .sum::<f64>();
                    assert!((f64::from(dw[o * n_in + i]) - e).abs() < 1e-4);
                }
            }
        }
    }
}
