//! The onboard process put together: from the validated [`Config`] and the command line's
//! choices ([`Launch`]) to a flown vehicle. [`fly`] builds the pilot (this vehicle's actor from
//! the run checkpoint, with the learner thread when its critic loaded; or the hold pilot), opens
//! the autopilot link and the CP link, runs [`runtime::run`] until the shutdown future
//! completes, and logs what the runtime and the learner did. [`check_config`] is
//! `--check-config`. `main.rs` only parses flags, sets up logging and waits for signals.

use std::fmt::Write as _;
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use msg::ids::VehicleId;
use msg::signing::SigningKey;
use rand::SeedableRng;

use crate::autopilot_link::{AutopilotLink, LinkError};
use crate::checkpoint::{CriticState, LoadError, VehiclePolicy};
use crate::config::Config;
use crate::cp_link::{CpLink, CpLinkError};
use crate::learning::{LearnerReport, LearnerThread, LearningParams};
use crate::pilot::{ActorPilot, PilotError};
use crate::record::RecordingPilot;
use crate::runtime::{self, Decision, DecisionInput, Pilot, RunSummary, RuntimeError};
use crate::startup::StartupParams;
use crate::tlog::{TlogError, TlogWriter};

/// Who flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PilotKind {
    /// The HMAAC actor of the checkpoint (and its critic fine-tuned online, see `[learning]`).
    Actor,
    /// Hold position once in OFFBOARD (a bring-up check of the autopilot link and failsafes).
    Hold,
}

/// What the command line asks of one onboard process.
#[derive(Debug, Clone, PartialEq)]
pub struct Launch {
    /// The vehicle.
    pub vehicle: VehicleId,
    /// Who flies (`None`: refused with the choices named).
    pub pilot: Option<PilotKind>,
    /// The run checkpoint (the command line's, else `[policy] checkpoint`).
    pub checkpoint: Option<PathBuf>,
    /// Record the autopilot link to this `.tlog`.
    pub tlog: Option<PathBuf>,
    /// Write every decision as JSON lines here (`record.rs`).
    pub record_observations: Option<PathBuf>,
}

