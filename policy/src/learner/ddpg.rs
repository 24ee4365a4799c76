//! [`DdpgCore`]: the DDPG machinery the two DDPG-style learners share ([`super::UavLearner`],
//! HMAAC's, and [`super::MaacLearner`], MAAC's): actor, critic, their targets, two Adams, OU
//! noise, replay and the actor head, and the pieces of one update (the minibatch and its draws,
//! the TD targets, the critic's regression, the actor's gradient and step, the soft target
//! updates).
//!
//! The two learners differ in the critic's action input, [`CriticAction`]: HMAAC's critic
//! `Q_i(o_i, a_i)` takes the own action and its actor `mu_i(o_i, a_c)` the coordination action
//! held in the replay's `coord` columns; MAAC's critic `Q_i(o_i, a_1..a_N)` takes the team's
//! action held there, with the own block from the actor `mu_i(o_i)`. An update may carry a
//! second critic ([`TwinCritic`], HMAAC's `twin_critics`) and its own actor step (HMAAC's
//! expected gradient, [`super::expected`]).
//!
//! One update ([`DdpgCore::update`]), in the order of its floating-point operations and random
//! draws: the minibatch, the head's draws for it, the TD targets
//! `y = r + gamma (1 - done) Q'(o', a')` (the smaller of the two target values with a twin), one
//! Adam step of the critic (then of the twin) on `mean (Q - y)^2`; every `policy_delay`-th
//! update, the actor step and the soft updates of the target actor and the target critics.

use rand::Rng;

use crate::actor::{Actor, ActorTape};
use crate::adam::Adam;
use crate::config::NetConfig;
use crate::critic::{Critic, CriticTape, CriticWrt};
use crate::network::{Gradients, Network};
use crate::noise::OuNoise;
use crate::replay::{Batch, ReplayBuffer, Transition, TransitionDims};
use crate::target::{hard_update, soft_update};

use super::critic_action::CriticAction;
use super::head::DdpgHead;
use super::twin::TwinCritic;

/// What one update of a DDPG-style learner did ([`super::UavLearner::update`],
/// [`super::MaacLearner::update`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    /// Mean squared TD error of the critic before its step (eq. 6).
    pub critic_loss: f32,
    /// Mean `Q(o, mu(o, a_c))` over the batch before the actor step (eq. 2 ascends it).
    pub actor_q: f32,
    /// Critic gradient norm before clipping.
    pub critic_grad_norm: f32,
    /// Actor gradient norm before clipping.
    pub actor_grad_norm: f32,
}

impl UpdateStats {
    /// The stats of an update that stepped the critic alone (`actor_q` and `actor_grad_norm` 0).
    fn critic_only(critic_loss: f32, critic_grad_norm: f32) -> Self {
        Self {
            critic_loss,
            actor_q: 0.0,
            critic_grad_norm,
            actor_grad_norm: 0.0,
        }
    }
}

/// Actor, critic, targets, optimisers, exploration noise, replay and actor head of one
/// DDPG-style learner, with the scratch of its updates.
#[derive(Debug, Clone)]
pub(super) struct DdpgCore {
    pub(super) actor: Actor,
    pub(super) critic: Critic,
    pub(super) target_actor: Actor,
    pub(super) target_critic: Critic,
    pub(super) actor_adam: Adam,
    pub(super) critic_adam: Adam,
    actor_grads: Gradients,
    critic_grads: Gradients,
    noise: OuNoise,
    replay: ReplayBuffer,
    /// The minibatch of the current update.
    pub(super) batch: Batch,
    /// The actor's output head (tanh or Gumbel-softmax) with its minibatch draws.
    pub(super) head: DdpgHead,
    critic_action: CriticAction,
    gamma: f32,
    tau: f32,
    preact_l2: f32,
    reward_scale: f32,
    batch_size: usize,
    policy_delay: usize,
    /// Critic updates so far (the policy delay counts them).
    critic_updates: u64,
    pub(super) actor_tape: ActorTape,
    pub(super) critic_tape: CriticTape,
    target_actor_tape: ActorTape,
    target_critic_tape: CriticTape,
    /// The target actor's (smoothed or sampled) next own actions of the minibatch.
    next_action: Vec<f32>,
    /// The critic's action input when it is built (the team's action with the own block).
    critic_input: Vec<f32>,
    /// The TD targets of the minibatch.
    target: Vec<f32>,
    d_q: Vec<f32>,
    /// The actor loss's gradient at the actor's outputs.
    pub(super) d_action: Vec<f32>,
}

