//! sitl configuration: `config/sitl.toml`.

use std::path::Path;

use serde::Deserialize;
use settings::{ConfigError, InvalidValue, Validate, check_range};

use crate::autopilot::geo::Home;
use crate::control::params::{ControlParams, RawControlParams};
use crate::dynamics::{DynamicsParams, RawDynamicsParams};
use crate::radio::{RadioConfig, RawRadioConfig};
use task::{RawTaskConfig, TaskConfig};
use world::{EpisodeSeed, LayoutSeed, RawWorldConfig, WorldConfig};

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
    /// IP address every vehicle link and the radio bind (default `127.0.0.1`: this machine only;
    /// `0.0.0.0` for other hosts, as PX4 SITL binds).
    pub bind_address: String,
    /// The map searched: `test:K` or `train:K` (disjoint seed sets, see `world::seeds`).
    /// Default `test:0`.
    pub layout_seed: String,
    /// Seed of the detector's misses and false alarms (default 1).
    pub noise_seed: u64,
    /// Hold the world (no steps scored, no HMAAC_STEP_RESULT or HMAAC_EGO_GRID) until every
    /// vehicle is in OFFBOARD, so the first episode is flown rather than spent taking off
    /// (default false: the world steps from boot).
    pub wait_for_offboard: bool,
    /// `[home]`: the geographic origin of the shared local frame.
    pub home: RawHome,
    /// `[task]`: the search task (area, observation, reward, horizon, decision period).
    pub task: RawTaskConfig,
    /// `[world]`: layout generation, CP position, detector, collision radius.
    pub world: RawWorldConfig,
    /// `[radio]`: the UAV <-> CP relay with the link model.
    pub radio: RawRadioConfig,
    /// `[signing]`: MAVLink 2 signing of every vehicle's links (default: unsigned).
    pub signing: msg::signing::RawSigningConfig,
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
            bind_address: "127.0.0.1".to_owned(),
            layout_seed: "test:0".to_owned(),
            noise_seed: 1,
            wait_for_offboard: false,
            task: RawTaskConfig::default(),
            world: RawWorldConfig::default(),
            home: RawHome::default(),
            radio: RawRadioConfig::default(),
            signing: msg::signing::RawSigningConfig::default(),
            dynamics: RawDynamicsParams::default(),
            control: RawControlParams::default(),
        }
    }
}

/// `[home]` (PX4 SITL's default home, Zurich, unless set).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawHome {
    /// Latitude, degrees, -90..=90 (default 47.397742).
    pub lat_deg: f64,
    /// Longitude, degrees, -180..=180 (default 8.545594).
    pub lon_deg: f64,
    /// Altitude above mean sea level, m, -500..=9000 (default 488).
    pub alt_amsl_m: f64,
}

