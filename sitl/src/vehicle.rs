//! One simulated vehicle: true state, PX4-style controller, commander, parameters and battery,
//! advanced one physics tick at a time. Pure: time comes in as the simulated clock.

use std::time::Duration;

use msg::ids::VehicleId;

use crate::autopilot::battery::{Battery, BatteryParams};
use crate::autopilot::commander::{Commander, CommanderParams, Output};
use crate::autopilot::params::{ParamTable, ParamValue, WIDE_RANGE};
use crate::control::{ControlParams, Controller, MixerError, RawControlParams};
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
    control: ControlParams,
    dynamics: crate::dynamics::DynamicsParams,
    flying: bool,
    motors: MotorCommands,
}

/// The controller gains served as MAVLink parameters: every PX4-named key of `[control]`
/// (`MPC_*`, `MC_*`, `IMU_*`) with its present value. Names are 'static so the table can hold
/// them: they come from a fixed set, leaked once per name.
fn control_params(control: &ControlParams) -> Vec<(&'static str, f32)> {
    use std::sync::{Mutex, OnceLock};
    static NAMES: OnceLock<Mutex<Vec<&'static str>>> = OnceLock::new();
    let raw = RawControlParams::from(control);
    let Ok(toml::Value::Table(table)) = toml::Value::try_from(&raw) else {
        return Vec::new();
    };
    let names = NAMES.get_or_init(|| Mutex::new(Vec::new()));
    let mut names = names
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    table
        .iter()
        .filter(|(k, _)| {
            k.len() <= 16
                && k.chars()
                    .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
        })
        .filter_map(|(k, v)| {
            let value = v.as_float().or_else(|| v.as_integer().map(|i| i as f64))? as f32;
            let name = match names.iter().find(|n| **n == k.as_str()) {
                Some(n) => *n,
                None => {
                    let leaked: &'static str = Box::leak(k.clone().into_boxed_str());
                    names.push(leaked);
                    leaked
                }
            };
            Some((name, value))
        })
        .collect()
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
        let mut params = ParamTable::px4_defaults(id.system_id());
        for (name, value) in control_params(control) {
            params.add_real32(name, value, WIDE_RANGE.0, WIDE_RANGE.1);
        }
        Ok(Self {
            id,
            state: State::on_ground(north_m, east_m, yaw_rad),
            commander: Commander::new(CommanderParams::from_table(&params)),
            params,
            battery: Battery::new(BatteryParams::default()),
            controller: Controller::new(control, quad.params())?,
            control: control.clone(),
            dynamics: quad.params().clone(),
            flying: false,
            motors: MotorCommands::OFF,
        })
    }

    /// Re-reads the commander's parameters after a PARAM_SET, and the controller's gains: when
    /// the table's gains validate as a controller config, the controller is rebuilt with them
    /// (its integrators restart); when they do not, every gain goes back to the value in use.
    /// Returns `false` in that case.
    pub fn params_changed(&mut self) -> bool {
        self.commander
            .set_params(CommanderParams::from_table(&self.params));
        let Ok(toml::Value::Table(mut table)) =
            toml::Value::try_from(RawControlParams::from(&self.control))
        else {
            return true;
        };
        let mut changed = false;
        for (name, value) in table.iter_mut() {
            if let (Some((_, p)), Some(old)) = (self.params.by_name(name), value.as_float()) {
                let now = p.value.as_f64();
                if (old as f32 as f64) != now {
                    *value = toml::Value::Float(now);
                    changed = true;
                }
            }
        }
        if !changed {
            return true;
        }
        let rebuilt = toml::Value::Table(table)
            .try_into::<RawControlParams>()
            .ok()
            .and_then(|raw| settings::Validate::validate(raw).ok())
            .and_then(|control| {
                Controller::new(&control, &self.dynamics)
                    .ok()
                    .map(|c| (control, c))
            });
        match rebuilt {
            Some((control, controller)) => {
                self.control = control;
                self.controller = controller;
                self.flying = false;
                true
            }
            None => {
                for (name, value) in control_params(&self.control) {
                    let _ = self.params.set(name, ParamValue::Real32(value));
                }
                false
            }
        }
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
