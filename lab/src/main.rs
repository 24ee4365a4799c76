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
    /// Draw one episode of the kinematic world as a PNG: obstacles, buildings, shaded shadow
    /// zones, the CP, every UAV's trajectory, victims found and missed.
    ///
    /// The UAVs fly the random walk (each keeps a random direction at full speed for 3..=10
    /// steps, then picks another; a collision ends its leg); trained policies are evaluated with
    /// `lab eval` and drawn by `lab swarm`. Prints a one-line summary: explored cells, victims
    /// found, collisions.
    Render {
        /// Run seed: detector noise and the random walk's stream (default: the config's seed).
        #[arg(long)]
        seed: Option<u64>,
        /// The layout: train:K or test:K (the two sets never share a layout).
        #[arg(long, default_value = "test:0")]
        layout: sitl::world::LayoutSeed,
        /// Layout generator (default: the config's world.layout.scenario).
        #[arg(long, value_enum)]
        scenario: Option<ScenarioArg>,
        /// Number of UAVs, 1..=200.
        #[arg(long, default_value_t = 6)]
        agents: usize,
        /// Decision steps of the episode (default: the config's task.episode.horizon_steps).
        #[arg(long)]
        steps: Option<u32>,
        /// The PNG to write.
        #[arg(long, default_value = "render.png")]
        out: PathBuf,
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
        /// Vehicles of the quadrotor bench.
        #[arg(long, default_value_t = 100)]
        vehicles: usize,
        /// UAVs of the world bench.
        #[arg(long, default_value_t = lab::bench::world::DEFAULT_AGENTS)]
        agents: usize,
        /// Python interpreter for the NumPy baselines (default: the workspace's .venv/bin/python
        /// when it exists, else python3).
        #[arg(long)]
        python: Option<PathBuf>,
        /// Developer option (see `lab::bench`): print the quad mission's trajectory for STEPS
        /// physics steps as JSON instead of timing anything.
        #[arg(long, value_name = "STEPS", hide = true)]
        trace_json: Option<u64>,
    },
    /// Train a learner in-process over the lossy link (HMAAC: Algorithm 1) on training layouts;
    /// writes DIR/metrics.csv, DIR/training.png and the checkpoint DIR/checkpoint.json.
    Train {
        /// The learner.
        #[arg(long, value_enum, default_value = "hmaac")]
        algo: lab::train::Algo,
        /// Number of UAVs, 1..=200.
        #[arg(long, default_value_t = 6)]
        agents: usize,
        /// Loss probability of both link directions (0..=1), overriding the config's.
        #[arg(long)]
        loss: f64,
        /// Shadow zones: messages whose line of sight to the CP crosses a building are lost.
        #[arg(long)]
        shadow: bool,
        /// Episodes, 1..=1000000 (default: 2400 for hmaac, 200 for maac and reinforce).
        #[arg(long)]
        episodes: Option<u32>,
        /// Run seed (default: the config's seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Decision steps per episode (default: the config's task.episode.horizon_steps).
        #[arg(long)]
        horizon: Option<u32>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Continue the run in --out from its newest snapshot (--out/last) and metrics.csv, up
        /// to --episodes.
        #[arg(long)]
        resume: bool,
        /// Validate the current snapshot every K episodes (and after the last) on the
        /// validation layouts and keep the best as the run's policy, --out/checkpoint.json
        /// (the newest stays in --out/last); 0: no validation, the policy is the last snapshot.
        /// Default: every 10 episodes, or every episodes/60 (rounded up) when that is more.
        #[arg(long)]
        validate_every: Option<u32>,
        /// Validation episodes (layouts validation:0..V), 1..=1000.
        #[arg(long, default_value_t = lab::train::validate::DEFAULT_EPISODES)]
        validate_episodes: u32,
    },
    /// Write the deployment export of an HMAAC run: every UAV's actor, critic and targets and
    /// the CP's mu_h without optimiser state or twin critics, the UAV networks once when the run
    /// shared them (what models/ ships; it loads wherever the run does: lab eval, lab swarm,
    /// onboard, groundstation).
    Export {
        /// A `lab train --algo hmaac` output directory (or its checkpoint.json).
        #[arg(long)]
        checkpoint: PathBuf,
        /// Output directory (its checkpoint.json is replaced).
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluate a frozen policy on the test layouts (never seen in training): a trained
    /// checkpoint (HMAAC flies over the lossy link, as deployed) or a classical baseline
    /// (random walk, greedy frontier over the shared map, boustrophedon strips).
    Eval {
        /// A `lab train` output directory (or its checkpoint.json).
        #[arg(
            long,
            conflicts_with = "baseline",
            required_unless_present = "baseline"
        )]
        checkpoint: Option<PathBuf>,
        /// A classical baseline instead of a checkpoint: the same planners, seeds and link the
        /// experiments fly (`frontier` shares its maps over the lossy link, so --loss and
        /// --shadow apply to it; `random` and `boustrophedon` send nothing).
        #[arg(long, value_enum)]
        baseline: Option<lab::baselines::Baseline>,
        /// Number of UAVs (baselines default to 6; a checkpoint flies its own N, another only when
        /// it is an HMAAC export with one shared actor and the set mu_h).
        #[arg(long)]
        agents: Option<usize>,
        /// Loss probability of both link directions (0..=1; default: the config's).
        #[arg(long)]
        loss: Option<f64>,
        /// Shadow zones: messages whose line of sight to the CP crosses a building are lost.
        #[arg(long)]
        shadow: bool,
        /// Layout generator (default: the config's world.layout.scenario).
        #[arg(long, value_enum)]
        scenario: Option<ScenarioArg>,
        /// Which layouts to fly: `test` (test:0..K, never trained on nor chosen on), `train`
        /// (train:0..K) or `validation` (validation:0..K, drawn like the training layouts and
        /// never trained on: choose settings there, the test layouts only confirm them).
        #[arg(long, value_enum, default_value_t = lab::eval::LayoutSet::Test)]
        layouts: lab::eval::LayoutSet,
        /// The same as `--layouts train`.
        #[arg(long, conflicts_with = "layouts")]
        training_layouts: bool,
        /// Episodes (layouts 0..K of the set), 1..=100000.
        #[arg(long, default_value_t = 20)]
        episodes: u32,
        /// Run seed (default: the config's seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Decision steps per episode (default: the config's task.episode.horizon_steps).
        #[arg(long)]
        horizon: Option<u32>,
        /// Print exactly one JSON object on stdout instead of a line.
        #[arg(long)]
        json: bool,
    },
    /// The main job: train HMAAC (and MAAC, REINFORCE next to it) for N UAVs with the default
    /// config, evaluate them and a random walk on unseen test layouts, fly HMAAC as the
    /// deployed processes in sitl over the lossy radio, and print the comparison table
    /// (OUT/comparison.csv/json, OUT/explored.png, OUT/training.png, OUT/swarm/).
    Demo {
        /// Number of UAVs, 1..=200.
        #[arg(long, default_value_t = 6)]
        vehicles: usize,
        /// Loss probability of both link directions, 0..=1.
        #[arg(long, default_value_t = 0.3)]
        loss: f64,
        /// Output directory (finished runs in it are reused).
        #[arg(long, default_value = "demo")]
        out: PathBuf,
        /// Retrain from scratch even when finished runs are in --out, and evaluate and fly the
        /// freshly trained HMAAC instead of the shipped model (models/hmaac-n6).
        #[arg(long)]
        fresh: bool,
        /// HMAAC's training episodes.
        #[arg(long, default_value_t = lab::demo::HMAAC_EPISODES)]
        episodes: u32,
        /// MAAC's training episodes.
        #[arg(long, default_value_t = lab::demo::MAAC_EPISODES)]
        maac_episodes: u32,
        /// REINFORCE's training episodes.
        #[arg(long, default_value_t = lab::demo::REINFORCE_EPISODES)]
        reinforce_episodes: u32,
        /// Test episodes of each evaluation.
        #[arg(long, default_value_t = lab::demo::EVAL_EPISODES)]
        eval_episodes: u32,
        /// Decision steps per episode everywhere (default: the config's horizon).
        #[arg(long)]
        horizon: Option<u32>,
        /// sitl's speed factor for the deployed flight.
        #[arg(long, default_value_t = lab::swarm::DEFAULT_SPEED)]
        speed: f64,
        /// Print exactly one JSON object on stdout instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Fly one search episode with the deployed stack as processes on 127.0.0.1: sitl (N
    /// vehicles, its radio losing --loss of the datagrams), the groundstation (the CP, its
    /// mu_h from the checkpoint) and N `onboard --pilot actor`. Prints the results (explored
    /// cells, collisions, victims, radio delivery ratio) and writes OUT/swarm.json,
    /// OUT/trajectories.png, OUT/sitl-episode.json and every child's log in OUT/logs/.
    Swarm {
        /// Number of UAVs, 1..=200.
        #[arg(long, default_value_t = 6)]
        vehicles: usize,
        /// Loss probability of both link directions, 0..=1.
        #[arg(long)]
        loss: f64,
        /// Shadow zones: datagrams whose line of sight to the CP crosses a building are lost.
        #[arg(long)]
        shadow: bool,
        /// A `lab train --algo hmaac` output directory (or `lab export`) for N UAVs (default: the
        /// shipped model models/hmaac-n6 when it flies N UAVs with this config, else the newest
        /// run under --runs, trained there first if there is none).
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Without --checkpoint: train a new checkpoint under --runs even when the shipped
        /// model or a run there would do.
        #[arg(long, conflicts_with = "checkpoint")]
        fresh: bool,
        /// Fly the checkpoint frozen, as `lab eval` does: the onboards do not fine-tune their
        /// critics, so no gradients go up and the CP's mu_h stays as loaded (default: the
        /// onboard's and groundstation's online learning, as deployed).
        #[arg(long)]
        frozen: bool,
        /// Where to look for (and train) a checkpoint without --checkpoint.
        #[arg(long, default_value = lab::swarm::DEFAULT_RUNS)]
        runs: PathBuf,
        /// Simulated seconds per wall-clock second (sitl's speed factor), 0.1..=1000.
        #[arg(long, default_value_t = lab::swarm::DEFAULT_SPEED)]
        speed: f64,
        /// Seed: the layout S of --layouts (test:S) and the detector and radio seeds (default:
        /// layout 0, the config's seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Which layout set --seed picks from: `test` (never trained on nor chosen on: the
        /// reported numbers), `train` or `validation` (where deployment settings are chosen).
        #[arg(long, value_enum, default_value_t = lab::eval::LayoutSet::Test)]
        layouts: lab::eval::LayoutSet,
        /// Decision steps of the episode (default: the config's task.episode.horizon_steps).
        #[arg(long)]
        horizon: Option<u32>,
        /// Print exactly one JSON object on stdout instead of a table.
        #[arg(long)]
        json: bool,
        /// Output directory.
        #[arg(long, default_value = lab::swarm::DEFAULT_OUT)]
        out: PathBuf,
    },
    /// Validate the config, print it and exit.
    CheckConfig,
    /// The paper's experiments (Figs. 4-8) and a scaling study: train every learner over the
    /// lossy link (cached in DIR/runs), freeze, evaluate with the baselines on test layouts over
    /// several seeds; writes DIR/figN.csv+png, DIR/scaling.csv+png and DIR/summary.md.
    Experiment(ExperimentArgs),
}

