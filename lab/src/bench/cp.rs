//! The `cp` bench: the real Coordination Point event loop (`groundstation::runtime::run` with
//! the HMAAC coordinator and the groundstation's embedded default config, so the `set`
//! high-level policy) on its own thread and tokio runtime, bound to `127.0.0.1:0`, against
//! simulated UAVs over loopback UDP.
//!
//! # The simulated UAVs
//!
//! [`UAVS`] (200) plain UDP sockets on `127.0.0.1`, one per UAV, driven from the bench thread at
//! [`RATE_HZ`] (10 Hz): every period each UAV sends its `HMAAC_OBSERVATION` for the step
//! (4 scalars and a 7x7x3 grid, random but fixed per UAV, encoded with its own
//! `msg::codec::Encoder`, system id `i + 1`), all in one burst (the worst case: every UAV
//! reports at the same instant). UAV `N - 1`, which the CP serves last, waits for its
//! `HMAAC_COORDINATION`; the others' replies are drained before the next step.
//!
//! With gradients (the `cp_grad_*` run), every UAV then also uploads an
//! `HMAAC_COORDINATION_GRADIENT` for the step it was just served (`k` values, random but fixed
//! per UAV), all in one burst right after the replies, so they reach the CP in the idle time
//! before the next step's observations, as an onboard's gradient does (it follows its action).
//!
//! # Figures
//!
//! - `cp_step_{p50,p99,max}_us`: per step, on the CP, from the step's trigger (the datagram that
//!   completed the step read off the socket, decoding included; or the deadline firing) to the
//!   last `a_c` handed to the socket: [`groundstation::runtime::StepTiming::sent`], read from the
//!   CP's summary. `cp_coordinate_{p50,p99}_us` is the part up to the policy's output. The CP
//!   sends the actions first, in a batch of their own; the embedded config's team map
//!   (`share_team_map`) follows as one block to every UAV, and
//!   `cp_broadcast_{p50,p99}_us` times the step to that last datagram
//!   ([`groundstation::runtime::StepTiming::broadcast`]); `cp_datagrams_per_step` counts
//!   both kinds.
//! - The CP is built by `groundstation::app::coordinator`, as the groundstation serves.
//! - `cp_roundtrip_{p50,p99}_us`: seen from the UAVs, from the last observation's `send_to`
//!   returning to UAV `N - 1` reading its `a_c` (includes the CP reading the queued burst).
//! - `cp_cpu_percent`: the CP thread's CPU time over the measured window (from
//!   `/proc/self/task/<tid>/schedstat`, else `.../stat`), as a percentage of one core.
//! - The same 200 UAVs also uploading a gradient every step, keys `cp_grad_*`: the step time now
//!   includes whatever the CP does with the gradients inside the step, and `cp_grad_cpu_percent`
//!   whatever it does with them between steps; `cp_grad_gradients_{sent,applied,dropped}` count
//!   them (applied and dropped as the CP's summary reports).
//! - The same step with [`BASELINE_UAVS`] (6) UAVs, keys `cp_n6_*`, for context.
//!
//! Cores: the CP's thread and the simulated UAVs' thread each run alone on a core of their own
//! ([`Cores`]; `--no-pin` leaves them to the scheduler), since the UAVs stand for other
//! machines; `cp_cores` says which.
//!
//! Steps: the CP's first step always waits for its deadline (200 ms; it cannot know N yet), so
//! a warm-up of `max(`[`MIN_WARMUP_STEPS`]`, rate * seconds / 4)` steps comes first, then `max(`[`MIN_STEPS`]`, rate
//! * seconds)` measured steps (so `--seconds 60` measures 600).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::unistd::Pid;

