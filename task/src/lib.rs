//! The search task every process shares: the area grid and explored maps, the observation
//! layout and its builder, action scaling, reward terms and metrics. Pure: no I/O, no clocks,
//! no randomness (the simulator that needs dice is the `world` crate, above this one).
//!
//! # Layout
//!
//! - [`grid`]: [`GridSpec`] (area geometry, NED metres <-> [`Cell`] (row = north index, col =
//!   east index)), [`CellKind`] and the static map [`GridMap`].
//! - [`bits`]: [`bits::BitGrid`] and [`bits::PaddedBits`] (an area plane in a margin of
//!   "outside"), the bit planes every map is stored in.
//! - [`explored`]: [`ExploredMap`], one per UAV (its own map) and one for the team.
//! - [`sensor`]: [`EgoReading`], the world-aligned sensor reading (obstacles, other vehicles)
//!   that the simulator produces and `HMAAC_EGO_GRID` carries.
//! - [`observation`]: **the observation layout, documented there and only there**, and
//!   [`ObservationBuilder`], which makes the flat vector and the `HMAAC_OBSERVATION` wire form
//!   from position, heading, reading and own map.
//! - [`action`]: [`ActionScaler`], `a in [-1, 1]^3` -> [`VelocitySetpoint`] (world or body frame,
//!   clamped, NaN counted).
//! - [`velocity`]: the velocity law under an acceleration bound ([`velocity::exact_step`]),
//!   shared by the lab's kinematic world and the onboard's reference trajectory.
//! - [`reward`]: the paper's reward, [`reward::reward`] over [`RewardCounts`] with
//!   [`RewardWeights`].
//! - [`shaping`]: potential-based shaping toward the nearest unexplored cell (a training
//!   signal; the optimal policy of the paper's reward is unchanged).
//! - [`team_context`]: [`team_context::TeamContext`], the CP's team explored map from the
//!   observations that reach it, and the directions to its unexplored cells that `a_c` carries.
//! - [`metrics`]: [`UavStep`] (one UAV's step, convertible to `HMAAC_STEP_RESULT`),
//!   [`StepMetrics`], [`LinkCounts`], [`EpisodeMetrics`].
//! - [`config`]: the `[task]` table, [`RawTaskConfig`] -> [`TaskConfig`].
//!
//! Data flows: the simulator (or the real vehicle's sensors) gives an [`EgoReading`] and a
//! pose; the UAV keeps its own [`ExploredMap`] from the footprint centres it is told;
//! [`ObservationBuilder`] turns those into `o_i`; the actor's `a_i` goes through
//! [`ActionScaler`] to the autopilot; the simulator scores the step with [`reward::reward`]
//! and reports a [`UavStep`].

pub mod action;
pub mod bits;
pub mod config;
pub mod explored;
pub mod grid;
pub mod metrics;
pub mod observation;
pub mod reward;
pub mod sensor;
pub mod shaping;
pub mod team_context;
pub mod velocity;

pub use action::{ActionCounters, ActionScaler, ScaledAction, VelocitySetpoint};
pub use config::{Frame, GridChannels, Moves, RawTaskConfig, TaskConfig};
pub use explored::ExploredMap;
pub use grid::{Cell, CellKind, GridMap, GridSpec};
pub use metrics::{EpisodeMetrics, LinkCounts, StepMetrics, UavStep};
pub use observation::{ObservationBuilder, ObservationInput, ObservationLayout};
pub use reward::{RewardCounts, RewardTerms, RewardWeights};
pub use sensor::EgoReading;
