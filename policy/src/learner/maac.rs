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
//! The replay reuses [`crate::ReplayBuffer`] with [`crate::TransitionDims`]
//! `{obs, action: A, coord: A N}`: `coord` holds `A_t` and `next_coord` holds `A_{t+1}` (own
//! block zero: unused, the target actor fills it).
//!
//! # Updates
//!
//! Critic: the mean squared TD error (eq. 6 with the target above). Actor: ascend
//! `Q_i(o_i, A_t with block i = mu_i(o_i))`, back-propagating only the own block of
//! `dQ_i/dA` (the others' stored actions are constants). Then soft target updates. With
//! `twin_critics` a second critic regresses on the same rows and the target takes the smaller
//! of the two target values (TD3's clipped double Q, as HMAAC's [`super::UavLearner`]); with a
//! Gumbel head and `discrete_actor_gradient = "expected"` the actor ascends
//! `sum_j pi_j Q_i(o_i, A_t with block i = e_j)` over its moves `j` (HMAAC's expected gradient,
//! the others' stored actions held).
//!
//! # One learner for identical UAVs
//!
//! The critic's input is positional: block `j` is UAV `j`'s action. A learner built for UAV 0
//! learns for every UAV of the team when each UAV `i` hands it the team action rotated so that
//! its own block comes first ([`own_block_first`]: blocks `i, i+1, .., N-1, 0, .., i-1`): then
//! block 0 is always "mine" and block `k` "the teammate `k` places on", whichever UAV stored
//! the row (`lab train --algo maac` with `share_uav_networks`).

use rand::Rng;

use crate::checkpoint::run::AgentNames;
use crate::checkpoint::{LoadEntry, SaveEntry};
use crate::config::NetConfig;
use crate::replay::{Batch, Transition};

use super::UpdateStats;
use super::critic_action::CriticAction;
use super::ddpg::DdpgCore;
use super::expected::ExpectedGradient;
use super::twin::TwinCritic;
use crate::config::{ActorHead, DiscreteActorGradient};
use crate::noise::OuNoise;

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

/// Writes the team action `team` (`N` blocks of `width`, UAV order) into `out` rotated so that
/// UAV `own`'s block comes first: blocks `own, own + 1, .., N - 1, 0, .., own - 1` (see the
/// module docs: how one learner built for UAV 0 learns from every UAV's rows).
///
/// # Panics
/// If `width` is 0, `team` is not a whole number of blocks or `own` is not one of them.
pub fn own_block_first(team: &[f32], own: usize, width: usize, out: &mut Vec<f32>) {
    assert!(
        width > 0 && team.len().is_multiple_of(width),
        "a team action of {} values is not made of {width}-wide blocks",
        team.len()
    );
    let at = own * width;
    assert!(
        at < team.len(),
        "UAV {own} is not in a team of {}",
        team.len() / width
    );
    out.clear();
    out.extend_from_slice(&team[at..]);
    out.extend_from_slice(&team[..at]);
}

/// One UAV's MAAC learner: actor, critic over the team action, targets, optimisers, noise and
/// replay (the DDPG core it shares with [`super::UavLearner`]; see the module docs for the
/// transition and the target).
#[derive(Debug, Clone)]
pub struct MaacLearner {
    core: DdpgCore,
    /// The second critic (`twin_critics`), `None` for the paper's one critic.
    twin: Option<Box<TwinCritic>>,
    /// The expected actor gradient (a Gumbel head with `discrete_actor_gradient =
    /// "expected"`), `None` for the straight-through sample.
    expected: Option<ExpectedGradient>,
    uav: usize,
    agents: usize,
    stored: u64,
    skipped: u64,
    /// The team actions of the transition being stored.
    joint: Vec<f32>,
    next_joint: Vec<f32>,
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
        let team = CriticAction::Team { uav, agents };
        let core = DdpgCore::new(config, obs_dim, action_dim, team, rng);
        // drawn after the first critic, so a learner without a twin draws what it always did
        let twin = config.twin_critics.then(|| {
            Box::new(TwinCritic::new(
                config,
                obs_dim,
                team.width(core.action_dim()),
                rng,
            ))
        });
        let expected = (matches!(config.actor_head, ActorHead::Gumbel { .. })
            && config.discrete_actor_gradient == DiscreteActorGradient::Expected)
            .then(ExpectedGradient::default);
        Self {
            core,
            twin,
            expected,
            uav,
            agents,
            stored: 0,
            skipped: 0,
            joint: Vec::new(),
            next_joint: Vec::new(),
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

    super::accessors::ddpg_accessors!();

    /// Transitions stored so far.
    pub fn stored(&self) -> u64 {
        self.stored
    }
    /// Steps skipped so far because a peer action was missing (not stored, no update).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// This learner's networks for [`crate::checkpoint::save`] under `names` (the roles of
    /// [`crate::checkpoint::run::AgentNet::ALL`], then with twin critics
    /// [`crate::checkpoint::run::AgentNet::TWIN`], as [`super::UavLearner`]).
    pub fn checkpoint_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
        let mut entries = self.core.save_entries(names);
        if let Some(t) = &self.twin {
            entries.extend(t.save_entries(names));
        }
        entries
    }

