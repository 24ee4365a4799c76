//! `sitl`: software-in-the-loop quadrotors.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    name = "sitl",
    version,
    about = "Software-in-the-loop PX4-style quadrotors for the HMAAC stack"
)]
struct Cli {
    /// Config file (default: the embedded config/sitl.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of vehicles (overrides `vehicles`), 1..=200.
    #[arg(long)]
    vehicles: Option<usize>,
    /// Simulated seconds per wall-clock second (overrides `speed_factor`).
    #[arg(long)]
    speed: Option<f64>,
    /// Offset added to every PX4 SITL port (overrides `port_offset`).
    #[arg(long)]
    port_offset: Option<u16>,
    /// Write each finished episode's results here (JSON, atomically: metrics, radio counters,
    /// victims and every vehicle's position after each step; see `sitl::results`).
    #[arg(long)]
    results: Option<PathBuf>,
    /// Hold the world until every vehicle is in OFFBOARD (sets `wait_for_offboard`).
    #[arg(long)]
    wait_for_offboard: bool,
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
            eprintln!("sitl: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let mut config =
        sitl::config::Config::load(cli.config.as_deref()).context("loading the sitl config")?;
    if let Some(n) = cli.vehicles {
        config.vehicles = settings::check_range("--vehicles", n, 1..=msg::ids::MAX_VEHICLES)
            .map_err(anyhow::Error::msg)?;
    }
    if let Some(f) = cli.speed {
        config.speed_factor =
            settings::check_range("--speed", f, 0.1..=1000.0).map_err(anyhow::Error::msg)?;
    }
    if let Some(k) = cli.port_offset {
        config.port_offset =
            settings::check_range("--port-offset", k, 0..=sitl::config::MAX_PORT_OFFSET)
                .map_err(anyhow::Error::msg)?;
    }
    if cli.results.is_some() {
        config.results = cli.results.clone();
    }
    if cli.wait_for_offboard {
        config.wait_for_offboard = true;
    }
    let source = cli.config.as_deref().map_or_else(
        || "the embedded sitl config".to_owned(),
        |p| p.display().to_string(),
    );
    config
        .check_ports()
        .map_err(|e| anyhow::anyhow!("{source} with the command line's overrides: {e}"))?;
    if cli.check_config {
        // what the start builds from the config alone: the world of its layout
        world::World::new(
            &config.world,
            &config.task,
            config.vehicles,
            config.episode_seed,
        )
        .with_context(|| format!("{source}: building its world"))?;
        config
            .signing
            .load_key()
            .with_context(|| format!("{source}: [signing] key_file"))?;
        // a closed pipe (`| head`) is not an error
        let _ = writeln!(std::io::stdout().lock(), "{config:#?}");
        return Ok(());
    }
    let summary =
        sitl::runtime::run(&config, shutdown_signal()).context("running the simulation")?;
    tracing::info!(
        simulated_s = summary.simulated.as_secs_f64(),
        received = summary.received,
        inbound_dropped = summary.inbound_dropped,
        send_failures = summary.send_failures,
        outbound_dropped = summary.outbound_dropped,
        contacts = summary.contacts,
        frames = summary.frames,
        rejected = summary.rejected,
        realtime_factor = summary.pacing.realtime_factor,
        load = summary.pacing.load,
        behind_events = summary.pacing.behind_events,
        behind_s = summary.pacing.behind_s,
        max_behind_s = summary.pacing.max_behind_s,
        "sitl stopped"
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
