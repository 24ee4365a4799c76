//! `lab train --algo reinforce`: the decentralised REINFORCE baseline ([`ReinforceLearner`]):
//! each UAV samples from its Gaussian policy, records the episode, and takes its Monte-Carlo
//! policy-gradient step (with its value baseline) when the episode ends. No communication: the
//! UAVs never use the radio, so the link's loss cannot touch them.

use std::path::Path;

use anyhow::Result;
use policy::checkpoint::CheckpointMeta;
use policy::learner::ReinforceLearner;
use rand_chacha::ChaCha8Rng;
use sitl::world::World;
use task::action::ACTION_DIM;

use super::{LearnStats, Learners, RunSpec, seeded};

#[derive(Debug)]
struct Agent {
    learner: ReinforceLearner,
    rng: ChaCha8Rng,
    obs: Vec<f32>,
    raw_action: Vec<f32>,
}

/// REINFORCE's team: one independent [`ReinforceLearner`] per UAV.
#[derive(Debug)]
pub struct ReinforceLearners {
    agents: Vec<Agent>,
    threads: usize,
}

impl ReinforceLearners {
    /// Fresh learners for `spec`.
    pub fn new(spec: &RunSpec<'_>) -> Self {
        let first = u64::from(spec.first_episode);
        let agents = (0..spec.agents)
            .map(|i| Agent {
                learner: ReinforceLearner::new(
                    &spec.config.net,
                    spec.obs_dim,
                    ACTION_DIM,
                    &mut seeded(spec.seed, 1000 + i as u64),
                ),
                rng: seeded(spec.seed ^ first.wrapping_mul(0x9e37_79b9), 2000 + i as u64),
                obs: Vec::new(),
                raw_action: Vec::new(),
            })
            .collect();
        Self {
            agents,
            threads: std::thread::available_parallelism().map_or(1, |p| p.get().min(2)),
        }
    }
}

impl Learners for ReinforceLearners {
    fn begin_episode(&mut self, _episode: u64) {
        for a in &mut self.agents {
            a.learner.discard_episode();
        }
    }

    fn act(
        &mut self,
        _global_step: u64,
        _world: &World,
        obs: &[Vec<f32>],
        actions: &mut [[f32; ACTION_DIM]],
    ) {
        for (i, a) in self.agents.iter_mut().enumerate() {
            // The raw sample is what the policy's log-probability is of; the world gets it
            // clamped to the action space.
            a.raw_action = a.learner.act(&obs[i], true, &mut a.rng);
            for (out, &x) in actions[i].iter_mut().zip(&a.raw_action) {
                *out = x.clamp(-1.0, 1.0);
            }
            a.obs.clone_from(&obs[i]);
        }
    }

    fn learn(&mut self, rewards: &[f32], _next_obs: &[Vec<f32>], _last: bool) {
        for (a, &r) in self.agents.iter_mut().zip(rewards) {
            a.learner.record(&a.obs, &a.raw_action, r);
        }
    }

    fn end_episode(&mut self) -> LearnStats {
        let chunk = self.agents.len().div_ceil(self.threads);
        let losses: Vec<f64> = std::thread::scope(|s| {
            let handles: Vec<_> = self
                .agents
                .chunks_mut(chunk)
                .map(|part| {
                    s.spawn(move || {
                        part.iter_mut()
                            .filter_map(|a| a.learner.finish_episode())
                            .map(|st| f64::from(st.value_loss))
                            .collect::<Vec<f64>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().expect("a learner thread panicked"))
                .collect()
        });
        LearnStats {
            critic_loss: if losses.is_empty() {
                f64::NAN
            } else {
                losses.iter().sum::<f64>() / losses.len() as f64
            },
            delivery_ratio: f64::NAN,
            grads_applied: 0,
            grads_dropped: 0,
        }
    }

    fn save(&self, path: &Path, meta: &CheckpointMeta, episodes: u32) -> Result<()> {
        super::save_team(path, meta, episodes, self.agents.iter().map(|a| &a.learner))
    }

    fn load(&mut self, path: &Path, meta: &CheckpointMeta) -> Result<()> {
        super::load_team(path, meta, self.agents.iter_mut().map(|a| &mut a.learner))
    }
}
