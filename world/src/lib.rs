//! The search world of the paper's section IV, pure and seeded: the area with obstacles and
//! buildings, victims and a noisy detector, the vehicles and their kinematic model, explored
//! maps, collisions, rewards, the horizon, and the shadow zones the radio asks about. The same
//! world serves the fast in-process `lab` (kinematic model) and the `sitl` binary (quadrotor
//! physics, through [`World::set_vehicle_pose`] and [`World::evaluate_step`]); the task spec it
//! scores with (observation, reward, metrics) is the `task` crate.
//!
//! # Layout
//!
//! - [`config`]: the `[world]` table, [`RawWorldConfig`] -> [`WorldConfig`].
//! - [`seeds`]: [`LayoutSeed`] (`Train(k)` / `Test(k)`, disjoint streams) and [`EpisodeSeed`].
//! - [`layout`]: [`generate`] a [`Layout`] (buildings, start cells near the CP, obstacles,
//!   victims) from a seed ([`generate_in_order`] with the [`StartOrder`] a world keeps);
//!   [`shadow_zone_buildings`] for the paper's Fig. 8a scenario.
//! - [`geometry`]: exact segment / rectangle-interior test.
//! - [`shadow`]: [`BuildingOcclusion`], `msg::link::Occlusion` from the building footprints.
//! - [`victims`]: [`Victims`] and the seeded [`Detector`] (misses, false alarms).
//! - [`motion`]: [`VehicleState`] and the [`KinematicModel`] (speed, yaw-rate and
//!   acceleration limits, sub-stepped).
//! - [`collisions`]: the UAV-obstacle (swept segment) and UAV-UAV (radius) rules.
//! - [`episode`]: [`World`], which runs it all: [`World::step`] -> [`StepOutcome`]
//!   (per-UAV [`task::UavStep`], convertible to `HMAAC_STEP_RESULT`, and team
//!   [`task::StepMetrics`]); [`World::reading`] (the `HMAAC_EGO_GRID` content) and
//!   [`World::observation_input`] (what `task::ObservationBuilder` needs).
//!
//! A lab step is, per UAV, `scaler.scale(a_i, heading)` -> [`World::step`] -> for each UAV
//! `builder.write(&world.observation_input(i)?, &mut obs_i)`. Nothing in a step allocates.
//!
//! ```
//! use world::{EpisodeSeed, LayoutSeed, World, WorldConfig};
//! use task::{ActionScaler, ObservationBuilder, TaskConfig};
//!
//! let task = TaskConfig::default();
//! let seed = EpisodeSeed::new(LayoutSeed::Train(0), 1);
//! let mut world = World::new(&WorldConfig::default(), &task, 6, seed).unwrap();
//! let scaler = ActionScaler::new(&task);
//! let builder = ObservationBuilder::new(&task);
//! let mut obs = vec![0.0; 6 * builder.layout().len()];
//! let mut setpoints = vec![task::VelocitySetpoint::HOLD; 6];
//! while !world.is_done() {
//!     for (sp, v) in setpoints.iter_mut().zip(world.vehicles()) {
//!         *sp = scaler.scale([0.5, -0.2, 0.1], v.heading_rad, v.position_ne_m).setpoint;
//!     }
//!     let outcome = world.step(&setpoints).unwrap();
//!     let _rewards = outcome.uavs.iter().map(|u| u.reward());
//!     for (i, o) in obs.chunks_exact_mut(builder.layout().len()).enumerate() {
//!         builder.write(&world.observation_input(i).unwrap(), o).unwrap();
//!     }
//! }
//! assert_eq!(world.steps(), 200);
//! ```

pub mod collisions;
pub mod config;
pub mod episode;
pub mod geometry;
pub mod layout;
pub mod motion;
pub mod seeds;
pub mod shadow;
pub mod victims;

#[cfg(test)]
mod golden;
#[cfg(test)]
mod tests;

pub use config::{CollisionResponse, RawWorldConfig, Scenario, WorldConfig};
pub use episode::{StepOutcome, World, WorldError};
pub use layout::{
    Building, Layout, LayoutError, StartOrder, generate, generate_in_order, shadow_zone_buildings,
};
pub use motion::{KinematicModel, VehicleState};
pub use seeds::{EpisodeSeed, LayoutSeed};
pub use shadow::BuildingOcclusion;
pub use victims::{Detector, Victims};
