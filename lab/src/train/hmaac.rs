//! `lab train --algo hmaac`: HMAAC trained in-process as in Algorithm 1, over the lossy link
//! ([`Radio`]).
//!
//! Each decision step `t` of an episode (simulated time `t * period`):
//!
//! 1. **Uplink** (sent at `t`): every UAV sends its observation `o_t`, keyed `(episode, t)`,
//!    through its own
//!    [`msg::link::Link`] (the config's link model, `--loss` overriding the loss probability of
//!    both directions; with `--shadow` a UAV whose line of sight to the CP crosses a building
//!    is blocked), together with the coordination gradient `g_i` it computed at the previous
//!    step (one message per direction per UAV per step).
//! 2. **CP** (at `t + 0.4 period`): drains what arrived, keeps the latest observation of every
//!    UAV (stale for silent UAVs, zeros before the first one of the episode: the step
//!    protocol's [`ObservationTable`], [`policy::step_protocol`]), applies every
//!    arrived gradient to the step it belongs to if that step is still cached (recorded by
//!    [`policy::CpLearner::accumulate_gradient`], late ones dropped and counted), then runs
//!    [`policy::CpLearner::decision_step`]: one backward pass per step with arrivals, one Adam
//!    step on the sum, and `a_c = mu_h(o_1..o_N)` for step `(episode, t)`. The groundstation's
//!    coordinator runs the same call, so the lab and the deployed CP learn by one rule.
//! 3. **Downlink** (sent at `t + 0.4 period`, read at `t + 0.8 period`): `a_c,i` to each UAV,
//!    which keeps the newest it received ([`Newest`]; zeros before the first of the episode).
//! 4. Each UAV acts with OU exploration noise on the `a_c` it holds, the world steps, and the
//!    previous step's transition ([`PendingTransition`]) is completed with `a_c'` = the `a_c`
//!    held now and stored
//!    (`done` is always false: the world has no terminal states, the horizon only cuts). With
//!    `n_step = n > 1` the last `n` completed steps make one transition: the discounted sum of
//!    their rewards, bootstrapping from the newest's `o'` and `a_c'` with `gamma^n`.
//! 5. Each UAV whose replay holds a batch runs one update (critic eqs. 6-7, actor eq. 2), then
//!    computes `g_i = dQ_i/da_c` (eq. 5) at `(o_t, a_c)` for the CP step that produced the
//!    `a_c` it holds; it goes up with the next observation. Per-UAV learners update on two
//!    threads (each UAV has its own seeded RNG, so results do not depend on the schedule). A
//!    shared learner (`share_uav_networks`) updates on its own thread while the team computes
//!    its gradients and flies the next step with an acting copy of the actor and critic taken
//!    before those updates (one update round behind: the same bits on one core or two), and
//!    the team's forward and gradient passes run as one batch of N rows.
//!
//! The driver ([`super::train`]) owns the world, the episode loop and the files.

use std::path::Path;

use anyhow::{Context, Result};
use policy::checkpoint::run::{self, AgentNames, AgentNet};
use policy::checkpoint::{self, CheckpointMeta, LoadEntry};
use policy::learner::{CpLearner, DEFAULT_CACHE_WINDOW_STEPS, StepKey, UavLearner};
use policy::replay::{OwnedTransition, Transition};
use policy::step_protocol::{Acted, Newest, ObservationTable, Offer, PendingTransition};
use policy::{NetConfig, Network, OuNoise};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use task::ObservationBuilder;
use task::action::ACTION_DIM;
use world::World;

use super::streams::{BLOCK_A, BLOCK_B, Streams};
use super::{LearnStats, Learners, RunSpec, due_updates};

use crate::config::Config;
use crate::radio::{HmaacTraffic, Radio, UplinkCounts};

/// Each UAV's acting stream (its exploration noise): stream `AGENT_STREAMS + i`.
const AGENT_STREAMS: u64 = BLOCK_A;
/// Each learner's minibatch stream: stream `LEARNER_STREAMS + i`.
const LEARNER_STREAMS: u64 = BLOCK_B;

