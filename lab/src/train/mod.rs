//! `lab train --algo hmaac|maac|reinforce`: the learners trained in-process on the training
//! layouts (`LayoutSeed::Train(episode)`), with unreliable communication as in the paper.
//!
//! One driver ([`train`]) owns what every algorithm shares: the world, the observations (one
//! [`ObservationBuilder`] for all), the action scaling, the episode metrics, `metrics.csv`,
//! `training.png`, the periodic atomic checkpoint, `--resume` and the progress bar. Each
//! algorithm is a [`Learners`] value that chooses the team's actions each step and learns from
//! the rewards and next observations:
//!
//! - [`hmaac`]: Algorithm 1 (UAV learners, the CP's `mu_h`, gradients over the [`crate::radio::Radio`]);
//! - [`maac`]: MAAC, actions exchanged through the CP relay over the same radio;
//! - [`reinforce`]: decentralised REINFORCE, no communication.
//!
//! # Outputs in `--out`
//!
//! `metrics.csv` (one row per episode, [`METRICS_HEADER`]), `training.png` (mean reward per
//! agent vs episode, with the validations), the newest snapshot `last/` [`CHECKPOINT_FILE`] +
//! weights, written atomically every [`CHECKPOINT_EVERY`] episodes and at the end, and the run's
//! policy [`CHECKPOINT_FILE`] + weights: the snapshot that flew best on the validation layouts
//! ([`validate`]: `validation.csv` holds every validation), or the newest snapshot when
//! validation is off (`--validate-every 0`).
//!
//! # Resume
//!
//! `--resume` reads the newest snapshot (weights and Adam state; `last/`, or the top checkpoint
//! of a directory written before `last/` existed), `metrics.csv` and `validation.csv` in `--out` and
//! runs the episodes still missing up to `--episodes`. It continues from the snapshot's own
//! episode count (recorded in its manifest, [`policy::Manifest::episodes`]): the rows of
//! `metrics.csv` after it, trained between the last snapshot and a kill, are dropped and those
//! episodes trained again, so a kill loses at most the [`CHECKPOINT_EVERY`] episodes since the
//! last snapshot and never leaves rows without their training. A run killed before its first
//! snapshot starts over. Replay buffers, exploration noise and RNG
//! streams are not saved: the resumed learners start with empty buffers and streams derived
//! from `(seed, first episode)`, so a resumed run is a faithful continuation but not bit-for-bit
//! the uninterrupted one.

pub mod hmaac;
pub mod maac;
pub mod reinforce;
pub mod validate;

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use msg::link::{LinkConfig, splitmix64};
use policy::checkpoint::run::AgentNames;
use policy::checkpoint::{CheckpointMeta, LoadEntry, SaveEntry};
use policy::config::ShapingMap;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use task::action::{ACTION_DIM, VelocitySetpoint};
use task::{ActionScaler, EpisodeMetrics, ObservationBuilder};
use world::{EpisodeSeed, LayoutSeed, World};

use crate::config::Config;
use crate::plot::{Chart, Series, line_chart};

pub use hmaac::{load_policies, load_policies_for};

/// Default episode budget of `lab train`, the same for every learner (480 000 team steps at
/// the default horizon; HMAAC's and MAAC's shared learner takes 30 000 updates at
/// `updates_per_step = 0.0625`, REINFORCE's one policy step per episode). Its measured time
/// is in docs/learning.md.
pub const DEFAULT_EPISODES: u32 = 2400;

impl Algo {
    /// `lab train`'s episode budget for this learner when `--episodes` is not given: the same
    /// for every learner, so the baselines get HMAAC's data.
    pub fn default_episodes(self) -> u32 {
        DEFAULT_EPISODES
    }
}

/// Episodes between two checkpoints.
pub const CHECKPOINT_EVERY: u32 = 10;

/// Columns of `metrics.csv`.
pub const METRICS_HEADER: &str = "episode,mean_reward_per_agent,explored_cells,victims_found,\
collisions,uplink_delivery_ratio,cp_gradients_applied,cp_gradients_dropped,mean_critic_loss";

/// The checkpoint manifest's file name inside `--out`.
pub const CHECKPOINT_FILE: &str = policy::checkpoint::run::RUN_MANIFEST;

/// The learning algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Algo {
    /// Hierarchical MAAC (the paper): UAV actor-critics coordinated by the CP's `mu_h`.
    Hmaac,
    /// MAAC (Aerial-DeepSearch style): critics over every UAV's action, exchanged over the link.
    Maac,
    /// Decentralised REINFORCE with a value baseline; no communication.
    Reinforce,
}

