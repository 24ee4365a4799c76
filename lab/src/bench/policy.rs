//! The `policy` bench: the UAV actor's onboard forward pass and one round of the learners' DDPG
//! updates, as `lab train` runs them; and the same two in NumPy (`lab/bench/ddpg_numpy.py`) and
//! in PyTorch (`lab/bench/torch_policy.py`), each run as a child process, for comparison.
//!
//! # What is timed
//!
//! - `actor_forward_b1_us`: [`policy::FrozenActor::act`] at batch 1 (the onboard path) on the
//!   default actor (`obs + k = 155 + 8 -> 256 -> 256 -> 256 -> 3` with the default task), through
//!   [`policy::ActorForwardBench`]; the median over samples of [`FORWARD_CALLS_PER_SAMPLE`] calls
//!   each, per call.
//! - `ddpg_update_round_ms`: [`DEFAULT_AGENTS`] (6) [`UavLearner`]s with the default
//!   [`NetConfig`] (minibatch 128), each with a replay of [`REPLAY_ROWS`] random transitions;
//!   one round is one [`UavLearner::update`] per learner (minibatch draw, critic step, actor
//!   step, Adam, soft updates), one after the other on the calling thread; median over rounds.
//! - `ddpg_update_round_2threads_ms`: the same round on two threads, as `lab train` does it (the
//!   learners split into two halves, one `std::thread::scope` per round, thread start included).
//!
//! Each part: a warm-up of a quarter of `--seconds` (at least one sample), then samples until
//! `--seconds` has passed and at least [`MIN_SAMPLES`] were taken. The NumPy and PyTorch
//! scripts time themselves the same way, on one thread (NumPy: one BLAS thread; PyTorch 2 on the
//! CPU: `torch.set_num_threads(1)`, the forward in `torch.inference_mode()`, the update with
//! `torch.optim.Adam`, see the script's docstring).
//!
//! # Baselines
//!
//! With the same sizes (the real `actor_input_dim` of the config's observation, the default
//! `NetConfig`'s widths, 6 learners, minibatch 128):
//!
//! - [`numpy`]: `numpy_actor_forward_b1_us`, `numpy_ddpg_update_round_ms`;
//! - [`torch`]: `torch_actor_forward_b1_us`, `torch_ddpg_update_round_ms`, with the interpreter
//!   of `--torch-python` (default the workspace's `.venv-bench/bin/python`, made by
//!   `scripts/bench-venv`; without it the figures are `null` and `torch_error` says why). The
//!   issue's target is `actor_speedup_vs_torch` >= [`TARGET_ACTOR_SPEEDUP_VS_TORCH`].
//!
//! # Parity
//!
//! [`parity_case`] builds one learner, draws the minibatch its next update will use, runs the
//! update, and returns the inputs (networks, minibatch, hyper-parameters) as the JSON that
//! `ddpg_numpy.py --parity` reads, with the Rust results; `lab/tests/bench_policy.rs` compares
//! the two.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use policy::network::Network;
use policy::replay::{Batch, Transition};
use policy::{ActorForwardBench, ActorTape, CriticTape, NetConfig, UavLearner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Map, Value, json};
use task::action::ACTION_DIM;

use super::python::{self, PythonOutcome};

/// Learners in one update round (the team size).
pub const DEFAULT_AGENTS: usize = 6;
/// Random transitions in each learner's replay.
pub const REPLAY_ROWS: usize = 4096;
/// Batch-1 forwards per timed sample.
pub const FORWARD_CALLS_PER_SAMPLE: usize = 64;
/// Fewest timed samples of each part.
pub const MIN_SAMPLES: usize = 3;
/// Seed of the bench's weights and data.
pub const BENCH_SEED: u64 = 1;
/// The target for the batch-1 actor forward: PyTorch's time / Rust's at least this.
pub const TARGET_ACTOR_SPEEDUP_VS_TORCH: f64 = 8.0;

/// What the Rust side measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Median batch-1 frozen-actor forward, us.
    pub actor_forward_b1_us: f64,
    /// Samples behind it.
    pub actor_forward_samples: usize,
    /// The SIMD level of the batch-1 kernels.
    pub simd_level: &'static str,
    /// Median time for every learner to do one update, one thread, ms.
    pub ddpg_update_round_ms: f64,
    /// Rounds behind it.
    pub ddpg_rounds: usize,
    /// The same on two threads, ms.
    pub ddpg_update_round_2threads_ms: f64,
    /// Rounds behind it.
    pub ddpg_rounds_2threads: usize,
    /// Actor input width `obs + k`.
    pub actor_input_dim: usize,
    /// Critic state (observation) input width.
    pub critic_state_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Minibatch rows.
    pub batch_size: usize,
    /// Learners per round.
    pub agents: usize,
}

