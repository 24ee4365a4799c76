//! [`UavLearner`]: one UAV's half of HMAAC.

use rand::Rng;

use crate::actor::Actor;
use crate::checkpoint::run::AgentNames;
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::config::{ActorHead, DiscreteActorGradient, NetConfig};
use crate::coordination::coord_gradient;
use crate::critic::Critic;
use crate::gumbel::{GumbelSoftmax, GumbelTape};
use crate::network::Network;
use crate::noise::OuNoise;
use crate::replay::{Batch, Transition};

use super::UpdateStats;
use super::critic_action::CriticAction;
use super::ddpg::DdpgCore;
use super::expected::ExpectedGradient;
use super::twin::TwinCritic;

/// One UAV's learner: actor `mu_i(o_i, a_c)`, critic `Q_i(o_i, a_i)` over its own action,
/// targets, optimisers, exploration noise and replay (the DDPG core it shares with
/// [`super::MaacLearner`]), with an optional second critic (`twin_critics`) and a Gumbel head's
/// optional expected gradient.
///
/// Transitions are `<o, a, a_c, r, o', a_c', done>` where `a_c` is the coordination action the
/// UAV acted on (the latest it held) and `a_c'` the one it holds at the next step; `done` marks
/// true terminal states only (a horizon cut-off still bootstraps).
#[derive(Debug, Clone)]
pub struct UavLearner {
    core: DdpgCore,
    /// The second critic (`twin_critics`), `None` for the paper's one.
    twin: Option<Box<TwinCritic>>,
    /// A Gumbel head's actor step takes the expected gradient over every move
    /// (`discrete_actor_gradient = "expected"`).
    expected: Option<ExpectedGradient>,
    /// The straight-through tape of [`Self::coord_gradient`].
    coord_tape: GumbelTape,
    /// The configured learning rates (actor, critic), which [`Self::set_lr_scale`] scales.
    base_lr: (f32, f32),
}

impl UavLearner {
    /// A learner for `obs_dim` observations and `action_dim` continuous actions, with the
    /// sizes, rates, noise and replay of `config` (coordination width `config.coord_dim`);
    /// targets start as copies of the online networks.
    pub fn new<R: Rng + ?Sized>(
        config: &NetConfig,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut R,
    ) -> Self {
        let core = DdpgCore::new(config, obs_dim, action_dim, CriticAction::Own, rng);
        // drawn after the first critic, so a learner without a twin draws what it always did
        let twin = config
            .twin_critics
            .then(|| Box::new(TwinCritic::new(config, obs_dim, core.action_dim(), rng)));
        let expected = (matches!(config.actor_head, ActorHead::Gumbel { .. })
            && config.discrete_actor_gradient == DiscreteActorGradient::Expected)
            .then(ExpectedGradient::default);
        Self {
            core,
            twin,
            expected,
            coord_tape: GumbelTape::default(),
            base_lr: (config.actor_adam.lr, config.critic_adam.lr),
        }
    }

    super::accessors::ddpg_accessors!();

    /// The online actor, mutable (checkpoint loading).
    pub fn actor_mut(&mut self) -> &mut Actor {
        &mut self.core.actor
    }
    /// The online critic, mutable (checkpoint loading).
    pub fn critic_mut(&mut self) -> &mut Critic {
        &mut self.core.critic
    }

    /// Checkpoint entries that load into this learner, in [`AgentNet::ALL`] order (actor,
    /// critic, target actor, target critic) under `names`; with `optimizers`, the actor's and
    /// the critic's Adam state are restored too (the targets have none).
    ///
    /// [`AgentNet::ALL`]: crate::checkpoint::run::AgentNet::ALL
    pub fn load_entries<'a>(
        &'a mut self,
        names: [&'a str; 4],
        optimizers: bool,
    ) -> [LoadEntry<'a>; 4] {
        self.core.load_entries(names, optimizers)
    }

    /// Sets the actor's and the critic's learning rates to `scale` times the configured ones
    /// (a schedule over the run; `1` restores them).
    pub fn set_lr_scale(&mut self, scale: f32) {
        self.core.actor_adam.set_lr(self.base_lr.0 * scale);
        self.core.critic_adam.set_lr(self.base_lr.1 * scale);
        if let Some(t) = &mut self.twin {
            t.set_lr(self.base_lr.1 * scale);
        }
    }

