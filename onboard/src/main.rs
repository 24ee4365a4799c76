//! `onboard`: the HMAAC companion-computer runtime of one UAV.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    name = "onboard",
    version,
    about = "HMAAC companion-computer runtime of one UAV"
)]
struct Cli {
    /// Config file (default: the embedded config/onboard.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// 0-based vehicle index (MAVLink system id = index + 1), 0..=199.
    #[arg(long, default_value_t = 0)]
    vehicle: usize,
    /// Validate the config, print it and exit.
    #[arg(long)]
    check_config: bool,
    /// Who flies: `actor` flies this vehicle's HMAAC actor `agents.{I}.actor` from the run
    /// checkpoint (and fine-tunes its critic online, see `[learning]`); `hold` takes off,
    /// enters OFFBOARD and holds position (a bring-up check of the autopilot link and the
    /// failsafes).
    #[arg(long, value_enum)]
    pilot: Option<PilotKind>,
    /// Run checkpoint written by `lab train` (a directory holding `checkpoint.json`, or the
    /// manifest itself); overrides `[policy] checkpoint` of the config.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Record the autopilot link to this `.tlog` (readable by pymavlink's mavlogdump.py).
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// Write every decision (simulator step, ego-grid step, position and heading estimate,
    /// request, streamed command, observation vector) to FILE as JSON lines; format in
    /// `onboard/src/record.rs`.
    #[arg(long, value_name = "FILE")]
    record_observations: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PilotKind {
    /// The HMAAC actor of the checkpoint.
    Actor,
    /// Hold position once in OFFBOARD.
    Hold,
}

/// Asks for no motion: the safety layer turns it into a position hold.
struct HoldPilot;

impl onboard::runtime::Pilot for HoldPilot {
    fn decide(
        &mut self,
        _input: &onboard::runtime::DecisionInput<'_>,
    ) -> onboard::runtime::Decision {
        onboard::runtime::Decision {
            request: [0.0, 0.0, 0.0],
            upload: None,
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("onboard: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let vehicle = msg::ids::VehicleId::new(cli.vehicle)
        .with_context(|| format!("--vehicle {} is outside 0..=199", cli.vehicle))?;
    let config = onboard::config::Config::load(cli.config.as_deref())
        .context("loading the onboard config")?;
    if let Some(key) = config
        .signing
        .load_key()
        .context("loading the CP-link signing key")?
    {
        tracing::info!(?key, "CP link is signed");
    }
    let checkpoint = cli.checkpoint.clone().or_else(|| config.checkpoint.clone());
    if cli.check_config {
        let _ = writeln!(
            std::io::stdout().lock(),
            "vehicle {vehicle} (system id {}), autopilot {}",
            vehicle.system_id(),
            config.autopilot_for(vehicle)
        );
        // a closed pipe (`| head`) is not an error
        let _ = writeln!(std::io::stdout().lock(), "{config:#?}");
        if let Some(dir) = &checkpoint {
            let loaded = load_policy(dir, vehicle, &config)?;
            let _ = writeln!(
                std::io::stdout().lock(),
                "checkpoint {}: {} UAVs, vehicle {vehicle}'s actor loads; critic: {:?}",
                loaded.manifest_path.display(),
                loaded.agents,
                loaded.critic
            );
        }
        return Ok(());
    }
    let Some(kind) = cli.pilot else {
        bail!(
            "no pilot: use `--pilot actor --checkpoint DIR` to fly a trained HMAAC actor, \
             `--pilot hold` for a bring-up flight, or `--check-config`"
        );
    };
    let key = config
        .signing
        .load_key()
        .context("loading the CP-link signing key")?;
    let (pilot, learner): (Box<dyn onboard::runtime::Pilot>, _) = match kind {
        PilotKind::Hold => (Box::new(HoldPilot), None),
        PilotKind::Actor => {
            let Some(dir) = &checkpoint else {
                bail!(
                    "--pilot actor needs a run checkpoint: `--checkpoint DIR` or \
                     `[policy] checkpoint` in the config"
                );
            };
            let (pilot, learner) = actor_pilot(dir, vehicle, &config)?;
            (Box::new(pilot), learner)
        }
    };
    let pilot: Box<dyn onboard::runtime::Pilot> = match &cli.record_observations {
        Some(path) => Box::new(
            onboard::record::RecordingPilot::create(pilot, config.safety, path)
                .with_context(|| format!("creating {}", path.display()))?,
        ),
        None => pilot,
    };
    let tlog = cli
        .tlog
        .as_deref()
        .map(onboard::tlog::TlogWriter::create)
        .transpose()
        .context("opening the .tlog")?;
    let url = config.autopilot_for(vehicle);
    let params = onboard::runtime::RuntimeParams {
        vehicle,
        safety: config.safety,
        startup: onboard::startup::StartupParams {
            takeoff_alt_m: config.flight.takeoff_alt_m,
            ..onboard::startup::StartupParams::default()
        },
        decision_period: config.flight.decision_period,
        on_shutdown: config.flight.on_shutdown,
        trajectory: config.flight.trajectory,
        wait_for_simulator: config.flight.wait_for_simulator,
    };
    let with_cp = kind == PilotKind::Actor;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = runtime.block_on(async {
        let link = onboard::autopilot_link::AutopilotLink::connect(&url, vehicle.system_id(), tlog)
            .await?;
        let local = link.local_addr().map(|a| a.port());
        tracing::info!(vehicle = vehicle.index(), autopilot = %url, local_port = ?local, "connected");
        let cp = if with_cp {
            let cp = onboard::cp_link::CpLink::connect(
                config.cp_address,
                vehicle,
                key,
                config.signing.link_id,
                config
                    .signing
                    .replay_state_file_of(&format!("vehicle{}", vehicle.index())),
            )
            .await
            .with_context(|| format!("opening the CP link to {}", config.cp_address))?;
            let local = cp.local_addr().map(|a| a.port());
            tracing::info!(vehicle = vehicle.index(), cp = %config.cp_address, local_port = ?local, "CP link open");
            Some(cp)
        } else {
            None
        };
        onboard::runtime::run(link, cp, params, pilot, shutdown_signal())
            .await
            .map_err(anyhow::Error::from)
    })?;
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
        autopilot_frames = summary.autopilot_rx.frames,
        autopilot_rejected = summary.autopilot_rx.rejected(),
        autopilot_foreign = summary.autopilot_rx.foreign_sender,
        autopilot_before_peer = summary.autopilot_rx.before_peer,
        cp_frames = summary.cp_rx.frames,
        cp_rejected = summary.cp_rx.rejected(),
        cp_signing_rejected = summary.cp_rx.signing_rejected(),
        "onboard stopped"
    );
    if let Some(learner) = learner {
        let r: onboard::learning::LearnerReport = learner.join();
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
    Ok(())
}

/// This vehicle's networks from the checkpoint, with the config's sizes.
fn load_policy(
    dir: &std::path::Path,
    vehicle: msg::ids::VehicleId,
    config: &onboard::config::Config,
) -> Result<onboard::checkpoint::VehiclePolicy> {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(
        config.learning.seed ^ vehicle.index() as u64,
    );
    let learn = config.learning.critic || config.learning.actor;
    onboard::checkpoint::load(dir, vehicle, &config.net, &config.task, learn, &mut rng)
        .with_context(|| {
            format!(
                "loading vehicle {}'s networks from the checkpoint {}",
                vehicle.index(),
                dir.display()
            )
        })
}

/// The actor pilot of the checkpoint, with the learner thread when the critic loaded.
fn actor_pilot(
    dir: &std::path::Path,
    vehicle: msg::ids::VehicleId,
    config: &onboard::config::Config,
) -> Result<(
    onboard::pilot::ActorPilot,
    Option<onboard::learning::LearnerThread>,
)> {
    let k = config.net.coord_dim;
    if k > msg::onboard_to_ground::MAX_COORDINATION_DIM {
        bail!(
            "[net] coord_dim = {k}, but the CP link carries at most {} coordination values",
            msg::onboard_to_ground::MAX_COORDINATION_DIM
        );
    }
    let loaded = load_policy(dir, vehicle, config)?;
    tracing::info!(
        vehicle = vehicle.index(),
        checkpoint = %loaded.manifest_path.display(),
        agents = loaded.agents,
        critic = ?loaded.critic,
        "loaded the actor agents.{}.actor",
        vehicle.index()
    );
    let pilot = onboard::pilot::ActorPilot::new(
        loaded.learner.actor().freeze(),
        config.net.actor_head,
        k,
        &config.task,
        vehicle,
        config.cp_system_id,
    )
    .context("building the actor pilot")?
    .with_sample_temperature(config.net.discrete_sample_temperature);
    let pilot = if config.net.share_team_map {
        pilot.with_team_map()
    } else {
        pilot
    };
    let learn = config.learning.critic || config.learning.actor;
    if !learn {
        tracing::info!(
            vehicle = vehicle.index(),
            "[learning] is off: flying the frozen actor"
        );
        return Ok((pilot, None));
    }
    if loaded.critic == onboard::checkpoint::CriticState::Absent {
        tracing::warn!(
            vehicle = vehicle.index(),
            "the checkpoint holds no critic for this vehicle: flying the frozen actor without learning"
        );
        return Ok((pilot, None));
    }
    let params = onboard::learning::LearningParams {
        vehicle,
        actor: config.learning.actor,
        queue_steps: config.learning.queue_steps,
        actor_sync_updates: config.learning.actor_sync_updates,
        seed: config.learning.seed,
    };
    let (link, thread) =
        onboard::learning::spawn(loaded.learner, params).context("starting the learner thread")?;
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

/// Completes on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(err) => {
                tracing::error!(%err, "no SIGTERM handler");
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        () = term => {}
    }
    tracing::info!("stopping: commanding the shutdown action");
}