/// One UAV's side of the run (its learner is [`HmaacLearners::slots`]`[slot_of(i)]`).
#[derive(Debug)]
struct Agent {
    noise: OuNoise,
    rng: ChaCha8Rng,
    /// The episode flown: the held `a_c` counts only in it.
    episode: u64,
    /// The newest `a_c` received ([`Newest`], the step protocol's rule).
    held: Newest<Vec<f32>>,
    /// `a_c` before the first of the episode.
    zeros: Vec<f32>,
    pending_grad: Option<(StepKey, Vec<f32>)>,
    /// The last step's transition, waiting for `a_c'`.
    pending: PendingTransition,
    /// The last completed steps, oldest first: `n_step` of them make one stored transition.
    window: std::collections::VecDeque<OwnedTransition>,
    /// `n_step` and the discount its returns sum with.
    n_step: usize,
    gamma: f32,
}

impl Agent {
    fn new(learner: &UavLearner, rng: ChaCha8Rng, net: &NetConfig) -> Self {
        Self {
            noise: learner.new_noise(),
            rng,
            episode: 0,
            held: Newest::new(),
            zeros: vec![0.0; net.coord_dim],
            pending_grad: None,
            pending: PendingTransition::default(),
            window: std::collections::VecDeque::with_capacity(net.n_step),
            n_step: net.n_step,
            gamma: net.gamma,
        }
    }

    /// Step 3 on the UAV: a received `a_c` replaces the held one if it is newer (the step
    /// protocol's [`Newest`]); with nothing received the UAV keeps the last `a_c` it held.
    fn receive(&mut self, key: StepKey, coord: Vec<f32>) {
        self.held.offer(key, coord);
    }

    /// The `a_c` the UAV acts on: the newest of its episode, zeros before the first.
    fn coord(&self) -> &[f32] {
        self.held.in_episode_or(self.episode, &self.zeros)
    }

    /// The step whose `a_c` the UAV acts on (none before the first of its episode).
    fn held_key(&self) -> Option<StepKey> {
        self.held.in_episode(self.episode).map(|(key, _)| key)
    }

    /// Completes the open transition with the `a_c'` held now; once `n_step` steps are closed,
    /// stores the oldest with the discounted sum of their rewards, bootstrapping from the
    /// newest's `o'` and `a_c'` (the learner discounts that with `gamma^n`).
    fn close(&mut self, learner: &mut UavLearner) {
        self.close_into(&mut |t| learner.store(t));
    }

