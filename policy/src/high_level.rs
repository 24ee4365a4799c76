//! [`HighLevelPolicy`]: the CP's coordination policy `a_c = mu_h(o_1, ..., o_N)`, `k` values
//! per UAV in `(-1, 1)`, in two variants.
//!
//! Input is `obs [B x N x obs_dim]` (row-major: batch, then UAV, then feature), output
//! `a_c [B x N x k]`.
//!
//! **Flat** ([`FlatPolicy`], the paper): one MLP over the concatenated observations of a fixed N,
//!
//! ```text
//! a_c = tanh(MLP_relu([o_1 | ... | o_N]))    [B x N*obs] -> [B x N*k]  (3 x 256 by default)
//! ```
//!
//! PyTorch: `nn.Sequential(Linear(N*obs, 256), ReLU(), ..., Linear(256, N*k), Tanh())`.
//!
//! **Set** ([`SetPolicy`]): a shared per-UAV encoder, mean-pooled over the UAVs present, and a
//! per-UAV head, so one trained policy serves any N (and is permutation-equivariant):
//!
//! ```text
//! e_j    = relu(MLP_phi(o_j))                 [B x N x E]
//! p      = (1/N) sum_j e_j                    [B x E]
//! a_c,i  = tanh(MLP_rho([e_i | p]))           [B x N x k]
//! ```
//!
//! PyTorch: `phi = nn.Sequential(Linear(obs, 256), ReLU(), Linear(256, 256), ReLU())`,
//! `rho = nn.Sequential(Linear(512, 256), ReLU(), Linear(256, k), Tanh())`; tensors `phi.*`, `rho.*`.
//!
//! The forward pass splits rho's first weight `W = [W_e | W_p]` and computes
//! `[e_i | p] W^T + b = e_i W_e^T + (p W_p^T + b)`, the pooled term once per batch instead of once
//! per UAV: at the default sizes that is a quarter fewer multiply-adds (the CP's step at 200
//! UAVs), with the same numbers as the plain product to within float rounding (a test holds it to
//! 1e-6). The tape still records `[e_i | p]`, so backward is the plain one.
//!
//! Both backpropagate an upstream `dL/da_c [B x N x k]` to their parameters: HMAAC's eq. 5 on
//! the CP side, with `dL/da_c,i = -dQ_i/da_c` uploaded by UAV `i` (rows of UAVs that sent no
//! gradient are zero; gradients of several UAVs for the same step add in one pass).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::activation::Activation;
use crate::dense::Init;
use crate::mlp::{Mlp, MlpTape, Stack};
use crate::network::{Gradients, Network, ParamLayout, check_grads};

/// Which high-level architecture the CP runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HighLevelVariant {
    /// One MLP over all observations of a fixed N (the paper).
    Flat,
    /// Shared encoder, mean pool, per-UAV head (any N).
    Set,
}

/// The paper's flat high-level policy for a fixed number of UAVs.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatPolicy {
    mlp: Mlp,
    agents: usize,
    obs_dim: usize,
    coord_dim: usize,
}

impl FlatPolicy {
    /// A flat policy for exactly `agents` UAVs with `hidden` ReLU layers.
    pub fn new<R: Rng + ?Sized>(
        agents: usize,
        obs_dim: usize,
        coord_dim: usize,
        hidden: &[usize],
        final_init: Init,
        rng: &mut R,
    ) -> Self {
        assert!(
            agents > 0 && obs_dim > 0 && coord_dim > 0,
            "flat policy sizes must be > 0"
        );
        let sizes: Vec<usize> = std::iter::once(agents * obs_dim)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(agents * coord_dim))
            .collect();
        Self {
            mlp: Mlp::new(&sizes, Activation::Tanh, final_init, rng),
            agents,
            obs_dim,
            coord_dim,
        }
    }

    /// The fixed number of UAVs.
    pub fn agents(&self) -> usize {
        self.agents
    }

    /// `a_c [batch x N x k]` for `obs [batch x N x obs]`.
    pub fn forward<'t>(&self, obs: &[f32], batch: usize, tape: &'t mut MlpTape) -> &'t [f32] {
        self.mlp.forward(obs, batch, tape)
    }

    /// Adds `dL/dtheta_h` for `d_coord [batch x N x k]` into `grads`.
    pub fn backward(&self, tape: &mut MlpTape, d_coord: &[f32], grads: &mut Gradients) {
        self.mlp.backward(tape, d_coord, Some(grads), false);
    }
}

