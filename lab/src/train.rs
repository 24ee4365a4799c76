//! `lab train --algo hmaac`: HMAAC trained in-process as in Algorithm 1, over the lossy link.
//!
//! Each decision step `t` of an episode (simulated time `t * period`):
//!
//! 1. **Uplink** (sent at `t`): every UAV sends its observation `o_t` through its own
//!    [`msg::link::Link`] (the config's link model, `--loss` overriding the loss probability of
//!    both directions; with `--shadow` a UAV whose line of sight to the CP crosses a building
//!    is blocked), together with the coordination gradient `g_i` it computed at the previous
//!    step (one message per direction per UAV per step).
//! 2. **CP** (at `t + 0.4 period`): drains what arrived, keeps the latest observation of every
//!    UAV (stale for silent UAVs, zeros before the first one of the episode), applies every
//!    arrived gradient to the step it belongs to if that step is still cached (summed, one Adam
//!    step per decision step: [`policy::CpLearner::accumulate_gradient`] then
//!    [`policy::CpLearner::step`]; late ones are dropped and counted), and computes
//!    `a_c = mu_h(o_1..o_N)` for step `(episode, t)`.
//! 3. **Downlink** (sent at `t + 0.4 period`, read at `t + 0.8 period`): `a_c,i` to each UAV;
//!    a UAV that receives nothing keeps the last `a_c` it held (zeros before the first).
//! 4. Each UAV acts with OU exploration noise on the `a_c` it holds, the world steps, and the
//!    previous step's transition is completed with `a_c'` = the `a_c` held now and stored
//!    (`done` is always false: the world has no terminal states, the horizon only cuts).
//! 5. Each UAV whose replay holds a batch runs one update (critic eqs. 6-7, actor eq. 2), then
//!    computes `g_i = dQ_i/da_c` (eq. 5) at `(o_t, a_c)` for the CP step that produced the
//!    `a_c` it holds; it goes up with the next observation. The UAV updates run on two threads
//!    (each UAV has its own seeded RNG, so results do not depend on the schedule).
//!
//! Every episode uses a fresh training layout `LayoutSeed::Train(episode)`. Outputs in `--out`:
//! `metrics.csv` (one row per episode), `training.png` (mean reward per agent vs episode) and
//! the checkpoint `checkpoint.json` + weights ([`policy::checkpoint::save`], atomic).
//!
//! # Measured (this 2-core VM, release, paper-default networks, N = 6, p = 0.3, seed 1)
//!
//! `lab train --algo hmaac --agents 6 --loss 0.3 --seed 1 --out DIR`: about 4.5 s per 200-step
//! episode once every UAV updates (77% of the time was Adam before the CP summed its gradients into
//! one step per decision step; 8.6 s per episode then). The default budget, 60 episodes, took 260.6
//! s (4 min 21 s wall). Mean reward per agent (dominated by the -100 collision term), averaged over
//! 10 episodes: episodes 0-9 -8556 (explored 86 cells, 377 collisions), 50-59 -5356 (183 cells, 318
//! collisions); a 120-episode run of the same seed reaches -3063 (201 cells, 178 collisions) over
//! episodes 110-119, still noisy and not yet on a plateau. Uplink delivery 0.70, no CP gradient
//! arrived late (every uplink latency is well inside the 8-step window).

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use msg::link::splitmix64;
use policy::checkpoint::run::{self, AgentNet};
use policy::checkpoint::{self, CheckpointMeta, LoadEntry, SaveEntry};
use policy::learner::{CpLearner, DEFAULT_CACHE_WINDOW_STEPS, StepKey, UavLearner};
use policy::replay::Transition;
use policy::{NetConfig, Network};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sitl::world::{EpisodeSeed, LayoutSeed, World};
use task::action::{ACTION_DIM, VelocitySetpoint};
use task::{ActionScaler, EpisodeMetrics, ObservationBuilder};

use crate::config::Config;
use crate::plot::{Chart, Series, line_chart};
use crate::radio::Radio;