impl DdpgCore {
    /// The networks for `obs_dim` observations and `action_dim` continuous actions with the
    /// critic action input `critic_action`, with the sizes, rates, noise and replay of `config`
    /// (the actor's second input is `config.coord_dim` wide for [`CriticAction::Own`], absent
    /// for [`CriticAction::Team`]); the actor is drawn from `rng` first, then the critic, and
    /// the targets start as copies of them.
    pub(super) fn new<R: Rng + ?Sized>(
        config: &NetConfig,
        obs_dim: usize,
        action_dim: usize,
        critic_action: CriticAction,
        rng: &mut R,
    ) -> Self {
        // what the actor emits and the replay stores: the continuous action, or the one-hot
        let k = config.actor_head.output_dim(action_dim);
        let (actor_coord, coord) = match critic_action {
            CriticAction::Own => (config.coord_dim, config.coord_dim),
            CriticAction::Team { .. } => (0, critic_action.width(k)),
        };
        let actor = config.build_actor(obs_dim, actor_coord, k, rng);
        let critic = config.build_critic(obs_dim, critic_action.width(k), rng);
        let mut target_actor = actor.clone();
        let mut target_critic = critic.clone();
        hard_update(&mut target_actor, &actor);
        hard_update(&mut target_critic, &critic);
        let dims = TransitionDims {
            obs: obs_dim,
            action: k,
            coord,
        };
        Self {
            actor_adam: Adam::for_network(config.actor_adam, &actor),
            critic_adam: Adam::for_network(config.critic_adam, &critic),
            actor_grads: actor.zero_gradients(),
            critic_grads: critic.zero_gradients(),
            noise: OuNoise::new(k, config.ou),
            replay: ReplayBuffer::new(dims, config.replay_capacity),
            batch: Batch::default(),
            head: DdpgHead::new(config),
            critic_action,
            gamma: config.gamma,
            tau: config.tau,
            preact_l2: config.actor_preact_l2,
            reward_scale: config.reward_scale,
            batch_size: config.batch_size,
            policy_delay: config.policy_delay,
            critic_updates: 0,
            actor,
            critic,
            target_actor,
            target_critic,
            actor_tape: ActorTape::default(),
            critic_tape: CriticTape::default(),
            target_actor_tape: ActorTape::default(),
            target_critic_tape: CriticTape::default(),
            next_action: Vec::new(),
            critic_input: Vec::new(),
            target: Vec::new(),
            d_q: Vec::new(),
            d_action: Vec::new(),
        }
    }