impl Network for FlatPolicy {
    fn layout(&self) -> &ParamLayout {
        self.mlp.layout()
    }
    fn params(&self) -> &[f32] {
        self.mlp.params()
    }
    fn params_mut(&mut self) -> &mut [f32] {
        self.mlp.params_mut()
    }
}

/// Forward record of a [`SetPolicy`].
#[derive(Debug, Clone, Default)]
pub struct SetTape {
    pub(crate) agents: usize,
    pub(crate) phi: MlpTape,
    pub(crate) rho: MlpTape,
    d_embed: Vec<f32>,
    d_pool: Vec<f32>,
    /// The pool of the last [`SetPolicy::forward_slots`].
    pub(crate) pool: Vec<f32>,
    /// A [`SetPolicy::forward_slots`] whose encoder rows are not yet recorded
    /// ([`SetPolicy::record_slots`]): not ready for backward.
    pub(crate) unrecorded: bool,
}

/// The permutation-equivariant high-level policy for any number of UAVs.
#[derive(Debug, Clone, PartialEq)]
pub struct SetPolicy {
    phi: Stack,
    rho: Stack,
    layout: ParamLayout,
    params: Vec<f32>,
}

impl SetPolicy {
    /// Encoder widths `encoder` (the last is the embedding width E, ReLU output) and head hidden
    /// widths `head` (then `coord_dim` through tanh, last layer drawn with `final_init`).
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        coord_dim: usize,
        encoder: &[usize],
        head: &[usize],
        final_init: Init,
        rng: &mut R,
    ) -> Self {
        assert!(
            !encoder.is_empty(),
            "set policy needs at least one encoder layer"
        );
        let mut layout = ParamLayout::new();
        let phi_sizes: Vec<usize> = std::iter::once(obs_dim)
            .chain(encoder.iter().copied())
            .collect();
        let phi = Stack::register(&mut layout, "phi.", &phi_sizes, Activation::Relu);
        let rho_sizes: Vec<usize> = std::iter::once(2 * phi.n_out())
            .chain(head.iter().copied())
            .chain(std::iter::once(coord_dim))
            .collect();
        let rho = Stack::register(&mut layout, "rho.", &rho_sizes, Activation::Tanh);
        let mut params = vec![0.0; layout.len()];
        phi.init(&mut params, Init::Torch, rng);
        rho.init(&mut params, final_init, rng);
        Self {
            phi,
            rho,
            layout,
            params,
        }
    }

    fn embed(&self) -> usize {
        self.phi.n_out()
    }

    /// The encoder `phi` and the head `rho` (for [`crate::set_rows`]).
    pub(crate) fn stacks(&self) -> (&Stack, &Stack) {
        (&self.phi, &self.rho)
    }

    /// Routes every product of the encoder and the head through `route` (see [`crate::Route`];
    /// [`crate::Route::Auto`] when built).
    pub fn set_route(&mut self, route: crate::Route) {
        self.phi.set_route(route);
        self.rho.set_route(route);
    }

    /// `a_c [batch x n x k]` for `obs [batch x n x obs]`, any `n >= 1`: pass the rows of the UAVs
    /// present (the pool is their mean; the CP's stale observations of silent UAVs count).
    pub fn forward<'t>(
        &self,
        obs: &[f32],
        batch: usize,
        agents: usize,
        tape: &'t mut SetTape,
    ) -> &'t [f32] {
        assert!(agents > 0, "set policy needs at least one UAV");
        let rows = batch * agents;
        let e_dim = self.embed();
        tape.agents = agents;
        tape.unrecorded = false;
        let e = self.phi.forward(&self.params, obs, rows, &mut tape.phi);
        let input = self.rho.input(&mut tape.rho, rows);
        let inv = 1.0 / agents as f32;
        for b in 0..batch {
            let eb = &e[b * agents * e_dim..(b + 1) * agents * e_dim];
            let zb = &mut input[b * agents * 2 * e_dim..(b + 1) * agents * 2 * e_dim];
            // The pool goes into the first row's second half, then is copied to the others.
            let (first, rest) = zb.split_at_mut(2 * e_dim);
            let pool = &mut first[e_dim..];
            pool.fill(0.0);
            for ej in eb.chunks_exact(e_dim) {
                pool.iter_mut().zip(ej).for_each(|(p, v)| *p += v);
            }
            pool.iter_mut().for_each(|p| *p *= inv);
            first[..e_dim].copy_from_slice(&eb[..e_dim]);
            for (i, row) in rest.chunks_exact_mut(2 * e_dim).enumerate() {
                row[..e_dim].copy_from_slice(&eb[(i + 1) * e_dim..(i + 2) * e_dim]);
                row[e_dim..].copy_from_slice(&first[e_dim..]);
            }
        }
        // rho's first layer on [e_i | p] is e_i W_e^T + (p W_p^T + b): the pooled half is the
        // same for every row of a batch, so it is computed once per batch, not once per UAV
        // (a quarter of the forward's multiply-adds at the default sizes). The tape still
        // records [e_i | p], which backward reads.
        let params = &self.params;
        let per_batch = agents * e_dim;
        let route = self.rho.route();
        self.rho
            .run_with_first(params, &mut tape.rho, |layer, z, _rows, y| {
                let n_out = layer.n_out;
                for ((eb, zb), yb) in e
                    .chunks_exact(per_batch)
                    .zip(z.chunks_exact(2 * per_batch))
                    .zip(y.chunks_exact_mut(agents * n_out))
                {
                    let (first, rest) = yb.split_at_mut(n_out);
                    first.copy_from_slice(layer.bias(params));
                    layer.forward_cols(
                        route,
                        params,
                        &zb[e_dim..2 * e_dim],
                        1,
                        e_dim..2 * e_dim,
                        first,
                    );
                    for row in rest.chunks_exact_mut(n_out) {
                        row.copy_from_slice(first);
                    }
                    layer.forward_cols(route, params, eb, agents, 0..e_dim, yb);
                }
            })
    }

    /// Adds `dL/dtheta_h` for `d_coord [batch x n x k]` into `grads`.
    pub fn backward(&self, tape: &mut SetTape, d_coord: &[f32], grads: &mut Gradients) {
        check_grads(&self.layout, grads);
        assert!(
            !tape.unrecorded,
            "set tape from forward_slots used before record_slots"
        );
        let SetTape {
            agents,
            phi,
            rho,
            d_embed,
            d_pool,
            ..
        } = tape;
        let agents = *agents;
        let rows = rho.batch();
        let batch = rows / agents.max(1);
        let e_dim = self.embed();
        let g = grads.as_mut_slice();
        let dz = self
            .rho
            .backward(&self.params, rho, d_coord, Some(g), Some(0..2 * e_dim));
        d_embed.resize(rows * e_dim, 0.0);
        d_pool.resize(e_dim, 0.0);
        let inv = 1.0 / agents as f32;
        for b in 0..batch {
            let zb = &dz[b * agents * 2 * e_dim..(b + 1) * agents * 2 * e_dim];
            d_pool.fill(0.0);
            for zr in zb.chunks_exact(2 * e_dim) {
                d_pool
                    .iter_mut()
                    .zip(&zr[e_dim..])
                    .for_each(|(p, v)| *p += v);
            }
            let db = &mut d_embed[b * agents * e_dim..(b + 1) * agents * e_dim];
            for (dr, zr) in db.chunks_exact_mut(e_dim).zip(zb.chunks_exact(2 * e_dim)) {
                for ((d, &z), &p) in dr.iter_mut().zip(&zr[..e_dim]).zip(d_pool.iter()) {
                    *d = z + p * inv;
                }
            }
        }
        self.phi
            .backward(&self.params, phi, d_embed, Some(grads.as_mut_slice()), None);
    }
}

