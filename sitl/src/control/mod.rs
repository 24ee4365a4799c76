//! Pure PX4-style cascaded multicopter controller, structured as PX4 structures it.
//!
//! ```text
//! Setpoint ─> position  ─> AttitudeSetpoint ─> attitude ─> body-rate sp ─> rate ─> torque ─┐
//!  (NED)      P + velocity PID                  quaternion P                 PID            │
//!             -> thrust vector + yaw            (tilt before yaw)                           │
//!                                 MotorCommands <─ mixer (X quad, roll/pitch first) <─ thrust
//! ```
//!
//! - [`setpoint`]: [`Setpoint`], PX4's trajectory setpoint with `Option` for "unset".
//! - [`position`]: [`PositionControl`], position P and velocity PID to a thrust vector and an
//!   [`AttitudeSetpoint`] (PX4 `PositionControl`).
//! - [`attitude`]: [`AttitudeControl`], quaternion P with reduced/full attitude and yaw weight
//!   (PX4 `AttitudeControl`).
//! - [`rate`]: [`RateControl`], body-rate PID with saturation-aware integrator (PX4 `RateControl`).
//! - [`mixer`]: [`Mixer`], normalised allocation for the X quad with sequential desaturation
//!   (PX4 control allocator, airmode off).
//! - [`params`]: [`ControlParams`] with PX4 names and defaults; [`RawControlParams`] for TOML.
//!
//! [`Controller`] strings them together. It reads the true [`State`] (no estimator) and is
//! called once per physics step; inside, the attitude and rate loops and the mixer run every
//! `rate_loop_divisor` physics steps, the position loop every `position_loop_divisor` rate-loop
//! ticks, each with its own `dt`, and the last motor commands are held in between (zero-order
//! hold, like PX4's outputs between control updates). With the defaults (both 1) everything
//! runs at the physics rate, 1 kHz. The hover thrust comes from the [`DynamicsParams`] unless
//! `MPC_THR_HOVER` is set, and the mixer from their rotor geometry, so the model the
//! controller assumes is the model that is flown.
//!
//! Frames: NED world, FRD body; rad, rad/s, m, m/s. Pure: no clocks, no I/O, no allocation.

pub mod attitude;
mod filter;
pub mod mixer;
pub mod params;
pub mod position;
pub mod rate;
pub mod setpoint;

#[cfg(test)]
mod tests;

use nalgebra::Vector3;

pub use attitude::AttitudeControl;
pub use mixer::{Mixer, MixerError, MixerOutput, Saturation};
pub use params::{ControlParams, RawControlParams};
pub use position::{AttitudeSetpoint, PositionControl, PositionStatus};
pub use rate::RateControl;
pub use setpoint::Setpoint;

use crate::dynamics::{DynamicsParams, MotorCommands, State};

/// PX4's range for the hover thrust (`MPC_THR_HOVER` min and max); a derived value is clamped
/// into it.
const HOVER_THRUST_RANGE: (f64, f64) = (0.1, 0.8);

/// What the cascade computed on its last ticks (telemetry, tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStatus {
    /// The position loop's last output.
    pub position: PositionStatus,
    /// The attitude setpoint in use.
    pub attitude_sp: AttitudeSetpoint,
    /// Body-rate setpoint, FRD rad/s.
    pub rates_sp_frd_rad_s: Vector3<f64>,
    /// Normalised torque demand of the rate loop.
    pub torque_sp: Vector3<f64>,
    /// The mixer's last output.
    pub mixer: MixerOutput,
}

/// The whole cascade for one vehicle: position, attitude, rate, mixer and their scheduling.
#[derive(Debug, Clone)]
pub struct Controller {
    position: PositionControl,
    attitude: AttitudeControl,
    rate: RateControl,
    mixer: Mixer,
    hover_thrust: f64,
    rate_loop_divisor: u32,
    position_loop_divisor: u32,
    physics_tick: u32,
    rate_tick: u32,
    commands: MotorCommands,
    status: ControlStatus,
}

impl Controller {
    /// The cascade with gains `params` for the vehicle `dynamics` (physics step `dynamics.dt_s`).
    pub fn new(params: &ControlParams, dynamics: &DynamicsParams) -> Result<Self, MixerError> {
        let mixer = Mixer::new(dynamics)?;
        let (lo, hi) = HOVER_THRUST_RANGE;
        let hover_thrust = params
            .mpc_thr_hover
            .unwrap_or_else(|| dynamics.hover_command())
            .clamp(lo, hi);
        let rate_loop_divisor = params.rate_loop_divisor.max(1);
        let position_loop_divisor = params.position_loop_divisor.max(1);
        let rate_dt = dynamics.dt_s * f64::from(rate_loop_divisor);
        let position_dt = rate_dt * f64::from(position_loop_divisor);
        let attitude_sp = AttitudeSetpoint::idle(0.0);
        Ok(Self {
            position: PositionControl::new(params, hover_thrust, position_dt),
            attitude: AttitudeControl::new(params),
            rate: RateControl::new(params, rate_dt),
            mixer,
            hover_thrust,
            rate_loop_divisor,
            position_loop_divisor,
            physics_tick: 0,
            rate_tick: 0,
            commands: MotorCommands::OFF,
            status: ControlStatus {
                position: PositionStatus::default(),
                attitude_sp,
                rates_sp_frd_rad_s: Vector3::zeros(),
                torque_sp: Vector3::zeros(),
                mixer: MixerOutput {
                    commands: MotorCommands::OFF,
                    allocated: nalgebra::Vector4::zeros(),
                    saturation: Saturation::default(),
                },
            },
        })
    }

    /// The normalised hover thrust the position loop uses.
    pub fn hover_thrust(&self) -> f64 {
        self.hover_thrust
    }

    /// What the loops computed last.
    pub fn status(&self) -> &ControlStatus {
        &self.status
    }

    /// Clears every integrator, filter and the loop phase (call on arming); the next
    /// [`Controller::update`] runs all loops.
    pub fn reset(&mut self) {
        self.position.reset();
        self.rate.reset();
        self.physics_tick = 0;
        self.rate_tick = 0;
        self.commands = MotorCommands::OFF;
    }

    /// Call once per physics step with the vehicle's state and the current setpoint; returns
    /// the motor commands to apply for this step. A state with a non-finite value gives
    /// [`MotorCommands::OFF`] and leaves the controller untouched.
    pub fn update(&mut self, state: &State, setpoint: &Setpoint) -> MotorCommands {
        if !state.is_finite() {
            return MotorCommands::OFF;
        }
        if self.physics_tick == 0 {
            if self.rate_tick == 0 {
                let (attitude_sp, position) = self.position.update(state, &setpoint.sanitised());
                self.status.attitude_sp = attitude_sp;
                self.status.position = position;
            }
            self.rate_tick = (self.rate_tick + 1) % self.position_loop_divisor;

            let rates_sp = self
                .attitude
                .update(&state.attitude, &self.status.attitude_sp);
            let torque = self
                .rate
                .update(&state.rates_frd_rad_s, &rates_sp, state.landed);
            let out = self.mixer.mix(&torque, self.status.attitude_sp.thrust);
            self.rate.set_saturation(out.saturation);
            self.status.rates_sp_frd_rad_s = rates_sp;
            self.status.torque_sp = torque;
            self.status.mixer = out;
            self.commands = out.commands;
        }
        self.physics_tick = (self.physics_tick + 1) % self.rate_loop_divisor;
        self.commands
    }
}