    /// Width of one stored action: the continuous action, or the Gumbel head's one-hot.
    pub(super) fn action_dim(&self) -> usize {
        self.actor.dims().action
    }
    /// The critic's action input.
    pub(super) fn critic_action(&self) -> CriticAction {
        self.critic_action
    }
    /// The local replay.
    pub(super) fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }
    /// Minibatch size of an update.
    pub(super) fn batch_size(&self) -> usize {
        self.batch_size
    }
    /// Whether the buffer holds at least one minibatch (so an update will step).
    pub(super) fn ready(&self) -> bool {
        self.replay.len() >= self.batch_size
    }

    /// Restarts the exploration noise.
    pub(super) fn reset_noise(&mut self) {
        self.noise.reset();
    }

    /// A fresh noise process of this learner's kind (one per UAV when the learner is shared).
    pub(super) fn new_noise(&self) -> OuNoise {
        let mut n = self.noise.clone();
        n.reset();
        n
    }

    /// The action of one row (`obs`, and `coord` the actor's second input): the actor's output
    /// through the head, exploring with `noise` when given ([`DdpgHead::act`]).
    pub(super) fn act_with_noise<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        coord: &[f32],
        noise: Option<&mut OuNoise>,
        rng: &mut R,
    ) -> Vec<f32> {
        act_row(
            (&self.actor, &mut self.actor_tape, &mut self.head),
            (obs, coord),
            noise,
            rng,
        )
    }

    /// [`Self::act_with_noise`] with this learner's own noise process when `explore` (the OU
    /// process advances only then).
    pub(super) fn act<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        coord: &[f32],
        explore: bool,
        rng: &mut R,
    ) -> Vec<f32> {
        act_row(
            (&self.actor, &mut self.actor_tape, &mut self.head),
            (obs, coord),
            explore.then_some(&mut self.noise),
            rng,
        )
    }

    /// Stores one transition in the replay, its reward multiplied by `reward_scale`.
    pub(super) fn store(&mut self, transition: &Transition<'_>) {
        if self.reward_scale == 1.0 {
            self.replay.push(transition);
        } else {
            self.replay.push(&Transition {
                reward: transition.reward * self.reward_scale,
                ..*transition
            });
        }
    }

    /// One update on a minibatch drawn with `rng`: the critic step (and `twin`'s), then, every
    /// `policy_delay`-th update, `actor_step` (on [`Self::batch`], returning the mean Q before
    /// it and the gradient norm) and the soft target updates; `None` (and no draw) while the
    /// buffer holds less than a batch.
    pub(super) fn update<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        mut twin: Option<&mut TwinCritic>,
        actor_step: impl FnOnce(&mut Self) -> (f32, f32),
    ) -> Option<UpdateStats> {
        if !self.sample(rng) {
            return None;
        }
        let (critic_loss, critic_grad_norm) = self.critic_step(twin.as_deref_mut());
        self.critic_updates += 1;
        if !self.critic_updates.is_multiple_of(self.policy_delay as u64) {
            // TD3's delay: the actor and both targets wait for the next policy update.
            return Some(UpdateStats::critic_only(critic_loss, critic_grad_norm));
        }
        let (actor_q, actor_grad_norm) = actor_step(self);
        soft_update(&mut self.target_actor, &self.actor, self.tau);
        self.soft_update_critics(twin);
        Some(UpdateStats {
            critic_loss,
            critic_grad_norm,
            actor_q,
            actor_grad_norm,
        })
    }

    /// The critic half of [`Self::update`] alone: the critic step (and `twin`'s) on a minibatch
    /// drawn with `rng` and the soft updates of the target critics; the actor, its target and
    /// the policy delay's count are untouched. `None` (and no draw) while the buffer holds less
    /// than a batch.
    pub(super) fn update_critic<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        mut twin: Option<&mut TwinCritic>,
    ) -> Option<UpdateStats> {
        if !self.sample(rng) {
            return None;
        }
        let (critic_loss, critic_grad_norm) = self.critic_step(twin.as_deref_mut());
        self.soft_update_critics(twin);
        Some(UpdateStats::critic_only(critic_loss, critic_grad_norm))
    }

    /// Draws the minibatch into [`Self::batch`] and the head's noise for its actions; `false`
    /// (and no draw) while the buffer holds less than a batch.
    fn sample<R: Rng + ?Sized>(&mut self, rng: &mut R) -> bool {
        if !self.ready() {
            return false;
        }
        self.replay
            .sample_into(self.batch_size, rng, &mut self.batch);
        self.head.draw(self.batch.action.len(), rng);
        true
    }

    /// The soft target updates of the critic (and of `twin`).
    fn soft_update_critics(&mut self, twin: Option<&mut TwinCritic>) {
        soft_update(&mut self.target_critic, &self.critic, self.tau);
        if let Some(t) = twin {
            t.soft_update(self.tau);
        }
    }

    /// Critic step on [`Self::batch`] (and `twin`'s on the same rows and targets); returns the
    /// first critic's (loss before the step, gradient norm).
    fn critic_step(&mut self, mut twin: Option<&mut TwinCritic>) -> (f32, f32) {
        let batch = std::mem::take(&mut self.batch);
        self.td_targets(&batch, false, twin.as_deref_mut());
        let action = self.critic_action.stored(&batch);
        let first = regress(
            (&mut self.critic, &mut self.critic_adam),
            (&mut self.critic_grads, &mut self.critic_tape),
            (&batch.obs, action, batch.size),
            &self.target,
            &mut self.d_q,
        );
        if let Some(t) = twin {
            t.regress(
                (&batch.obs, action, batch.size),
                &self.target,
                &mut self.d_q,
            );
        }
        self.batch = batch;
        first
    }

    /// `y = r + gamma (1 - done) Q'(o', a')` for `batch` into `self.target`: `a'` the target
    /// actor's next own action with the minibatch's draws or, `greedy`, without any (a Gumbel
    /// head's argmax), beside the stored next `coord`; with `twin`, `Q'` is the smaller of the
    /// two target critics' values (clipped double Q).
    fn td_targets(&mut self, batch: &Batch, greedy: bool, twin: Option<&mut TwinCritic>) {
        let n = batch.size;
        let k = self.action_dim();
        let next = self.target_actor.forward(
            &batch.next_obs,
            self.critic_action.actor_input(&batch.next_coord),
            n,
            &mut self.target_actor_tape,
        );
        if greedy {
            self.next_action = self.head.greedy_actions(next, k);
        } else {
            self.head.target_actions(next, k, &mut self.next_action);
        }
        let next_action = self.critic_action.input(
            &self.next_action,
            &batch.next_coord,
            k,
            &mut self.critic_input,
        );
        let next_q = self.target_critic.forward(
            &batch.next_obs,
            next_action,
            n,
            &mut self.target_critic_tape,
        );
        self.target.clear();
        self.target.extend_from_slice(next_q);
        if let Some(t) = twin {
            t.clip_targets(&batch.next_obs, next_action, n, &mut self.target);
        }
        for ((y, &r), &d) in self.target.iter_mut().zip(&batch.reward).zip(&batch.done) {
            *y = r + self.gamma * (1.0 - d) * *y;
        }
    }

    /// The actor step on [`Self::batch`] (loss `-mean Q(o, mu) + preact_l2 * mean(z^2)`, `z`
    /// the head's pre-activations, the Gumbel head's `Q` at a straight-through sample); returns
    /// (mean Q before the step, gradient norm).
    pub(super) fn actor_step(&mut self) -> (f32, f32) {
        let mean_q = self.actor_gradient();
        (mean_q, self.step_actor())
    }

    /// Fills the actor's gradients with `d/dtheta` of the loss of [`Self::actor_step`] on
    /// [`Self::batch`] (only the own block of `dQ/da` flows into the actor); returns the mean Q.
    pub(super) fn actor_gradient(&mut self) -> f32 {
        let b = &self.batch;
        let n = b.size;
        let k = self.action_dim();
        let a = self.actor.forward(
            &b.obs,
            self.critic_action.actor_input(&b.coord),
            n,
            &mut self.actor_tape,
        );
        // the Gumbel head: Q at a straight-through sample of the logits
        let a = self.head.actor_actions(a, k);
        let a = self
            .critic_action
            .input(a, &b.coord, k, &mut self.critic_input);
        let q = self.critic.forward(&b.obs, a, n, &mut self.critic_tape);
        let mean_q = mean(q, n);
        let dq = self.critic.action_gradient(&mut self.critic_tape);
        let inv = 1.0 / n as f32;
        self.critic_action
            .own_gradient(dq, k, inv, &mut self.d_action);
        self.head.actor_backward(&mut self.d_action, k, inv);
        self.backprop_actor();
        mean_q as f32
    }

    /// Back-propagates [`Self::d_action`] (the loss gradient at the actor's outputs of the last
    /// forward pass on the actor tape) with the pre-activation regulariser into the actor's
    /// gradients.
    pub(super) fn backprop_actor(&mut self) {
        self.actor_grads.zero();
        self.actor.backward_regularized(
            &mut self.actor_tape,
            &self.d_action,
            &mut self.actor_grads,
            self.preact_l2,
        );
    }

    /// The actor's Adam step on its gradients; returns the gradient norm.
    pub(super) fn step_actor(&mut self) -> f32 {
        self.actor_adam
            .step_network(&mut self.actor, &self.actor_grads)
            .grad_norm
    }

    /// The actor's gradients of the last [`Self::actor_gradient`]; for tests.
    #[cfg(test)]
    pub(super) fn actor_grads(&self) -> &Gradients {
        &self.actor_grads
    }

    /// Mean `Q(o, mu)` over `n` rows of `obs` and `coord` with a head's noise-free actions (no
    /// parameter change).
    pub(super) fn mean_q(&mut self, obs: &[f32], coord: &[f32], n: usize) -> f32 {
        let k = self.action_dim();
        let a = self.actor.forward(
            obs,
            self.critic_action.actor_input(coord),
            n,
            &mut self.actor_tape,
        );
        // a Gumbel head: Q at the argmax one-hot
        let a = self.head.greedy_actions(a, k);
        let a = self
            .critic_action
            .input(&a, coord, k, &mut self.critic_input);
        let q = self.critic.forward(obs, a, n, &mut self.critic_tape);
        mean(q, n) as f32
    }

    /// Mean squared TD error on `batch` without stepping or drawing (the next own action
    /// without smoothing noise, a Gumbel head's argmax; the first critic's targets alone).
    pub(super) fn td_loss(&mut self, batch: &Batch) -> f32 {
        self.td_targets(batch, true, None);
        let q = self.critic.forward(
            &batch.obs,
            self.critic_action.stored(batch),
            batch.size,
            &mut self.critic_tape,
        );
        let s: f64 = q
            .iter()
            .zip(&self.target)
            .map(|(&q, &y)| f64::from((q - y) * (q - y)))
            .sum();
        (s / batch.size as f64) as f32
    }
}

