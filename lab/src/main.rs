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
    /// Benchmarks: throughput of the hot paths next to their baselines (one core each).
    Bench {
        /// Run only this bench (default: every bench).
        #[arg(long, value_enum)]
        only: Option<lab::bench::Bench>,
        /// Print exactly one JSON object on stdout instead of a table.
        #[arg(long)]
        json: bool,
        /// Measured wall time of each timed part, s (a warm-up of a quarter of it comes first).
        #[arg(long, default_value_t = 1.0)]
        seconds: f64,
        /// Vehicles of the vehicle benches.
        #[arg(long, default_value_t = 100)]
        vehicles: usize,
        /// Python interpreter for the NumPy baselines (default: the workspace's .venv/bin/python
        /// when it exists, else python3).
        #[arg(long)]
        python: Option<PathBuf>,
        /// Developer option (see `lab::bench`): print the quad mission's trajectory for STEPS
        /// physics steps as JSON instead of timing anything.
        #[arg(long, value_name = "STEPS", hide = true)]
        trace_json: Option<u64>,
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
        Command::Bench {
            only,
            json,
            seconds,
            vehicles,
            python,
            trace_json,
        } => {
            let seconds = msg::config::check_range("--seconds", seconds, 0.001..=3600.0)
                .map_err(anyhow::Error::msg)?;
            let vehicles = msg::config::check_range("--vehicles", vehicles, 1..=100_000)
                .map_err(anyhow::Error::msg)?;
            if let Some(steps) = trace_json {
                if only.is_some_and(|b| b != lab::bench::Bench::Quad) {
                    anyhow::bail!("--trace-json traces the quad bench only");
                }
                let steps = msg::config::check_range("--trace-json", steps, 1..=100_000)
                    .map_err(anyhow::Error::msg)?;
                println!("{}", lab::bench::quad::trace(vehicles, steps)?);
                return Ok(());
            }
            let options = lab::bench::Options {
                seconds,
                vehicles,
                python: python.unwrap_or_else(lab::bench::default_python),
            };
            let report = lab::bench::run(only, &options)?;
            if json {
                println!("{}", report.json());
            } else {
                print!("{}", report.table());
            }
        }
    }
    Ok(())
}
