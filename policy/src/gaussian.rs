//! The diagonal Gaussian policy head of the REINFORCE baseline: [`LogStd`], the learned
//! per-dimension log standard deviations (a one-tensor [`Network`], so Adam, checkpoints and
//! soft updates treat it like any other network), and the log-density with its hand-written
//! gradients.
//!
//! For a mean `mu [A]` (the policy network's output), log standard deviations `s [A]` and an
//! action `a [A]`, with `sigma = exp(s)` and `z = (a - mu) / sigma`:
//!
//! ```text
//! log pi(a)       = sum_d ( -z_d^2 / 2 - s_d - ln(2 pi) / 2 )
//! d log pi / d mu_d = z_d / sigma_d
//! d log pi / d s_d  = z_d^2 - 1
//! ```
//!
//! The log standard deviations are kept in `[LOG_STD_MIN, LOG_STD_MAX]`: [`LogStd::project`]
//! clamps the parameters after each optimiser step, and [`LogStd::effective`] clamps again on
//! use (so values loaded from a file outside the range act as the nearest bound).
//!
//! PyTorch: `class LogStd(nn.Module)` with one `nn.Parameter` called `log_std` of shape `[A]`.

use crate::network::{Network, ParamLayout};

/// Smallest log standard deviation (`sigma >= 6.7e-3`).
pub const LOG_STD_MIN: f32 = -5.0;
/// Largest log standard deviation (`sigma <= 2.72`, already wider than the `[-1, 1]` actions).
pub const LOG_STD_MAX: f32 = 1.0;
/// The name of [`LogStd`]'s only tensor.
pub const LOG_STD_TENSOR: &str = "log_std";

/// `ln(2 pi) / 2`.
const HALF_LN_TAU: f64 = 0.918_938_533_204_672_7;

/// Learned per-dimension log standard deviations, one tensor [`LOG_STD_TENSOR`] of shape `[A]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LogStd {
    layout: ParamLayout,
    params: Vec<f32>,
}

impl LogStd {
    /// `dim` log standard deviations, all `init` (clamped into the range).
    ///
    /// # Panics
    /// If `dim` is 0.
    pub fn new(dim: usize, init: f32) -> Self {
        assert!(dim > 0, "a Gaussian head needs at least one dimension");
        let mut layout = ParamLayout::new();
        layout.push(LOG_STD_TENSOR, &[dim]);
        Self {
            layout,
            params: vec![init.clamp(LOG_STD_MIN, LOG_STD_MAX); dim],
        }
    }

    /// Number of action dimensions.
    pub fn dim(&self) -> usize {
        self.params.len()
    }

    /// The log standard deviations in use: the parameters clamped into the range.
    pub fn effective(&self) -> impl ExactSizeIterator<Item = f32> + '_ {
        self.params
            .iter()
            .map(|s| s.clamp(LOG_STD_MIN, LOG_STD_MAX))
    }

    /// Clamps the parameters into `[LOG_STD_MIN, LOG_STD_MAX]` (after an optimiser step).
    pub fn project(&mut self) {
        for s in &mut self.params {
            *s = s.clamp(LOG_STD_MIN, LOG_STD_MAX);
        }
    }

    /// Whether parameter `d` is inside the range, bounds included (a gradient reaches it).
    pub(crate) fn passes_gradient(&self, d: usize) -> bool {
        (LOG_STD_MIN..=LOG_STD_MAX).contains(&self.params[d])
    }
}

impl Network for LogStd {
    fn layout(&self) -> &ParamLayout {
        &self.layout
    }
    fn params(&self) -> &[f32] {
        &self.params
    }
    fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }
}

/// `log pi(a | mu, exp(log_std))` summed over the dimensions, in `f64`.
///
/// # Panics
/// If the three lengths differ.
pub fn log_prob(mean: &[f32], log_std: &[f32], action: &[f32]) -> f64 {
    assert!(
        mean.len() == log_std.len() && action.len() == mean.len(),
        "Gaussian log-density needs equal widths (mean {}, log_std {}, action {})",
        mean.len(),
        log_std.len(),
        action.len()
    );
    mean.iter()
        .zip(log_std)
        .zip(action)
        .map(|((&m, &s), &a)| {
            let z = (f64::from(a) - f64::from(m)) / f64::from(s).exp();
            -0.5 * z * z - f64::from(s) - HALF_LN_TAU
        })
        .sum()
}

