//! `lab bench`: throughput benchmarks of the stack's hot paths, each next to a baseline where
//! the issue asks for one. Speed is measured here, never asserted in tests.
//!
//! ```text
//! lab bench [--only quad|world|policy|cp] [--json] [--seconds S] [--vehicles N] [--agents N]
//!           [--python PATH] [--torch-python PATH] [--reps K]
//! ```
//!
//! - [`Bench::Quad`] ([`quad`]): quadrotor physics (RK4, 1 kHz) with the full PX4 cascade every
//!   step, `--vehicles` (default 100) on one thread, key `quad_vehicle_steps_per_s`; then the
//!   same model and mission in NumPy (`lab/bench/quad_numpy.py`, run with `--python`, default
//!   the workspace's `.venv/bin/python` when it exists, else `python3`), keys
//!   `numpy_quad_vehicle_steps_per_s` and `speedup_vs_numpy`. A missing interpreter or numpy
//!   gives `"numpy_quad_vehicle_steps_per_s": null` and a `"numpy_error"` string, not a failure.
//! - [`Bench::World`] ([`world`]): the kinematic search world with `--agents` (default 6) UAVs,
//!   the random walk's actions through the action scaler, `World::step` and every UAV's
//!   observation built each step, episode resets at the horizon, one thread; keys
//!   `world_env_steps_per_s` (world steps) and `world_agent_steps_per_s` (`agents` x that), and
//!   a per-phase breakdown `world_{policy,step,reset,observe}_ns_per_env_step`. The world and task
//!   are the config's `[world]` and `[task]`. The issue's target is 1e6 env-steps/s. Then its
//!   comparison in the same invocation: VMAS's `simple_spread` with as many agents, 1024
//!   vectorised envs on one torch thread (`lab/bench/vmas_world.py`, run with `--torch-python`),
//!   keys `vmas_env_steps_per_s` (envs x vectorised steps per second), `world_speedup_vs_vmas`
//!   (target 10x), `vmas_version`, `vmas_torch_version`.
//! - [`Bench::Policy`] ([`policy`]): the UAV actor's batch-1 forward (`FrozenActor`, the onboard
//!   path; key `actor_forward_b1_us`) and one round of DDPG updates of 6 `UavLearner`s at
//!   minibatch 128 with the default `NetConfig`, on one thread (`ddpg_update_round_ms`) and on
//!   two as `lab train` runs them (`ddpg_update_round_2threads_ms`), medians; then the same
//!   networks and update in NumPy (`lab/bench/ddpg_numpy.py`, found and run like the quad
//!   baseline, one BLAS thread), keys `numpy_actor_forward_b1_us`, `numpy_ddpg_update_round_ms`
//!   and the ratios `actor_speedup_vs_numpy`, `ddpg_speedup_vs_numpy`; and in PyTorch 2 on the
//!   CPU, one thread, the forward in `torch.inference_mode()` (`lab/bench/torch_policy.py`),
//!   keys `torch_actor_forward_b1_us`, `torch_ddpg_update_round_ms`, the ratios
//!   `actor_speedup_vs_torch` (target 8x) and `ddpg_speedup_vs_torch`, `torch_version`.
//!
//! The PyTorch and VMAS baselines run with `--torch-python PATH`, default the workspace's
//! `.venv-bench/bin/python` (`scripts/bench-venv` makes it: pinned torch, vmas and numpy from
//! `lab/bench/requirements-bench.txt`; too large for `scripts/test`). Without it, or without
//! torch or vmas in it, their figures are `null` with a `"torch_error"` / `"vmas_error"` string,
//! not a failure.
//! - [`Bench::Cp`] ([`cp`]): the groundstation's CP event loop (embedded default config, `set`
//!   high-level policy) in-process on its own thread, 200 simulated UAVs over loopback UDP at
//!   10 Hz; keys `cp_step_{p50,p99,max}_us` (last observation read to last `a_c` sent, timed by
//!   the CP), `cp_steps`, `cp_cpu_percent`, the UAV-side round trip; the same 200 UAVs each also
//!   uploading an `HMAAC_COORDINATION_GRADIENT` every step (`cp_grad_*`, with
//!   `cp_grad_gradients_{sent,applied,dropped}`); and the same with 6 UAVs (`cp_n6_*`). Target:
//!   p99 under 2 ms.
//!
//! - [`Bench::Train`] ([`train`]): `lab train --algo hmaac` in-process, `--agents` (default 6)
//!   UAVs, p = 0.3, the config's horizon, with the config's `[net]` and, in the same run, the
//!   paper's preset (`config/paper.toml`, the learner the issue's "today" was measured on); keys
//!   `train_agent_steps_per_s` (median of 3 timed episodes after a first untimed one) with
//!   `_min` / `_max`, `paper_train_agent_steps_per_s` likewise, and `train_speedup_vs_paper`.
//!
//! - [`Bench::Sitl`] ([`sitl`]): the sitl runtime in-process with 200 vehicles at speed 1 on
//!   127.0.0.1, nobody connected; keys `sitl_realtime_factor`, `sitl_load` (the simulation
//!   thread's working share), `sitl_behind_events`, `sitl_cpu_percent` with `_min` / `_max`
//!   over three windows and per thread (`sitl_{sim,send,net}_cpu_percent`). Target: real time
//!   with margin.
//!
//! `lab bench --scaling --out DIR` measures how each cost grows with the work instead
//! ([`scaling`]): world step, UAV-UAV contacts (all pairs and the spatial hash), CP decision,
//! sitl physics and training vs N, as `DIR/scaling.csv` and log-log PNGs with fitted exponents.
//!
//! `--reps K` (default 3) repeats everything K times and reports the median of each figure with
//! `KEY_min` / `KEY_max` ([`run_repeated`]); the table shows `median [min .. max]`.
//!
//! Without `--only` every bench runs. `--json` prints exactly one JSON object on stdout with
//! the figures of every bench that ran; without it, a table. `--seconds` is the measured wall
//! time of each timed part (a warm-up of a quarter of it comes first).
//!
//! A hidden developer option, `lab bench --only quad --vehicles N --trace-json STEPS`, prints
//! the mission's trajectory instead of timing it ([`quad::trace`]); the parity test
//! `tests/interop/test_quad_baseline.py` compares it with the NumPy model's.
//!
//! A new bench adds a [`Bench`] variant, a module, and an arm in [`run`] that adds its figures
//! to the [`Report`].