impl Algo {
    /// The name in checkpoints and reports.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Hmaac => "hmaac",
            Algo::Maac => "maac",
            Algo::Reinforce => "reinforce",
        }
    }
}

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainRequest {
    /// The learner.
    pub algo: Algo,
    /// Number of UAVs.
    pub agents: usize,
    /// Loss probability of both link directions, overriding the config's.
    pub loss: f64,
    /// Block messages whose line of sight to the CP crosses a building.
    pub shadow: bool,
    /// Episodes of the whole run (with `resume`, the run continues up to this many).
    pub episodes: u32,
    /// Run seed.
    pub seed: u64,
    /// Decision steps per episode (default: the config's horizon).
    pub horizon: Option<u32>,
    /// Output directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoint and metrics.
    pub resume: bool,
    /// Keep the snapshot that flies best on the validation layouts (`None`: keep the last).
    pub validation: Option<validate::Validation>,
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
    /// Uplink messages delivered / sent in the episode (NaN: the method sends nothing).
    pub delivery_ratio: f64,
    /// Coordination gradients the CP applied in the episode (HMAAC).
    pub grads_applied: u64,
    /// Coordination gradients that arrived too late for the cache (HMAAC).
    pub grads_dropped: u64,
    /// Mean critic loss over the episode's updates (NaN before the first update).
    pub critic_loss: f64,
}

impl EpisodeRow {
    fn csv(&self) -> String {
        format!(
            "{},{:.4},{},{},{},{:.4},{},{},{:.6}",
            self.episode,
            self.mean_reward,
            self.explored,
            self.victims,
            self.collisions,
            self.delivery_ratio,
            self.grads_applied,
            self.grads_dropped,
            self.critic_loss
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != METRICS_HEADER.split(',').count() {
            return None;
        }
        Some(Self {
            episode: f[0].parse().ok()?,
            mean_reward: f[1].parse().ok()?,
            explored: f[2].parse().ok()?,
            victims: f[3].parse().ok()?,
            collisions: f[4].parse().ok()?,
            delivery_ratio: f[5].parse().ok()?,
            grads_applied: f[6].parse().ok()?,
            grads_dropped: f[7].parse().ok()?,
            critic_loss: f[8].parse().ok()?,
        })
    }
}

/// What a training run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Every episode's row (with `resume`, the earlier ones too).
    pub rows: Vec<EpisodeRow>,
    /// Episodes run by this call.
    pub ran: u32,
    /// Wall time of this call.
    pub elapsed: Duration,
    /// The validation of the snapshot kept as the run's policy (`None`: validation off, the
    /// policy is the last snapshot).
    pub kept: Option<validate::ValidationRow>,
}

impl TrainSummary {
    /// Mean of `mean_reward` over the first and last `k` episodes.
    pub fn start_end(&self, k: usize) -> (f64, f64) {
        let n = self.rows.len();
        let k = k.clamp(1, n.max(1)).min(n);
        let mean = |rows: &[EpisodeRow]| {
            rows.iter().map(|r| r.mean_reward).sum::<f64>() / rows.len().max(1) as f64
        };
        (mean(&self.rows[..k]), mean(&self.rows[n - k..]))
    }
}

/// What a learner reports at the end of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LearnStats {
    /// Mean critic (or value) loss of the episode's updates, NaN without updates.
    pub critic_loss: f64,
    /// Uplink delivered / sent over the episode, NaN without a link.
    pub delivery_ratio: f64,
    /// CP gradients applied (HMAAC).
    pub grads_applied: u64,
    /// CP gradients dropped as late (HMAAC).
    pub grads_dropped: u64,
}

/// The shared facts of a run every [`Learners`] is built from.
#[derive(Debug, Clone)]
pub struct RunSpec<'a> {
    /// The lab config (its `net` sizes the networks).
    pub config: &'a Config,
    /// UAVs.
    pub agents: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// The link model with the run's loss.
    pub link: LinkConfig,
    /// Shadow zones on.
    pub shadow: bool,
    /// Run seed.
    pub seed: u64,
    /// Simulated time of a decision step.
    pub period: Duration,
    /// Episode the learners start at (non-zero when resuming): streams are derived from it.
    pub first_episode: u32,
}

