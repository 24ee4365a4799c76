//! [`ReinforceLearner`]: one UAV of the decentralised REINFORCE baseline (Williams 1992,
//! section IV): no communication, learns from its own episodes only.
//!
//! # Policy
//!
//! A diagonal Gaussian `pi(a | o) = N(mu(o), diag(sigma^2))`: the mean `mu` is an [`Actor`]
//! without coordination input (`actor_hidden` ReLU layers, `tanh` output, so the mean lies in
//! `[-1, 1]^A`; the config's `actor_head` does not apply), `sigma = exp(s)` with learned
//! per-dimension log standard deviations `s` ([`LogStd`], initialised to
//! `reinforce_log_std_init`, kept in `[LOG_STD_MIN, LOG_STD_MAX]`). [`ReinforceLearner::act`]
//! samples `a = mu(o) + sigma z`, `z ~ N(0, I)` when exploring and returns the mean when not.
//! The returned sample is *raw*: clamp it to `[-1, 1]` for the world, but
//! [`ReinforceLearner::record`] the raw sample, whose log-density the gradient needs.
//!
//! # Update (once per episode)
//!
//! For an episode of `T` steps, Monte-Carlo returns `G_t = sum_{k >= t} gamma^(k - t) r_k`
//! (to the end of what was recorded: a horizon cut-off is not bootstrapped; a batch of several
//! trajectories, [`ReinforceLearner::end_trajectory`], sums each to its own end), advantages
//! `A_t = G_t - V(o_t)` against a learned value baseline `V` (an [`Mlp`]
//! `[obs, critic_state_hidden.., critic_hidden.., 1]`, trained by MSE on `G_t` with
//! `reinforce_value_lr`), normalised to zero mean and unit standard deviation when `T >= 2`
//! (only centred if they are all equal; left raw for `T = 1`). Then
//! [`ReinforceLearner::finish_episode`] takes `reinforce_epochs` gradient steps, each a policy
//! step on
//!
//! ```text
//! L_pi = -(1/T) sum_t A_t log pi(a_t | o_t)
//! ```
//!
//! (Adam with `reinforce_policy_lr` on the mean network and, separately, on the log standard deviations,
//! which are clamped back into their range after the step) and a value step on
//! `L_V = (1/T) sum_t (V(o_t) - G_t)^2`. The advantages are computed once, before the first step.
//!
//! # The categorical policy
//!
//! With the config's Gumbel head (`actor_head = "gumbel"`, the discrete moves HMAAC and MAAC
//! fly) the policy is categorical instead: `pi(j | o) = softmax(l(o))_j` over the head's `K`
//! moves, `l` an [`Actor`] with linear outputs. [`ReinforceLearner::act`] returns the one-hot of
//! a move drawn from it (or of its argmax when not exploring), which is what is recorded; the
//! update is the same with `log pi(a_t | o_t) = l_j - logsumexp(l)` and no standard deviations
//! (nothing is stored under `log_std`), plus `-alpha (1/T) sum_t H(pi(. | o_t))` in `L_pi` with
//! `alpha = reinforce_entropy_bonus` (0 by default). The policy's Adam is the actor's with
//! `reinforce_policy_lr`.
//!
//! # Checkpoint names
//!
//! Roles [`AgentNet::REINFORCE`]: `agents.{i}.actor` the mean network (the same tensors as an
//! HMAAC actor with `coord_dim` 0, so the frozen-actor inference path loads it unchanged),
//! `agents.{i}.log_std` the log standard deviations (one tensor `log_std`, shape `[A]`; full
//! safetensors key `agents.{i}.log_std.log_std`), `agents.{i}.critic` the value baseline; each
//! with its Adam state.

use rand::Rng;

use crate::activation::Activation;
use crate::actor::{Actor, ActorDims, ActorTape, ActorWrt};
use crate::adam::Adam;
use crate::checkpoint::run::{AgentNames, AgentNet};
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::config::{ActorHead, NetConfig};
use crate::gaussian::{LogStd, weighted_log_prob_backward};
use crate::mlp::{Mlp, MlpTape};
use crate::network::{Gradients, Network};
use crate::random;