impl Default for RawHome {
    fn default() -> Self {
        Self {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_amsl_m: 488.0,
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
    /// IP address the links bind.
    pub bind_address: std::net::IpAddr,
    /// Layout and detector seeds of the world.
    pub episode_seed: EpisodeSeed,
    /// The world waits until every vehicle is in OFFBOARD before its first step, and tells
    /// every vehicle its start (ego grid and a step-0 result) when it begins.
    pub wait_for_offboard: bool,
    /// Where each finished episode's results go (JSON, see [`crate::results`]). Set by
    /// `sitl --results FILE` only; no config key.
    pub results: Option<std::path::PathBuf>,
    /// The search task.
    pub task: TaskConfig,
    /// The world.
    pub world: WorldConfig,
    /// Geographic origin of the local frame.
    pub home: Home,
    /// The radio.
    pub radio: RadioConfig,
    /// Signing of the vehicles' links (`key_file` unset: unsigned).
    pub signing: msg::signing::SigningConfig,
    /// The quadrotor.
    pub dynamics: DynamicsParams,
    /// The flight controller.
    pub control: ControlParams,
}

impl Validate for RawConfig {
    type Valid = Config;

    fn validate(self) -> Result<Config, InvalidValue> {
        let config = Config {
            vehicles: check_range("vehicles", self.vehicles, 1..=msg::ids::MAX_VEHICLES)?,
            speed_factor: check_range("speed_factor", self.speed_factor, 0.1..=1000.0)?,
            port_offset: check_range("port_offset", self.port_offset, 0..=MAX_PORT_OFFSET)?,
            bind_address: self.bind_address.parse().map_err(|_| {
                InvalidValue::new(
                    "bind_address",
                    &self.bind_address,
                    "an IP address, e.g. 0.0.0.0",
                )
            })?,
            episode_seed: EpisodeSeed {
                layout: self.layout_seed.parse::<LayoutSeed>().map_err(|e| {
                    InvalidValue::new(
                        "layout_seed",
                        format!("{:?} ({e})", self.layout_seed),
                        "test:K or train:K",
                    )
                })?,
                noise: self.noise_seed,
            },
            wait_for_offboard: self.wait_for_offboard,
            results: None,
            task: self.task.validate().map_err(|e| e.within("task"))?,
            world: self.world.validate().map_err(|e| e.within("world"))?,
            home: Home {
                lat_deg: check_range("home.lat_deg", self.home.lat_deg, -90.0..=90.0)?,
                lon_deg: check_range("home.lon_deg", self.home.lon_deg, -180.0..=180.0)?,
                alt_amsl_m: check_range("home.alt_amsl_m", self.home.alt_amsl_m, -500.0..=9000.0)?,
            },
            radio: self.radio.validate().map_err(|e| e.within("radio"))?,
            signing: {
                if !self.signing.replay_state_file.trim().is_empty() {
                    return Err(InvalidValue::new(
                        "signing.replay_state_file",
                        &self.signing.replay_state_file,
                        "empty: sitl keeps no replay state (every run is a fresh world)",
                    ));
                }
                self.signing.validate().map_err(|e| e.within("signing"))?
            },
            dynamics: self.dynamics.validate().map_err(|e| e.within("dynamics"))?,
            control: self.control.validate().map_err(|e| e.within("control"))?,
        };
        config.check_ports()?;
        Ok(config)
    }
}

impl Config {
    /// The check across keys that the command line can change too (`--vehicles`,
    /// `--port-offset`): with the radio on, the last vehicle's relay port,
    /// `radio.relay_port + port_offset + vehicles - 1`, must fit in 16 bits (it wrapped to a
    /// low port before). Run after every override.
    pub fn check_ports(&self) -> Result<(), InvalidValue> {
        let last = u32::from(self.radio.relay_port)
            + u32::from(self.port_offset)
            + self.vehicles.saturating_sub(1) as u32;
        if self.radio.enabled && last > u32::from(u16::MAX) {
            return Err(InvalidValue::new(
                "radio.relay_port",
                format!(
                    "{} (+ port_offset {} + {} vehicles: last relay port {last})",
                    self.radio.relay_port, self.port_offset, self.vehicles
                ),
                "a first relay port that leaves every vehicle's port at most 65535",
            ));
        }
        Ok(())
    }

    /// The embedded default config.
    pub fn embedded() -> Result<Self, ConfigError> {
        Self::load(None)
    }

    /// A config file, or the embedded default when `path` is `None`.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        settings::load_or_embedded::<RawConfig>(path, EMBEDDED, EMBEDDED_NAME)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_config_equals_the_defaults_but_for_the_radio_loss_and_collision() {
        let mut embedded = Config::embedded().unwrap();
        // the lab's collision weight (config/lab.toml): -10 instead of the paper's -100
        assert_eq!(embedded.task.reward.collision, -10.0);
        embedded.task.reward = task::TaskConfig::default().reward;
        // the shipped radio models the paper's p = 0.3 (off until enabled); the code default is lossless
        assert_eq!(
            embedded.radio.link,
            msg::link::LinkConfig {
                uplink: msg::link::ChannelConfig {
                    latency: std::time::Duration::from_millis(20),
                    jitter: std::time::Duration::from_millis(5),
                    ..msg::link::ChannelConfig::bernoulli(0.3)
                },
                downlink: msg::link::ChannelConfig {
                    latency: std::time::Duration::from_millis(20),
                    jitter: std::time::Duration::from_millis(5),
                    ..msg::link::ChannelConfig::bernoulli(0.3)
                },
            }
        );
        let defaults = RawConfig::default().validate().unwrap();
        embedded.radio.link = defaults.radio.link;
        assert_eq!(embedded, defaults);
    }

    #[test]
    fn relay_ports_past_65535_are_an_error_naming_the_key() {
        let text = "port_offset = 5600\n[radio]\nenabled = true\nrelay_port = 60000";
        let err = settings::load_str::<RawConfig>(text, "sitl.toml").unwrap_err();
        assert!(err.to_string().contains("radio.relay_port"), "{err}");
        assert!(err.to_string().contains("65600"), "{err}");
        // the same ports with the radio off bind nothing past 65535
        let off = "port_offset = 5600\n[radio]\nrelay_port = 60000";
        let mut config = settings::load_str::<RawConfig>(off, "sitl.toml").unwrap();
        config.radio.enabled = true;
        config.port_offset = 0;
        config.vehicles = 200;
        assert!(config.check_ports().is_ok(), "60000 + 199");
        config.port_offset = 5337;
        assert!(config.check_ports().is_err(), "60000 + 5337 + 199 = 65536");
    }

    #[test]
    fn bad_values_name_the_key() {
        for (text, key) in [
            ("vehicles = 0", "vehicles"),
            ("vehicles = 201", "vehicles"),
            ("speed_factor = nan", "speed_factor"),
            ("bind_address = \"local\"", "bind_address"),
            ("[home]\nlat_deg = 91.0", "home.lat_deg"),
            ("layout_seed = \"valid:3\"", "layout_seed"),
            ("[task.reward]\ncollision = nan", "task.reward.collision"),
            (
                "[world]\ncollision_radius_m = -1.0",
                "world.collision_radius_m",
            ),
            ("[dynamics]\nmass_kg = -1.0", "dynamics.mass_kg"),
            ("[control]\nMPC_XY_P = -1.0", "control.MPC_XY_P"),
        ] {
            let err = settings::load_str::<RawConfig>(text, "sitl.toml").unwrap_err();
            assert!(err.to_string().contains(key), "{text}: {err}");
        }
    }
}
