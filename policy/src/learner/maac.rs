//! [`MaacLearner`]: one UAV of the MAAC baseline (Aerial-DeepSearch style, section IV).
//!
//! UAV `i` of `N` has an actor `mu_i(o_i)` (no coordination input), a critic
//! `Q_i(o_i, a_1..a_N)` over its own observation and *every* UAV's action (the action branch is
//! `A N` wide, blocks in UAV order), their targets, two Adams, OU noise and a local replay.
//! The others' actions arrive over the lossy link, so each step's team action is an
//! `Option`: a UAV without one for a step does not store that transition and skips its update
//! for that step (the paper: an isolated UAV "cannot perform the update for both its actor and
//! critic"); [`MaacLearner::skipped`] counts those steps. Which received block makes a team
//! action is the caller's rule: [`super::PeerActions`] (a lost teammate's entry is its last
//! action received; what `lab train` uses) or the strict [`complete_joint`].
//!
//! # Transitions and the target
//!
//! A stored transition is `<o_t, a_t, A_t, r_t, o_{t+1}, A_{t+1}, done>` where `A_t` is the
//! team's action at `t` as received (`[N x A]`; its own block is overwritten with the UAV's
//! executed `a_t`, so the UAV's own upload being lost does not matter) and `A_{t+1}` the team's
//! action at `t + 1` as received. The critic target is
//!
//! ```text
//! y = r + gamma (1 - done) Q'_i(o'_i, A'),   A'_j = A_{t+1, j} (j != i),   A'_i = mu'_i(o'_i)
//! ```
//!
//! MADDPG's target uses every agent's *target policy* on *its* next observation,
//! `a'_j = mu'_j(o'_j)`; a decentralised UAV has neither the others' target actors nor their
//! observations, only the actions they actually took at `t + 1` (relayed like those at `t`).
//! So the others' next actions are the received ones and only the UAV's own `a'_i` comes from
//! its target actor. A terminal transition (`done`) needs no next team action (its target is
//! `r`): it is stored even when `A_{t+1}` is missing, with zeros in its place. A horizon cut-off
//! is not terminal and needs `A_{t+1}` like any other step.
//!
//! The replay reuses [`ReplayBuffer`] with [`TransitionDims`] `{obs, action: A, coord: A N}`:
//! `coord` holds `A_t` and `next_coord` holds `A_{t+1}` (own block zero: unused, the target
//! actor fills it).
//!
//! # Updates
//!
//! Critic: the mean squared TD error (eq. 6 with the target above). Actor: ascend
//! `Q_i(o_i, A_t with block i = mu_i(o_i))`, back-propagating only the own block of
//! `dQ_i/dA` (the others' stored actions are constants). Then soft target updates.

use std::ops::Range;

use rand::Rng;

use crate::actor::{Actor, ActorTape};
use crate::adam::Adam;
use crate::checkpoint::run::AgentNames;
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::config::NetConfig;
use crate::critic::{Critic, CriticTape, CriticWrt};
use crate::network::{Gradients, Network};
use crate::noise::OuNoise;
use crate::replay::{Batch, ReplayBuffer, Transition, TransitionDims};
use crate::target::{hard_update, soft_update};

use super::UpdateStats;
use super::head::DdpgHead;

/// One MAAC step of UAV `i` to learn from (borrowed).
#[derive(Debug, Clone, Copy)]
pub struct MaacTransition<'a> {
    /// `o_t`.
    pub obs: &'a [f32],
    /// The UAV's own `a_t` as executed (with noise, clamped), `[A]`.
    pub action: &'a [f32],
    /// The team's `a_t` as received, `[N x A]` in UAV order (the own block is ignored), or
    /// `None` when some other UAV's action for `t` did not arrive ([`complete_joint`]).
    pub joint: Option<&'a [f32]>,
    /// `r_t`.
    pub reward: f32,
    /// `o_{t+1}`.
    pub next_obs: &'a [f32],
    /// The team's `a_{t+1}` as received (the own block is ignored), or `None` if incomplete;
    /// not needed when `done`.
    pub next_joint: Option<&'a [f32]>,
    /// Whether `o_{t+1}` is terminal.
    pub done: bool,
}

/// What [`MaacLearner::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MaacStep {
    /// A peer action was missing: nothing stored, no update (counted in [`MaacLearner::skipped`]).
    Skipped,
    /// Stored; the buffer does not hold a minibatch yet.
    Stored,
    /// Stored and updated.
    Updated(UpdateStats),
}

