//! Onboard configuration: `config/onboard.toml`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use msg::signing::{RawSigningConfig, SigningConfig};
use serde::Deserialize;
use settings::{ConfigError, InvalidValue, Validate, check_range};

use crate::autopilot_url::AutopilotUrl;
use crate::safety::{RawSafetyConfig, SafetyLimits};

/// The default config, embedded so the binary runs with no file.
pub const EMBEDDED: &str = include_str!("../../config/onboard.toml");
/// Name used for the embedded config in error messages.
pub const EMBEDDED_NAME: &str = "embedded config/onboard.toml";

/// `config/onboard.toml` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawConfig {
    /// `[autopilot]`.
    pub autopilot: RawAutopilot,
    /// `[cp]`.
    pub cp: RawCp,
    /// `[signing]`.
    pub signing: RawSigningConfig,
    /// `[safety]`: setpoint limits and the geofence.
    pub safety: RawSafetyConfig,
    /// `[flight]`: take-off height, decision period without a simulator, shutdown behaviour.
    pub flight: RawFlight,
    /// `[policy]`: the run checkpoint the actor pilot flies.
    pub policy: RawPolicy,
    /// `[learning]`: online fine-tuning of the local critic (and optionally the actor).
    pub learning: RawLearning,
    /// `[task]`: the shared task spec (observation layout, action scaling, reward weights).
    pub task: task::RawTaskConfig,
    /// `[net]`: network sizes and learning settings; must be what the checkpoint was trained
    /// with (`lab train` uses the defaults, which the embedded config keeps).
    pub net: policy::RawNetConfig,
}

/// `[policy]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawPolicy {
    /// Run checkpoint directory (holding `checkpoint.json`) or manifest file; empty = none
    /// (default empty). `--checkpoint DIR` overrides it.
    pub checkpoint: String,
}

/// `[learning]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawLearning {
    /// Fine-tune the local critic online (eqs. 6-7) when the checkpoint holds it (default true).
    pub critic: bool,
    /// Also fine-tune the actor (eq. 2) and fly with OU exploration noise (default false).
    pub actor: bool,
    /// Steps queued for the learner thread, 1..=1024 (default 16); when it falls behind,
    /// further steps are dropped and counted.
    pub queue_steps: usize,
    /// With `actor = true`: actor updates between snapshots handed to the pilot, 1..=100000
    /// (default 10).
    pub actor_sync_updates: u32,
    /// Seed of the replay sampling and exploration noise (mixed with the vehicle index;
    /// default 1).
    pub seed: u64,
}

impl Default for RawLearning {
    fn default() -> Self {
        Self {
            critic: true,
            actor: false,
            queue_steps: 16,
            actor_sync_updates: 10,
            seed: 1,
        }
    }
}

/// Validated `[learning]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Learning {
    /// Fine-tune the critic.
    pub critic: bool,
    /// Fine-tune the actor (with exploration noise).
    pub actor: bool,
    /// Bounded queue to the learner thread.
    pub queue_steps: usize,
    /// Actor updates between snapshots.
    pub actor_sync_updates: u32,
    /// Seed.
    pub seed: u64,
}

impl Validate for RawLearning {
    type Valid = Learning;

    fn validate(self) -> Result<Learning, InvalidValue> {
        Ok(Learning {
            critic: self.critic,
            actor: self.actor,
            queue_steps: check_range("queue_steps", self.queue_steps, 1..=1024)?,
            actor_sync_updates: check_range(
                "actor_sync_updates",
                self.actor_sync_updates,
                1..=100_000,
            )?,
            seed: self.seed,
        })
    }
}

/// `[flight]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawFlight {
    /// Take-off height above home, m, 1..=100 (default 10, the design's altitude hold).
    pub takeoff_alt_m: f64,
    /// Decision period when no simulator paces the steps, s, 0.05..=60 (default 1).
    pub decision_period_s: f64,
    /// `"land"` or `"hold"`: what to command on Ctrl-C / SIGTERM (default `"land"`).
    pub on_shutdown: String,
    /// `"velocity"` (the request as a velocity setpoint) or `"trajectory"` (the lab world's
    /// motion from the request as a position, velocity and acceleration setpoint,
    /// [`crate::tracking`]); default `"trajectory"`.
    pub setpoints: String,
    /// `[flight.trajectory]`: the reference's motion law.
    pub trajectory: crate::tracking::RawTrajectoryConfig,
    /// `true`: no decision until the simulator's first step result (the vehicle holds in
    /// OFFBOARD), for a simulator that holds its world until every vehicle flies OFFBOARD
    /// (`sitl --wait-for-offboard`); `false` (default): decisions on the `decision_period_s`
    /// timer until a step result arrives.
    pub wait_for_simulator: bool,
}

impl Default for RawFlight {
    fn default() -> Self {
        Self {
            takeoff_alt_m: 10.0,
            decision_period_s: 1.0,
            on_shutdown: "land".to_owned(),
            setpoints: "trajectory".to_owned(),
            trajectory: crate::tracking::RawTrajectoryConfig::default(),
            wait_for_simulator: false,
        }
    }
}