use super::threads::{current_tid, thread_cpu, thread_faults, thread_switches};
use groundstation::config::Config;
use groundstation::runtime::{CpParams, CpSummary};
use msg::HmaacMessage;
use msg::codec::{Decoder, Encoder};
use msg::grid::PackedGrid;
use msg::ids::{ONBOARD_COMPONENT_ID, Target, VehicleId};
use msg::onboard_to_ground::{CoordinationGradient, Observation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// UAVs of the headline figure.
pub const UAVS: usize = 200;
/// UAVs of the baseline in the same run.
pub const BASELINE_UAVS: usize = 6;
/// Observation rate of every UAV, Hz.
pub const RATE_HZ: f64 = 10.0;
/// Fewest measured steps.
pub const MIN_STEPS: u64 = 5;
/// Fewest warm-up steps: the CP's caches (the gradient window's tapes, the row orders) are
/// filled and touched by then, so the window sees the steady state.
pub const MIN_WARMUP_STEPS: u64 = 30;
/// The target for `cp_step_p99_us`.
pub const TARGET_P99_US: f64 = 2000.0;
/// How long UAV `N - 1` waits for its action before the step counts as unanswered.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// Seed of the simulated observations.
pub const BENCH_SEED: u64 = 1;

/// What one run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Simulated UAVs.
    pub uavs: usize,
    /// Their observation rate, Hz.
    pub rate_hz: f64,
    /// The CP's high-level policy (`set` or `flat`).
    pub high_level: &'static str,
    /// Steps in the measured window that the CP timed.
    pub steps: usize,
    /// Of those, steps run at the deadline (an observation lost or late).
    pub deadline_steps: usize,
    /// Trigger to last `a_c` sent, us: median, 99th percentile, maximum, mean.
    pub step_p50_us: f64,
    /// See [`Self::step_p50_us`].
    pub step_p99_us: f64,
    /// See [`Self::step_p50_us`] (the 99.9th percentile: with fewer than 1000 steps, the
    /// largest but one or the largest).
    pub step_p999_us: f64,
    /// See [`Self::step_p50_us`].
    pub step_max_us: f64,
    /// See [`Self::step_p50_us`].
    pub step_mean_us: f64,
    /// Trigger to the policy's output, us: median and 99th percentile.
    pub coordinate_p50_us: f64,
    /// See [`Self::coordinate_p50_us`].
    pub coordinate_p99_us: f64,
    /// The policy's output to the last `a_c` sent (encoding and `send_to` of every action), us,
    /// median.
    pub send_p50_us: f64,
    /// UAV-side round trip, us: median and 99th percentile.
    pub roundtrip_p50_us: f64,
    /// See [`Self::roundtrip_p50_us`].
    pub roundtrip_p99_us: f64,
    /// Measured steps whose last action never reached UAV `N - 1`.
    pub unanswered_steps: u64,
    /// CP thread CPU time over the window, % of one core (`None` without `/proc`).
    pub cpu_percent: Option<f64>,
    /// The CP thread's minor and major page faults per measured step (`None` without
    /// `/proc`): the steady state should need none.
    pub faults_per_step: Option<(f64, f64)>,
    /// The CP thread's involuntary context switches per measured step (`None` without
    /// `/proc`): how often it was preempted while it could run (the machine's share of the
    /// tail, not the code's).
    pub preemptions_per_step: Option<f64>,
    /// The policy's output to the last `a_c` sent, us, 99th percentile (the kernel's sends).
    pub send_p99_us: f64,
    /// The CP thread's heap allocations per measured step (`None` where the counting
    /// allocator is not installed, [`super::alloc_count`]).
    pub allocs_per_step: Option<f64>,
    /// Trigger to the step's last datagram sent (the team-map blocks after the actions), us:
    /// median and 99th percentile.
    pub broadcast_p50_us: f64,
    /// See [`Self::broadcast_p50_us`].
    pub broadcast_p99_us: f64,
    /// Datagrams the CP sent per step over the run: actions and team-map blocks (and the
    /// team's actions with MAAC).
    pub datagrams_per_step: f64,
    /// The cores of the CP and of the simulated UAVs, when pinned ([`Cores`]).
    pub cores: Option<Cores>,
    /// Wall time of the measured window, s.
    pub measured_s: f64,
    /// Gradients the UAVs uploaded over the whole run (warm-up included; 0 without gradients).
    pub gradients_sent: u64,
    /// Of the gradients the CP received, accepted and dropped (its summary's counts).
    pub gradients_applied: u64,
    /// See [`Self::gradients_applied`].
    pub gradients_dropped: u64,
}

