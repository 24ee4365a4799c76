//! The Coordination Point process put together: from the validated [`Config`] and the command
//! line's choices ([`Start`]) to a serving CP. [`serve`] builds the CP learner, starts `mu_h`
//! where [`Start`] says (resumed from `[checkpoint] dir`, a run checkpoint, or fresh), adds the
//! team map and the checkpoint writer, binds the socket, runs [`runtime::run`] until the
//! shutdown future completes, then logs the run and writes the per-UAV statistics.
//! `main.rs` only parses flags, sets up logging and waits for signals.

use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use policy::config::CoordContext;
use policy::learner::CpLearner;
use rand::SeedableRng;
use task::team_context::{CpTeamMap, TeamContextError};

use crate::checkpoint::{CheckpointWriter, LoadError, load_high_level, manifest_path};
use crate::config::Config;
use crate::hmaac::HmaacCoordinator;
use crate::runtime::{self, CpError, CpParams, CpSummary, UavStats};

/// What the command line asks of the CP.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Start {
    /// Start `mu_h` from this run checkpoint's `high_level` (ignored while resuming).
    pub checkpoint: Option<PathBuf>,
    /// Do not resume from `[checkpoint] dir`.
    pub fresh: bool,
    /// Write the per-UAV statistics here on shutdown (CSV for `.csv`, else JSON).
    pub stats_out: Option<PathBuf>,
}