/// What one [`ReinforceLearner::finish_episode`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReinforceStats {
    /// Steps in the episode.
    pub steps: usize,
    /// Undiscounted sum of the episode's rewards.
    pub episode_return: f32,
    /// `L_pi` before the first step.
    pub policy_loss: f32,
    /// `L_V` before the first step.
    pub value_loss: f32,
    /// Norm of the first policy gradient (mean network and log standard deviations together).
    pub policy_grad_norm: f32,
    /// Norm of the first value gradient.
    pub value_grad_norm: f32,
    /// Mean `sigma` over the action dimensions after the update (NaN for the categorical
    /// policy, which has none).
    pub mean_std: f32,
}

/// One UAV's REINFORCE learner: Gaussian policy, value baseline, their optimisers and the
/// current episode (see the module docs).
#[derive(Debug, Clone)]
pub struct ReinforceLearner {
    /// `Some(K)`: the categorical policy over `K` moves (the config's Gumbel head); `None`:
    /// the Gaussian.
    moves: Option<usize>,
    /// The categorical policy's entropy bonus weight (`reinforce_entropy_bonus`).
    entropy_bonus: f32,
    /// Scratch of the entropy bonus.
    probs: Vec<f32>,
    mean: Actor,
    log_std: LogStd,
    value: Mlp,
    mean_adam: Adam,
    log_std_adam: Adam,
    value_adam: Adam,
    mean_grads: Gradients,
    log_std_grads: Gradients,
    value_grads: Gradients,
    gamma: f32,
    reward_scale: f32,
    epochs: usize,
    obs_dim: usize,
    action_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    /// Where each closed trajectory of the batch ends (steps; the open one runs to the end).
    ends: Vec<usize>,
    actor_tape: ActorTape,
    value_tape: MlpTape,
    returns: Vec<f32>,
    /// One trajectory's returns.
    segment: Vec<f32>,
    advantages: Vec<f32>,
    weights: Vec<f32>,
    sigma_log: Vec<f32>,
    d_mean: Vec<f32>,
    d_value: Vec<f32>,
}

impl ReinforceLearner {
    /// A learner for `obs_dim` observations and `action_dim` continuous actions with the sizes
    /// and rates of `config` (draws the mean network, then the value network, from `rng`).
    ///
    /// # Panics
    /// If a width is 0.
    pub fn new<R: Rng + ?Sized>(
        config: &NetConfig,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut R,
    ) -> Self {
        let moves = match config.actor_head {
            ActorHead::Gumbel { .. } => Some(config.actor_head.output_dim(action_dim)),
            ActorHead::Tanh => None,
        };
        let dims = ActorDims {
            obs: obs_dim,
            coord: 0,
            action: moves.unwrap_or(action_dim),
        };
        let output = if moves.is_some() {
            Activation::Identity
        } else {
            Activation::Tanh
        };
        let mean = Actor::new(
            dims,
            &config.actor_hidden,
            output,
            config.actor_final_init,
            rng,
        );
        let value_sizes: Vec<usize> = std::iter::once(obs_dim)
            .chain(config.critic_state_hidden.iter().copied())
            .chain(config.critic_hidden.iter().copied())
            .chain(std::iter::once(1))
            .collect();
        let value = Mlp::new(
            &value_sizes,
            Activation::Identity,
            config.critic_final_init,
            rng,
        );
        let log_std = LogStd::new(action_dim, config.reinforce_log_std_init);
        let policy_adam = crate::adam::AdamConfig {
            lr: config.reinforce_policy_lr,
            ..config.actor_adam
        };
        Self {
            mean_adam: Adam::for_network(policy_adam, &mean),
            log_std_adam: Adam::for_network(policy_adam, &log_std),
            value_adam: Adam::for_network(config.reinforce_value_adam, &value),
            mean_grads: mean.zero_gradients(),
            log_std_grads: log_std.zero_gradients(),
            value_grads: value.zero_gradients(),
            moves,
            entropy_bonus: config.reinforce_entropy_bonus,
            probs: Vec::new(),
            mean,
            log_std,
            value,
            gamma: config.gamma,
            reward_scale: config.reward_scale,
            epochs: config.reinforce_epochs,
            obs_dim,
            action_dim: moves.unwrap_or(action_dim),
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            ends: Vec::new(),
            actor_tape: ActorTape::default(),
            value_tape: MlpTape::default(),
            returns: Vec::new(),
            segment: Vec::new(),
            advantages: Vec::new(),
            weights: Vec::new(),
            sigma_log: Vec::new(),
            d_mean: Vec::new(),
            d_value: Vec::new(),
        }
    }

