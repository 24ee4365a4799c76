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
use policy::OuNoise;
use policy::checkpoint::CheckpointMeta;
use policy::learner::{MaacLearner, MaacTransition, PeerActions, own_block_first};
use rand_chacha::ChaCha8Rng;
use task::action::ACTION_DIM;
use world::World;

use super::streams::{BLOCK_A, BLOCK_B, Streams};
use super::{LearnStats, Learners, RunSpec};
use crate::radio::{MaacTraffic, Radio, UplinkCounts};

/// Each learner's stream (its minibatches; per-UAV learners also act from it):
/// stream `LEARNER_STREAMS + i`.
const LEARNER_STREAMS: u64 = BLOCK_A;
/// Each UAV's own acting stream when the UAVs share one learner: stream `AGENT_STREAMS + i`.
const AGENT_STREAMS: u64 = BLOCK_B;

/// A step waiting for the team's actions.
#[derive(Debug)]
struct Pending {
    step: u32,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: f32,
    next_obs: Vec<f32>,
}

/// MAAC's learner slot: UAV `i`'s own [`MaacLearner`] (the paper) or the one every UAV feeds
/// (`share_uav_networks`); its RNG also draws a UAV's own learner's actions.
type Slot = super::Slot<MaacLearner>;

/// One UAV's side of the exchange: what it received, what waits for the team's actions.
#[derive(Debug)]
struct Agent {
    /// The UAV's index in the team.
    uav: usize,
    /// Width of one UAV's action block.
    width: usize,
    /// With a shared learner, the UAV's own exploration noise and acting draws.
    own: Option<(OuNoise, ChaCha8Rng)>,
    /// The team's latest actions received.
    peers: PeerActions,
    /// Team actions received this episode, by step (`None`: not every teammate heard from yet).
    blocks: VecDeque<(u32, Option<Vec<f32>>)>,
    pending: VecDeque<Pending>,
    last_action: Option<Vec<f32>>,
    /// The team actions of the transition being handed over, own block first (shared).
    rotated: (Vec<f32>, Vec<f32>),
}

impl Agent {
    fn block(&self, step: u32) -> Option<&[f32]> {
        self.blocks
            .iter()
            .find(|(s, _)| *s == step)
            .and_then(|(_, b)| b.as_deref())
    }

    /// Hands every pending step `s <= upto` to `slot` (a step without both blocks is skipped,
    /// counted by the learner). A UAV's own learner (`per_stored` = `Some(updates_per_step)`)
    /// then takes its updates due for each stored step; a shared learner gets the team action
    /// rotated so that this UAV's block comes first ([`own_block_first`]) and takes its updates
    /// per team step ([`MaacLearners::learn`]).
    fn hand_over(&mut self, slot: &mut Slot, upto: Option<u32>, per_stored: Option<f32>) {
        let (uav, width) = (self.uav, self.width);
        while let Some(p) = self.pending.front() {
            if upto.is_none_or(|u| p.step > u) {
                break;
            }
            let p = self.pending.pop_front().expect("front exists");
            let mut joint = self.block(p.step).map(<[f32]>::to_vec);
            let mut next = self.block(p.step + 1).map(<[f32]>::to_vec);
            if per_stored.is_none() {
                let (j, n) = &mut self.rotated;
                for (block, out) in [(&mut joint, j), (&mut next, n)] {
                    if let Some(b) = block {
                        own_block_first(b, uav, width, out);
                        b.clone_from(out);
                    }
                }
            }
            let t = MaacTransition {
                obs: &p.obs,
                action: &p.action,
                joint: joint.as_deref(),
                reward: p.reward,
                next_obs: &p.next_obs,
                next_joint: next.as_deref(),
                done: false,
            };
            if slot.learner.store(&t)
                && let Some(ups) = per_stored
            {
                let due = super::due_updates(&mut slot.credit, ups);
                slot.run(due);
            }
        }
        if let Some(u) = upto {
            self.blocks.retain(|(s, _)| *s + 1 > u);
        }
    }
}

/// MAAC's team: one [`MaacLearner`] per UAV (the paper) or one shared by all
/// (`share_uav_networks`: built for UAV 0, fed every UAV's rows with its own block first), and
/// the relay over the radio.
///
/// Updates: a UAV's own learner takes `updates_per_step` updates per transition it stores (the
/// paper's one per step at 1; a skipped step has none); the shared learner `updates_per_step`
/// per team step, as HMAAC's. Per-UAV learners update on two threads (each has its own seeded
/// RNG, so results do not depend on the schedule).
#[derive(Debug)]
pub struct MaacLearners {
    agents: Vec<Agent>,
    /// N learners, or one when shared.
    slots: Vec<Slot>,
    shared: bool,
    updates_per_step: f32,
    radio: Radio<MaacTraffic>,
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
        let net = &spec.config.net;
        let streams = Streams::new(spec.seed, spec.first_episode);
        let head = net.actor_head;
        let width = head.output_dim(ACTION_DIM);
        let shared = net.share_uav_networks && n > 1;
        let slots: Vec<Slot> = (0..if shared { 1 } else { n })
            .map(|i| {
                let learner = MaacLearner::new(
                    net,
                    spec.obs_dim,
                    ACTION_DIM,
                    n,
                    i,
                    &mut streams.learner_init(i),
                );
                Slot::new(learner, streams.episodes(LEARNER_STREAMS, i))
            })
            .collect();
        let agents = (0..n)
            .map(|i| Agent {
                uav: i,
                width,
                own: shared.then(|| {
                    (
                        slots[0].learner.new_noise(),
                        streams.episodes(AGENT_STREAMS, i),
                    )
                }),
                peers: PeerActions::new(n, width, i),
                blocks: VecDeque::new(),
                pending: VecDeque::new(),
                last_action: None,
                rotated: (Vec::new(), Vec::new()),
            })
            .collect();
        Self {
            agents,
            slots,
            shared,
            updates_per_step: net.updates_per_step,
            radio: Radio::new(&spec.link, streams.radio(), n, spec.period, spec.shadow),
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
        self.slots.iter().map(|s| s.learner.skipped()).sum()
    }

