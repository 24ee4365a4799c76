//! `onboard`: the HMAAC companion-computer runtime of one UAV.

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
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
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
    if cli.check_config {
        println!(
            "vehicle {vehicle} (system id {}), autopilot {}",
            vehicle.system_id(),
            config.autopilot_for(vehicle)
        );
        println!("{config:#?}");
        return Ok(());
    }
    bail!("the onboard runtime is not built yet; `--check-config` validates a config")
}