/// `lab experiment` arguments.
#[derive(Debug, clap::Args)]
struct ExperimentArgs {
    /// What to produce.
    #[arg(value_enum)]
    figure: lab::experiment::Figure,
    /// Smoke-test sizes: N in {2, 3}, 1 seed, 2 training episodes, 30-step horizons.
    #[arg(long)]
    quick: bool,
    /// Seeds (default 1 with --quick, else 2).
    #[arg(long)]
    seeds: Option<u32>,
    /// Training episodes per run, every learner (default 2 with --quick, else `lab train`'s
    /// default, 2400).
    #[arg(long)]
    episodes: Option<u32>,
    /// Decision steps per episode, training and test (default 30 with --quick, else the config's).
    #[arg(long)]
    horizon: Option<u32>,
    /// Test episodes per evaluation (default 2 with --quick, else 10).
    #[arg(long)]
    test_episodes: Option<u32>,
    /// Team sizes of Figs. 4 and 6-8, comma separated (default 2,3 with --quick, else 3,6,9).
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<usize>>,
    /// Team sizes of the scaling study (default 3,6 with --quick, else 6,12,25).
    #[arg(long, value_delimiter = ',')]
    scaling_agents: Option<Vec<usize>>,
    /// Train the scaling study's learners at each of its team sizes (the paper's protocol)
    /// instead of once, at N = 6 (3 with --quick), flying that one shared actor at every N.
    #[arg(long)]
    scaling_train_each: bool,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

/// `--scenario` values (`world.layout.scenario`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ScenarioArg {
    /// Random buildings, obstacles and victims.
    Random,
    /// The paper's Fig. 8a: four fixed buildings in the middle, the CP to one side.
    #[value(name = "shadow_zones")]
    ShadowZones,
}

