//! Networks and their numerical core for the HMAAC learners and the paper's two baselines (MAAC
//! and REINFORCE): MLPs with hand-written, finite-difference-checked backpropagation, the
//! paper's actor, critic and high-level policy, a diagonal Gaussian head, Adam, soft target
//! updates, OU noise, a seeded replay buffer, a Gumbel-softmax head, and safetensors
//! checkpoints. Pure: no I/O apart from checkpoint files, no clock, and every random
//! draw comes from a seeded RNG the caller passes in.
//!
//! # Layout
//!
//! - [`network`]: flat parameter vectors: [`ParamLayout`] (PyTorch tensor names and shapes),
//!   the [`Network`] trait, [`Gradients`].
//! - [`dense`]: [`Dense`], one `y = x W^T + b` layer inside a flat vector, and [`Init`].
//! - [`activation`]: [`Activation`] (identity, ReLU, tanh) and the row softmax.
//! - [`mlp`]: [`Mlp`] and [`MlpTape`], the forward record backward reads.
//! - [`actor`]: [`Actor`] `mu_i(o_i, a_c)`; [`frozen`]: [`FrozenActor`], its batch-1 inference copy.
//! - [`critic`]: [`Critic`] `Q_i(o_i, a)` (own action, or all UAVs' for MAAC);
//!   [`coordination`]: [`coord_gradient`], the `dQ_i/da_c` a UAV uploads (eq. 5).
//! - [`high_level`]: [`HighLevelPolicy`] `mu_h(o_1..o_N)`, [`FlatPolicy`] and [`SetPolicy`].
//! - [`set_rows`]: [`SetRows`], the set policy's per-UAV half kept per slot, so the CP encodes
//!   each observation as it arrives and the decision step only pools and runs the head.
//! - [`gumbel`]: [`GumbelSoftmax`] for the discrete-action variant; [`discrete`]: what its
//!   moves mean as continuous actions ([`discrete::move_action`], [`ActorHead::to_action`]).
//! - [`gaussian`]: [`LogStd`] (learned log standard deviations, a one-tensor network) and the
//!   Gaussian log-density with its gradients, for REINFORCE.
//! - [`adam`]: [`Adam`]; [`target`]: [`soft_update`]; [`noise`]: [`OuNoise`];
//!   [`replay`]: [`ReplayBuffer`] and its named [`Batch`]; [`random`]: the seeded draws.
//! - [`learner`]: the HMAAC learners, [`UavLearner`] (eqs. 2, 6-7 and the UAV half of eq. 5)
//!   and [`CpLearner`] (`mu_h` with a bounded tape window, the CP half of eq. 5), and the
//!   baselines [`MaacLearner`] (critic over the team action received over the lossy link,
//!   lost entries filled by [`PeerActions`]; an isolated UAV skips the step) and [`ReinforceLearner`] (Gaussian policy, Monte-Carlo returns,
//!   value baseline).
//! - [`step_protocol`]: the HMAAC step's rules every process shares: [`StepKey`], the newest
//!   value per sender ([`step_protocol::Newest`]: the newest `a_c` a UAV holds), the transition
//!   waiting for `a_c'` ([`step_protocol::PendingTransition`]) and the CP's latest observation
//!   of each UAV ([`step_protocol::ObservationTable`]).
//! - [`config`]: [`RawNetConfig`] -> [`NetConfig`] (sizes, rates, noise, replay, heads) and the
//!   `build_*` constructors.
//! - [`checkpoint`]: [`checkpoint::save`] / [`checkpoint::load`] of weights and Adam state;
//!   [`checkpoint::run`]: the names of a run's networks (`agents.{i}.{role}`), which every
//!   learner's `checkpoint_entries` / `checkpoint_load_entries` use.
//! - [`bench`](mod@bench): [`ActorForwardBench`], the workload `lab bench --only actor` times.
//! - `kernel` and [`simd`]: the matrix products, routed by size (below).
//! - `gradcheck` (tests only): central finite differences and the closeness check every
//!   gradient test uses.
//!
//! Data flows one way: a learner builds networks from [`NetConfig`], runs `forward` with a tape,
//! computes `dL/d(output)` itself (TD error, `-dQ/da`, uploaded `dQ/da_c`, `-A_t dlog pi/dmu`), runs `backward` into
//! [`Gradients`], and steps [`Adam`]; targets follow with [`soft_update`].
//!
//! # Conventions
//!
//! Every buffer is row-major `[batch x features]` `f32`; a layer is `y = x W^T + b` with
//! `W [out x in]`, so parameter names and shapes are PyTorch's (`0.weight` `[out, in]`), and a
//! checkpoint loads into the `nn.Sequential`/`nn.Module` written in each network's docs.
//! `backward` *adds* into [`Gradients`] (zero it per minibatch) and returns input gradients only
//! when asked. Tapes grow on first use and are reused: after warm-up at a batch size no forward
//! or backward allocates. Wrong buffer lengths are programming errors and panic with a message;
//! file contents and config values never panic (typed errors instead).
//!
//! # Eq. 5 in code
//!
//! On UAV `i`: `a = actor.forward(o, a_c)`, `q = critic.forward(o, a)`; then
//! [`Critic::action_gradient`] is `dQ/da` and `actor.backward(dQ/da, None, ActorWrt::Coord).coord`
//! is `g_i = dQ_i/da_c`, the upload ([`coord_gradient`] does both). On the CP:
//! `high_level.backward(tape_of_that_step, -g (per UAV rows), grads)`, then Adam. Both halves
//! are checked against finite differences in the tests.
//!
//! # Matrix kernels
//!
//! The measurements behind this choice are in `docs/benchmarks.md` ("The matrix kernels").
//!
//! A product of more than 24 rows whose every dimension exceeds [`GEMM_THRESHOLD`] (5)
//! goes to nalgebra's `gemm`, which calls `matrixmultiply` (packed, register-blocked,
//! AVX-512/AVX2 chosen at run time): 6-9x faster than loops at minibatch 128. Smaller products
//! (batch 1-24, where packing the weights on every call costs more than it saves; the 3-wide
//! action layer, the scalar value layer) use hand-written loops ([`simd`]), compiled for
//! AVX2+FMA and AVX-512 as well as the baseline and chosen at run time; the only `unsafe` in the
//! crate is that dispatch (calling a `#[target_feature]` function after `is_x86_feature_detected!`).
//! [`FrozenActor`] (weights packed in panels of outputs) is the onboard inference path; [`Actor::forward`] at
//! batch 1 serves training. No other BLAS or C dependency.

