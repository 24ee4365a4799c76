//! One simulated vehicle: true state, PX4-style controller, commander, parameters and battery,
//! advanced one physics tick at a time. Pure: time comes in as the simulated clock.

use std::time::Duration;

use msg::ids::VehicleId;

use crate::autopilot::battery::{Battery, BatteryParams};
use crate::autopilot::commander::{Commander, CommanderParams, Output};
use crate::autopilot::params::ParamTable;
use crate::control::{ControlParams, Controller, MixerError};
use crate::dynamics::{MotorCommands, Quadrotor, State};

/// Normalised motor command of an armed vehicle idling on the ground (PX4 spins props at idle).
pub const IDLE_COMMAND: f64 = 0.05;

/// A vehicle of the simulation.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// Which vehicle (system id = index + 1).
    pub id: VehicleId,
    /// True physical state.
    pub state: State,
    /// Arming, modes, failsafes.
    pub commander: Commander,
    /// PX4 parameters served over MAVLink.
    pub params: ParamTable,
    /// The battery.
    pub battery: Battery,
    controller: Controller,
    flying: bool,
    motors: MotorCommands,
}

impl Vehicle {
    /// A disarmed vehicle on the ground at (`north_m`, `east_m`) facing `yaw_rad`.
    pub fn new(
        id: VehicleId,
        quad: &Quadrotor,
        control: &ControlParams,
        north_m: f64,
        east_m: f64,
        yaw_rad: f64,
    ) -> Result<Self, MixerError> {
        let params = ParamTable::px4_defaults(id.system_id());
        Ok(Self {
            id,
            state: State::on_ground(north_m, east_m, yaw_rad),
            commander: Commander::new(CommanderParams::from_table(&params)),
            params,
            battery: Battery::new(BatteryParams::default()),
            controller: Controller::new(control, quad.params())?,
            flying: false,
            motors: MotorCommands::OFF,
        })
    }

    /// Re-reads the commander's parameters after a PARAM_SET.
    pub fn params_changed(&mut self) {
        self.commander
            .set_params(CommanderParams::from_table(&self.params));
    }

    /// The motor commands of the last tick.
    pub fn motors(&self) -> &MotorCommands {
        &self.motors
    }

    /// One physics tick ending at simulated time `now`.
    pub fn step(&mut self, quad: &Quadrotor, now: Duration) {
        let output = self.commander.update(now, &self.state);
        self.motors = match output {
            Output::Off => MotorCommands::OFF,
            Output::Idle => MotorCommands::splat(IDLE_COMMAND),
            Output::Fly(setpoint) => {
                if !self.flying {
                    // a fresh start: no integrator state carried over from an earlier flight
                    self.controller.reset();
                }
                self.controller.update(&self.state, &setpoint)
            }
        };
        self.flying = matches!(output, Output::Fly(_));
        quad.step(&mut self.state, &self.motors);
        let weight = quad.params().weight_n();
        let load = if weight > 0.0 {
            quad.thrust_n(&self.state) / weight
        } else {
            0.0
        };
        self.battery
            .step(quad.params().dt_s, self.commander.armed(), load);
    }
}

#[cfg(test)]
#[path = "vehicle_tests.rs"]
mod tests;