pub mod alloc_count;
pub mod cp;
pub mod policy;
pub mod python;
pub mod quad;
pub mod scaling;
pub mod sitl;
mod threads;
pub mod train;
pub mod world;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use ::world::WorldConfig;
use anyhow::Result;
use serde_json::{Map, Value};
use task::TaskConfig;

/// The benches `--only` can pick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Bench {
    /// Quadrotor physics + PX4 cascade, and the NumPy baseline of the same model.
    Quad,
    /// The kinematic search world: 6 UAVs, world step and every observation, one thread.
    World,
    /// The UAV actor forward and a round of DDPG updates, and the NumPy baseline of both.
    Policy,
    /// The groundstation's CP loop against 200 simulated UAVs over loopback UDP at 10 Hz.
    Cp,
    /// HMAAC training throughput with the config's learner beside the paper's preset.
    Train,
    /// The sitl runtime with 200 vehicles at speed 1: real-time factor and CPU per thread.
    Sitl,
}

impl Bench {
    /// Every bench, in the order a plain `lab bench` runs them.
    pub const ALL: [Bench; 6] = [
        Bench::Quad,
        Bench::World,
        Bench::Policy,
        Bench::Cp,
        Bench::Train,
        Bench::Sitl,
    ];

    /// The name used in tables.
    pub fn name(self) -> &'static str {
        match self {
            Bench::Quad => "quad",
            Bench::World => "world",
            Bench::Policy => "policy",
            Bench::Cp => "cp",
            Bench::Train => "train",
            Bench::Sitl => "sitl",
        }
    }
}

/// Settings shared by the benches.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Measured wall time of each timed part, s.
    pub seconds: f64,
    /// Fleet size of the vehicle (quadrotor) benches.
    pub vehicles: usize,
    /// Team size of the world bench.
    pub agents: usize,
    /// The task the world bench runs.
    pub task: TaskConfig,
    /// The world the world bench runs.
    pub world: WorldConfig,
    /// The whole lab config (the training bench's learner).
    pub config: crate::config::Config,
    /// Interpreter for the Python baselines.
    pub python: PathBuf,
    /// Interpreter with PyTorch and VMAS for the PyTorch and VMAS baselines (`--torch-python`,
    /// default [`default_torch_python`]); `None`: those baselines are skipped, with
    /// [`missing_torch_python`] as the reason.
    pub torch_python: Option<PathBuf>,
    /// The cp bench's CP and simulated UAVs each on its own core ([`cp::Cores`]); `false`
    /// (`--no-pin`): wherever the scheduler puts them.
    pub pin: bool,
}

/// The workspace root (where `Cargo.lock` and `.venv` live), from this crate's manifest dir.
pub fn workspace_root() -> PathBuf {
    let lab = Path::new(env!("CARGO_MANIFEST_DIR"));
    lab.parent().unwrap_or(lab).to_path_buf()
}

/// `<workspace>/.venv/bin/python` when it exists, else `python3` from `PATH`.
pub fn default_python() -> PathBuf {
    let venv = workspace_root().join(".venv").join("bin").join("python");
    if venv.exists() {
        venv
    } else {
        PathBuf::from("python3")
    }
}

/// `<workspace>/.venv-bench/bin/python` (made by `scripts/bench-venv`) when it exists.
pub fn default_torch_python() -> Option<PathBuf> {
    let venv = workspace_root()
        .join(".venv-bench")
        .join("bin")
        .join("python");
    venv.exists().then_some(venv)
}

/// Why the PyTorch and VMAS baselines did not run when no interpreter was found.
pub fn missing_torch_python() -> String {
    format!(
        "no interpreter with torch and vmas: {} does not exist (scripts/bench-venv makes it) and \
         no --torch-python PATH was given",
        workspace_root()
            .join(".venv-bench")
            .join("bin")
            .join("python")
            .display()
    )
}

/// Runs `run` with the PyTorch interpreter, or says why there is none.
fn with_torch_python(
    options: &Options,
    run: impl FnOnce(&Path) -> python::PythonOutcome,
) -> python::PythonOutcome {
    match &options.torch_python {
        Some(python) => run(python),
        None => python::PythonOutcome {
            python: String::new(),
            result: Err(missing_torch_python()),
        },
    }
}

/// The interpreter of a baseline's outcome as JSON: `null` when there was none.
fn python_value(outcome: &python::PythonOutcome) -> Value {
    if outcome.python.is_empty() {
        Value::Null
    } else {
        outcome.python.clone().into()
    }
}

/// `lab/bench/torch_policy.py`.
pub fn torch_policy_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench")
        .join("torch_policy.py")
}

/// `lab/bench/vmas_world.py`.
pub fn vmas_world_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench")
        .join("vmas_world.py")
}

/// `lab/bench/quad_numpy.py`.
pub fn quad_numpy_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench")
        .join("quad_numpy.py")
}

/// `lab/bench/ddpg_numpy.py`.
pub fn ddpg_numpy_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench")
        .join("ddpg_numpy.py")
}

