//! Small-batch matrix kernels, compiled for the CPU's SIMD level and chosen at run time.
//!
//! The workspace builds for baseline x86-64 (SSE2), where LLVM neither uses 256/512-bit registers
//! nor fuses multiply-adds. For batch 1 (the onboard actor) those matter: the same safe loops
//! compiled with `#[target_feature(enable = "avx2,fma")]` or `avx512f` run 1.4-2x faster (numbers
//! in the crate docs). The kernels below are ordinary safe Rust; the only `unsafe` is the call
//! into a `#[target_feature]` function, made after checking that the CPU has the feature. This
//! is the one place in the crate that overrides the workspace's `unsafe_code = "deny"`.
//!
//! Results can differ in the last bits between levels (fused vs separate multiply-add, lane
//! order); on one machine they are deterministic.

use std::sync::OnceLock;

/// The instruction-set level the small-batch kernels use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SimdLevel {
    /// Baseline target (SSE2 on x86-64), separate multiply and add.
    Portable,
    /// AVX2 with fused multiply-add.
    Avx2Fma,
    /// AVX-512F (plus AVX2 and FMA).
    Avx512,
}

impl SimdLevel {
    /// The best level this CPU supports (detected once, then cached).
    pub fn detect() -> Self {
        static LEVEL: OnceLock<SimdLevel> = OnceLock::new();
        *LEVEL.get_or_init(|| {
            #[cfg(target_arch = "x86_64")]
            {
                let avx2 = std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma");
                if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
                    return SimdLevel::Avx512;
                }
                if avx2 {
                    return SimdLevel::Avx2Fma;
                }
            }
            SimdLevel::Portable
        })
    }

    /// A short name for reports (`portable`, `avx2+fma`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Portable => "portable",
            Self::Avx2Fma => "avx2+fma",
            Self::Avx512 => "avx512",
        }
    }

    /// `self`, lowered to what the CPU supports (so a requested level is always safe to run).
    fn supported(self) -> Self {
        self.min(Self::detect())
    }
}

/// `y[batch x n_out] = x[batch x n_in] W^T + b` with `W` stored `[n_out x n_in]` row-major.
#[allow(clippy::too_many_arguments)] // BLAS-style: the level, three operands, three sizes, output.
pub(crate) fn forward_rows(
    level: SimdLevel,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    y: &mut [f32],
) {
    check_lengths(x, w, b, batch, n_in, n_out, y);
    match level.supported() {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2Fma | SimdLevel::Avx512 => {
            // The AVX2 build of the 4-row kernel measured faster than its AVX-512 build here.
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned a level the running CPU has (avx2 and fma checked by
            // `is_x86_feature_detected!`), which is the only precondition of the call.
            unsafe {
                x86::rows_avx2(x, w, b, batch, n_in, n_out, y)
            }
        }
        _ => rows_shared::<false>(x, w, b, batch, n_in, n_out, y),
    }
}

fn check_lengths(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    y: &[f32],
) {
    assert!(
        x.len() == batch * n_in
            && w.len() == n_in * n_out
            && b.len() == n_out
            && y.len() == batch * n_out,
        "linear kernel: buffer lengths do not match batch {batch}, in {n_in}, out {n_out}"
    );
}

/// The constants of one Adam step ([`adam_update`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct AdamStepConsts {
    /// Gradient scale (the clip; 1 when not clipped).
    pub scale: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// `lr / (1 - beta1^t)`.
    pub step_size: f32,
    /// `1 / sqrt(1 - beta2^t)`.
    pub inv_sqrt_bc2: f32,
    /// Denominator epsilon.
    pub eps: f32,
}

/// The Adam update of every parameter, element-wise (no reduction, no multiply-add
/// contraction: every level gives the same bits, only the register width differs).
pub(crate) fn adam_update(
    level: SimdLevel,
    params: &mut [f32],
    grads: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    k: AdamStepConsts,
) {
    match level.supported() {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx512 => {
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned Avx512 only if avx512f, avx2 and fma were detected.
            unsafe {
                x86::adam_avx512(params, grads, m, v, k)
            }
        }
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2Fma => {
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned Avx2Fma only if avx2 and fma were detected.
            unsafe {
                x86::adam_avx2(params, grads, m, v, k)
            }
        }
        _ => adam_portable(params, grads, m, v, k),
    }
}