/// Validated `[flight]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    /// Take-off height, m.
    pub takeoff_alt_m: f64,
    /// Decision period without a simulator.
    pub decision_period: std::time::Duration,
    /// Shutdown command.
    pub on_shutdown: crate::runtime::OnShutdown,
    /// The reference trajectory's law (`setpoints = "trajectory"`), or `None` for velocity
    /// setpoints.
    pub trajectory: Option<crate::tracking::TrajectoryParams>,
    /// No timer-paced decision: the simulator's step results alone pace them.
    pub wait_for_simulator: bool,
}

impl Validate for RawFlight {
    type Valid = Flight;

    fn validate(self) -> Result<Flight, InvalidValue> {
        let on_shutdown = match self.on_shutdown.as_str() {
            "land" => crate::runtime::OnShutdown::Land,
            "hold" => crate::runtime::OnShutdown::Hold,
            other => {
                return Err(InvalidValue::new(
                    "on_shutdown",
                    format!("{other:?}"),
                    "\"land\" or \"hold\"",
                ));
            }
        };
        let trajectory = match self.setpoints.as_str() {
            "trajectory" => Some(self.trajectory.validate()?),
            "velocity" => None,
            other => {
                return Err(InvalidValue::new(
                    "setpoints",
                    format!("{other:?}"),
                    "\"velocity\" or \"trajectory\"",
                ));
            }
        };
        Ok(Flight {
            trajectory,
            takeoff_alt_m: check_range("takeoff_alt_m", self.takeoff_alt_m, 1.0..=100.0)?,
            decision_period: std::time::Duration::from_secs_f64(check_range(
                "decision_period_s",
                self.decision_period_s,
                0.05..=60.0,
            )?),
            on_shutdown,
            wait_for_simulator: self.wait_for_simulator,
        })
    }
}

/// `[autopilot]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawAutopilot {
    /// MAVLink URL; empty = PX4 SITL convention for this vehicle (default empty).
    pub url: String,
    /// `[autopilot.signing]`: MAVLink 2 signing of the autopilot link (a PX4 or a sitl with
    /// `[signing] key_file` requires it); no key (the default): unsigned.
    pub signing: RawSigningConfig,
}

/// `[cp]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawCp {
    /// UDP address of the CP (default `127.0.0.1:14600`).
    pub address: String,
    /// MAVLink system id of the CP, 201..=254 (default 240).
    pub system_id: u8,
}

impl Default for RawCp {
    fn default() -> Self {
        Self {
            address: "127.0.0.1:14600".to_owned(),
            system_id: msg::ids::DEFAULT_CP_SYSTEM_ID,
        }
    }
}

/// Validated onboard configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The autopilot URL, `None` for the PX4 SITL convention (see [`Config::autopilot_for`]).
    pub autopilot: Option<AutopilotUrl>,
    /// UDP address of the CP.
    pub cp_address: SocketAddr,
    /// MAVLink system id of the CP.
    pub cp_system_id: u8,
    /// Signing of the CP link.
    pub signing: SigningConfig,
    /// Signing of the autopilot link.
    pub autopilot_signing: SigningConfig,
    /// Setpoint limits and geofence.
    pub safety: SafetyLimits,
    /// Flight settings.
    pub flight: Flight,
    /// The run checkpoint of `[policy] checkpoint`, if set.
    pub checkpoint: Option<PathBuf>,
    /// Online learning.
    pub learning: Learning,
    /// The task spec.
    pub task: task::TaskConfig,
    /// The networks.
    pub net: policy::NetConfig,
}

impl Validate for RawConfig {
    type Valid = Config;

    fn validate(self) -> Result<Config, InvalidValue> {
        let autopilot = match self.autopilot.url.trim() {
            "" => None,
            url => Some(url.parse::<AutopilotUrl>().map_err(|why| {
                InvalidValue::new(
                    "autopilot.url",
                    format!("{url:?} ({why})"),
                    "udpout:IP:PORT, udpin:IP:PORT, serial:DEVICE:BAUD or empty",
                )
            })?),
        };
        Ok(Config {
            autopilot,
            cp_address: settings::socket_addr("cp.address", &self.cp.address)?,
            cp_system_id: check_range("cp.system_id", self.cp.system_id, 201..=254)?,
            signing: self.signing.validate().map_err(|e| e.within("signing"))?,
            autopilot_signing: self
                .autopilot
                .signing
                .validate()
                .map_err(|e| e.within("autopilot.signing"))?,
            safety: self.safety.validate().map_err(|e| e.within("safety"))?,
            flight: self.flight.validate().map_err(|e| e.within("flight"))?,
            checkpoint: match self.policy.checkpoint.trim() {
                "" => None,
                dir => Some(PathBuf::from(dir)),
            },
            learning: self.learning.validate().map_err(|e| e.within("learning"))?,
            task: self.task.validate().map_err(|e| e.within("task"))?,
            net: coordination_fits_the_link(self.net.validate().map_err(|e| e.within("net"))?)?,
        })
    }
}

