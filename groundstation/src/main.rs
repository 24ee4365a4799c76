//! `groundstation`: the HMAAC Coordination Point.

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
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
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
        println!("{config:#?}");
        return Ok(());
    }
    bail!("the Coordination Point runtime is not built yet; `--check-config` validates a config")
}
