//! [`TwinCritic`]: the second critic of `twin_critics` (TD3's clipped double Q), which HMAAC's
//! [`super::UavLearner`] carries beside its [`super::ddpg::DdpgCore`]: the TD targets bootstrap
//! from the smaller of the two target values, and both critics regress on them.

use rand::Rng;

use crate::adam::Adam;
use crate::checkpoint::run::{AgentNames, AgentNet};
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::config::NetConfig;
use crate::critic::{Critic, CriticTape};
use crate::network::{Gradients, Network};
use crate::target::soft_update;

use super::ddpg::regress;

/// The second critic with its own target, optimiser and tapes.
#[derive(Debug, Clone)]
pub(super) struct TwinCritic {
    critic: Critic,
    target: Critic,
    adam: Adam,
    grads: Gradients,
    tape: CriticTape,
    target_tape: CriticTape,
}

impl TwinCritic {
    /// A critic for `obs_dim` observations and `action_dim` actions drawn from `rng` with the
    /// sizes and critic optimiser of `config`; its target starts as a copy.
    pub(super) fn new<R: Rng + ?Sized>(
        config: &NetConfig,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut R,
    ) -> Self {
        let critic = config.build_critic(obs_dim, action_dim, rng);
        Self {
            target: critic.clone(),
            adam: Adam::for_network(config.critic_adam, &critic),
            grads: critic.zero_gradients(),
            critic,
            tape: CriticTape::default(),
            target_tape: CriticTape::default(),
        }
    }

    /// The critic and its target.
    pub(super) fn networks(&self) -> (&Critic, &Critic) {
        (&self.critic, &self.target)
    }

    /// Sets its optimiser's learning rate.
    pub(super) fn set_lr(&mut self, lr: f32) {
        self.adam.set_lr(lr);
    }

    /// Lowers each of the `n` values `q` (the first target critic's `Q'(o', a')`) to the
    /// target twin's value at the same `next_obs` and next actions `next_action` where that is
    /// smaller.
    pub(super) fn clip_targets(
        &mut self,
        next_obs: &[f32],
        next_action: &[f32],
        n: usize,
        q: &mut [f32],
    ) {
        let twin_q = self
            .target
            .forward(next_obs, next_action, n, &mut self.target_tape);
        for (q, &q2) in q.iter_mut().zip(twin_q) {
            *q = q.min(q2);
        }
    }

    /// One Adam step toward the targets `y` on the rows `rows` (observations, actions, count);
    /// `d_q` is scratch.
    pub(super) fn regress(&mut self, rows: (&[f32], &[f32], usize), y: &[f32], d_q: &mut Vec<f32>) {
        regress(
            (&mut self.critic, &mut self.adam),
            (&mut self.grads, &mut self.tape),
            rows,
            y,
            d_q,
        );
    }

    /// The soft update of its target at rate `tau`.
    pub(super) fn soft_update(&mut self, tau: f32) {
        soft_update(&mut self.target, &self.critic, tau);
    }

    /// Its checkpoint entries under `names` ([`AgentNet::TWIN`]): the critic with its Adam
    /// state, the target without.
    pub(super) fn save_entries<'a>(&'a self, names: &'a AgentNames) -> [SaveEntry<'a>; 2] {
        let [critic, target] = AgentNet::TWIN.map(|r| names.get(r));
        [
            SaveEntry {
                name: critic,
                network: &self.critic,
                optimizer: Some(&self.adam),
            },
            SaveEntry {
                name: target,
                network: &self.target,
                optimizer: None,
            },
        ]
    }

    /// The load counterpart of [`Self::save_entries`].
    pub(super) fn load_entries<'a>(&'a mut self, names: &'a AgentNames) -> [LoadEntry<'a>; 2] {
        let [critic, target] = AgentNet::TWIN.map(|r| names.get(r));
        [
            LoadEntry {
                name: critic,
                network: &mut self.critic,
                optimizer: Some(&mut self.adam),
            },
            LoadEntry {
                name: target,
                network: &mut self.target,
                optimizer: None,
            },
        ]
    }
}