    /// [`Self::close`] handing the transition to `store` (the shared learner's pipeline keeps
    /// it until the learner is back from its thread).
    fn close_into(&mut self, store: &mut dyn FnMut(&Transition<'_>)) {
        let coord = self.held.in_episode_or(self.episode, &self.zeros);
        let Some(closed) = self.pending.complete(coord) else {
            return;
        };
        self.window.push_back(closed);
        if self.window.len() < self.n_step {
            return;
        }
        let reward = self
            .window
            .iter()
            .rev()
            .fold(0.0f32, |acc, c| c.reward + self.gamma * acc);
        let (first, last) = (&self.window[0], &self.window[self.window.len() - 1]);
        store(&Transition {
            obs: &first.obs,
            action: &first.action,
            coord: &first.coord,
            reward,
            next_obs: &last.next_obs,
            next_coord: &last.next_coord,
            done: false,
        });
        self.window.pop_front();
    }

    /// The coordination gradient at the observation acted on, for the CP step that produced
    /// the held `a_c` (uploaded with the next observation).
    fn compute_gradient(&mut self, learner: &mut UavLearner) {
        self.pending_grad = match (self.held_key(), self.pending.open()) {
            (Some(key), Some(o)) => Some((key, learner.coord_gradient(&o.acted.obs, self.coord()))),
            _ => None,
        };
    }
}

/// HMAAC's learner slot: a UAV's own [`UavLearner`] or the shared one.
type Slot = super::Slot<UavLearner>;

/// The shared learner's pipeline: the updates due at step `t` run on their own thread while
/// the team computes its gradients and flies on with the acting copy (the actor and critic as
/// they were before those updates). At the next step with updates due the learner comes back
/// (join), takes the transitions closed meanwhile, hands its parameters to the acting copy and
/// goes off with the new updates; so the UAVs act one update round behind the learner (with
/// `updates_per_step = 0.0625`, one update every 16th step, which has 16 steps to run), in
/// the same order on any machine (one core runs the updates in place, to the same bits).
#[derive(Debug)]
struct Pipeline {
    acting: UavLearner,
    away: Option<std::thread::JoinHandle<Slot>>,
    /// Transitions closed while the learner is away.
    kept: Vec<OwnedTransition>,
    /// Fractional updates carried over.
    credit: f32,
}

/// Network names in the checkpoint ([`policy::checkpoint::run`]).
/// Loads the actors and `mu_h` of a `lab train` checkpoint or of its deployment export
/// (`lab export`, whose UAVs may share one stored actor) into fresh networks (for `lab eval` and
/// the tests): returns the actors in UAV order and the high-level policy.
pub fn load_policies(
    path: &Path,
    config: &Config,
    agents: usize,
) -> Result<(Vec<policy::Actor>, policy::HighLevelPolicy)> {
    load_policies_for(path, config, agents, agents)
}

/// [`load_policies`] for a team of `team` UAVs from a checkpoint trained with `agents`: the
/// same when they agree; otherwise the checkpoint must hold one actor every UAV shares (a
/// `share_uav_networks` run, whose per-UAV copies are equal, or its deployment export) and the
/// `set` `mu_h`, which serve any N, and every one of the `team` UAVs flies a copy of that actor.
pub fn load_policies_for(
    path: &Path,
    config: &Config,
    agents: usize,
    team: usize,
) -> Result<(Vec<policy::Actor>, policy::HighLevelPolicy)> {
    let net = &config.net;
    let obs_dim = ObservationBuilder::new(&config.task).layout().len();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let manifest = checkpoint::read_manifest(path)
        .with_context(|| format!("reading the checkpoint {}", path.display()))?;
    let refuse = || {
        anyhow::anyhow!(
            "{}: trained for {agents} UAVs; only a checkpoint with one shared actor (a \
             share_uav_networks run or its `lab export`) and the set mu_h ([net] high_level = \
             \"set\") flies another team size",
            path.display()
        )
    };
    if team != agents && net.high_level != policy::high_level::HighLevelVariant::Set {
        return Err(refuse());
    }
    // The stored actor of each UAV; UAVs of an export that share one are loaded once.
    let mut stored: Vec<String> = Vec::new();
    let mut of_uav = Vec::with_capacity(agents);
    for i in 0..agents {
        let name = run::agent_net_in(&manifest, i, AgentNet::Actor)
            .unwrap_or_else(|| run::agent_net_name(i, AgentNet::Actor));
        let k = match stored.iter().position(|n| *n == name) {
            Some(k) => k,
            None => {
                stored.push(name);
                stored.len() - 1
            }
        };
        of_uav.push(k);
    }
    let mut loaded: Vec<policy::Actor> = stored
        .iter()
        .map(|_| net.build_actor(obs_dim, net.coord_dim, ACTION_DIM, &mut rng))
        .collect();
    let mut high = net.build_high_level(obs_dim, team, &mut rng);
    let mut entries: Vec<LoadEntry<'_>> = loaded
        .iter_mut()
        .zip(&stored)
        .map(|(a, n)| LoadEntry {
            name: n,
            network: a as &mut dyn Network,
            optimizer: None,
        })
        .collect();
    entries.push(LoadEntry {
        name: run::HIGH_LEVEL,
        network: &mut high,
        optimizer: None,
    });
    checkpoint::load(
        path,
        &super::checkpoint_meta(super::Algo::Hmaac, config, agents),
        &mut entries,
    )
    .with_context(|| format!("loading the checkpoint {}", path.display()))?;
    let actors = if team == agents {
        of_uav.iter().map(|&k| loaded[k].clone()).collect()
    } else if crate::trained::all_equal(&loaded) {
        vec![loaded[0].clone(); team]
    } else {
        return Err(refuse());
    };
    Ok((actors, high))
}

/// HMAAC's team: one [`UavLearner`] per UAV (the paper) or one shared by all
/// ([`NetConfig::share_uav_networks`]), the CP's [`CpLearner`] and the radio between.
#[derive(Debug)]
pub struct HmaacLearners {
    agents: Vec<Agent>,
    /// N learners, or one when shared (empty while the shared one is on its thread: see
    /// [`Self::home`]).
    slots: Vec<Slot>,
    /// The shared learner's pipeline (`share_uav_networks` with more than one UAV).
    pipeline: Option<Pipeline>,
    cp: CpLearner,
    /// The CP's team map (`coord_context = "team_map"`: the tail of every `a_c`;
    /// `share_team_map`: sent down with it).
    team: Option<task::team_context::CpTeamMap>,
    /// The UAVs' known maps (`share_team_map`).
    known: Option<crate::known::KnownMaps>,
    radio: Radio<HmaacTraffic>,
    /// The CP's latest observation of every UAV ([`ObservationTable`]).
    cp_obs: ObservationTable<Vec<f32>>,
    /// The CP's row for a UAV not heard in this episode.
    cp_zeros: Vec<f32>,
    episode: u64,
    t: u32,
    pending_actions: Vec<Vec<f32>>,
    pending_obs: Vec<Vec<f32>>,
    /// Scratch of the shared learner's batched team passes: every UAV's row.
    team_obs: Vec<f32>,
    team_coord: Vec<f32>,
    up0: UplinkCounts,
    applied0: u64,
    dropped0: u64,
    updates_per_step: f32,
    lr_decay_final: f32,
    head: policy::ActorHead,
    threads: usize,
}

impl HmaacLearners {
    /// Fresh learners for `spec` (streams from `spec.seed` and `spec.first_episode`).
    pub fn new(spec: &RunSpec<'_>) -> Self {
        let net: &NetConfig = &spec.config.net;
        let n = spec.agents;
        let streams = Streams::new(spec.seed, spec.first_episode);
        let learners = if net.share_uav_networks { 1 } else { n };
        // n-step returns bootstrap with gamma^n
        let learner_net = NetConfig {
            gamma: net.gamma.powi(net.n_step as i32),
            ..net.clone()
        };
        let slots: Vec<Slot> = (0..learners)
            .map(|i| {
                let learner = UavLearner::new(
                    &learner_net,
                    spec.obs_dim,
                    ACTION_DIM,
                    &mut streams.learner_init(i),
                );
                Slot::new(learner, streams.episodes(LEARNER_STREAMS, i))
            })
            .collect();
        let pipeline = (learners == 1 && n > 1).then(|| Pipeline {
            // the copy's replay is never read: one batch of room
            acting: UavLearner::new(
                &NetConfig {
                    replay_capacity: net.batch_size,
                    ..learner_net.clone()
                },
                spec.obs_dim,
                ACTION_DIM,
                &mut streams.learner_init(0),
            ),
            away: None,
            kept: Vec::new(),
            credit: 0.0,
        });
        let agents = (0..n)
            .map(|i| {
                Agent::new(
                    &slots[i.min(learners - 1)].learner,
                    streams.episodes(AGENT_STREAMS, i),
                    net,
                )
            })
            .collect();
        let cp = CpLearner::new(
            net,
            spec.obs_dim,
            n,
            DEFAULT_CACHE_WINDOW_STEPS,
            &mut streams.cp_init(),
        );
        Self {
            agents,
            slots,
            pipeline,
            cp,
            team: spec.config.team_map(n),
            known: net
                .share_team_map
                .then(|| crate::known::KnownMaps::new(&spec.config.task.area, n)),
            radio: Radio::new(&spec.link, streams.radio(), n, spec.period, spec.shadow),
            cp_obs: ObservationTable::new(n),
            cp_zeros: vec![0.0; spec.obs_dim],
            episode: 0,
            t: 0,
            pending_actions: vec![Vec::new(); n],
            pending_obs: vec![Vec::new(); n],
            team_obs: Vec::with_capacity(n * spec.obs_dim),
            team_coord: Vec::with_capacity(n * net.coord_dim),
            up0: UplinkCounts::default(),
            applied0: 0,
            dropped0: 0,
            updates_per_step: net.updates_per_step,
            lr_decay_final: net.lr_decay_final,
            head: net.actor_head,
            threads: std::thread::available_parallelism().map_or(1, |p| p.get().min(2)),
        }
    }

