//! [`FrozenActor`]: an inference-only snapshot of an [`Actor`] for batch-1 decisions onboard.
//!
//! Same maths as [`Actor::forward`] at batch 1 (`a = mu(o, a_c)`), but every layer's weights are
//! stored in panels of 64 outputs, each panel `[n_in x 64]` contiguous ([`simd::pack_panels`]):
//! each layer is an axpy over input rows with a panel's outputs in registers (see
//! [`crate::simd`]), reading its weights as one forward stream. At the default sizes the
//! weights (692 KB) do not fit in a 512 KiB L2, so a call streams them from L3; packed panels
//! took the batch-1 forward from about 15.8 to 11 us here against the plain transposed layout
//! (`lab bench --only policy`). Successive calls visit each layer's panels in alternating
//! order (which changes no output bit: each output sums its inputs in the same order), so part
//! of what the last call read is still in L2 when the next begins. A snapshot does not follow
//! later training updates: take a new one with [`Actor::freeze`] (onboard swaps snapshots
//! after fine-tuning).

use crate::activation::Activation;
use crate::actor::{Actor, ActorDims};
use crate::network::Network;
use crate::simd::{self, SimdLevel};

#[derive(Debug, Clone, PartialEq)]
struct FrozenLayer {
    n_in: usize,
    n_out: usize,
    /// `W` in panels of outputs ([`simd::pack_panels`]).
    packed: Vec<f32>,
    bias: Vec<f32>,
}

/// An actor for batch-1 inference (weights in panels, own scratch buffers).
#[derive(Debug, Clone, PartialEq)]
pub struct FrozenActor {
    dims: ActorDims,
    layers: Vec<FrozenLayer>,
    output: Activation,
    level: SimdLevel,
    buf_a: Vec<f32>,
    buf_b: Vec<f32>,
    /// The panel order of the next call (alternates).
    backward: bool,
}

impl FrozenActor {
    pub(crate) fn new(actor: &Actor) -> Self {
        let params = actor.params();
        let stack = actor.mlp().stack();
        let layers: Vec<FrozenLayer> = stack
            .layers()
            .iter()
            .map(|d| FrozenLayer {
                n_in: d.n_in,
                n_out: d.n_out,
                packed: simd::pack_panels(d.weight(params), d.n_in, d.n_out),
                bias: d.bias(params).to_vec(),
            })
            .collect();
        let widest = layers
            .iter()
            .map(|l| l.n_in.max(l.n_out))
            .max()
            .unwrap_or(0);
        Self {
            dims: actor.dims(),
            layers,
            output: stack.output_activation(),
            level: SimdLevel::detect(),
            buf_a: vec![0.0; widest],
            buf_b: vec![0.0; widest],
            backward: false,
        }
    }

    /// The sizes.
    pub fn dims(&self) -> ActorDims {
        self.dims
    }

    /// The SIMD level the kernels run at (detected on this CPU).
    pub fn simd_level(&self) -> SimdLevel {
        self.level
    }

    /// Runs at a lower SIMD level (for comparisons; never above what the CPU supports).
    pub fn with_simd_level(mut self, level: SimdLevel) -> Self {
        self.level = level.min(SimdLevel::detect());
        self
    }

    /// `a = mu(o, a_c)` for one UAV: `obs [obs_dim]`, `coord [coord_dim]` -> `[action_dim]`.
    /// Does not allocate.
    ///
    /// # Panics
    /// If a length does not match the actor's dims.
    pub fn act(&mut self, obs: &[f32], coord: &[f32]) -> &[f32] {
        let ActorDims {
            obs: no, coord: nc, ..
        } = self.dims;
        assert!(
            obs.len() == no && coord.len() == nc,
            "frozen actor input lengths"
        );
        let Self {
            layers,
            output,
            level,
            buf_a,
            buf_b,
            backward,
            ..
        } = self;
        *backward = !*backward;
        buf_a[..no].copy_from_slice(obs);
        buf_a[no..no + nc].copy_from_slice(coord);
        let last = layers.len() - 1;
        for (l, layer) in layers.iter().enumerate() {
            let y = &mut buf_b[..layer.n_out];
            simd::forward_panels(
                *level,
                &buf_a[..layer.n_in],
                &layer.packed,
                &layer.bias,
                layer.n_in,
                layer.n_out,
                *backward,
                y,
            );
            if l == last { *output } else { Activation::Relu }.apply(y);
            std::mem::swap(buf_a, buf_b);
        }
        &buf_a[..layers[last].n_out]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actor::ActorTape;
    use crate::dense::Init;
    use crate::gradcheck::random_vec;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn frozen_actor_matches_training_forward_at_every_level() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let dims = ActorDims {
            obs: 151,
            coord: 8,
            action: 3,
        };
        let actor = Actor::new(
            dims,
            &[256, 256, 256],
            Activation::Tanh,
            Init::Torch,
            &mut rng,
        );
        let obs = random_vec(&mut rng, 151, 1.0);
        let coord = random_vec(&mut rng, 8, 1.0);
        let want = actor
            .forward(&obs, &coord, 1, &mut ActorTape::default())
            .to_vec();
        for level in [SimdLevel::Portable, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
            let mut frozen = actor.freeze().with_simd_level(level);
            let got = frozen.act(&obs, &coord).to_vec();
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() < 1e-5, "{level:?}: {a} vs {b}");
            }
            assert_eq!(frozen.act(&obs, &coord), &got[..], "repeatable");
        }
    }
}