/// Median of `samples` (sorted in place); 0 for none.
fn median(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples.get(samples.len() / 2).copied().unwrap_or(0.0)
}

/// Calls `sample` (which returns its own duration in whatever unit) for a warm-up of
/// `seconds / 4` (at least once), then until `seconds` passed and `MIN_SAMPLES` were taken;
/// returns (median, samples).
fn timed(seconds: f64, mut sample: impl FnMut() -> f64) -> (f64, usize) {
    let warmup = Duration::from_secs_f64(seconds / 4.0);
    let start = Instant::now();
    loop {
        black_box(sample());
        if start.elapsed() >= warmup {
            break;
        }
    }
    let window = Duration::from_secs_f64(seconds);
    let mut samples = Vec::new();
    let start = Instant::now();
    while samples.len() < MIN_SAMPLES || start.elapsed() < window {
        samples.push(sample());
    }
    (median(&mut samples), samples.len())
}

/// One learner with its own minibatch stream.
#[derive(Debug)]
struct Agent {
    learner: UavLearner,
    rng: ChaCha8Rng,
}

impl Agent {
    fn update(&mut self) {
        black_box(self.learner.update(&mut self.rng));
    }
}

fn uniform(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| policy::random::uniform(rng, -1.0, 1.0))
        .collect()
}

/// A learner of `net` whose replay holds `rows` random transitions.
fn learner(net: &NetConfig, obs_dim: usize, rows: usize, seed: u64) -> Agent {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut learner = UavLearner::new(net, obs_dim, ACTION_DIM, &mut rng);
    let k = net.coord_dim;
    for _ in 0..rows {
        let (obs, next_obs) = (uniform(&mut rng, obs_dim), uniform(&mut rng, obs_dim));
        let (action, coord, next_coord) = (
            uniform(&mut rng, ACTION_DIM),
            uniform(&mut rng, k),
            uniform(&mut rng, k),
        );
        let reward = policy::random::uniform(&mut rng, -1.0, 1.0);
        learner.store(&Transition {
            obs: &obs,
            action: &action,
            coord: &coord,
            reward,
            next_obs: &next_obs,
            next_coord: &next_coord,
            done: false,
        });
    }
    Agent { learner, rng }
}

/// Times the actor forward and the update rounds with `net` for `obs_dim` observations.
pub fn measure(net: &NetConfig, obs_dim: usize, seconds: f64) -> Result<Measurement> {
    if net.batch_size > REPLAY_ROWS {
        bail!(
            "policy bench: minibatch {} exceeds the bench replay ({REPLAY_ROWS} rows)",
            net.batch_size
        );
    }
    let mut forward = ActorForwardBench::new(net, obs_dim, ACTION_DIM, BENCH_SEED);
    let (actor_forward_b1_us, actor_forward_samples) = timed(seconds, || {
        let t = Instant::now();
        for _ in 0..FORWARD_CALLS_PER_SAMPLE {
            black_box(forward.run_frozen());
        }
        t.elapsed().as_secs_f64() * 1e6 / FORWARD_CALLS_PER_SAMPLE as f64
    });

    let mut agents: Vec<Agent> = (0..DEFAULT_AGENTS)
        .map(|i| learner(net, obs_dim, REPLAY_ROWS, BENCH_SEED + 1 + i as u64))
        .collect();
    let (ddpg_update_round_ms, ddpg_rounds) = timed(seconds, || {
        let t = Instant::now();
        agents.iter_mut().for_each(Agent::update);
        t.elapsed().as_secs_f64() * 1e3
    });
    let chunk = agents.len().div_ceil(2);
    let (ddpg_update_round_2threads_ms, ddpg_rounds_2threads) = timed(seconds, || {
        let t = Instant::now();
        std::thread::scope(|s| {
            for part in agents.chunks_mut(chunk) {
                s.spawn(move || part.iter_mut().for_each(Agent::update));
            }
        });
        t.elapsed().as_secs_f64() * 1e3
    });
    Ok(Measurement {
        actor_forward_b1_us,
        actor_forward_samples,
        simd_level: forward.simd_level().name(),
        ddpg_update_round_ms,
        ddpg_rounds,
        ddpg_update_round_2threads_ms,
        ddpg_rounds_2threads,
        actor_input_dim: forward.input_dim(),
        critic_state_dim: obs_dim,
        action_dim: forward.action_dim(),
        batch_size: net.batch_size,
        agents: DEFAULT_AGENTS,
    })
}