/// One algorithm's team of learners, driven step by step by [`train`].
pub trait Learners {
    /// Called before each episode's first step.
    fn begin_episode(&mut self, episode: u64);
    /// Called before [`Self::begin_episode`] with the fraction of the run's episodes done
    /// (episode / (episodes - 1), 0 at the first, 1 at the last): for learning-rate schedules.
    fn set_progress(&mut self, _done: f32) {}
    /// Chooses every UAV's action (with exploration) for decision step `t` of the episode
    /// (`global_step` counts over the run) from the observations `obs`; writes `actions[i]`.
    fn act(
        &mut self,
        global_step: u64,
        world: &World,
        obs: &[Vec<f32>],
        actions: &mut [[f32; ACTION_DIM]],
    );
    /// Learns from the step just taken: each UAV's reward and next observation; `last` at the
    /// horizon.
    fn learn(&mut self, rewards: &[f32], next_obs: &[Vec<f32>], last: bool);
    /// Ends the episode and reports its learning statistics.
    fn end_episode(&mut self) -> LearnStats;
    /// The UAVs' known maps when their observations show more than their own map
    /// (`[net] share_team_map`); `None`: the world's own maps.
    fn known_maps(&mut self) -> Option<&mut crate::known::KnownMaps> {
        None
    }
    /// Writes the checkpoint atomically, recording that `episodes` episodes are behind it.
    fn save(&self, path: &Path, meta: &CheckpointMeta, episodes: u32) -> Result<()>;
    /// Loads weights and optimiser state from a checkpoint (nothing changes on error).
    fn load(&mut self, path: &Path, meta: &CheckpointMeta) -> Result<()>;
}

/// A learner whose networks go into a run checkpoint under `agents.{i}.*`.
pub(crate) trait AgentCheckpoint {
    fn save_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>>;
    fn load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>>;
}

macro_rules! agent_checkpoint {
    ($($t:ty),*) => {$(
        impl AgentCheckpoint for $t {
            fn save_entries<'a>(&'a self, names: &'a AgentNames) -> Vec<SaveEntry<'a>> {
                self.checkpoint_entries(names)
            }
            fn load_entries<'a>(&'a mut self, names: &'a AgentNames) -> Vec<LoadEntry<'a>> {
                self.checkpoint_load_entries(names)
            }
        }
    )*};
}
agent_checkpoint!(
    policy::learner::MaacLearner,
    policy::learner::ReinforceLearner
);

/// Saves one learner per UAV (UAV order) as a run checkpoint, atomically.
pub(crate) fn save_team<'a, L: AgentCheckpoint + 'a>(
    path: &Path,
    meta: &CheckpointMeta,
    episodes: u32,
    learners: impl Iterator<Item = &'a L>,
) -> Result<()> {
    let learners: Vec<&L> = learners.collect();
    let names: Vec<AgentNames> = (0..learners.len()).map(AgentNames::new).collect();
    let entries: Vec<SaveEntry<'_>> = learners
        .iter()
        .zip(&names)
        .flat_map(|(l, n)| l.save_entries(n))
        .collect();
    policy::checkpoint::save_after(path, meta, &entries, u64::from(episodes))
        .with_context(|| format!("saving the checkpoint {}", path.display()))
}

/// Loads one learner per UAV (UAV order) from a run checkpoint; nothing changes on error.
pub(crate) fn load_team<'a, L: AgentCheckpoint + 'a>(
    path: &Path,
    meta: &CheckpointMeta,
    learners: impl Iterator<Item = &'a mut L>,
) -> Result<()> {
    let mut learners: Vec<&mut L> = learners.collect();
    let names: Vec<AgentNames> = (0..learners.len()).map(AgentNames::new).collect();
    let mut entries: Vec<LoadEntry<'_>> = learners
        .iter_mut()
        .zip(&names)
        .flat_map(|(l, n)| l.load_entries(n))
        .collect();
    policy::checkpoint::load(path, meta, &mut entries)
        .with_context(|| format!("loading the checkpoint {}", path.display()))
}

/// A DDPG-style learner [`Slot`] updates: HMAAC's UAV learner and MAAC's.
pub(crate) trait Updates {
    /// One minibatch update, or `None` while the replay holds less than a batch.
    fn update(&mut self, rng: &mut ChaCha8Rng) -> Option<policy::UpdateStats>;
}

impl Updates for policy::UavLearner {
    fn update(&mut self, rng: &mut ChaCha8Rng) -> Option<policy::UpdateStats> {
        policy::UavLearner::update(self, rng)
    }
}

