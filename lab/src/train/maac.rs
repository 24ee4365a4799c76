//! `lab train --algo maac`: the MAAC baseline ([`MaacLearner`]) trained in-process, its action
//! exchange over the same lossy [`Radio`] as HMAAC.
//!
//! The exchange is the groundstation's MAAC relay: at step `t` every UAV sends up the action it
//! took at `t - 1`; the CP relays the team's block for `t - 1` with a validity mask (what
//! arrived) down to every UAV. So UAV `i` learns the team's `A_s` at step `s + 1` and `A_{s+1}`
//! at step `s + 2`: its transition of step `s` is completed and learnt from at step `s + 2`
//! ([`MaacLearner::step`]), or skipped when a block it needs did not arrive (an isolated UAV
//! skips its update, as the paper describes). Inside an arrived block, a teammate whose upload
//! was lost counts with the last action the UAV received from it ([`PeerActions`]). The last
//! two transitions of an episode never get their next team action and are skipped too.

use std::collections::VecDeque;
use std::path::Path;

use anyhow::Result;
use policy::checkpoint::CheckpointMeta;
use policy::learner::{MaacLearner, MaacStep, MaacTransition, PeerActions};
use rand_chacha::ChaCha8Rng;
use sitl::world::World;
use task::action::ACTION_DIM;

use super::{LearnStats, Learners, RunSpec, seeded};
use crate::radio::{Radio, UplinkCounts};

#[derive(Debug, Clone)]
enum Msg {
    /// UAV -> CP: the sender's action of `step`.
    Action {
        episode: u64,
        step: u32,
        action: Vec<f32>,
    },
    /// CP -> UAV: the team's actions of `step` (`[N x A]`) and which arrived.
    Peers {
        episode: u64,
        step: u32,
        actions: Vec<f32>,
        valid: Vec<bool>,
    },
}

/// A step waiting for the team's actions.
#[derive(Debug)]
struct Pending {
    step: u32,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: f32,
    next_obs: Vec<f32>,
}

#[derive(Debug)]
struct Agent {
    learner: MaacLearner,
    rng: ChaCha8Rng,
    /// The team's latest actions received.
    peers: PeerActions,
    /// Team actions received this episode, by step (`None`: not every teammate heard from yet).
    blocks: VecDeque<(u32, Option<Vec<f32>>)>,
    pending: VecDeque<Pending>,
    last_action: Option<Vec<f32>>,
    loss_sum: f64,
    updates: u64,
}

impl Agent {
    fn block(&self, step: u32) -> Option<&[f32]> {
        self.blocks
            .iter()
            .find(|(s, _)| *s == step)
            .and_then(|(_, b)| b.as_deref())
    }

    /// Learns from every pending step `s <= upto` (skipping those without both blocks).
    fn learn_upto(&mut self, upto: Option<u32>) {
        while let Some(p) = self.pending.front() {
            if upto.is_none_or(|u| p.step > u) {
                break;
            }
            let p = self.pending.pop_front().expect("front exists");
            let joint = self.block(p.step).map(<[f32]>::to_vec);
            let next = self.block(p.step + 1).map(<[f32]>::to_vec);
            let t = MaacTransition {
                obs: &p.obs,
                action: &p.action,
                joint: joint.as_deref(),
                reward: p.reward,
                next_obs: &p.next_obs,
                next_joint: next.as_deref(),
                done: false,
            };
            if let MaacStep::Updated(s) = self.learner.step(&t, &mut self.rng) {
                self.loss_sum += f64::from(s.critic_loss);
                self.updates += 1;
            }
        }
        if let Some(u) = upto {
            self.blocks.retain(|(s, _)| *s + 1 > u);
        }
    }
}

/// MAAC's team: one [`MaacLearner`] per UAV and the relay over the radio.
#[derive(Debug)]
pub struct MaacLearners {
    agents: Vec<Agent>,
    radio: Radio<Msg>,
    /// The CP's block of the team's actions for the step being relayed.
    relay: Vec<f32>,
    relay_valid: Vec<bool>,
    episode: u64,
    t: u32,
    pending_obs: Vec<Vec<f32>>,
    /// Width of one UAV's action as learnt and relayed (3, or the Gumbel head's one-hot).
    width: usize,
    /// The actor head: what each relayed action means as a setpoint.
    head: policy::ActorHead,
    up0: UplinkCounts,
    skipped0: u64,
    threads: usize,
}

impl MaacLearners {
    /// Fresh learners for `spec`.
    pub fn new(spec: &RunSpec<'_>) -> Self {
        let n = spec.agents;
        let (seed, first) = (spec.seed, u64::from(spec.first_episode));
        let head = spec.config.net.actor_head;
        let width = head.output_dim(ACTION_DIM);
        let agents = (0..n)
            .map(|i| Agent {
                learner: MaacLearner::new(
                    &spec.config.net,
                    spec.obs_dim,
                    ACTION_DIM,
                    n,
                    i,
                    &mut seeded(seed, 1000 + i as u64),
                ),
                rng: seeded(seed ^ first.wrapping_mul(0x9e37_79b9), 2000 + i as u64),
                peers: PeerActions::new(n, width, i),
                blocks: VecDeque::new(),
                pending: VecDeque::new(),
                last_action: None,
                loss_sum: 0.0,
                updates: 0,
            })
            .collect();
        Self {
            agents,
            radio: Radio::new(&spec.link, seed ^ first, n, spec.period, spec.shadow),
            relay: vec![0.0; n * width],
            relay_valid: vec![false; n],
            episode: 0,
            t: 0,
            pending_obs: vec![Vec::new(); n],
            width,
            head,
            up0: UplinkCounts::default(),
            skipped0: 0,
            threads: std::thread::available_parallelism().map_or(1, |p| p.get().min(2)),
        }
    }