/// Default episode budget of `lab train`: sized to finish in under 5 minutes for 6 UAVs at the
/// default 200-step horizon (release, this 2-core machine; see the measured figures in the
/// module docs).
pub const DEFAULT_EPISODES: u32 = 60;

/// Columns of `metrics.csv`.
pub const METRICS_HEADER: &str = "episode,mean_reward_per_agent,explored_cells,victims_found,\
collisions,uplink_delivery_ratio,cp_gradients_applied,cp_gradients_dropped,mean_critic_loss";

/// The checkpoint manifest's file name inside `--out`.
pub const CHECKPOINT_FILE: &str = run::RUN_MANIFEST;

/// The learning algorithm (only HMAAC so far).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Algo {
    /// Hierarchical MAAC (the paper).
    Hmaac,
}

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainRequest {
    /// Number of UAVs.
    pub agents: usize,
    /// Loss probability of both link directions, overriding the config's.
    pub loss: f64,
    /// Block messages whose line of sight to the CP crosses a building.
    pub shadow: bool,
    /// Episodes to run.
    pub episodes: u32,
    /// Run seed.
    pub seed: u64,
    /// Decision steps per episode (default: the config's horizon).
    pub horizon: Option<u32>,
    /// Output directory.
    pub out: PathBuf,
}

/// One episode's row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRow {
    /// Episode index from 0.
    pub episode: u32,
    /// Mean over UAVs of the episode reward.
    pub mean_reward: f64,
    /// Cells explored by the team.
    pub explored: u32,
    /// Victims found.
    pub victims: u32,
    /// Collisions (UAV-UAV and obstacle).
    pub collisions: u64,
    /// Uplink messages delivered / sent in the episode.
    pub delivery_ratio: f64,
    /// Coordination gradients the CP applied in the episode.
    pub grads_applied: u64,
    /// Coordination gradients that arrived too late for the cache.
    pub grads_dropped: u64,
    /// Mean critic loss over the episode's updates (NaN before the first update).
    pub critic_loss: f64,
}

/// What a training run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Every episode's row.
    pub rows: Vec<EpisodeRow>,
    /// Wall time of the run.
    pub elapsed: Duration,
}

impl TrainSummary {
    /// Mean of `mean_reward` over the first and last `k` episodes.
    pub fn start_end(&self, k: usize) -> (f64, f64) {
        let k = k.clamp(1, self.rows.len().max(1));
        let mean = |rows: &[EpisodeRow]| {
            rows.iter().map(|r| r.mean_reward).sum::<f64>() / rows.len().max(1) as f64
        };
        let n = self.rows.len();
        (
            mean(&self.rows[..k.min(n)]),
            mean(&self.rows[n - k.min(n)..]),
        )
    }
}

#[derive(Debug, Clone)]
enum Msg {
    Up {
        episode: u64,
        obs: Vec<f32>,
        grad: Option<(StepKey, Vec<f32>)>,
    },
    Down {
        key: StepKey,
        coord: Vec<f32>,
    },
}

/// `(o, a, a_c, r, o')` of the last step, waiting for `a_c'`.
#[derive(Debug)]
struct Open {
    obs: Vec<f32>,
    action: Vec<f32>,
    coord: Vec<f32>,
    reward: f32,
    next_obs: Vec<f32>,
}

/// One UAV's side of the run.
#[derive(Debug)]
struct Agent {
    learner: UavLearner,
    rng: ChaCha8Rng,
    held_key: Option<StepKey>,
    held_coord: Vec<f32>,
    pending_grad: Option<(StepKey, Vec<f32>)>,
    open: Option<Open>,
    loss_sum: f64,
    updates: u64,
}

impl Agent {
    /// Step 3 on the UAV: a received `a_c` replaces the held one only if it belongs to this
    /// episode and is newer (a reordered older copy is ignored); with nothing received the
    /// UAV keeps the last `a_c` it held.
    fn receive(&mut self, episode: u64, key: StepKey, coord: Vec<f32>) {
        if key.0 == episode && self.held_key.is_none_or(|h| key > h) {
            self.held_key = Some(key);
            self.held_coord = coord;
        }
    }

