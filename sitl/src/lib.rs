//! Software-in-the-loop quadrotors for the HMAAC stack: PX4-like MAVLink vehicles flying pure
//! physics with a pure PX4-style controller, in the search world the lab trains in, with the
//! radio between them and the Coordination Point.
//!
//! # Layout
//!
//! Pure cores, from the bottom up:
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
//! - [`autopilot`]: flight modes, the commander state machine, parameters, the battery model
//!   and the local frame's geodesy around the controller.
//! - [`vehicle`]: one vehicle (true state, controller, commander, parameters, battery) advanced
//!   one physics tick at a time.
//! - the search world (layouts, victims and the detector, the kinematic model, explored maps,
//!   collisions, rewards, shadow zones) is the `world` crate, the one `lab` and `sitl` both run.
//! - [`radio`]: the UAV <-> CP relay through `msg::link`'s seeded link model, shadow zones from
//!   the true positions.
//! - [`endpoint`]: a vehicle's MAVLink face (its API and GCS links, peers, telemetry streams,
//!   commands, parameters, missions).
//! - [`results`]: what one episode flown in sitl wrote (`--results FILE`, read back by
//!   `lab swarm`).
//! - [`sim`]: every vehicle, the world and the radio stepped together, sans-I/O (datagrams in,
//!   datagrams out).
//!
//! The I/O adapter: [`runtime`] binds the sockets, paces [`sim::Sim`] against the wall clock at
//! the speed factor (how far it runs behind is followed by the pure [`pacing::LagMonitor`]) and
//! moves datagrams.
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
pub mod pacing;
pub mod radio;
pub mod results;
pub mod runtime;
pub mod sim;
pub mod vehicle;
