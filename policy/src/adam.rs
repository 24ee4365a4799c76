//! [`Adam`] over a network's flat parameter vector (PyTorch `torch.optim.Adam` semantics), with
//! optional global gradient-norm clipping.
//!
//! For step `t = 1, 2, ...` with gradient `g` (after clipping):
//!
//! ```text
//! m <- b1 m + (1 - b1) g
//! v <- b2 v + (1 - b2) g^2
//! theta <- theta - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
//! ```
//!
//! Clipping (PyTorch `clip_grad_norm_`): if `||g|| > max_norm`, `g <- g * max_norm / (||g|| + 1e-6)`.
//! A gradient with a non-finite norm (NaN or infinity, e.g. from a NaN observation) is *not*
//! applied: the step is skipped, reported in [`AdamStep::skipped`], and `t` does not advance, so
//! one bad sample cannot poison the weights.

use crate::network::{Gradients, Network, l2_norm};

/// Adam hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay (PyTorch default 0.9).
    pub beta1: f32,
    /// Second-moment decay (PyTorch default 0.999).
    pub beta2: f32,
    /// Denominator epsilon (PyTorch default 1e-8).
    pub eps: f32,
    /// Clip the global gradient norm to this, if set.
    pub max_grad_norm: Option<f32>,
}

impl AdamConfig {
    /// PyTorch's defaults with the given learning rate and no clipping.
    pub fn with_lr(lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: None,
        }
    }
}

/// What one [`Adam::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamStep {
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
    /// Whether the gradient was scaled down to `max_grad_norm`.
    pub clipped: bool,
    /// Whether the step was skipped because the norm was not finite.
    pub skipped: bool,
}

/// Adam state for one network: moments `m`, `v` (same layout as the parameters) and step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    config: AdamConfig,
    m: Vec<f32>,
    v: Vec<f32>,
    step: u64,
}

impl Adam {
    /// Zeroed moments for `n_params` parameters.
    pub fn new(config: AdamConfig, n_params: usize) -> Self {
        Self {
            config,
            m: vec![0.0; n_params],
            v: vec![0.0; n_params],
            step: 0,
        }
    }

    /// Zeroed moments sized for `net`.
    pub fn for_network<N: Network + ?Sized>(config: AdamConfig, net: &N) -> Self {
        Self::new(config, net.params().len())
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (schedules).
    pub fn set_lr(&mut self, lr: f32) {
        self.config.lr = lr;
    }

    /// Steps applied so far.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// First moments.
    pub fn exp_avg(&self) -> &[f32] {
        &self.m
    }

    /// Second moments.
    pub fn exp_avg_sq(&self) -> &[f32] {
        &self.v
    }

    /// Number of parameters this optimiser is sized for.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// Whether it is sized for no parameters.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// Restores saved state (checkpoints). Returns `false`, changing nothing, if the lengths
    /// differ from this optimiser's.
    pub fn restore(&mut self, step: u64, exp_avg: &[f32], exp_avg_sq: &[f32]) -> bool {
        if exp_avg.len() != self.m.len() || exp_avg_sq.len() != self.v.len() {
            return false;
        }
        self.m.copy_from_slice(exp_avg);
        self.v.copy_from_slice(exp_avg_sq);
        self.step = step;
        true
    }

    /// One update of `params` with `grads` (descends: pass `-dQ/dtheta` to ascend `Q`).
    ///
    /// # Panics
    /// If the lengths differ from the optimiser's.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) -> AdamStep {
        assert!(
            params.len() == self.m.len() && grads.len() == self.m.len(),
            "Adam sized for {} parameters got {} parameters and {} gradients",
            self.m.len(),
            params.len(),
            grads.len()
        );
        let grad_norm = l2_norm(grads);
        if !grad_norm.is_finite() {
            return AdamStep {
                grad_norm,
                clipped: false,
                skipped: true,
            };
        }
        let scale = match self.config.max_grad_norm {
            Some(max) if grad_norm > max => Some(max / (grad_norm + 1e-6)),
            _ => None,
        };
        // the clip scale is applied inside the one pass below (x * 1.0 is exact, so an
        // unclipped step is unchanged)
        let s = scale.unwrap_or(1.0);
        self.step += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            ..
        } = self.config;
        let t = self.step as i32;
        let bc1 = 1.0 - f64::from(beta1).powi(t);
        let bc2 = 1.0 - f64::from(beta2).powi(t);
        let step_size = (f64::from(lr) / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        // element-wise, so the SIMD level changes the speed, not the bits
        crate::simd::adam_update(
            crate::simd::SimdLevel::detect(),
            params,
            grads,
            &mut self.m,
            &mut self.v,
            crate::simd::AdamStepConsts {
                scale: s,
                beta1,
                beta2,
                step_size,
                inv_sqrt_bc2,
                eps,
            },
        );
        AdamStep {
            grad_norm,
            clipped: scale.is_some(),
            skipped: false,
        }
    }