impl Updates for policy::MaacLearner {
    fn update(&mut self, rng: &mut ChaCha8Rng) -> Option<policy::UpdateStats> {
        policy::MaacLearner::update(self, rng)
    }
}

/// One learner with its update stream and its share of the update budget.
#[derive(Debug)]
pub(crate) struct Slot<L> {
    pub(crate) learner: L,
    /// Its updates' draws.
    pub(crate) rng: ChaCha8Rng,
    /// Fractional updates carried over ([`policy::NetConfig::updates_per_step`] below 1).
    pub(crate) credit: f32,
    pub(crate) loss_sum: f64,
    pub(crate) updates: u64,
}

impl<L: Updates> Slot<L> {
    /// A slot of `learner` drawing from `rng`, nothing run yet.
    pub(crate) fn new(learner: L, rng: ChaCha8Rng) -> Self {
        Self {
            learner,
            rng,
            credit: 0.0,
            loss_sum: 0.0,
            updates: 0,
        }
    }

    /// `updates_per_step` worth of updates.
    pub(crate) fn learn(&mut self, updates_per_step: f32) {
        let due = due_updates(&mut self.credit, updates_per_step);
        self.run(due);
    }

    /// `n` updates.
    pub(crate) fn run(&mut self, n: usize) {
        for _ in 0..n {
            if let Some(s) = self.learner.update(&mut self.rng) {
                self.loss_sum += f64::from(s.critic_loss);
                self.updates += 1;
            }
        }
    }
}

/// Runs `f` on every pair `(agents[i], slots[i])`, the pairs split in order over `threads`
/// scoped threads (each pair has its own seeded state, so the result does not depend on the
/// split).
pub(crate) fn pairwise_on_threads<A: Send, S: Send>(
    agents: &mut [A],
    slots: &mut [S],
    threads: usize,
    f: impl Fn(&mut A, &mut S) + Sync,
) {
    let chunk = agents.len().div_ceil(threads.max(1)).max(1);
    let f = &f;
    std::thread::scope(|s| {
        for (agents, slots) in agents.chunks_mut(chunk).zip(slots.chunks_mut(chunk)) {
            s.spawn(move || {
                for (a, slot) in agents.iter_mut().zip(slots) {
                    f(a, slot);
                }
            });
        }
    });
}

/// Adds a step's `updates_per_step` to `credit` and takes out the whole updates now due.
pub(crate) fn due_updates(credit: &mut f32, updates_per_step: f32) -> usize {
    *credit += updates_per_step;
    let mut due = 0;
    while *credit >= 1.0 {
        *credit -= 1.0;
        due += 1;
    }
    due
}

/// A seeded stream of the run.
pub(crate) fn seeded(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(splitmix64(seed ^ splitmix64(stream)))
}

/// The random streams of a training run, named: every learner draws its initial weights, its
/// minibatches and its exploration noise from one of these, so a run is reproduced by its seed
/// and its first episode alone. The numbers are part of what a seed means (changing one changes
/// every trained result), so they stay as the runs were first recorded with.
pub(crate) mod streams {
    use rand_chacha::ChaCha8Rng;

    use super::seeded;

    /// The CP learner's initial weights (HMAAC).
    pub const CP_INIT: u64 = 1;
    /// UAV learner `i`'s initial weights are stream `LEARNER_INIT + i` of the run's seed
    /// (independent of the first episode, so a resumed run's fresh copy starts where the first
    /// run's did).
    pub const LEARNER_INIT: u64 = 1000;
    /// The first block of per-UAV (or per-learner) streams of an episode range.
    pub const BLOCK_A: u64 = 2000;
    /// The second block of per-UAV (or per-learner) streams of an episode range.
    pub const BLOCK_B: u64 = 3000;

    /// The run's streams from its seed and the first episode it trains (a resumed run draws
    /// new noise and minibatches, not the first run's again).
    #[derive(Debug, Clone, Copy)]
    pub struct Streams {
        seed: u64,
        first: u64,
        episodes: u64,
    }

    impl Streams {
        /// The streams of a run seeded `seed` whose first trained episode is `first_episode`.
        pub fn new(seed: u64, first_episode: u32) -> Self {
            let first = u64::from(first_episode);
            Self {
                seed,
                first,
                episodes: seed ^ first.wrapping_mul(0x9e37_79b9),
            }
        }

        /// The seed of the simulated radio's losses over this episode range.
        pub fn radio(&self) -> u64 {
            self.seed ^ self.first
        }