/// Nearest-rank percentile `p` (0..=1) of sorted `v`; 0 for none.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// Where the bench runs its two sides: the CP's thread on one core, the simulated UAVs' on
/// another. The UAVs stand for 200 other machines; left to the scheduler on a 2-core machine,
/// the UAV thread, woken by the step's last reply, is often put on the CP's core and preempts
/// it mid-step (about once a step, `cp_preemptions_per_step`), which charges the harness's
/// work to the CP's step. `--no-pin` measures that.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cores {
    /// The CP's core.
    pub cp: usize,
    /// The simulated UAVs' core.
    pub uavs: usize,
}

impl Cores {
    /// The last two cores this thread may run on (the first one tends to take the machine's
    /// interrupts), or `None` with fewer than two.
    pub fn pick() -> Option<Self> {
        let allowed = sched_getaffinity(Pid::from_raw(0)).ok()?;
        let usable: Vec<usize> = (0..CpuSet::count())
            .filter(|&c| allowed.is_set(c).unwrap_or(false))
            .collect();
        match usable[..] {
            [.., uavs, cp] => Some(Self { cp, uavs }),
            _ => None,
        }
    }
}

/// Keeps the calling thread on `core` until dropped, then gives it back the cores it had.
struct Pinned {
    before: CpuSet,
}

impl Pinned {
    fn to(core: usize) -> Result<Self> {
        let me = Pid::from_raw(0);
        let before = sched_getaffinity(me).context("this thread's cores")?;
        pin(core)?;
        Ok(Self { before })
    }
}

impl Drop for Pinned {
    fn drop(&mut self) {
        let _ = sched_setaffinity(Pid::from_raw(0), &self.before);
    }
}

/// Puts the calling thread on `core` alone.
fn pin(core: usize) -> Result<()> {
    let mut set = CpuSet::new();
    set.set(core).context("core index")?;
    sched_setaffinity(Pid::from_raw(0), &set).with_context(|| format!("pinning to core {core}"))
}

/// The CP thread: its address, its thread id, and how to stop it.
struct Cp {
    addr: SocketAddr,
    tid: Option<u32>,
    stop: tokio::sync::oneshot::Sender<()>,
    thread: std::thread::JoinHandle<Result<CpSummary>>,
}

impl Cp {
    /// Starts the CP of `config` (unsigned, on `127.0.0.1:0`) on its own thread (on `core`
    /// alone when given).
    fn start(config: &Config, core: Option<usize>) -> Result<Self> {
        if config.coordination_dim != config.net.coord_dim {
            bail!(
                "groundstation config: coordination_dim = {} but [net] coord_dim = {}",
                config.coordination_dim,
                config.net.coord_dim
            );
        }
        let (learner, obs_dim) = groundstation::app::fresh_learner(config);
        let coordinator = groundstation::app::coordinator(config, learner, obs_dim)
            .context("the CP's coordinator")?;
        let params = CpParams {
            // unsigned, so no replay state to keep
            replay_state_file: None,
            ..groundstation::app::params(config)
        };
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("cp".into())
            .spawn(move || -> Result<CpSummary> {
                super::alloc_count::track_this_thread();
                if let Some(core) = core {
                    pin(core)?;
                }
                let runtime = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .context("starting the CP's runtime")?;
                runtime.block_on(async move {
                    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0")
                        .await
                        .context("binding the CP socket")?;
                    let addr = socket.local_addr().context("the CP socket's address")?;
                    let _ = ready_tx.send((addr, current_tid()));
                    let shutdown = async move {
                        let _ = stop_rx.await;
                    };
                    groundstation::runtime::run(
                        socket,
                        params,
                        None,
                        0,
                        Box::new(coordinator),
                        shutdown,
                    )
                    .await
                    .context("running the CP")
                })
            })
            .context("spawning the CP thread")?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok((addr, tid)) => Ok(Self {
                addr,
                tid,
                stop,
                thread,
            }),
            Err(_) => match thread.join() {
                Ok(Err(e)) => Err(e),
                _ => bail!("the CP thread did not start"),
            },
        }
    }

    fn stop(self) -> Result<CpSummary> {
        let _ = self.stop.send(());
        match self.thread.join() {
            Ok(result) => result,
            Err(_) => bail!("the CP thread panicked"),
        }
    }
}