    /// `Some(K)` for the categorical policy over `K` moves (the config's Gumbel head), `None`
    /// for the Gaussian.
    pub fn categorical(&self) -> Option<usize> {
        self.moves
    }

    /// The Gaussian mean network `mu(o)` (the categorical policy's logits).
    pub fn mean(&self) -> &Actor {
        &self.mean
    }
    /// The learned log standard deviations.
    pub fn log_std(&self) -> &LogStd {
        &self.log_std
    }
    /// The value baseline `V(o)`.
    pub fn value(&self) -> &Mlp {
        &self.value
    }
    /// The mean network's optimiser.
    pub fn mean_adam(&self) -> &Adam {
        &self.mean_adam
    }
    /// The log standard deviations' optimiser.
    pub fn log_std_adam(&self) -> &Adam {
        &self.log_std_adam
    }
    /// The value baseline's optimiser.
    pub fn value_adam(&self) -> &Adam {
        &self.value_adam
    }
    /// Steps recorded in the current episode.
    pub fn episode_len(&self) -> usize {
        self.rewards.len()
    }

    /// This learner's networks for [`crate::checkpoint::save`] under `names` (roles
    /// [`AgentNet::REINFORCE`], each with its Adam state).
    pub fn checkpoint_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
        let [mean, log_std, value] = AgentNet::REINFORCE.map(|r| names.get(r));
        let mut entries = vec![SaveEntry {
            name: mean,
            network: &self.mean,
            optimizer: Some(&self.mean_adam),
        }];
        if self.moves.is_none() {
            entries.push(SaveEntry {
                name: log_std,
                network: &self.log_std,
                optimizer: Some(&self.log_std_adam),
            });
        }
        entries.push(SaveEntry {
            name: value,
            network: &self.value,
            optimizer: Some(&self.value_adam),
        });
        entries
    }

    /// The same networks and Adams to fill with [`crate::checkpoint::load`] (the current
    /// episode is not saved).
    pub fn checkpoint_load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>> {
        let [mean, log_std, value] = AgentNet::REINFORCE.map(|r| names.get(r));
        let mut entries = vec![LoadEntry {
            name: mean,
            network: &mut self.mean,
            optimizer: Some(&mut self.mean_adam),
        }];
        if self.moves.is_none() {
            entries.push(LoadEntry {
                name: log_std,
                network: &mut self.log_std,
                optimizer: Some(&mut self.log_std_adam),
            });
        }
        entries.push(LoadEntry {
            name: value,
            network: &mut self.value,
            optimizer: Some(&mut self.value_adam),
        });
        entries
    }

    /// A raw sample `mu(o) + sigma z` when `explore` (`A` standard normals from `rng`), else
    /// the mean `mu(o)` (no draw). Clamp to `[-1, 1]` for the world; record the raw sample.
    /// The categorical policy returns the one-hot of its move: a draw from `softmax(l(o))`
    /// when `explore` (one Gumbel per move from `rng`), else the argmax; record the one-hot.
    pub fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], explore: bool, rng: &mut R) -> Vec<f32> {
        let mut a = self
            .mean
            .forward(obs, &[], 1, &mut self.actor_tape)
            .to_vec();
        if self.moves.is_some() {
            // the Gumbel-max trick: argmax(l + g) is a draw from softmax(l)
            if explore {
                for x in &mut a {
                    *x += random::gumbel(rng);
                }
            }
            let j = crate::gumbel::argmax(&a);
            a.iter_mut()
                .enumerate()
                .for_each(|(m, x)| *x = f32::from(m == j));
            return a;
        }
        if explore {
            for (x, s) in a.iter_mut().zip(self.log_std.effective()) {
                *x = (f64::from(*x) + f64::from(s).exp() * random::standard_normal(rng)) as f32;
            }
        }
        a
    }

    /// Appends one step of the current episode: `o_t`, the raw sampled `a_t` and `r_t` (times
    /// the configured `reward_scale`, so the value baseline learns in the same units as the
    /// DDPG critics).
    ///
    /// # Panics
    /// If `obs` or `action` has the wrong width.
    pub fn record(&mut self, obs: &[f32], action: &[f32], reward: f32) {
        assert_eq!(
            obs.len(),
            self.obs_dim,
            "REINFORCE obs must be {} wide",
            self.obs_dim
        );
        assert_eq!(
            action.len(),
            self.action_dim,
            "REINFORCE action must be {} wide",
            self.action_dim
        );
        self.obs.extend_from_slice(obs);
        self.actions.extend_from_slice(action);
        self.rewards.push(reward * self.reward_scale);
    }

    /// Closes the trajectory recorded since the last one: the next [`Self::record`] starts
    /// another, whose returns do not reach back into this one. A learner shared by identical
    /// UAVs records each UAV's episode as one trajectory and learns from them together (one
    /// [`Self::finish_episode`], the advantages normalised over all).
    pub fn end_trajectory(&mut self) {
        if self.ends.last().copied().unwrap_or(0) < self.rewards.len() {
            self.ends.push(self.rewards.len());
        }
    }

    /// Forgets the current episode without learning from it.
    pub fn discard_episode(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.ends.clear();
    }

    /// Learns from the recorded episode (`reinforce_epochs` policy and value steps, see the
    /// module docs) and starts a new one; `None` (nothing changes) if no step was recorded.
    pub fn finish_episode(&mut self) -> Option<ReinforceStats> {
        let t = self.rewards.len();
        if t == 0 {
            return None;
        }
        self.end_trajectory();
        self.returns.clear();
        let mut from = 0;
        for &end in &self.ends {
            discounted_returns(&self.rewards[from..end], self.gamma, &mut self.segment);
            self.returns.extend_from_slice(&self.segment);
            from = end;
        }
        let v = self.value.forward(&self.obs, t, &mut self.value_tape);
        self.advantages.clear();
        self.advantages
            .extend(self.returns.iter().zip(v).map(|(&g, &v)| g - v));
        normalise(&mut self.advantages);
        let mut first = None;
        for _ in 0..self.epochs {
            let policy_loss = self.policy_gradient();
            let norm_mean = self
                .mean_adam
                .step_network(&mut self.mean, &self.mean_grads)
                .grad_norm;
            let norm_std = if self.moves.is_none() {
                let norm = self
                    .log_std_adam
                    .step_network(&mut self.log_std, &self.log_std_grads)
                    .grad_norm;
                self.log_std.project();
                norm
            } else {
                0.0
            };
            let (value_loss, value_norm) = self.value_step();
            first.get_or_insert((
                policy_loss,
                norm_mean.hypot(norm_std),
                value_loss,
                value_norm,
            ));
        }
        let (policy_loss, policy_grad_norm, value_loss, value_grad_norm) =
            first.expect("reinforce_epochs is at least 1");
        let episode_return = self.rewards.iter().map(|&r| f64::from(r)).sum::<f64>() as f32;
        let mean_std = if self.moves.is_none() {
            self.log_std
                .effective()
                .map(|s| f64::from(s).exp())
                .sum::<f64>()
                / self.action_dim as f64
        } else {
            f64::NAN
        };
        self.discard_episode();
        Some(ReinforceStats {
            steps: t,
            episode_return,
            policy_loss,
            value_loss,
            policy_grad_norm,
            value_grad_norm,
            mean_std: mean_std as f32,
        })
    }

    /// Fills `mean_grads` and `log_std_grads` with `dL_pi/dtheta` for the recorded episode and
    /// `self.advantages`; returns `L_pi`. A log standard deviation outside its range (only
    /// possible after loading) gets no gradient, as through a clamp.
    fn policy_gradient(&mut self) -> f32 {
        let t = self.rewards.len();
        let inv = 1.0 / t as f32;
        self.weights.clear();
        self.weights
            .extend(self.advantages.iter().map(|&a| -a * inv));
        self.sigma_log.clear();
        self.sigma_log.extend(self.log_std.effective());
        let mean = self.mean.forward(&self.obs, &[], t, &mut self.actor_tape);
        self.log_std_grads.zero();
        let loss = if let Some(k) = self.moves {
            let loss =
                categorical_log_prob_backward(mean, &self.actions, &self.weights, &mut self.d_mean);
            super::head::add_entropy_bonus(
                mean,
                &mut self.d_mean,
                k,
                self.entropy_bonus * inv,
                &mut self.probs,
            );
            loss
        } else {
            weighted_log_prob_backward(
                mean,
                &self.sigma_log,
                &self.actions,
                &self.weights,
                &mut self.d_mean,
                self.log_std_grads.as_mut_slice(),
            )
        };
        for (d, g) in self.log_std_grads.as_mut_slice().iter_mut().enumerate() {
            if !self.log_std.passes_gradient(d) {
                *g = 0.0;
            }
        }
        self.mean_grads.zero();
        self.mean.backward(
            &mut self.actor_tape,
            &self.d_mean,
            Some(&mut self.mean_grads),
            ActorWrt::Params,
        );
        loss as f32
    }

    /// One value step on the recorded episode; returns (loss before the step, gradient norm).
    fn value_step(&mut self) -> (f32, f32) {
        let t = self.rewards.len();
        let v = self.value.forward(&self.obs, t, &mut self.value_tape);
        let inv = 1.0 / t as f32;
        let mut loss = 0.0f64;
        self.d_value.clear();
        for (&v, &g) in v.iter().zip(&self.returns) {
            let e = v - g;
            loss += f64::from(e * e);
            self.d_value.push(2.0 * e * inv);
        }
        self.value_grads.zero();
        self.value.backward(
            &mut self.value_tape,
            &self.d_value,
            Some(&mut self.value_grads),
            false,
        );
        let step = self
            .value_adam
            .step_network(&mut self.value, &self.value_grads);
        ((loss * f64::from(inv)) as f32, step.grad_norm)
    }

    /// `(L_pi, dL_pi/dtheta_mean, dL_pi/dlog_std)` for the recorded episode with the given
    /// advantages, without stepping; for tests.
    #[cfg(test)]
    pub(crate) fn policy_gradient_with(
        &mut self,
        advantages: &[f32],
    ) -> (f32, Gradients, Gradients) {
        self.advantages.clear();
        self.advantages.extend_from_slice(advantages);
        let loss = self.policy_gradient();
        (loss, self.mean_grads.clone(), self.log_std_grads.clone())
    }

    /// The returns of the last [`Self::finish_episode`] (scaled rewards); for tests.
    #[cfg(test)]
    pub(crate) fn last_returns(&self) -> &[f32] {
        &self.returns
    }

    /// The recorded episode `(obs, actions)`; for tests.
    #[cfg(test)]
    pub(crate) fn episode(&self) -> (&[f32], &[f32]) {
        (&self.obs, &self.actions)
    }
}