    /// Brings the shared learner back from its thread and gives it the transitions closed
    /// meanwhile; a no-op for per-UAV learners.
    fn home(&mut self) {
        let Some(p) = &mut self.pipeline else {
            return;
        };
        if let Some(away) = p.away.take() {
            let slot = away.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
            self.slots.push(slot);
        }
        let learner = &mut self.slots[0].learner;
        for t in p.kept.drain(..) {
            learner.store(&t.as_transition());
        }
    }

    /// The learner UAV `i` acts and learns with.
    fn slot_of(&self, i: usize) -> usize {
        i.min(self.slots.len() - 1)
    }
}

impl Learners for HmaacLearners {
    fn set_progress(&mut self, done: f32) {
        self.home();
        // lr_decay_final: linear from 1 at the first episode to the final fraction at the last
        let scale = 1.0 - (1.0 - self.lr_decay_final) * done.clamp(0.0, 1.0);
        for s in &mut self.slots {
            s.learner.set_lr_scale(scale);
        }
    }

    fn begin_episode(&mut self, episode: u64) {
        self.home();
        self.episode = episode;
        self.t = 0;
        for a in &mut self.agents {
            a.noise.reset();
            a.episode = episode;
            a.held.clear();
            a.pending_grad = None;
            a.pending.cut();
            // an episode's last n - 1 steps have no n-step successor: dropped
            a.window.clear();
        }
        for s in &mut self.slots {
            s.loss_sum = 0.0;
            s.updates = 0;
        }
        self.cp_obs.clear();
        if let Some(team) = &mut self.team {
            team.context_mut().reset();
        }
        if let Some(known) = &mut self.known {
            known.reset();
        }
        self.up0 = self.radio.uplink();
        self.applied0 = self.cp.applied();
        self.dropped0 = self.cp.dropped();
    }

