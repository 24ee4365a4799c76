//! The `world` bench: the kinematic search world as the learners will drive it, on one thread.
//!
//! # What one env-step is
//!
//! For a team of `agents` UAVs (default 6, the figure):
//!
//! 1. **policy**: the random walk ([`crate::baselines::RandomWalk`], redirected after a
//!    collision) writes every UAV's action, and each goes through [`ActionScaler::scale`] at the
//!    UAV's heading, as on board;
//! 2. **step**: one [`World::step`] (kinematic model, exploration, detection, collisions,
//!    rewards, sensing);
//! 3. **reset**: at the horizon (`task.episode.horizon_steps`, default 200) the world is reset
//!    onto the next training layout (`Train(k)`, `k = 0, 1, ...`; layout generation included)
//!    and the walk is reset;
//! 4. **observe**: *every* UAV's observation vector is built with [`ObservationBuilder::write`]
//!    into one flat `agents x layout.len()` buffer.
//!
//! # Figures
//!
//! `world_env_steps_per_s` counts env-steps (= world steps, each moving the whole team) per
//! wall-clock second; `world_agent_steps_per_s` is `agents` times that. Timing: a warm-up of a
//! quarter of the window, then chunks of [`CHUNK_STEPS`] env-steps until the window (`--seconds`,
//! default 1 s) has passed, one [`Instant`] read per chunk.
//!
//! A second, shorter pass ([`Split`]) reads the clock around each phase of every step, to say
//! where the time goes; its per-phase figures (`world_*_ns_per_env_step`) include the clock
//! reads (some tens of ns each) and are for the breakdown only, not for the headline figure.
//!
//! # The VMAS baseline
//!
//! [`vmas`] runs `lab/bench/vmas_world.py` in the same invocation: VMAS's `simple_spread` (the
//! MPE cooperative navigation scenario; `agents` agents, as many landmarks, agent-agent
//! collisions, continuous actions, random actions) with [`VMAS_ENVS`] vectorised environments
//! on the CPU, one torch thread, episodes of the same horizon (one vectorised reset inside the
//! window). `vmas_env_steps_per_s` counts environments x vectorised steps per second, the unit
//! of `world_env_steps_per_s`; `world_speedup_vs_vmas` is Rust / VMAS (target
//! [`TARGET_SPEEDUP_VS_VMAS`]). The scenario is simpler than this world (no grid, no
//! exploration or detection, 26-float observations); it is the comparison, not the same
//! computation.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use rand_chacha::ChaCha8Rng;
use task::action::{ACTION_DIM, VelocitySetpoint};
use task::{ActionScaler, ObservationBuilder, TaskConfig};
use world::{EpisodeSeed, LayoutSeed, World, WorldConfig};

use super::python::{self, PythonOutcome};
use crate::baselines::{RandomWalk, random_walk};

/// The team size of the figure.
pub const DEFAULT_AGENTS: usize = 6;
/// Env-steps between two clock reads while timing.
pub const CHUNK_STEPS: u64 = 1_000;
/// Seed of the bench's random walk and detector noise.
pub const BENCH_SEED: u64 = 1;
/// The target, env-steps per second.
pub const TARGET_ENV_STEPS_PER_S: f64 = 1e6;
/// Vectorised environments of the VMAS baseline (the comparison).
pub const VMAS_ENVS: usize = 1024;
/// The target against VMAS: Rust's env-steps/s / VMAS's at least this.
pub const TARGET_SPEEDUP_VS_VMAS: f64 = 10.0;

/// The bench's environment loop.
#[derive(Debug)]
struct Env {
    world: World,
    scaler: ActionScaler,
    builder: ObservationBuilder,
    walk: RandomWalk,
    rng: ChaCha8Rng,
    actions: Vec<[f32; ACTION_DIM]>,
    setpoints: Vec<VelocitySetpoint>,
    observations: Vec<f32>,
    steps: u64,
    episodes: u64,
}

