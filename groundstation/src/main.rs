//! `groundstation`: the HMAAC Coordination Point.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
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
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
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
    if config.coordination_dim != config.net.coord_dim {
        bail!(
            "coordination_dim = {} but [net] coord_dim = {}: they must agree",
            config.coordination_dim,
            config.net.coord_dim
        );
    }
    let key = config
        .signing
        .load_key()
        .context("loading the CP-link signing key")?;
    let obs_dim = task::ObservationBuilder::new(&config.task).layout().len();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(config.seed);
    let learner = policy::learner::CpLearner::new(
        &config.net,
        obs_dim,
        config.max_vehicles,
        config.cache_window_steps,
        &mut rng,
    );
    let coordinator =
        groundstation::hmaac::HmaacCoordinator::new(learner, obs_dim, config.max_vehicles);
    let params = groundstation::runtime::CpParams {
        system_id: config.system_id,
        max_vehicles: config.max_vehicles,
        step_deadline: config.step_deadline,
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = runtime.block_on(async {
        let socket = tokio::net::UdpSocket::bind(config.bind)
            .await
            .with_context(|| format!("binding {}", config.bind))?;
        tracing::info!(bind = %config.bind, obs_dim, "Coordination Point up (fresh high-level policy, learning online)");
        groundstation::runtime::run(socket, params, key, config.signing.link_id, Box::new(coordinator), shutdown_signal())
            .await
            .map_err(anyhow::Error::from)
    })?;
    tracing::info!(
        steps = summary.steps,
        actions = summary.actions_sent,
        gradients_applied = summary.gradients.0,
        gradients_late = summary.gradients.1,
        "Coordination Point stopped"
    );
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