    fn act(
        &mut self,
        global_step: u64,
        world: &World,
        obs: &[Vec<f32>],
        actions: &mut [[f32; ACTION_DIM]],
    ) {
        let episode = self.episode;
        let key = (episode, self.t);
        self.radio.update_shadow(world);
        // 1. Uplink.
        for (i, a) in self.agents.iter_mut().enumerate() {
            let m = HmaacTraffic::Up {
                key,
                obs: obs[i].clone(),
                grad: a.pending_grad.take(),
            };
            self.radio.send_up(global_step, i, m);
        }
        // 2. CP.
        let (cp, cp_obs, team) = (&mut self.cp, &mut self.cp_obs, &mut self.team);
        self.radio.cp_receive(global_step, |i, m| {
            if let HmaacTraffic::Up { key, obs, grad } = m {
                if let Some((key, g)) = grad {
                    cp.accumulate_gradient(key, i, &g);
                }
                // the latest observation of this episode: the step protocol's table
                if cp_obs.offer(i, key, obs).is_some_and(Offer::taken)
                    && let (Some(team), Some(o)) = (team.as_mut(), cp_obs.in_episode(i, episode))
                {
                    team.context_mut().observe(i, o);
                }
            }
        });
        // one Adam step on what arrived, then a_c: the deployed CP's rule too
        let refs: Vec<&[f32]> = (0..self.agents.len())
            .map(|i| self.cp_obs.in_episode_or(i, episode, &self.cp_zeros))
            .collect();
        let mut coords = self.cp.decision_step(key, &refs);
        let mut map = None;
        if let Some(team) = &self.team {
            for (i, c) in coords.iter_mut().enumerate() {
                team.complete(i, c);
            }
            map = team
                .shared_blocks((self.t, episode as u32))
                .map(std::sync::Arc::new);
        }
        // 3. Downlink.
        for (i, coord) in coords.into_iter().enumerate() {
            let map = map.clone();
            self.radio
                .send_down(global_step, i, HmaacTraffic::Down { key, coord, map });
        }
        let (agents, known) = (&mut self.agents, &mut self.known);
        self.radio.uav_receive(global_step, |i, m| {
            if let HmaacTraffic::Down { key, coord, map } = m {
                if key.0 == episode
                    && let (Some(known), Some(map)) = (known.as_mut(), map)
                {
                    known.receive(i, &map);
                }
                agents[i].receive(key, coord);
            }
        });
        // 4. Close the last transition with the a_c held now, act with noise (a shared learner
        // runs the team's forward pass as one batch).
        if let Some(p) = &mut self.pipeline {
            let kept = &mut p.kept;
            self.team_obs.clear();
            self.team_coord.clear();
            for (a, o) in self.agents.iter_mut().zip(obs) {
                a.close_into(&mut |t| kept.push(OwnedTransition::of(t)));
                self.team_obs.extend_from_slice(o);
                self.team_coord.extend_from_slice(a.coord());
            }
            let rows = self
                .agents
                .iter_mut()
                .map(|a| (Some(&mut a.noise), &mut a.rng));
            let acts = p.acting.act_rows(&self.team_obs, &self.team_coord, rows);
            for (i, act) in acts.into_iter().enumerate() {
                actions[i] = self.head.to_action(&act);
                self.pending_actions[i] = act;
            }
        } else {
            let last = self.slots.len() - 1;
            for (i, a) in self.agents.iter_mut().enumerate() {
                let learner = &mut self.slots[i.min(last)].learner;
                a.close(learner);
                let coord = a.held.in_episode_or(a.episode, &a.zeros);
                let act = learner.act_with_noise(&obs[i], coord, Some(&mut a.noise), &mut a.rng);
                actions[i] = self.head.to_action(&act);
                self.pending_actions[i] = act;
            }
        }
        for (p, o) in self.pending_obs.iter_mut().zip(obs) {
            p.clone_from(o);
        }
    }

