//! [`Dense`]: one fully connected layer, `y = x W^T + b` (candle/PyTorch `Linear`).
//!
//! Shapes, row-major: `x [batch x in]`, `W [out x in]`, `b [out]`, `y [batch x out]`.
//! Backward, given `dL/dy`:
//! - `dL/dx = dL/dy W` `[batch x in]` (optionally only a range of input columns),
//! - `dL/dW += (dL/dy)^T x` `[out x in]`, `dL/db += sum over rows of dL/dy` `[out]`.
//!
//! A `Dense` does not own its numbers: it is the shape plus the offset of its weight (and, right
//! after it, its bias) inside the owning network's flat parameter vector; gradients use the same
//! offsets in a [`crate::Gradients`] buffer.

use std::ops::Range;

use rand::Rng;

use crate::kernel::{self, Route};
use crate::network::ParamLayout;
use crate::random;

/// How a layer's weights and bias are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// PyTorch's `nn.Linear` default: `W, b ~ U(-1/sqrt(in), 1/sqrt(in))`.
    Torch,
    /// `W, b ~ U(-limit, limit)`; DDPG uses `limit = 3e-3` on the final layers so initial
    /// actions are near 0 and initial Q-values near 0.
    Uniform(f32),
}

/// One fully connected layer inside a flat parameter vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Dense {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// Offset of `W` in the parameter vector; `b` follows at `offset + n_out * n_in`.
    pub offset: usize,
}

impl Dense {
    /// Registers `{prefix}weight` `[out, in]` and `{prefix}bias` `[out]` in `layout`.
    pub fn register(layout: &mut ParamLayout, prefix: &str, n_in: usize, n_out: usize) -> Self {
        assert!(n_in > 0 && n_out > 0, "a dense layer needs non-zero widths");
        let offset = layout.push(format!("{prefix}weight"), &[n_out, n_in]);
        layout.push(format!("{prefix}bias"), &[n_out]);
        Self {
            n_in,
            n_out,
            offset,
        }
    }

    /// Number of parameters (`out * in + out`).
    pub const fn param_len(&self) -> usize {
        self.n_out * self.n_in + self.n_out
    }

    fn weight_range(&self) -> Range<usize> {
        self.offset..self.offset + self.n_out * self.n_in
    }

    fn bias_range(&self) -> Range<usize> {
        let start = self.offset + self.n_out * self.n_in;
        start..start + self.n_out
    }

    /// `W`, `[out x in]` row-major.
    pub fn weight<'a>(&self, params: &'a [f32]) -> &'a [f32] {
        &params[self.weight_range()]
    }

    /// `b`, `[out]`.
    pub fn bias<'a>(&self, params: &'a [f32]) -> &'a [f32] {
        &params[self.bias_range()]
    }

    /// Draws `W` (row-major) then `b` from `rng`.
    pub fn init<R: Rng + ?Sized>(&self, params: &mut [f32], init: Init, rng: &mut R) {
        let limit = match init {
            Init::Torch => 1.0 / (self.n_in as f32).sqrt(),
            Init::Uniform(limit) => limit,
        };
        let range = self.offset..self.offset + self.param_len();
        for p in &mut params[range] {
            *p = random::uniform(rng, -limit, limit);
        }
    }

    /// `y = x W^T + b` for `batch` rows, the products routed by `route`.
    pub fn forward(&self, route: Route, params: &[f32], x: &[f32], batch: usize, y: &mut [f32]) {
        kernel::linear_forward(
            route,
            x,
            self.weight(params),
            self.bias(params),
            batch,
            self.n_in,
            self.n_out,
            y,
        );
    }

    /// `y += x W[:, cols]^T` for `batch` rows of `x [batch x cols.len()]`: the layer's product
    /// with some of its inputs (no bias).
    pub fn forward_cols(
        &self,
        route: Route,
        params: &[f32],
        x: &[f32],
        batch: usize,
        cols: Range<usize>,
        y: &mut [f32],
    ) {
        kernel::linear_accumulate_cols(
            route,
            x,
            self.weight(params),
            batch,
            self.n_in,
            self.n_out,
            cols,
            y,
        );
    }

    /// Adds `dL/dW` and `dL/db` for this layer into `grads` (a whole-network gradient buffer).
    pub fn backward_params(
        &self,
        route: Route,
        x: &[f32],
        dy: &[f32],
        batch: usize,
        grads: &mut [f32],
    ) {
        let (w, b) =
            grads[self.offset..self.offset + self.param_len()].split_at_mut(self.n_out * self.n_in);
        kernel::linear_backward_params(route, x, dy, batch, self.n_in, self.n_out, w, b);
    }

    /// Writes `dL/dx[:, cols] = dL/dy W[:, cols]` into `dx` `[batch x cols.len()]`.
    pub fn backward_input(
        &self,
        route: Route,
        params: &[f32],
        dy: &[f32],
        batch: usize,
        cols: Range<usize>,
        dx: &mut [f32],
    ) {
        kernel::linear_backward_input(
            route,
            dy,
            self.weight(params),
            batch,
            self.n_in,
            self.n_out,
            cols,
            dx,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_input_grad, dot, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn init_draws_within_limits_and_is_seeded() {
        let mut layout = ParamLayout::new();
        let d = Dense::register(&mut layout, "0.", 16, 4);
        assert_eq!(layout.tensors()[0].shape, vec![4, 16]);
        let mut a = vec![0.0; layout.len()];
        let mut b = vec![0.0; layout.len()];
        d.init(&mut a, Init::Torch, &mut ChaCha8Rng::seed_from_u64(1));
        d.init(&mut b, Init::Torch, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(a, b);
        assert!(a.iter().all(|v| v.abs() <= 0.25));
        assert!(a.iter().any(|v| v.abs() > 0.1));
        d.init(
            &mut a,
            Init::Uniform(3e-3),
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        assert!(a.iter().all(|v| v.abs() <= 3e-3));
    }

    /// Dense backward (params and inputs) against central differences, on both kernel routes.
    #[test]
    fn dense_gradients_match_finite_differences() {
        for &(batch, n_in, n_out) in &[(3, 5, 4), (7, 8, 6)] {
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            let mut layout = ParamLayout::new();
            let d = Dense::register(&mut layout, "0.", n_in, n_out);
            let mut p = vec![0.0; layout.len()];
            d.init(&mut p, Init::Torch, &mut rng);
            let x = random_vec(&mut rng, batch * n_in, 1.0);
            let c = random_vec(&mut rng, batch * n_out, 1.0);
            let loss = |p: &[f32], x: &[f32]| {
                let mut y = vec![0.0; batch * n_out];
                d.forward(Route::Auto, p, x, batch, &mut y);
                dot(&c, &y)
            };
            let mut g = vec![0.0; layout.len()];
            d.backward_params(Route::Auto, &x, &c, batch, &mut g);
            check_input_grad(&g, &p, |p| loss(p, &x), "dense params");
            let mut dx = vec![0.0; batch * n_in];
            d.backward_input(Route::Auto, &p, &c, batch, 0..n_in, &mut dx);
            check_input_grad(&dx, &x, |x| loss(&p, x), "dense input");
        }
    }
}