        /// The initial weights of UAV learner `i`.
        pub fn learner_init(&self, i: usize) -> ChaCha8Rng {
            seeded(self.seed, LEARNER_INIT + i as u64)
        }

        /// The CP learner's initial weights.
        pub fn cp_init(&self) -> ChaCha8Rng {
            seeded(self.seed, CP_INIT)
        }

        /// Stream `block + i` of this episode range (`block` is [`BLOCK_A`] or [`BLOCK_B`]).
        pub fn episodes(&self, block: u64, i: usize) -> ChaCha8Rng {
            seeded(self.episodes, block + i as u64)
        }
    }
}

/// The checkpoint metadata of `algo` for `agents` UAVs with the config's networks.
pub fn checkpoint_meta(algo: Algo, config: &Config, agents: usize) -> CheckpointMeta {
    let obs_dim = ObservationBuilder::new(&config.task).layout().len();
    policy::checkpoint::run::run_meta(
        algo.name(),
        &config.net,
        u32::from(task::observation::LAYOUT_VERSION),
        obs_dim,
        agents,
        "",
    )
}

fn build(algo: Algo, spec: &RunSpec<'_>) -> Box<dyn Learners> {
    match algo {
        Algo::Hmaac => Box::new(hmaac::HmaacLearners::new(spec)),
        Algo::Maac => Box::new(maac::MaacLearners::new(spec)),
        Algo::Reinforce => Box::new(reinforce::ReinforceLearners::new(spec)),
    }
}

/// Rows of an earlier run's `metrics.csv` (for `--resume`).
fn read_rows(path: &Path) -> Result<Vec<EpisodeRow>> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some(METRICS_HEADER) {
        bail!("{}: not a metrics file of this version", path.display());
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            EpisodeRow::parse(l)
                .filter(|r| r.episode as usize == i)
                .with_context(|| format!("{}: bad row {}: {l:?}", path.display(), i + 2))
        })
        .collect()
}