/// One simulated UAV.
#[derive(Debug)]
struct Uav {
    socket: UdpSocket,
    encoder: Encoder,
    observation: Observation,
    gradient: CoordinationGradient,
}

/// UAV `i`'s simulated observation (4 scalars and a 7x7x3 grid drawn from `rng`), checked
/// against the CP's layout of `obs_dim` values.
pub fn observation(rng: &mut ChaCha8Rng, i: usize, obs_dim: usize) -> Result<Observation> {
    let vehicle = VehicleId::new(i).context("vehicle index beyond the id range")?;
    let mut grid = PackedGrid::new(7, 3).context("7x7x3 grid")?;
    for c in 0..3 {
        for r in 0..7 {
            for col in 0..7 {
                grid.set(c, r, col, policy::random::uniform(rng, 0.0, 1.0) < 0.3);
            }
        }
    }
    let observation = Observation {
        target: Target::cp(msg::ids::DEFAULT_CP_SYSTEM_ID),
        step: 0,
        episode: 0,
        vehicle,
        layout: task::observation::LAYOUT_VERSION,
        scalars: (0..task::observation::SCALARS)
            .map(|_| policy::random::uniform(rng, -1.0, 1.0))
            .collect(),
        grid,
    };
    if observation.vector_len() != obs_dim {
        bail!(
            "cp bench: the simulated observation has {} values, the CP's layout {obs_dim}",
            observation.vector_len()
        );
    }
    Ok(observation)
}

fn uavs(n: usize, obs_dim: usize, coord_dim: usize) -> Result<Vec<Uav>> {
    let mut rng = ChaCha8Rng::seed_from_u64(BENCH_SEED);
    (0..n)
        .map(|i| {
            let observation = observation(&mut rng, i, obs_dim)?;
            let vehicle = observation.vehicle;
            let gradient = CoordinationGradient {
                target: Target::cp(msg::ids::DEFAULT_CP_SYSTEM_ID),
                step: 0,
                episode: 0,
                vehicle,
                gradient: (0..coord_dim)
                    .map(|_| policy::random::uniform(&mut rng, -0.1, 0.1))
                    .collect(),
            };
            let socket = UdpSocket::bind("127.0.0.1:0").context("binding a UAV socket")?;
            let system_id = u8::try_from(i + 1).context("UAV system id")?;
            Ok(Uav {
                socket,
                encoder: Encoder::new(system_id, ONBOARD_COMPONENT_ID),
                observation,
                gradient,
            })
        })
        .collect()
}

