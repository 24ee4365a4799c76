//! [`Mlp`]: a stack of [`Dense`] layers with ReLU between them and a chosen output activation,
//! and [`MlpTape`], the reusable record of one forward pass that backward reads.
//!
//! For sizes `[s_0, s_1, ..., s_L]` and a batch of `B` rows (row-major `[B x s_0]`):
//!
//! ```text
//! h_0 = x                                  [B x s_0]
//! h_l = relu(h_{l-1} W_l^T + b_l)          [B x s_l],  l = 1..L-1,  W_l [s_l x s_{l-1}]
//! y   = out(h_{L-1} W_L^T + b_L)           [B x s_L],  out in {identity, tanh}
//! ```
//!
//! which is PyTorch's `nn.Sequential(Linear(s_0, s_1), ReLU(), ..., Linear(s_{L-1}, s_L)[, Tanh()])`:
//! linear layer `l` (from 0) is module `2 l`, so its tensors are named `{2l}.weight` / `{2l}.bias`.
//!
//! Backward is hand-written: given `dL/dy` it adds `dL/dW_l`, `dL/db_l` into a [`Gradients`] and
//! returns `dL/dx` (or a range of its columns), using the activations kept on the tape. Buffers on
//! the tape are resized in place, so after the first call at a given batch size neither forward
//! nor backward allocates. Backward does not overwrite the forward record, so one tape can be
//! backpropagated several times (the CP does this for late gradients of a cached step).

use std::ops::Range;

use rand::Rng;

use crate::activation::Activation;
use crate::dense::{Dense, Init};
use crate::kernel::Route;
use crate::network::{Gradients, Network, ParamLayout, check_grads};

/// Activations of one forward pass plus backward scratch; reuse it across calls.
#[derive(Debug, Clone, Default)]
pub struct MlpTape {
    batch: usize,
    /// `acts[0]` is the input, `acts[l + 1]` the (post-activation) output of layer `l`.
    acts: Vec<Vec<f32>>,
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    input_grad: Vec<f32>,
}

impl MlpTape {
    /// Rows in the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The input gradient of the last backward pass (empty if none was asked for).
    pub(crate) fn input_grad(&self) -> &[f32] {
        &self.input_grad
    }

    /// Addresses and capacities of every buffer (to check reuse in tests).
    #[cfg(test)]
    pub(crate) fn buffers(&self) -> Vec<(*const f32, usize)> {
        self.acts
            .iter()
            .chain([&self.grad_a, &self.grad_b, &self.input_grad])
            .map(|v| (v.as_ptr(), v.capacity()))
            .collect()
    }
}

/// Layers of an MLP inside some owner's flat parameter vector (shared by every network).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct Stack {
    layers: Vec<Dense>,
    output: Activation,
    /// Which kernels its products take ([`Route::Auto`] unless the owner says otherwise).
    route: Route,
}