/// One line of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Which bench.
    pub bench: &'static str,
    /// The figure's JSON key.
    pub key: String,
    /// The value as shown.
    pub value: String,
    /// What it means / how it was obtained.
    pub note: String,
}

/// Everything the benches measured: one flat JSON object and the same as table rows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    /// The JSON object `--json` prints.
    pub figures: Map<String, Value>,
    /// The table rows.
    pub rows: Vec<Row>,
}

impl Report {
    fn row(&mut self, bench: Bench, key: &str, value: String, note: String) {
        self.rows.push(Row {
            bench: bench.name(),
            key: key.to_owned(),
            value,
            note,
        });
    }

    /// The figures as one line of JSON.
    pub fn json(&self) -> String {
        Value::Object(self.figures.clone()).to_string()
    }

    /// The figures as a plain-text table.
    pub fn table(&self) -> String {
        let key_width = self.rows.iter().map(|r| r.key.len()).max().unwrap_or(0);
        let value_width = self.rows.iter().map(|r| r.value.len()).max().unwrap_or(0);
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{:<6} {:<key_width$}  {:>value_width$}  note",
            "bench", "figure", "value"
        );
        for r in &self.rows {
            let _ = writeln!(
                out,
                "{:<6} {:<key_width$}  {:>value_width$}  {}",
                r.bench, r.key, r.value, r.note
            );
        }
        out
    }
}

/// Runs `only` (or every bench) `reps` times and reports each number as the median over the
/// repetitions, with `KEY_min` / `KEY_max` where they differ (the spread), and `reps`. Every
/// repetition runs each bench's Rust side and its baseline one after the other, so a ratio
/// (`speedup_vs_numpy`, ...) is the median of ratios measured side by side, not a ratio of two
/// lucky runs.
pub fn run_repeated(only: Option<Bench>, options: &Options, reps: usize) -> Result<Report> {
    let runs = (0..reps.max(1))
        .map(|_| run(only, options))
        .collect::<Result<Vec<_>>>()?;
    Ok(aggregate(&runs))
}

/// The median and spread of every number of `runs` (see [`run_repeated`]); text and other
/// values come from the first run.
pub fn aggregate(runs: &[Report]) -> Report {
    let Some(first) = runs.first() else {
        return Report::default();
    };
    let mut out = Report {
        figures: Map::new(),
        rows: Vec::with_capacity(first.rows.len()),
    };
    // (median, min, max) of the keys whose values are numbers in every run
    let mut spreads: std::collections::BTreeMap<&str, (f64, f64, f64)> = Default::default();
    for (key, value) in &first.figures {
        let values: Option<Vec<f64>> = runs
            .iter()
            .map(|r| r.figures.get(key).and_then(Value::as_f64))
            .collect();
        match values {
            Some(mut v) if value.is_number() => {
                v.sort_by(f64::total_cmp);
                let (lo, hi) = (v[0], v[v.len() - 1]);
                // the lower median for an even count: a value that was measured
                let median = v[(v.len() - 1) / 2];
                let integral = runs
                    .iter()
                    .all(|r| r.figures.get(key).is_some_and(|x| x.is_u64() || x.is_i64()));
                let number = |x: f64| -> Value {
                    if integral {
                        Value::from(x as i64)
                    } else {
                        Value::from(x)
                    }
                };
                out.figures.insert(key.clone(), number(median));
                if lo != hi && !key.ends_with("_min") && !key.ends_with("_max") {
                    out.figures.insert(format!("{key}_min"), number(lo));
                    out.figures.insert(format!("{key}_max"), number(hi));
                    spreads.insert(key, (median, lo, hi));
                }
            }
            _ => {
                out.figures.insert(key.clone(), value.clone());
            }
        }
    }
    out.figures.insert("reps".into(), runs.len().into());
    for row in &first.rows {
        let mut row = row.clone();
        if let Some(&(median, lo, hi)) = spreads.get(row.key.as_str()) {
            row.value = format!("{} [{} .. {}]", short(median), short(lo), short(hi));
        }
        out.rows.push(row);
    }
    out
}

/// Four significant digits, without exponent for everyday magnitudes.
fn short(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{x:.3e}")
    } else if a >= 100.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.4}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_owned()
    }
}

/// Runs `only` (or every bench) with `options`, once.
pub fn run(only: Option<Bench>, options: &Options) -> Result<Report> {
    let mut report = Report::default();
    let benches: Vec<Bench> = only.map_or_else(|| Bench::ALL.to_vec(), |b| vec![b]);
    for bench in benches {
        match bench {
            Bench::Quad => run_quad(&mut report, options)?,
            Bench::World => run_world(&mut report, options)?,
            Bench::Policy => run_policy(&mut report, options)?,
            Bench::Cp => run_cp(&mut report, options)?,
            Bench::Train => run_train(&mut report, options)?,
            Bench::Sitl => run_sitl(&mut report, options)?,
        }
    }
    Ok(report)
}