    /// The second critic and its target (`twin_critics`), `None` for the paper's one critic.
    pub fn twin_critic(&self) -> Option<(&Critic, &Critic)> {
        self.twin.as_ref().map(|t| t.networks())
    }

    /// This learner's networks for [`crate::checkpoint::save`] under `names` (roles
    /// [`crate::checkpoint::run::AgentNet::ALL`]: actor and critic with their Adam state, the
    /// targets without; then, with twin critics, [`crate::checkpoint::run::AgentNet::TWIN`]).
    pub fn checkpoint_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
        let mut entries = self.core.save_entries(names);
        if let Some(t) = &self.twin {
            entries.extend(t.save_entries(names));
        }
        entries
    }

    /// The same networks (and Adams) to fill with [`crate::checkpoint::load`]; replay and noise
    /// are not saved, so a resumed learner starts with an empty buffer.
    pub fn checkpoint_load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>> {
        let mut entries = self.core.checkpoint_load_entries(names);
        if let Some(t) = &mut self.twin {
            entries.extend(t.load_entries(names));
        }
        entries
    }

    /// `a = clamp(mu(o, a_c) + noise, -1, 1)`; the OU process advances only when `explore`.
    /// A Gumbel head returns a one-hot: a Gumbel sample when exploring (or, with probability
    /// `explore_epsilon`, a uniform move), the argmax when not.
    pub fn act<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        coord: &[f32],
        explore: bool,
        rng: &mut R,
    ) -> Vec<f32> {
        self.core.act(obs, coord, explore, rng)
    }

    /// [`Self::act`] with the caller's noise process: for a learner shared by several UAVs,
    /// each of which keeps its own OU state.
    pub fn act_with_noise<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        coord: &[f32],
        noise: Option<&mut OuNoise>,
        rng: &mut R,
    ) -> Vec<f32> {
        self.core.act_with_noise(obs, coord, noise, rng)
    }

    /// A fresh noise process of this learner's kind (one per UAV when the learner is shared).
    pub fn new_noise(&self) -> OuNoise {
        self.core.new_noise()
    }

    /// Stores one transition in `D_i`, its reward multiplied by the configured `reward_scale`.
    pub fn store(&mut self, transition: &Transition<'_>) {
        self.core.store(transition);
    }

    /// One critic step (eqs. 6-7), one actor step (eq. 2) and the soft target updates on a
    /// minibatch drawn with `rng`; `None` (and no draw) while the buffer holds less than a batch.
    ///
    /// Target: `y = r + gamma (1 - done) Q'(o', mu'(o', a_c'))` with `a_c'` the stored next
    /// coordination action. Actor: ascend `Q(o, mu(o, a_c))` with `a_c` from the buffer.
    pub fn update<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Option<UpdateStats> {
        let expected = &mut self.expected;
        self.core.update(rng, self.twin.as_deref_mut(), |core| {
            actor_step(core, expected)
        })
    }

    /// The critic half of [`Self::update`] alone: one critic step (eqs. 6-7) on a minibatch
    /// drawn with `rng` and the soft update of the target critic; the actor and its target are
    /// untouched (for a UAV that flies a fixed actor and fine-tunes only its critic).
    /// `actor_q` and `actor_grad_norm` of the result are 0. `None` (and no draw) while the
    /// buffer holds less than a batch.
    pub fn update_critic<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Option<UpdateStats> {
        self.core.update_critic(rng, self.twin.as_deref_mut())
    }

    /// `g_i = dQ_i(o, mu_i(o, a_c))/da_c` for the current observation and held coordination
    /// action (eq. 5, UAV side): what a connected UAV uploads for the CP step that produced `a_c`.
    /// A Gumbel head is taken through its noise-free straight-through sample: `Q` at the
    /// argmax one-hot, the gradient through the softmax of the logits.
    pub fn coord_gradient(&mut self, obs: &[f32], coord: &[f32]) -> Vec<f32> {
        if let Some(e) = &mut self.expected {
            return e.coord_gradients(&mut self.core, obs, coord, 1);
        }
        let c = &mut self.core;
        let a = c.actor.forward(obs, coord, 1, &mut c.actor_tape);
        let Some(g) = c.head.gumbel() else {
            c.critic.forward(obs, a, 1, &mut c.critic_tape);
            return coord_gradient(&c.actor, &c.critic, &mut c.actor_tape, &mut c.critic_tape)
                .to_vec();
        };
        let k = a.len();
        let zeros = vec![0.0; k];
        let hard = GumbelSoftmax { hard: true, ..g };
        let y = hard.forward_with_noise(a, &zeros, k, &mut self.coord_tape);
        c.critic.forward(obs, y, 1, &mut c.critic_tape);
        let dq_dy = c.critic.action_gradient(&mut c.critic_tape);
        let mut d_logits = vec![0.0; k];
        hard.backward(&self.coord_tape, dq_dy, &mut d_logits);
        c.actor
            .backward(
                &mut c.actor_tape,
                &d_logits,
                None,
                crate::actor::ActorWrt::Coord,
            )
            .coord
            .to_vec()
    }

    /// Copies `other`'s actor and critic parameters into this learner (its replay, targets and
    /// optimisers are left alone): the acting copy of a learner whose updates run on another
    /// thread ([`Self::act_rows`] and [`Self::coord_gradients`] read only these two).
    ///
    /// # Panics
    /// If the two learners' networks differ in shape.
    pub fn copy_policy_from(&mut self, other: &UavLearner) {
        self.core
            .actor
            .params_mut()
            .copy_from_slice(other.core.actor.params());
        self.core
            .critic
            .params_mut()
            .copy_from_slice(other.core.critic.params());
    }

    /// [`Self::act_with_noise`] for the `rows.len()` UAVs that share this learner, in one
    /// forward pass: `obs` and `coord` hold one row per UAV, and row `i` is turned into its
    /// action with the `i`-th item of `rows` (its noise process, `None` to act greedily, and its
    /// RNG), so each UAV explores with its own streams as with one call per UAV.
    pub fn act_rows<'r, R: Rng + ?Sized + 'r>(
        &mut self,
        obs: &[f32],
        coord: &[f32],
        rows: impl ExactSizeIterator<Item = (Option<&'r mut OuNoise>, &'r mut R)>,
    ) -> Vec<Vec<f32>> {
        let n = rows.len();
        let c = &mut self.core;
        let k = c.actor.dims().action;
        let out = c.actor.forward(obs, coord, n, &mut c.actor_tape);
        out.chunks_exact(k)
            .zip(rows)
            .map(|(a, (noise, rng))| {
                let mut a = a.to_vec();
                c.head.act(&mut a, noise, rng);
                a
            })
            .collect()
    }

    /// [`Self::coord_gradient`] of `n` rows (`obs [n x obs]`, `coord [n x k]`) at once:
    /// `[n x k]`, row `i` the gradient of row `i` alone. The expected gradient of a Gumbel head
    /// is one batched pass (each row's `Q` depends only on its own inputs); the other heads
    /// take one pass per row.
    pub fn coord_gradients(&mut self, obs: &[f32], coord: &[f32], n: usize) -> Vec<f32> {
        if n == 0 {
            return Vec::new();
        }
        if let Some(e) = &mut self.expected {
            return e.coord_gradients(&mut self.core, obs, coord, n);
        }
        let (no, nc) = (obs.len() / n, coord.len() / n);
        obs.chunks_exact(no)
            .zip(coord.chunks_exact(nc))
            .flat_map(|(o, c)| self.coord_gradient(o, c))
            .collect()
    }

    /// The actor step of [`Self::update`] alone on `batch` (critic untouched); for tests.
    #[cfg(test)]
    pub(crate) fn actor_step_on(&mut self, batch: &Batch) {
        self.core.batch.clone_from(batch);
        actor_step(&mut self.core, &mut self.expected);
    }

    /// Mean `Q(o, mu(o, a_c))` over `batch` rows (no parameter change); for tests and logs.
    pub fn mean_q(&mut self, obs: &[f32], coord: &[f32], batch: usize) -> f32 {
        self.core.mean_q(obs, coord, batch)
    }

    /// Mean squared TD error (eqs. 6-7) on `batch` without stepping; for tests and logs.
    pub fn td_loss(&mut self, batch: &Batch) -> f32 {
        self.core.td_loss(batch)
    }
}

/// The actor step of [`UavLearner::update`] on the core's minibatch: the expected gradient when
/// configured, else the core's (tanh, or a straight-through Gumbel sample); returns (mean Q
/// before the step, gradient norm).
fn actor_step(core: &mut DdpgCore, expected: &mut Option<ExpectedGradient>) -> (f32, f32) {
    match expected {
        Some(e) => e.actor_step(core),
        None => core.actor_step(),
    }
}