/// Backward of `L = sum_t w_t log pi(a_t | mu_t, exp(log_std))` over `T = weights.len()` rows:
/// writes `dL/dmu [T x A]` into `d_mean` (resized) and *adds* `dL/dlog_std [A]` into
/// `d_log_std`; returns `L` (in `f64`).
///
/// # Panics
/// If `mean` and `actions` are not `[T x A]` with `A = log_std.len() = d_log_std.len()`.
pub fn weighted_log_prob_backward(
    mean: &[f32],
    log_std: &[f32],
    actions: &[f32],
    weights: &[f32],
    d_mean: &mut Vec<f32>,
    d_log_std: &mut [f32],
) -> f64 {
    let a = log_std.len();
    let t = weights.len();
    assert!(
        mean.len() == t * a && actions.len() == t * a && d_log_std.len() == a,
        "Gaussian backward needs mean and actions [{t} x {a}] and d_log_std [{a}]"
    );
    let inv_sigma: Vec<f64> = log_std.iter().map(|&s| (-f64::from(s)).exp()).collect();
    d_mean.clear();
    d_mean.resize(t * a, 0.0);
    let mut d_s = vec![0.0f64; a];
    let mut loss = 0.0f64;
    for (r, &w) in weights.iter().enumerate() {
        let w = f64::from(w);
        let rows = r * a..(r + 1) * a;
        let (m, x) = (&mean[rows.clone()], &actions[rows.clone()]);
        loss += w * log_prob(m, log_std, x);
        for d in 0..a {
            let z = (f64::from(x[d]) - f64::from(m[d])) * inv_sigma[d];
            d_mean[r * a + d] = (w * z * inv_sigma[d]) as f32;
            d_s[d] += w * (z * z - 1.0);
        }
    }
    for (g, s) in d_log_std.iter_mut().zip(d_s) {
        *g += s as f32;
    }
    loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_input_grad, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn log_prob_is_the_normal_density() {
        // One dimension, unit sigma, at the mean: -ln(2 pi) / 2.
        let at_mean = log_prob(&[0.3], &[0.0], &[0.3]);
        assert!((at_mean + HALF_LN_TAU).abs() < 1e-12);
        // sigma = e, one sigma away: -1/2 - 1 - ln(2 pi) / 2.
        let e = std::f32::consts::E;
        let off = log_prob(&[0.0], &[1.0], &[e]);
        assert!((off + 1.5 + HALF_LN_TAU).abs() < 1e-6, "{off}");
    }

    /// `dL/dmu` and `dL/dlog_std` against central differences.
    #[test]
    fn weighted_log_prob_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (t, a) = (5, 3);
        let mean = random_vec(&mut rng, t * a, 0.8);
        let log_std = random_vec(&mut rng, a, 0.5);
        let actions = random_vec(&mut rng, t * a, 1.5);
        let weights = random_vec(&mut rng, t, 1.0);
        let (mut d_mean, mut d_s) = (Vec::new(), vec![0.0; a]);
        let loss =
            weighted_log_prob_backward(&mean, &log_std, &actions, &weights, &mut d_mean, &mut d_s);
        let value = |m: &[f32], s: &[f32]| {
            weights
                .iter()
                .enumerate()
                .map(|(r, &w)| {
                    f64::from(w) * log_prob(&m[r * a..(r + 1) * a], s, &actions[r * a..(r + 1) * a])
                })
                .sum::<f64>()
        };
        assert!((loss - value(&mean, &log_std)).abs() < 1e-9);
        check_input_grad(&d_mean, &mean, |m| value(m, &log_std), "dL/dmu");
        check_input_grad(&d_s, &log_std, |s| value(&mean, s), "dL/dlog_std");
    }

    #[test]
    fn log_std_is_one_named_tensor_kept_in_range() {
        let mut s = LogStd::new(3, 7.0);
        assert_eq!(s.layout().tensors()[0].name, "log_std");
        assert_eq!(s.layout().tensors()[0].shape, vec![3]);
        assert_eq!(s.params(), &[LOG_STD_MAX; 3]);
        s.params_mut().copy_from_slice(&[-9.0, 0.5, 2.0]);
        assert_eq!(
            s.effective().collect::<Vec<_>>(),
            [LOG_STD_MIN, 0.5, LOG_STD_MAX]
        );
        assert!(!s.passes_gradient(0) && s.passes_gradient(1));
        s.project();
        assert_eq!(s.params(), &[LOG_STD_MIN, 0.5, LOG_STD_MAX]);
        assert!((0..3).all(|d| s.passes_gradient(d)));
    }
}