/// Runs `uavs` simulated UAVs against the CP of `config` for about `seconds` of measured steps;
/// with `gradients`, each also uploads a coordination gradient every step; with `pin`, the CP
/// and the UAVs each on its own core ([`Cores`]) when the machine has two.
pub fn measure(
    config: &Config,
    n: usize,
    seconds: f64,
    gradients: bool,
    pin: bool,
) -> Result<Measurement> {
    if n == 0 || n > config.max_vehicles {
        bail!(
            "cp bench: {n} UAVs, the CP serves 1..={}",
            config.max_vehicles
        );
    }
    let obs_dim = task::ObservationBuilder::new(&config.task).layout().len();
    let mut fleet = uavs(n, obs_dim, config.coordination_dim)?;
    let cores = if pin { Cores::pick() } else { None };
    let cp = Cp::start(config, cores.map(|c| c.cp))?;
    let outcome = match cores.map(|c| Pinned::to(c.uavs)).transpose() {
        Ok(_pinned) => drive(&cp, &mut fleet, seconds, gradients),
        Err(e) => Err(e),
    };
    let summary = cp.stop()?;
    let run = outcome?;

    let timed: Vec<_> = summary
        .step_timings
        .iter()
        .filter(|t| t.key.0 == 0 && run.measured.contains(&t.key.1))
        .collect();
    if timed.is_empty() {
        bail!("cp bench: the CP timed no step of the measured window");
    }
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    let sent = sorted(timed.iter().map(|t| us(t.sent)).collect());
    let coordinated = sorted(timed.iter().map(|t| us(t.coordinated)).collect());
    let broadcast = sorted(timed.iter().map(|t| us(t.broadcast)).collect());
    let datagrams = summary.actions_sent + summary.team_map_blocks_sent + summary.peer_blocks_sent;
    let sending = sorted(
        timed
            .iter()
            .map(|t| us(t.sent.saturating_sub(t.coordinated)))
            .collect(),
    );
    let roundtrip = sorted(run.roundtrip_us);
    let high_level = match config.net.high_level {
        policy::HighLevelVariant::Flat => "flat",
        policy::HighLevelVariant::Set => "set",
    };
    Ok(Measurement {
        uavs: n,
        rate_hz: RATE_HZ,
        high_level,
        steps: timed.len(),
        deadline_steps: timed.iter().filter(|t| t.at_deadline).count(),
        step_p50_us: percentile(&sent, 0.5),
        step_p99_us: percentile(&sent, 0.99),
        step_p999_us: percentile(&sent, 0.999),
        step_max_us: sent.last().copied().unwrap_or(0.0),
        step_mean_us: sent.iter().sum::<f64>() / sent.len() as f64,
        coordinate_p50_us: percentile(&coordinated, 0.5),
        coordinate_p99_us: percentile(&coordinated, 0.99),
        send_p50_us: percentile(&sending, 0.5),
        send_p99_us: percentile(&sending, 0.99),
        preemptions_per_step: run
            .switches
            .map(|(_, involuntary)| involuntary as f64 / timed.len() as f64),
        roundtrip_p50_us: percentile(&roundtrip, 0.5),
        roundtrip_p99_us: percentile(&roundtrip, 0.99),
        unanswered_steps: run.unanswered,
        cpu_percent: run.cpu_percent,
        allocs_per_step: run.allocs.map(|a| a as f64 / timed.len() as f64),
        faults_per_step: run.faults.map(|(minor, major)| {
            (
                minor as f64 / timed.len() as f64,
                major as f64 / timed.len() as f64,
            )
        }),
        broadcast_p50_us: percentile(&broadcast, 0.5),
        broadcast_p99_us: percentile(&broadcast, 0.99),
        datagrams_per_step: datagrams as f64 / summary.steps.max(1) as f64,
        cores,
        measured_s: run.measured_s,
        gradients_sent: run.gradients_sent,
        gradients_applied: summary.gradients.0,
        gradients_dropped: summary.gradients.1,
    })
}

/// What the UAV side saw.
struct Run {
    measured: std::ops::Range<u32>,
    roundtrip_us: Vec<f64>,
    unanswered: u64,
    cpu_percent: Option<f64>,
    /// The CP thread's (minor, major) page faults over the window.
    faults: Option<(u64, u64)>,
    /// Its (voluntary, involuntary) context switches over the window.
    switches: Option<(u64, u64)>,
    /// The CP thread's allocations over the window.
    allocs: Option<u64>,
    measured_s: f64,
    gradients_sent: u64,
}

