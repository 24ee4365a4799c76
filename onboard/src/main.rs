//! `onboard`: the HMAAC companion-computer runtime of one UAV (flags, logging and signals; the
//! process itself is [`onboard::app`]).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;
use msg::ids::VehicleId;
use onboard::app::{Launch, PilotKind};
use onboard::config::Config;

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
    let vehicle = VehicleId::new(cli.vehicle)
        .with_context(|| format!("--vehicle {} is outside 0..=199", cli.vehicle))?;
    let config = Config::load(cli.config.as_deref()).context("loading the onboard config")?;
    let launch = Launch {
        vehicle,
        pilot: cli.pilot,
        checkpoint: cli.checkpoint.or_else(|| config.checkpoint.clone()),
        tlog: cli.tlog,
        record_observations: cli.record_observations,
    };
    if cli.check_config {
        let text = onboard::app::check_config(&config, &launch)?;
        // a closed pipe (`| head`) is not an error
        let _ = std::io::stdout().lock().write_all(text.as_bytes());
        return Ok(());
    }
    Ok(onboard::app::fly(&config, &launch, shutdown_signal())?)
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