impl Stack {
    /// Registers the layers as `{prefix}{2l}.weight` / `{prefix}{2l}.bias`.
    pub(crate) fn register(
        layout: &mut ParamLayout,
        prefix: &str,
        sizes: &[usize],
        output: Activation,
    ) -> Self {
        assert!(
            sizes.len() >= 2,
            "an MLP needs at least an input and an output size"
        );
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(l, w)| Dense::register(layout, &format!("{prefix}{}.", 2 * l), w[0], w[1]))
            .collect();
        Self {
            layers,
            output,
            route: Route::Auto,
        }
    }

    /// Which kernels the products take.
    pub(crate) fn route(&self) -> Route {
        self.route
    }

    /// Routes the products through `route` from now on.
    pub(crate) fn set_route(&mut self, route: Route) {
        self.route = route;
    }

    /// Hidden layers get [`Init::Torch`], the last layer `final_init`; layer by layer, `W` then `b`.
    pub(crate) fn init<R: Rng + ?Sized>(&self, params: &mut [f32], final_init: Init, rng: &mut R) {
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let init = if l == last { final_init } else { Init::Torch };
            layer.init(params, init, rng);
        }
    }

    pub(crate) fn n_in(&self) -> usize {
        self.layers[0].n_in
    }

    pub(crate) fn n_out(&self) -> usize {
        self.layers[self.layers.len() - 1].n_out
    }

    pub(crate) fn sizes(&self) -> Vec<usize> {
        std::iter::once(self.n_in())
            .chain(self.layers.iter().map(|l| l.n_out))
            .collect()
    }

    pub(crate) fn output_activation(&self) -> Activation {
        self.output
    }

    pub(crate) fn layers(&self) -> &[Dense] {
        &self.layers
    }

    /// The output activation of layer `l`.
    pub(crate) fn activation(&self, l: usize) -> Activation {
        if l + 1 == self.layers.len() {
            self.output
        } else {
            Activation::Relu
        }
    }

    /// Sizes the tape for `batch` rows and returns the input buffer `[batch x n_in]` to fill.
    pub(crate) fn input<'t>(&self, tape: &'t mut MlpTape, batch: usize) -> &'t mut [f32] {
        tape.batch = batch;
        tape.acts.resize_with(self.layers.len() + 1, Vec::new);
        tape.acts[0].resize(batch * self.n_in(), 0.0);
        &mut tape.acts[0]
    }

    /// Sizes every activation of the tape for `batch` rows and returns them all (`[0]` the input,
    /// `[l + 1]` layer `l`'s output), for an owner that fills them itself.
    pub(crate) fn acts_mut<'t>(&self, tape: &'t mut MlpTape, batch: usize) -> &'t mut [Vec<f32>] {
        tape.batch = batch;
        tape.acts.resize_with(self.layers.len() + 1, Vec::new);
        for (l, act) in tape.acts.iter_mut().enumerate() {
            let width = if l == 0 {
                self.n_in()
            } else {
                self.layers[l - 1].n_out
            };
            act.resize(batch * width, 0.0);
        }
        &mut tape.acts
    }

    /// Runs the layers on the tape's input; returns the output `[batch x n_out]`.
    pub(crate) fn run<'t>(&self, params: &[f32], tape: &'t mut MlpTape) -> &'t [f32] {
        self.run_with_first(params, tape, |layer, x, batch, y| {
            layer.forward(self.route, params, x, batch, y);
        })
    }

    /// [`Self::run`] with the first layer's pre-activation `x W_0^T + b_0` written by
    /// `first(layer_0, x, batch, y)` instead, for an owner that knows a cheaper way to the same
    /// product (the set policy's pooled columns). The tape records the same activations.
    pub(crate) fn run_with_first<'t>(
        &self,
        params: &[f32],
        tape: &'t mut MlpTape,
        first: impl FnOnce(&Dense, &[f32], usize, &mut [f32]),
    ) -> &'t [f32] {
        let batch = tape.batch;
        let mut first = Some(first);
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = tape.acts.split_at_mut(l + 1);
            let y = &mut after[0];
            y.resize(batch * layer.n_out, 0.0);
            match first.take() {
                Some(f) => f(layer, &before[l], batch, y),
                None => layer.forward(self.route, params, &before[l], batch, y),
            }
            self.activation(l).apply(y);
        }
        &tape.acts[self.layers.len()]
    }

    pub(crate) fn forward<'t>(
        &self,
        params: &[f32],
        x: &[f32],
        batch: usize,
        tape: &'t mut MlpTape,
    ) -> &'t [f32] {
        assert_eq!(
            x.len(),
            batch * self.n_in(),
            "MLP input must be [batch x {}]",
            self.n_in()
        );
        self.input(tape, batch).copy_from_slice(x);
        self.run(params, tape)
    }

    /// Backpropagates `dy` `[batch x n_out]`; adds parameter gradients into `grads` (a
    /// whole-owner buffer) if given; returns `dL/dx[:, cols]` `[batch x cols.len()]` if asked
    /// (empty otherwise).
    pub(crate) fn backward<'t>(
        &self,
        params: &[f32],
        tape: &'t mut MlpTape,
        dy: &[f32],
        grads: Option<&mut [f32]>,
        input_cols: Option<Range<usize>>,
    ) -> &'t [f32] {
        self.backward_with(params, tape, dy, grads, input_cols, 0.0)
    }

    /// [`Self::backward`] of the loss plus `preact_l2 * mean(z^2)` over the output layer's
    /// pre-activations `z` (`[batch x n_out]`), the regulariser that keeps a tanh head out of
    /// saturation, where its gradient would vanish. `preact_l2 = 0` is plain backward.
    pub(crate) fn backward_with<'t>(
        &self,
        params: &[f32],
        tape: &'t mut MlpTape,
        dy: &[f32],
        mut grads: Option<&mut [f32]>,
        input_cols: Option<Range<usize>>,
        preact_l2: f32,
    ) -> &'t [f32] {
        let batch = tape.batch;
        assert_eq!(
            tape.acts.len(),
            self.layers.len() + 1,
            "MLP backward needs a forward pass of this network on the tape"
        );
        assert_eq!(
            dy.len(),
            batch * self.n_out(),
            "dL/dy must be [batch x {}]",
            self.n_out()
        );
        let MlpTape {
            acts,
            grad_a,
            grad_b,
            input_grad,
            ..
        } = tape;
        grad_a.clear();
        grad_a.extend_from_slice(dy);
        input_grad.clear();
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate().rev() {
            self.activation(l).backward(&acts[l + 1], grad_a);
            if l == last && preact_l2 != 0.0 {
                let scale = 2.0 * preact_l2 / grad_a.len().max(1) as f32;
                for (g, &y) in grad_a.iter_mut().zip(&acts[l + 1]) {
                    *g += scale * self.output.pre_activation(y);
                }
            }
            if let Some(g) = grads.as_deref_mut() {
                layer.backward_params(self.route, &acts[l], grad_a, batch, g);
            }
            if l > 0 {
                grad_b.resize(batch * layer.n_in, 0.0);
                layer.backward_input(self.route, params, grad_a, batch, 0..layer.n_in, grad_b);
                std::mem::swap(grad_a, grad_b);
            } else if let Some(cols) = input_cols.clone() {
                input_grad.resize(batch * cols.len(), 0.0);
                layer.backward_input(self.route, params, grad_a, batch, cols, input_grad);
            }
        }
        input_grad
    }
}