impl Env {
    fn new(world: &WorldConfig, task: &TaskConfig, agents: usize) -> Result<Self> {
        let seed = EpisodeSeed::new(LayoutSeed::Train(0), BENCH_SEED);
        let world = World::new(world, task, agents, seed).context("building the bench world")?;
        let builder = ObservationBuilder::new(task);
        let len = builder.layout().len();
        let mut env = Self {
            world,
            scaler: ActionScaler::new(task),
            builder,
            walk: RandomWalk::new(agents),
            rng: random_walk::rng(BENCH_SEED),
            actions: vec![[0.0; ACTION_DIM]; agents],
            setpoints: vec![VelocitySetpoint::HOLD; agents],
            observations: vec![0.0; agents * len],
            steps: 0,
            episodes: 0,
        };
        env.observe()?;
        Ok(env)
    }

    fn policy(&mut self) {
        for (i, u) in self.world.last_outcome().uavs.iter().enumerate() {
            if u.collisions() > 0 {
                self.walk.redirect(i);
            }
        }
        self.walk.act(&mut self.rng, &mut self.actions);
        for ((sp, a), v) in self
            .setpoints
            .iter_mut()
            .zip(&self.actions)
            .zip(self.world.vehicles())
        {
            *sp = self
                .scaler
                .scale(*a, v.heading_rad, v.position_ne_m)
                .setpoint;
        }
    }

    fn step_world(&mut self) -> Result<()> {
        self.world.step(&self.setpoints)?;
        self.steps += 1;
        Ok(())
    }

    fn reset_if_done(&mut self) -> Result<()> {
        if self.world.is_done() {
            self.episodes += 1;
            let seed = EpisodeSeed::new(LayoutSeed::Train(self.episodes), BENCH_SEED);
            self.world.reset(seed)?;
            self.walk.reset();
        }
        Ok(())
    }

    fn observe(&mut self) -> Result<()> {
        let len = self.builder.layout().len();
        let outs = self.observations.chunks_exact_mut(len);
        for (input, out) in self.world.observation_inputs().zip(outs) {
            self.builder.write(&input, out)?;
        }
        black_box(&mut self.observations);
        Ok(())
    }

    /// One env-step.
    fn step(&mut self) -> Result<()> {
        self.policy();
        self.step_world()?;
        self.reset_if_done()?;
        self.observe()
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        for _ in 0..steps {
            self.step()?;
        }
        Ok(())
    }
}

/// Where the time of one env-step goes, ns (clock reads included; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Split {
    /// Random walk and action scaling for the team.
    pub policy_ns: f64,
    /// `World::step`.
    pub step_ns: f64,
    /// Resets (layout generation), averaged over every env-step.
    pub reset_ns: f64,
    /// Building every UAV's observation.
    pub observe_ns: f64,
}

/// What the world bench measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// UAVs in the world.
    pub agents: usize,
    /// Steps per episode (a reset after each).
    pub horizon_steps: u32,
    /// Length of one observation vector.
    pub observation_len: usize,
    /// World steps (whole team) per wall-clock second.
    pub env_steps_per_s: f64,
    /// `agents * env_steps_per_s`.
    pub agent_steps_per_s: f64,
    /// Env-steps in the measured window.
    pub measured_steps: u64,
    /// Episodes reset in the measured window.
    pub measured_resets: u64,
    /// Length of the measured window, s.
    pub measured_s: f64,
    /// The per-phase breakdown from the second pass.
    pub split: Split,
}