fn run_sitl(report: &mut Report, options: &Options) -> Result<()> {
    let b = Bench::Sitl;
    let m = sitl::measure(options.seconds)?;
    sitl::check_threads(&m)?;
    let p = m.summary.pacing;
    let f = &mut report.figures;
    f.insert("sitl_vehicles".into(), m.vehicles.into());
    f.insert("sitl_realtime_factor".into(), p.realtime_factor.into());
    f.insert("sitl_load".into(), p.load.into());
    f.insert("sitl_behind_events".into(), p.behind_events.into());
    f.insert("sitl_behind_s".into(), p.behind_s.into());
    f.insert("sitl_max_behind_ms".into(), (p.max_behind_s * 1e3).into());
    f.insert(
        "sitl_outbound_dropped".into(),
        m.summary.outbound_dropped.into(),
    );
    f.insert("sitl_send_failures".into(), m.summary.send_failures.into());
    let (med, lo, hi) = sitl::spread(&m.cpu);
    f.insert("sitl_cpu_percent".into(), med.into());
    f.insert("sitl_cpu_percent_min".into(), lo.into());
    f.insert("sitl_cpu_percent_max".into(), hi.into());
    report.row(
        b,
        "sitl_realtime_factor",
        format!("{:.4}", p.realtime_factor),
        format!(
            "{} vehicles, speed 1, simulated / wall time; behind {} times ({:.2} s, max {:.1} ms)",
            m.vehicles,
            p.behind_events,
            p.behind_s,
            p.max_behind_s * 1e3
        ),
    );
    report.row(
        b,
        "sitl_load",
        format!("{:.3}", p.load),
        "the simulation thread's working share of the wall time (margin 1 - load)".into(),
    );
    report.row(
        b,
        "sitl_cpu_percent",
        format!("{med:.1}"),
        format!(
            "every sitl thread, % of one core, median of {} windows (min {lo:.1}, max {hi:.1})",
            m.cpu.len()
        ),
    );
    for (name, per) in &m.per_thread {
        let key = format!(
            "sitl_{}_cpu_percent",
            name.trim_start_matches("sitl-").replace('-', "_")
        );
        let (med, lo, hi) = sitl::spread(per);
        report.figures.insert(key.clone(), med.into());
        report.row(
            b,
            &key,
            format!("{med:.1}"),
            format!("thread {name}, min {lo:.1}, max {hi:.1}"),
        );
    }
    report.row(
        b,
        "sitl_outbound_dropped",
        m.summary.outbound_dropped.to_string(),
        format!(
            "datagrams the sender thread could not keep up with; {} sends failed",
            m.summary.send_failures
        ),
    );
    Ok(())
}

fn run_policy(report: &mut Report, options: &Options) -> Result<()> {
    let b = Bench::Policy;
    let net = ::policy::NetConfig::default();
    let obs_dim = task::ObservationBuilder::new(&options.task).layout().len();
    let m = policy::measure(&net, obs_dim, options.seconds)?;
    let f = &mut report.figures;
    f.insert("actor_forward_b1_us".into(), m.actor_forward_b1_us.into());
    f.insert("ddpg_update_round_ms".into(), m.ddpg_update_round_ms.into());
    f.insert(
        "ddpg_update_round_2threads_ms".into(),
        m.ddpg_update_round_2threads_ms.into(),
    );
    f.insert("actor_input_dim".into(), m.actor_input_dim.into());
    f.insert("critic_state_dim".into(), m.critic_state_dim.into());
    f.insert("action_dim".into(), m.action_dim.into());
    f.insert("ddpg_batch_size".into(), m.batch_size.into());
    f.insert("ddpg_agents".into(), m.agents.into());
    f.insert("actor_simd_level".into(), m.simd_level.into());
    f.insert(
        "actor_forward_samples".into(),
        m.actor_forward_samples.into(),
    );
    f.insert("ddpg_rounds".into(), m.ddpg_rounds.into());
    f.insert("ddpg_rounds_2threads".into(), m.ddpg_rounds_2threads.into());
    report.row(
        b,
        "actor_forward_b1_us",
        format!("{:.2}", m.actor_forward_b1_us),
        format!(
            "Rust FrozenActor::act, {} -> {:?} -> {}, batch 1, {} kernels, median of {} samples \
             of {} calls",
            m.actor_input_dim,
            net.actor_hidden,
            m.action_dim,
            m.simd_level,
            m.actor_forward_samples,
            policy::FORWARD_CALLS_PER_SAMPLE,
        ),
    );
    report.row(
        b,
        "ddpg_update_round_ms",
        format!("{:.2}", m.ddpg_update_round_ms),
        format!(
            "{} UavLearner::update at minibatch {} one after the other, 1 thread, median of {} \
             rounds",
            m.agents, m.batch_size, m.ddpg_rounds,
        ),
    );
    report.row(
        b,
        "ddpg_update_round_2threads_ms",
        format!("{:.2}", m.ddpg_update_round_2threads_ms),
        format!(
            "the same round on 2 threads (std::thread::scope per round, as lab train), median of \
             {} rounds",
            m.ddpg_rounds_2threads
        ),
    );

    let np = policy::numpy(
        &options.python,
        &ddpg_numpy_script(),
        &net,
        obs_dim,
        options.seconds,
    );
    let f = &mut report.figures;
    f.insert("numpy_python".into(), np.python.clone().into());
    match (
        np.figure("numpy_actor_forward_b1_us"),
        np.figure("numpy_ddpg_update_round_ms"),
        &np.result,
    ) {
        (Some(actor_us), Some(round_ms), Ok(details)) => {
            let actor_ratio = actor_us / m.actor_forward_b1_us;
            let round_ratio = round_ms / m.ddpg_update_round_ms;
            f.insert("numpy_actor_forward_b1_us".into(), actor_us.into());
            f.insert("numpy_ddpg_update_round_ms".into(), round_ms.into());
            f.insert("actor_speedup_vs_numpy".into(), actor_ratio.into());
            f.insert("ddpg_speedup_vs_numpy".into(), round_ratio.into());
            for (k, v) in policy::numpy_details(Some(details)) {
                f.insert(k.into(), v);
            }
            let version = details
                .get("numpy_version")
                .and_then(Value::as_str)
                .unwrap_or("?")
                .to_owned();
            report.row(
                b,
                "numpy_actor_forward_b1_us",
                format!("{actor_us:.2}"),
                format!(
                    "NumPy {version} ({}), same actor, float32, 1 BLAS thread; NumPy / Rust = \
                     {actor_ratio:.2} (actor_speedup_vs_numpy)",
                    np.python
                ),
            );
            report.row(
                b,
                "numpy_ddpg_update_round_ms",
                format!("{round_ms:.2}"),
                format!(
                    "NumPy, same networks, minibatch draw, Adam and soft updates, 1 thread; \
                     NumPy / Rust (1 thread) = {round_ratio:.2} (ddpg_speedup_vs_numpy)"
                ),
            );
        }
        (_, _, result) => {
            let reason = match result {
                Err(reason) => reason.clone(),
                Ok(_) => "the script printed no figures".to_owned(),
            };
            for key in [
                "numpy_actor_forward_b1_us",
                "numpy_ddpg_update_round_ms",
                "actor_speedup_vs_numpy",
                "ddpg_speedup_vs_numpy",
            ] {
                f.insert(key.into(), Value::Null);
            }
            f.insert("numpy_policy_error".into(), reason.clone().into());
            report.row(
                b,
                "numpy_ddpg_update_round_ms",
                "n/a".into(),
                format!("NumPy baseline not run: {reason}"),
            );
        }
    }

    let outcome = with_torch_python(options, |python| {
        policy::torch(
            python,
            &torch_policy_script(),
            &net,
            obs_dim,
            options.seconds,
            false,
        )
    });
    add_torch_policy(report, &m, &outcome);
    Ok(())
}

