//! Classical baselines: policies with no learning, for honest comparison with the learners
//! (DESIGN section 4) and for drawing episodes before any learner is trained.
//!
//! - [`random_walk`]: [`RandomWalk`], each UAV flies a random direction at full speed for a
//!   random number of steps, then picks a new one.
//!
//! A baseline writes actions in `[-1, 1]^3`, the actor's action space; they go through
//! [`task::ActionScaler`] like any actor's, so a baseline flies under exactly the limits and
//! frame the onboard uses.

pub mod random_walk;

pub use random_walk::{RandomWalk, RandomWalkTeam};