impl Network for SetPolicy {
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

/// Forward record of a [`HighLevelPolicy`] (either variant). Keep one per cached CP step to
/// apply late gradients for that step.
#[derive(Debug, Clone, Default)]
pub struct HighLevelTape {
    flat: MlpTape,
    pub(crate) set: SetTape,
}

/// The CP's coordination policy, flat or set.
#[derive(Debug, Clone, PartialEq)]
pub enum HighLevelPolicy {
    /// The paper's flat MLP for a fixed N.
    Flat(FlatPolicy),
    /// Shared encoder + pool + head, any N.
    Set(SetPolicy),
}

impl HighLevelPolicy {
    /// Which variant this is.
    pub fn variant(&self) -> HighLevelVariant {
        match self {
            Self::Flat(_) => HighLevelVariant::Flat,
            Self::Set(_) => HighLevelVariant::Set,
        }
    }

    /// `a_c [batch x agents x k]` for `obs [batch x agents x obs]`.
    ///
    /// # Panics
    /// For `Flat`, if `agents` differs from the N it was built for; if lengths do not match.
    pub fn forward<'t>(
        &self,
        obs: &[f32],
        batch: usize,
        agents: usize,
        tape: &'t mut HighLevelTape,
    ) -> &'t [f32] {
        match self {
            Self::Flat(p) => {
                assert_eq!(
                    agents, p.agents,
                    "flat high-level policy was built for {} UAVs",
                    p.agents
                );
                p.forward(obs, batch, &mut tape.flat)
            }
            Self::Set(p) => p.forward(obs, batch, agents, &mut tape.set),
        }
    }

    /// Adds `dL/dtheta_h` for `d_coord [batch x agents x k]` (same shape as the output of the
    /// forward pass on `tape`) into `grads`.
    pub fn backward(&self, tape: &mut HighLevelTape, d_coord: &[f32], grads: &mut Gradients) {
        match self {
            Self::Flat(p) => p.backward(&mut tape.flat, d_coord, grads),
            Self::Set(p) => p.backward(&mut tape.set, d_coord, grads),
        }
    }
}