/// Comma-separated widths, as `ddpg_numpy.py` takes them.
fn widths(sizes: &[usize]) -> String {
    sizes
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// The sizes and window as `ddpg_numpy.py` and `torch_policy.py` take them.
fn baseline_args(net: &NetConfig, obs_dim: usize, seconds: f64) -> Vec<String> {
    let args = [
        ("--seconds", seconds.to_string()),
        ("--agents", DEFAULT_AGENTS.to_string()),
        ("--batch", net.batch_size.to_string()),
        ("--obs-dim", obs_dim.to_string()),
        ("--coord-dim", net.coord_dim.to_string()),
        ("--action-dim", ACTION_DIM.to_string()),
        ("--actor-hidden", widths(&net.actor_hidden)),
        ("--critic-state-hidden", widths(&net.critic_state_hidden)),
        ("--critic-action-hidden", widths(&net.critic_action_hidden)),
        ("--critic-hidden", widths(&net.critic_hidden)),
        ("--replay-rows", REPLAY_ROWS.to_string()),
    ];
    args.into_iter()
        .flat_map(|(k, v)| [k.to_owned(), v])
        .collect()
}

/// Runs `ddpg_numpy.py` with `python` for the same sizes and window. Never fails: a missing
/// interpreter or numpy becomes an `Err` reason in the outcome.
pub fn numpy(
    python: &Path,
    script: &Path,
    net: &NetConfig,
    obs_dim: usize,
    seconds: f64,
) -> PythonOutcome {
    python::run_json(
        python,
        script,
        &baseline_args(net, obs_dim, seconds),
        None,
        &["numpy_actor_forward_b1_us", "numpy_ddpg_update_round_ms"],
    )
}

/// Runs `torch_policy.py` with `python` (an interpreter with torch) for the same sizes and
/// window: the batch-1 actor forward in `torch.inference_mode()` and, unless `actor_only`, the
/// update round, one thread. Never fails: a missing interpreter or torch becomes an `Err`
/// reason in the outcome.
pub fn torch(
    python: &Path,
    script: &Path,
    net: &NetConfig,
    obs_dim: usize,
    seconds: f64,
    actor_only: bool,
) -> PythonOutcome {
    let mut args = baseline_args(net, obs_dim, seconds);
    let mut required = vec!["torch_actor_forward_b1_us"];
    if actor_only {
        args.push("--actor-only".into());
    } else {
        required.push("torch_ddpg_update_round_ms");
    }
    python::run_json(python, script, &args, None, &required)
}

/// The figures of a PyTorch outcome worth copying into the report besides the timings.
pub const TORCH_DETAIL_KEYS: [&str; 5] = [
    "torch_version",
    "torch_threads",
    "torch_actor_forward_samples",
    "torch_ddpg_update_rounds",
    "torch_actor_input_dim",
];

/// The Rust side of a parity case (see [`parity_case`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ParityResult {
    /// The frozen actor's batch-1 output on the case's `obs1`, `coord1`.
    pub actor_b1: Vec<f32>,
    /// `UpdateStats::critic_loss` of the update.
    pub critic_loss: f32,
    /// `UpdateStats::actor_q` of the update.
    pub actor_q: f32,
    /// The updated actor on the minibatch's `(o, a_c)`, `[batch x action]`.
    pub actor_after: Vec<f32>,
    /// The updated critic on the minibatch's `(o, a)`, `[batch]`.
    pub critic_after: Vec<f32>,
    /// The updated actor's parameters.
    pub actor_params: Vec<f32>,
    /// The updated critic's parameters.
    pub critic_params: Vec<f32>,
    /// The target actor's parameters after the soft update.
    pub target_actor_params: Vec<f32>,
}

fn tensors(net: &dyn Network) -> Value {
    let params = net.params();
    Value::Array(
        net.layout()
            .iter()
            .map(|(t, range)| json!({"name": t.name, "shape": t.shape, "data": &params[range]}))
            .collect(),
    )
}

