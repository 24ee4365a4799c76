//! The `lab` command line: one file per subcommand, each a clap `Args` struct (the request
//! type itself where the library takes the flags as they are, else turned into it there) with
//! its `run`. Value ranges are checked by the parsers ([`in_range`]), so a bad flag is refused
//! before anything runs, naming the flag and the range.
//!
//! `src/main.rs` only sets up logging and calls [`run`].

mod bench;
mod demo;
mod eval;
mod experiment;
mod export;
mod link;
mod render;
mod swarm;
mod train;

use std::fmt::Display;
use std::ops::RangeInclusive;
use std::path::PathBuf;
use std::str::FromStr;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use crate::config::Config;

/// `lab`'s command line.
#[derive(Debug, Parser)]
#[command(
    name = "lab",
    version,
    about = "In-process training, evaluation and experiments for HMAAC"
)]
pub struct Cli {
    /// Config file (default: the embedded config/lab.toml).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the UAV <-> CP link model alone and compare what it does with what the config asks for.
    Link(link::LinkArgs),
    /// Draw one episode of the kinematic world as a PNG: obstacles, buildings, shaded shadow
    /// zones, the CP, every UAV's trajectory, victims found and missed.
    ///
    /// The UAVs fly the random walk (each keeps a random direction at full speed for 3..=10
    /// steps, then picks another; a collision ends its leg); trained policies are evaluated with
    /// `lab eval` and drawn by `lab swarm`. Prints a one-line summary: explored cells, victims
    /// found, collisions.
    Render(render::RenderArgs),
    /// Benchmarks: throughput of the hot paths next to their baselines (one core each).
    Bench(bench::BenchArgs),
    /// Train a learner in-process over the lossy link (HMAAC: Algorithm 1) on training layouts;
    /// writes DIR/metrics.csv, DIR/training.png and the checkpoint DIR/checkpoint.json.
    Train(train::TrainArgs),
    /// Write the deployment export of an HMAAC run: every UAV's actor, critic and targets and
    /// the CP's mu_h without optimiser state or twin critics, the UAV networks once when the run
    /// shared them (what models/ ships; it loads wherever the run does: lab eval, lab swarm,
    /// onboard, groundstation).
    Export(export::ExportArgs),
    /// Evaluate a frozen policy on the test layouts (never seen in training): a trained
    /// checkpoint (HMAAC flies over the lossy link, as deployed) or a classical baseline
    /// (random walk, greedy frontier over the shared map, boustrophedon strips).
    Eval(eval::EvalArgs),
    /// The main job: train HMAAC (and MAAC, REINFORCE next to it) for N UAVs with the default
    /// config, evaluate them and a random walk on unseen test layouts, fly HMAAC as the
    /// deployed processes in sitl over the lossy radio, and print the comparison table
    /// (OUT/comparison.csv/json, OUT/explored.png, OUT/training.png, OUT/swarm/).
    Demo(demo::DemoArgs),
    /// Fly one search episode with the deployed stack as processes on 127.0.0.1: sitl (N
    /// vehicles, its radio losing --loss of the datagrams), the groundstation (the CP, its
    /// mu_h from the checkpoint) and N `onboard --pilot actor`. Prints the results (explored
    /// cells, collisions, victims, radio delivery ratio) and writes OUT/swarm.json,
    /// OUT/trajectories.png, OUT/sitl-episode.json and every child's log in OUT/logs/.
    Swarm(swarm::SwarmArgs),
    /// Validate the config, print it and exit.
    CheckConfig,
    /// The paper's experiments (Figs. 4-8) and a scaling study: train every learner over the
    /// lossy link (cached in DIR/runs), freeze, evaluate with the baselines on test layouts over
    /// several seeds; writes DIR/figN.csv+png, DIR/scaling.csv+png and DIR/summary.md.
    Experiment(crate::experiment::ExperimentRequest),
}

/// The loaded config and where it came from (children of `lab swarm` get its text).
#[derive(Debug)]
struct Loaded {
    config: Config,
    path: Option<PathBuf>,
}

impl Loaded {
    /// The config's text (`--config` or the embedded one), handed to child processes.
    fn text(&self) -> Result<String> {
        match &self.path {
            Some(path) => {
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
            }
            None => Ok(crate::config::EMBEDDED.to_owned()),
        }
    }
}