    fn close(&mut self) {
        if let Some(o) = self.open.take() {
            self.learner.store(&Transition {
                obs: &o.obs,
                action: &o.action,
                coord: &o.coord,
                reward: o.reward,
                next_obs: &o.next_obs,
                next_coord: &self.held_coord,
                done: false,
            });
        }
    }

    /// Step 5: one update, then the coordination gradient at the observation acted on.
    fn learn(&mut self) {
        if let Some(s) = self.learner.update(&mut self.rng) {
            self.loss_sum += f64::from(s.critic_loss);
            self.updates += 1;
        }
        self.pending_grad = match (self.held_key, &self.open) {
            (Some(key), Some(o)) => {
                Some((key, self.learner.coord_gradient(&o.obs, &self.held_coord)))
            }
            _ => None,
        };
    }
}

fn seeded(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(splitmix64(seed ^ splitmix64(stream)))
}


/// The checkpoint's metadata for `agents` UAVs.
pub fn checkpoint_meta(net: &NetConfig, obs_dim: usize, agents: usize) -> CheckpointMeta {
    run::run_meta(
        "hmaac",
        net,
        u32::from(task::observation::LAYOUT_VERSION),
        obs_dim,
        agents,
        "",
    )
}

/// Network names in the checkpoint ([`policy::checkpoint::run`]).
fn names(agents: usize) -> Vec<[String; 4]> {
    (0..agents)
        .map(|i| AgentNet::ALL.map(|r| run::agent_net_name(i, r)))
        .collect()
}

fn save_checkpoint(
    path: &Path,
    meta: &CheckpointMeta,
    agents: &[Agent],
    cp: &CpLearner,
) -> Result<()> {
    let names = names(agents.len());
    let mut entries = Vec::new();
    for (a, n) in agents.iter().zip(&names) {
        let l = &a.learner;
        entries.push(SaveEntry {
            name: &n[0],
            network: l.actor(),
            optimizer: Some(l.actor_adam()),
        });
        entries.push(SaveEntry {
            name: &n[1],
            network: l.critic(),
            optimizer: Some(l.critic_adam()),
        });
        entries.push(SaveEntry {
            name: &n[2],
            network: l.target_actor(),
            optimizer: None,
        });
        entries.push(SaveEntry {
            name: &n[3],
            network: l.target_critic(),
            optimizer: None,
        });
    }
    entries.push(SaveEntry {
        name: run::HIGH_LEVEL,
        network: cp.policy(),
        optimizer: Some(cp.adam()),
    });
    checkpoint::save(path, meta, &entries)
        .with_context(|| format!("saving the checkpoint {}", path.display()))
}

/// Loads the actors and `mu_h` of a `lab train` checkpoint into fresh networks (for `lab eval`
/// and the tests): returns the actors in UAV order and the high-level policy.
pub fn load_policies(
    path: &Path,
    config: &Config,
    agents: usize,
) -> Result<(Vec<policy::Actor>, policy::HighLevelPolicy)> {
    let net = config.net.clone();
    let obs_dim = ObservationBuilder::new(&config.task).layout().len();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut actors: Vec<policy::Actor> = (0..agents)
        .map(|_| net.build_actor(obs_dim, net.coord_dim, ACTION_DIM, &mut rng))
        .collect();
    let mut high = net.build_high_level(obs_dim, agents, &mut rng);
    let names = names(agents);
    let mut entries: Vec<LoadEntry<'_>> = actors
        .iter_mut()
        .zip(&names)
        .map(|(a, n)| LoadEntry {
            name: &n[0],
            network: a as &mut dyn Network,
            optimizer: None,
        })
        .collect();
    entries.push(LoadEntry {
        name: run::HIGH_LEVEL,
        network: &mut high,
        optimizer: None,
    });
    checkpoint::load(path, &checkpoint_meta(&net, obs_dim, agents), &mut entries)
        .with_context(|| format!("loading the checkpoint {}", path.display()))?;
    Ok((actors, high))
}