/// Trains `request.algo` as described in the module docs. `progress(done, total, line)` is
/// called after every episode, with a summary line every 10 episodes (and the last).
pub fn train(
    config: &Config,
    request: &TrainRequest,
    mut progress: impl FnMut(u32, u32, Option<&str>),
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
    let mut link = config.link;
    link.uplink.loss_probability = request.loss;
    link.downlink.loss_probability = request.loss;
    let builder = ObservationBuilder::new(&task);
    let obs_dim = builder.layout().len();
    let scaler = ActionScaler::new(&task);
    let seed = request.seed;
    let meta = checkpoint_meta(request.algo, config, n);
    let ckpt = request.out.join(CHECKPOINT_FILE);
    let last_dir = request.out.join(validate::LAST_DIR);
    let last = last_dir.join(CHECKPOINT_FILE);
    let csv_path = request.out.join("metrics.csv");

    let mut rows = Vec::new();
    let resume_from = if last.exists() { &last } else { &ckpt };
    // A run killed before its first checkpoint has nothing to continue: it starts over.
    let resuming = request.resume && resume_from.exists();
    if request.resume && !resuming {
        progress(
            0,
            request.episodes,
            Some(&format!(
                "--resume: {} holds no checkpoint yet; training from the first episode",
                request.out.display()
            )),
        );
    }
    if resuming {
        let manifest = policy::checkpoint::read_manifest(resume_from)
            .with_context(|| format!("--resume from {}", resume_from.display()))?;
        rows = read_rows(&csv_path)?;
        // The checkpoint says how many episodes are behind it (`episodes`; a checkpoint
        // written before it did is trusted to match metrics.csv); rows after it are the
        // training a kill lost, and are trained again.
        let behind = manifest.episodes.map_or(rows.len(), |e| e as usize);
        if rows.len() < behind {
            bail!(
                "--resume: {} has {} rows, fewer than the {behind} episodes of its checkpoint {}",
                csv_path.display(),
                rows.len(),
                resume_from.display()
            );
        }
        if rows.len() > behind {
            progress(
                behind as u32,
                request.episodes,
                Some(&format!(
                    "--resume: the checkpoint holds {behind} episodes, metrics.csv {}: episodes {}..{} are trained again",
                    rows.len(),
                    behind + 1,
                    rows.len()
                )),
            );
            rows.truncate(behind);
        }
        if rows.len() >= request.episodes as usize {
            bail!(
                "--resume: {} already holds {} episodes (--episodes {})",
                request.out.display(),
                rows.len(),
                request.episodes
            );
        }
    }
    let first = rows.len() as u32;
    let spec = RunSpec {
        config,
        agents: n,
        obs_dim,
        link,
        shadow: request.shadow,
        seed,
        period: task.episode.decision_period,
        first_episode: first,
    };
    let mut learners = build(request.algo, &spec);
    if resuming {
        learners
            .load(resume_from, &meta)
            .with_context(|| format!("--resume from {}", resume_from.display()))?;
    }
    fs::create_dir_all(&last_dir).with_context(|| format!("creating {}", last_dir.display()))?;
    let mut validator = request
        .validation
        .map(|plan| validate::Validator::new(plan, &request.out, seed, resuming, first))
        .transpose()?;
    let mut csv = format!("{METRICS_HEADER}\n");
    for r in &rows {
        writeln!(csv, "{}", r.csv()).expect("writing to a String");
    }

    let noise_seed = |ep: u64| splitmix64(seed ^ 0x5eed ^ ep);
    let mut world = World::new(
        &config.world,
        &task,
        n,
        EpisodeSeed::new(LayoutSeed::Train(u64::from(first)), noise_seed(0)),
    )
    .context("building the training world")?;
    let mut obs = vec![vec![0.0f32; obs_dim]; n];
    let mut next = vec![vec![0.0f32; obs_dim]; n];
    let mut actions = vec![[0.0f32; ACTION_DIM]; n];
    let mut setpoints = vec![VelocitySetpoint::HOLD; n];
    let mut rewards = vec![0.0f32; n];
    let mut global_step = u64::from(first) * u64::from(task.episode.horizon_steps);

    for ep in first..request.episodes {
        let episode = u64::from(ep);
        world
            .reset(EpisodeSeed::new(
                LayoutSeed::Train(episode),
                noise_seed(episode),
            ))
            .with_context(|| format!("resetting the world for episode {ep}"))?;
        learners.set_progress(ep as f32 / (request.episodes.max(2) - 1) as f32);
        learners.begin_episode(episode);
        let mut metrics = EpisodeMetrics::new(n, task.episode.horizon_steps);
        observe(&mut *learners, &world, &builder, &mut obs);
        let shaping = config.net.shaping_unexplored;
        let gamma = config.net.gamma;
        let mut phi = vec![0.0f32; n];
        while !world.is_done() {
            if shaping > 0.0 {
                potentials(&world, config.net.shaping_map, &mut phi);
            }
            learners.act(global_step, &world, &obs, &mut actions);
            for ((sp, a), v) in setpoints.iter_mut().zip(&actions).zip(world.vehicles()) {
                *sp = scaler.scale(*a, v.heading_rad, v.position_ne_m).setpoint;
            }
            let outcome = world.step(&setpoints).context("stepping the world")?;
            metrics.record_step(&outcome.team, &outcome.uavs);
            for (r, u) in rewards.iter_mut().zip(&outcome.uavs) {
                *r = u.reward();
            }
            if shaping > 0.0 {
                let before = phi.clone();
                potentials(&world, config.net.shaping_map, &mut phi);
                for ((r, &b), &a) in rewards.iter_mut().zip(&before).zip(&phi) {
                    *r += task::shaping::shaping_term(shaping, gamma, b, a);
                }
            }
            observe(&mut *learners, &world, &builder, &mut next);
            learners.learn(&rewards, &next, world.is_done());
            std::mem::swap(&mut obs, &mut next);
            global_step += 1;
        }
        let stats = learners.end_episode();
        let row = EpisodeRow {
            episode: ep,
            mean_reward: metrics.mean_reward_per_uav(),
            explored: metrics.cells_explored,
            victims: metrics.victims_found,
            collisions: metrics.collisions_uav + metrics.collisions_obstacle,
            delivery_ratio: stats.delivery_ratio,
            grads_applied: stats.grads_applied,
            grads_dropped: stats.grads_dropped,
            critic_loss: stats.critic_loss,
        };
        writeln!(csv, "{}", row.csv()).expect("writing to a String");
        fs::write(&csv_path, &csv).with_context(|| format!("writing {}", csv_path.display()))?;
        rows.push(row);
        let done = ep + 1;
        let validating = validator
            .as_ref()
            .is_some_and(|v| v.due(done, request.episodes));
        if validating || done % CHECKPOINT_EVERY == 0 || done == request.episodes {
            learners.save(&last, &meta, done)?;
        }
        let mut validated = None;
        if let Some(v) = validator.as_mut().filter(|_| validating) {
            let setup = (n, request.loss, request.shadow, request.horizon);
            let row = v.validate(config, &last, &link, setup, done)?;
            if row.kept {
                learners.save(&ckpt, &meta, done)?;
            }
            validated = Some(row);
        } else if validator.is_none() && (done % CHECKPOINT_EVERY == 0 || done == request.episodes)
        {
            learners.save(&ckpt, &meta, done)?;
        }
        let line = (done % 10 == 0 || done == request.episodes).then(|| {
            let mut line = format!(
                "episode {done}/{}: mean reward per agent {:.2}, explored {}, victims {}, \
                 collisions {}, uplink delivery {:.2}, {:.1} s",
                request.episodes,
                row.mean_reward,
                row.explored,
                row.victims,
                row.collisions,
                row.delivery_ratio,
                started.elapsed().as_secs_f64()
            );
            if let Some(v) = validated {
                write!(
                    line,
                    "; validation: reward {:.2}, explored {:.1}, collisions {:.1}{}",
                    v.reward,
                    v.explored,
                    v.collisions,
                    if v.kept { " (kept)" } else { "" }
                )
                .expect("writing to a String");
            }
            line
        });
        progress(done, request.episodes, line.as_deref());
    }

    let title = format!(
        "{} training, {n} UAVs, loss {}{}, seed {seed}",
        request.algo.name().to_uppercase(),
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
    let mut all_series = vec![series];
    if let Some(v) = &validator {
        all_series.push(Series {
            name: "validation (frozen snapshot, validation layouts)".to_owned(),
            points: v
                .rows()
                .iter()
                .map(|r| (f64::from(r.episode) - 1.0, r.reward))
                .collect(),
            band: None,
        });
    }
    let png = request.out.join("training.png");
    line_chart(
        &png,
        &Chart {
            title: &title,
            x_label: "episode",
            y_label: "mean reward per agent",
        },
        &all_series,
    )
    .with_context(|| format!("drawing {}", png.display()))?;
    Ok(TrainSummary {
        rows,
        ran: request.episodes - first,
        elapsed: started.elapsed(),
        kept: validator.as_ref().and_then(|v| v.best().copied()),
    })
}

/// Every UAV's shaping potential ([`task::shaping::potential`]) in the world's current state,
/// over its own map or the team's (`[net] shaping_map`).
fn potentials(world: &World, map: ShapingMap, out: &mut [f32]) {
    let spec = world.spec();
    for (i, (p, v)) in out.iter_mut().zip(world.vehicles()).enumerate() {
        let explored = match map {
            ShapingMap::Own => world.own_map(i).expect("vehicle index in range"),
            ShapingMap::Team => world.team_map(),
        };
        *p = task::shaping::potential(explored, world.map(), spec.cell_unbounded(v.position_ne_m));
    }
}

/// Every UAV's observation of the world's current state, with the learners' known maps if
/// they keep them.
fn observe<L: Learners + ?Sized>(
    learners: &mut L,
    world: &World,
    builder: &ObservationBuilder,
    out: &mut [Vec<f32>],
) {
    match learners.known_maps() {
        Some(known) => known.write_observations(world, builder, out),
        None => write_observations(world, builder, out),
    }
}

/// Every UAV's observation of the world's current state.
pub(crate) fn write_observations(
    world: &World,
    builder: &ObservationBuilder,
    out: &mut [Vec<f32>],
) {
    for (input, o) in world.observation_inputs().zip(out.iter_mut()) {
        builder
            .write(&input, o)
            .expect("buffer sized to the layout");
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::Config;

    /// Trains 3 UAVs of `algo` (small networks) for 2 short episodes with `share` and returns every UAV's stored actor
    /// and the run's metrics.
    pub(crate) fn three_uav_actors(algo: Algo, share: bool) -> (Vec<policy::Actor>, String) {
        let mut config = Config::embedded().unwrap();
        config.net.actor_hidden = vec![8];
        config.net.critic_state_hidden = vec![8];
        config.net.critic_action_hidden = vec![8];
        config.net.critic_hidden = vec![8];
        config.net.batch_size = 16;
        config.net.share_uav_networks = share;
        config.net.updates_per_step = 0.5;
        config.net.twin_critics = true;
        let out = std::env::temp_dir().join(format!(
            "hmaac-{}-shared-{share}-{}",
            algo.name(),
            std::process::id()
        ));
        let request = TrainRequest {
            algo,
            agents: 3,
            loss: 0.0,
            shadow: false,
            episodes: 2,
            seed: 8,
            horizon: Some(40),
            out: out.clone(),
            resume: false,
            validation: None,
        };
        train(&config, &request, |_, _, _| {}).unwrap();
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        let obs_dim = task::ObservationBuilder::new(&config.task).layout().len();
        let width = config.net.actor_head.output_dim(task::action::ACTION_DIM);
        let mut rng = seeded(0, 0);
        let mut actors: Vec<policy::Actor> = (0..3)
            .map(|_| config.net.build_actor(obs_dim, 0, width, &mut rng))
            .collect::<Vec<_>>();
        let names: Vec<String> = (0..3).map(|i| format!("agents.{i}.actor")).collect();
        let mut entries: Vec<policy::checkpoint::LoadEntry<'_>> = actors
            .iter_mut()
            .zip(&names)
            .map(|(a, name)| policy::checkpoint::LoadEntry {
                name,
                network: a,
                optimizer: None,
            })
            .collect();
        let meta = checkpoint_meta(algo, &config, 3);
        policy::checkpoint::load(&out.join(CHECKPOINT_FILE), &meta, &mut entries).unwrap();
        std::fs::remove_dir_all(&out).unwrap();
        (actors, csv)
    }

    #[test]
    fn a_shared_reinforce_policy_learns_from_every_uav_and_each_uav_flies_a_copy() {
        let (shared, csv) = three_uav_actors(Algo::Reinforce, true);
        let last = csv.lines().last().and_then(EpisodeRow::parse).unwrap();
        assert!(last.critic_loss.is_finite(), "no shared step: {csv}");
        assert_eq!(shared[0], shared[1], "one policy for all");
        assert_eq!(shared[1], shared[2]);
        let (own, _) = three_uav_actors(Algo::Reinforce, false);
        assert_ne!(own[0], own[1], "the paper's policies are the UAVs' own");
    }

    #[test]
    fn a_metrics_row_round_trips_through_csv() {
        let row = EpisodeRow {
            episode: 3,
            mean_reward: -12.5,
            explored: 40,
            victims: 2,
            collisions: 7,
            delivery_ratio: 0.7,
            grads_applied: 5,
            grads_dropped: 1,
            critic_loss: 0.25,
        };
        assert_eq!(EpisodeRow::parse(&row.csv()), Some(row));
        assert_eq!(EpisodeRow::parse("1,2,3"), None);
        assert_eq!(EpisodeRow::parse("x,1,2,3,4,5,6,7,8"), None);
    }

    #[test]
    fn the_team_shaping_map_pulls_only_toward_cells_nobody_explored() {
        use task::grid::Cell;
        use world::RawWorldConfig;
        let mut raw = RawWorldConfig::default();
        raw.layout.obstacle_density = 0.0;
        raw.layout.buildings = 0;
        let config = settings::Validate::validate(raw).unwrap();
        let task = task::TaskConfig::default();
        let seed = EpisodeSeed::new(LayoutSeed::Test(0), 1);
        let mut world = World::new(&config, &task, 2, seed).unwrap();
        let spec = *world.spec();
        let at = |r, c| spec.cell_center(Cell::new(r, c));
        // UAV 0 walks the ring around (10, 10) while UAV 1 waits at (2, 2); then UAV 1 steps
        // into the ring's centre: its own map knows none of the ring, the team's all of it.
        let ring = [
            (9, 9),
            (9, 10),
            (9, 11),
            (10, 11),
            (11, 11),
            (11, 10),
            (11, 9),
            (10, 9),
        ];
        for (r, c) in ring {
            world.set_vehicle_pose(0, at(r, c), 0.0).unwrap();
            world.set_vehicle_pose(1, at(2, 2), 0.0).unwrap();
            world.evaluate_step().unwrap();
        }
        world.set_vehicle_pose(0, at(10, 11), 0.0).unwrap();
        world.set_vehicle_pose(1, at(10, 10), 0.0).unwrap();
        world.evaluate_step().unwrap();
        let (mut own, mut team) = ([0.0f32; 2], [0.0f32; 2]);
        potentials(&world, ShapingMap::Own, &mut own);
        potentials(&world, ShapingMap::Team, &mut team);
        assert_eq!(own[1], -1.0, "its own map: the ring is unexplored");
        assert_eq!(
            team[1], -2.0,
            "the team's: the nearest unexplored cell is past the ring"
        );
        assert!(team.iter().zip(&own).all(|(t, o)| t <= o));
    }
}