impl From<ScenarioArg> for sitl::world::Scenario {
    fn from(s: ScenarioArg) -> Self {
        match s {
            ScenarioArg::Random => sitl::world::Scenario::Random,
            ScenarioArg::ShadowZones => sitl::world::Scenario::ShadowZones,
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            // warnings show unless RUST_LOG says otherwise
            tracing_subscriber::EnvFilter::builder()
                .with_default_directive(tracing_subscriber::filter::LevelFilter::WARN.into())
                .from_env_lossy(),
        )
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
        Command::Demo {
            vehicles,
            loss,
            out,
            fresh,
            episodes,
            maac_episodes,
            reinforce_episodes,
            eval_episodes,
            horizon,
            speed,
            json,
        } => {
            let config_text = config_text(cli.config.as_deref())?;
            let request = lab::demo::DemoRequest {
                vehicles: check("--vehicles", vehicles, 1..=msg::ids::MAX_VEHICLES)?,
                loss: check("--loss", loss, 0.0..=1.0)?,
                out,
                fresh,
                hmaac_episodes: check("--episodes", episodes, 1..=1_000_000)?,
                maac_episodes: check("--maac-episodes", maac_episodes, 1..=1_000_000)?,
                reinforce_episodes: check(
                    "--reinforce-episodes",
                    reinforce_episodes,
                    1..=1_000_000,
                )?,
                eval_episodes: check("--eval-episodes", eval_episodes, 1..=100_000)?,
                horizon: horizon
                    .map(|h| check("--horizon", h, 1..=task::config::MAX_HORIZON_STEPS))
                    .transpose()?,
                speed: check("--speed", speed, 0.1..=1000.0)?,
                bin_dir: lab::swarm::own_dir()?,
            };
            let interrupted = lab::swarm::supervisor::watch_interrupts()?;
            let report = lab::demo::run(&config, &config_text, &request, &interrupted, |line| {
                eprintln!("lab demo: {line}");
            })?;
            if json {
                print_stdout(&format!("{}\n", report.json()))?;
            } else {
                print_stdout(&report.table())?;
            }
        }
        Command::Swarm {
            vehicles,
            loss,
            shadow,
            checkpoint,
            fresh,
            frozen,
            runs,
            speed,
            seed,
            layouts,
            horizon,
            json,
            out,
        } => {
            let config_text = config_text(cli.config.as_deref())?;
            let request = lab::swarm::SwarmRequest {
                layouts,
                vehicles: check("--vehicles", vehicles, 1..=msg::ids::MAX_VEHICLES)?,
                loss: check("--loss", loss, 0.0..=1.0)?,
                shadow,
                checkpoint,
                fresh,
                frozen,
                runs,
                speed: check("--speed", speed, 0.1..=1000.0)?,
                seed,
                horizon: horizon
                    .map(|h| check("--horizon", h, 1..=task::config::MAX_HORIZON_STEPS))
                    .transpose()?,
                out,
                bin_dir: lab::swarm::own_dir()?,
            };
            // fail before any training when a binary is missing
            lab::swarm::binaries(&request.bin_dir)?;
            let checkpoint = lab::swarm::resolve_checkpoint(&config, &request, |line| {
                eprintln!("lab swarm: {line}");
            })?;
            // from here on Ctrl-C/SIGTERM stop the children first
            let interrupted = lab::swarm::supervisor::watch_interrupts()?;
            let report =
                lab::swarm::run(&config, &config_text, &request, &checkpoint, &interrupted)?;
            if json {
                print_stdout(&format!("{}\n", report.json()))?;
            } else {
                print_stdout(&report.table())?;
            }
        }
        Command::CheckConfig => print_stdout(&format!("{config:#?}\n"))?,
        Command::Export { checkpoint, out } => {
            let report = lab::export::export(&config, &checkpoint, &out)?;
            print_stdout(&format!(
                "{}: {} UAVs ({}), {:.2} MB\n",
                report.manifest.display(),
                report.agents,
                match report.uavs {
                    policy::checkpoint::run::ExportedUavs::Shared =>
                        "one set of UAV networks for all",
                    policy::checkpoint::run::ExportedUavs::PerUav => "each UAV's own networks",
                },
                report.bytes as f64 / 1e6
            ))?;
        }
        Command::Experiment(args) => {
            let request = lab::experiment::ExperimentRequest {
                figure: args.figure,
                quick: args.quick,
                seeds: args.seeds,
                episodes: args.episodes,
                horizon: args.horizon,
                test_episodes: args.test_episodes,
                agents: args.agents,
                scaling_agents: args.scaling_agents,
                scaling_train_each: args.scaling_train_each,
                out: args.out,
            };
            let done = lab::experiment::run(&config, &request)?;
            print_stdout(&format!(
                "experiment: {} trainings run, {} reused, {} evaluations in {:.1} s; wrote {} in {}\n",
                done.trainings_run,
                done.trainings_cached,
                done.evaluations,
                done.elapsed.as_secs_f64(),
                done.files.join(", "),
                request.out.display()
            ))?;
        }
        Command::Train {
            algo,
            agents,
            loss,
            shadow,
            episodes,
            seed,
            horizon,
            out,
            resume,
            validate_every,
            validate_episodes,
        } => {
            let episodes_total = episodes.unwrap_or_else(|| algo.default_episodes());
            let validate_every = validate_every
                .unwrap_or_else(|| lab::train::validate::Validation::for_run(episodes_total).every);
            let validation = (validate_every > 0)
                .then(|| {
                    check("--validate-episodes", validate_episodes, 1..=1000).map(|episodes| {
                        lab::train::validate::Validation {
                            every: validate_every,
                            episodes,
                        }
                    })
                })
                .transpose()?;
            let request = lab::train::TrainRequest {
                algo,
                resume,
                validation,
                agents: check("--agents", agents, 1..=msg::ids::MAX_VEHICLES)?,
                loss: check("--loss", loss, 0.0..=1.0)?,
                shadow,
                episodes: check(
                    "--episodes",
                    episodes.unwrap_or(algo.default_episodes()),
                    1..=1_000_000,
                )?,
                seed: seed.unwrap_or(config.seed),
                horizon: horizon
                    .map(|h| check("--horizon", h, 1..=task::config::MAX_HORIZON_STEPS))
                    .transpose()?,
                out,
            };
            let bar = lab::progress::bar(u64::from(request.episodes), "episodes");
            let summary = lab::train::train(&config, &request, |done, _, line| {
                bar.set_position(u64::from(done));
                if let Some(line) = line {
                    lab::progress::line(&bar, line);
                }
            })?;
            bar.finish_and_clear();
            let (start, end) = summary.start_end(5);
            let kept = summary.kept.map_or_else(
                || "the policy is the last snapshot".to_owned(),
                |k| {
                    format!(
                        "the policy is the snapshot of episode {} (validation reward {:.2}, \
                         explored {:.1}, collisions {:.1})",
                        k.episode, k.reward, k.explored, k.collisions
                    )
                },
            );
            print_stdout(&format!(
                "trained {}: {} UAVs, {} episodes in {:.1} s; mean reward per agent, first 5 \
                 episodes {start:.2}, last 5 {end:.2}; {kept}; wrote {}\n",
                algo.name(),
                request.agents,
                summary.ran,
                summary.elapsed.as_secs_f64(),
                request.out.display()
            ))?;
        }
        Command::Eval {
            checkpoint,
            baseline,
            agents,
            loss,
            shadow,
            scenario,
            layouts,
            training_layouts,
            episodes,
            seed,
            horizon,
            json,
        } => {
            let loss = loss
                .map(|p| check("--loss", p, 0.0..=1.0))
                .transpose()?
                .unwrap_or(config.link.uplink.loss_probability);
            let mut link = config.link;
            link.uplink.loss_probability = loss;
            link.downlink.loss_probability = loss;
            let seed = seed.unwrap_or(config.seed);
            let agents = agents
                .map(|n| check("--agents", n, 1..=msg::ids::MAX_VEHICLES))
                .transpose()?;
            let mut policy: Box<dyn lab::eval::TeamPolicy> = match (&checkpoint, baseline) {
                (Some(dir), _) => {
                    lab::trained::load_team(dir, &config, &link, seed, shadow, agents)?
                }
                (None, Some(baseline)) => baseline.team(
                    agents.unwrap_or(6),
                    &link,
                    seed,
                    config.task.episode.decision_period,
                    shadow,
                ),
                (None, None) => anyhow::bail!("give --checkpoint DIR or --baseline"),
            };
            let team = policy.agents();
            if let Some(n) = agents
                && n != team
            {
                anyhow::bail!("--agents {n}: the checkpoint was trained for {team} UAVs");
            }
            let setup = lab::eval::EvalSetup {
                agents: team,
                loss,
                shadow,
                episodes: check("--episodes", episodes, 1..=100_000)?,
                seed,
                horizon: horizon
                    .map(|h| check("--horizon", h, 1..=task::config::MAX_HORIZON_STEPS))
                    .transpose()?,
                scenario: scenario.map(Into::into),
                layouts: if training_layouts {
                    lab::eval::LayoutSet::Train
                } else {
                    layouts
                },
            };
            let bar = lab::progress::bar(u64::from(setup.episodes), "episodes");
            let report = lab::eval::evaluate(&config, &setup, policy.as_mut(), |k| {
                bar.set_position(u64::from(k));
            })?;
            bar.finish_and_clear();
            if json {
                print_stdout(&format!("{}\n", report.json()))?;
            } else {
                print_stdout(&format!("{}\n", report.line()))?;
            }
        }
        Command::Link {
            loss,
            messages,
            vehicles,
            seed,
        } => {
            if let Some(p) = loss {
                let p = check("--loss", p, 0.0..=1.0)?;
                config.link.uplink.loss_probability = p;
                config.link.downlink.loss_probability = p;
            }
            let seed = seed.unwrap_or(config.seed);
            let reports = lab::link_check::run(
                &config.link,
                seed,
                vehicles,
                messages,
                config.task.episode.decision_period,
            );
            print_stdout(&lab::link_check::table(&reports))?;
        }
        Command::Render {
            seed,
            layout,
            scenario,
            agents,
            steps,
            out,
        } => {
            let agents = check("--agents", agents, 1..=msg::ids::MAX_VEHICLES)?;
            let steps = steps
                .map(|t| check("--steps", t, 1..=task::config::MAX_HORIZON_STEPS))
                .transpose()?;
            let request = lab::episode::RenderRequest {
                seed: seed.unwrap_or(config.seed),
                layout,
                scenario: scenario.map(Into::into),
                agents,
                steps,
                out,
            };
            let summary = lab::episode::render_random_walk(&config, &request)?;
            print_stdout(&format!("{summary}\n"))?;
        }
        Command::Bench {
            only,
            json,
            seconds,
            vehicles,
            agents,
            python,
            trace_json,
        } => {
            let seconds = check("--seconds", seconds, 0.001..=3600.0)?;
            let vehicles = check("--vehicles", vehicles, 1..=100_000)?;
            let agents = check("--agents", agents, 1..=msg::ids::MAX_VEHICLES)?;
            if let Some(steps) = trace_json {
                if only.is_some_and(|b| b != lab::bench::Bench::Quad) {
                    anyhow::bail!("--trace-json traces the quad bench only");
                }
                let steps = check("--trace-json", steps, 1..=100_000)?;
                print_stdout(&format!("{}\n", lab::bench::quad::trace(vehicles, steps)?))?;
                return Ok(());
            }
            let options = lab::bench::Options {
                seconds,
                vehicles,
                agents,
                task: config.task,
                world: config.world,
                config: config.clone(),
                python: python.unwrap_or_else(lab::bench::default_python),
            };
            let report = lab::bench::run(only, &options)?;
            if json {
                print_stdout(&format!("{}\n", report.json()))?;
            } else {
                print_stdout(&report.table())?;
            }
        }
    }
    Ok(())
}

/// The lab config's text (`--config` or the embedded one), handed to child processes.
fn config_text(path: Option<&std::path::Path>) -> Result<String> {
    match path {
        Some(path) => {
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
        }
        None => Ok(lab::config::EMBEDDED.to_owned()),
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

/// A command-line value checked against its range, as a config value would be.
fn check<T>(flag: &str, value: T, range: std::ops::RangeInclusive<T>) -> Result<T>
where
    T: PartialOrd + std::fmt::Display + Copy,
{
    msg::config::check_range(flag, value, range).map_err(anyhow::Error::msg)
}