/// A multi-layer perceptron that owns its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    stack: Stack,
    layout: ParamLayout,
    params: Vec<f32>,
}

impl Mlp {
    /// An MLP with layer sizes `sizes` (input first, output last), ReLU between layers and
    /// `output` after the last; hidden layers use [`Init::Torch`], the last `final_init`.
    ///
    /// # Panics
    /// If `sizes` has fewer than two entries or a zero.
    pub fn new<R: Rng + ?Sized>(
        sizes: &[usize],
        output: Activation,
        final_init: Init,
        rng: &mut R,
    ) -> Self {
        let mut layout = ParamLayout::new();
        let stack = Stack::register(&mut layout, "", sizes, output);
        let mut params = vec![0.0; layout.len()];
        stack.init(&mut params, final_init, rng);
        Self {
            stack,
            layout,
            params,
        }
    }

    /// Layer sizes, input first.
    pub fn sizes(&self) -> Vec<usize> {
        self.stack.sizes()
    }

    /// Input width.
    pub fn n_in(&self) -> usize {
        self.stack.n_in()
    }

    /// Output width.
    pub fn n_out(&self) -> usize {
        self.stack.n_out()
    }

    /// The activation after the last layer.
    pub fn output_activation(&self) -> Activation {
        self.stack.output_activation()
    }

    /// `y [batch x n_out]` for `x [batch x n_in]`; the activations stay on `tape`.
    pub fn forward<'t>(&self, x: &[f32], batch: usize, tape: &'t mut MlpTape) -> &'t [f32] {
        self.stack.forward(&self.params, x, batch, tape)
    }

    /// Backpropagates `dy [batch x n_out]` through the pass on `tape`: adds `dL/dtheta` into
    /// `grads` if given and returns `dL/dx [batch x n_in]` if `input_grad` (else an empty slice).
    pub fn backward<'t>(
        &self,
        tape: &'t mut MlpTape,
        dy: &[f32],
        grads: Option<&mut Gradients>,
        input_grad: bool,
    ) -> &'t [f32] {
        let grads = grads.map(|g| {
            check_grads(&self.layout, g);
            g.as_mut_slice()
        });
        let cols = input_grad.then(|| 0..self.n_in());
        self.stack.backward(&self.params, tape, dy, grads, cols)
    }

    pub(crate) fn stack(&self) -> &Stack {
        &self.stack
    }
}