pub mod activation;
pub mod actor;
pub mod adam;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod coordination;
pub mod critic;
pub mod dense;
pub mod discrete;
pub mod frozen;
pub mod gaussian;
pub mod gumbel;
pub mod high_level;
mod kernel;
pub mod learner;
pub mod mlp;
pub mod network;
pub mod noise;
pub mod random;
pub mod replay;
pub mod set_rows;
pub mod simd;
pub mod step_protocol;
pub mod target;

#[cfg(test)]
mod gradcheck;

pub use activation::Activation;
pub use actor::{Actor, ActorDims, ActorInputGrads, ActorTape, ActorWrt};
pub use adam::{Adam, AdamConfig, AdamStep};
pub use bench::ActorForwardBench;
pub use checkpoint::{CheckpointError, CheckpointMeta, LoadEntry, Manifest, SaveEntry};
pub use config::{ActorHead, ActorHeadKind, NetConfig, RawNetConfig};
pub use coordination::coord_gradient;
pub use critic::{Critic, CriticInputGrads, CriticSizes, CriticTape, CriticWrt};
pub use dense::{Dense, Init};
pub use frozen::FrozenActor;
pub use gaussian::LogStd;
pub use gumbel::{GumbelSoftmax, GumbelTape};
pub use high_level::{
    FlatPolicy, HighLevelPolicy, HighLevelTape, HighLevelVariant, SetPolicy, SetTape,
};
pub use kernel::GEMM_THRESHOLD;
pub use kernel::Route;
pub use learner::{
    CpLearner, MaacLearner, MaacStep, MaacTransition, PeerActions, ReinforceLearner,
    ReinforceStats, StepKey, UavLearner, UpdateStats, complete_joint,
};
pub use mlp::{Mlp, MlpTape};
pub use network::{Gradients, Network, ParamLayout, TensorSpec};
pub use noise::{OuConfig, OuNoise};
pub use replay::{Batch, ReplayBuffer, Transition, TransitionDims};
pub use set_rows::SetRows;
pub use simd::SimdLevel;
pub use target::{hard_update, soft_update};