#[inline(always)]
fn adam_portable(
    params: &mut [f32],
    grads: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    k: AdamStepConsts,
) {
    for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
        let g = g * k.scale;
        *m = k.beta1 * *m + (1.0 - k.beta1) * g;
        *v = k.beta2 * *v + (1.0 - k.beta2) * g * g;
        *p -= k.step_size * *m / (v.sqrt() * k.inv_sqrt_bc2 + k.eps);
    }
}

/// `sqrt(sum v_i^2)` in `f64`, over 8 independent lanes (a fixed order: reproducible) instead
/// of one dependent chain of adds.
pub(crate) fn l2_norm(v: &[f32]) -> f32 {
    let mut acc = [0.0f64; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += f64::from(x) * f64::from(x);
        }
    }
    for (a, &x) in acc.iter_mut().zip(rest) {
        *a += f64::from(x) * f64::from(x);
    }
    let [a0, a1, a2, a3, a4, a5, a6, a7] = acc;
    (((a0 + a4) + (a2 + a6)) + ((a1 + a5) + (a3 + a7))).sqrt() as f32
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn adam_avx2(
        params: &mut [f32],
        grads: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        k: super::AdamStepConsts,
    ) {
        super::adam_portable(params, grads, m, v, k)
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn adam_avx512(
        params: &mut [f32],
        grads: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        k: super::AdamStepConsts,
    ) {
        super::adam_portable(params, grads, m, v, k)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn outer_rows_avx2(
        x: &[f32],
        dy: &[f32],
        n_in: usize,
        n_out: usize,
        dw: &mut [f32],
    ) {
        super::outer_rows_portable(x, dy, n_in, n_out, dw)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn input_grad_rows_avx2(
        dy: &[f32],
        w: &[f32],
        n_in: usize,
        n_out: usize,
        cols: std::ops::Range<usize>,
        dx: &mut [f32],
    ) {
        super::input_grad_rows_portable(dy, w, n_in, n_out, cols, dx)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn dot4_avx2(x: [&[f32]; 4], w: &[f32]) -> [f32; 4] {
        super::dot4_portable(x, w)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn rows_avx2(
        x: &[f32],
        w: &[f32],
        b: &[f32],
        batch: usize,
        n_in: usize,
        n_out: usize,
        y: &mut [f32],
    ) {
        super::rows_shared::<true>(x, w, b, batch, n_in, n_out, y)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn panels_avx2(
        x: &[f32],
        packed: &[f32],
        b: &[f32],
        n_out: usize,
        backward: bool,
        y: &mut [f32],
    ) {
        super::panels::<true>(x, packed, b, n_out, backward, y)
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn panels_avx512(
        x: &[f32],
        packed: &[f32],
        b: &[f32],
        n_out: usize,
        backward: bool,
        y: &mut [f32],
    ) {
        super::panels::<true>(x, packed, b, n_out, backward, y)
    }
}

/// `a * b + c`, fused when `FMA` (only inside a function compiled with the `fma` feature;
/// elsewhere `mul_add` would be a slow library call).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Sums the `L` lanes pairwise (a fixed order, so results are reproducible).
#[inline(always)]
fn reduce<const L: usize>(mut acc: [f32; L]) -> f32 {
    let mut width = L;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            acc[l] += acc[l + width];
        }
    }
    acc[0]
}

/// `sum_i a[i] b[i]` over the common length: 16 lanes (vectorised at the baseline level), the
/// lanes summed pairwise, then the tail.
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let n = a.len().min(b.len());
    let full = n / L * L;
    let mut acc = [0f32; L];
    for (ac, bc) in a[..full].chunks_exact(L).zip(b[..full].chunks_exact(L)) {
        for l in 0..L {
            acc[l] += ac[l] * bc[l];
        }
    }
    let tail: f32 = a[full..n].iter().zip(&b[full..n]).map(|(x, y)| x * y).sum();
    reduce(acc) + tail
}

/// [`dot`] of each of the four rows `x` (each as long as `w`) with `w`, every chunk of `w`
/// loaded once for the four: the same operations per row in the same order as [`dot`], so
/// `[dot(x[0], w), .., dot(x[3], w)]` to the bit.
pub(crate) fn dot4(level: SimdLevel, x: [&[f32]; 4], w: &[f32]) -> [f32; 4] {
    assert!(
        x.iter().all(|r| r.len() == w.len()),
        "dot4: every row as long as w"
    );
    match level.supported() {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2Fma | SimdLevel::Avx512 => {
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned a level the running CPU has (avx2 checked by
            // `is_x86_feature_detected!`), which is the only precondition of the call.
            unsafe {
                x86::dot4_avx2(x, w)
            }
        }
        _ => dot4_portable(x, w),
    }
}

/// See [`dot4`]. (No fused multiply-add even where the CPU has one: [`dot`] has none.)
#[inline(always)]
fn dot4_portable(x: [&[f32]; 4], w: &[f32]) -> [f32; 4] {
    let (lanes, tails) = dot4_parts::<false>(x, w);
    std::array::from_fn(|r| lanes[r] + tails[r])
}

/// The four-row core of [`dot4`] and [`rows_shared`]: for each row `x[r]` (as long as `w`),
/// its 16-lane products with `w` summed lane-wise and the lanes reduced pairwise, and the
/// products past the last full 16 summed in order, as `(lanes, tails)`; each caller adds them
/// up in its own order.
#[inline(always)]
fn dot4_parts<const FMA: bool>(x: [&[f32]; 4], w: &[f32]) -> ([f32; 4], [f32; 4]) {
    const L: usize = 16;
    let n = w.len();
    let full = n / L * L;
    let mut acc = [[0f32; L]; 4];
    let [r0, r1, r2, r3] = x.map(|r| r[..full].chunks_exact(L));
    for ((((wc, c0), c1), c2), c3) in w[..full].chunks_exact(L).zip(r0).zip(r1).zip(r2).zip(r3) {
        for l in 0..L {
            acc[0][l] = madd::<FMA>(wc[l], c0[l], acc[0][l]);
            acc[1][l] = madd::<FMA>(wc[l], c1[l], acc[1][l]);
            acc[2][l] = madd::<FMA>(wc[l], c2[l], acc[2][l]);
            acc[3][l] = madd::<FMA>(wc[l], c3[l], acc[3][l]);
        }
    }
    let tails = x.map(|r| w[full..n].iter().zip(&r[full..n]).map(|(a, b)| a * b).sum());
    (acc.map(reduce), tails)
}

/// `dw += dy^T x` over `batch` rows (`x [batch x n_in]`, `dy [batch x n_out]`, `dw [n_out x
/// n_in]`): each element adds its rows' products in row order, one multiply and one add each,
/// as one row at a time does (so the same bits), while each row of `x` is loaded once for four
/// rows of `dw`, which stay in L1 over the whole batch.
pub(crate) fn outer_rows(
    level: SimdLevel,
    x: &[f32],
    dy: &[f32],
    (n_in, n_out): (usize, usize),
    dw: &mut [f32],
) {
    assert!(
        x.len() / n_in.max(1) == dy.len() / n_out.max(1) && dw.len() == n_in * n_out,
        "outer_rows: buffer lengths"
    );
    match level.supported() {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2Fma | SimdLevel::Avx512 => {
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned a level the running CPU has (avx2 checked by
            // `is_x86_feature_detected!`), which is the only precondition of the call.
            unsafe {
                x86::outer_rows_avx2(x, dy, n_in, n_out, dw)
            }
        }
        _ => outer_rows_portable(x, dy, n_in, n_out, dw),
    }
}

/// See [`outer_rows`].
#[inline(always)]
fn outer_rows_portable(x: &[f32], dy: &[f32], n_in: usize, n_out: usize, dw: &mut [f32]) {
    let mut quads = dw.chunks_exact_mut(4 * n_in);
    let mut o = 0;
    for quad in &mut quads {
        let (d0, rest) = quad.split_at_mut(n_in);
        let (d1, rest) = rest.split_at_mut(n_in);
        let (d2, d3) = rest.split_at_mut(n_in);
        for (xr, gr) in x.chunks_exact(n_in).zip(dy.chunks_exact(n_out)) {
            let (g0, g1, g2, g3) = (gr[o], gr[o + 1], gr[o + 2], gr[o + 3]);
            for ((((a, b), c), d), &xv) in d0
                .iter_mut()
                .zip(d1.iter_mut())
                .zip(d2.iter_mut())
                .zip(d3.iter_mut())
                .zip(xr)
            {
                *a += g0 * xv;
                *b += g1 * xv;
                *c += g2 * xv;
                *d += g3 * xv;
            }
        }
        o += 4;
    }
    for dr in quads.into_remainder().chunks_exact_mut(n_in) {
        for (xr, gr) in x.chunks_exact(n_in).zip(dy.chunks_exact(n_out)) {
            let g = gr[o];
            dr.iter_mut().zip(xr).for_each(|(d, &xv)| *d += g * xv);
        }
        o += 1;
    }
}

/// `dx[r] = sum_o dy[r][o] w[o][cols]` over the rows of `dy [batch x n_out]` (`w [n_out x
/// n_in]`, `dx [batch x cols.len()]`, overwritten): each element adds its products in output
/// order from zero, as one row at a time does (so the same bits), while each weight row is
/// loaded once for four rows.
pub(crate) fn input_grad_rows(
    level: SimdLevel,
    dy: &[f32],
    w: &[f32],
    (n_in, n_out): (usize, usize),
    cols: std::ops::Range<usize>,
    dx: &mut [f32],
) {
    assert!(
        cols.end <= n_in && w.len() == n_in * n_out,
        "input_grad_rows: weight columns"
    );
    match level.supported() {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2Fma | SimdLevel::Avx512 => {
            #[allow(unsafe_code)]
            // SAFETY: as in `outer_rows`.
            unsafe {
                x86::input_grad_rows_avx2(dy, w, n_in, n_out, cols, dx)
            }
        }
        _ => input_grad_rows_portable(dy, w, n_in, n_out, cols, dx),
    }
}

/// See [`input_grad_rows`].
#[inline(always)]
fn input_grad_rows_portable(
    dy: &[f32],
    w: &[f32],
    n_in: usize,
    n_out: usize,
    cols: std::ops::Range<usize>,
    dx: &mut [f32],
) {
    let nc = cols.len();
    let mut gq = dy.chunks_exact(4 * n_out);
    let mut dq = dx.chunks_exact_mut(4 * nc);
    for (g4, d4) in (&mut gq).zip(&mut dq) {
        d4.fill(0.0);
        let (d0, rest) = d4.split_at_mut(nc);
        let (d1, rest) = rest.split_at_mut(nc);
        let (d2, d3) = rest.split_at_mut(nc);
        for (o, wr) in w.chunks_exact(n_in).enumerate() {
            let wc = &wr[cols.clone()];
            let g = [g4[o], g4[n_out + o], g4[2 * n_out + o], g4[3 * n_out + o]];
            for ((((a, b), c), d), &wv) in d0
                .iter_mut()
                .zip(d1.iter_mut())
                .zip(d2.iter_mut())
                .zip(d3.iter_mut())
                .zip(wc)
            {
                *a += g[0] * wv;
                *b += g[1] * wv;
                *c += g[2] * wv;
                *d += g[3] * wv;
            }
        }
    }
    let rest = gq.remainder().chunks_exact(n_out);
    for (gr, dr) in rest.zip(dq.into_remainder().chunks_exact_mut(nc)) {
        dr.fill(0.0);
        for (&g, wr) in gr.iter().zip(w.chunks_exact(n_in)) {
            for (d, &wv) in dr.iter_mut().zip(&wr[cols.clone()]) {
                *d += g * wv;
            }
        }
    }
}

/// Four output rows at a time share each load of `x`; 16 lanes per row (fused multiply-add
/// when `FMA`).
/// (Written with zipped chunk iterators: the indexed form of the same loop was not vectorised.)
#[inline(always)]
fn rows_blocked<const FMA: bool>(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    _batch: usize,
    n_in: usize,
    n_out: usize,
    y: &mut [f32],
) {
    const L: usize = 16;
    let full = n_in / L * L;
    for (xr, yr) in x.chunks_exact(n_in).zip(y.chunks_exact_mut(n_out)) {
        let (xf, xt) = xr.split_at(full);
        let mut quads = w.chunks_exact(4 * n_in);
        let mut o = 0;
        for quad in &mut quads {
            let (w0, rest) = quad.split_at(n_in);
            let (w1, rest) = rest.split_at(n_in);
            let (w2, w3) = rest.split_at(n_in);
            let (mut a0, mut a1, mut a2, mut a3) = ([0f32; L], [0f32; L], [0f32; L], [0f32; L]);
            for ((((xc, c0), c1), c2), c3) in xf
                .chunks_exact(L)
                .zip(w0.chunks_exact(L))
                .zip(w1.chunks_exact(L))
                .zip(w2.chunks_exact(L))
                .zip(w3.chunks_exact(L))
            {
                for l in 0..L {
                    a0[l] = madd::<FMA>(c0[l], xc[l], a0[l]);
                    a1[l] = madd::<FMA>(c1[l], xc[l], a1[l]);
                    a2[l] = madd::<FMA>(c2[l], xc[l], a2[l]);
                    a3[l] = madd::<FMA>(c3[l], xc[l], a3[l]);
                }
            }
            for (k, (acc, wr)) in [(a0, w0), (a1, w1), (a2, w2), (a3, w3)]
                .into_iter()
                .enumerate()
            {
                let tail: f32 = wr[full..].iter().zip(xt).map(|(a, b)| a * b).sum();
                yr[o + k] = b[o + k] + reduce(acc) + tail;
            }
            o += 4;
        }
        for (wr, yv) in quads.remainder().chunks_exact(n_in).zip(&mut yr[o..]) {
            let mut acc = [0f32; L];
            for (xc, wc) in xf.chunks_exact(L).zip(wr.chunks_exact(L)) {
                for l in 0..L {
                    acc[l] = madd::<FMA>(wc[l], xc[l], acc[l]);
                }
            }
            let tail: f32 = wr[full..].iter().zip(xt).map(|(a, b)| a * b).sum();
            *yv = b[o] + reduce(acc) + tail;
            o += 1;
        }
    }
}

/// Four input rows at a time share each load of `W`: one output of four rows per pass over its
/// weights, so a batch of `n` rows reads `W` about `n / 4` times instead of `n` (what bounds a
/// small batch when `W` is not in L2). Every `(row, output)` is summed exactly as
/// [`rows_blocked`] sums it (same lanes, same order, same tail), so the two agree to the bit;
/// the rows past a multiple of four go through [`rows_blocked`].
#[inline(always)]
fn rows_shared<const FMA: bool>(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    batch: usize,
    n_in: usize,
    n_out: usize,
    y: &mut [f32],
) {
    const R: usize = 4;
    let groups = batch / R;
    for (xs, ys) in x
        .chunks_exact(R * n_in)
        .zip(y.chunks_exact_mut(R * n_out))
        .take(groups)
    {
        let (x0, rest) = xs.split_at(n_in);
        let (x1, rest) = rest.split_at(n_in);
        let (x2, x3) = rest.split_at(n_in);
        for (o, wr) in w.chunks_exact(n_in).enumerate() {
            let (lanes, tails) = dot4_parts::<FMA>([x0, x1, x2, x3], wr);
            for r in 0..R {
                ys[r * n_out + o] = b[o] + lanes[r] + tails[r];
            }
        }
    }
    let done = groups * R;
    if done < batch {
        rows_blocked::<FMA>(
            &x[done * n_in..],
            w,
            b,
            batch - done,
            n_in,
            n_out,
            &mut y[done * n_out..],
        );
    }
}

/// Outputs per panel of the batch-1 layout ([`pack_panels`]): 8 AVX2 registers of accumulators.
pub(crate) const PANEL: usize = 64;

/// `W [n_out x n_in]` (row-major) in the batch-1 layout: panels of [`PANEL`] outputs (the last
/// one narrower when `n_out` is not a multiple), each panel `[n_in x width]` row-major and
/// contiguous, so one output block reads its weights as a single forward stream (what the
/// hardware prefetcher follows best when the weights do not fit in L2).
pub(crate) fn pack_panels(w: &[f32], n_in: usize, n_out: usize) -> Vec<f32> {
    assert_eq!(w.len(), n_in * n_out, "pack_panels: weight length");
    let mut packed = Vec::with_capacity(w.len());
    for start in (0..n_out).step_by(PANEL) {
        let width = PANEL.min(n_out - start);
        for i in 0..n_in {
            packed.extend((start..start + width).map(|o| w[o * n_in + i]));
        }
    }
    packed
}

/// `y[n_out] = x[n_in] W^T + b` for one row, `W` packed by [`pack_panels`] (the layout of
/// [`crate::FrozenActor`]).
#[allow(clippy::too_many_arguments)] // BLAS-style: the level, three operands, two sizes, order, output.
pub(crate) fn forward_panels(
    level: SimdLevel,
    x: &[f32],
    packed: &[f32],
    b: &[f32],
    n_in: usize,
    n_out: usize,
    backward: bool,
    y: &mut [f32],
) {
    check_lengths(x, packed, b, 1, n_in, n_out, y);
    match level.supported() {
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx512 => {
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned Avx512 only if avx512f, avx2 and fma were detected.
            unsafe {
                x86::panels_avx512(x, packed, b, n_out, backward, y)
            }
        }
        #[cfg(target_arch = "x86_64")]
        SimdLevel::Avx2Fma => {
            #[allow(unsafe_code)]
            // SAFETY: `supported()` returned Avx2Fma only if avx2 and fma were detected.
            unsafe {
                x86::panels_avx2(x, packed, b, n_out, backward, y)
            }
        }
        _ => panels::<false>(x, packed, b, n_out, backward, y),
    }
}

/// Every panel of [`pack_panels`], last to first when `backward`: full ones as one block of
/// [`PANEL`] accumulators, the narrower last one in blocks of 16, 4 and 1 columns. The order
/// of the panels does not change any output's bits (each sums its inputs in the same order).
#[inline(always)]
fn panels<const FMA: bool>(
    x: &[f32],
    packed: &[f32],
    b: &[f32],
    n_out: usize,
    backward: bool,
    y: &mut [f32],
) {
    let n_in = x.len();
    let count = n_out.div_ceil(PANEL);
    for k in 0..count {
        let start = PANEL * if backward { count - 1 - k } else { k };
        let width = PANEL.min(n_out - start);
        let panel = &packed[start * n_in..(start + width) * n_in];
        let (bp, yp) = (&b[start..start + width], &mut y[start..start + width]);
        if width == PANEL {
            transposed_block::<PANEL, FMA>(x, panel, bp, PANEL, 0, yp);
        } else {
            let mut o = 0;
            while o + 16 <= width {
                transposed_block::<16, FMA>(x, panel, bp, width, o, yp);
                o += 16;
            }
            while o + 4 <= width {
                transposed_block::<4, FMA>(x, panel, bp, width, o, yp);
                o += 4;
            }
            while o < width {
                transposed_block::<1, FMA>(x, panel, bp, width, o, yp);
                o += 1;
            }
        }
    }
}

/// `B` outputs kept in registers while every input row of `W^T` is added in (axpy form).
#[inline(always)]
fn transposed_block<const B: usize, const FMA: bool>(
    x: &[f32],
    wt: &[f32],
    b: &[f32],
    n_out: usize,
    o: usize,
    y: &mut [f32],
) {
    let mut acc = [0f32; B];
    acc.copy_from_slice(&b[o..o + B]);
    for (i, &xi) in x.iter().enumerate() {
        let row = &wt[i * n_out + o..i * n_out + o + B];
        for l in 0..B {
            acc[l] = madd::<FMA>(row[l], xi, acc[l]);
        }
    }
    y[o..o + B].copy_from_slice(&acc);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::random_vec;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The blocked backward loops against the plain ones (one row at a time, the loops the
    /// kernels had): the same bits, at every remainder of four.
    #[test]
    fn blocked_backward_loops_give_one_row_at_a_times_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        for (batch, n_in, n_out) in [(1, 5, 3), (4, 16, 4), (7, 33, 9), (26, 40, 11), (9, 3, 6)] {
            let x = random_vec(&mut rng, batch * n_in, 1.0);
            let dy = random_vec(&mut rng, batch * n_out, 1.0);
            let w = random_vec(&mut rng, n_in * n_out, 1.0);
            let dw0 = random_vec(&mut rng, n_in * n_out, 1.0);
            let mut want = dw0.clone();
            for (xr, gr) in x.chunks_exact(n_in).zip(dy.chunks_exact(n_out)) {
                for (&g, dr) in gr.iter().zip(want.chunks_exact_mut(n_in)) {
                    dr.iter_mut().zip(xr).for_each(|(d, &xv)| *d += g * xv);
                }
            }
            let cols = 1..n_in;
            let nc = cols.len();
            let mut want_dx = vec![0.0; batch * nc];
            for (gr, dr) in dy.chunks_exact(n_out).zip(want_dx.chunks_exact_mut(nc)) {
                for (&g, wr) in gr.iter().zip(w.chunks_exact(n_in)) {
                    for (d, &wv) in dr.iter_mut().zip(&wr[cols.clone()]) {
                        *d += g * wv;
                    }
                }
            }
            for level in [SimdLevel::Portable, SimdLevel::detect()] {
                let mut got = dw0.clone();
                outer_rows(level, &x, &dy, (n_in, n_out), &mut got);
                assert_eq!(got, want, "dw, {batch} x {n_in} x {n_out} {level:?}");
                let mut dx = vec![7.0; batch * nc];
                input_grad_rows(level, &dy, &w, (n_in, n_out), cols.clone(), &mut dx);
                assert_eq!(dx, want_dx, "dx, {batch} x {n_in} x {n_out} {level:?}");
            }
        }
    }

    #[test]
    fn four_rows_at_once_give_each_rows_dot_to_the_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        for n in [0, 1, 15, 16, 17, 33, 151, 256] {
            let w = random_vec(&mut rng, n, 1.0);
            let rows: Vec<Vec<f32>> = (0..4).map(|_| random_vec(&mut rng, n, 1.0)).collect();
            let x = [&rows[0][..], &rows[1][..], &rows[2][..], &rows[3][..]];
            for level in [SimdLevel::Portable, SimdLevel::detect()] {
                let got = dot4(level, x, &w);
                for (r, g) in got.iter().enumerate() {
                    assert_eq!(
                        g.to_bits(),
                        dot(x[r], &w).to_bits(),
                        "n {n} row {r} {level:?}"
                    );
                }
            }
        }
    }

    fn reference(
        x: &[f32],
        w: &[f32],
        b: &[f32],
        batch: usize,
        n_in: usize,
        n_out: usize,
    ) -> Vec<f64> {
        let mut y = vec![0.0; batch * n_out];
        for r in 0..batch {
            for o in 0..n_out {
                y[r * n_out + o] = f64::from(b[o])
                    + (0..n_in)
                        .map(|i| f64::from(x[r * n_in + i]) * f64::from(w[o * n_in + i]))
                        .sum::<f64>();
            }
        }
        y
    }

    #[test]
    fn every_level_takes_the_same_adam_step_to_the_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = 1000 + 13; // a tail past every register width
        let grads = random_vec(&mut rng, n, 1.0);
        let params0 = random_vec(&mut rng, n, 1.0);
        let m0 = random_vec(&mut rng, n, 0.1);
        let v0: Vec<f32> = random_vec(&mut rng, n, 0.1).iter().map(|x| x * x).collect();
        let k = AdamStepConsts {
            scale: 0.7,
            beta1: 0.9,
            beta2: 0.999,
            step_size: 1e-3,
            inv_sqrt_bc2: 3.1,
            eps: 1e-8,
        };
        let run = |level| {
            let (mut p, mut m, mut v) = (params0.clone(), m0.clone(), v0.clone());
            adam_update(level, &mut p, &grads, &mut m, &mut v, k);
            (p, m, v)
        };
        let portable = run(SimdLevel::Portable);
        // the scalar formula, written out
        let g = grads[5] * 0.7;
        let m5 = 0.9 * m0[5] + (1.0 - 0.9) * g;
        let v5 = 0.999 * v0[5] + (1.0 - 0.999) * g * g;
        assert_eq!(
            portable.0[5],
            params0[5] - 1e-3 * m5 / (v5.sqrt() * 3.1 + 1e-8)
        );
        for level in [SimdLevel::Avx2Fma, SimdLevel::Avx512] {
            assert_eq!(run(level), portable, "{level:?}");
        }
    }

    #[test]
    fn the_lane_parallel_norm_agrees_with_the_sequential_sum() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        for n in [0, 1, 7, 8, 9, 1000, 4099] {
            let v = random_vec(&mut rng, n, 2.0);
            let seq = v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>().sqrt();
            let ours = f64::from(l2_norm(&v));
            assert!(
                (ours - seq).abs() <= 1e-6 * seq.max(1.0),
                "n = {n}: {ours} vs {seq}"
            );
        }
        assert!(l2_norm(&[f32::NAN, 1.0]).is_nan());
    }

    #[test]
    fn every_level_matches_an_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for &(batch, n_in, n_out) in &[
            (1, 159, 256),
            (3, 7, 5),
            (2, 256, 3),
            (1, 33, 300),
            (4, 1, 1),
        ] {
            let x = random_vec(&mut rng, batch * n_in, 1.0);
            let w = random_vec(&mut rng, n_in * n_out, 0.2);
            let b = random_vec(&mut rng, n_out, 0.2);
            let want = reference(&x, &w, &b, batch, n_in, n_out);
            let packed = pack_panels(&w, n_in, n_out);
            for level in [SimdLevel::Portable, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
                let mut y = vec![0.0; batch * n_out];
                forward_rows(level, &x, &w, &b, batch, n_in, n_out, &mut y);
                for (a, e) in y.iter().zip(&want) {
                    assert!(
                        (f64::from(*a) - e).abs() < 1e-4,
                        "rows {level:?} {a} vs {e}"
                    );
                }
                if batch == 1 {
                    let mut forward = vec![0.0; n_out];
                    forward_panels(level, &x, &packed, &b, n_in, n_out, false, &mut forward);
                    for (a, e) in forward.iter().zip(&want) {
                        assert!(
                            (f64::from(*a) - e).abs() < 1e-4,
                            "panels {level:?} {a} vs {e}"
                        );
                    }
                    let mut backward = vec![0.0; n_out];
                    forward_panels(level, &x, &packed, &b, n_in, n_out, true, &mut backward);
                    assert_eq!(forward, backward, "panel order changes no bits");
                }
            }
        }
    }

    #[test]
    fn rows_sharing_weight_loads_give_the_per_row_kernels_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for &(batch, n_in, n_out) in &[(9, 155, 256), (4, 33, 7), (6, 16, 5), (13, 7, 3)] {
            let x = random_vec(&mut rng, batch * n_in, 1.0);
            let w = random_vec(&mut rng, n_in * n_out, 0.2);
            let b = random_vec(&mut rng, n_out, 0.2);
            let mut shared = vec![0.0; batch * n_out];
            let mut blocked = vec![0.0; batch * n_out];
            rows_shared::<false>(&x, &w, &b, batch, n_in, n_out, &mut shared);
            rows_blocked::<false>(&x, &w, &b, batch, n_in, n_out, &mut blocked);
            assert_eq!(shared, blocked, "batch {batch}, {n_in} -> {n_out}");
            // and at the detected level, each row of the batch as a batch of one
            let mut all = vec![0.0; batch * n_out];
            forward_rows(
                SimdLevel::detect(),
                &x,
                &w,
                &b,
                batch,
                n_in,
                n_out,
                &mut all,
            );
            for (r, got) in all.chunks_exact(n_out).enumerate() {
                let mut one = vec![0.0; n_out];
                let xr = &x[r * n_in..(r + 1) * n_in];
                forward_rows(SimdLevel::detect(), xr, &w, &b, 1, n_in, n_out, &mut one);
                assert_eq!(got, &one[..], "row {r}");
            }
        }
    }

    #[test]
    fn requested_levels_never_exceed_the_cpu() {
        assert!(SimdLevel::Avx512.supported() <= SimdLevel::detect());
        assert_eq!(SimdLevel::Portable.supported(), SimdLevel::Portable);
        assert!(!SimdLevel::detect().name().is_empty());
    }
}
