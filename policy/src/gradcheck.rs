//! Test helpers: central finite differences and the closeness check used by every gradient test.
//!
//! The loss under test is computed from `f32` network outputs but accumulated in `f64`; the step
//! is `eps = 1e-3` and the actual step `(x + eps) - (x - eps)` is taken after rounding to `f32`.
//! An analytic value `a` passes against a numeric value `n` when
//! `|a - n| <= ATOL + RTOL * max(|a|, |n|)`. A ReLU kink within `eps` of the evaluation point
//! makes a central difference average two slopes, so an entry that fails is re-checked with a
//! 10x and a 100x smaller step and passes if either agrees; a wrong analytic gradient fails at
//! every step.

use crate::network::Network;

/// Absolute tolerance (covers `f32` rounding in the loss divided by the step).
pub(crate) const ATOL: f64 = 2e-3;
/// Relative tolerance.
pub(crate) const RTOL: f64 = 1e-2;
/// The finite-difference step.
pub(crate) const EPS: f32 = 1e-3;

fn close(a: f32, n: f32) -> bool {
    let (a, n) = (f64::from(a), f64::from(n));
    (a - n).abs() <= ATOL + RTOL * a.abs().max(n.abs())
}

/// Central difference of coordinate `i` with step `eps`, through get/set closures.
fn derivative(
    get: &mut impl FnMut(usize) -> f32,
    set: &mut impl FnMut(usize, f32),
    f: &mut impl FnMut() -> f64,
    i: usize,
    eps: f32,
) -> f32 {
    let orig = get(i);
    let (hi, lo) = (orig + eps, orig - eps);
    set(i, hi);
    let fp = f();
    set(i, lo);
    let fm = f();
    set(i, orig);
    ((fp - fm) / f64::from(hi - lo)) as f32
}

fn check(
    analytic: &[f32],
    n: usize,
    mut get: impl FnMut(usize) -> f32,
    mut set: impl FnMut(usize, f32),
    mut f: impl FnMut() -> f64,
    what: &str,
) {
    assert_eq!(analytic.len(), n, "{what}: lengths differ");
    let mut max_abs = 0.0f32;
    for (i, &a) in analytic.iter().enumerate() {
        let num = derivative(&mut get, &mut set, &mut f, i, EPS);
        max_abs = max_abs.max(num.abs());
        if close(a, num) {
            continue;
        }
        let retry = [EPS / 10.0, EPS / 100.0].map(|e| derivative(&mut get, &mut set, &mut f, i, e));
        if !retry.iter().any(|&r| close(a, r)) {
            panic!(
                "{what}: gradient {i} of {n}: analytic {a} vs numeric {num} (smaller steps: {retry:?})"
            );
        }
    }
    assert!(
        max_abs > 1e-2,
        "{what}: every numeric gradient is ~0, the check is vacuous"
    );
}

/// Checks `analytic = dF/dx` at `x` by central differences.
pub(crate) fn check_input_grad(
    analytic: &[f32],
    x: &[f32],
    mut f: impl FnMut(&[f32]) -> f64,
    what: &str,
) {
    let n = x.len();
    let x = std::cell::RefCell::new(x.to_vec());
    check(
        analytic,
        n,
        |i| x.borrow()[i],
        |i, v| x.borrow_mut()[i] = v,
        || f(&x.borrow()),
        what,
    );
}

/// Checks `analytic = dF/dtheta` over every parameter of `net` by central differences.
pub(crate) fn check_param_grad<N: Network>(
    analytic: &[f32],
    net: &mut N,
    mut f: impl FnMut(&N) -> f64,
    what: &str,
) {
    let n = net.params().len();
    let net = std::cell::RefCell::new(net);
    check(
        analytic,
        n,
        |i| net.borrow().params()[i],
        |i, v| net.borrow_mut().params_mut()[i] = v,
        || f(&net.borrow()),
        what,
    );
}

/// `sum_j c_j * y_j`, accumulated in `f64`.
pub(crate) fn dot(c: &[f32], y: &[f32]) -> f64 {
    assert_eq!(c.len(), y.len());
    c.iter()
        .zip(y)
        .map(|(a, b)| f64::from(*a) * f64::from(*b))
        .sum()
}

/// `n` uniforms in `[-scale, scale)` from a seeded RNG.
pub(crate) fn random_vec(rng: &mut rand_chacha::ChaCha8Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|_| crate::random::uniform(rng, -scale, scale))
        .collect()
}

/// Multiplies every parameter by `gain`, so gradients through deep chains of small random
/// layers are large enough for a meaningful check.
pub(crate) fn amplify<N: Network>(net: &mut N, gain: f32) {
    net.params_mut().iter_mut().for_each(|p| *p *= gain);
}
