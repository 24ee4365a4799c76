//! Classical baselines: policies with no learning, for honest comparison with the learners
//! (DESIGN section 4) and for drawing episodes before any learner is trained.
//!
//! - [`random_walk`]: [`RandomWalk`], each UAV flies a random direction at full speed for a
//!   random number of steps, then picks a new one.
//! - [`boustrophedon`]: [`BoustrophedonTeam`], a static partition into `N` strips, each swept
//!   lawn-mower style by one UAV; no link.
//! - [`frontier`]: [`FrontierTeam`], greedy nearest-frontier exploration over explored maps
//!   shared through the lossy radio.
//! - [`nav`]: the sensed-obstacle map, breadth-first paths and steering the last two share.
//!
//! A baseline writes actions in `[-1, 1]^3`, the actor's action space; they go through
//! [`task::ActionScaler`] like any actor's, so a baseline flies under exactly the limits and
//! frame the onboard uses.

pub mod boustrophedon;
pub mod frontier;
pub mod nav;
pub mod random_walk;

pub use boustrophedon::BoustrophedonTeam;
pub use frontier::FrontierTeam;
pub use random_walk::{RandomWalk, RandomWalkTeam};