/// One learner of `net` (`obs_dim` observations, a small replay of random rows): returns the
/// JSON case `ddpg_numpy.py --parity` reads (its networks before the update, the minibatch its
/// update draws, the hyper-parameters, a batch-1 input) and what Rust computed.
pub fn parity_case(net: &NetConfig, obs_dim: usize, seed: u64) -> (Value, ParityResult) {
    let rows = net.batch_size.max(1) * 2;
    let Agent {
        mut learner,
        mut rng,
    } = learner(net, obs_dim, rows, seed);
    let obs1 = uniform(&mut rng, obs_dim);
    let coord1 = uniform(&mut rng, net.coord_dim);
    let actor_b1 = learner.actor().freeze().act(&obs1, &coord1).to_vec();
    let mut batch = Batch::default();
    learner
        .replay()
        .sample_into(net.batch_size, &mut rng.clone(), &mut batch);
    let case = json!({
        "obs_dim": obs_dim,
        "coord_dim": net.coord_dim,
        "action_dim": ACTION_DIM,
        "batch_size": net.batch_size,
        "actor": tensors(learner.actor()),
        "critic": tensors(learner.critic()),
        "obs1": obs1,
        "coord1": coord1,
        "batch": {
            "obs": batch.obs, "action": batch.action, "coord": batch.coord,
            "reward": batch.reward, "next_obs": batch.next_obs,
            "next_coord": batch.next_coord, "done": batch.done,
        },
        "hyper": {
            "actor_lr": net.actor_adam.lr, "critic_lr": net.critic_adam.lr,
            "beta1": net.actor_adam.beta1, "beta2": net.actor_adam.beta2,
            "eps": net.actor_adam.eps, "gamma": net.gamma, "tau": net.tau,
            "actor_preact_l2": net.actor_preact_l2,
        },
    });
    let stats = learner.update(&mut rng);
    let (critic_loss, actor_q) = stats.map_or((f32::NAN, f32::NAN), |s| (s.critic_loss, s.actor_q));
    let n = batch.size;
    let actor_after = learner
        .actor()
        .forward(&batch.obs, &batch.coord, n, &mut ActorTape::default())
        .to_vec();
    let critic_after = learner
        .critic()
        .forward(&batch.obs, &batch.action, n, &mut CriticTape::default())
        .to_vec();
    let result = ParityResult {
        actor_b1,
        critic_loss,
        actor_q,
        actor_after,
        critic_after,
        actor_params: learner.actor().params().to_vec(),
        critic_params: learner.critic().params().to_vec(),
        target_actor_params: learner.target_actor().params().to_vec(),
    };
    (case, result)
}

/// The figures of a NumPy outcome worth copying into the report.
pub const NUMPY_DETAIL_KEYS: [&str; 5] = [
    "numpy_version",
    "numpy_actor_forward_samples",
    "numpy_ddpg_update_rounds",
    "numpy_blas_threads",
    "numpy_actor_input_dim",
];

/// `details[key]` for the keys of [`NUMPY_DETAIL_KEYS`] that are present.
pub fn numpy_details(details: Option<&Map<String, Value>>) -> Vec<(&'static str, Value)> {
    NUMPY_DETAIL_KEYS
        .iter()
        .filter_map(|k| details.and_then(|d| d.get(*k)).map(|v| (*k, v.clone())))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_and_empty() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 3.0);
        assert_eq!(median(&mut []), 0.0);
    }

    #[test]
    fn the_parity_case_holds_the_update_it_describes() {
        let raw = policy::RawNetConfig {
            actor_hidden: vec![8, 8],
            critic_hidden: vec![8],
            critic_state_hidden: vec![4],
            critic_action_hidden: vec![4],
            batch_size: 4,
            ..Default::default()
        };
        let net = settings::Validate::validate(raw).unwrap();
        let (case, result) = parity_case(&net, 5, 3);
        assert_eq!(case["batch"]["obs"].as_array().map(Vec::len), Some(20));
        assert_eq!(result.actor_b1.len(), ACTION_DIM);
        assert_eq!(result.actor_after.len(), 4 * ACTION_DIM);
        assert!(result.critic_loss.is_finite() && result.actor_q.is_finite());
        // the update moved the actor away from the weights in the case
        let before: Vec<f64> = case["actor"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|t| t["data"].as_array().unwrap().clone())
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(before.len(), result.actor_params.len());
        assert!(
            before
                .iter()
                .zip(&result.actor_params)
                .any(|(a, b)| (a - f64::from(*b)).abs() > 1e-5)
        );
    }
}
