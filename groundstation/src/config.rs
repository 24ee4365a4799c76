//! Groundstation (Coordination Point) configuration: `config/groundstation.toml`.

use std::net::SocketAddr;
use std::path::Path;

use msg::signing::{RawSigningConfig, SigningConfig};
use serde::Deserialize;
use settings::{ConfigError, InvalidValue, Validate, check_range};

/// The default config, embedded so the binary runs with no file.
pub const EMBEDDED: &str = include_str!("../../config/groundstation.toml");
/// Name used for the embedded config in error messages.
pub const EMBEDDED_NAME: &str = "embedded config/groundstation.toml";

/// `config/groundstation.toml` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    /// MAVLink system id of the CP, 201..=254 except 245 (default 240).
    pub system_id: u8,
    /// Most vehicles served at once, 1..=200 (default 200).
    pub max_vehicles: usize,
    /// Dimension k of the coordination action, 1..=16 (default 8).
    pub coordination_dim: usize,
    /// How long a step waits for late observations after the first arrives, ms, 1..=10000
    /// (default 200).
    pub step_deadline_ms: u64,
    /// `[network]`.
    pub network: RawNetwork,
    /// `[signing]`.
    pub signing: RawSigningConfig,
    /// `[task]`: the observation layout the UAVs upload (the shared task spec).
    pub task: task::RawTaskConfig,
    /// `[net]`: the high-level policy's sizes and learning rate.
    pub net: policy::RawNetConfig,
    /// Steps whose forward passes are cached for late gradients, 1..=1000 (default 8).
    pub cache_window_steps: usize,
    /// Seed of the policy's initial weights (default 1).
    pub seed: u64,
    /// Which kernels the set policy's products take: `"rows"` (default) or `"auto"`; see
    /// [`Kernels`].
    pub kernels: Kernels,
    /// `[checkpoint]`: periodic checkpoints of the CP learner, resumed from at start.
    pub checkpoint: RawCheckpoint,
    /// `[stats]`: per-UAV statistics.
    pub stats: RawStats,
}

/// `kernels`: how the CP's set policy computes its products.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernels {
    /// The row kernels at every team size: nothing allocated per product, so none in the CP's
    /// steady state (the default).
    #[default]
    Rows,
    /// The gemm for batches beyond 24 rows, as `lab train` computes: faster on a burst of many
    /// observations (the bench's 200 at once take about a millisecond less to encode), but the
    /// gemm allocates its packing buffer on every product.
    Auto,
}

impl Kernels {
    /// The policy crate's route.
    pub fn route(self) -> policy::Route {
        match self {
            Kernels::Rows => policy::Route::Rows,
            Kernels::Auto => policy::Route::Auto,
        }
    }
}

/// `[checkpoint]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawCheckpoint {
    /// Directory of the CP's checkpoints (`checkpoint.json` + weights); empty = none (default).
    pub dir: String,
    /// Decision steps between checkpoints, 1..=1000000 (default 100).
    pub interval_steps: u64,
}

impl Default for RawCheckpoint {
    fn default() -> Self {
        Self {
            dir: String::new(),
            interval_steps: 100,
        }
    }
}

/// `[stats]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawStats {
    /// Decision steps between logs of the per-UAV statistics, 0..=1000000 (0: only at
    /// shutdown; default 100).
    pub log_interval_steps: u64,
}

impl Default for RawStats {
    fn default() -> Self {
        Self {
            log_interval_steps: 100,
        }
    }
}

/// `[network]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawNetwork {
    /// UDP listen address (default `0.0.0.0:14600`).
    pub bind: String,
}

impl Default for RawConfig {
    fn default() -> Self {
        Self {
            system_id: msg::ids::DEFAULT_CP_SYSTEM_ID,
            max_vehicles: msg::ids::MAX_VEHICLES,
            coordination_dim: 8,
            step_deadline_ms: 200,
            network: RawNetwork::default(),
            signing: RawSigningConfig::default(),
            task: task::RawTaskConfig::default(),
            net: policy::RawNetConfig::default(),
            cache_window_steps: 8,
            seed: 1,
            kernels: Kernels::default(),
            checkpoint: RawCheckpoint::default(),
            stats: RawStats::default(),
        }
    }
}

impl Default for RawNetwork {
    fn default() -> Self {
        Self {
            bind: "0.0.0.0:14600".to_owned(),
        }
    }
}

/// Validated groundstation configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// MAVLink system id of the CP.
    pub system_id: u8,
    /// Most vehicles served at once.
    pub max_vehicles: usize,
    /// Dimension k of the coordination action.
    pub coordination_dim: usize,
    /// Step deadline.
    pub step_deadline: std::time::Duration,
    /// UDP listen address.
    pub bind: SocketAddr,
    /// Signing of the CP link.
    pub signing: SigningConfig,
    /// The task spec (observation layout).
    pub task: task::TaskConfig,
    /// The networks.
    pub net: policy::NetConfig,
    /// Cached steps for late gradients.
    pub cache_window_steps: usize,
    /// Seed of the initial weights.
    pub seed: u64,
    /// How the set policy computes its products.
    pub kernels: Kernels,
    /// Directory of the periodic checkpoints, if any.
    pub checkpoint_dir: Option<std::path::PathBuf>,
    /// Decision steps between checkpoints.
    pub checkpoint_interval_steps: u64,
    /// Decision steps between statistics logs (0: only at shutdown).
    pub stats_log_interval_steps: u64,
}