/// The team action of `actions` (`[N x A]`, UAV order) if `valid` marks every UAV but `own` as
/// received, else `None`: what a UAV passes as [`MaacTransition::joint`] from a relayed block
/// with a validity mask. Its own entry may be missing (its upload was lost); the learner uses
/// its own executed action there.
///
/// # Panics
/// If `own` is not an index of `valid`.
pub fn complete_joint<'a>(actions: &'a [f32], valid: &[bool], own: usize) -> Option<&'a [f32]> {
    assert!(
        own < valid.len(),
        "UAV {own} is not in a team of {}",
        valid.len()
    );
    valid
        .iter()
        .enumerate()
        .all(|(j, &ok)| ok || j == own)
        .then_some(actions)
}

/// `out = team` (`[B x width]`) with the columns `own` of every row replaced by the matching
/// row of `own_actions` (`[B x own.len()]`).
fn with_own_block(
    out: &mut Vec<f32>,
    team: &[f32],
    own_actions: &[f32],
    width: usize,
    own: Range<usize>,
) {
    out.clear();
    out.extend_from_slice(team);
    for (row, a) in out
        .chunks_exact_mut(width)
        .zip(own_actions.chunks_exact(own.len()))
    {
        row[own.clone()].copy_from_slice(a);
    }
}

/// One UAV's MAAC learner: actor, critic over the team action, targets, optimisers, noise and
/// replay (see the module docs for the transition and the target).
#[derive(Debug, Clone)]
pub struct MaacLearner {
    uav: usize,
    agents: usize,
    action_dim: usize,
    actor: Actor,
    critic: Critic,
    target_actor: Actor,
    target_critic: Critic,
    actor_adam: Adam,
    critic_adam: Adam,
    actor_grads: Gradients,
    critic_grads: Gradients,
    noise: OuNoise,
    replay: ReplayBuffer,
    batch: Batch,
    gamma: f32,
    policy_delay: usize,
    /// Critic updates so far (the policy delay counts them).
    critic_updates: u64,
    /// The actor's output head (tanh or Gumbel-softmax) with its minibatch draws (own actions).
    head: DdpgHead,
    /// The target actor's (smoothed or sampled) next own actions of the minibatch.
    next_own: Vec<f32>,
    preact_l2: f32,
    reward_scale: f32,
    tau: f32,
    batch_size: usize,
    stored: u64,
    skipped: u64,
    actor_tape: ActorTape,
    critic_tape: CriticTape,
    target_actor_tape: ActorTape,
    target_critic_tape: CriticTape,
    joint: Vec<f32>,
    next_joint: Vec<f32>,
    d_q: Vec<f32>,
    d_action: Vec<f32>,
    target: Vec<f32>,
}

impl MaacLearner {
    /// The learner of UAV `uav` in a team of `agents`, for `obs_dim` observations and
    /// `action_dim` continuous actions per UAV, with the sizes, rates, noise and replay of
    /// `config` (its `coord_dim` is not used); targets start as copies. The actor head is the
    /// config's, as in [`super::UavLearner`]: with the Gumbel head every UAV's action (its own
    /// and each block of the team action) is the one-hot of its move, `discrete_actions` wide
    /// ([`Self::action_dim`]).
    ///
    /// # Panics
    /// If `uav >= agents` or a width is 0.
    pub fn new<R: Rng + ?Sized>(
        config: &NetConfig,
        obs_dim: usize,
        action_dim: usize,
        agents: usize,
        uav: usize,
        rng: &mut R,
    ) -> Self {
        assert!(uav < agents, "UAV {uav} is not in a team of {agents}");
        let actor = config.build_actor(obs_dim, 0, action_dim, rng);
        // what the actor emits: the continuous action, or the Gumbel head's one-hot
        let action_dim = config.actor_head.output_dim(action_dim);
        let joint = agents * action_dim;
        let critic = config.build_critic(obs_dim, joint, rng);
        let mut target_actor = actor.clone();
        let mut target_critic = critic.clone();
        hard_update(&mut target_actor, &actor);
        hard_update(&mut target_critic, &critic);
        let dims = TransitionDims {
            obs: obs_dim,
            action: action_dim,
            coord: joint,
        };
        Self {
            uav,
            agents,
            action_dim,
            actor_adam: Adam::for_network(config.actor_adam, &actor),
            critic_adam: Adam::for_network(config.critic_adam, &critic),
            actor_grads: actor.zero_gradients(),
            critic_grads: critic.zero_gradients(),
            noise: OuNoise::new(action_dim, config.ou),
            replay: ReplayBuffer::new(dims, config.replay_capacity),
            batch: Batch::default(),
            gamma: config.gamma,
            policy_delay: config.policy_delay,
            critic_updates: 0,
            head: DdpgHead::new(config),
            next_own: Vec::new(),
            preact_l2: config.actor_preact_l2,
            reward_scale: config.reward_scale,
            tau: config.tau,
            batch_size: config.batch_size,
            stored: 0,
            skipped: 0,
            actor,
            critic,
            target_actor,
            target_critic,
            actor_tape: ActorTape::default(),
            critic_tape: CriticTape::default(),
            target_actor_tape: ActorTape::default(),
            target_critic_tape: CriticTape::default(),
            joint: Vec::new(),
            next_joint: Vec::new(),
            d_q: Vec::new(),
            d_action: Vec::new(),
            target: Vec::new(),
        }
    }

