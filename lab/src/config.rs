//! lab configuration: `config/lab.toml`.

use std::path::Path;
use std::time::Duration;

use msg::config::{ConfigError, InvalidValue, Validate, check_range};
use msg::link::{LinkConfig, RawLinkConfig};
use serde::Deserialize;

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
    /// Decision period, s, 0.01..=60 (default 1.0).
    pub decision_period_s: f64,
    /// `[link]`: the UAV <-> CP link model (default lossless).
    pub link: RawLinkConfig,
}

impl Default for RawConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            decision_period_s: 1.0,
            link: RawLinkConfig::default(),
        }
    }
}

/// Validated lab configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Seed of every random stream of a run.
    pub seed: u64,
    /// Decision period.
    pub decision_period: Duration,
    /// The UAV <-> CP link model.
    pub link: LinkConfig,
}

impl Validate for RawConfig {
    type Valid = Config;

    fn validate(self) -> Result<Config, InvalidValue> {
        let period = check_range("decision_period_s", self.decision_period_s, 0.01..=60.0)?;
        Ok(Config {
            seed: self.seed,
            decision_period: Duration::from_secs_f64(period),
            link: self.link.validate().map_err(|e| e.within("link"))?,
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
    fn embedded_config_loads_with_the_papers_p() {
        let config = Config::embedded().unwrap();
        assert_eq!(config.link.uplink.loss_probability, 0.3);
        assert_eq!(config.link.downlink.latency, Duration::from_millis(20));
        assert_eq!(config.decision_period, Duration::from_secs(1));
    }

    #[test]
    fn bad_link_values_name_the_nested_key() {
        let err =
            msg::config::load_str::<RawConfig>("[link.uplink]\nloss_probability = 2.0", "lab.toml")
                .unwrap_err();
        assert!(
            err.to_string().contains("link.uplink.loss_probability"),
            "{err}"
        );
    }
}