/// The PyTorch figures of the policy bench and their ratios to `m`, or `null`s and
/// `torch_error`.
fn add_torch_policy(report: &mut Report, m: &policy::Measurement, outcome: &python::PythonOutcome) {
    let b = Bench::Policy;
    let f = &mut report.figures;
    f.insert("torch_python".into(), python_value(outcome));
    f.insert(
        "actor_target_speedup_vs_torch".into(),
        policy::TARGET_ACTOR_SPEEDUP_VS_TORCH.into(),
    );
    match (
        outcome.figure("torch_actor_forward_b1_us"),
        outcome.figure("torch_ddpg_update_round_ms"),
        &outcome.result,
    ) {
        (Some(actor_us), Some(round_ms), Ok(details)) => {
            let actor_ratio = actor_us / m.actor_forward_b1_us;
            let round_ratio = round_ms / m.ddpg_update_round_ms;
            f.insert("torch_actor_forward_b1_us".into(), actor_us.into());
            f.insert("torch_ddpg_update_round_ms".into(), round_ms.into());
            f.insert("actor_speedup_vs_torch".into(), actor_ratio.into());
            f.insert("ddpg_speedup_vs_torch".into(), round_ratio.into());
            for key in policy::TORCH_DETAIL_KEYS {
                if let Some(v) = details.get(key) {
                    f.insert(key.into(), v.clone());
                }
            }
            let version = details
                .get("torch_version")
                .and_then(Value::as_str)
                .unwrap_or("?")
                .to_owned();
            report.row(
                b,
                "torch_actor_forward_b1_us",
                format!("{actor_us:.2}"),
                format!(
                    "PyTorch {version} ({}), same actor, float32, CPU, 1 thread, \
                     torch.inference_mode()",
                    outcome.python,
                ),
            );
            report.row(
                b,
                "actor_speedup_vs_torch",
                format!("{actor_ratio:.2}"),
                format!(
                    "PyTorch / Rust batch-1 actor forward, one after the other; target >= {:.0}",
                    policy::TARGET_ACTOR_SPEEDUP_VS_TORCH
                ),
            );
            report.row(
                b,
                "torch_ddpg_update_round_ms",
                format!("{round_ms:.2}"),
                "PyTorch, same networks, minibatch draw, torch.optim.Adam and soft updates, 1 \
                 thread"
                    .into(),
            );
            report.row(
                b,
                "ddpg_speedup_vs_torch",
                format!("{round_ratio:.2}"),
                "PyTorch / Rust (1 thread) update round, one after the other".into(),
            );
        }
        (_, _, result) => {
            let reason = match result {
                Err(reason) => reason.clone(),
                Ok(_) => "the script printed no figures".to_owned(),
            };
            for key in [
                "torch_actor_forward_b1_us",
                "torch_ddpg_update_round_ms",
                "actor_speedup_vs_torch",
                "ddpg_speedup_vs_torch",
            ] {
                f.insert(key.into(), Value::Null);
            }
            f.insert("torch_error".into(), reason.clone().into());
            report.row(
                b,
                "torch_actor_forward_b1_us",
                "n/a".into(),
                format!("PyTorch baseline not run: {reason}"),
            );
        }
    }
}