impl Network for Mlp {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_input_grad, check_param_grad, dot, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn names_follow_torch_sequential() {
        let mlp = Mlp::new(
            &[4, 8, 8, 2],
            Activation::Tanh,
            Init::Torch,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        let names: Vec<_> = mlp
            .layout()
            .tensors()
            .iter()
            .map(|t| t.name.as_str())
            .collect();
        assert_eq!(
            names,
            [
                "0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias"
            ]
        );
        assert_eq!(mlp.layout().tensors()[0].shape, vec![8, 4]);
        assert_eq!(mlp.sizes(), vec![4, 8, 8, 2]);
    }

    /// Parameter and input gradients of small MLPs (both output activations; small and gemm
    /// batches) against central differences.
    #[test]
    fn mlp_gradients_match_finite_differences() {
        for (output, batch) in [(Activation::Tanh, 3), (Activation::Identity, 8)] {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut mlp = Mlp::new(&[6, 7, 8, 3], output, Init::Torch, &mut rng);
            let x = random_vec(&mut rng, batch * 6, 1.0);
            let c = random_vec(&mut rng, batch * 3, 1.0);
            let mut tape = MlpTape::default();
            let loss = |m: &Mlp, x: &[f32]| dot(&c, m.forward(x, batch, &mut MlpTape::default()));
            mlp.forward(&x, batch, &mut tape);
            let mut g = mlp.zero_gradients();
            let dx = mlp.backward(&mut tape, &c, Some(&mut g), true).to_vec();
            check_param_grad(g.as_slice(), &mut mlp, |m| loss(m, &x), "mlp params");
            check_input_grad(&dx, &x, |x| loss(&mlp, x), "mlp input");
        }
    }

    /// After one forward/backward at a batch size, further calls at that size or smaller
    /// reuse every buffer (no allocation).
    #[test]
    fn tape_buffers_are_reused_after_warm_up() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mlp = Mlp::new(&[6, 16, 16, 3], Activation::Tanh, Init::Torch, &mut rng);
        let x = random_vec(&mut rng, 8 * 6, 1.0);
        let dy = random_vec(&mut rng, 8 * 3, 1.0);
        let mut tape = MlpTape::default();
        let mut g = mlp.zero_gradients();
        mlp.forward(&x, 8, &mut tape);
        mlp.backward(&mut tape, &dy, Some(&mut g), true);
        let warm = tape.buffers();
        for batch in [8, 3, 1, 8] {
            mlp.forward(&x[..batch * 6], batch, &mut tape);
            mlp.backward(&mut tape, &dy[..batch * 3], Some(&mut g), true);
            assert_eq!(tape.buffers(), warm, "batch {batch} reallocated");
        }
    }

    #[test]
    fn backward_accumulates_and_tape_can_be_reused() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mlp = Mlp::new(&[3, 5, 2], Activation::Identity, Init::Torch, &mut rng);
        let x = random_vec(&mut rng, 6, 1.0);
        let dy = random_vec(&mut rng, 4, 1.0);
        let mut tape = MlpTape::default();
        let y = mlp.forward(&x, 2, &mut tape).to_vec();
        let mut once = mlp.zero_gradients();
        mlp.backward(&mut tape, &dy, Some(&mut once), false);
        let mut twice = mlp.zero_gradients();
        mlp.backward(&mut tape, &dy, Some(&mut twice), false);
        mlp.backward(&mut tape, &dy, Some(&mut twice), false);
        once.scale(2.0);
        assert_eq!(once, twice);
        assert_eq!(tape.acts[2], y);
    }
}