/// `L = sum_t w_t log pi(a_t)` for the categorical policy `pi = softmax(l_t)` (rows of
/// `logits`, `k` wide) at the one-hot moves `actions`, and `dL/dl` into `d_logits`:
/// `w_t (e_{a_t} - pi_t)` (log-sum-exp in `f64`, so a confident policy's small probabilities
/// stay finite).
pub(crate) fn categorical_log_prob_backward(
    logits: &[f32],
    actions: &[f32],
    weights: &[f32],
    d_logits: &mut Vec<f32>,
) -> f64 {
    let k = logits.len() / weights.len().max(1);
    d_logits.clear();
    let mut loss = 0.0f64;
    for ((l, a), &w) in logits
        .chunks_exact(k)
        .zip(actions.chunks_exact(k))
        .zip(weights)
    {
        let max = l
            .iter()
            .fold(f64::NEG_INFINITY, |m, &x| m.max(f64::from(x)));
        let sum: f64 = l.iter().map(|&x| (f64::from(x) - max).exp()).sum();
        let lse = max + sum.ln();
        let j = crate::gumbel::argmax(a);
        loss += f64::from(w) * (f64::from(l[j]) - lse);
        d_logits.extend(l.iter().enumerate().map(|(m, &x)| {
            let p = (f64::from(x) - lse).exp();
            (f64::from(w) * (f64::from(u8::from(m == j)) - p)) as f32
        }));
    }
    loss
}

/// `out[t] = sum_{k >= t} gamma^(k - t) rewards[k]` (accumulated in `f64`).
pub(crate) fn discounted_returns(rewards: &[f32], gamma: f32, out: &mut Vec<f32>) {
    out.clear();
    out.resize(rewards.len(), 0.0);
    let mut g = 0.0f64;
    for (o, &r) in out.iter_mut().zip(rewards).rev() {
        g = f64::from(r) + f64::from(gamma) * g;
        *o = g as f32;
    }
}

/// Zero mean and unit (population) standard deviation for two or more values; only centred
/// when they are (nearly) all equal; a single value is left as it is.
pub(crate) fn normalise(values: &mut [f32]) {
    if values.len() < 2 {
        return;
    }
    let n = values.len() as f64;
    let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = values
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let std = var.sqrt();
    let scale = if std > 1e-6 { 1.0 / std } else { 1.0 };
    for v in values {
        *v = ((f64::from(*v) - mean) * scale) as f32;
    }
}