impl Network for HighLevelPolicy {
    fn layout(&self) -> &ParamLayout {
        match self {
            Self::Flat(p) => p.layout(),
            Self::Set(p) => p.layout(),
        }
    }
    fn params(&self) -> &[f32] {
        match self {
            Self::Flat(p) => p.params(),
            Self::Set(p) => p.params(),
        }
    }
    fn params_mut(&mut self) -> &mut [f32] {
        match self {
            Self::Flat(p) => p.params_mut(),
            Self::Set(p) => p.params_mut(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actor::{Actor, ActorDims, ActorTape, ActorWrt};
    use crate::critic::{Critic, CriticSizes, CriticTape, CriticWrt};
    use crate::gradcheck::{amplify, check_param_grad, dot, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const OBS: usize = 4;
    const K: usize = 3;

    fn policies(rng: &mut ChaCha8Rng, agents: usize) -> [HighLevelPolicy; 2] {
        [
            HighLevelPolicy::Flat(FlatPolicy::new(agents, OBS, K, &[9, 8], Init::Torch, rng)),
            HighLevelPolicy::Set(SetPolicy::new(OBS, K, &[7, 6], &[8], Init::Torch, rng)),
        ]
    }

    /// Backprop of an upstream `dL/da_c` through mu_h (flat and set) against central
    /// differences in the parameters.
    #[test]
    fn high_level_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (batch, agents) = (2, 3);
        for mut policy in policies(&mut rng, agents) {
            amplify(&mut policy, 2.0);
            let obs = random_vec(&mut rng, batch * agents * OBS, 1.0);
            let c = random_vec(&mut rng, batch * agents * K, 1.0);
            let loss = |p: &HighLevelPolicy| {
                dot(
                    &c,
                    p.forward(&obs, batch, agents, &mut HighLevelTape::default()),
                )
            };
            let mut tape = HighLevelTape::default();
            policy.forward(&obs, batch, agents, &mut tape);
            let mut g = policy.zero_gradients();
            policy.backward(&mut tape, &c, &mut g);
            let what = format!("{:?} params", policy.variant());
            check_param_grad(g.as_slice(), &mut policy, loss, &what);
        }
    }

    /// The full HMAAC eq. 5 chain: `d/dtheta_h sum_i Q_i(o_i, mu_i(o_i, mu_h(o)_i))`, with each
    /// UAV's `dQ_i/da_c` computed locally and backpropagated through mu_h, against central
    /// differences in `theta_h`.
    #[test]
    fn eq5_chain_through_high_level_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let agents = 2;
        let dims = ActorDims {
            obs: OBS,
            coord: K,
            action: 3,
        };
        let cs = CriticSizes {
            state: vec![5],
            action: vec![4],
            trunk: vec![6],
        };
        let uavs: Vec<(Actor, Critic)> = (0..agents)
            .map(|_| {
                let mut a = Actor::new(dims, &[6, 6], Activation::Tanh, Init::Torch, &mut rng);
                let mut c = Critic::new(OBS, 3, &cs, Init::Torch, &mut rng);
                amplify(&mut a, 2.0);
                amplify(&mut c, 2.0);
                (a, c)
            })
            .collect();
        let obs = random_vec(&mut rng, agents * OBS, 1.0);
        let total_q = |p: &HighLevelPolicy| {
            let ac = p
                .forward(&obs, 1, agents, &mut HighLevelTape::default())
                .to_vec();
            uavs.iter()
                .enumerate()
                .map(|(i, (actor, critic))| {
                    let o = &obs[i * OBS..(i + 1) * OBS];
                    let a = actor
                        .forward(o, &ac[i * K..(i + 1) * K], 1, &mut ActorTape::default())
                        .to_vec();
                    f64::from(critic.forward(o, &a, 1, &mut CriticTape::default())[0])
                })
                .sum::<f64>()
        };
        for mut policy in policies(&mut rng, agents) {
            let mut tape = HighLevelTape::default();
            let ac = policy.forward(&obs, 1, agents, &mut tape).to_vec();
            let mut d_coord = vec![0.0; agents * K];
            for (i, (actor, critic)) in uavs.iter().enumerate() {
                let o = &obs[i * OBS..(i + 1) * OBS];
                let (mut at, mut ct) = (ActorTape::default(), CriticTape::default());
                let a = actor
                    .forward(o, &ac[i * K..(i + 1) * K], 1, &mut at)
                    .to_vec();
                critic.forward(o, &a, 1, &mut ct);
                let dq_da = critic
                    .backward(&mut ct, &[1.0], None, CriticWrt::Action)
                    .action
                    .to_vec();
                let g_i = actor.backward(&mut at, &dq_da, None, ActorWrt::Coord).coord;
                d_coord[i * K..(i + 1) * K].copy_from_slice(g_i);
            }
            let mut g = policy.zero_gradients();
            policy.backward(&mut tape, &d_coord, &mut g);
            let what = format!("eq. 5 {:?}", policy.variant());
            check_param_grad(g.as_slice(), &mut policy, total_q, &what);
        }
    }

    #[test]
    fn set_policy_serves_any_n_and_is_permutation_equivariant() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let p = SetPolicy::new(OBS, K, &[7, 6], &[8], Init::Torch, &mut rng);
        let mut tape = SetTape::default();
        for agents in [1, 3, 6] {
            let obs = random_vec(&mut rng, agents * OBS, 1.0);
            let out = p.forward(&obs, 1, agents, &mut tape).to_vec();
            assert_eq!(out.len(), agents * K);
            // Swap UAVs 0 and last: outputs swap the same way.
            let mut swapped = obs.clone();
            for f in 0..OBS {
                swapped.swap(f, (agents - 1) * OBS + f);
            }
            let out2 = p.forward(&swapped, 1, agents, &mut tape).to_vec();
            for f in 0..K {
                assert!((out[f] - out2[(agents - 1) * K + f]).abs() < 1e-6);
            }
        }
    }

    /// The pooled first head layer (pool columns once per batch) gives the numbers of the plain
    /// product over every `[e_i | p]` row, at the default sizes, on both kernel routes.
    #[test]
    fn pooled_head_layer_matches_the_plain_product() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let p = SetPolicy::new(151, 8, &[256, 256], &[256], Init::Torch, &mut rng);
        for (batch, agents) in [(1, 200), (1, 6), (1, 3), (2, 7)] {
            let obs = random_vec(&mut rng, batch * agents * 151, 1.0);
            let mut tape = SetTape::default();
            let got = p.forward(&obs, batch, agents, &mut tape).to_vec();
            let mut plain = tape.rho.clone();
            let want = p.rho.run(&p.params, &mut plain);
            let worst = got
                .iter()
                .zip(want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-6, "batch {batch} x {agents}: {worst}");
            assert_eq!(tape.rho.batch(), plain.batch());
        }
    }

    #[test]
    #[should_panic(expected = "built for 3 UAVs")]
    fn flat_policy_rejects_another_n() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let [flat, _] = policies(&mut rng, 3);
        flat.forward(&[0.0; 2 * OBS], 1, 2, &mut HighLevelTape::default());
    }
}