/// The VMAS figures of the world bench and their ratio to `m`, or `null`s and `vmas_error`.
fn add_vmas_world(report: &mut Report, m: &world::Measurement, outcome: &python::PythonOutcome) {
    let b = Bench::World;
    let f = &mut report.figures;
    f.insert("vmas_python".into(), python_value(outcome));
    f.insert(
        "world_target_speedup_vs_vmas".into(),
        world::TARGET_SPEEDUP_VS_VMAS.into(),
    );
    match (outcome.figure("vmas_env_steps_per_s"), &outcome.result) {
        (Some(rate), Ok(details)) => {
            let ratio = m.env_steps_per_s / rate;
            f.insert("vmas_env_steps_per_s".into(), rate.into());
            f.insert("world_speedup_vs_vmas".into(), ratio.into());
            for key in world::VMAS_DETAIL_KEYS {
                if let Some(v) = details.get(key) {
                    f.insert(key.into(), v.clone());
                }
            }
            if let Some(v) = details.get("torch_version") {
                f.insert("vmas_torch_version".into(), v.clone());
            }
            let text = |k: &str| {
                details.get(k).map_or_else(
                    || "?".to_owned(),
                    |v| v.as_str().map_or(v.to_string(), str::to_owned),
                )
            };
            report.row(
                b,
                "vmas_env_steps_per_s",
                format!("{rate:.3e}"),
                format!(
                    "VMAS {} (torch {}, {}), {} with {} agents, {} vectorised envs, CPU, 1 thread, \
                     random continuous actions, vectorised step {} ms",
                    text("vmas_version"),
                    text("torch_version"),
                    outcome.python,
                    text("vmas_scenario"),
                    text("vmas_agents"),
                    text("vmas_envs"),
                    details
                        .get("vmas_step_ms")
                        .and_then(Value::as_f64)
                        .map_or_else(|| "?".to_owned(), |ms| format!("{ms:.1}")),
                ),
            );
            report.row(
                b,
                "world_speedup_vs_vmas",
                format!("{ratio:.2}"),
                format!(
                    "Rust / VMAS env-steps/s, same machine, one after the other; target >= {:.0}x",
                    world::TARGET_SPEEDUP_VS_VMAS
                ),
            );
        }
        (_, result) => {
            let reason = match result {
                Err(reason) => reason.clone(),
                Ok(_) => "the script printed no figures".to_owned(),
            };
            f.insert("vmas_env_steps_per_s".into(), Value::Null);
            f.insert("world_speedup_vs_vmas".into(), Value::Null);
            f.insert("vmas_error".into(), reason.clone().into());
            report.row(
                b,
                "vmas_env_steps_per_s",
                "n/a".into(),
                format!("VMAS baseline not run: {reason}"),
            );
        }
    }
}

fn run_cp(report: &mut Report, options: &Options) -> Result<()> {
    let b = Bench::Cp;
    let config = groundstation::config::Config::embedded()
        .map_err(|e| anyhow::anyhow!("the groundstation's embedded config: {e}"))?;
    for (prefix, uavs, gradients) in [
        ("cp", cp::UAVS, false),
        ("cp_grad", cp::UAVS, true),
        ("cp_n6", cp::BASELINE_UAVS, false),
    ] {
        let m = cp::measure(&config, uavs, options.seconds, gradients, options.pin)?;
        let f = &mut report.figures;
        let key = |k: &str| format!("{prefix}_{k}");
        f.insert(key("uavs"), m.uavs.into());
        f.insert(key("rate_hz"), m.rate_hz.into());
        f.insert(key("high_level"), m.high_level.into());
        f.insert(key("steps"), m.steps.into());
        f.insert(key("deadline_steps"), m.deadline_steps.into());
        f.insert(key("step_p50_us"), m.step_p50_us.into());
        f.insert(key("step_p99_us"), m.step_p99_us.into());
        f.insert(key("step_p999_us"), m.step_p999_us.into());
        f.insert(key("step_max_us"), m.step_max_us.into());
        f.insert(key("step_mean_us"), m.step_mean_us.into());
        if let Some(allocs) = m.allocs_per_step {
            f.insert(key("allocs_per_step"), allocs.into());
        }
        if let Some((minor, major)) = m.faults_per_step {
            f.insert(key("minor_faults_per_step"), minor.into());
            f.insert(key("major_faults_per_step"), major.into());
        }
        f.insert(key("coordinate_p50_us"), m.coordinate_p50_us.into());
        f.insert(key("coordinate_p99_us"), m.coordinate_p99_us.into());
        f.insert(key("send_p50_us"), m.send_p50_us.into());
        f.insert(key("send_p99_us"), m.send_p99_us.into());
        f.insert(key("broadcast_p50_us"), m.broadcast_p50_us.into());
        f.insert(key("broadcast_p99_us"), m.broadcast_p99_us.into());
        f.insert(key("datagrams_per_step"), m.datagrams_per_step.into());
        f.insert(
            key("cores"),
            m.cores.map_or(
                Value::Null,
                |c| serde_json::json!({ "cp": c.cp, "uavs": c.uavs }),
            ),
        );
        if let Some(p) = m.preemptions_per_step {
            f.insert(key("preemptions_per_step"), p.into());
        }
        f.insert(key("roundtrip_p50_us"), m.roundtrip_p50_us.into());
        f.insert(key("roundtrip_p99_us"), m.roundtrip_p99_us.into());
        f.insert(key("unanswered_steps"), m.unanswered_steps.into());
        f.insert(key("cpu_percent"), m.cpu_percent.into());
        f.insert(key("measured_wall_s"), m.measured_s.into());
        if gradients {
            f.insert(key("gradients_sent"), m.gradients_sent.into());
            f.insert(key("gradients_applied"), m.gradients_applied.into());
            f.insert(key("gradients_dropped"), m.gradients_dropped.into());
        }
        if prefix == "cp" {
            f.insert("cp_target_p99_us".into(), cp::TARGET_P99_US.into());
        }
        report.row(
            b,
            &key("step_p99_us"),
            format!("{:.0}", m.step_p99_us),
            format!(
                "{} UAVs at {} Hz over loopback UDP{}, CP ({} policy) on its own thread: last \
                 observation read -> last a_c sent, p50 {:.0} us, p99 {:.0} us, max {:.0} us over \
                 {} steps ({} at the deadline); of the p50: policy output at {:.0} us, then {:.0} \
                 us to encode and send every a_c; target p99 < {:.0} us",
                m.uavs,
                m.rate_hz,
                if gradients {
                    format!(
                        ", each also uploading a gradient per step ({} sent, {} applied, {} \
                         dropped by the CP)",
                        m.gradients_sent, m.gradients_applied, m.gradients_dropped
                    )
                } else {
                    String::new()
                },
                m.high_level,
                m.step_p50_us,
                m.step_p99_us,
                m.step_max_us,
                m.steps,
                m.deadline_steps,
                m.coordinate_p50_us,
                m.send_p50_us,
                cp::TARGET_P99_US,
            ),
        );
        report.row(
            b,
            &key("broadcast_p99_us"),
            format!("{:.0}", m.broadcast_p99_us),
            format!(
                "trigger -> the step's last datagram sent (the team-map blocks after the \
                 actions), p50 {:.0} us; {:.0} datagrams per step; {}",
                m.broadcast_p50_us,
                m.datagrams_per_step,
                m.cores.map_or_else(
                    || "CP and UAVs where the scheduler put them".to_owned(),
                    |c| format!("CP on core {}, UAVs on core {}", c.cp, c.uavs)
                ),
            ),
        );
        report.row(
            b,
            &key("roundtrip_p50_us"),
            format!("{:.0}", m.roundtrip_p50_us),
            format!(
                "UAV side: last observation sent -> the last UAV's a_c received, p99 {:.0} us; {} \
                 steps unanswered",
                m.roundtrip_p99_us, m.unanswered_steps
            ),
        );
        report.row(
            b,
            &key("step_p999_us"),
            format!("{:.0}", m.step_p999_us),
            format!(
                "p99.9 of the same {} steps (with fewer than 1000 steps, one of the largest)",
                m.steps
            ),
        );
        report.row(
            b,
            &key("cpu_percent"),
            m.cpu_percent
                .map_or_else(|| "n/a".into(), |c| format!("{c:.1}")),
            format!(
                "CP thread CPU time over the {:.1} s window, % of one core",
                m.measured_s
            ),
        );
        if let Some(p) = m.preemptions_per_step {
            report.row(
                b,
                &key("preemptions_per_step"),
                format!("{p:.2}"),
                format!(
                    "the CP thread's involuntary context switches per measured step (preempted \
                     while it could run: the machine's share of the tail); of the step, the \
                     sends' p50 {:.0} us, p99 {:.0} us",
                    m.send_p50_us, m.send_p99_us
                ),
            );
        }
        if let Some((minor, major)) = m.faults_per_step {
            report.row(
                b,
                &key("minor_faults_per_step"),
                format!("{minor:.2}"),
                format!("the CP thread's page faults per measured step (major {major:.2})"),
            );
        }
        if let Some(allocs) = m.allocs_per_step {
            report.row(
                b,
                &key("allocs_per_step"),
                format!("{allocs:.1}"),
                "the CP thread's heap allocations per measured step (decoding, the step, the \
                 sends, the gradients)"
                    .into(),
            );
        }
    }
    Ok(())
}

