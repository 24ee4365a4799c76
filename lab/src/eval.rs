//! `lab eval`: frozen policies on the *test* layouts (`LayoutSeed::Test(k)`, never seen in
//! training), `K` episodes, with the episode totals and their mean and spread.
//!
//! A [`TeamPolicy`] decides every UAV's action each step from the world as the UAVs sense it
//! (their observations, their own maps); the loop, the action scaling and the world are the
//! ones every lab run shares ([`crate::episode::run`]). The policies:
//!
//! - a trained checkpoint ([`crate::trained::load`]): HMAAC flies its actors on the `a_c` the CP
//!   computes from the observations that reach it over the lossy [`crate::radio::Radio`] (each UAV keeps the
//!   last `a_c` it received), as deployed; the other learners fly their actors alone;
//! - the classical baselines ([`crate::baselines`]).
//!
//! Episode `k` uses layout `test:k` and detector noise seeded from `(seed, k)`, so two methods
//! evaluated with the same seed meet the same layouts and the same detector noise. A
//! [`LayoutSet`] other than the test set flies `train:k` or `validation:k` instead, with the same
//! detector seeds: what settings and snapshots are chosen on, so the test layouts only confirm.

use anyhow::{Context, Result};
use msg::link::splitmix64;
use serde_json::json;
use task::action::ACTION_DIM;
use task::{ActionScaler, EpisodeMetrics};
use world::{EpisodeSeed, LayoutSeed, Scenario, World};

use crate::config::Config;
use crate::radio::UplinkCounts;

/// What decides every UAV's action, step by step, in an evaluation episode.
pub trait TeamPolicy {
    /// The method's name in reports (`hmaac`, `random_walk`, ...).
    fn name(&self) -> String;
    /// Number of UAVs it flies.
    fn agents(&self) -> usize;
    /// Called before each episode's first step, with the episode's index.
    fn begin_episode(&mut self, episode: u64, world: &World);
    /// Writes one action in `[-1, 1]^3` per UAV for the world's current state.
    fn act(&mut self, world: &World, actions: &mut [[f32; ACTION_DIM]]);
    /// What its actions mean: planners give velocities ([`task::Moves::Velocity`], the
    /// default); a learned policy's actions mean what the task says.
    fn moves(&self, _task: &task::TaskConfig) -> task::Moves {
        task::Moves::Velocity
    }
    /// Uplink totals so far, for a policy that talks to the CP.
    fn uplink(&self) -> Option<UplinkCounts> {
        None
    }
}

/// Which layouts an evaluation flies (`--layouts`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LayoutSet {
    /// `test:0..K`, never seen in training nor in any choice: the reported numbers.
    #[default]
    Test,
    /// `train:0..K`, the first training layouts.
    Train,
    /// `validation:0..K`, drawn like the training layouts and never trained on: where
    /// `lab train` keeps its best snapshot and where settings are chosen.
    Validation,
}

impl LayoutSet {
    /// Its name in reports: `test`, `train` or `validation`.
    pub fn name(self) -> &'static str {
        match self {
            LayoutSet::Test => "test",
            LayoutSet::Train => "train",
            LayoutSet::Validation => "validation",
        }
    }

    /// Layout `k` of the set.
    pub fn layout(self, k: u64) -> LayoutSeed {
        match self {
            LayoutSet::Test => LayoutSeed::Test(k),
            LayoutSet::Train => LayoutSeed::Train(k),
            LayoutSet::Validation => LayoutSeed::Validation(k),
        }
    }
}

/// What to evaluate on.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSetup {
    /// Number of UAVs.
    pub agents: usize,
    /// Loss probability of both link directions.
    pub loss: f64,
    /// Shadow zones on the link.
    pub shadow: bool,
    /// Episodes (test layouts `0..episodes`).
    pub episodes: u32,
    /// Run seed.
    pub seed: u64,
    /// Decision steps per episode (default: the config's).
    pub horizon: Option<u32>,
    /// Layout generator (default: the config's).
    pub scenario: Option<Scenario>,
    /// The layouts flown (`test:k` unless told).
    pub layouts: LayoutSet,
}

/// Every episode's totals of one evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    /// The method.
    pub method: String,
    /// What it ran on.
    pub setup: EvalSetup,
    /// One entry per episode.
    pub episodes: Vec<EpisodeMetrics>,
    /// Uplink delivered / sent over the run (`None`: the method sends nothing).
    pub delivered_ratio: Option<f64>,
}

fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count().max(1) as f64;
    let mean = values.clone().sum::<f64>() / n;
    let var = values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

impl EvalReport {
    /// Mean and (population) standard deviation of the explored cells at the horizon.
    pub fn explored(&self) -> (f64, f64) {
        mean_std(self.episodes.iter().map(|m| f64::from(m.cells_explored)))
    }

    /// Mean and standard deviation of all collisions (UAV-UAV pairs and obstacle hits).
    pub fn collisions(&self) -> (f64, f64) {
        mean_std(
            self.episodes
                .iter()
                .map(|m| (m.collisions_uav + m.collisions_obstacle) as f64),
        )
    }

    /// Mean and standard deviation of the inter-agent (UAV-UAV) collisions.
    pub fn collisions_uav(&self) -> (f64, f64) {
        mean_std(self.episodes.iter().map(|m| m.collisions_uav as f64))
    }

