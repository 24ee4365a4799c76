//! The learners, transport-agnostic: they consume and produce plain vectors, so the in-process
//! lab, the onboard process and the groundstation can all drive them over whatever link they
//! have. Pure: no I/O, no clock, every random draw comes from an RNG the caller passes in.
//!
//! HMAAC (section III-B, Algorithm 1):
//!
//! - [`UavLearner`]: one UAV's actor `mu_i(o_i, a_c)`, critic `Q_i(o_i, a_i)`, their targets,
//!   Adams, OU noise and local replay `D_i`. [`UavLearner::update`] is the critic step of
//!   eqs. 6-7 and the actor step of eq. 2 (with `a_c` from the buffer), then the soft target
//!   updates; [`UavLearner::coord_gradient`] is the UAV half of eq. 5, the `dQ_i/da_c` a
//!   connected UAV uploads.
//! - [`CpLearner`]: the CP's high-level policy `mu_h` with its Adam and a bounded window of
//!   forward tapes keyed by [`StepKey`] (the step protocol's key, [`crate::step_protocol`]); [`CpLearner::accumulate_gradient`] records an uploaded
//!   `dQ_i/da_c` for a step still cached (refuses, counts as dropped, a late one) and
//!   [`CpLearner::step`] is the CP half of eq. 5 (gradient ascent on `Q_i` through `mu_h`): one
//!   backward pass per step with every arrived UAV's row, one Adam step.
//!   [`CpLearner::decision_step`] (step, then the next `a_c`) is the rule the lab and the
//!   deployed CP share.
//!
//! Baselines (section IV):
//!
//! - [`MaacLearner`]: MAAC (Aerial-DeepSearch), actor `mu_i(o_i)` and critic
//!   `Q_i(o_i, a_1..a_N)` over the team action received over the lossy link
//!   ([`MaacTransition`]); [`PeerActions`] fills a teammate's lost action with its last one
//!   received, and a step without a team action (the UAV isolated) is neither stored nor
//!   learned from ([`MaacStep::Skipped`], counted).
//! - [`ReinforceLearner`]: decentralised REINFORCE, a Gaussian policy (mean network and
//!   [`crate::LogStd`]) with Monte-Carlo returns and a learned value baseline, one update per
//!   episode ([`ReinforceStats`]); no communication.
//!
//! Every UAV-side learner lists its networks for [`crate::checkpoint::save`] /
//! [`crate::checkpoint::load`] with `checkpoint_entries` / `checkpoint_load_entries`, named by
//! [`crate::checkpoint::run::AgentNames`] (roles and names in [`crate::checkpoint::run`]).
//!
//! The two DDPG-style learners, [`UavLearner`] and [`MaacLearner`], share one DDPG core
//! (networks, targets, Adams, noise, replay, actor head and the pieces of an update) and
//! differ in the critic's action input: the own action (HMAAC) or the team's action with its
//! own block (MAAC). Beside the core, HMAAC keeps an optional second critic, a Gumbel head's
//! expected gradient and the coordination gradients; MAAC the team actions it stores and the
//! count of the steps it skips.
//!
//! Files: `uav.rs`, `cp.rs`, `maac.rs`, `reinforce.rs` hold one learner each; `ddpg.rs` the
//! DDPG core the two DDPG-style learners share ([`UpdateStats`] of their updates),
//! `critic_action.rs` the critic action input in which they differ, `entries.rs` the core's
//! checkpoint entries, `accessors.rs` the public accessors both give of it, `head.rs` their
//! actor head (tanh or Gumbel-softmax: exploring, TD-target and actor-step actions);
//! `twin.rs` HMAAC's second critic (`twin_critics`), `expected.rs` its expected discrete actor
//! gradient; `peers.rs` MAAC's memory of the team's actions; tests sit in `tests.rs` (HMAAC),
//! `maac_tests.rs` and `reinforce_tests.rs`.

mod accessors;
mod cp;
mod critic_action;
mod ddpg;
mod entries;
mod expected;
mod head;
mod maac;
mod peers;
mod reinforce;
mod twin;
mod uav;

pub use crate::step_protocol::StepKey;
pub use cp::{CpLearner, DEFAULT_CACHE_WINDOW_STEPS};
pub use ddpg::UpdateStats;
pub use maac::{MaacLearner, MaacStep, MaacTransition, complete_joint, own_block_first};
pub use peers::PeerActions;
pub use reinforce::{ReinforceLearner, ReinforceStats};
pub use uav::UavLearner;

#[cfg(test)]
mod maac_tests;
#[cfg(test)]
mod reinforce_tests;
#[cfg(test)]
mod tests;
