//! `lab train`: one learner trained in-process over the lossy link.

use std::path::PathBuf;

use anyhow::Result;

use super::{HORIZON, Loaded, PROBABILITY, TEAM, TRAIN_EPISODES, in_range, print_stdout};
use crate::train::validate::{DEFAULT_EPISODES, Validation};
use crate::train::{Algo, TrainRequest};

/// `lab train` flags (the defaults that depend on the learner or the config are filled in by
/// [`TrainArgs::request`]).
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// The learner.
    #[arg(long, value_enum, default_value = "hmaac")]
    algo: Algo,
    /// Number of UAVs, 1..=200.
    #[arg(long, default_value_t = 6, value_parser = in_range(TEAM))]
    agents: usize,
    /// Loss probability of both link directions (0..=1), overriding the config's.
    #[arg(long, value_parser = in_range(PROBABILITY))]
    loss: f64,
    /// Shadow zones: messages whose line of sight to the CP crosses a building are lost.
    #[arg(long)]
    shadow: bool,
    /// Episodes, 1..=1000000 (default: 2400 for every learner).
    #[arg(long, value_parser = in_range(TRAIN_EPISODES))]
    episodes: Option<u32>,
    /// Run seed (default: the config's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Decision steps per episode (default: the config's task.episode.horizon_steps).
    #[arg(long, value_parser = in_range(HORIZON))]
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
    #[arg(long, default_value_t = DEFAULT_EPISODES, value_parser = in_range(1..=1000u32))]
    validate_episodes: u32,
}

impl TrainArgs {
    /// The training request, the learner's and the config's defaults filled in.
    fn request(self, config_seed: u64) -> TrainRequest {
        let episodes = self
            .episodes
            .unwrap_or_else(|| self.algo.default_episodes());
        let every = self
            .validate_every
            .unwrap_or_else(|| Validation::for_run(episodes).every);
        TrainRequest {
            algo: self.algo,
            resume: self.resume,
            validation: (every > 0).then_some(Validation {
                every,
                episodes: self.validate_episodes,
            }),
            agents: self.agents,
            loss: self.loss,
            shadow: self.shadow,
            episodes,
            seed: self.seed.unwrap_or(config_seed),
            horizon: self.horizon,
            out: self.out,
        }
    }

    /// Trains with a progress bar and prints the run's summary line.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let request = self.request(loaded.config.seed);
        let bar = crate::progress::bar(u64::from(request.episodes), "episodes");
        let summary = crate::train::train(&loaded.config, &request, |done, _, line| {
            bar.set_position(u64::from(done));
            if let Some(line) = line {
                crate::progress::line(&bar, line);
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
            request.algo.name(),
            request.agents,
            summary.ran,
            summary.elapsed.as_secs_f64(),
            request.out.display()
        ))
    }
}
