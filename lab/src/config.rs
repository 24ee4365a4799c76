//! lab configuration: `config/lab.toml`, read in two stages like every process's config:
//! [`RawConfig`] (serde, `deny_unknown_fields`, missing keys take their defaults) is checked
//! once into [`Config`].
//!
//! - `seed`: the run seed every random stream of a run is derived from.
//! - `[task]`: the search task ([`task::RawTaskConfig`]): area, observation, camera, action
//!   scaling, reward, horizon and decision period. The same keys as in `sitl.toml` and
//!   `onboard.toml`.
//! - `[world]`: the simulated world ([`world::RawWorldConfig`]): collision radius,
//!   layout generator, CP position, detector noise, kinematic limits.
//! - `[link]`: the UAV <-> CP link model ([`msg::link::RawLinkConfig`]).
//! - `[net]`: the learners' network and optimisation settings ([`policy::RawNetConfig`]), the
//!   same keys as the groundstation's and onboard's `[net]`, so their checkpoints fit.
//!
//! An invalid value names its dotted key (`task.episode.horizon_steps`,
//! `world.layout.victims`, `link.uplink.loss_probability`).

use std::path::Path;

use msg::link::{LinkConfig, RawLinkConfig};
use serde::Deserialize;
use settings::{ConfigError, InvalidValue, Validate};
use task::{RawTaskConfig, TaskConfig};
use world::{RawWorldConfig, WorldConfig};

/// The default config, embedded so the binary runs with no file.
pub const EMBEDDED: &str = include_str!("../../config/lab.toml");
/// Name used for the embedded config in error messages.
pub const EMBEDDED_NAME: &str = "embedded config/lab.toml";

/// `config/lab.toml` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    /// Seed of every random stream of a run (default 1).
    pub seed: u64,
    /// `[task]`: the search task shared with sitl and onboard (default: the paper's).
    pub task: RawTaskConfig,
    /// `[world]`: the simulated world (default: 20x20 cells, 2 buildings, 10 victims).
    pub world: RawWorldConfig,
    /// `[link]`: the UAV <-> CP link model (default lossless).
    pub link: RawLinkConfig,
    /// `[net]`: network sizes, rates, noise and replay of the learners (default: the paper's).
    pub net: policy::RawNetConfig,
}

impl Default for RawConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            task: RawTaskConfig::default(),
            world: RawWorldConfig::default(),
            link: RawLinkConfig::default(),
            net: policy::RawNetConfig::default(),
        }
    }
}

/// Validated lab configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Seed of every random stream of a run.
    pub seed: u64,
    /// The search task (its `episode.decision_period` is the lab's decision period).
    pub task: TaskConfig,
    /// The simulated world.
    pub world: WorldConfig,
    /// The UAV <-> CP link model.
    pub link: LinkConfig,
    /// The learners' networks and optimisation.
    pub net: policy::NetConfig,
}

impl Validate for RawConfig {
    type Valid = Config;

    fn validate(self) -> Result<Config, InvalidValue> {
        let task = self.task.validate().map_err(|e| e.within("task"))?;
        let world = self.world.validate().map_err(|e| e.within("world"))?;
        // The one cross-table rule of the world (`World::new` checks it too): the vehicles start
        // a cell apart, so the collision radius must stay below a cell. Caught here, at load time.
        let cell_m = task.area.cell_m();
        if world.collision_radius_m >= cell_m {
            return Err(InvalidValue::new(
                "world.collision_radius_m",
                world.collision_radius_m,
                format!("0 ..< task.area.cell_m = {cell_m} (the starts are a cell apart)"),
            ));
        }
        let net = self.net.validate().map_err(|e| e.within("net"))?;
        // The CP's team map is read from the observations: they must carry it.
        if let Err(e) = task::team_context::TeamContext::new(&task, 1) {
            if net.coord_context == policy::config::CoordContext::TeamMap {
                return Err(InvalidValue::new(
                    "net.coord_context",
                    "\"team_map\"",
                    e.to_string(),
                ));
            }
            if net.share_team_map {
                return Err(InvalidValue::new("net.share_team_map", true, e.to_string()));
            }
        }
        Ok(Config {
            seed: self.seed,
            task,
            world,
            link: self.link.validate().map_err(|e| e.within("link"))?,
            net,
        })
    }
}