    /// The same networks (and Adams) to fill with [`crate::checkpoint::load`]; replay, noise
    /// and counters are not saved.
    pub fn checkpoint_load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>> {
        let mut entries = self.core.checkpoint_load_entries(names);
        if let Some(t) = &mut self.twin {
            entries.extend(t.load_entries(names));
        }
        entries
    }

    /// The second critic and its target (`twin_critics`), `None` for the paper's one critic.
    pub fn twin_critic(&self) -> Option<(&crate::critic::Critic, &crate::critic::Critic)> {
        self.twin.as_ref().map(|t| t.networks())
    }

    /// `a = clamp(mu(o) + noise, -1, 1)` (or, with probability `explore_epsilon`, a uniform
    /// random action: [`crate::noise::explore_action`]); the OU process advances only when
    /// `explore`. A Gumbel head returns a one-hot: a Gumbel sample when exploring (or a uniform
    /// move with probability `explore_epsilon`), the argmax when not.
    pub fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], explore: bool, rng: &mut R) -> Vec<f32> {
        self.core.act(obs, &[], explore, rng)
    }

    /// [`Self::act`] with the caller's noise process (exploring when given): for a learner
    /// shared by several UAVs, each of which keeps its own OU state.
    pub fn act_with_noise<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        noise: Option<&mut OuNoise>,
        rng: &mut R,
    ) -> Vec<f32> {
        self.core.act_with_noise(obs, &[], noise, rng)
    }

    /// A fresh noise process of this learner's kind (one per UAV when the learner is shared).
    pub fn new_noise(&self) -> OuNoise {
        self.core.new_noise()
    }

    /// Stores `t` if it is complete (its team action and, unless `done`, its next team action
    /// arrived); returns whether it was stored, counting a refused one in [`Self::skipped`].
    ///
    /// # Panics
    /// If a length does not match (observations, `[A]` own action, `[N x A]` team actions).
    pub fn store(&mut self, t: &MaacTransition<'_>) -> bool {
        let action_dim = self.action_dim();
        let team = self.critic_action();
        let (width, own) = (team.width(action_dim), team.own_block(action_dim));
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
            "MAAC team action must be [{} x {action_dim}]",
            self.agents,
        );
        assert_eq!(
            t.action.len(),
            action_dim,
            "MAAC own action must be {action_dim} wide",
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
                    "MAAC next team action must be [{} x {action_dim}]",
                    self.agents,
                );
                self.next_joint.extend_from_slice(next);
            }
            None => self.next_joint.resize(width, 0.0),
        }
        self.next_joint[own].fill(0.0);
        self.core.store(&Transition {
            obs: t.obs,
            action: t.action,
            coord: &self.joint,
            reward: t.reward,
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
        let expected = &mut self.expected;
        self.core
            .update(rng, self.twin.as_deref_mut(), |core| match expected {
                Some(e) => e.actor_step(core),
                None => core.actor_step(),
            })
    }

    /// The critic's action input: the team's action with this UAV's block.
    fn critic_action(&self) -> CriticAction {
        CriticAction::Team {
            uav: self.uav,
            agents: self.agents,
        }
    }

    /// The actor gradient of [`Self::update`] on `batch` without stepping; for tests.
    #[cfg(test)]
    pub(crate) fn actor_gradient_on(&mut self, batch: &Batch) -> crate::network::Gradients {
        self.core.batch.clone_from(batch);
        self.core.actor_gradient();
        self.core.actor_grads().clone()
    }

    /// The actor step of [`Self::update`] alone on `batch` (critic untouched); for tests.
    #[cfg(test)]
    pub(crate) fn actor_step_on(&mut self, batch: &Batch) {
        self.core.batch.clone_from(batch);
        self.core.actor_step();
    }

    /// Mean `Q(o, A with block i = mu(o))` over `batch` rows of `obs` and stored team actions
    /// `joint` (no parameter change); for tests and logs.
    pub fn mean_q(&mut self, obs: &[f32], joint: &[f32], batch: usize) -> f32 {
        self.core.mean_q(obs, joint, batch)
    }

    /// Mean squared TD error on `batch` (a sample of [`Self::replay`]) without stepping or
    /// drawing (the own next action without smoothing noise, a Gumbel head's argmax); for tests
    /// and logs.
    pub fn td_loss(&mut self, batch: &Batch) -> f32 {
        self.core.td_loss(batch)
    }
}