/// Loads the config and runs the subcommand.
pub fn run(cli: Cli) -> Result<()> {
    let config = Config::load(cli.config.as_deref()).context("loading the lab config")?;
    let loaded = Loaded {
        config,
        path: cli.config,
    };
    match cli.command {
        Command::Link(args) => args.run(&loaded),
        Command::Render(args) => args.run(&loaded),
        Command::Bench(args) => args.run(&loaded),
        Command::Train(args) => args.run(&loaded),
        Command::Export(args) => args.run(&loaded),
        Command::Eval(args) => args.run(&loaded),
        Command::Demo(args) => args.run(&loaded),
        Command::Swarm(args) => args.run(&loaded),
        Command::CheckConfig => print_stdout(&format!("{:#?}\n", loaded.config)),
        Command::Experiment(request) => experiment::run(&request, &loaded),
    }
}

/// A clap value parser: the text parsed as `T`, then checked against `range` as a config value
/// would be (for floats NaN is refused: it lies in no range).
pub fn in_range<T>(
    range: RangeInclusive<T>,
) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: FromStr + PartialOrd + Display + Copy + Send + Sync + 'static,
    T::Err: Display,
{
    move |text| {
        let value: T = text.trim().parse().map_err(|e| format!("{e}"))?;
        if range.contains(&value) {
            Ok(value)
        } else {
            Err(format!(
                "{value} is not in {} ..= {}",
                range.start(),
                range.end()
            ))
        }
    }
}

/// The range of a team size flag (`--agents`, `--vehicles`).
pub const TEAM: RangeInclusive<usize> = 1..=msg::ids::MAX_VEHICLES;
/// The range of a loss probability flag.
pub const PROBABILITY: RangeInclusive<f64> = 0.0..=1.0;
/// The range of a horizon flag (`--horizon`, `--steps`).
pub const HORIZON: RangeInclusive<u32> = 1..=task::config::MAX_HORIZON_STEPS;
/// The range of a training budget flag (episodes).
pub const TRAIN_EPISODES: RangeInclusive<u32> = 1..=1_000_000;
/// The range of an evaluation's episodes flag.
pub const EVAL_EPISODES: RangeInclusive<u32> = 1..=100_000;
/// The range of sitl's speed factor.
pub const SPEED: RangeInclusive<f64> = 0.1..=1000.0;

/// `--scenario` values (`world.layout.scenario`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScenarioArg {
    /// Random buildings, obstacles and victims.
    Random,
    /// The paper's Fig. 8a: four fixed buildings in the middle, the CP to one side.
    #[value(name = "shadow_zones")]
    ShadowZones,
}

impl From<ScenarioArg> for world::Scenario {
    fn from(s: ScenarioArg) -> Self {
        match s {
            ScenarioArg::Random => world::Scenario::Random,
            ScenarioArg::ShadowZones => world::Scenario::ShadowZones,
        }
    }
}

/// Writes `text` to stdout; a closed pipe (`lab ... | head`) is a clean end, not an error.
fn print_stdout(text: &str) -> Result<()> {
    use std::io::Write as _;
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e).context("writing to stdout"),
        _ => Ok(()),
    }
}

/// The directory of the running `lab` binary, where `sitl`, `groundstation` and `onboard` are.
fn bin_dir() -> Result<PathBuf> {
    crate::swarm::own_dir()
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory as _;

    use super::*;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn range_parsers_refuse_what_is_outside_and_nan() {
        let loss = in_range(PROBABILITY);
        assert_eq!(loss("0.3"), Ok(0.3));
        assert!(loss("1.5").unwrap_err().contains("0 ..= 1"));
        assert!(loss("NaN").is_err());
        assert!(loss("x").is_err());
        let team = in_range(TEAM);
        assert_eq!(team("200"), Ok(200));
        assert!(team("0").is_err());
        assert!(team("201").is_err());
    }

    #[test]
    fn a_flag_out_of_range_is_refused_before_anything_runs() {
        let err = Cli::try_parse_from(["lab", "train", "--loss", "2", "--out", "x"]).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("--loss"), "{text}");
        assert!(text.contains("0 ..= 1"), "{text}");
        let err = Cli::try_parse_from(["lab", "swarm", "--loss", "0.3", "--vehicles", "0"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("--vehicles"), "{err}");
    }
}
