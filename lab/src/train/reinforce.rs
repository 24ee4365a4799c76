//! `lab train --algo reinforce`: the decentralised REINFORCE baseline ([`ReinforceLearner`]):
//! each UAV samples from its Gaussian policy, records the episode, and takes its Monte-Carlo
//! policy-gradient step (with its value baseline) when the episode ends; with
//! `share_uav_networks` the UAVs sample from one policy that learns from all their episodes.
//! With the config's Gumbel head the policy is categorical over the same moves HMAAC and MAAC
//! fly (`policy::learner::reinforce`), else the paper's Gaussian. No communication: the
//! UAVs never use the radio, so the link's loss cannot touch them.

use std::path::Path;

use anyhow::Result;
use policy::checkpoint::CheckpointMeta;
use policy::learner::ReinforceLearner;
use rand_chacha::ChaCha8Rng;
use task::action::ACTION_DIM;
use world::World;

use super::streams::{BLOCK_A, Streams};
use super::{LearnStats, Learners, RunSpec};

/// Each UAV's acting stream (its policy's samples): stream `AGENT_STREAMS + i`.
const AGENT_STREAMS: u64 = BLOCK_A;

#[derive(Debug)]
struct Agent {
    rng: ChaCha8Rng,
    obs: Vec<f32>,
    raw_action: Vec<f32>,
    /// With a shared learner, this UAV's episode `(o_t, a_t, r_t)` until it is handed over.
    steps: Vec<(Vec<f32>, Vec<f32>, f32)>,
}

/// REINFORCE's team: one independent [`ReinforceLearner`] per UAV (the paper), or one shared
/// by all (`share_uav_networks`): every UAV samples from it with its own draws and, when the
/// episode ends, its episode goes in as one trajectory of the batch the one policy step learns
/// from ([`ReinforceLearner::end_trajectory`]; advantages normalised over the team's steps).
#[derive(Debug)]
pub struct ReinforceLearners {
    agents: Vec<Agent>,
    /// N learners, or one when shared.
    learners: Vec<ReinforceLearner>,
    shared: bool,
    /// What a recorded action means as a setpoint (the Gaussian's sample, or the categorical
    /// policy's one-hot move).
    head: policy::ActorHead,
    threads: usize,
}

impl ReinforceLearners {
    /// Fresh learners for `spec`.
    pub fn new(spec: &RunSpec<'_>) -> Self {
        let streams = Streams::new(spec.seed, spec.first_episode);
        let shared = spec.config.net.share_uav_networks && spec.agents > 1;
        let learners = (0..if shared { 1 } else { spec.agents })
            .map(|i| {
                ReinforceLearner::new(
                    &spec.config.net,
                    spec.obs_dim,
                    ACTION_DIM,
                    &mut streams.learner_init(i),
                )
            })
            .collect();
        let agents = (0..spec.agents)
            .map(|i| Agent {
                rng: streams.episodes(AGENT_STREAMS, i),
                obs: Vec::new(),
                raw_action: Vec::new(),
                steps: Vec::new(),
            })
            .collect();
        Self {
            agents,
            learners,
            shared,
            head: spec.config.net.actor_head,
            threads: std::thread::available_parallelism().map_or(1, |p| p.get().min(2)),
        }
    }
}

impl Learners for ReinforceLearners {
    fn begin_episode(&mut self, _episode: u64) {
        for l in &mut self.learners {
            l.discard_episode();
        }
        for a in &mut self.agents {
            a.steps.clear();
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
            // The raw sample (or one-hot move) is what the policy's log-probability is of; the
            // world gets its setpoint clamped to the action space.
            let learner = &mut self.learners[if self.shared { 0 } else { i }];
            a.raw_action = learner.act(&obs[i], true, &mut a.rng);
            actions[i] = self.head.to_action(&a.raw_action);
            actions[i].iter_mut().for_each(|x| *x = x.clamp(-1.0, 1.0));
            a.obs.clone_from(&obs[i]);
        }
    }

    fn learn(&mut self, rewards: &[f32], _next_obs: &[Vec<f32>], _last: bool) {
        for (i, (a, &r)) in self.agents.iter_mut().zip(rewards).enumerate() {
            if self.shared {
                a.steps.push((a.obs.clone(), a.raw_action.clone(), r));
            } else {
                self.learners[i].record(&a.obs, &a.raw_action, r);
            }
        }
    }

    fn end_episode(&mut self) -> LearnStats {
        let losses: Vec<f64> = if self.shared {
            let learner = &mut self.learners[0];
            for a in &mut self.agents {
                for (o, act, r) in a.steps.drain(..) {
                    learner.record(&o, &act, r);
                }
                learner.end_trajectory();
            }
            learner
                .finish_episode()
                .map(|st| f64::from(st.value_loss))
                .into_iter()
                .collect()
        } else {
            let chunk = self.learners.len().div_ceil(self.threads);
            std::thread::scope(|s| {
                let handles: Vec<_> = self
                    .learners
                    .chunks_mut(chunk)
                    .map(|part| {
                        s.spawn(move || {
                            part.iter_mut()
                                .filter_map(ReinforceLearner::finish_episode)
                                .map(|st| f64::from(st.value_loss))
                                .collect::<Vec<f64>>()
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .flat_map(|h| h.join().expect("a learner thread panicked"))
                    .collect()
            })
        };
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
        // shared: every UAV gets its own copy of the one learner (what it flies)
        let n = self.agents.len();
        let learners = (0..n).map(|i| &self.learners[if self.shared { 0 } else { i }]);
        super::save_team(path, meta, episodes, learners)
    }

    fn load(&mut self, path: &Path, meta: &CheckpointMeta) -> Result<()> {
        // shared: the one learner resumes from UAV 0's copy (all copies are equal)
        super::load_team(path, meta, self.learners.iter_mut())
    }
}