fn run_train(report: &mut Report, options: &Options) -> Result<()> {
    let b = Bench::Train;
    let m = train::measure(&options.config, options.agents, 3)?;
    let f = &mut report.figures;
    let (d, p) = (m.default.median(), m.paper.median());
    let ((dlo, dhi), (plo, phi)) = (m.default.range(), m.paper.range());
    f.insert("train_agent_steps_per_s".into(), d.into());
    f.insert("train_agent_steps_per_s_min".into(), dlo.into());
    f.insert("train_agent_steps_per_s_max".into(), dhi.into());
    f.insert("paper_train_agent_steps_per_s".into(), p.into());
    f.insert("paper_train_agent_steps_per_s_min".into(), plo.into());
    f.insert("paper_train_agent_steps_per_s_max".into(), phi.into());
    f.insert("train_speedup_vs_paper".into(), (d / p).into());
    f.insert("train_agents".into(), m.agents.into());
    report.row(
        b,
        "train_agent_steps_per_s",
        format!("{d:.0}"),
        format!(
            "HMAAC, {} UAVs, {}-step episodes, p = 0.3, the config's [net]; median of 3 episodes \
             (range {dlo:.0}..{dhi:.0})",
            m.agents, m.horizon
        ),
    );
    report.row(
        b,
        "paper_train_agent_steps_per_s",
        format!("{p:.0}"),
        format!(
            "the same with config/paper.toml (one learner per UAV, 1 update per UAV per step); \
             range {plo:.0}..{phi:.0}; ratio {:.2}",
            d / p
        ),
    );
    Ok(())
}

fn run_world(report: &mut Report, options: &Options) -> Result<()> {
    let b = Bench::World;
    let m = world::measure(
        &options.world,
        &options.task,
        options.agents,
        options.seconds,
    )?;
    let f = &mut report.figures;
    f.insert("world_env_steps_per_s".into(), m.env_steps_per_s.into());
    f.insert("world_agent_steps_per_s".into(), m.agent_steps_per_s.into());
    f.insert("world_agents".into(), m.agents.into());
    f.insert("world_horizon_steps".into(), m.horizon_steps.into());
    f.insert("world_observation_len".into(), m.observation_len.into());
    f.insert("world_measured_wall_s".into(), m.measured_s.into());
    f.insert("world_measured_env_steps".into(), m.measured_steps.into());
    f.insert("world_measured_resets".into(), m.measured_resets.into());
    let s = m.split;
    for (key, ns) in [
        ("world_policy_ns_per_env_step", s.policy_ns),
        ("world_step_ns_per_env_step", s.step_ns),
        ("world_reset_ns_per_env_step", s.reset_ns),
        ("world_observe_ns_per_env_step", s.observe_ns),
    ] {
        f.insert(key.into(), ns.into());
    }
    f.insert(
        "world_target_env_steps_per_s".into(),
        world::TARGET_ENV_STEPS_PER_S.into(),
    );
    report.row(
        b,
        "world_env_steps_per_s",
        format!("{:.3e}", m.env_steps_per_s),
        format!(
            "Rust, {} UAVs, kinematic world step + {} observations of {} floats per step, random \
             walk, reset every {} steps, 1 thread, {:.2} s measured; target {:.1e}",
            m.agents,
            m.agents,
            m.observation_len,
            m.horizon_steps,
            m.measured_s,
            world::TARGET_ENV_STEPS_PER_S,
        ),
    );
    report.row(
        b,
        "world_agent_steps_per_s",
        format!("{:.3e}", m.agent_steps_per_s),
        format!("{} x world_env_steps_per_s", m.agents),
    );
    report.row(
        b,
        "world_split_ns_per_env_step",
        format!("{:.0}", s.policy_ns + s.step_ns + s.reset_ns + s.observe_ns),
        format!(
            "policy+scaling {:.0}, World::step {:.0}, resets {:.0}, observations {:.0} (a second \
             pass with clock reads around each phase)",
            s.policy_ns, s.step_ns, s.reset_ns, s.observe_ns
        ),
    );
    let outcome = with_torch_python(options, |python| {
        world::vmas(
            python,
            &vmas_world_script(),
            m.agents,
            m.horizon_steps,
            options.seconds,
        )
    });
    add_vmas_world(report, &m, &outcome);
    Ok(())
}