    /// Hands the steps up to `upto` of every UAV to its learner (and a UAV's own learner takes
    /// its updates for them).
    fn hand_over(&mut self, upto: Option<u32>) {
        if self.shared {
            let slot = &mut self.slots[0];
            for a in &mut self.agents {
                a.hand_over(slot, upto, None);
            }
            return;
        }
        let ups = Some(self.updates_per_step);
        super::pairwise_on_threads(
            &mut self.agents,
            &mut self.slots,
            self.threads,
            |a, slot| {
                a.hand_over(slot, upto, ups);
            },
        );
    }
}

impl Learners for MaacLearners {
    fn begin_episode(&mut self, episode: u64) {
        self.episode = episode;
        self.t = 0;
        for s in &mut self.slots {
            s.learner.reset_noise();
            s.loss_sum = 0.0;
            s.updates = 0;
        }
        for a in &mut self.agents {
            if let Some((noise, _)) = &mut a.own {
                noise.reset();
            }
            a.peers.reset();
            a.blocks.clear();
            a.pending.clear();
            a.last_action = None;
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
                    let m = MaacTraffic::Action {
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
                if let MaacTraffic::Action {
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
                let m = MaacTraffic::Peers {
                    episode,
                    step: t - 1,
                    actions: self.relay.clone(),
                    valid: self.relay_valid.clone(),
                };
                self.radio.send_down(global_step, i, m);
            }
            let agents = &mut self.agents;
            self.radio.uav_receive(global_step, |i, m| {
                if let MaacTraffic::Peers {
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
            let act = match &mut a.own {
                Some((noise, rng)) => {
                    self.slots[0]
                        .learner
                        .act_with_noise(&obs[i], Some(noise), rng)
                }
                None => {
                    let slot = &mut self.slots[i];
                    slot.learner.act(&obs[i], true, &mut slot.rng)
                }
            };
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
        self.hand_over(t.checked_sub(2));
        if self.shared {
            let slot = &mut self.slots[0];
            let due = super::due_updates(&mut slot.credit, self.updates_per_step);
            slot.run(due);
        }
        self.t += 1;
    }

    fn end_episode(&mut self) -> LearnStats {
        // The last steps never get their next team action: skipped (and counted).
        self.hand_over(None);
        let updates: u64 = self.slots.iter().map(|s| s.updates).sum();
        LearnStats {
            critic_loss: if updates == 0 {
                f64::NAN
            } else {
                self.slots.iter().map(|s| s.loss_sum).sum::<f64>() / updates as f64
            },
            delivery_ratio: self.radio.uplink().ratio_since(&self.up0),
            grads_applied: 0,
            grads_dropped: 0,
        }
    }

    fn save(&self, path: &Path, meta: &CheckpointMeta, episodes: u32) -> Result<()> {
        // shared: every UAV gets its own copy of the one learner (what it flies)
        let n = self.agents.len();
        let learners = (0..n).map(|i| &self.slots[if self.shared { 0 } else { i }].learner);
        super::save_team(path, meta, episodes, learners)
    }

    fn load(&mut self, path: &Path, meta: &CheckpointMeta) -> Result<()> {
        // shared: the one learner resumes from UAV 0's copy (all copies are equal)
        super::load_team(path, meta, self.slots.iter_mut().map(|s| &mut s.learner))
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

    #[test]
    fn a_shared_maac_learner_learns_from_every_uav_and_each_uav_flies_a_copy() {
        let (shared, csv) = crate::train::tests::three_uav_actors(Algo::Maac, true);
        let last = csv.lines().last().and_then(EpisodeRow::parse).unwrap();
        assert!(last.critic_loss.is_finite(), "no shared update: {csv}");
        assert_eq!(shared[0], shared[1], "one learner, one actor for all");
        assert_eq!(shared[1], shared[2]);
        let (own, _) = crate::train::tests::three_uav_actors(Algo::Maac, false);
        assert_ne!(own[0], own[1], "the paper's learners are the UAVs' own");
        assert_ne!(own[0], shared[0]);
    }
}
