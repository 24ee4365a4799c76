//! `sitl`: software-in-the-loop quadrotors.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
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
    /// Validate the config, print it and exit.
    #[arg(long)]
    check_config: bool,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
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
        config.vehicles = msg::config::check_range("--vehicles", n, 1..=msg::ids::MAX_VEHICLES)
            .map_err(anyhow::Error::msg)?;
    }
    if let Some(f) = cli.speed {
        config.speed_factor =
            msg::config::check_range("--speed", f, 0.1..=1000.0).map_err(anyhow::Error::msg)?;
    }
    if let Some(k) = cli.port_offset {
        config.port_offset =
            msg::config::check_range("--port-offset", k, 0..=sitl::config::MAX_PORT_OFFSET)
                .map_err(anyhow::Error::msg)?;
    }
    if cli.check_config {
        println!("{config:#?}");
        return Ok(());
    }
    bail!("the MAVLink vehicle endpoints are not built yet; `--check-config` validates a config")
}