    fn learn(&mut self, rewards: &[f32], next_obs: &[Vec<f32>], _last: bool) {
        // 4 (end). Open the transition of this step; it closes when a_c' is known.
        for (i, a) in self.agents.iter_mut().enumerate() {
            let acted = Acted {
                obs: std::mem::take(&mut self.pending_obs[i]),
                action: std::mem::take(&mut self.pending_actions[i]),
                coord: a.coord().to_vec(),
            };
            a.pending
                .wait(acted.stepped(rewards[i], next_obs[i].clone()));
        }
        // 5. Learn: each learner its updates (one per UAV on two threads, each with its own
        // RNG so the schedule does not matter; or the shared one), then every UAV's gradient.
        let ups = self.updates_per_step;
        if let Some(p) = self.pipeline.as_mut() {
            let due = due_updates(&mut p.credit, ups);
            if due > 0 {
                self.home();
                let mut slot = self.slots.pop().expect("the shared learner is home");
                let p = self.pipeline.as_mut().expect("checked");
                p.acting.copy_policy_from(&slot.learner);
                if self.threads > 1 {
                    p.away = Some(std::thread::spawn(move || {
                        slot.run(due);
                        slot
                    }));
                } else {
                    slot.run(due);
                    self.slots.push(slot);
                }
            }
            let p = self.pipeline.as_mut().expect("checked");
            // every UAV's g_i in one batched pass, at the observation it acted on
            self.team_obs.clear();
            self.team_coord.clear();
            let mut rows = Vec::with_capacity(self.agents.len());
            for (i, a) in self.agents.iter_mut().enumerate() {
                a.pending_grad = None;
                if let (Some(_), Some(o)) = (a.held_key(), a.pending.open()) {
                    self.team_obs.extend_from_slice(&o.acted.obs);
                    self.team_coord.extend_from_slice(a.coord());
                    rows.push(i);
                }
            }
            let g = p
                .acting
                .coord_gradients(&self.team_obs, &self.team_coord, rows.len());
            let k = self.team_coord.len() / rows.len().max(1);
            for (&i, g) in rows.iter().zip(g.chunks_exact(k.max(1))) {
                let a = &mut self.agents[i];
                a.pending_grad = a.held_key().map(|key| (key, g.to_vec()));
            }
        } else {
            super::pairwise_on_threads(
                &mut self.agents,
                &mut self.slots,
                self.threads,
                |a, slot| {
                    slot.learn(ups);
                    a.compute_gradient(&mut slot.learner);
                },
            );
        }
        self.t += 1;
    }

