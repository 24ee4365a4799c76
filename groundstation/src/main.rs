//! `groundstation`: the HMAAC Coordination Point.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(name = "groundstation", version, about = "HMAAC Coordination Point")]
struct Cli {
    /// Config file (default: the embedded config/groundstation.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Validate the config, print it and exit.
    #[arg(long)]
    check_config: bool,
    /// Start the high-level policy from this run checkpoint's `high_level` (a `lab train`
    /// output directory or its checkpoint.json; with its Adam state when saved). Ignored when
    /// the CP resumes from its own `[checkpoint] dir`, unless `--fresh`.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Do not resume from the checkpoint in `[checkpoint] dir` (it is overwritten by the next
    /// checkpoint).
    #[arg(long)]
    fresh: bool,
    /// On shutdown, write the per-UAV statistics here: CSV when the name ends in `.csv`, else
    /// JSON.
    #[arg(long)]
    stats_out: Option<PathBuf>,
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
            eprintln!("groundstation: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let config = groundstation::config::Config::load(cli.config.as_deref())
        .context("loading the groundstation config")?;
    if let Some(key) = config
        .signing
        .load_key()
        .context("loading the CP-link signing key")?
    {
        tracing::info!(?key, "CP link is signed");
    }
    if cli.check_config {
        // a closed pipe (`| head`) is not an error
        let _ = writeln!(std::io::stdout().lock(), "{config:#?}");
        return Ok(());
    }
    let key = config
        .signing
        .load_key()
        .context("loading the CP-link signing key")?;
    let obs_dim = task::ObservationBuilder::new(&config.task).layout().len();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(config.seed);
    let mut learner = policy::learner::CpLearner::new(
        &config.net,
        obs_dim,
        config.max_vehicles,
        config.cache_window_steps,
        &mut rng,
    );
    let origin = start_policy(&cli, &config, &mut learner, obs_dim)?;
    let mut coordinator =
        groundstation::hmaac::HmaacCoordinator::new(learner, obs_dim, config.max_vehicles);
    let team = task::team_context::CpTeamMap::new(
        &config.task,
        config.max_vehicles,
        config.net.coord_context == policy::config::CoordContext::TeamMap,
        config.net.share_team_map,
    )
    .context("[net] coord_context = \"team_map\" or share_team_map = true")?;
    if let Some(team) = team {
        coordinator = coordinator.with_team_map(team);
    }
    let writer = match &config.checkpoint_dir {
        Some(dir) => {
            let meta = groundstation::checkpoint::meta(&config.net, obs_dim, config.max_vehicles);
            let (writer, sink) = groundstation::checkpoint::CheckpointWriter::start(dir, meta)
                .with_context(|| format!("starting checkpoints in {}", dir.display()))?;
            coordinator = coordinator.with_checkpoints(sink, config.checkpoint_interval_steps);
            Some(writer)
        }
        None => None,
    };
    let params = groundstation::runtime::CpParams {
        system_id: config.system_id,
        max_vehicles: config.max_vehicles,
        step_deadline: config.step_deadline,
        stats_log_interval_steps: config.stats_log_interval_steps,
        replay_state_file: config.signing.replay_state_file.clone(),
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = runtime.block_on(async {
        let socket = tokio::net::UdpSocket::bind(config.bind)
            .await
            .with_context(|| format!("binding {}", config.bind))?;
        // the bound address, not the configured one: with port 0 the kernel chose it
        let bound = socket.local_addr().context("reading the CP socket's address")?;
        tracing::info!(bind = %bound, obs_dim, policy = origin, "Coordination Point up (learning online)");
        if key.is_none() && !bound.ip().is_loopback() {
            tracing::warn!(
                bind = %bound,
                "MAVLink signing is off and the CP listens beyond loopback: anyone who can reach                  this port can speak for a vehicle not heard from yet (set [signing] key_file)"
            );
        }
        groundstation::runtime::run(socket, params, key, config.signing.link_id, Box::new(coordinator), shutdown_signal())
            .await
            .map_err(anyhow::Error::from)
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
        "Coordination Point stopped"
    );
    if let Some(path) = &cli.stats_out {
        write_stats(path, &summary.stats)
            .with_context(|| format!("writing the statistics to {}", path.display()))?;
        tracing::info!(file = %path.display(), uavs = summary.stats.len(), "statistics written");
    }
    Ok(())
}

/// Where `mu_h` starts: resumed from `[checkpoint] dir` (unless `--fresh`), else from
/// `--checkpoint`, else fresh. Returns a word for the log.
fn start_policy(
    cli: &Cli,
    config: &groundstation::config::Config,
    learner: &mut policy::learner::CpLearner,
    obs_dim: usize,
) -> Result<&'static str> {
    use groundstation::checkpoint::{load_high_level, manifest_path};
    if let Some(dir) = &config.checkpoint_dir {
        let own = manifest_path(dir);
        if own.exists() && !cli.fresh {
            let loaded = load_high_level(dir, learner, &config.net, obs_dim, config.max_vehicles)
                .with_context(|| {
                format!(
                    "resuming from the CP checkpoint {} (pass --fresh to start over)",
                    own.display()
                )
            })?;
            tracing::info!(
                checkpoint = %loaded.manifest_path.display(),
                adam_step = loaded.adam_steps.unwrap_or(0),
                "resumed the high-level policy from its checkpoint"
            );
            if let Some(other) = &cli.checkpoint {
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
    let Some(path) = &cli.checkpoint else {
        return Ok("fresh");
    };
    let loaded = load_high_level(path, learner, &config.net, obs_dim, config.max_vehicles)
        .with_context(|| {
            format!(
                "starting the high-level policy from the checkpoint {}",
                path.display()
            )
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
fn write_stats(path: &std::path::Path, stats: &[groundstation::runtime::UavStats]) -> Result<()> {
    let text = if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        let mut t = String::from(groundstation::runtime::UavStats::CSV_HEADER);
        t.push('\n');
        for s in stats {
            t.push_str(&s.csv_row());
            t.push('\n');
        }
        t
    } else {
        serde_json::to_string_pretty(stats).context("encoding the statistics")?
    };
    std::fs::write(path, text)?;
    Ok(())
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
}
