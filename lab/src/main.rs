//! `lab`: in-process runs of the HMAAC stack.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "lab",
    version,
    about = "In-process training, evaluation and experiments for HMAAC"
)]
struct Cli {
    /// Config file (default: the embedded config/lab.toml).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the UAV <-> CP link model alone and compare what it does with what the config asks for.
    Link {
        /// Override the loss probability of both directions (0..=1).
        #[arg(long)]
        loss: Option<f64>,
        /// Messages per vehicle and direction.
        #[arg(long, default_value_t = 100_000)]
        messages: u64,
        /// Number of vehicles (each has its own seeded link).
        #[arg(long, default_value_t = 6)]
        vehicles: u32,
        /// Override the config's seed.
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Validate the config, print it and exit.
    CheckConfig,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("lab: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let mut config =
        lab::config::Config::load(cli.config.as_deref()).context("loading the lab config")?;
    match cli.command {
        Command::CheckConfig => println!("{config:#?}"),
        Command::Link {
            loss,
            messages,
            vehicles,
            seed,
        } => {
            if let Some(p) = loss {
                let p =
                    msg::config::check_range("--loss", p, 0.0..=1.0).map_err(anyhow::Error::msg)?;
                config.link.uplink.loss_probability = p;
                config.link.downlink.loss_probability = p;
            }
            let seed = seed.unwrap_or(config.seed);
            let reports = lab::link_check::run(
                &config.link,
                seed,
                vehicles,
                messages,
                config.decision_period,
            );
            print!("{}", lab::link_check::table(&reports));
        }
    }
    Ok(())
}