fn run_quad(report: &mut Report, options: &Options) -> Result<()> {
    let b = Bench::Quad;
    let m = quad::measure(options.vehicles, options.seconds)?;
    let f = &mut report.figures;
    f.insert(
        "quad_vehicle_steps_per_s".into(),
        m.vehicle_steps_per_s.into(),
    );
    f.insert("vehicles".into(), m.vehicles.into());
    f.insert("physics_hz".into(), 1000.into());
    f.insert("quad_measured_wall_s".into(), m.measured_s.into());
    f.insert("quad_simulated_s".into(), m.simulated_s.into());
    f.insert(
        "quad_final_mean_altitude_m".into(),
        m.final_mean_altitude_m.into(),
    );
    report.row(
        b,
        "quad_vehicle_steps_per_s",
        format!("{:.3e}", m.vehicle_steps_per_s),
        format!(
            "Rust, {} vehicles, RK4 1 kHz + PX4 cascade, 1 thread, {:.2} s measured, {:.1} s \
             simulated",
            m.vehicles, m.measured_s, m.simulated_s
        ),
    );

    let np = quad::numpy(
        &options.python,
        &quad_numpy_script(),
        options.vehicles,
        options.seconds,
    );
    let f = &mut report.figures;
    f.insert("numpy_python".into(), np.python.clone().into());
    match &np.result {
        Ok(figure) => {
            let speedup = m.vehicle_steps_per_s / figure;
            f.insert("numpy_quad_vehicle_steps_per_s".into(), (*figure).into());
            f.insert("speedup_vs_numpy".into(), speedup.into());
            let details = np.details.as_ref();
            let get = |k: &str| details.and_then(|d| d.get(k)).cloned();
            for key in [
                "numpy_version",
                "numpy_measured_wall_s",
                "numpy_simulated_s",
            ] {
                if let Some(v) = get(key) {
                    f.insert(key.into(), v);
                }
            }
            let version = get("numpy_version")
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_else(|| "?".into());
            report.row(
                b,
                "numpy_quad_vehicle_steps_per_s",
                format!("{figure:.3e}"),
                format!(
                    "NumPy {version} ({}), same model and mission, vectorised over vehicles",
                    np.python
                ),
            );
            report.row(
                b,
                "speedup_vs_numpy",
                format!("{speedup:.1}x"),
                "Rust / NumPy, same machine, one after the other".into(),
            );
        }
        Err(reason) => {
            f.insert("numpy_quad_vehicle_steps_per_s".into(), Value::Null);
            f.insert("speedup_vs_numpy".into(), Value::Null);
            f.insert("numpy_error".into(), reason.clone().into());
            report.row(
                b,
                "numpy_quad_vehicle_steps_per_s",
                "n/a".into(),
                format!("NumPy baseline not run: {reason}"),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(rate: f64, ratio: f64, count: u64) -> Report {
        let mut r = Report::default();
        r.figures.insert("rate".into(), rate.into());
        r.figures.insert("speedup".into(), ratio.into());
        r.figures.insert("vehicles".into(), count.into());
        r.figures.insert("python".into(), "p".into());
        r.row(Bench::Quad, "rate", format!("{rate}"), "note".into());
        r
    }

    #[test]
    fn repetitions_report_the_median_and_the_spread_of_each_number() {
        let a = aggregate(&[
            report(3.0, 9.0, 100),
            report(1.0, 7.0, 100),
            report(2.0, 8.0, 100),
        ]);
        assert_eq!(a.figures["rate"], 2.0);
        assert_eq!(
            (a.figures["rate_min"].clone(), a.figures["rate_max"].clone()),
            (1.0.into(), 3.0.into())
        );
        assert_eq!(a.figures["speedup"], 8.0);
        assert_eq!(
            a.figures["vehicles"], 100,
            "an unchanged count stays an integer, no spread"
        );
        assert!(!a.figures.contains_key("vehicles_min"));
        assert_eq!(a.figures["python"], "p");
        assert_eq!(a.figures["reps"], 3);
        assert_eq!(a.rows[0].value, "2 [1 .. 3]");
        // an even count takes the lower median (a measured value)
        let b = aggregate(&[report(1.0, 1.0, 1), report(5.0, 1.0, 1)]);
        assert_eq!(b.figures["rate"], 1.0);
        assert_eq!(short(12345.678), "12346");
        assert_eq!(short(2.06e6), "2.060e6");
        assert_eq!(short(4.57), "4.57");
    }
}