/// The CP link carries at most [`msg::onboard_to_ground::MAX_COORDINATION_DIM`] coordination
/// values, so a larger `[net] coord_dim` could never fly.
fn coordination_fits_the_link(net: policy::NetConfig) -> Result<policy::NetConfig, InvalidValue> {
    check_range(
        "net.coord_dim",
        net.coord_dim,
        1..=msg::onboard_to_ground::MAX_COORDINATION_DIM,
    )?;
    Ok(net)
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

    /// The autopilot of vehicle `vehicle`: the configured URL, or PX4 SITL's API port for it.
    pub fn autopilot_for(&self, vehicle: msg::ids::VehicleId) -> AutopilotUrl {
        self.autopilot.clone().unwrap_or_else(|| {
            // vehicle indices are below 200, so the port never overflows
            AutopilotUrl::px4_sitl(vehicle.index() as u16)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_config_equals_the_defaults_but_for_the_lab_head_team_map_and_collision() {
        let mut embedded = Config::embedded().unwrap();
        // config/lab.toml's learner: 4 axis moves, sampled (the code default is tanh), its
        // expected actor gradient, and a collision weight of -10 (the code default is the
        // paper's -100)
        assert!(matches!(
            embedded.net.actor_head,
            policy::ActorHead::Gumbel {
                actions: 4,
                hold: false,
                sample: true,
                ..
            }
        ));
        assert_eq!(embedded.task.reward.collision, -10.0);
        assert_eq!(
            embedded.net.discrete_actor_gradient,
            policy::config::DiscreteActorGradient::Expected
        );
        assert!(
            embedded.net.share_team_map,
            "the lab's team map in the explored channel"
        );
        let defaults = RawConfig::default().validate().unwrap();
        embedded.net.actor_head = defaults.net.actor_head;
        embedded.net.discrete_actor_gradient = defaults.net.discrete_actor_gradient;
        embedded.net.share_team_map = defaults.net.share_team_map;
        embedded.task.reward = defaults.task.reward;
        assert_eq!(embedded, defaults);
    }

    #[test]
    fn learning_defaults_to_the_critic() {
        // tests/config_files.rs checks that the embedded [net] and [task] are what lab trains with
        let config = Config::embedded().unwrap();
        assert_eq!(config.checkpoint, None);
        assert!(config.learning.critic && !config.learning.actor);
    }

    #[test]
    fn policy_and_learning_keys_are_read() {
        let text = "[policy]\ncheckpoint = \"runs/hmaac6\"\n[learning]\ncritic = false\nactor = true\n\
                    queue_steps = 4\nactor_sync_updates = 3\nseed = 9\n[net]\nactor_hidden = [32, 32]\n";
        let config = settings::load_str::<RawConfig>(text, "onboard.toml").unwrap();
        assert_eq!(config.checkpoint.as_deref(), Some(Path::new("runs/hmaac6")));
        assert_eq!(
            config.learning,
            Learning {
                critic: false,
                actor: true,
                queue_steps: 4,
                actor_sync_updates: 3,
                seed: 9
            }
        );
        assert_eq!(config.net.actor_hidden, vec![32, 32]);
        let err = settings::load_str::<RawConfig>("[policy]\nweights = \"x\"", "onboard.toml")
            .unwrap_err();
        assert!(err.to_string().contains("weights"), "{err}");
    }

    #[test]
    fn autopilot_defaults_to_px4_sitl_ports() {
        let config = Config::embedded().unwrap();
        let v = msg::ids::VehicleId::new(12).unwrap();
        assert_eq!(
            config.autopilot_for(v).to_string(),
            "udpout:127.0.0.1:14592"
        );
    }

    #[test]
    fn bad_values_name_the_key() {
        for (text, key) in [
            ("[autopilot]\nurl = \"tcp:x\"", "autopilot.url"),
            ("[cp]\nsystem_id = 3", "cp.system_id"),
            ("[cp]\naddress = \"cp\"", "cp.address"),
            ("[safety]\nmargin_m = -1.0", "safety.margin_m"),
            ("[flight]\non_shutdown = \"crash\"", "flight.on_shutdown"),
            ("[learning]\nqueue_steps = 0", "learning.queue_steps"),
            (
                "[learning]\nactor_sync_updates = 0",
                "learning.actor_sync_updates",
            ),
            ("[net]\nactor_hidden = []", "net.actor_hidden"),
            // valid for the networks, more than the CP link carries
            ("[net]\ncoord_dim = 17", "net.coord_dim"),
            ("[task.area]\nrows = 0", "task.area.rows"),
        ] {
            let err = settings::load_str::<RawConfig>(text, "onboard.toml").unwrap_err();
            assert!(err.to_string().contains(key), "{text}: {err}");
        }
    }
}