/// Why the onboard process could not fly (or stopped with an error).
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// No `--pilot`.
    #[error(
        "no pilot: use `--pilot actor --checkpoint DIR` to fly a trained HMAAC actor, \
         `--pilot hold` for a bring-up flight, or `--check-config`"
    )]
    NoPilot,
    /// `--pilot actor` without a checkpoint.
    #[error(
        "--pilot actor needs a run checkpoint: `--checkpoint DIR` or `[policy] checkpoint` in \
         the config"
    )]
    NoCheckpoint,
    /// The signing key file.
    #[error("loading the CP-link signing key")]
    SigningKey(#[source] msg::signing::SigningError),
    /// The autopilot link's signing key file.
    #[error("loading the autopilot-link signing key ([autopilot.signing] key_file)")]
    AutopilotSigningKey(#[source] msg::signing::SigningError),
    /// This vehicle's networks did not load.
    #[error("loading vehicle {vehicle}'s networks from the checkpoint {}", dir.display())]
    Checkpoint {
        /// The vehicle index.
        vehicle: usize,
        /// The checkpoint given.
        dir: PathBuf,
        /// Why (boxed: a checkpoint error carries paths and shapes).
        #[source]
        source: Box<LoadError>,
    },
    /// The actor does not fit the task.
    #[error("building the actor pilot")]
    Pilot(#[source] PilotError),
    /// The learner thread did not start.
    #[error("starting the learner thread")]
    Learner(#[source] std::io::Error),
    /// The observation record file.
    #[error("creating {}", path.display())]
    Record {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The `.tlog` file.
    #[error("opening the .tlog")]
    Tlog(#[source] TlogError),
    /// The async runtime did not start.
    #[error("starting the async runtime")]
    AsyncRuntime(#[source] std::io::Error),
    /// The autopilot link did not open.
    #[error(transparent)]
    Autopilot(#[from] LinkError),
    /// The CP link did not open.
    #[error("opening the CP link to {address}")]
    CpLink {
        /// The CP's address.
        address: SocketAddr,
        /// Why.
        #[source]
        source: CpLinkError,
    },
    /// The runtime stopped with an error.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

/// Asks for no motion: the safety layer turns it into a position hold.
struct HoldPilot;

impl Pilot for HoldPilot {
    fn decide(&mut self, _input: &DecisionInput<'_>) -> Decision {
        Decision {
            request: [0.0, 0.0, 0.0],
            upload: None,
        }
    }
}

/// `--check-config`: the vehicle, its autopilot, the config, and (with a checkpoint) whether
/// this vehicle's actor loads. The signing keys are loaded too, so a bad key file is refused.
pub fn check_config(config: &Config, launch: &Launch) -> Result<String, AppError> {
    let vehicle = launch.vehicle;
    let keys = Keys::load(config)?;
    let mut text = format!(
        "vehicle {vehicle} (system id {}), autopilot {}\n{config:#?}\n",
        vehicle.system_id(),
        config.autopilot_for(vehicle)
    );
    if keys.cp.is_some() {
        text.push_str("CP link signed\n");
    }
    if keys.autopilot.is_some() {
        text.push_str("autopilot link signed\n");
    }
    if let Some(dir) = &launch.checkpoint {
        let loaded = load_policy(dir, vehicle, config)?;
        let _ = writeln!(
            text,
            "checkpoint {}: {} UAVs, vehicle {vehicle}'s actor loads; critic: {:?}",
            loaded.manifest_path.display(),
            loaded.agents,
            loaded.critic
        );
    }
    Ok(text)
}

/// Flies `launch` until `shutdown` completes (or the start-up fails), on a current-thread
/// async runtime; the learner (if any) runs on its own thread and is joined after.
pub fn fly(
    config: &Config,
    launch: &Launch,
    shutdown: impl Future<Output = ()>,
) -> Result<(), AppError> {
    let vehicle = launch.vehicle;
    let kind = launch.pilot.ok_or(AppError::NoPilot)?;
    let keys = Keys::load(config)?;
    if keys.cp.is_some() {
        tracing::info!(vehicle = vehicle.index(), "CP link is signed");
    }
    if keys.autopilot.is_some() {
        tracing::info!(vehicle = vehicle.index(), "autopilot link is signed");
    }
    let (pilot, learner): (Box<dyn Pilot>, _) = match kind {
        PilotKind::Hold => (Box::new(HoldPilot), None),
        PilotKind::Actor => {
            let dir = launch.checkpoint.as_deref().ok_or(AppError::NoCheckpoint)?;
            let (pilot, learner) = actor_pilot(dir, vehicle, config)?;
            (Box::new(pilot), learner)
        }
    };
    let pilot: Box<dyn Pilot> = match &launch.record_observations {
        Some(path) => Box::new(RecordingPilot::create(pilot, config.safety, path).map_err(
            |source| AppError::Record {
                path: path.clone(),
                source,
            },
        )?),
        None => pilot,
    };
    let tlog = launch
        .tlog
        .as_deref()
        .map(TlogWriter::create)
        .transpose()
        .map_err(AppError::Tlog)?;
    let params = runtime::RuntimeParams {
        vehicle,
        safety: config.safety,
        startup: StartupParams {
            takeoff_alt_m: config.flight.takeoff_alt_m,
            ..StartupParams::default()
        },
        decision_period: config.flight.decision_period,
        on_shutdown: config.flight.on_shutdown,
        trajectory: config.flight.trajectory,
        wait_for_simulator: config.flight.wait_for_simulator,
    };
    let with_cp = kind == PilotKind::Actor;
    let summary = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(AppError::AsyncRuntime)?
        .block_on(connect_and_run(
            config, vehicle, with_cp, keys, tlog, params, pilot, shutdown,
        ));
    // the learner is joined even when the runtime failed, so its report is not lost
    let report = learner.map(LearnerThread::join);
    let summary = summary?;
    log_summary(vehicle, &summary);
    if let Some(r) = report {
        log_learner(vehicle, &r);
    }
    Ok(())
}

/// The links' signing keys, loaded once from the config.
#[derive(Debug, Default)]
struct Keys {
    /// `[signing]`: the CP link.
    cp: Option<SigningKey>,
    /// `[autopilot.signing]`: the autopilot link.
    autopilot: Option<SigningKey>,
}

impl Keys {
    fn load(config: &Config) -> Result<Self, AppError> {
        Ok(Self {
            cp: config.signing.load_key().map_err(AppError::SigningKey)?,
            autopilot: config
                .autopilot_signing
                .load_key()
                .map_err(AppError::AutopilotSigningKey)?,
        })
    }
}

/// Opens the links and runs the runtime.
#[allow(clippy::too_many_arguments)] // one call site, the pieces `fly` built
async fn connect_and_run(
    config: &Config,
    vehicle: VehicleId,
    with_cp: bool,
    keys: Keys,
    tlog: Option<TlogWriter>,
    params: runtime::RuntimeParams,
    pilot: Box<dyn Pilot>,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, AppError> {
    let url = config.autopilot_for(vehicle);
    let mut link = AutopilotLink::connect(&url, vehicle.system_id(), tlog).await?;
    if let Some(key) = keys.autopilot {
        let replay = config
            .autopilot_signing
            .replay_state_file_of(&format!("vehicle{}.autopilot", vehicle.index()));
        link.sign(key, config.autopilot_signing.link_id, replay)?;
    }
    let local = link.local_addr().map(|a| a.port());
    tracing::info!(vehicle = vehicle.index(), autopilot = %url, local_port = ?local, "connected");
    let cp = if with_cp {
        let address = config.cp_address;
        let replay = config
            .signing
            .replay_state_file_of(&format!("vehicle{}", vehicle.index()));
        let cp = CpLink::connect(address, vehicle, keys.cp, config.signing.link_id, replay)
            .await
            .map_err(|source| AppError::CpLink { address, source })?;
        let local = cp.local_addr().map(|a| a.port());
        tracing::info!(vehicle = vehicle.index(), cp = %address, local_port = ?local, "CP link open");
        Some(cp)
    } else {
        None
    };
    Ok(runtime::run(link, cp, params, pilot, shutdown).await?)
}

fn log_summary(vehicle: VehicleId, summary: &RunSummary) {
    tracing::info!(
        vehicle = vehicle.index(),
        decisions = summary.decisions,
        setpoints = summary.setpoints,
        interventions = summary.interventions,
        reached_offboard = summary.reached_offboard,
        observations_sent = summary.observations_sent,
        coordination_received = summary.coordination_received,
        team_map_blocks = summary.team_map_blocks,
        gradients_sent = summary.gradients_sent,
        cp_send_failures = summary.cp_send_failures,
        autopilot_frames = summary.autopilot_rx.frames,
        autopilot_rejected = summary.autopilot_rx.rejected(),
        autopilot_foreign = summary.autopilot_rx.foreign_sender,
        autopilot_before_peer = summary.autopilot_rx.before_peer,
        cp_frames = summary.cp_rx.frames,
        cp_rejected = summary.cp_rx.rejected(),
        cp_signing_rejected = summary.cp_rx.signing_rejected(),
        "onboard stopped"
    );
}

fn log_learner(vehicle: VehicleId, r: &LearnerReport) {
    tracing::info!(
        vehicle = vehicle.index(),
        transitions = r.transitions,
        critic_updates = r.updates,
        steps_dropped = r.steps_dropped,
        gradients = r.gradients,
        gradients_superseded = r.gradients_superseded,
        gradients_dropped = r.gradients_dropped,
        actor_snapshots = r.actor_snapshots,
        "learner stopped"
    );
}

/// This vehicle's networks from the checkpoint, with the config's sizes (critic, targets and
/// Adam too when `[learning]` fine-tunes).
fn load_policy(dir: &Path, vehicle: VehicleId, config: &Config) -> Result<VehiclePolicy, AppError> {
    let mut rng =
        rand_chacha::ChaCha8Rng::seed_from_u64(config.learning.seed ^ vehicle.index() as u64);
    let learn = config.learning.critic || config.learning.actor;
    crate::checkpoint::load(dir, vehicle, &config.net, &config.task, learn, &mut rng).map_err(
        |source| AppError::Checkpoint {
            vehicle: vehicle.index(),
            dir: dir.to_path_buf(),
            source: Box::new(source),
        },
    )
}

/// The actor pilot of the checkpoint, with the learner thread when the critic loaded.
fn actor_pilot(
    dir: &Path,
    vehicle: VehicleId,
    config: &Config,
) -> Result<(ActorPilot, Option<LearnerThread>), AppError> {
    let loaded = load_policy(dir, vehicle, config)?;
    tracing::info!(
        vehicle = vehicle.index(),
        checkpoint = %loaded.manifest_path.display(),
        agents = loaded.agents,
        critic = ?loaded.critic,
        "loaded the actor agents.{}.actor",
        vehicle.index()
    );
    let pilot = ActorPilot::new(
        loaded.learner.actor().freeze(),
        config.net.actor_head,
        config.net.coord_dim,
        &config.task,
        vehicle,
        config.cp_system_id,
    )
    .map_err(AppError::Pilot)?
    .with_sample_temperature(config.net.discrete_sample_temperature);
    let pilot = if config.net.share_team_map {
        pilot.with_team_map()
    } else {
        pilot
    };
    if !(config.learning.critic || config.learning.actor) {
        tracing::info!(
            vehicle = vehicle.index(),
            "[learning] is off: flying the frozen actor"
        );
        return Ok((pilot, None));
    }
    if loaded.critic == CriticState::Absent {
        tracing::warn!(
            vehicle = vehicle.index(),
            "the checkpoint holds no critic for this vehicle: flying the frozen actor without learning"
        );
        return Ok((pilot, None));
    }
    let params = LearningParams {
        vehicle,
        actor: config.learning.actor,
        queue_steps: config.learning.queue_steps,
        actor_sync_updates: config.learning.actor_sync_updates,
        seed: config.learning.seed,
    };
    let (link, thread) =
        crate::learning::spawn(loaded.learner, params).map_err(AppError::Learner)?;
    tracing::info!(
        vehicle = vehicle.index(),
        actor = config.learning.actor,
        "learning online: critic (eqs. 6-7){}, dQ/da_c uploaded to the CP",
        if config.learning.actor {
            " and actor (eq. 2)"
        } else {
            ""
        }
    );
    let explore = config
        .learning
        .actor
        .then_some((config.net.ou, config.learning.seed));
    Ok((pilot.with_learning(link, explore), Some(thread)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn launch(pilot: Option<PilotKind>, checkpoint: Option<PathBuf>) -> Launch {
        Launch {
            vehicle: VehicleId::new(0).unwrap(),
            pilot,
            checkpoint,
            tlog: None,
            record_observations: None,
        }
    }

    #[test]
    fn without_a_pilot_or_a_checkpoint_nothing_flies_and_the_error_says_what_to_give() {
        let config = Config::embedded().unwrap();
        let never = std::future::pending::<()>();
        let err = fly(&config, &launch(None, None), never).unwrap_err();
        assert!(matches!(err, AppError::NoPilot), "{err}");
        assert!(err.to_string().contains("--pilot actor"));
        let never = std::future::pending::<()>();
        let err = fly(&config, &launch(Some(PilotKind::Actor), None), never).unwrap_err();
        assert!(matches!(err, AppError::NoCheckpoint), "{err}");
    }

    #[test]
    fn check_config_names_the_vehicle_and_refuses_a_missing_checkpoint() {
        let config = Config::embedded().unwrap();
        let text = check_config(&config, &launch(None, None)).unwrap();
        assert!(text.starts_with("vehicle 0 (system id 1)"), "{text}");
        let missing = std::env::temp_dir().join("onboard-app-test-no-such-checkpoint");
        let err = check_config(&config, &launch(None, Some(missing))).unwrap_err();
        assert!(
            matches!(err, AppError::Checkpoint { vehicle: 0, .. }),
            "{err}"
        );
    }
}