    /// Mean and standard deviation of the victims found.
    pub fn victims(&self) -> (f64, f64) {
        mean_std(self.episodes.iter().map(|m| f64::from(m.victims_found)))
    }

    /// Mean over episodes of the mean reward per UAV.
    pub fn reward(&self) -> (f64, f64) {
        mean_std(
            self.episodes
                .iter()
                .map(EpisodeMetrics::mean_reward_per_uav),
        )
    }

    /// Mean explored cells after each step (index `t` = after step `t + 1`).
    pub fn explored_per_step(&self) -> Vec<f64> {
        let steps = self
            .episodes
            .iter()
            .map(|m| m.explored_per_step.len())
            .max()
            .unwrap_or(0);
        (0..steps)
            .map(|t| {
                mean_std(self.episodes.iter().map(|m| {
                    let s = &m.explored_per_step;
                    f64::from(s.get(t).or(s.last()).copied().unwrap_or(0))
                }))
                .0
            })
            .collect()
    }

    /// The report as one JSON object: `explored_mean`, `explored_std`, `collisions_mean`,
    /// `collisions_std`, `collisions_uav_mean`, `victims_mean`, `reward_mean`,
    /// `delivered_ratio` (`null` for a method that sends nothing) and the setup.
    pub fn json(&self) -> serde_json::Value {
        let (explored_mean, explored_std) = self.explored();
        let (collisions_mean, collisions_std) = self.collisions();
        let (victims_mean, victims_std) = self.victims();
        let (reward_mean, reward_std) = self.reward();
        json!({
            "method": self.method,
            "agents": self.setup.agents,
            "loss": self.setup.loss,
            "shadow": self.setup.shadow,
            "layouts": self.setup.layouts.name(),
            "episodes": self.episodes.len(),
            "seed": self.setup.seed,
            "explored_mean": explored_mean,
            "explored_std": explored_std,
            "collisions_mean": collisions_mean,
            "collisions_std": collisions_std,
            "collisions_uav_mean": self.collisions_uav().0,
            "victims_mean": victims_mean,
            "victims_std": victims_std,
            "reward_mean": reward_mean,
            "reward_std": reward_std,
            "delivered_ratio": self.delivered_ratio,
        })
    }

    /// A one-line summary for people.
    pub fn line(&self) -> String {
        let (e, es) = self.explored();
        let (c, cs) = self.collisions();
        let (v, _) = self.victims();
        let d = self
            .delivered_ratio
            .map_or_else(|| "no link".to_owned(), |d| format!("delivery {d:.2}"));
        format!(
            "{}: {} UAVs, loss {}, {} {} episodes: explored {e:.1} +- {es:.1}, collisions \
             {c:.1} +- {cs:.1}, victims {v:.1}, {d}",
            self.method,
            self.setup.agents,
            self.setup.loss,
            self.episodes.len(),
            self.setup.layouts.name()
        )
    }
}

/// The seed of test episode `k`'s detector noise.
pub fn episode_seed(seed: u64, k: u64) -> EpisodeSeed {
    EpisodeSeed::new(LayoutSeed::Test(k), splitmix64(seed ^ 0x7e57 ^ k))
}

/// Episode `k` of `setup`: layout `k` of its set, with test episode `k`'s detector seed
/// ([`episode_seed`]).
fn setup_episode_seed(setup: &EvalSetup, k: u64) -> EpisodeSeed {
    EpisodeSeed::new(setup.layouts.layout(k), episode_seed(setup.seed, k).noise)
}

/// Runs `policy` on `setup.episodes` layouts of `setup.layouts`.
pub fn evaluate(
    config: &Config,
    setup: &EvalSetup,
    policy: &mut dyn TeamPolicy,
    mut progress: impl FnMut(u32),
) -> Result<EvalReport> {
    let mut task = config.task;
    if let Some(h) = setup.horizon {
        task.episode.horizon_steps = h;
    }
    let mut world_config = config.world;
    if let Some(s) = setup.scenario {
        world_config.layout.scenario = s;
    }
    let scaler = ActionScaler::with_moves(&task, policy.moves(&task));
    let mut world = World::new(
        &world_config,
        &task,
        setup.agents,
        setup_episode_seed(setup, 0),
    )
    .context("building the evaluation world")?;
    let before = policy.uplink();
    let mut episodes = Vec::with_capacity(setup.episodes as usize);
    for k in 0..u64::from(setup.episodes) {
        world
            .reset(setup_episode_seed(setup, k))
            .with_context(|| format!("resetting the world for test layout {k}"))?;
        policy.begin_episode(k, &world);
        let recording = crate::episode::run(&mut world, &scaler, |w, a| policy.act(w, a))
            .with_context(|| format!("test episode {k}"))?;
        episodes.push(recording.metrics);
        progress(k as u32 + 1);
    }
    let delivered_ratio = match (before, policy.uplink()) {
        (Some(b), Some(a)) => Some(a.ratio_since(&b)),
        _ => None,
    };
    Ok(EvalReport {
        method: policy.name(),
        setup: setup.clone(),
        episodes,
        delivered_ratio,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_spread() {
        let (m, s) = mean_std([1.0, 3.0].into_iter());
        assert_eq!((m, s), (2.0, 1.0));
        let (m, s) = mean_std(std::iter::empty());
        assert_eq!((m, s), (0.0, 0.0));
    }
}