    /// Transitions skipped so far for a missing team action, over every UAV.
    pub fn skipped(&self) -> u64 {
        self.agents.iter().map(|a| a.learner.skipped()).sum()
    }
}

impl Learners for MaacLearners {
    fn begin_episode(&mut self, episode: u64) {
        self.episode = episode;
        self.t = 0;
        for a in &mut self.agents {
            a.learner.reset_noise();
            a.peers.reset();
            a.blocks.clear();
            a.pending.clear();
            a.last_action = None;
            a.loss_sum = 0.0;
            a.updates = 0;
        }
        self.up0 = self.radio.uplink();
        self.skipped0 = self.skipped();
    }

    fn act(
        &mut self,
        global_step: u64,
        world: &World,
        obs: &[Vec<f32>],
        actions: &mut [[f32; ACTION_DIM]],
    ) {
        let (episode, t) = (self.episode, self.t);
        self.radio.update_shadow(world);
        if t > 0 {
            // Up: each UAV's action of t - 1.
            for (i, a) in self.agents.iter().enumerate() {
                if let Some(action) = &a.last_action {
                    let m = Msg::Action {
                        episode,
                        step: t - 1,
                        action: action.clone(),
                    };
                    self.radio.send_up(global_step, i, m);
                }
            }
            // CP: the block of t - 1, relayed to everyone.
            self.relay.fill(0.0);
            self.relay_valid.fill(false);
            let (relay, valid, w) = (&mut self.relay, &mut self.relay_valid, self.width);
            self.radio.cp_receive(global_step, |i, m| {
                if let Msg::Action {
                    episode: e,
                    step,
                    action,
                } = m
                    && e == episode
                    && step + 1 == t
                    && action.len() == w
                {
                    relay[i * w..(i + 1) * w].copy_from_slice(&action);
                    valid[i] = true;
                }
            });
            for i in 0..self.agents.len() {
                let m = Msg::Peers {
                    episode,
                    step: t - 1,
                    actions: self.relay.clone(),
                    valid: self.relay_valid.clone(),
                };
                self.radio.send_down(global_step, i, m);
            }
            let agents = &mut self.agents;
            self.radio.uav_receive(global_step, |i, m| {
                if let Msg::Peers {
                    episode: e,
                    step,
                    actions,
                    valid,
                } = m
                    && e == episode
                {
                    let block = agents[i].peers.merge(step, &actions, &valid);
                    agents[i].blocks.push_back((step, block));
                }
            });
        }
        for (i, a) in self.agents.iter_mut().enumerate() {
            let act = a.learner.act(&obs[i], true, &mut a.rng);
            actions[i] = self.head.to_action(&act);
            a.last_action = Some(act);
            self.pending_obs[i].clone_from(&obs[i]);
        }
    }

    fn learn(&mut self, rewards: &[f32], next_obs: &[Vec<f32>], _last: bool) {
        let t = self.t;
        for (i, a) in self.agents.iter_mut().enumerate() {
            a.pending.push_back(Pending {
                step: t,
                obs: std::mem::take(&mut self.pending_obs[i]),
                action: a.last_action.clone().unwrap_or_default(),
                reward: rewards[i],
                next_obs: next_obs[i].clone(),
            });
        }
        // Step s = t - 2 has had both of its blocks' chances (relayed at t - 1 and t).
        let upto = t.checked_sub(2);
        let chunk = self.agents.len().div_ceil(self.threads);
        std::thread::scope(|s| {
            for part in self.agents.chunks_mut(chunk) {
                s.spawn(move || part.iter_mut().for_each(|a| a.learn_upto(upto)));
            }
        });
        self.t += 1;
    }

    fn end_episode(&mut self) -> LearnStats {
        // The last steps never get their next team action: skipped (and counted).
        for a in &mut self.agents {
            a.learn_upto(None);
        }
        let updates: u64 = self.agents.iter().map(|a| a.updates).sum();
        LearnStats {
            critic_loss: if updates == 0 {
                f64::NAN
            } else {
                self.agents.iter().map(|a| a.loss_sum).sum::<f64>() / updates as f64
            },
            delivery_ratio: self.radio.uplink().ratio_since(&self.up0),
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

#[cfg(test)]
mod tests {
    use crate::config::Config;
    use crate::train::{Algo, EpisodeRow, TrainRequest, train};

    #[test]
    fn maac_learns_at_the_papers_training_loss_with_six_uavs() {
        // With the strict rule (every teammate's action in both blocks) a UAV of 6 at p = 0.4
        // would keep about 0.2 % of its steps and never fill a minibatch of 16 in two episodes.
        let mut config = Config::embedded().unwrap();
        config.net.actor_hidden = vec![8];
        config.net.critic_state_hidden = vec![8];
        config.net.critic_action_hidden = vec![8];
        config.net.critic_hidden = vec![8];
        config.net.batch_size = 16;
        let out = std::env::temp_dir().join(format!("hmaac-maac-p04-{}", std::process::id()));
        let request = TrainRequest {
            algo: Algo::Maac,
            agents: 6,
            loss: 0.4,
            shadow: false,
            episodes: 2,
            seed: 5,
            horizon: Some(60),
            out: out.clone(),
            resume: false,
            validation: None,
        };
        train(&config, &request, |_, _, _| {}).unwrap();
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        let last = csv.lines().last().and_then(EpisodeRow::parse).unwrap();
        assert!(
            last.critic_loss.is_finite(),
            "no MAAC update in the second episode: {csv}"
        );
        assert!((0.45..0.75).contains(&last.delivery_ratio), "{csv}");
        std::fs::remove_dir_all(&out).unwrap();
    }
}