/// The action of one row: `actor`'s output for `obs` and `coord` through `head`, exploring with
/// `noise` when given ([`DdpgHead::act`]).
fn act_row<R: Rng + ?Sized>(
    (actor, tape, head): (&Actor, &mut ActorTape, &mut DdpgHead),
    (obs, coord): (&[f32], &[f32]),
    noise: Option<&mut OuNoise>,
    rng: &mut R,
) -> Vec<f32> {
    let mut a = actor.forward(obs, coord, 1, tape).to_vec();
    head.act(&mut a, noise, rng);
    a
}

/// The mean of the `n` values `q`, summed in `f64`.
fn mean(q: &[f32], n: usize) -> f64 {
    q.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64
}

/// One Adam step of `critic` toward the targets `y` on the rows `(obs, action, n)`, the loss
/// `mean (Q - y)^2`; returns (that loss before the step, gradient norm). `d_q` is scratch.
pub(super) fn regress(
    (critic, adam): (&mut Critic, &mut Adam),
    (grads, tape): (&mut Gradients, &mut CriticTape),
    (obs, action, n): (&[f32], &[f32], usize),
    y: &[f32],
    d_q: &mut Vec<f32>,
) -> (f32, f32) {
    let q = critic.forward(obs, action, n, tape);
    let inv = 1.0 / n as f32;
    let mut loss = 0.0f64;
    d_q.clear();
    for (&q, &y) in q.iter().zip(y) {
        let e = q - y;
        loss += f64::from(e * e);
        d_q.push(2.0 * e * inv);
    }
    grads.zero();
    critic.backward(tape, d_q, Some(grads), CriticWrt::Params);
    let step = adam.step_network(critic, grads);
    ((loss * f64::from(inv)) as f32, step.grad_norm)
}