/// Runs HMAAC training as described in the module docs; `progress` receives one line per 10
/// episodes (and the last).
pub fn train(
    config: &Config,
    request: &TrainRequest,
    mut progress: impl FnMut(&str),
) -> Result<TrainSummary> {
    let n = request.agents;
    if !(1..=msg::ids::MAX_VEHICLES).contains(&n) {
        bail!("--agents must be in 1..={}", msg::ids::MAX_VEHICLES);
    }
    if request.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let started = Instant::now();
    let mut task = config.task;
    if let Some(h) = request.horizon {
        task.episode.horizon_steps = h;
    }
    let mut link_config = config.link;
    link_config.uplink.loss_probability = request.loss;
    link_config.downlink.loss_probability = request.loss;
    let period = task.episode.decision_period;
    let builder = ObservationBuilder::new(&task);
    let obs_dim = builder.layout().len();
    let scaler = ActionScaler::new(&task.action);
    let net = config.net.clone();
    let k = net.coord_dim;
    let seed = request.seed;

    let mut agents: Vec<Agent> = (0..n)
        .map(|i| {
            let mut init = seeded(seed, 1000 + i as u64);
            Agent {
                learner: UavLearner::new(&net, obs_dim, ACTION_DIM, &mut init),
                rng: seeded(seed, 2000 + i as u64),
                held_key: None,
                held_coord: vec![0.0; k],
                pending_grad: None,
                open: None,
                loss_sum: 0.0,
                updates: 0,
            }
        })
        .collect();
    let mut cp = CpLearner::new(
        &net,
        obs_dim,
        n,
        DEFAULT_CACHE_WINDOW_STEPS,
        &mut seeded(seed, 1),
    );
    let mut radio: Radio<Msg> = Radio::new(&link_config, seed, n, period, request.shadow);

    fs::create_dir_all(&request.out)
        .with_context(|| format!("creating {}", request.out.display()))?;
    let csv_path = request.out.join("metrics.csv");
    let mut csv = format!("{METRICS_HEADER}\n");

    let noise_seed = |ep: u64| splitmix64(seed ^ 0x5eed ^ ep);
    let mut world = World::new(
        &config.world,
        &task,
        n,
        EpisodeSeed::new(LayoutSeed::Train(0), noise_seed(0)),
    )
    .context("building the training world")?;
    let mut obs = vec![vec![0.0f32; obs_dim]; n];
    let mut cp_obs = vec![vec![0.0f32; obs_dim]; n];
    let mut setpoints = vec![VelocitySetpoint::HOLD; n];
    let mut global_step: u64 = 0;
    let mut rows = Vec::with_capacity(request.episodes as usize);
    let threads = std::thread::available_parallelism().map_or(1, |p| p.get().min(2));
    let chunk = n.div_ceil(threads);

    for ep in 0..request.episodes {
        let episode = u64::from(ep);
        world
            .reset(EpisodeSeed::new(
                LayoutSeed::Train(episode),
                noise_seed(episode),
            ))
            .with_context(|| format!("resetting the world for episode {ep}"))?;
        for a in &mut agents {
            a.learner.reset_noise();
            a.held_key = None;
            a.held_coord.fill(0.0);
            a.pending_grad = None;
            a.open = None;
            a.loss_sum = 0.0;
            a.updates = 0;
        }
        cp_obs.iter_mut().for_each(|o| o.fill(0.0));
        let (applied0, dropped0) = (cp.applied(), cp.dropped());
        let up0 = radio.uplink();
        let mut metrics = EpisodeMetrics::new(n, task.episode.horizon_steps);
        for (i, o) in obs.iter_mut().enumerate() {
            let input = world.observation_input(i).expect("vehicle index in range");
            builder
                .write(&input, o)
                .expect("buffer sized to the layout");
        }
        let mut t: u32 = 0;
        while !world.is_done() {
            radio.update_shadow(&world);
            // 1. Uplink.
            for (i, a) in agents.iter_mut().enumerate() {
                let m = Msg::Up {
                    episode,
                    obs: obs[i].clone(),
                    grad: a.pending_grad.take(),
                };
                radio.send_up(global_step, i, m);
            }
            // 2. CP.
            radio.cp_receive(global_step, |i, m| {
                if let Msg::Up {
                    episode: e,
                    obs: o,
                    grad,
                } = m
                {
                    if let Some((key, g)) = grad {
                        cp.accumulate_gradient(key, i, &g);
                    }
                    if e == episode {
                        cp_obs[i] = o;
                    }
                }
            });
            cp.step();
            let key = (episode, t);
            let refs: Vec<&[f32]> = cp_obs.iter().map(Vec::as_slice).collect();
            let coords = cp.coordinate(key, &refs);
            // 3. Downlink.
            for (i, coord) in coords.into_iter().enumerate() {
                radio.send_down(global_step, i, Msg::Down { key, coord });
            }
            radio.uav_receive(global_step, |i, m| {
                if let Msg::Down { key, coord } = m {
                    agents[i].receive(episode, key, coord);
                }
            });
            // 4. Act, step, store.
            let mut actions = Vec::with_capacity(n);
            for (i, a) in agents.iter_mut().enumerate() {
                a.close();
                let act = a.learner.act(&obs[i], &a.held_coord, true, &mut a.rng);
                let arr = [act[0], act[1], act[2]];
                setpoints[i] = scaler.scale(arr, world.vehicles()[i].heading_rad).setpoint;
                actions.push(act);
            }
            let outcome = world.step(&setpoints).context("stepping the world")?;
            metrics.record_step(&outcome.team, &outcome.uavs);
            let rewards: Vec<f32> = outcome.uavs.iter().map(|u| u.reward()).collect();
            for (i, (a, act)) in agents.iter_mut().zip(actions).enumerate() {
                let mut next = vec![0.0f32; obs_dim];
                let input = world.observation_input(i).expect("vehicle index in range");
                builder
                    .write(&input, &mut next)
                    .expect("buffer sized to the layout");
                let o = std::mem::replace(&mut obs[i], next.clone());
                a.open = Some(Open {
                    obs: o,
                    action: act,
                    coord: a.held_coord.clone(),
                    reward: rewards[i],
                    next_obs: next,
                });
            }
            // 5. Learn (two threads).
            std::thread::scope(|s| {
                for part in agents.chunks_mut(chunk) {
                    s.spawn(move || part.iter_mut().for_each(Agent::learn));
                }
            });
            t += 1;
            global_step += 1;
        }
        for a in &mut agents {
            a.close();
        }
        let updates: u64 = agents.iter().map(|a| a.updates).sum();
        let row = EpisodeRow {
            episode: ep,
            mean_reward: metrics.mean_reward_per_uav(),
            explored: metrics.cells_explored,
            victims: metrics.victims_found,
            collisions: metrics.collisions_uav + metrics.collisions_obstacle,
            delivery_ratio: radio.uplink().ratio_since(&up0),
            grads_applied: cp.applied() - applied0,
            grads_dropped: cp.dropped() - dropped0,
            critic_loss: if updates == 0 {
                f64::NAN
            } else {
                agents.iter().map(|a| a.loss_sum).sum::<f64>() / updates as f64
            },
        };
        writeln!(
            csv,
            "{},{:.4},{},{},{},{:.4},{},{},{:.6}",
            row.episode,
            row.mean_reward,
            row.explored,
            row.victims,
            row.collisions,
            row.delivery_ratio,
            row.grads_applied,
            row.grads_dropped,
            row.critic_loss
        )
        .expect("writing to a String");
        fs::write(&csv_path, &csv).with_context(|| format!("writing {}", csv_path.display()))?;
        rows.push(row);
        if (ep + 1) % 10 == 0 || ep + 1 == request.episodes {
            progress(&format!(
                "episode {}/{}: mean reward per agent {:.2}, explored {}, victims {}, \
                 collisions {}, uplink delivery {:.2}, {:.1} s",
                ep + 1,
                request.episodes,
                row.mean_reward,
                row.explored,
                row.victims,
                row.collisions,
                row.delivery_ratio,
                started.elapsed().as_secs_f64()
            ));
        }
    }

    let title = format!(
        "HMAAC training, {n} UAVs, loss {}{}, seed {seed}",
        request.loss,
        if request.shadow { ", shadow zones" } else { "" }
    );
    let series = Series {
        name: "mean reward per agent".to_owned(),
        points: rows
            .iter()
            .map(|r| (f64::from(r.episode), r.mean_reward))
            .collect(),
        band: None,
    };
    let png = request.out.join("training.png");
    line_chart(
        &png,
        &Chart {
            title: &title,
            x_label: "episode",
            y_label: "mean reward per agent",
        },
        &[series],
    )
    .with_context(|| format!("drawing {}", png.display()))?;
    let meta = checkpoint_meta(&net, obs_dim, n);
    save_checkpoint(&request.out.join(CHECKPOINT_FILE), &meta, &agents, &cp)?;
    Ok(TrainSummary {
        rows,
        elapsed: started.elapsed(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent() -> Agent {
        let mut net = NetConfig::default();
        net.actor_hidden = vec![4];
        net.critic_state_hidden = vec![4];
        net.critic_action_hidden = vec![4];
        net.critic_hidden = vec![4];
        net.coord_dim = 2;
        net.replay_capacity = 8;
        Agent {
            learner: UavLearner::new(&net, 5, ACTION_DIM, &mut seeded(0, 0)),
            rng: seeded(0, 1),
            held_key: None,
            held_coord: vec![0.0; 2],
            pending_grad: None,
            open: None,
            loss_sum: 0.0,
            updates: 0,
        }
    }

    #[test]
    fn a_uav_keeps_the_last_coordination_action_it_received() {
        let mut a = agent();
        a.receive(3, (3, 4), vec![0.5, -0.5]);
        assert_eq!(
            (a.held_key, a.held_coord.clone()),
            (Some((3, 4)), vec![0.5, -0.5])
        );
        // An older (reordered) copy and one from another episode are ignored.
        a.receive(3, (3, 2), vec![9.0, 9.0]);
        a.receive(3, (2, 9), vec![8.0, 8.0]);
        assert_eq!(
            (a.held_key, a.held_coord.clone()),
            (Some((3, 4)), vec![0.5, -0.5])
        );
        a.receive(3, (3, 5), vec![0.1, 0.2]);
        assert_eq!(a.held_coord, vec![0.1, 0.2]);
    }

    #[test]
    fn a_stored_transition_carries_the_next_held_coordination_action_and_no_terminal() {
        let mut a = agent();
        a.held_key = Some((0, 0));
        a.held_coord = vec![0.25, 0.75];
        a.open = Some(Open {
            obs: vec![1.0; 5],
            action: vec![0.0; 3],
            coord: vec![0.25, 0.75],
            reward: 2.0,
            next_obs: vec![2.0; 5],
        });
        a.learn();
        let (key, g) = a.pending_grad.clone().expect("a gradient for the held a_c");
        assert_eq!((key, g.len()), ((0, 0), 2));
        a.receive(0, (0, 1), vec![-1.0, 1.0]);
        a.close();
        assert!(a.open.is_none());
        let b = a.learner.replay().sample(1, &mut seeded(0, 2));
        assert_eq!(b.coord, vec![0.25, 0.75]);
        assert_eq!(b.next_coord, vec![-1.0, 1.0]);
        assert_eq!(b.done, vec![0.0], "the horizon is not terminal");
        assert_eq!(b.reward, vec![2.0]);
    }
}
