//! sitl configuration: `config/sitl.toml`.

use std::path::Path;

use msg::config::{ConfigError, InvalidValue, Validate, check_range};
use serde::Deserialize;

use crate::control::params::{ControlParams, RawControlParams};
use crate::dynamics::{DynamicsParams, RawDynamicsParams};

/// The default config, embedded so `sitl` runs with no file.
pub const EMBEDDED: &str = include_str!("../../config/sitl.toml");
/// Name used for the embedded config in error messages.
pub const EMBEDDED_NAME: &str = "embedded config/sitl.toml";

/// Largest port offset: keeps every PX4 SITL port (at most 18570 + 199 + offset) below 65536.
pub const MAX_PORT_OFFSET: u16 = 40_000;

/// `config/sitl.toml` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    /// Vehicles simulated by one process, 1..=200 (default 1).
    pub vehicles: usize,
    /// Simulated seconds per wall-clock second, 0.1..=1000 (default 1).
    pub speed_factor: f64,
    /// Added to every PX4 SITL port so several sitl processes (or tests) run side by side,
    /// 0..=40000 (default 0).
    pub port_offset: u16,
    /// `[dynamics]`: the quadrotor (PX4 Iris numbers by default).
    pub dynamics: RawDynamicsParams,
    /// `[control]`: the PX4-style cascade, PX4 parameter names and defaults.
    pub control: RawControlParams,
}

impl Default for RawConfig {
    fn default() -> Self {
        Self {
            vehicles: 1,
            speed_factor: 1.0,
            port_offset: 0,
            dynamics: RawDynamicsParams::default(),
            control: RawControlParams::default(),
        }
    }
}

/// Validated sitl configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Vehicles simulated by one process.
    pub vehicles: usize,
    /// Simulated seconds per wall-clock second.
    pub speed_factor: f64,
    /// Offset added to every PX4 SITL port.
    pub port_offset: u16,
    /// The quadrotor.
    pub dynamics: DynamicsParams,
    /// The flight controller.
    pub control: ControlParams,
}

impl Validate for RawConfig {
    type Valid = Config;

    fn validate(self) -> Result<Config, InvalidValue> {
        Ok(Config {
            vehicles: check_range("vehicles", self.vehicles, 1..=msg::ids::MAX_VEHICLES)?,
            speed_factor: check_range("speed_factor", self.speed_factor, 0.1..=1000.0)?,
            port_offset: check_range("port_offset", self.port_offset, 0..=MAX_PORT_OFFSET)?,
            dynamics: self.dynamics.validate().map_err(|e| e.within("dynamics"))?,
            control: self.control.validate().map_err(|e| e.within("control"))?,
        })
    }
}

impl Config {
    /// The embedded default config.
    pub fn embedded() -> Result<Self, ConfigError> {
        Self::load(None)
    }

    /// A config file, or the embedded default when `path` is `None`.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        msg::config::load_or_embedded::<RawConfig>(path, EMBEDDED, EMBEDDED_NAME)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_config_equals_the_defaults() {
        assert_eq!(
            Config::embedded().unwrap(),
            RawConfig::default().validate().unwrap()
        );
    }

    #[test]
    fn bad_values_name_the_key() {
        for (text, key) in [
            ("vehicles = 0", "vehicles"),
            ("vehicles = 201", "vehicles"),
            ("speed_factor = nan", "speed_factor"),
            ("[dynamics]\nmass_kg = -1.0", "dynamics.mass_kg"),
            ("[control]\nMPC_XY_P = -1.0", "control.MPC_XY_P"),
        ] {
            let err = msg::config::load_str::<RawConfig>(text, "sitl.toml").unwrap_err();
            assert!(err.to_string().contains(key), "{text}: {err}");
        }
    }
}