/// The UAVs' side: warm-up steps, then the measured steps, at [`RATE_HZ`] (with `gradients`,
/// every UAV's gradient for the step after the step's replies).
fn drive(cp: &Cp, fleet: &mut [Uav], seconds: f64, gradients: bool) -> Result<Run> {
    let warmup = ((RATE_HZ * seconds / 4.0).ceil() as u64).max(MIN_WARMUP_STEPS);
    let steps = ((RATE_HZ * seconds).ceil() as u64).max(MIN_STEPS);
    let (warmup, total) = (
        u32::try_from(warmup).context("too many steps")?,
        u32::try_from(warmup + steps).context("too many steps")?,
    );
    let Some((probe, others)) = fleet.split_last_mut() else {
        bail!("cp bench: no UAVs");
    };
    probe
        .socket
        .set_read_timeout(Some(REPLY_TIMEOUT))
        .context("UAV socket timeout")?;
    for u in others.iter() {
        u.socket.set_nonblocking(true).context("UAV socket mode")?;
    }
    let period = Duration::from_secs_f64(1.0 / RATE_HZ);
    let mut decoder = Decoder::new();
    let mut frames: Vec<Vec<u8>> = Vec::with_capacity(others.len() + 1);
    let mut buf = [0u8; 512];
    let mut roundtrip_us = Vec::new();
    let mut unanswered = 0;
    let mut gradients_sent = 0;
    let mut window_start = None;
    let mut tick = Instant::now();
    for step in 0..total {
        if step == warmup {
            window_start = Some((
                Instant::now(),
                cp.tid.and_then(thread_cpu),
                cp.tid.and_then(thread_faults),
                super::alloc_count::tracked(),
                cp.tid.and_then(thread_switches),
            ));
        }
        frames.clear();
        for u in others.iter_mut().chain(std::iter::once(&mut *probe)) {
            u.observation.step = step;
            let message = HmaacMessage::Observation(u.observation.clone());
            frames.push(u.encoder.encode_hmaac(&message).context("encoding")?);
        }
        if let Some(wait) = tick.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        for (u, frame) in others.iter().chain(std::iter::once(&*probe)).zip(&frames) {
            u.socket.send_to(frame, cp.addr).context("sending")?;
        }
        let sent = Instant::now();
        let answered = loop {
            match probe.socket.recv(&mut buf) {
                Ok(len) => {
                    let done = decoder.decode_hmaac(&buf[..len]).into_iter().any(
                        |m| matches!(m, Ok((_, HmaacMessage::Coordination(a))) if a.step == step),
                    );
                    if done {
                        break true;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    break false;
                }
                Err(e) => return Err(e).context("receiving"),
            }
        };
        let roundtrip = sent.elapsed();
        if step >= warmup {
            if answered {
                roundtrip_us.push(roundtrip.as_secs_f64() * 1e6);
            } else {
                unanswered += 1;
            }
        }
        for u in others.iter() {
            while u.socket.recv(&mut buf).is_ok() {}
        }
        if gradients {
            frames.clear();
            for u in others.iter_mut().chain(std::iter::once(&mut *probe)) {
                u.gradient.step = step;
                let message = HmaacMessage::CoordinationGradient(u.gradient.clone());
                frames.push(u.encoder.encode_hmaac(&message).context("encoding")?);
            }
            for (u, frame) in others.iter().chain(std::iter::once(&*probe)).zip(&frames) {
                u.socket.send_to(frame, cp.addr).context("sending")?;
            }
            gradients_sent += frames.len() as u64;
        }
        tick = (tick + period).max(Instant::now());
    }
    let end = Instant::now();
    let (start, cpu0, faults0, allocs0, switches0) = window_start.context("no measured step")?;
    let switches = match (switches0, cp.tid.and_then(thread_switches)) {
        (Some(a), Some(b)) => Some((b.0.saturating_sub(a.0), b.1.saturating_sub(a.1))),
        _ => None,
    };
    let allocs = super::alloc_count::installed()
        .then(|| super::alloc_count::tracked().saturating_sub(allocs0));
    let faults = match (faults0, cp.tid.and_then(thread_faults)) {
        (Some(a), Some(b)) => Some((b.0.saturating_sub(a.0), b.1.saturating_sub(a.1))),
        _ => None,
    };
    let wall = end - start;
    let cpu1 = cp.tid.and_then(thread_cpu);
    let cpu_percent = match (cpu0, cpu1) {
        (Some(a), Some(b)) => Some(100.0 * b.saturating_sub(a).as_secs_f64() / wall.as_secs_f64()),
        _ => None,
    };
    Ok(Run {
        measured: warmup..total,
        roundtrip_us,
        unanswered,
        cpu_percent,
        faults,
        switches,
        allocs,
        measured_s: wall.as_secs_f64(),
        gradients_sent,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert_eq!(percentile(&v, 1.0), 100.0);
        assert_eq!(percentile(&[7.0], 0.99), 7.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
