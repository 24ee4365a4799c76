//! The training-throughput bench: `lab train --algo hmaac` in-process, 6 UAVs at the default
//! 200-step horizon and p = 0.3, with the default config (`config/lab.toml`: one shared UAV
//! learner updating once every 16th team step on its own thread, the CP's Adam step every
//! fourth, the Gumbel head) and, in the
//! same invocation, the paper's
//! preset (`config/paper.toml`: one learner per UAV, one update per UAV per step, tanh), which is
//! the learner the "today" figure (about 375 agent-steps/s) was measured on.
//!
//! Each config trains `1 + reps` episodes into a temporary directory; the first episode fills
//! the replay (no or few updates) and is not timed; every later episode is one repetition,
//! timed from the end of the previous one. The figure is agent-steps per second (UAVs x steps
//! of an episode over its wall time, updates and the CP included). The last repetition also
//! writes the run's checkpoint (as `lab train` does every 10 episodes), so it is the slowest;
//! the median is a plain episode's.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use crate::config::Config;
use crate::train::{Algo, TrainRequest, train};

/// `config/paper.toml`: the paper's learner settings.
pub const PAPER_CONFIG: &str = include_str!("../../../config/paper.toml");

/// One config's repetitions.
#[derive(Debug, Clone, PartialEq)]
pub struct Throughput {
    /// Agent-steps per second of each timed episode.
    pub agent_steps_per_s: Vec<f64>,
}

impl Throughput {
    /// The median repetition.
    pub fn median(&self) -> f64 {
        let mut v = self.agent_steps_per_s.clone();
        v.sort_by(f64::total_cmp);
        match v.len() {
            0 => f64::NAN,
            n if n % 2 == 1 => v[n / 2],
            n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    }
    /// The slowest and the fastest repetition.
    pub fn range(&self) -> (f64, f64) {
        let lo = self
            .agent_steps_per_s
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let hi = self
            .agent_steps_per_s
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    }
}

/// Both configs measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// UAVs.
    pub agents: usize,
    /// Steps per episode.
    pub horizon: u32,
    /// The default config.
    pub default: Throughput,
    /// The paper's preset.
    pub paper: Throughput,
}

/// The paper's preset as a lab config.
pub fn paper_config() -> Result<Config> {
    settings::load_str::<crate::config::RawConfig>(PAPER_CONFIG, "config/paper.toml")
        .context("loading config/paper.toml")
}

/// Trains `1 + reps` episodes of HMAAC with `config` and times each after the first.
fn measure_one(config: &Config, agents: usize, horizon: u32, reps: u32) -> Result<Throughput> {
    static RUN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let out = std::env::temp_dir().join(format!(
        "lab-bench-train-{}-{}",
        std::process::id(),
        RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    let request = TrainRequest {
        algo: Algo::Hmaac,
        agents,
        loss: 0.3,
        shadow: false,
        episodes: 1 + reps,
        seed: 11,
        horizon: Some(horizon),
        out: out.clone(),
        resume: false,
        validation: None,
    };
    let mut last = Instant::now();
    let mut times: Vec<Duration> = Vec::new();
    let result = train(config, &request, |done, _, _| {
        let now = Instant::now();
        if done >= 2 {
            times.push(now - last);
        }
        last = now;
    });
    let _ = std::fs::remove_dir_all(&out);
    result.context("training for the bench")?;
    let steps = (agents as f64) * f64::from(horizon);
    Ok(Throughput {
        agent_steps_per_s: times
            .iter()
            .map(|t| steps / t.as_secs_f64().max(1e-9))
            .collect(),
    })
}

/// Measures `config` alone, `reps` episodes of its horizon after a first untimed one.
pub fn measure_default(config: &Config, agents: usize, reps: u32) -> Result<Throughput> {
    measure_one(config, agents, config.task.episode.horizon_steps, reps)
}

/// Measures the default config and the paper's preset, `reps` episodes each, one after the
/// other in this process.
pub fn measure(default: &Config, agents: usize, reps: u32) -> Result<Measurement> {
    let horizon = default.task.episode.horizon_steps;
    let paper = paper_config()?;
    Ok(Measurement {
        agents,
        horizon,
        default: measure_one(default, agents, horizon, reps)?,
        paper: measure_one(&paper, agents, horizon, reps)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_range_of_the_repetitions() {
        let t = Throughput {
            agent_steps_per_s: vec![3.0, 1.0, 2.0, 10.0],
        };
        assert_eq!(t.median(), 2.5);
        assert_eq!(t.range(), (1.0, 10.0));
    }

    #[test]
    fn a_tiny_measurement_times_every_episode_after_the_first() {
        let mut config = Config::embedded().unwrap();
        config.task.episode.horizon_steps = 5;
        config.net.actor_hidden = vec![4];
        config.net.critic_hidden = vec![4];
        config.net.batch_size = 4;
        let t = measure_one(&config, 2, 5, 2).unwrap();
        assert_eq!(t.agent_steps_per_s.len(), 2);
        assert!(
            t.agent_steps_per_s
                .iter()
                .all(|v| v.is_finite() && *v > 0.0)
        );
    }
}
