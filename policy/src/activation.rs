//! Element-wise activations and the row-wise softmax, forward and backward.
//!
//! Backward passes are written in terms of the activation's *output* `y = f(z)`, which is what
//! the tapes keep: `relu'(z) = [y > 0]`, `tanh'(z) = 1 - y^2`, `identity'(z) = 1`. At `z = 0`
//! ReLU's derivative is taken as 0, as PyTorch does.

use serde::{Deserialize, Serialize};

/// An element-wise activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `f(z) = z`.
    Identity,
    /// `f(z) = max(z, 0)`.
    Relu,
    /// `f(z) = tanh(z)`, range `(-1, 1)`.
    Tanh,
}

impl Activation {
    /// Applies the activation in place.
    pub fn apply(self, x: &mut [f32]) {
        match self {
            Self::Identity => {}
            Self::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
            Self::Tanh => x.iter_mut().for_each(|v| *v = v.tanh()),
        }
    }

    /// The pre-activation `z` of an output `y = f(z)`: `atanh` for tanh (with `|y|` held below
    /// 1 so a saturated output maps to a large finite `z`, about 9), `y` otherwise (ReLU's
    /// negative inputs are not recoverable and read as 0).
    pub fn pre_activation(self, y: f32) -> f32 {
        match self {
            Self::Identity | Self::Relu => y,
            Self::Tanh => {
                let y = y.clamp(-1.0 + f32::EPSILON, 1.0 - f32::EPSILON);
                0.5 * ((1.0 + y) / (1.0 - y)).ln()
            }
        }
    }

    /// Turns `dL/dy` into `dL/dz` in place, given the outputs `y = f(z)`.
    pub fn backward(self, y: &[f32], grad: &mut [f32]) {
        debug_assert_eq!(y.len(), grad.len());
        match self {
            Self::Identity => {}
            Self::Relu => grad.iter_mut().zip(y).for_each(|(g, &y)| {
                if y <= 0.0 {
                    *g = 0.0;
                }
            }),
            Self::Tanh => grad.iter_mut().zip(y).for_each(|(g, &y)| *g *= 1.0 - y * y),
        }
    }

    /// The PyTorch module that follows a `Linear` for this activation (`None` for identity).
    pub fn torch_module(self) -> Option<&'static str> {
        match self {
            Self::Identity => None,
            Self::Relu => Some("torch.nn.ReLU"),
            Self::Tanh => Some("torch.nn.Tanh"),
        }
    }
}

/// Row-wise softmax: `y[r, :] = exp(x[r, :] - max) / sum(exp(x[r, :] - max))` over rows of `n`.
pub fn softmax_rows(x: &[f32], n: usize, y: &mut [f32]) {
    assert_eq!(x.len(), y.len(), "softmax: input and output lengths differ");
    if n == 0 {
        return;
    }
    for (xr, yr) in x.chunks_exact(n).zip(y.chunks_exact_mut(n)) {
        let max = xr.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0f64;
        for (yv, &xv) in yr.iter_mut().zip(xr) {
            *yv = (xv - max).exp();
            sum += f64::from(*yv);
        }
        let inv = (1.0 / sum) as f32;
        yr.iter_mut().for_each(|v| *v *= inv);
    }
}

/// Softmax backward over rows of `n`: `dx = y * (dy - sum(dy * y))`, given the outputs `y`.
pub fn softmax_backward_rows(y: &[f32], dy: &[f32], n: usize, dx: &mut [f32]) {
    assert!(
        y.len() == dy.len() && y.len() == dx.len(),
        "softmax backward: lengths differ"
    );
    if n == 0 {
        return;
    }
    for ((yr, gr), dr) in y
        .chunks_exact(n)
        .zip(dy.chunks_exact(n))
        .zip(dx.chunks_exact_mut(n))
    {
        let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
        for ((d, &yv), &g) in dr.iter_mut().zip(yr).zip(gr) {
            *d = yv * (g - dot);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::check_input_grad;

    #[test]
    fn activations_match_their_definitions() {
        let mut x = [-2.0f32, -0.0, 0.5, 3.0];
        Activation::Relu.apply(&mut x);
        assert_eq!(x, [0.0, 0.0, 0.5, 3.0]);
        let mut t = [0.3f32];
        Activation::Tanh.apply(&mut t);
        assert_eq!(t[0], 0.3f32.tanh());
        assert_eq!(Activation::Identity.torch_module(), None);
    }

    #[test]
    fn activation_backward_matches_finite_differences() {
        let z = [-1.3f32, -0.2, 0.1, 0.7, 2.0];
        let c = [0.5f32, -1.0, 0.25, 2.0, -0.75];
        for act in [Activation::Identity, Activation::Relu, Activation::Tanh] {
            let loss = |z: &[f32]| {
                let mut y = z.to_vec();
                act.apply(&mut y);
                y.iter().zip(&c).map(|(a, b)| f64::from(a * b)).sum::<f64>()
            };
            let mut y = z.to_vec();
            act.apply(&mut y);
            let mut g = c.to_vec();
            act.backward(&y, &mut g);
            check_input_grad(&g, &z, loss, &format!("{act:?}"));
        }
    }

    #[test]
    fn softmax_rows_sum_to_one_and_backward_matches_finite_differences() {
        let x = [0.1f32, -0.4, 2.0, 0.0, 30.0, 29.0];
        let mut y = [0.0f32; 6];
        softmax_rows(&x, 3, &mut y);
        for r in y.chunks(3) {
            assert!((r.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
        let c = [1.0f32, -2.0, 0.5, 0.3, -0.7, 1.1];
        let loss = |x: &[f32]| {
            let mut y = [0.0f32; 6];
            softmax_rows(x, 3, &mut y);
            y.iter().zip(&c).map(|(a, b)| f64::from(a * b)).sum::<f64>()
        };
        let mut dx = [0.0f32; 6];
        softmax_backward_rows(&y, &c, 3, &mut dx);
        check_input_grad(&dx, &x, loss, "softmax");
    }
}