impl Config {
    /// The embedded default config.
    pub fn embedded() -> Result<Self, ConfigError> {
        Self::load(None)
    }

    /// The CP's team map for `agents` UAVs when `net.coord_context = "team_map"` or
    /// `net.share_team_map` (`None` otherwise): the tail of every `a_c`, or the map it sends.
    pub fn team_map(&self, agents: usize) -> Option<task::team_context::CpTeamMap> {
        task::team_context::CpTeamMap::new(
            &self.task,
            agents,
            self.net.coord_context == policy::config::CoordContext::TeamMap,
            self.net.share_team_map,
        )
        .expect("validated with the config: the observation carries the map")
    }

    /// A config file, or the embedded default when `path` is `None`.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        settings::load_or_embedded::<RawConfig>(path, EMBEDDED, EMBEDDED_NAME)
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use settings::load_str;

    use super::*;

    fn invalid_key(text: &str) -> String {
        match load_str::<RawConfig>(text, "lab.toml") {
            Err(ConfigError::Invalid { invalid, .. }) => invalid.key,
            other => panic!("{text}: expected an invalid value, got {other:?}"),
        }
    }

    #[test]
    fn embedded_config_loads_with_the_papers_p_and_task() {
        let config = Config::embedded().unwrap();
        assert_eq!(config.link.uplink.loss_probability, 0.3);
        assert_eq!(config.link.downlink.latency, Duration::from_millis(20));
        // The shipped file writes out the defaults of both tables but for the collision weight:
        // -10 instead of the paper's -100 (config/paper.toml keeps it).
        assert_eq!(config.task.reward.collision, -10.0);
        let mut task = config.task;
        task.reward = TaskConfig::default().reward;
        assert_eq!(task, TaskConfig::default());
        assert_eq!(config.world, WorldConfig::default());
        assert_eq!(config.task.episode.decision_period, Duration::from_secs(1));
        assert_eq!(config.task.episode.horizon_steps, 200);
        assert_eq!(config.seed, 1);
    }

    #[test]
    fn an_empty_file_is_the_default() {
        let config = load_str::<RawConfig>("", "lab.toml").unwrap();
        assert_eq!(config.task, TaskConfig::default());
        assert_eq!(config.world, WorldConfig::default());
    }

    #[test]
    fn bad_nested_values_name_the_dotted_key() {
        for (text, key) in [
            (
                "[link.uplink]\nloss_probability = 2.0",
                "link.uplink.loss_probability",
            ),
            (
                "[task.episode]\nhorizon_steps = 0",
                "task.episode.horizon_steps",
            ),
            (
                "[task.episode]\ndecision_period_s = 100",
                "task.episode.decision_period_s",
            ),
            (
                "[task.observation]\ngrid_side = 8",
                "task.observation.grid_side",
            ),
            ("[world.layout]\nvictims = 20000", "world.layout.victims"),
            (
                "[world.kinematics]\nsubsteps = 0",
                "world.kinematics.substeps",
            ),
            (
                "[world]\ncollision_radius_m = 5.0",
                "world.collision_radius_m",
            ),
            (
                "[task.area]\ncell_m = 1.0\n[world]\ncollision_radius_m = 1.5",
                "world.collision_radius_m",
            ),
            // the CP's team map is read from the observations' explored channel
            (
                "[task.observation]\nchannels = \"obstacles_only\"\n[net]\nshare_team_map = true",
                "net.share_team_map",
            ),
            (
                "[task.observation]\nframe = \"body\"\n[net]\ncoord_dim = 12\ncoord_context = \"team_map\"",
                "net.coord_context",
            ),
            ("[net]\ncoord_context = \"team_map\"", "net.coord_context"),
        ] {
            assert_eq!(invalid_key(text), key, "{text}");
        }
    }

    #[test]
    fn unknown_keys_are_errors_naming_the_key() {
        for (text, key) in [
            ("decision_period_s = 1.0", "decision_period_s"),
            ("[task.episode]\nhorizon = 10", "horizon"),
            ("[world.layout]\nbuilding = 3", "building"),
        ] {
            match load_str::<RawConfig>(text, "lab.toml") {
                Err(e @ ConfigError::Parse { .. }) => {
                    assert!(e.to_string().contains(key), "{text}: {e}")
                }
                other => panic!("{text}: expected a parse error, got {other:?}"),
            }
        }
    }
}