    /// This UAV's index in the team.
    pub fn uav(&self) -> usize {
        self.uav
    }
    /// Team size `N`.
    pub fn agents(&self) -> usize {
        self.agents
    }
    /// Width of one UAV's action as stored and relayed: the continuous action, or the Gumbel
    /// head's one-hot.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }
    /// The online actor `mu_i(o_i)`.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }
    /// The online critic `Q_i(o_i, a_1..a_N)`.
    pub fn critic(&self) -> &Critic {
        &self.critic
    }
    /// The target actor.
    pub fn target_actor(&self) -> &Actor {
        &self.target_actor
    }
    /// The target critic.
    pub fn target_critic(&self) -> &Critic {
        &self.target_critic
    }
    /// The actor's optimiser.
    pub fn actor_adam(&self) -> &Adam {
        &self.actor_adam
    }
    /// The critic's optimiser.
    pub fn critic_adam(&self) -> &Adam {
        &self.critic_adam
    }
    /// The local replay (team actions in its `coord` fields, see the module docs).
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }
    /// Minibatch size of [`Self::update`].
    pub fn batch_size(&self) -> usize {
        self.batch_size
    }
    /// Whether the buffer holds at least one minibatch.
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.batch_size
    }
    /// Transitions stored so far.
    pub fn stored(&self) -> u64 {
        self.stored
    }
    /// Steps skipped so far because a peer action was missing (not stored, no update).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Restarts the exploration noise (call at each episode start).
    pub fn reset_noise(&mut self) {
        self.noise.reset();
    }

    /// This learner's networks for [`crate::checkpoint::save`] under `names` (the roles of
    /// [`crate::checkpoint::run::AgentNet::ALL`], as [`super::UavLearner`]).
    pub fn checkpoint_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
        super::entries::ddpg_save_entries(
            names,
            [
                &self.actor,
                &self.critic,
                &self.target_actor,
                &self.target_critic,
            ],
            [&self.actor_adam, &self.critic_adam],
        )
    }

    /// The same networks (and Adams) to fill with [`crate::checkpoint::load`]; replay, noise
    /// and counters are not saved.
    pub fn checkpoint_load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>> {
        super::entries::ddpg_load_entries(
            names,
            [
                &mut self.actor,
                &mut self.critic,
                &mut self.target_actor,
                &mut self.target_critic,
            ],
            [&mut self.actor_adam, &mut self.critic_adam],
        )
    }

    /// `a = clamp(mu(o) + noise, -1, 1)` (or, with probability `explore_epsilon`, a uniform
    /// random action: [`crate::noise::explore_action`]); the OU process advances only when
    /// `explore`. A Gumbel head returns a one-hot: a Gumbel sample when exploring (or a uniform
    /// move with probability `explore_epsilon`), the argmax when not.
    pub fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], explore: bool, rng: &mut R) -> Vec<f32> {
        let mut a = self
            .actor
            .forward(obs, &[], 1, &mut self.actor_tape)
            .to_vec();
        self.head
            .act(&mut a, explore.then_some(&mut self.noise), rng);
        a
    }

    /// Stores `t` if it is complete (its team action and, unless `done`, its next team action
    /// arrived); returns whether it was stored, counting a refused one in [`Self::skipped`].
    ///
    /// # Panics
    /// If a length does not match (observations, `[A]` own action, `[N x A]` team actions).
    pub fn store(&mut self, t: &MaacTransition<'_>) -> bool {
        let width = self.agents * self.action_dim;
        let own = self.own_block();
        let (joint, next) = match (t.joint, t.next_joint) {
            (Some(joint), Some(next)) => (joint, Some(next)),
            (Some(joint), None) if t.done => (joint, None),
            _ => {
                self.skipped += 1;
                return false;
            }
        };
        assert_eq!(
            joint.len(),
            width,
            "MAAC team action must be [{} x {}]",
            self.agents,
            self.action_dim
        );
        assert_eq!(
            t.action.len(),
            self.action_dim,
            "MAAC own action must be {} wide",
            self.action_dim
        );
        self.joint.clear();
        self.joint.extend_from_slice(joint);
        self.joint[own.clone()].copy_from_slice(t.action);
        self.next_joint.clear();
        match next {
            Some(next) => {
                assert_eq!(
                    next.len(),
                    width,
                    "MAAC next team action must be [{} x {}]",
                    self.agents,
                    self.action_dim
                );
                self.next_joint.extend_from_slice(next);
            }
            None => self.next_joint.resize(width, 0.0),
        }
        self.next_joint[own].fill(0.0);
        self.replay.push(&Transition {
            obs: t.obs,
            action: t.action,
            coord: &self.joint,
            reward: t.reward * self.reward_scale,
            next_obs: t.next_obs,
            next_coord: &self.next_joint,
            done: t.done,
        });
        self.stored += 1;
        true
    }

    /// [`Self::store`], then [`Self::update`] only if the transition was stored: an
    /// incomplete step is skipped whole, as the paper's isolated UAV.
    pub fn step<R: Rng + ?Sized>(&mut self, t: &MaacTransition<'_>, rng: &mut R) -> MaacStep {
        if !self.store(t) {
            return MaacStep::Skipped;
        }
        match self.update(rng) {
            Some(stats) => MaacStep::Updated(stats),
            None => MaacStep::Stored,
        }
    }

    /// One critic step, one actor step and the soft target updates on a minibatch drawn with
    /// `rng`; `None` (and no draw) while the buffer holds less than a batch.
    pub fn update<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Option<UpdateStats> {
        if !self.ready() {
            return None;
        }
        self.replay
            .sample_into(self.batch_size, rng, &mut self.batch);
        let len = self.batch.size * self.action_dim;
        self.head.draw(len, rng);
        let (critic_loss, critic_grad_norm) = self.critic_step();
        self.critic_updates += 1;
        if !self.critic_updates.is_multiple_of(self.policy_delay as u64) {
            // TD3's delay: the actor and both targets wait for the next policy update.
            return Some(UpdateStats {
                critic_loss,
                actor_q: 0.0,
                critic_grad_norm,
                actor_grad_norm: 0.0,
            });
        }
        let actor_q = self.actor_gradient();
        let actor_grad_norm = self
            .actor_adam
            .step_network(&mut self.actor, &self.actor_grads)
            .grad_norm;
        soft_update(&mut self.target_actor, &self.actor, self.tau);
        soft_update(&mut self.target_critic, &self.critic, self.tau);
        Some(UpdateStats {
            critic_loss,
            actor_q,
            critic_grad_norm,
            actor_grad_norm,
        })
    }

    /// The columns of this UAV's block in a team action row.
    fn own_block(&self) -> Range<usize> {
        self.uav * self.action_dim..(self.uav + 1) * self.action_dim
    }

    /// `y = r + gamma (1 - done) Q'(o', A')` for `batch` into `self.target`; the own next
    /// action with the minibatch's draws, or (`greedy`) without any.
    fn td_targets(&mut self, batch: &Batch, greedy: bool) {
        let n = batch.size;
        let k = self.action_dim;
        let own = self.own_block();
        let width = self.agents * k;
        let next_own =
            self.target_actor
                .forward(&batch.next_obs, &[], n, &mut self.target_actor_tape);
        if greedy {
            self.next_own = self.head.greedy_actions(next_own, k);
        } else {
            self.head.target_actions(next_own, k, &mut self.next_own);
        }
        with_own_block(
            &mut self.joint,
            &batch.next_coord,
            &self.next_own,
            width,
            own,
        );
        let next_q = self.target_critic.forward(
            &batch.next_obs,
            &self.joint,
            n,
            &mut self.target_critic_tape,
        );
        self.target.clear();
        self.target.extend(
            batch
                .reward
                .iter()
                .zip(&batch.done)
                .zip(next_q)
                .map(|((&r, &d), &q)| r + self.gamma * (1.0 - d) * q),
        );
    }

    /// Critic step on `self.batch`; returns (loss before the step, gradient norm).
    fn critic_step(&mut self) -> (f32, f32) {
        let batch = std::mem::take(&mut self.batch);
        self.td_targets(&batch, false);
        let n = batch.size;
        let q = self
            .critic
            .forward(&batch.obs, &batch.coord, n, &mut self.critic_tape);
        let inv = 1.0 / n as f32;
        let mut loss = 0.0f64;
        self.d_q.clear();
        for (&q, &y) in q.iter().zip(&self.target) {
            let e = q - y;
            loss += f64::from(e * e);
            self.d_q.push(2.0 * e * inv);
        }
        self.batch = batch;
        self.critic_grads.zero();
        self.critic.backward(
            &mut self.critic_tape,
            &self.d_q,
            Some(&mut self.critic_grads),
            CriticWrt::Params,
        );
        let step = self
            .critic_adam
            .step_network(&mut self.critic, &self.critic_grads);
        ((loss * f64::from(inv)) as f32, step.grad_norm)
    }

    /// Fills `self.actor_grads` with `d/dtheta` of `-mean Q(o, A with block i = mu(o))` over
    /// `self.batch` (only the own block of `dQ/dA` flows into the actor); returns the mean Q.
    fn actor_gradient(&mut self) -> f32 {
        let b = &self.batch;
        let n = b.size;
        let own = self.own_block();
        let k = self.action_dim;
        let width = self.agents * k;
        let a = self.actor.forward(&b.obs, &[], n, &mut self.actor_tape);
        // the Gumbel head: Q at a straight-through sample of the logits
        let a = self.head.actor_actions(a, k);
        with_own_block(&mut self.joint, &b.coord, a, width, own.clone());
        let q = self
            .critic
            .forward(&b.obs, &self.joint, n, &mut self.critic_tape);
        let mean_q = q.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64;
        let dq = self.critic.action_gradient(&mut self.critic_tape);
        let inv = 1.0 / n as f32;
        self.d_action.clear();
        for row in dq.chunks_exact(width) {
            self.d_action
                .extend(row[own.clone()].iter().map(|g| -g * inv));
        }
        self.head.actor_backward(&mut self.d_action, k, inv);
        self.actor_grads.zero();
        self.actor.backward_regularized(
            &mut self.actor_tape,
            &self.d_action,
            &mut self.actor_grads,
            self.preact_l2,
        );
        mean_q as f32
    }

    /// The actor gradient of [`Self::update`] on `batch` without stepping; for tests.
    #[cfg(test)]
    pub(crate) fn actor_gradient_on(&mut self, batch: &Batch) -> Gradients {
        self.batch.clone_from(batch);
        self.actor_gradient();
        self.actor_grads.clone()
    }

    /// The actor step of [`Self::update`] alone on `batch` (critic untouched); for tests.
    #[cfg(test)]
    pub(crate) fn actor_step_on(&mut self, batch: &Batch) {
        self.batch.clone_from(batch);
        self.actor_gradient();
        self.actor_adam
            .step_network(&mut self.actor, &self.actor_grads);
    }

    /// Mean `Q(o, A with block i = mu(o))` over `batch` rows of `obs` and stored team actions
    /// `joint` (no parameter change); for tests and logs.
    pub fn mean_q(&mut self, obs: &[f32], joint: &[f32], batch: usize) -> f32 {
        let own = self.own_block();
        let width = self.agents * self.action_dim;
        let a = self.actor.forward(obs, &[], batch, &mut self.actor_tape);
        let a = self.head.greedy_actions(a, self.action_dim);
        with_own_block(&mut self.joint, joint, &a, width, own);
        let q = self
            .critic
            .forward(obs, &self.joint, batch, &mut self.critic_tape);
        (q.iter().map(|&v| f64::from(v)).sum::<f64>() / batch as f64) as f32
    }

    /// Mean squared TD error on `batch` (a sample of [`Self::replay`]) without stepping or
    /// drawing (the own next action without smoothing noise, a Gumbel head's argmax); for tests
    /// and logs.
    pub fn td_loss(&mut self, batch: &Batch) -> f32 {
        self.td_targets(batch, true);
        let q = self
            .critic
            .forward(&batch.obs, &batch.coord, batch.size, &mut self.critic_tape);
        let s: f64 = q
            .iter()
            .zip(&self.target)
            .map(|(&q, &y)| f64::from((q - y) * (q - y)))
            .sum();
        (s / batch.size as f64) as f32
    }
}
