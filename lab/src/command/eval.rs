//! `lab eval`: a frozen policy (a checkpoint or a baseline) on a layout set.

use std::path::PathBuf;

use anyhow::{Result, bail};

use super::{
    EVAL_EPISODES, HORIZON, Loaded, PROBABILITY, ScenarioArg, TEAM, in_range, print_stdout,
};
use crate::baselines::Baseline;
use crate::eval::{EvalSetup, LayoutSet, TeamPolicy};

/// `lab eval` flags.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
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
    baseline: Option<Baseline>,
    /// Number of UAVs (baselines default to 6; a checkpoint flies its own N, another only when
    /// it is an HMAAC export with one shared actor and the set mu_h).
    #[arg(long, value_parser = in_range(TEAM))]
    agents: Option<usize>,
    /// Loss probability of both link directions (0..=1; default: the config's).
    #[arg(long, value_parser = in_range(PROBABILITY))]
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
    #[arg(long, value_enum, default_value_t = LayoutSet::Test)]
    layouts: LayoutSet,
    /// The same as `--layouts train`.
    #[arg(long, conflicts_with = "layouts")]
    training_layouts: bool,
    /// Episodes (layouts 0..K of the set), 1..=100000.
    #[arg(long, default_value_t = 20, value_parser = in_range(EVAL_EPISODES))]
    episodes: u32,
    /// Run seed (default: the config's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Decision steps per episode (default: the config's task.episode.horizon_steps).
    #[arg(long, value_parser = in_range(HORIZON))]
    horizon: Option<u32>,
    /// Print exactly one JSON object on stdout instead of a line.
    #[arg(long)]
    json: bool,
}

impl EvalArgs {
    /// Builds the team policy, evaluates it with a progress bar and prints the report.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let config = &loaded.config;
        let loss = self.loss.unwrap_or(config.link.uplink.loss_probability);
        let mut link = config.link;
        link.uplink.loss_probability = loss;
        link.downlink.loss_probability = loss;
        let seed = self.seed.unwrap_or(config.seed);
        let mut policy: Box<dyn TeamPolicy> = match (&self.checkpoint, self.baseline) {
            (Some(dir), _) => {
                crate::trained::load_team(dir, config, &link, seed, self.shadow, self.agents)?
            }
            (None, Some(baseline)) => baseline.team(
                self.agents.unwrap_or(6),
                &link,
                seed,
                config.task.episode.decision_period,
                self.shadow,
            ),
            (None, None) => bail!("give --checkpoint DIR or --baseline"),
        };
        let team = policy.agents();
        if let Some(n) = self.agents
            && n != team
        {
            bail!("--agents {n}: the checkpoint was trained for {team} UAVs");
        }
        let setup = EvalSetup {
            agents: team,
            loss,
            shadow: self.shadow,
            episodes: self.episodes,
            seed,
            horizon: self.horizon,
            scenario: self.scenario.map(Into::into),
            layouts: if self.training_layouts {
                LayoutSet::Train
            } else {
                self.layouts
            },
        };
        let bar = crate::progress::bar(u64::from(setup.episodes), "episodes");
        let report = crate::eval::evaluate(config, &setup, policy.as_mut(), |k| {
            bar.set_position(u64::from(k));
        })?;
        bar.finish_and_clear();
        if self.json {
            print_stdout(&format!("{}\n", report.json()))
        } else {
            print_stdout(&format!("{}\n", report.line()))
        }
    }
}
