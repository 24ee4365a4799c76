//! `lab bench`: the hot paths next to their baselines.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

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
    /// Repetitions: each figure is reported as the median over them, with its spread
    /// (`KEY_min`, `KEY_max`); ratios to a baseline are medians of ratios measured side by side.
    #[arg(long, default_value_t = 3, value_parser = in_range(1..=100usize))]
    reps: usize,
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
    /// Python interpreter with torch and vmas for the PyTorch and VMAS baselines (default: the
    /// workspace's .venv-bench/bin/python, made by scripts/bench-venv, when it exists; else
    /// those baselines are skipped with a reason).
    #[arg(long)]
    torch_python: Option<PathBuf>,
    /// Leave the cp bench's CP and simulated UAVs wherever the scheduler puts them (default:
    /// each on its own core, as on separate machines, when there are two).
    #[arg(long)]
    no_pin: bool,
    /// Measure how each cost grows with the work (world step, contacts, CP decision, sitl
    /// physics, training vs N) instead, into `--out DIR` (scaling.csv and log-log PNGs).
    #[arg(long, requires = "out", conflicts_with_all = ["only", "trace_json"])]
    scaling: bool,
    /// Output directory of `--scaling`.
    #[arg(long)]
    out: Option<PathBuf>,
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
            torch_python: self
                .torch_python
                .or_else(crate::bench::default_torch_python),
            pin: !self.no_pin,
        };
        if self.scaling {
            let out = self
                .out
                .as_deref()
                .context("--scaling writes into --out DIR")?;
            let bar = crate::progress::bar(0, "curves");
            let curves =
                crate::bench::scaling::measure(&options, |what| bar.set_message(what.to_owned()))?;
            bar.finish_and_clear();
            let files = crate::bench::scaling::write(out, &curves)?;
            let mut text = String::new();
            for c in &curves {
                text.push_str(&format!(
                    "{:<20} exponent {:>5}  ({})\n",
                    c.name,
                    c.exponent()
                        .map_or_else(|| "n/a".into(), |b| format!("{b:.2}")),
                    c.points
                        .iter()
                        .map(|(n, v)| format!("{n}: {v:.2} {}", c.unit))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            text.push_str(&format!(
                "wrote {} in {}\n",
                files.join(", "),
                out.display()
            ));
            return print_stdout(&text);
        }
        let report = crate::bench::run_repeated(self.only, &options, self.reps)?;
        if self.json {
            print_stdout(&format!("{}\n", report.json()))
        } else {
            print_stdout(&report.table())
        }
    }
}