impl Validate for RawConfig {
    type Valid = Config;

    fn validate(self) -> Result<Config, InvalidValue> {
        let system_id = check_range("system_id", self.system_id, 201..=254)?;
        if system_id == 245 {
            return Err(InvalidValue::new(
                "system_id",
                245,
                "201..=254 except 245 (MAVSDK's ground station)",
            ));
        }
        let config = Config {
            system_id,
            max_vehicles: check_range(
                "max_vehicles",
                self.max_vehicles,
                1..=msg::ids::MAX_VEHICLES,
            )?,
            coordination_dim: check_range(
                "coordination_dim",
                self.coordination_dim,
                1..=msg::onboard_to_ground::MAX_COORDINATION_DIM,
            )?,
            step_deadline: std::time::Duration::from_millis(check_range(
                "step_deadline_ms",
                self.step_deadline_ms,
                1..=10_000,
            )?),
            bind: settings::socket_addr("network.bind", &self.network.bind)?,
            signing: self.signing.validate().map_err(|e| e.within("signing"))?,
            task: self.task.validate().map_err(|e| e.within("task"))?,
            net: self.net.validate().map_err(|e| e.within("net"))?,
            cache_window_steps: check_range(
                "cache_window_steps",
                self.cache_window_steps,
                1..=1000,
            )?,
            seed: self.seed,
            kernels: self.kernels,
            checkpoint_dir: match self.checkpoint.dir.trim() {
                "" => None,
                dir => Some(dir.into()),
            },
            checkpoint_interval_steps: check_range(
                "checkpoint.interval_steps",
                self.checkpoint.interval_steps,
                1..=1_000_000,
            )?,
            stats_log_interval_steps: check_range(
                "stats.log_interval_steps",
                self.stats.log_interval_steps,
                0..=1_000_000,
            )?,
        };
        // across tables: the width the UAVs upload and the CP's policy output must agree
        if config.coordination_dim != config.net.coord_dim {
            return Err(InvalidValue::new(
                "coordination_dim",
                config.coordination_dim,
                format!(
                    "the [net] coord_dim of this file ({})",
                    config.net.coord_dim
                ),
            ));
        }
        Ok(config)
    }
}

impl Config {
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
    fn embedded_config_equals_the_defaults_but_for_the_set_policy_and_the_lab_head() {
        let mut embedded = Config::embedded().unwrap();
        // the CP serves any N, so it ships the set policy; the code default is the paper's flat one
        assert_eq!(embedded.net.high_level, policy::HighLevelVariant::Set);
        // the lab's learner (config/lab.toml): 4 axis moves, sampled; the code default is tanh
        assert!(matches!(
            embedded.net.actor_head,
            policy::ActorHead::Gumbel {
                actions: 4,
                hold: false,
                sample: true,
                ..
            }
        ));
        assert!(embedded.net.share_team_map, "the lab's team map, broadcast");
        let defaults = RawConfig::default().validate().unwrap();
        embedded.net.high_level = defaults.net.high_level;
        embedded.net.actor_head = defaults.net.actor_head;
        embedded.net.share_team_map = defaults.net.share_team_map;
        assert_eq!(embedded, defaults);
        assert_eq!(embedded.system_id, 240);
        assert_eq!(embedded.signing.key_file, None);
        assert_eq!(embedded.checkpoint_dir, None);
        assert_eq!(embedded.checkpoint_interval_steps, 100);
    }

    #[test]
    fn checkpoint_and_stats_keys_are_read() {
        let text = "[checkpoint]\ndir = \"cp-ckpt\"\ninterval_steps = 5\n[stats]\nlog_interval_steps = 0\n";
        let c = settings::load_str::<RawConfig>(text, "gs.toml").unwrap();
        assert_eq!(c.checkpoint_dir.as_deref(), Some(Path::new("cp-ckpt")));
        assert_eq!(
            (c.checkpoint_interval_steps, c.stats_log_interval_steps),
            (5, 0)
        );
    }

    #[test]
    fn the_kernels_are_chosen_by_name() {
        let rows = settings::load_str::<RawConfig>("", "gs.toml").unwrap();
        assert_eq!(rows.kernels.route(), policy::Route::Rows);
        let auto = settings::load_str::<RawConfig>("kernels = \"auto\"", "gs.toml").unwrap();
        assert_eq!(auto.kernels.route(), policy::Route::Auto);
        let err = settings::load_str::<RawConfig>("kernels = \"gemm\"", "gs.toml").unwrap_err();
        assert!(err.to_string().contains("gemm"), "{err}");
    }

    #[test]
    fn bad_values_name_the_key() {
        for (text, key) in [
            ("system_id = 245", "system_id"),
            ("system_id = 100", "system_id"),
            ("coordination_dim = 17", "coordination_dim"),
            ("coordination_dim = 4", "coordination_dim"),
            ("[network]\nbind = \"nowhere\"", "network.bind"),
            (
                "[checkpoint]\ninterval_steps = 0",
                "checkpoint.interval_steps",
            ),
            ("[checkpoint]\nevery = 3", "every"),
            (
                "[stats]\nlog_interval_steps = 2000000",
                "stats.log_interval_steps",
            ),
        ] {
            let err = settings::load_str::<RawConfig>(text, "gs.toml").unwrap_err();
            assert!(err.to_string().contains(key), "{text}: {err}");
            assert!(err.to_string().contains("gs.toml"), "{text}: {err}");
        }
    }
}
