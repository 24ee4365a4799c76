//! [`UavLearner`]: one UAV's half of HMAAC.

use rand::Rng;

use crate::actor::{Actor, ActorTape};
use crate::adam::Adam;
use crate::checkpoint::run::{AgentNames, AgentNet};
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::config::{DiscreteActorGradient, NetConfig};
use crate::coordination::coord_gradient;
use crate::critic::{Critic, CriticTape, CriticWrt};
use crate::gumbel::{GumbelSoftmax, GumbelTape};
use crate::network::{Gradients, Network};
use crate::noise::OuNoise;
use crate::replay::{Batch, ReplayBuffer, Transition, TransitionDims};
use crate::target::{hard_update, soft_update};

use super::head::DdpgHead;

/// What one [`UavLearner::update`] did.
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

/// The second critic of [`NetConfig::twin_critics`]: its own target, optimiser and tapes.
#[derive(Debug, Clone)]
struct TwinCritic {
    critic: Critic,
    target: Critic,
    adam: Adam,
    grads: Gradients,
    tape: CriticTape,
    target_tape: CriticTape,
}

/// One UAV's learner: actor, critic, targets, optimisers, exploration noise and replay.
///
/// Transitions are `<o, a, a_c, r, o', a_c', done>` where `a_c` is the coordination action the
/// UAV acted on (the latest it held) and `a_c'` the one it holds at the next step; `done` marks
/// true terminal states only (a horizon cut-off still bootstraps).
#[derive(Debug, Clone)]
pub struct UavLearner {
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
    tau: f32,
    preact_l2: f32,
    reward_scale: f32,
    batch_size: usize,
    actor_tape: ActorTape,
    critic_tape: CriticTape,
    target_actor_tape: ActorTape,
    target_critic_tape: CriticTape,
    d_q: Vec<f32>,
    d_action: Vec<f32>,
    /// The target actor's (smoothed) next actions of the minibatch.
    next_action: Vec<f32>,
    target: Vec<f32>,
    /// The actor's output head: tanh or Gumbel-softmax, with its minibatch draws.
    head: DdpgHead,
    /// The straight-through tape of [`Self::coord_gradient`].
    coord_tape: GumbelTape,
    /// The configured learning rates (actor, critic), which [`Self::set_lr_scale`] scales.
    base_lr: (f32, f32),
    /// The second critic (`twin_critics`), `None` for the paper's one.
    twin: Option<Box<TwinCritic>>,
    /// A Gumbel head's actor step takes the expected gradient over every move
    /// (`discrete_actor_gradient = "expected"`).
    expected_gradient: bool,
    /// Scratch of the expected gradient: every row's observation `K` times, the `K` one-hots,
    /// the logits and their gradient.
    every_move_obs: Vec<f32>,
    every_move: Vec<f32>,
    logits: Vec<f32>,
    probs: Vec<f32>,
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
        let coord = config.coord_dim;
        // the critic takes what the actor emits: a continuous action, or the (relaxed) one-hot
        let action_dim = config.actor_head.output_dim(action_dim);
        let actor = config.build_actor(obs_dim, coord, action_dim, rng);
        let critic = config.build_critic(obs_dim, action_dim, rng);
        let mut target_actor = actor.clone();
        let mut target_critic = critic.clone();
        hard_update(&mut target_actor, &actor);
        hard_update(&mut target_critic, &critic);
        // drawn after the first critic, so a learner without a twin draws what it always did
        let twin = config.twin_critics.then(|| {
            let critic = config.build_critic(obs_dim, action_dim, rng);
            Box::new(TwinCritic {
                target: critic.clone(),
                adam: Adam::for_network(config.critic_adam, &critic),
                grads: critic.zero_gradients(),
                critic,
                tape: CriticTape::default(),
                target_tape: CriticTape::default(),
            })
        });
        let dims = TransitionDims {
            obs: obs_dim,
            action: action_dim,
            coord,
        };
        Self {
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
            tau: config.tau,
            preact_l2: config.actor_preact_l2,
            reward_scale: config.reward_scale,
            batch_size: config.batch_size,
            actor,
            critic,
            target_actor,
            target_critic,
            actor_tape: ActorTape::default(),
            critic_tape: CriticTape::default(),
            target_actor_tape: ActorTape::default(),
            target_critic_tape: CriticTape::default(),
            d_q: Vec::new(),
            d_action: Vec::new(),
            next_action: Vec::new(),
            target: Vec::new(),
            head: DdpgHead::new(config),
            coord_tape: GumbelTape::default(),
            base_lr: (config.actor_adam.lr, config.critic_adam.lr),
            twin,
            expected_gradient: matches!(config.actor_head, crate::config::ActorHead::Gumbel { .. })
                && config.discrete_actor_gradient == DiscreteActorGradient::Expected,
            every_move_obs: Vec::new(),
            every_move: Vec::new(),
            logits: Vec::new(),
            probs: Vec::new(),
        }
    }

    /// Width of the stored action: 3 continuous values, or the Gumbel head's one-hot.
    pub fn action_dim(&self) -> usize {
        self.actor.dims().action
    }

    /// The online actor.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }
    /// The online actor, mutable (checkpoint loading).
    pub fn actor_mut(&mut self) -> &mut Actor {
        &mut self.actor
    }
    /// The online critic.
    pub fn critic(&self) -> &Critic {
        &self.critic
    }
    /// The online critic, mutable (checkpoint loading).
    pub fn critic_mut(&mut self) -> &mut Critic {
        &mut self.critic
    }
    /// The target actor `mu'`.
    pub fn target_actor(&self) -> &Actor {
        &self.target_actor
    }
    /// The target critic `Q'`.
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
        let [actor, critic, target_actor, target_critic] = names;
        [
            LoadEntry {
                name: actor,
                network: &mut self.actor,
                optimizer: optimizers.then_some(&mut self.actor_adam),
            },
            LoadEntry {
                name: critic,
                network: &mut self.critic,
                optimizer: optimizers.then_some(&mut self.critic_adam),
            },
            LoadEntry {
                name: target_actor,
                network: &mut self.target_actor,
                optimizer: None,
            },
            LoadEntry {
                name: target_critic,
                network: &mut self.target_critic,
                optimizer: None,
            },
        ]
    }

    /// The local replay `D_i`.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }
    /// Minibatch size of [`Self::update`].
    pub fn batch_size(&self) -> usize {
        self.batch_size
    }
    /// Whether the buffer holds at least one minibatch (so [`Self::update`] will step).
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.batch_size
    }

    /// Restarts the exploration noise (call at each episode start).
    pub fn reset_noise(&mut self) {
        self.noise.reset();
    }

    /// Sets the actor's and the critic's learning rates to `scale` times the configured ones
    /// (a schedule over the run; `1` restores them).
    pub fn set_lr_scale(&mut self, scale: f32) {
        self.actor_adam.set_lr(self.base_lr.0 * scale);
        self.critic_adam.set_lr(self.base_lr.1 * scale);
        if let Some(t) = &mut self.twin {
            t.adam.set_lr(self.base_lr.1 * scale);
        }
    }

    /// The second critic and its target (`twin_critics`), `None` for the paper's one critic.
    pub fn twin_critic(&self) -> Option<(&Critic, &Critic)> {
        self.twin.as_ref().map(|t| (&t.critic, &t.target))
    }

    /// This learner's networks for [`crate::checkpoint::save`] under `names` (roles
    /// [`crate::checkpoint::run::AgentNet::ALL`]: actor and critic with their Adam state, the
    /// targets without; then, with twin critics, [`AgentNet::TWIN`]).
    pub fn checkpoint_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
        let mut entries = super::entries::ddpg_save_entries(
            names,
            [
                &self.actor,
                &self.critic,
                &self.target_actor,
                &self.target_critic,
            ],
            [&self.actor_adam, &self.critic_adam],
        );
        if let Some(t) = &self.twin {
            let [critic, target] = AgentNet::TWIN.map(|r| names.get(r));
            entries.push(SaveEntry {
                name: critic,
                network: &t.critic,
                optimizer: Some(&t.adam),
            });
            entries.push(SaveEntry {
                name: target,
                network: &t.target,
                optimizer: None,
            });
        }
        entries
    }

    /// The same networks (and Adams) to fill with [`crate::checkpoint::load`]; replay and noise
    /// are not saved, so a resumed learner starts with an empty buffer.
    pub fn checkpoint_load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>> {
        let mut entries = super::entries::ddpg_load_entries(
            names,
            [
                &mut self.actor,
                &mut self.critic,
                &mut self.target_actor,
                &mut self.target_critic,
            ],
            [&mut self.actor_adam, &mut self.critic_adam],
        );
        if let Some(t) = &mut self.twin {
            let [critic, target] = AgentNet::TWIN.map(|r| names.get(r));
            entries.push(LoadEntry {
                name: critic,
                network: &mut t.critic,
                optimizer: Some(&mut t.adam),
            });
            entries.push(LoadEntry {
                name: target,
                network: &mut t.target,
                optimizer: None,
            });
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
        let config = *self.noise.config();
        let mut noise = std::mem::replace(&mut self.noise, OuNoise::new(0, config));
        let a = self.act_with_noise(obs, coord, explore.then_some(&mut noise), rng);
        self.noise = noise;
        a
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
        let mut a = self
            .actor
            .forward(obs, coord, 1, &mut self.actor_tape)
            .to_vec();
        self.head.act(&mut a, noise, rng);
        a
    }

    /// A fresh noise process of this learner's kind (one per UAV when the learner is shared).
    pub fn new_noise(&self) -> OuNoise {
        let mut n = self.noise.clone();
        n.reset();
        n
    }

    /// Stores one transition in `D_i`, its reward multiplied by the configured `reward_scale`.
    pub fn store(&mut self, transition: &Transition<'_>) {
        if self.reward_scale == 1.0 {
            self.replay.push(transition);
        } else {
            self.replay.push(&Transition {
                reward: transition.reward * self.reward_scale,
                ..*transition
            });
        }
    }

    /// One critic step (eqs. 6-7), one actor step (eq. 2) and the soft target updates on a
    /// minibatch drawn with `rng`; `None` (and no draw) while the buffer holds less than a batch.
    ///
    /// Target: `y = r + gamma (1 - done) Q'(o', mu'(o', a_c'))` with `a_c'` the stored next
    /// coordination action. Actor: ascend `Q(o, mu(o, a_c))` with `a_c` from the buffer.
    pub fn update<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Option<UpdateStats> {
        if !self.ready() {
            return None;
        }
        self.replay
            .sample_into(self.batch_size, rng, &mut self.batch);
        self.head.draw(self.batch.action.len(), rng);
        let (critic_loss, critic_grad_norm) = self.critic_step();
        self.critic_updates += 1;
        if !self.critic_updates.is_multiple_of(self.policy_delay as u64) {
            // TD3's delay: the actor and both targets wait for the next policy update.
            return Some(UpdateStats {
                critic_loss,
                critic_grad_norm,
                actor_q: 0.0,
                actor_grad_norm: 0.0,
            });
        }
        let (actor_q, actor_grad_norm) = self.actor_step();
        soft_update(&mut self.target_actor, &self.actor, self.tau);
        self.soft_update_critics();
        Some(UpdateStats {
            critic_loss,
            critic_grad_norm,
            actor_q,
            actor_grad_norm,
        })
    }

    /// The critic half of [`Self::update`] alone: one critic step (eqs. 6-7) on a minibatch
    /// drawn with `rng` and the soft update of the target critic; the actor and its target are
    /// untouched (for a UAV that flies a fixed actor and fine-tunes only its critic).
    /// `actor_q` and `actor_grad_norm` of the result are 0. `None` (and no draw) while the
    /// buffer holds less than a batch.
    pub fn update_critic<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Option<UpdateStats> {
        if !self.ready() {
            return None;
        }
        self.replay
            .sample_into(self.batch_size, rng, &mut self.batch);
        self.head.draw(self.batch.action.len(), rng);
        let (critic_loss, critic_grad_norm) = self.critic_step();
        self.soft_update_critics();
        Some(UpdateStats {
            critic_loss,
            critic_grad_norm,
            actor_q: 0.0,
            actor_grad_norm: 0.0,
        })
    }

    /// The soft target updates of the critic (and of the twin).
    fn soft_update_critics(&mut self) {
        soft_update(&mut self.target_critic, &self.critic, self.tau);
        if let Some(t) = &mut self.twin {
            soft_update(&mut t.target, &t.critic, self.tau);
        }
    }

    /// Critic step on `self.batch` (and the twin's on the same rows and targets); returns the
    /// first critic's (loss before the step, gradient norm).
    fn critic_step(&mut self) -> (f32, f32) {
        let b = &self.batch;
        let n = b.size;
        let next_a =
            self.target_actor
                .forward(&b.next_obs, &b.next_coord, n, &mut self.target_actor_tape);
        // a' = the target actor's (smoothed) action, or a hard Gumbel sample of its logits
        let k = self.actor.dims().action;
        self.head.target_actions(next_a, k, &mut self.next_action);
        let next_q = self.target_critic.forward(
            &b.next_obs,
            &self.next_action,
            n,
            &mut self.target_critic_tape,
        );
        self.target.clear();
        self.target.extend_from_slice(next_q);
        if let Some(t) = &mut self.twin {
            // clipped double Q: bootstrap from the smaller of the two target values
            let twin_q = t
                .target
                .forward(&b.next_obs, &self.next_action, n, &mut t.target_tape);
            for (q, &q2) in self.target.iter_mut().zip(twin_q) {
                *q = q.min(q2);
            }
        }
        for ((y, &r), &d) in self.target.iter_mut().zip(&b.reward).zip(&b.done) {
            *y = r + self.gamma * (1.0 - d) * *y;
        }
        let first = regress(
            &mut self.critic,
            &mut self.critic_adam,
            &mut self.critic_grads,
            &mut self.critic_tape,
            (&b.obs, &b.action, n),
            &self.target,
            &mut self.d_q,
        );
        if let Some(t) = &mut self.twin {
            regress(
                &mut t.critic,
                &mut t.adam,
                &mut t.grads,
                &mut t.tape,
                (&b.obs, &b.action, n),
                &self.target,
                &mut self.d_q,
            );
        }
        first
    }

    /// The critic's value of every one of the `k` moves for each of the `n` observations
    /// `obs` (rows of `obs_dim`): `[n x k]`, row-major.
    fn every_move_q(&mut self, obs: &[f32], n: usize, k: usize) -> &[f32] {
        let d = obs.len() / n.max(1);
        self.every_move_obs.clear();
        self.every_move.clear();
        for row in obs.chunks_exact(d) {
            for j in 0..k {
                self.every_move_obs.extend_from_slice(row);
                self.every_move.extend((0..k).map(|m| f32::from(m == j)));
            }
        }
        self.critic.forward(
            &self.every_move_obs,
            &self.every_move,
            n * k,
            &mut self.critic_tape,
        )
    }

    /// `dL/dl` of `L = -(1/n) sum_rows sum_j p_j Q_j` (`p = softmax(l)`) into `self.d_action`:
    /// `-(1/n) p_j (Q_j - V)`, `V = sum_j p_j Q_j`; returns the mean `V`. `self.logits` holds the
    /// logits, `q` every move's value (`[n x k]`).
    fn expected_logit_gradient(&mut self, q: &[f32], n: usize, k: usize) -> f32 {
        let inv = 1.0 / n as f32;
        self.d_action.clear();
        self.probs.resize(k, 0.0);
        let mut mean_v = 0.0f64;
        for (l, qs) in self.logits.chunks_exact(k).zip(q.chunks_exact(k)) {
            crate::activation::softmax_rows(l, k, &mut self.probs);
            let v: f32 = self.probs.iter().zip(qs).map(|(&p, &q)| p * q).sum();
            mean_v += f64::from(v);
            self.d_action
                .extend(self.probs.iter().zip(qs).map(|(&p, &q)| -inv * p * (q - v)));
        }
        (mean_v / n as f64) as f32
    }

    /// The expected-gradient actor step (`discrete_actor_gradient = "expected"`): loss
    /// `-mean_rows sum_j pi_j Q(o, e_j) - alpha mean H(pi) + preact_l2 * mean(z^2)`.
    fn expected_actor_step(&mut self) -> (f32, f32) {
        let n = self.batch.size;
        let k = self.actor.dims().action;
        let logits =
            self.actor
                .forward(&self.batch.obs, &self.batch.coord, n, &mut self.actor_tape);
        self.logits.clear();
        self.logits.extend_from_slice(logits);
        let obs = std::mem::take(&mut self.batch.obs);
        let q = self.every_move_q(&obs, n, k).to_vec();
        self.batch.obs = obs;
        let mean_v = self.expected_logit_gradient(&q, n, k);
        let w = self.head.entropy_bonus() / n as f32;
        super::head::add_entropy_bonus(&self.logits, &mut self.d_action, k, w, &mut self.probs);
        let grad_norm = self.apply_actor_gradient();
        (mean_v, grad_norm)
    }

    /// Back-propagates `self.d_action` (the loss gradient at the actor's outputs) with the
    /// pre-activation regulariser and takes the actor's Adam step; returns the gradient norm.
    fn apply_actor_gradient(&mut self) -> f32 {
        self.actor_grads.zero();
        self.actor.backward_regularized(
            &mut self.actor_tape,
            &self.d_action,
            &mut self.actor_grads,
            self.preact_l2,
        );
        self.actor_adam
            .step_network(&mut self.actor, &self.actor_grads)
            .grad_norm
    }

    /// Actor step on `self.batch` (loss `-mean Q(o, mu(o, a_c)) + preact_l2 * mean(z^2)`, `z`
    /// the head's pre-activations); returns (mean Q before the step, gradient norm).
    fn actor_step(&mut self) -> (f32, f32) {
        if self.expected_gradient {
            return self.expected_actor_step();
        }
        let b = &self.batch;
        let n = b.size;
        let k = self.actor.dims().action;
        let a = self
            .actor
            .forward(&b.obs, &b.coord, n, &mut self.actor_tape);
        // the Gumbel head: Q at a straight-through sample of the logits
        let a = self.head.actor_actions(a, k);
        let q = self.critic.forward(&b.obs, a, n, &mut self.critic_tape);
        let mean_q = q.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64;
        let dq_da = self.critic.action_gradient(&mut self.critic_tape);
        let inv = 1.0 / n as f32;
        self.d_action.clear();
        self.d_action.extend(dq_da.iter().map(|g| -g * inv));
        self.head.actor_backward(&mut self.d_action, k, inv);
        let grad_norm = self.apply_actor_gradient();
        (mean_q as f32, grad_norm)
    }

    /// `g_i = dQ_i(o, mu_i(o, a_c))/da_c` for the current observation and held coordination
    /// action (eq. 5, UAV side): what a connected UAV uploads for the CP step that produced `a_c`.
    /// A Gumbel head is taken through its noise-free straight-through sample: `Q` at the
    /// argmax one-hot, the gradient through the softmax of the logits.
    pub fn coord_gradient(&mut self, obs: &[f32], coord: &[f32]) -> Vec<f32> {
        if self.expected_gradient {
            return self.expected_coord_gradients(obs, coord, 1);
        }
        let a = self.actor.forward(obs, coord, 1, &mut self.actor_tape);
        let Some(g) = self.head.gumbel() else {
            self.critic.forward(obs, a, 1, &mut self.critic_tape);
            return coord_gradient(
                &self.actor,
                &self.critic,
                &mut self.actor_tape,
                &mut self.critic_tape,
            )
            .to_vec();
        };
        let k = a.len();
        let zeros = vec![0.0; k];
        let hard = GumbelSoftmax { hard: true, ..g };
        let y = hard.forward_with_noise(a, &zeros, k, &mut self.coord_tape);
        self.critic.forward(obs, y, 1, &mut self.critic_tape);
        let dq_dy = self.critic.action_gradient(&mut self.critic_tape);
        let mut d_logits = vec![0.0; k];
        hard.backward(&self.coord_tape, dq_dy, &mut d_logits);
        self.actor
            .backward(
                &mut self.actor_tape,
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
        self.actor
            .params_mut()
            .copy_from_slice(other.actor.params());
        self.critic
            .params_mut()
            .copy_from_slice(other.critic.params());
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
        let k = self.actor.dims().action;
        let out = self.actor.forward(obs, coord, n, &mut self.actor_tape);
        out.chunks_exact(k)
            .zip(rows)
            .map(|(a, (noise, rng))| {
                let mut a = a.to_vec();
                self.head.act(&mut a, noise, rng);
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
        let (no, nc) = (obs.len() / n, coord.len() / n);
        if !self.expected_gradient {
            return obs
                .chunks_exact(no)
                .zip(coord.chunks_exact(nc))
                .flat_map(|(o, c)| self.coord_gradient(o, c))
                .collect();
        }
        self.expected_coord_gradients(obs, coord, n)
    }

    /// `d/da_c` of `sum_j pi_j(o, a_c) Q(o, e_j)` (the quantity the expected-gradient actor
    /// ascends) for each of `n` rows, `[n x k]`.
    fn expected_coord_gradients(&mut self, obs: &[f32], coord: &[f32], n: usize) -> Vec<f32> {
        let k = self.actor.dims().action;
        let logits = self.actor.forward(obs, coord, n, &mut self.actor_tape);
        self.logits.clear();
        self.logits.extend_from_slice(logits);
        let q = self.every_move_q(obs, n, k).to_vec();
        self.expected_logit_gradient(&q, n, k);
        // ascend (the loss gradient's sign flipped), and undo the mean over rows: each row is
        // its own UAV's gradient (for one row, exactly the negation)
        let scale = -(n as f32);
        let d: Vec<f32> = self.d_action.iter().map(|g| g * scale).collect();
        self.actor
            .backward(
                &mut self.actor_tape,
                &d,
                None,
                crate::actor::ActorWrt::Coord,
            )
            .coord
            .to_vec()
    }

    /// The actor step of [`Self::update`] alone on `batch` (critic untouched); for tests.
    #[cfg(test)]
    pub(crate) fn actor_step_on(&mut self, batch: &Batch) {
        self.batch.clone_from(batch);
        self.actor_step();
    }

    /// Mean `Q(o, mu(o, a_c))` over `batch` rows (no parameter change); for tests and logs.
    pub fn mean_q(&mut self, obs: &[f32], coord: &[f32], batch: usize) -> f32 {
        let a = self.actor.forward(obs, coord, batch, &mut self.actor_tape);
        // a Gumbel head: Q at the argmax one-hot
        let a = self.head.greedy_actions(a, self.actor.dims().action);
        let q = self.critic.forward(obs, &a, batch, &mut self.critic_tape);
        (q.iter().map(|&v| f64::from(v)).sum::<f64>() / batch as f64) as f32
    }

    /// Mean squared TD error (eqs. 6-7) on `batch` without stepping; for tests and logs.
    pub fn td_loss(&mut self, batch: &Batch) -> f32 {
        let n = batch.size;
        let next_a = self.target_actor.forward(
            &batch.next_obs,
            &batch.next_coord,
            n,
            &mut self.target_actor_tape,
        );
        // the Gumbel head: the argmax one-hot
        let next_a = self.head.greedy_actions(next_a, self.actor.dims().action);
        let next_q =
            self.target_critic
                .forward(&batch.next_obs, &next_a, n, &mut self.target_critic_tape);
        let y: Vec<f32> = batch
            .reward
            .iter()
            .zip(&batch.done)
            .zip(next_q)
            .map(|((&r, &d), &q)| r + self.gamma * (1.0 - d) * q)
            .collect();
        let q = self
            .critic
            .forward(&batch.obs, &batch.action, n, &mut self.critic_tape);
        let s: f64 = q
            .iter()
            .zip(&y)
            .map(|(&q, &y)| f64::from((q - y) * (q - y)))
            .sum();
        (s / n as f64) as f32
    }
}

/// One Adam step of `critic` toward the targets `y` on the rows `(obs, action, n)`, the loss
/// `mean (Q - y)^2`; returns (that loss before the step, gradient norm). `d_q` is scratch.
fn regress(
    critic: &mut Critic,
    adam: &mut Adam,
    grads: &mut Gradients,
    tape: &mut CriticTape,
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