/// Why the CP could not serve (or stopped with an error).
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The signing key file.
    #[error("loading the CP-link signing key")]
    SigningKey(#[source] msg::signing::SigningError),
    /// Resuming from the CP's own checkpoint failed.
    #[error(
        "resuming from the CP checkpoint {} (pass --fresh to start over)",
        path.display()
    )]
    Resume {
        /// Its manifest.
        path: PathBuf,
        /// Why (boxed: a checkpoint error carries paths and shapes).
        #[source]
        source: Box<LoadError>,
    },
    /// Starting from `--checkpoint` failed.
    #[error(
        "starting the high-level policy from the checkpoint {}",
        path.display()
    )]
    Checkpoint {
        /// The checkpoint given.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<LoadError>,
    },
    /// The team map of `coord_context = "team_map"` or `share_team_map`.
    #[error("[net] coord_context = \"team_map\" or share_team_map = true")]
    TeamMap(#[source] TeamContextError),
    /// The checkpoint writer did not start.
    #[error("starting checkpoints in {}", dir.display())]
    CheckpointWriter {
        /// `[checkpoint] dir`.
        dir: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The async runtime did not start.
    #[error("starting the async runtime")]
    AsyncRuntime(#[source] std::io::Error),
    /// The socket did not bind.
    #[error("binding {address}")]
    Bind {
        /// `bind`.
        address: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The runtime stopped with an error.
    #[error(transparent)]
    Runtime(#[from] CpError),
    /// The statistics could not be written.
    #[error("writing the statistics to {}", path.display())]
    Stats {
        /// `--stats-out`.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// `--check-config`: the config (the signing key is loaded too, so a bad key file is refused).
pub fn check_config(config: &Config) -> Result<String, AppError> {
    let key = config.signing.load_key().map_err(AppError::SigningKey)?;
    let signed = if key.is_some() {
        "CP link signed\n"
    } else {
        ""
    };
    let mut resumes = String::new();
    if let Some(dir) = &config.checkpoint_dir {
        // what the start does with the directory: create it, and resume from what it holds
        dir_can_be_made(dir).map_err(|source| AppError::CheckpointWriter {
            dir: dir.clone(),
            source,
        })?;
        let own = manifest_path(dir);
        if own.exists() {
            let (mut learner, obs_dim) = fresh_learner(config);
            load_high_level(dir, &mut learner, &config.net, obs_dim, config.max_vehicles).map_err(
                |source| AppError::Resume {
                    path: own.clone(),
                    source: Box::new(source),
                },
            )?;
            resumes = format!("resumes from {} unless --fresh\n", own.display());
        }
    }
    Ok(format!("{config:#?}\n{signed}{resumes}"))
}

/// The CP learner of `config` before any checkpoint, seeded by `config.seed`, and the
/// observation width it takes.
pub fn fresh_learner(config: &Config) -> (CpLearner, usize) {
    let obs_dim = task::ObservationBuilder::new(&config.task).layout().len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    let learner = CpLearner::new(
        &config.net,
        obs_dim,
        config.max_vehicles,
        config.cache_window_steps,
        &mut rng,
    );
    (learner, obs_dim)
}

/// The coordinator [`serve`] runs for `config` around `learner` (observations of `obs_dim`
/// values): the HMAAC coordinator with the team map that `[net]` asks for and the kernels of
/// `kernels`; checkpoints are
/// [`serve`]'s to add. The benches build their CP here too, so they measure what serves.
pub fn coordinator(
    config: &Config,
    mut learner: CpLearner,
    obs_dim: usize,
) -> Result<HmaacCoordinator, AppError> {
    // `kernels`: by default the row kernels at every team size, so the steady state allocates
    // nothing (the lab's learner keeps the default route, so the rounding differs from it
    // beyond 24 UAVs)
    learner.set_route(config.kernels.route());
    let coordinator = HmaacCoordinator::new(learner, obs_dim, config.max_vehicles);
    let team = CpTeamMap::new(
        &config.task,
        config.max_vehicles,
        config.net.coord_context == CoordContext::TeamMap,
        config.net.share_team_map,
    )
    .map_err(AppError::TeamMap)?;
    Ok(match team {
        Some(team) => coordinator.with_team_map(team),
        None => coordinator,
    })
}

/// The runtime's parameters from `config`.
pub fn params(config: &Config) -> CpParams {
    CpParams {
        system_id: config.system_id,
        max_vehicles: config.max_vehicles,
        step_deadline: config.step_deadline,
        stats_log_interval_steps: config.stats_log_interval_steps,
        replay_state_file: config.signing.replay_state_file.clone(),
    }
}

/// Whether `create_dir_all(dir)` can succeed: `dir` is a directory, or its nearest existing
/// ancestor is (permissions are the start's to find).
fn dir_can_be_made(dir: &Path) -> std::io::Result<()> {
    let not_a_dir = |p: &Path| {
        std::io::Error::new(
            std::io::ErrorKind::NotADirectory,
            format!("{} exists and is not a directory", p.display()),
        )
    };
    for p in dir.ancestors().filter(|p| !p.as_os_str().is_empty()) {
        match std::fs::metadata(p) {
            Ok(m) if m.is_dir() => return Ok(()),
            Ok(_) => return Err(not_a_dir(p)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e),
        }
    }
    Ok(()) // a relative path under the working directory
}

/// Serves as the CP until `shutdown` completes, on a current-thread async runtime.
pub fn serve(
    config: &Config,
    start: &Start,
    shutdown: impl Future<Output = ()>,
) -> Result<(), AppError> {
    let key = config.signing.load_key().map_err(AppError::SigningKey)?;
    if key.is_some() {
        tracing::info!("CP link is signed");
    }
    let (mut learner, obs_dim) = fresh_learner(config);
    let origin = start_policy(start, config, &mut learner, obs_dim)?;
    let mut coordinator = coordinator(config, learner, obs_dim)?;
    let writer = match &config.checkpoint_dir {
        Some(dir) => {
            let meta = crate::checkpoint::meta(&config.net, obs_dim, config.max_vehicles);
            let (writer, sink) = CheckpointWriter::start(dir, meta).map_err(|source| {
                AppError::CheckpointWriter {
                    dir: dir.clone(),
                    source,
                }
            })?;
            coordinator = coordinator.with_checkpoints(sink, config.checkpoint_interval_steps);
            Some(writer)
        }
        None => None,
    };
    let params = params(config);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(AppError::AsyncRuntime)?;
    let summary = runtime.block_on(async {
        let socket = tokio::net::UdpSocket::bind(config.bind)
            .await
            .map_err(|source| AppError::Bind {
                address: config.bind,
                source,
            })?;
        // the bound address, not the configured one: with port 0 the kernel chose it
        let bound = socket.local_addr().map_err(CpError::Io)?;
        tracing::info!(bind = %bound, obs_dim, policy = origin, "Coordination Point up (learning online)");
        if key.is_none() && !bound.ip().is_loopback() {
            tracing::warn!(
                bind = %bound,
                "MAVLink signing is off and the CP listens beyond loopback: anyone who can reach \
                 this port can speak for a vehicle not heard from yet (set [signing] key_file)"
            );
        }
        let coordinator = Box::new(coordinator);
        Ok::<_, AppError>(
            runtime::run(socket, params, key, config.signing.link_id, coordinator, shutdown)
                .await?,
        )
    });
    // the coordinator handed its last snapshot over when the runtime dropped it
    if let Some(writer) = writer {
        let report = writer.finish();
        tracing::info!(
            saved = report.saved,
            failed = report.failed,
            skipped = report.skipped,
            "checkpoints"
        );
    }
    let summary = summary?;
    log_summary(&summary);
    if let Some(path) = &start.stats_out {
        write_stats(path, &summary.stats).map_err(|source| AppError::Stats {
            path: path.clone(),
            source,
        })?;
        tracing::info!(file = %path.display(), uavs = summary.stats.len(), "statistics written");
    }
    Ok(())
}

fn log_summary(summary: &CpSummary) {
    tracing::info!(
        steps = summary.steps,
        actions = summary.actions_sent,
        team_map_blocks = summary.team_map_blocks_sent,
        gradients_applied = summary.gradients.0,
        gradients_late = summary.gradients.1,
        rx_frames = summary.rx.frames,
        rx_rejected = summary.rx.rejected(),
        rx_signing_rejected = summary.rx.signing_rejected(),
        rx_garbage_bytes = summary.rx.garbage_bytes,
        foreign = summary.foreign,
        too_far_ahead = summary.too_far_ahead,
        team_restarts = summary.team_restarts,
        send_failures = summary.send_failures,
        "Coordination Point stopped"
    );
}

/// Where `mu_h` starts: resumed from `[checkpoint] dir` (unless `fresh`), else from
/// `checkpoint`, else fresh. Returns a word for the log.
fn start_policy(
    start: &Start,
    config: &Config,
    learner: &mut CpLearner,
    obs_dim: usize,
) -> Result<&'static str, AppError> {
    let load = |path: &Path, learner: &mut CpLearner| {
        load_high_level(path, learner, &config.net, obs_dim, config.max_vehicles).map_err(Box::new)
    };
    if let Some(dir) = &config.checkpoint_dir {
        let own = manifest_path(dir);
        if own.exists() && !start.fresh {
            let loaded = load(dir, learner).map_err(|source| AppError::Resume {
                path: own.clone(),
                source,
            })?;
            tracing::info!(
                checkpoint = %loaded.manifest_path.display(),
                adam_step = loaded.adam_steps.unwrap_or(0),
                "resumed the high-level policy from its checkpoint"
            );
            if let Some(other) = &start.checkpoint {
                tracing::warn!(
                    ignored = %other.display(),
                    "--checkpoint is ignored while resuming (pass --fresh to start from it)"
                );
            }
            return Ok("resumed");
        }
        if own.exists() {
            tracing::info!(checkpoint = %own.display(), "--fresh: not resuming; the next checkpoint replaces it");
        }
    }
    let Some(path) = &start.checkpoint else {
        return Ok("fresh");
    };
    let loaded = load(path, learner).map_err(|source| AppError::Checkpoint {
        path: path.clone(),
        source,
    })?;
    tracing::info!(
        checkpoint = %loaded.manifest_path.display(),
        agents = loaded.agents,
        adam_step = loaded.adam_steps.unwrap_or(0),
        "started the high-level policy from the checkpoint's high_level"
    );
    Ok("from checkpoint")
}

/// The per-UAV statistics as CSV (`.csv`) or JSON.
fn write_stats(path: &Path, stats: &[UavStats]) -> std::io::Result<()> {
    let text = if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        let mut t = String::from(UavStats::CSV_HEADER);
        t.push('\n');
        for s in stats {
            t.push_str(&s.csv_row());
            t.push('\n');
        }
        t
    } else {
        serde_json::to_string_pretty(stats)?
    };
    std::fs::write(path, text)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 16, finding 8: `--check-config` finds what the start would in `[checkpoint] dir`:
    /// a directory that cannot be made, and a checkpoint there the start would fail to resume.
    #[test]
    fn check_config_refuses_a_checkpoint_dir_the_start_could_not_use() {
        let dir = std::env::temp_dir().join(format!("gs-check-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut config = Config::embedded().unwrap();
        let file = dir.join("a-file");
        std::fs::write(&file, "x").unwrap();
        config.checkpoint_dir = Some(file.clone());
        let err = check_config(&config).unwrap_err();
        assert!(matches!(err, AppError::CheckpointWriter { .. }), "{err}");
        let resumed = dir.join("cp");
        std::fs::create_dir_all(&resumed).unwrap();
        std::fs::write(manifest_path(&resumed), "{ not a manifest").unwrap();
        config.checkpoint_dir = Some(resumed.clone());
        let err = check_config(&config).unwrap_err();
        assert!(matches!(err, AppError::Resume { .. }), "{err}");
        config.checkpoint_dir = Some(dir.join("new").join("cp"));
        assert!(
            check_config(&config).is_ok(),
            "a directory the start will make"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_start_checkpoint_is_refused_naming_it_before_the_socket_binds() {
        let config = Config::embedded().unwrap();
        let missing = std::env::temp_dir().join("groundstation-app-test-no-such-checkpoint");
        let start = Start {
            checkpoint: Some(missing.clone()),
            ..Start::default()
        };
        let err = serve(&config, &start, std::future::pending()).unwrap_err();
        assert!(
            matches!(&err, AppError::Checkpoint { path, .. } if *path == missing),
            "{err}"
        );
        assert!(
            err.to_string()
                .contains("groundstation-app-test-no-such-checkpoint")
        );
    }

    #[test]
    fn statistics_are_csv_for_a_csv_name_and_json_otherwise() {
        let dir = std::env::temp_dir().join(format!("gs-app-stats-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (csv, json) = (dir.join("s.csv"), dir.join("s.json"));
        write_stats(&csv, &[]).unwrap();
        write_stats(&json, &[]).unwrap();
        assert_eq!(
            std::fs::read_to_string(&csv).unwrap(),
            format!("{}\n", UavStats::CSV_HEADER)
        );
        assert_eq!(std::fs::read_to_string(&json).unwrap().trim(), "[]");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