    fn known_maps(&mut self) -> Option<&mut crate::known::KnownMaps> {
        self.known.as_mut()
    }

    fn end_episode(&mut self) -> LearnStats {
        self.home();
        let last = self.slots.len() - 1;
        for (i, a) in self.agents.iter_mut().enumerate() {
            a.close(&mut self.slots[i.min(last)].learner);
        }
        let updates: u64 = self.slots.iter().map(|s| s.updates).sum();
        LearnStats {
            critic_loss: if updates == 0 {
                f64::NAN
            } else {
                self.slots.iter().map(|s| s.loss_sum).sum::<f64>() / updates as f64
            },
            delivery_ratio: self.radio.uplink().ratio_since(&self.up0),
            grads_applied: self.cp.applied() - self.applied0,
            grads_dropped: self.cp.dropped() - self.dropped0,
        }
    }

    fn save(&self, path: &Path, meta: &CheckpointMeta, episodes: u32) -> Result<()> {
        // the driver saves between episodes, when end_episode has brought the learner home
        anyhow::ensure!(
            self.pipeline.as_ref().is_none_or(|p| p.away.is_none()),
            "the shared learner is still updating on its thread"
        );
        // shared: every UAV gets its own copy of the one learner (what it deploys)
        let uavs: Vec<&UavLearner> = (0..self.agents.len())
            .map(|i| &self.slots[self.slot_of(i)].learner)
            .collect();
        run::save_hmaac_after(path, meta, &uavs, &self.cp, u64::from(episodes))
            .with_context(|| format!("saving the checkpoint {}", path.display()))
    }