/// Times the env loop for `seconds` (after a warm-up of a quarter of that), then the split.
pub fn measure(
    world: &WorldConfig,
    task: &TaskConfig,
    agents: usize,
    seconds: f64,
) -> Result<Measurement> {
    let mut env = Env::new(world, task, agents)?;
    let warmup = Duration::from_secs_f64(seconds / 4.0);
    let window = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    while start.elapsed() < warmup {
        env.advance(CHUNK_STEPS)?;
    }
    let (warm_steps, warm_episodes) = (env.steps, env.episodes);
    let start = Instant::now();
    let elapsed = loop {
        env.advance(CHUNK_STEPS)?;
        let elapsed = start.elapsed();
        if elapsed >= window {
            break elapsed;
        }
    };
    let measured_steps = env.steps - warm_steps;
    let measured_s = elapsed.as_secs_f64();
    let env_steps_per_s = measured_steps as f64 / measured_s;
    let measured_resets = env.episodes - warm_episodes;
    let split = split(&mut env, seconds / 2.0)?;
    Ok(Measurement {
        agents,
        horizon_steps: task.episode.horizon_steps,
        observation_len: env.builder.layout().len(),
        env_steps_per_s,
        agent_steps_per_s: env_steps_per_s * agents as f64,
        measured_steps,
        measured_resets,
        measured_s,
        split,
    })
}

/// Runs `vmas_world.py` with `python` (an interpreter with torch and vmas): VMAS's
/// `simple_spread` with `agents` agents, [`VMAS_ENVS`] environments on one thread, episodes of
/// `horizon` steps, for the same window. Never fails: a missing interpreter, torch or vmas
/// becomes an `Err` reason in the outcome.
pub fn vmas(
    python: &Path,
    script: &Path,
    agents: usize,
    horizon: u32,
    seconds: f64,
) -> PythonOutcome {
    let args = [
        ("--seconds", seconds.to_string()),
        ("--envs", VMAS_ENVS.to_string()),
        ("--agents", agents.to_string()),
        ("--horizon", horizon.to_string()),
    ];
    let args: Vec<String> = args
        .into_iter()
        .flat_map(|(k, v)| [k.to_owned(), v])
        .collect();
    python::run_json(python, script, &args, None, &["vmas_env_steps_per_s"])
}

/// The figures of a VMAS outcome worth copying into the report besides the rate (the script's
/// `torch_version` is copied as `vmas_torch_version`).
pub const VMAS_DETAIL_KEYS: [&str; 7] = [
    "vmas_version",
    "vmas_scenario",
    "vmas_envs",
    "vmas_agents",
    "vmas_step_ms",
    "vmas_measured_steps",
    "vmas_measured_resets",
];

/// The same loop for about `seconds`, timing each phase of every step.
fn split(env: &mut Env, seconds: f64) -> Result<Split> {
    let window = Duration::from_secs_f64(seconds);
    let mut total = [Duration::ZERO; 4];
    let mut steps = 0u64;
    let start = Instant::now();
    while start.elapsed() < window {
        for _ in 0..CHUNK_STEPS {
            let t0 = Instant::now();
            env.policy();
            let t1 = Instant::now();
            env.step_world()?;
            let t2 = Instant::now();
            env.reset_if_done()?;
            let t3 = Instant::now();
            env.observe()?;
            let t4 = Instant::now();
            total[0] += t1 - t0;
            total[1] += t2 - t1;
            total[2] += t3 - t2;
            total[3] += t4 - t3;
        }
        steps += CHUNK_STEPS;
    }
    let per = |d: Duration| d.as_secs_f64() * 1e9 / steps as f64;
    Ok(Split {
        policy_ns: per(total[0]),
        step_ns: per(total[1]),
        reset_ns: per(total[2]),
        observe_ns: per(total[3]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_resets_at_the_horizon_and_fills_every_observation() {
        let mut task = TaskConfig::default();
        task.episode.horizon_steps = 10;
        let mut env = Env::new(&WorldConfig::default(), &task, DEFAULT_AGENTS).unwrap();
        let len = env.builder.layout().len();
        env.advance(25).unwrap();
        assert_eq!((env.steps, env.episodes), (25, 2));
        assert_eq!(env.world.steps(), 5);
        assert_eq!(env.world.seed().layout, LayoutSeed::Train(2));
        // Every UAV's vector is its observation now.
        for i in 0..DEFAULT_AGENTS {
            let mut expected = vec![0.0; len];
            let input = env.world.observation_input(i).unwrap();
            env.builder.write(&input, &mut expected).unwrap();
            assert_eq!(&env.observations[i * len..(i + 1) * len], &expected[..]);
        }
    }
}