    /// [`Adam::step`] on a network with its [`Gradients`].
    pub fn step_network<N: Network + ?Sized>(
        &mut self,
        net: &mut N,
        grads: &Gradients,
    ) -> AdamStep {
        self.step(net.params_mut(), grads.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three steps on two parameters against the formula evaluated in f64 (PyTorch's update).
    #[test]
    fn adam_matches_reference_update() {
        let cfg = AdamConfig::with_lr(0.1);
        let mut adam = Adam::new(cfg, 2);
        let mut p = [1.0f32, -2.0];
        let grads = [[0.5f32, -1.0], [0.25, 2.0], [-1.0, 0.0]];
        let (mut rp, mut rm, mut rv) = ([1.0f64, -2.0], [0.0f64; 2], [0.0f64; 2]);
        for (t, g) in grads.iter().enumerate() {
            let out = adam.step(&mut p, g);
            assert!(!out.skipped && !out.clipped);
            let t = t as i32 + 1;
            for i in 0..2 {
                let gi = f64::from(g[i]);
                rm[i] = 0.9 * rm[i] + 0.1 * gi;
                rv[i] = 0.999 * rv[i] + 0.001 * gi * gi;
                let mh = rm[i] / (1.0 - 0.9f64.powi(t));
                let vh = rv[i] / (1.0 - 0.999f64.powi(t));
                rp[i] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
        }
        for i in 0..2 {
            assert!((f64::from(p[i]) - rp[i]).abs() < 1e-5, "{p:?} vs {rp:?}");
        }
        assert_eq!(adam.step_count(), 3);
    }

    #[test]
    fn clipping_scales_the_gradient_to_the_max_norm() {
        let cfg = AdamConfig {
            max_grad_norm: Some(1.0),
            ..AdamConfig::with_lr(0.1)
        };
        let mut clipped = Adam::new(cfg, 2);
        let mut plain = Adam::new(AdamConfig::with_lr(0.1), 2);
        let (mut a, mut b) = ([0.0f32; 2], [0.0f32; 2]);
        let out = clipped.step(&mut a, &[30.0, 40.0]);
        assert_eq!(out.grad_norm, 50.0);
        assert!(out.clipped);
        plain.step(&mut b, &[0.6, 0.8]);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-6);
        }
        assert!((clipped.exp_avg()[0] - 0.06).abs() < 1e-6);
    }

    #[test]
    fn non_finite_gradients_are_skipped() {
        let mut adam = Adam::new(AdamConfig::with_lr(0.1), 2);
        let mut p = [1.0f32, 2.0];
        let out = adam.step(&mut p, &[f32::NAN, 1.0]);
        assert!(out.skipped);
        assert_eq!(p, [1.0, 2.0]);
        assert_eq!(adam.step_count(), 0);
        assert!(adam.step(&mut p, &[f32::INFINITY, 0.0]).skipped);
        assert!(!adam.restore(3, &[0.0], &[0.0]));
        assert!(adam.restore(3, &[0.5, 0.5], &[1.0, 1.0]));
        assert_eq!(adam.step_count(), 3);
    }
}
