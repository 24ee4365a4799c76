//! `lab bench`: the hot paths next to their baselines.

use std::path::PathBuf;

use anyhow::{Result, bail};

use super::{Loaded, TEAM, in_range, print_stdout};
use crate::bench::Bench;

/// `lab bench` flags.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Run only this bench (default: every bench).
    #[arg(long, value_enum)]
    only: Option<Bench>,
    /// Print exactly one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Measured wall time of each timed part, s (a warm-up of a quarter of it comes first).
    #[arg(long, default_value_t = 1.0, value_parser = in_range(0.001..=3600.0))]
    seconds: f64,
    /// Vehicles of the quadrotor bench.
    #[arg(long, default_value_t = 100, value_parser = in_range(1..=100_000usize))]
    vehicles: usize,
    /// UAVs of the world bench.
    #[arg(long, default_value_t = crate::bench::world::DEFAULT_AGENTS, value_parser = in_range(TEAM))]
    agents: usize,
    /// Python interpreter for the NumPy baselines (default: the workspace's .venv/bin/python
    /// when it exists, else python3).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Developer option (see `lab::bench`): print the quad mission's trajectory for STEPS
    /// physics steps as JSON instead of timing anything.
    #[arg(long, value_name = "STEPS", hide = true, value_parser = in_range(1..=100_000u64))]
    trace_json: Option<u64>,
}

impl BenchArgs {
    /// Runs the benches (or the trace) and prints the report.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        if let Some(steps) = self.trace_json {
            if self.only.is_some_and(|b| b != Bench::Quad) {
                bail!("--trace-json traces the quad bench only");
            }
            return print_stdout(&format!(
                "{}\n",
                crate::bench::quad::trace(self.vehicles, steps)?
            ));
        }
        let config = &loaded.config;
        let options = crate::bench::Options {
            seconds: self.seconds,
            vehicles: self.vehicles,
            agents: self.agents,
            task: config.task,
            world: config.world,
            config: config.clone(),
            python: self.python.unwrap_or_else(crate::bench::default_python),
        };
        let report = crate::bench::run(self.only, &options)?;
        if self.json {
            print_stdout(&format!("{}\n", report.json()))
        } else {
            print_stdout(&report.table())
        }
    }
}
