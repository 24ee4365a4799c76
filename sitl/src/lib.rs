//! Software-in-the-loop quadrotors for the HMAAC stack: the pure flight physics and the pure
//! PX4-style flight controller that the simulated vehicles fly with.
//!
//! # Layout
//!
//! - [`dynamics`]: the 6-DoF rigid-body X quadrotor (PX4 Iris numbers in
//!   [`dynamics::DynamicsParams`]), first-order motor lag, linear drag, gravity and ground
//!   contact, integrated with RK4 by [`dynamics::Quadrotor::step`]. Pure and deterministic: no
//!   clocks, no I/O, no heap use per step.
//! - [`config`]: `config/sitl.toml` (vehicle count, speed factor, port offset, and the
//!   `[dynamics]` and `[control]` tables), validated once into [`config::Config`].
//! - [`control`]: the PX4 multicopter cascade (position P -> velocity PID -> thrust vector and
//!   yaw -> quaternion attitude P -> body-rate PID -> X mixer) with PX4 default gains in
//!   [`control::ControlParams`], driven by a [`control::Setpoint`] through
//!   [`control::Controller::update`]. Pure as well.
//!
//! The two meet at [`dynamics::State`] (what the controller reads; the sim uses the true state,
//! there is no estimator) and [`dynamics::MotorCommands`] (what the controller writes, four
//! normalised thrusts in `0..=1`). One physics tick is
//! `let cmd = controller.update(&state, &setpoint); quad.step(&mut state, &cmd);`.
//! The controller derives its hover thrust and its mixer from the same `DynamicsParams`, so
//! hover is consistent by construction. Frames everywhere: local NED for the world, FRD for the
//! body; SI units (m, m/s, rad, rad/s, N, kg).

pub mod autopilot;
pub mod config;
pub mod control;
pub mod dynamics;
pub mod endpoint;
pub mod radio;
pub mod results;
pub mod runtime;
pub mod sim;
pub mod vehicle;
pub mod world;
