//! Pure, deterministic 6-DoF dynamics of an X-configuration quadrotor (PX4 Iris by default).
//!
//! - [`params`]: [`DynamicsParams`] (every constant with unit and default) and its TOML form
//!   [`RawDynamicsParams`], checked by `settings::Validate`.
//! - [`state`]: [`State`] (NED position and velocity, FRD -> NED attitude quaternion, FRD body
//!   rates, rotor speeds, `landed`) and the input [`MotorCommands`] (thrust-linear, `0 ..= 1`).
//! - [`quadrotor`]: [`Quadrotor`], the model; [`Quadrotor::step`] integrates one RK4 step with
//!   motor lag, drag, gravity and ground contact, returning a [`StepReport`].
//!
//! Frames: world local NED (ground at `z = 0`, up is `-z`), body FRD. Units: SI (m, m/s, rad,
//! rad/s, N, N m, kg, s).
//!
//! ```
//! use nalgebra::Vector3;
//! use sitl::dynamics::{DynamicsParams, MotorCommands, Quadrotor};
//!
//! let quad = Quadrotor::new(DynamicsParams::default());
//! let mut state = quad.hover_state(Vector3::new(0.0, 0.0, -10.0), 0.0);
//! let hover = MotorCommands::splat(quad.params().hover_command());
//! for _ in 0..1000 {
//!     quad.step(&mut state, &hover);
//! }
//! assert!((state.position_ned_m.z + 10.0).abs() < 1e-6);
//! ```

pub mod params;
pub mod quadrotor;
pub mod state;

#[cfg(test)]
mod tests;

pub use params::{DynamicsParams, RawDynamicsParams, RawRotor, Rotor, SpinDirection};
pub use quadrotor::{Quadrotor, StepReport};
pub use state::{MotorCommands, State};