    fn load(&mut self, path: &Path, meta: &CheckpointMeta) -> Result<()> {
        self.home();
        // shared: the one learner resumes from UAV 0's copy (all copies are equal)
        let names: Vec<AgentNames> = (0..self.slots.len()).map(AgentNames::new).collect();
        let (slots, cp) = (&mut self.slots, &mut self.cp);
        let mut entries: Vec<LoadEntry<'_>> = slots
            .iter_mut()
            .zip(&names)
            .flat_map(|(s, n)| s.learner.checkpoint_load_entries(n))
            .collect();
        entries.push(cp.load_entry(run::HIGH_LEVEL, true));
        checkpoint::load(path, meta, &mut entries)
            .with_context(|| format!("loading the checkpoint {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net(n_step: usize) -> NetConfig {
        NetConfig {
            actor_hidden: vec![4],
            critic_state_hidden: vec![4],
            critic_action_hidden: vec![4],
            critic_hidden: vec![4],
            coord_dim: 2,
            replay_capacity: 8,
            n_step,
            ..NetConfig::default()
        }
    }

    fn agent_with(net: &NetConfig) -> (Agent, UavLearner) {
        let learner = UavLearner::new(net, 5, ACTION_DIM, &mut super::super::seeded(0, 0));
        (
            Agent::new(&learner, super::super::seeded(0, 1), net),
            learner,
        )
    }

    fn agent() -> (Agent, UavLearner) {
        agent_with(&net(1))
    }

    #[test]
    fn n_step_transitions_sum_the_discounted_rewards_and_bootstrap_from_the_nth_step() {
        let config = net(3);
        let (mut a, mut learner) = agent_with(&config);
        let gamma = config.gamma;
        for t in 0..4u8 {
            let step = u32::from(t);
            let t = f32::from(t);
            let acted = Acted {
                obs: vec![t; 5],
                action: vec![0.0; 3],
                coord: vec![t, t],
            };
            a.pending.wait(acted.stepped(t + 1.0, vec![t + 1.0; 5]));
            a.receive((0, step), vec![t + 1.0, t + 1.0]);
            a.close(&mut learner);
        }
        // steps 0..3 make two 3-step transitions: from step 0 (to o_3) and from step 1 (to o_4)
        assert_eq!(learner.replay().len(), 2);
        let b = learner.replay().sample(16, &mut super::super::seeded(0, 2));
        let scale = config.reward_scale;
        for row in 0..b.size {
            let start = b.obs[row * 5];
            let r = (start + 1.0) + gamma * (start + 2.0) + gamma * gamma * (start + 3.0);
            assert!((b.reward[row] - r * scale).abs() < 1e-6, "{b:?}");
            assert_eq!(b.next_obs[row * 5], start + 3.0, "bootstraps from o_(t+3)");
            assert_eq!(b.next_coord[row * 2], start + 3.0, "with the a_c held then");
            assert_eq!(b.coord[row * 2], start, "acted on a_c_t");
        }
    }

    #[test]
    fn the_learning_rates_fall_linearly_to_the_final_fraction() {
        let mut config = crate::config::Config::embedded().unwrap();
        config.net.lr_decay_final = 0.1;
        let spec = RunSpec {
            config: &config,
            agents: 2,
            obs_dim: 5,
            link: config.link,
            period: std::time::Duration::from_secs(1),
            shadow: false,
            seed: 1,
            first_episode: 0,
        };
        let mut learners = HmaacLearners::new(&spec);
        let lr = |l: &HmaacLearners| {
            let s = &l.slots[0].learner;
            (s.actor_adam().config().lr, s.critic_adam().config().lr)
        };
        let (a0, c0) = (config.net.actor_adam.lr, config.net.critic_adam.lr);
        learners.set_progress(0.0);
        assert_eq!(lr(&learners), (a0, c0));
        learners.set_progress(0.5);
        let (a, c) = lr(&learners);
        assert!((a - 0.55 * a0).abs() < 1e-9 && (c - 0.55 * c0).abs() < 1e-9);
        learners.set_progress(1.0);
        let (a, c) = lr(&learners);
        assert!((a - 0.1 * a0).abs() < 1e-9 && (c - 0.1 * c0).abs() < 1e-9);
    }

    #[test]
    fn a_uav_keeps_the_last_coordination_action_it_received() {
        let (mut a, _) = agent();
        a.episode = 3;
        a.receive((3, 4), vec![0.5, -0.5]);
        assert_eq!((a.held_key(), a.coord()), (Some((3, 4)), &[0.5, -0.5][..]));
        // An older (reordered) copy and one from an earlier episode are ignored.
        a.receive((3, 2), vec![9.0, 9.0]);
        a.receive((2, 9), vec![8.0, 8.0]);
        assert_eq!((a.held_key(), a.coord()), (Some((3, 4)), &[0.5, -0.5][..]));
        a.receive((3, 5), vec![0.1, 0.2]);
        assert_eq!(a.coord(), &[0.1, 0.2]);
        // One of another episode is held, but not acted on in this one.
        a.receive((4, 0), vec![7.0, 7.0]);
        assert_eq!((a.held_key(), a.coord()), (None, &[0.0, 0.0][..]));
    }

    #[test]
    fn a_stored_transition_carries_the_next_held_coordination_action_and_no_terminal() {
        let (mut a, mut learner) = agent();
        a.receive((0, 0), vec![0.25, 0.75]);
        let acted = Acted {
            obs: vec![1.0; 5],
            action: vec![0.0; 3],
            coord: vec![0.25, 0.75],
        };
        a.pending.wait(acted.stepped(2.0, vec![2.0; 5]));
        a.compute_gradient(&mut learner);
        let (key, g) = a.pending_grad.clone().expect("a gradient for the held a_c");
        assert_eq!((key, g.len()), ((0, 0), 2));
        a.receive((0, 1), vec![-1.0, 1.0]);
        a.close(&mut learner);
        assert!(a.pending.open().is_none());
        let b = learner.replay().sample(1, &mut super::super::seeded(0, 2));
        assert_eq!(b.coord, vec![0.25, 0.75]);
        assert_eq!(b.next_coord, vec![-1.0, 1.0]);
        assert_eq!(b.done, vec![0.0], "the horizon is not terminal");
        assert_eq!(
            b.reward,
            vec![2.0 * NetConfig::default().reward_scale],
            "stored scaled"
        );
    }
}
