//! The Coordination Point's event loop: one UDP socket serving every UAV. Observations fill the
//! [`Fleet`]; a decision step runs when every UAV heard so far has uploaded the step's
//! observation, or when the step deadline passes after the first one (then silent UAVs count with
//! their last observation). The [`Coordinator`] (the high-level policy) computes each UAV's
//! coordination action, which goes back to the address the UAV last spoke from. Uploaded
//! gradients go to the coordinator, which accepts them only for steps it still caches.
//!
//! Gradients: accumulated as they arrive, applied once per decision step. A gradient read off
//! the socket only records its UAV's row for its step ([`Coordinator::accumulate_gradient`]);
//! the coordinator applies everything accepted since the last decision step with one Adam step
//! at the start of the next one, before it computes that step's `a_c` (the rule `lab train`
//! uses: `policy::learner::CpLearner::decision_step`, one backward pass per step with pending
//! rows). The counts (`gradients`, `gradients_late` per UAV, [`CpSummary::gradients`]) are of
//! gradients accepted into that sum and refused as late.
//!
//! MAAC: UAVs that upload their own action (HMAAC_PEER_ACTIONS, one entry) get, with every
//! step, the team's actions of the previous step in blocks (the `valid` mask marks the UAVs whose
//! action for that step arrived). HMAAC UAVs never send actions, and then nothing is relayed.
//!
//! Signing: with a key every frame out is signed and every frame in must be (unsigned, forged
//! and replayed frames are dropped and counted).
//!
//! The loop's state is two structs (private): `Cp`, the socket and its codec, with one method
//! per event (a datagram, the step deadline) and the decision step; and `Team`, what the CP
//! knows between datagrams (the fleet, the step gate, the pending step, the coordinator, the
//! counters), with one method per message kind.
//!
//! Step timing: every decision step leaves a [`StepTiming`] in [`CpSummary::step_timings`] (the
//! most recent [`STEP_TIMING_HISTORY`]): from its trigger (the datagram that completed the step
//! read off the socket, or the deadline firing) to the policy's output and to the last `a_c`
//! handed to the socket. Three clock reads per step; `lab bench --only cp` reads them.

use std::collections::VecDeque;
use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use msg::HmaacMessage;
use msg::codec::{Decoder, Encoder, RxStats};
use msg::dialect::hmaac::MavMessage;
use msg::ground_to_onboard::CoordinationAction;
use msg::ids::{CP_COMPONENT_ID, Target, VehicleId};
use msg::onboard_to_ground::{CoordinationGradient, Observation};
use msg::peer_actions::PeerActions;
use msg::signing::{Signer, SigningKey, SystemSigningClock, Verifier};
use tokio::net::UdpSocket;
use tokio::time::Instant;

use crate::fleet::Fleet;
use crate::outbox::Outbox;
use crate::step_gate::{Key, StepGate, Window, window};

/// The high-level policy behind the CP.
pub trait Coordinator: Send {
    /// Coordination actions for step (`episode`, `step`) from the latest observation of every
    /// UAV heard so far (stale ones for silent UAVs); one `a_c` per UAV in `observations` order.
    fn coordinate(
        &mut self,
        episode: u32,
        step: u32,
        observations: &[(VehicleId, &Observation)],
    ) -> Vec<Vec<f32>>;

    /// [`Self::coordinate`] into `actions` (one per UAV in `observations` order), which a
    /// coordinator may fill reusing the vectors already there; by default it is replaced.
    fn coordinate_into(
        &mut self,
        episode: u32,
        step: u32,
        observations: &[(VehicleId, &Observation)],
        actions: &mut Vec<Vec<f32>>,
    ) {
        *actions = self.coordinate(episode, step, observations);
    }

    /// Records a UAV's `dQ/da_c` for the action it got at (`episode`, `step`), to be applied
    /// with the others that arrive before the next decision step, in one optimiser step at the
    /// start of the next [`Self::coordinate`]; `false` when that step's forward pass is no
    /// longer cached (the gradient is dropped).
    fn accumulate_gradient(
        &mut self,
        vehicle: VehicleId,
        episode: u32,
        step: u32,
        gradient: &[f32],
    ) -> bool;

    /// `vehicle`'s observation just became the fleet's latest for it: a coordinator may start
    /// on it before the decision step (the set policy's encoder); nothing by default.
    fn observed(&mut self, _vehicle: VehicleId, _observation: &Observation) {}

    /// The socket has nothing more queued: the moment for work [`Self::observed`] deferred
    /// (so observations that arrive together are processed together); nothing by default.
    fn prepare(&mut self) {}

    /// The decision step's datagrams are sent: the moment for its bookkeeping that the actions
    /// did not wait for (the set policy's tape); nothing by default.
    fn after_step(&mut self) {}

    /// The team's explored map as `HMAAC_TEAM_MAP` blocks to broadcast after the coordination
    /// actions of step (`episode`, `step`) (`[net] share_team_map`), into `out` (emptied
    /// first; its allocation is the caller's to keep); none by default.
    fn team_map_blocks(
        &self,
        _episode: u32,
        _step: u32,
        out: &mut Vec<msg::team_map::TeamMapBlock>,
    ) {
        out.clear();
    }
}

/// CP settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CpParams {
    /// The CP's MAVLink system id.
    pub system_id: u8,
    /// Most UAVs served.
    pub max_vehicles: usize,
    /// How long a step waits for late observations after the first one arrives.
    pub step_deadline: Duration,
    /// Decision steps between two logs of the per-UAV statistics (0: only at shutdown).
    pub stats_log_interval_steps: u64,
    /// With a signing key: where the verifier's replay state is restored from at start and
    /// saved to (at most once a second while frames are accepted, and at shutdown), so frames
    /// captured before a restart are refused after it.
    pub replay_state_file: Option<std::path::PathBuf>,
}

/// Wall time between two saves of the replay state while signed frames arrive.
pub const REPLAY_STATE_SAVE_INTERVAL: Duration = Duration::from_secs(1);

/// One UAV's link statistics as the CP measured them (logged, and exported on shutdown).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct UavStats {
    /// Vehicle index.
    pub vehicle: usize,
    /// Observations received (unique, in order).
    pub observations: u64,
    /// Steps whose observation never arrived.
    pub missed_steps: u64,
    /// `observations / (observations + missed_steps)`.
    pub delivery_ratio: f64,
    /// Coordination actions sent to it.
    pub actions_sent: u64,
    /// Gradients accepted (applied in the CP's next decision step).
    pub gradients: u64,
    /// Gradients dropped because their step had left the cache.
    pub gradients_late: u64,
    /// Mean lag of its observations behind the first of the same step, ms.
    pub observation_lag_mean_ms: Option<f64>,
    /// Largest such lag, ms.
    pub observation_lag_max_ms: f64,
    /// Mean time from its coordination action to its gradient for it, ms.
    pub gradient_rtt_mean_ms: Option<f64>,
    /// Largest such round trip, ms.
    pub gradient_rtt_max_ms: f64,
}

impl UavStats {
    /// Columns of [`Self::csv_row`].
    pub const CSV_HEADER: &'static str = "vehicle,observations,missed_steps,delivery_ratio,actions_sent,\
gradients,gradients_late,observation_lag_mean_ms,observation_lag_max_ms,gradient_rtt_mean_ms,gradient_rtt_max_ms";

    /// The statistics of one fleet entry.
    pub fn of(vehicle: VehicleId, e: &crate::fleet::UavEntry) -> Self {
        Self {
            vehicle: vehicle.index(),
            observations: e.observations,
            missed_steps: e.missed_steps,
            delivery_ratio: e.delivery_ratio(),
            actions_sent: e.actions_sent,
            gradients: e.gradients,
            gradients_late: e.gradients_late,
            observation_lag_mean_ms: e.observation_lag_ms.mean_ms(),
            observation_lag_max_ms: e.observation_lag_ms.max_ms,
            gradient_rtt_mean_ms: e.gradient_rtt_ms.mean_ms(),
            gradient_rtt_max_ms: e.gradient_rtt_ms.max_ms,
        }
    }

    /// One CSV row (empty cells for means without samples).
    pub fn csv_row(&self) -> String {
        let opt = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.3}"));
        format!(
            "{},{},{},{:.6},{},{},{},{},{:.3},{},{:.3}",
            self.vehicle,
            self.observations,
            self.missed_steps,
            self.delivery_ratio,
            self.actions_sent,
            self.gradients,
            self.gradients_late,
            opt(self.observation_lag_mean_ms),
            self.observation_lag_max_ms,
            opt(self.gradient_rtt_mean_ms),
            self.gradient_rtt_max_ms
        )
    }

    fn log(&self) {
        tracing::info!(
            vehicle = self.vehicle,
            observations = self.observations,
            delivery_ratio = self.delivery_ratio,
            actions_sent = self.actions_sent,
            gradients = self.gradients,
            gradients_late = self.gradients_late,
            observation_lag_mean_ms = self.observation_lag_mean_ms,
            gradient_rtt_mean_ms = self.gradient_rtt_mean_ms,
            gradient_rtt_max_ms = self.gradient_rtt_max_ms,
            "uav link"
        );
    }
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CpSummary {
    /// Decision steps run.
    pub steps: u64,
    /// Steps run at the deadline (some UAV silent).
    pub deadline_steps: u64,
    /// Coordination actions sent.
    pub actions_sent: u64,
    /// Gradients accepted / dropped as late.
    pub gradients: (u64, u64),
    /// MAAC peer-action blocks sent (all UAVs counted).
    pub peer_blocks_sent: u64,
    /// Team-map blocks sent (`share_team_map`; all UAVs counted).
    pub team_map_blocks_sent: u64,
    /// Datagrams for a vehicle from an address other than its latched one, dropped
    /// ([`Fleet::accepts_from`]).
    pub foreign: u64,
    /// Observations keyed implausibly far past the last step, dropped
    /// ([`crate::step_gate`]).
    pub too_far_ahead: u64,
    /// Times the CP followed the team to new step keys (restarted counters, a long silence).
    pub team_restarts: u64,
    /// Datagrams the socket refused to send (a firewall's EPERM, ENOBUFS, an unreachable
    /// network): counted as lost on the radio, never the end of the CP.
    pub send_failures: u64,
    /// Frame-level counters of the socket.
    pub rx: RxStats,
    /// Per UAV: (vehicle, observations, delivery ratio).
    pub uavs: Vec<(VehicleId, u64, f64)>,
    /// Per UAV: every statistic, in vehicle order.
    pub stats: Vec<UavStats>,
    /// Timing of the most recent steps, oldest first (at most [`STEP_TIMING_HISTORY`]).
    pub step_timings: VecDeque<StepTiming>,
}

/// Steps whose [`StepTiming`] a run keeps (the most recent; 27 min at 10 Hz).
pub const STEP_TIMING_HISTORY: usize = 16_384;

/// How long one decision step took on the CP, from its trigger: the datagram that completed the
/// step read off the socket (its decoding included), or the deadline firing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepTiming {
    /// The step, (episode, step).
    pub key: (u32, u32),
    /// UAVs the step served.
    pub vehicles: usize,
    /// Whether the deadline triggered it (some UAV silent).
    pub at_deadline: bool,
    /// Trigger to the coordinator's actions.
    pub coordinated: Duration,
    /// Trigger to the last coordination action handed to the socket (the actions go first,
    /// in a batch of their own).
    pub sent: Duration,
    /// Trigger to the step's last datagram handed to the socket: after the actions, the
    /// broadcasts (the team's previous actions with MAAC, the team map with
    /// `share_team_map`); equal to [`Self::sent`] when there are none.
    pub broadcast: Duration,
}

/// Why the CP stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum CpError {
    /// Socket trouble.
    #[error("CP socket: {0}")]
    Io(#[from] std::io::Error),
    /// The saved replay state could not be read.
    #[error(transparent)]
    ReplayState(#[from] msg::signing::SigningError),
}

/// Saves the verifier's replay state off the event loop (a blocking-pool task) when its
/// [`msg::signing::ReplaySaveSchedule`] says so; a failed save is logged and the CP keeps serving.
struct ReplaySaver {
    path: Option<std::path::PathBuf>,
    schedule: msg::signing::ReplaySaveSchedule,
    in_flight: Option<tokio::task::JoinHandle<()>>,
}

impl ReplaySaver {
    fn new(path: Option<std::path::PathBuf>) -> Self {
        Self {
            path,
            schedule: msg::signing::ReplaySaveSchedule::new(
                REPLAY_STATE_SAVE_INTERVAL,
                std::time::Instant::now(),
            ),
            in_flight: None,
        }
    }

    /// Starts a save when one is due (`force`: now, after waiting for the one in flight).
    async fn save(&mut self, decoder: &Decoder, force: bool) {
        let (Some(path), Some(verifier)) = (&self.path, decoder.verifier()) else {
            return;
        };
        let busy = self.in_flight.as_ref().is_some_and(|h| !h.is_finished());
        let now = std::time::Instant::now();
        if !self.schedule.due(verifier.accepted(), now, busy, force) {
            return;
        }
        if let Some(previous) = self.in_flight.take() {
            let _ = previous.await;
        }
        let (state, path) = (verifier.replay_state(), path.clone());
        self.in_flight = Some(tokio::task::spawn_blocking(move || {
            if let Err(err) = state.save(&path) {
                tracing::warn!(%err, "replay state not saved");
            }
        }));
    }

    /// Waits for the save in flight.
    async fn finish(&mut self) {
        if let Some(last) = self.in_flight.take() {
            let _ = last.await;
        }
    }
}

/// The step waiting for its observations. The UAVs it waits for are [`Team::expected`].
struct Pending {
    started: Instant,
    deadline: Instant,
    /// Fresh observations offered since it opened, the one that opened it included (a repeat
    /// counts again): the hint of [`Team::one_short`].
    offered: usize,
}

/// The key of the step to run now ([`crate::step_gate::team_key`] over every vehicle's latest
/// observation).
fn team_key(fleet: &Fleet, gate: &StepGate, scratch: &mut Vec<Key>) -> Option<Key> {
    crate::step_gate::team_key(
        fleet.known().filter_map(|(v, _)| fleet.last_step(v)),
        gate.done(),
        scratch,
    )
}

/// The codec of the CP's socket: signed both ways with a key (the verifier's replay state
/// restored from `params.replay_state_file` when one was saved), else plain.
fn codec(
    params: &CpParams,
    key: Option<SigningKey>,
    link_id: u8,
) -> Result<(Encoder, Decoder), CpError> {
    let Some(key) = key else {
        return Ok((
            Encoder::new(params.system_id, CP_COMPONENT_ID),
            Decoder::new(),
        ));
    };
    let mut verifier = Verifier::new(key.clone(), Box::new(SystemSigningClock));
    if let Some(path) = &params.replay_state_file
        && let Some(state) = msg::signing::ReplayState::load(path)?
    {
        tracing::info!(path = %path.display(), streams = state.len(), "signing replay state restored");
        verifier.restore(&state);
    }
    Ok((
        Encoder::signed(
            params.system_id,
            CP_COMPONENT_ID,
            Signer::new(key, link_id, Box::new(SystemSigningClock)),
        ),
        Decoder::new().with_verifier(verifier),
    ))
}

/// What the CP knows of the team between datagrams: the fleet table, the step gate, the step
/// waiting for its observations, the coordinator, the counters.
struct Team {
    params: CpParams,
    start: Instant,
    fleet: Fleet,
    gate: StepGate,
    pending: Option<Pending>,
    /// UAVs that had reported before the pending step began: the step runs early once all of
    /// them reported it. The first step (nobody known yet) always waits for the deadline, since
    /// the CP cannot know how many UAVs are out there. Listed once a step, into this reused
    /// vector.
    expected: Vec<VehicleId>,
    /// Scratch space of [`team_key`].
    keys: Vec<Key>,
    coordinator: Box<dyn Coordinator>,
    summary: CpSummary,
    /// Some UAV uploads its own action (MAAC): the team's actions are relayed every step.
    relay_actions: bool,
}

impl Team {
    /// One decoded message from `from` other than the observations and gradients, which
    /// [`Cp::on_datagram`] reads into reused buffers and hands to [`Self::on_observation`] and
    /// [`Self::on_gradient`]: a UAV's own action (MAAC, one entry, its own index) is kept for
    /// relaying; the rest is not for the CP.
    fn on_message(&mut self, message: HmaacMessage, from: SocketAddr) {
        let HmaacMessage::PeerActions(p) = message else {
            return;
        };
        if !self.fleet.is_latched(p.first_vehicle, from) {
            self.summary.foreign += 1;
            return;
        }
        if let (1, Some(Some(action))) = (p.actions.len(), p.actions.first())
            && let Some(entry) = self.fleet.get_mut(p.first_vehicle)
        {
            entry.record_action((p.episode, p.step), action.clone());
            self.relay_actions = true;
        }
    }

    /// A gradient: only from its vehicle's latched address; recorded by the coordinator for its
    /// next decision step (see the module doc), counted per vehicle.
    fn on_gradient(&mut self, g: &CoordinationGradient, from: SocketAddr, now: Duration) {
        if !self.fleet.is_latched(g.vehicle, from) {
            self.summary.foreign += 1;
            return;
        }
        let accepted =
            self.coordinator
                .accumulate_gradient(g.vehicle, g.episode, g.step, &g.gradient);
        if let Some(entry) = self.fleet.get_mut(g.vehicle) {
            if accepted {
                entry.gradients += 1;
            } else {
                entry.gradients_late += 1;
            }
            entry.record_gradient((g.episode, g.step), now);
        }
        if accepted {
            self.summary.gradients.0 += 1;
        } else {
            self.summary.gradients.1 += 1;
        }
    }

    /// An observation: latched to its vehicle's address, checked against the step gate, kept
    /// by the fleet; a fresh one opens the pending step (its deadline starts) if none is open.
    fn on_observation(&mut self, obs: &Observation, from: SocketAddr, now: Duration) {
        let key = (obs.episode, obs.step);
        let vehicle = obs.vehicle;
        let fleet = &mut self.fleet;
        if !fleet.accepts_from(vehicle, from, now) {
            self.summary.foreign += 1;
            return;
        }
        let known = fleet.known().count() + usize::from(fleet.get(vehicle).is_none());
        let gate = &mut self.gate;
        if gate.peek(key) == Window::TooFar
            && gate.offer(vehicle.index(), key, known) == Window::TooFar
        {
            self.summary.too_far_ahead += 1;
            return;
        }
        if !fleet.observe(from, obs, now) {
            return;
        }
        if let Some(latest) = fleet.observation(vehicle) {
            self.coordinator.observed(vehicle, latest);
        }
        if gate.offer(vehicle.index(), key, known) != Window::Fresh {
            return;
        }
        let deadline = self.params.step_deadline;
        let expected = &mut self.expected;
        // the step opens: every UAV known besides this one is expected (listed once a step,
        // not per observation)
        let pending = self.pending.get_or_insert_with(|| {
            let at = Instant::now();
            expected.clear();
            expected.extend(fleet.known().map(|(v, _)| v).filter(|v| *v != vehicle));
            Pending {
                started: at,
                deadline: at + deadline,
                offered: 0,
            }
        });
        pending.offered += 1;
        if let Some(entry) = fleet.get_mut(vehicle) {
            entry
                .observation_lag_ms
                .record(Instant::now() - pending.started);
        }
    }

    /// The key of the pending step when every UAV heard so far has reported it (no need to
    /// wait for the deadline); the pending step is then closed.
    fn complete_step(&mut self) -> Option<Key> {
        self.pending.as_ref()?;
        let complete = !self.expected.is_empty()
            && self.expected.iter().all(|v| {
                self.fleet
                    .last_step(*v)
                    .is_some_and(|k| window(self.gate.done(), k) == Window::Fresh)
            });
        if !complete {
            return None;
        }
        let key = team_key(&self.fleet, &self.gate, &mut self.keys)?;
        self.pending = None;
        Some(key)
    }

    /// Whether the pending step has been offered as many observations as it needs but one:
    /// the next may well be the one that completes it, so the coordinator's deferred work
    /// ([`Coordinator::prepare`]) is best done before reading it rather than inside the step.
    /// A hint only (a repeated observation counts again): [`Self::complete_step`] decides.
    fn one_short(&self) -> bool {
        self.pending
            .as_ref()
            .is_some_and(|p| p.offered >= self.expected.len())
    }

    /// The deadline of the pending step passed: its key, if the team has one (the pending step
    /// is closed either way).
    fn deadline_step(&mut self) -> Option<Key> {
        self.pending.take()?;
        let key = team_key(&self.fleet, &self.gate, &mut self.keys)?;
        self.summary.deadline_steps += 1;
        Some(key)
    }
}

/// Buffers for the messages of every step, reused from datagram to datagram.
#[derive(Debug, Default)]
struct Inbox {
    observation: Option<Observation>,
    gradient: Option<CoordinationGradient>,
}

/// Reads `wire` into `slot` (its buffers reused; decoded anew the first time), after the
/// message's checks; the value read, or why it was refused (`slot` then unchanged).
fn read_into<'a, W, T>(
    slot: &'a mut Option<T>,
    wire: &'a W,
    read: impl FnOnce(&mut T, &W) -> Result<(), msg::MsgError>,
) -> Result<&'a T, msg::MsgError>
where
    T: TryFrom<&'a W, Error = msg::MsgError>,
{
    match slot {
        Some(held) => read(held, wire)?,
        None => *slot = Some(T::try_from(wire)?),
    }
    Ok(slot.as_ref().expect("just filled"))
}

/// The CP's event loop state: the socket and its codec, and the team.
struct Cp {
    socket: UdpSocket,
    /// The last observation and gradient read, whose buffers the next ones reuse.
    inbox: Inbox,
    /// A decision step's actions and the addresses they go to (reused from step to step).
    actions: Vec<Vec<f32>>,
    known: Vec<(VehicleId, SocketAddr)>,
    /// The step's views of the fleet's observations: always empty between steps, its
    /// allocation kept ([`crate::recycle::emptied`]).
    views: Vec<(VehicleId, &'static Observation)>,
    /// The team-map blocks of a step, and each broadcast datagram, encoded once for every
    /// UAV (both reused).
    blocks: Vec<msg::team_map::TeamMapBlock>,
    broadcast: Vec<u8>,
    /// The datagrams of a decision step, sent in batches, and what each carries.
    outbox: Outbox,
    outgoing: Vec<Outgoing>,
    encoder: Encoder,
    decoder: Decoder,
    replay: ReplaySaver,
    team: Team,
}

impl Cp {
    /// A datagram from `from`, read at `arrived`: every message in it, then the pending step
    /// if it is now complete.
    async fn on_datagram(
        &mut self,
        datagram: &[u8],
        from: SocketAddr,
        arrived: Instant,
    ) -> Result<(), CpError> {
        let now = arrived - self.team.start;
        self.replay.save(&self.decoder, false).await;
        // frame by frame off the datagram (no list of them): the frame errors are counted by
        // the decoder, content errors logged
        for frame in self.decoder.decode(datagram).flatten() {
            let team = &mut self.team;
            // the two kinds that come every step are read into reused buffers
            let read = match &frame.message {
                MavMessage::HMAAC_OBSERVATION(wire) => {
                    read_into(&mut self.inbox.observation, wire, Observation::read_wire)
                        .map(|obs| team.on_observation(obs, from, now))
                }
                MavMessage::HMAAC_COORDINATION_GRADIENT(wire) => read_into(
                    &mut self.inbox.gradient,
                    wire,
                    CoordinationGradient::read_wire,
                )
                .map(|g| team.on_gradient(g, from, now)),
                other => HmaacMessage::try_from(other).map(|m| team.on_message(m, from)),
            };
            if let Err(err) = read {
                tracing::debug!(%err, %from, "invalid HMAAC message");
            }
        }
        match self.team.complete_step() {
            Some(key) => self.run_step(key, (arrived, false)).await,
            None => Ok(()),
        }
    }

    /// The pending step's deadline passed: run it with what the team has.
    async fn on_deadline(&mut self) -> Result<(), CpError> {
        match self.team.deadline_step() {
            Some(key) => self.run_step(key, (Instant::now(), true)).await,
            None => Ok(()),
        }
    }

    /// One decision step keyed `(episode, step)`: the coordinator's `a_c` to every UAV at its
    /// latched address, the team's actions of the previous step (MAAC), the team-map blocks,
    /// the step's timing; `trigger` is when and why it began (`true`: the deadline).
    async fn run_step(
        &mut self,
        (episode, step): Key,
        (trigger, at_deadline): (Instant, bool),
    ) -> Result<(), CpError> {
        let team = &mut self.team;
        let fleet = &mut team.fleet;
        let summary = &mut team.summary;
        let now = Instant::now() - team.start;
        tracing::debug!(episode, step, uavs = fleet.known().count(), "decision step");
        // the policy reads the fleet's observations in place (no copies); the borrow ends before
        // the per-UAV counters are updated below
        let mut views: Vec<(VehicleId, &Observation)> =
            crate::recycle::emptied(std::mem::take(&mut self.views));
        views.extend(fleet.observations());
        let actions = &mut self.actions;
        team.coordinator
            .coordinate_into(episode, step, &views, actions);
        self.views = crate::recycle::emptied(views);
        self.known.clear();
        self.known
            .extend(fleet.known().map(|(v, e)| (v, e.address)));
        let known = &self.known;
        let coordinated = trigger.elapsed();
        summary.steps += 1;
        // the actions first, in their own batch (what every UAV waits on), then what is
        // broadcast to everyone: the team's previous actions (MAAC) and the team map
        let (outbox, kinds) = (&mut self.outbox, &mut self.outgoing);
        kinds.clear();
        for ((vehicle, address), action) in known.iter().zip(actions.iter_mut()) {
            // the action's vector goes into the message and back (no copy, no allocation)
            let message = HmaacMessage::Coordination(CoordinationAction {
                target: Target::onboard(*vehicle),
                step,
                episode,
                action: std::mem::take(action),
            });
            match outbox.push_with(*address, |buf| {
                self.encoder.encode_hmaac_into(&message, buf)
            }) {
                Ok(_) => kinds.push(Outgoing::Action(*vehicle)),
                Err(err) => {
                    tracing::error!(vehicle = vehicle.index(), %err, "coordinator produced an invalid action");
                }
            }
            if let HmaacMessage::Coordination(sent) = message {
                *action = sent.action;
            }
        }
        flush_counted(
            outbox,
            &self.socket,
            kinds,
            summary,
            fleet,
            ((episode, step), now),
        )
        .await;
        let sent = trigger.elapsed();
        kinds.clear();
        let mut everyone = Broadcast {
            encoder: &mut self.encoder,
            bytes: &mut self.broadcast,
            outbox,
            kinds,
            known,
        };
        if team.relay_actions && step > 0 {
            for block in &peer_blocks(fleet, (episode, step - 1)) {
                if let Err(err) = everyone.queue(block, Outgoing::PeerBlock) {
                    tracing::error!(%err, "peer action block invalid");
                }
            }
        }
        let blocks = &mut self.blocks;
        team.coordinator.team_map_blocks(episode, step, blocks);
        for block in blocks.drain(..) {
            if let Err(err) = everyone.queue(&HmaacMessage::TeamMap(block), Outgoing::TeamMap) {
                tracing::error!(%err, "team map block invalid");
            }
        }
        flush_counted(
            outbox,
            &self.socket,
            kinds,
            summary,
            fleet,
            ((episode, step), now),
        )
        .await;
        let broadcast = trigger.elapsed();
        team.coordinator.after_step();
        if summary.step_timings.len() == STEP_TIMING_HISTORY {
            summary.step_timings.pop_front();
        }
        summary.step_timings.push_back(StepTiming {
            key: (episode, step),
            vehicles: known.len(),
            at_deadline,
            coordinated,
            sent,
            broadcast,
        });
        team.gate.ran((episode, step));
        log_stats(fleet, &team.params, summary);
        Ok(())
    }

    /// Saves the replay state a last time and returns what the CP did, per UAV too.
    async fn finish(mut self) -> CpSummary {
        self.replay.save(&self.decoder, true).await;
        self.replay.finish().await;
        let Team {
            fleet,
            gate,
            mut summary,
            ..
        } = self.team;
        summary.rx = *self.decoder.stats();
        summary.team_restarts = gate.resets();
        summary.uavs = fleet
            .known()
            .map(|(v, e)| (v, e.observations, e.delivery_ratio()))
            .collect();
        summary.stats = fleet.known().map(|(v, e)| UavStats::of(v, e)).collect();
        for s in &summary.stats {
            s.log();
        }
        summary
    }
}

/// Datagrams read back to back before the coordinator's deferred work runs anyway.
const DRAIN_DATAGRAMS: usize = 64;

/// Runs the CP on `socket` until `shutdown` completes.
pub async fn run(
    socket: UdpSocket,
    params: CpParams,
    key: Option<SigningKey>,
    link_id: u8,
    coordinator: Box<dyn Coordinator>,
    shutdown: impl Future<Output = ()>,
) -> Result<CpSummary, CpError> {
    let (encoder, decoder) = codec(&params, key, link_id)?;
    let mut cp = Cp {
        socket,
        inbox: Inbox::default(),
        actions: Vec::new(),
        known: Vec::new(),
        views: Vec::new(),
        blocks: Vec::new(),
        broadcast: Vec::new(),
        outbox: Outbox::new(),
        outgoing: Vec::new(),
        encoder,
        decoder,
        replay: ReplaySaver::new(params.replay_state_file.clone()),
        team: Team {
            start: Instant::now(),
            fleet: Fleet::new(params.max_vehicles),
            gate: StepGate::new(params.max_vehicles),
            pending: None,
            expected: Vec::new(),
            keys: Vec::new(),
            coordinator,
            summary: CpSummary::default(),
            relay_actions: false,
            params,
        },
    };
    let mut buf = vec![0u8; 4096];
    tokio::pin!(shutdown);
    loop {
        let deadline = cp.team.pending.as_ref().map(|p| p.deadline);
        tokio::select! {
            () = &mut shutdown => break,
            () = async { if let Some(d) = deadline { tokio::time::sleep_until(d).await } else { std::future::pending().await } } => {
                cp.on_deadline().await?;
            }
            received = cp.socket.recv_from(&mut buf) => {
                let (n, from) = received?;
                cp.on_datagram(&buf[..n], from, Instant::now()).await?;
                // what is queued already, then the coordinator's deferred work (bounded, so a
                // flood cannot hold off the deadline or the shutdown; and before the datagram
                // that may complete the step, so the step itself has the least left to do)
                for _ in 0..DRAIN_DATAGRAMS {
                    if cp.team.one_short() {
                        break;
                    }
                    match cp.socket.try_recv_from(&mut buf) {
                        Ok((n, from)) => cp.on_datagram(&buf[..n], from, Instant::now()).await?,
                        Err(error) if error.kind() == std::io::ErrorKind::WouldBlock => break,
                        Err(error) => return Err(error.into()),
                    }
                }
                cp.team.coordinator.prepare();
            }
        }
    }
    Ok(cp.finish().await)
}

/// Every `stats_log_interval_steps` steps: the per-UAV statistics.
fn log_stats(fleet: &Fleet, params: &CpParams, summary: &CpSummary) {
    let every = params.stats_log_interval_steps;
    if every > 0 && summary.steps.is_multiple_of(every) {
        tracing::info!(
            steps = summary.steps,
            gradients_applied = summary.gradients.0,
            gradients_late = summary.gradients.1,
            "CP running"
        );
        for (v, e) in fleet.known() {
            UavStats::of(v, e).log();
        }
    }
}

/// The team's actions of step `prev` in blocks for the MAAC critic, one set for everyone.
fn peer_blocks(fleet: &Fleet, prev: (u32, u32)) -> Vec<HmaacMessage> {
    let Some(highest) = fleet.known().map(|(v, _)| v.index()).max() else {
        return Vec::new();
    };
    let dim = 3;
    let capacity = PeerActions::block_capacity(dim);
    let mut blocks = Vec::new();
    for first in (0..=highest).step_by(capacity) {
        let count = capacity.min(highest + 1 - first);
        let actions = (first..first + count)
            .map(|i| {
                VehicleId::new(i)
                    .and_then(|v| fleet.get(v))
                    .and_then(|e| e.action_at(prev))
                    .filter(|a| a.len() == dim)
                    .map(<[f32]>::to_vec)
            })
            .collect();
        if let Some(first_vehicle) = VehicleId::new(first) {
            blocks.push(HmaacMessage::PeerActions(PeerActions {
                target: Target::BROADCAST,
                step: prev.1,
                episode: prev.0,
                first_vehicle,
                action_dim: dim as u8,
                actions,
            }));
        }
    }
    blocks
}

/// What each datagram of a decision step's [`Outbox`] carries (for its counters once sent).
#[derive(Debug, Clone, Copy)]
enum Outgoing {
    PeerBlock,
    Action(VehicleId),
    TeamMap,
}

/// Sends what `outbox` holds, each datagram counted by what `kinds` says it carries
/// ([`count_sent`]; `at`: the step and when it was sent).
async fn flush_counted(
    outbox: &mut Outbox,
    socket: &UdpSocket,
    kinds: &[Outgoing],
    summary: &mut CpSummary,
    fleet: &mut Fleet,
    at: (Key, Duration),
) {
    outbox
        .flush(socket, |i, to, outcome| {
            count_sent(kinds.get(i), to, outcome, summary, fleet, at);
        })
        .await;
}

/// Counts one datagram of a decision step once the socket took it (or refused it): `kind` is
/// what it carried, `at` the step and when it was sent.
fn count_sent(
    kind: Option<&Outgoing>,
    to: SocketAddr,
    outcome: std::io::Result<()>,
    summary: &mut CpSummary,
    fleet: &mut Fleet,
    (key, now): (Key, Duration),
) {
    let Some(kind) = kind else { return };
    if let Err(error) = outcome {
        count_refused(summary, to, &error);
        return;
    }
    match kind {
        Outgoing::PeerBlock => summary.peer_blocks_sent += 1,
        Outgoing::TeamMap => summary.team_map_blocks_sent += 1,
        Outgoing::Action(vehicle) => {
            summary.actions_sent += 1;
            if let Some(entry) = fleet.get_mut(*vehicle) {
                entry.actions_sent += 1;
                entry.record_sent(key, now);
            }
        }
    }
}

/// What a decision step broadcasts goes through here: each message encoded once (into a
/// reused buffer) and queued for every known UAV.
struct Broadcast<'a> {
    encoder: &'a mut Encoder,
    bytes: &'a mut Vec<u8>,
    outbox: &'a mut Outbox,
    kinds: &'a mut Vec<Outgoing>,
    known: &'a [(VehicleId, SocketAddr)],
}

impl Broadcast<'_> {
    /// Queues `message` for every known UAV, each datagram marked `kind`; an invalid message
    /// queues nothing.
    fn queue(&mut self, message: &HmaacMessage, kind: Outgoing) -> Result<(), msg::MsgError> {
        self.bytes.clear();
        self.encoder.encode_hmaac_into(message, self.bytes)?;
        for (_, address) in self.known {
            self.outbox.push(self.bytes, *address);
            self.kinds.push(kind);
        }
        Ok(())
    }
}

/// A datagram the socket refused to `to`. Over a radio a refused send is one more lost
/// datagram: it is counted in `summary`, logged the first time and then at every power of two,
/// and the CP goes on serving the others.
fn count_refused(summary: &mut CpSummary, to: SocketAddr, error: &std::io::Error) {
    summary.send_failures += 1;
    if summary.send_failures.is_power_of_two() {
        tracing::warn!(%to, %error, failures = summary.send_failures, "datagram not sent (counted as lost)");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::grid::PackedGrid;
    use msg::peer_actions::PeerActions;

    /// Issue 16, the netem hosts: a datagram the socket refuses (there a firewall's EPERM;
    /// here a broadcast address without SO_BROADCAST, EACCES) is counted as lost, and the
    /// next one to a reachable vehicle still goes.
    #[tokio::test(flavor = "current_thread")]
    async fn a_refused_send_is_counted_as_lost_and_the_cp_goes_on() {
        let socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let uav = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut summary = CpSummary::default();
        let refused: SocketAddr = ([255, 255, 255, 255], 9).into();
        let mut outbox = Outbox::new();
        outbox.push(b"x", refused);
        outbox.push(b"x", refused);
        outbox.push(b"ok", uav.local_addr().unwrap());
        let mut sent = Vec::new();
        outbox
            .flush(&socket, |_, to, result| match result {
                Ok(()) => sent.push(to),
                Err(error) => count_refused(&mut summary, to, &error),
            })
            .await;
        assert_eq!(summary.send_failures, 2);
        assert_eq!(sent, vec![uav.local_addr().unwrap()]);
        let mut buf = [0u8; 8];
        let n = tokio::time::timeout(Duration::from_secs(2), uav.recv(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(&buf[..n], b"ok");
    }

    /// a_c = [step / 100; k], and accepts gradients for the last two steps.
    struct Scripted {
        k: usize,
        last: u32,
    }

    impl Coordinator for Scripted {
        fn coordinate(
            &mut self,
            _e: u32,
            step: u32,
            observations: &[(VehicleId, &Observation)],
        ) -> Vec<Vec<f32>> {
            self.last = step;
            observations
                .iter()
                .map(|_| vec![step as f32 / 100.0; self.k])
                .collect()
        }

        fn accumulate_gradient(&mut self, _v: VehicleId, _e: u32, step: u32, _g: &[f32]) -> bool {
            step + 2 > self.last
        }
    }

    fn observation(vehicle: usize, step: u32) -> HmaacMessage {
        HmaacMessage::Observation(Observation {
            target: Target::cp(240),
            step,
            episode: 0,
            vehicle: VehicleId::new(vehicle).unwrap(),
            layout: 2,
            scalars: vec![0.1, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            grid: PackedGrid::new(7, 3).unwrap(),
        })
    }

    /// Records, at each decision step, how many observations `observed` had given it since the
    /// last `prepare`; shares one team-map block per step.
    struct Watching {
        unprepared: usize,
        at_steps: std::sync::Arc<std::sync::Mutex<Vec<(u32, usize)>>>,
    }

    impl Coordinator for Watching {
        fn coordinate(
            &mut self,
            _e: u32,
            step: u32,
            observations: &[(VehicleId, &Observation)],
        ) -> Vec<Vec<f32>> {
            self.at_steps.lock().unwrap().push((step, self.unprepared));
            self.unprepared = 0;
            observations.iter().map(|_| vec![0.5; 4]).collect()
        }

        fn accumulate_gradient(&mut self, _v: VehicleId, _e: u32, _s: u32, _g: &[f32]) -> bool {
            false
        }

        fn observed(&mut self, _vehicle: VehicleId, _observation: &Observation) {
            self.unprepared += 1;
        }

        fn prepare(&mut self) {
            self.unprepared = 0;
        }

        fn team_map_blocks(
            &self,
            episode: u32,
            step: u32,
            out: &mut Vec<msg::team_map::TeamMapBlock>,
        ) {
            out.clear();
            out.extend(
                msg::team_map::TeamMapBlock::new(Target::BROADCAST, (step, episode), (4, 4), 0, 4)
                    .ok(),
            );
        }
    }

    /// A step's observations queued together: the deferred work runs before the one that
    /// completes the step (so the step itself has only that one left), and every UAV gets its
    /// action before the team map.
    #[tokio::test(flavor = "current_thread")]
    async fn the_work_before_the_last_observation_and_the_actions_before_the_broadcasts() {
        let socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let cp = socket.local_addr().unwrap();
        let params = CpParams {
            system_id: 240,
            max_vehicles: 200,
            step_deadline: Duration::from_millis(100),
            stats_log_interval_steps: 0,
            replay_state_file: None,
        };
        let at_steps = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let coordinator = Watching {
            unprepared: 0,
            at_steps: at_steps.clone(),
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(run(socket, params, None, 0, Box::new(coordinator), async {
            let _ = stop_rx.await;
        }));
        let n = 5;
        let (uavs, mut enc) = team(n).await;
        let mut dec = Decoder::new();
        let mut buf = [0u8; 512];
        for step in 0..3 {
            // all queued before the CP's task runs again (one thread)
            for (i, s) in uavs.iter().enumerate() {
                s.send_to(&enc[i].encode_hmaac(&observation(i, step)).unwrap(), cp)
                    .await
                    .unwrap();
            }
            for s in &uavs {
                let mut kinds = Vec::new();
                for _ in 0..2 {
                    let got = tokio::time::timeout(Duration::from_secs(2), s.recv(&mut buf))
                        .await
                        .unwrap()
                        .unwrap();
                    kinds.push(match dec.decode_hmaac(&buf[..got]).remove(0).unwrap().1 {
                        HmaacMessage::Coordination(a) => ("action", a.step),
                        HmaacMessage::TeamMap(b) => ("map", b.step),
                        _ => ("other", 0),
                    });
                }
                assert_eq!(kinds, [("action", step), ("map", step)], "step {step}");
            }
        }
        stop_tx.send(()).unwrap();
        let summary = server.await.unwrap().unwrap();
        assert_eq!(summary.team_map_blocks_sent, 3 * n as u64);
        // the first step waits for its deadline (the team is not known yet); after it, the
        // step-completing observation is the only one the step finds unprepared
        let at_steps = at_steps.lock().unwrap().clone();
        assert_eq!(at_steps.len(), 3);
        assert_eq!(&at_steps[1..], [(1, 1), (2, 1)]);
        assert!(
            summary
                .step_timings
                .iter()
                .all(|t| t.coordinated <= t.sent && t.sent <= t.broadcast)
        );
    }

    #[tokio::test(flavor = "current_thread")]
    async fn serves_several_uavs_on_one_socket_and_waits_at_most_the_deadline() {
        let (cp, stop_tx, server) = start_cp(150, None, 8).await;
        let (uavs, mut enc) = team(3).await;
        let mut dec = Decoder::new();
        let mut buf = [0u8; 512];
        // step 0: all three report -> immediate step
        for (i, s) in uavs.iter().enumerate() {
            s.send_to(&enc[i].encode_hmaac(&observation(i, 0)).unwrap(), cp)
                .await
                .unwrap();
        }
        for (i, s) in uavs.iter().enumerate() {
            let n = tokio::time::timeout(Duration::from_secs(2), s.recv(&mut buf))
                .await
                .unwrap()
                .unwrap();
            let (_, m) = dec.decode_hmaac(&buf[..n]).remove(0).unwrap();
            let HmaacMessage::Coordination(a) = m else {
                panic!()
            };
            assert_eq!(a.vehicle(), VehicleId::new(i));
            assert_eq!(a.step, 0);
            assert_eq!(a.action.len(), 8);
        }
        // step 1: UAV 2 is silent -> the step runs at the deadline with its stale observation
        let sent = Instant::now();
        for i in 0..2 {
            uavs[i]
                .send_to(&enc[i].encode_hmaac(&observation(i, 1)).unwrap(), cp)
                .await
                .unwrap();
        }
        let n = tokio::time::timeout(Duration::from_secs(2), uavs[2].recv(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert!(
            sent.elapsed() >= Duration::from_millis(140),
            "waited for the deadline"
        );
        let HmaacMessage::Coordination(a) = dec.decode_hmaac(&buf[..n]).remove(0).unwrap().1 else {
            panic!()
        };
        assert_eq!(a.step, 1, "the silent UAV still gets the new action");
        // step 2: all three report -> runs at once, without waiting for the deadline
        let sent = Instant::now();
        for (i, s) in uavs.iter().enumerate() {
            s.send_to(&enc[i].encode_hmaac(&observation(i, 2)).unwrap(), cp)
                .await
                .unwrap();
        }
        let mut steps = Vec::new();
        for s in &uavs {
            loop {
                let n = tokio::time::timeout(Duration::from_secs(2), s.recv(&mut buf))
                    .await
                    .unwrap()
                    .unwrap();
                let HmaacMessage::Coordination(a) =
                    dec.decode_hmaac(&buf[..n]).remove(0).unwrap().1
                else {
                    panic!()
                };
                if a.step == 2 {
                    steps.push(a.step);
                    break;
                }
            }
        }
        assert_eq!(steps, vec![2, 2, 2]);
        assert!(
            sent.elapsed() < Duration::from_millis(140),
            "no wait when everyone reported"
        );
        stop_tx.send(()).unwrap();
        let summary = server.await.unwrap().unwrap();
        assert_eq!(summary.steps, 3);
        assert_eq!(
            summary.deadline_steps, 2,
            "the first step and the one with a silent UAV"
        );
        assert_eq!(summary.actions_sent, 9);
        assert_eq!(summary.uavs.len(), 3);
        let timings: Vec<_> = summary
            .step_timings
            .iter()
            .map(|t| (t.key.1, t.vehicles, t.at_deadline))
            .collect();
        assert_eq!(
            timings,
            [(0, 3, true), (1, 3, true), (2, 3, false)],
            "one timing per step"
        );
        assert!(
            summary
                .step_timings
                .iter()
                .all(|t| t.coordinated <= t.sent && t.sent < Duration::from_secs(1))
        );
    }
    #[tokio::test(flavor = "current_thread")]
    async fn relays_the_teams_previous_actions_to_maac_uavs() {
        let (cp, stop_tx, server) = start_cp(50, None, 8).await;
        let uavs = futures_bind(2).await;
        let mut enc: Vec<Encoder> = (0..2).map(|i| Encoder::new(i as u8 + 1, 191)).collect();
        let own = |i: usize, step: u32| {
            HmaacMessage::PeerActions(PeerActions {
                target: Target::cp(240),
                step,
                episode: 0,
                first_vehicle: VehicleId::new(i).unwrap(),
                action_dim: 3,
                actions: vec![Some(vec![0.1 * i as f32, 0.5, -0.5])],
            })
        };
        for step in 0..2u32 {
            for (i, s) in uavs.iter().enumerate() {
                s.send_to(&enc[i].encode_hmaac(&observation(i, step)).unwrap(), cp)
                    .await
                    .unwrap();
                // UAV 1 loses its action of step 0
                if !(i == 1 && step == 0) {
                    s.send_to(&enc[i].encode_hmaac(&own(i, step)).unwrap(), cp)
                        .await
                        .unwrap();
                }
            }
            tokio::time::sleep(Duration::from_millis(120)).await;
        }
        let mut dec = Decoder::new();
        let mut buf = [0u8; 512];
        let mut block = None;
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(300), uavs[0].recv(&mut buf)).await
        {
            for (_, m) in dec.decode_hmaac(&buf[..n]).into_iter().flatten() {
                if let HmaacMessage::PeerActions(p) = m {
                    block = Some(p);
                }
            }
        }
        let block = block.expect("a peer-action block");
        assert_eq!((block.step, block.actions.len()), (0, 2));
        assert_eq!(block.actions[0].as_deref(), Some(&[0.0, 0.5, -0.5][..]));
        assert_eq!(
            block.actions[1], None,
            "UAV 1's action of step 0 never arrived"
        );
        stop_tx.send(()).unwrap();
        assert!(server.await.unwrap().unwrap().peer_blocks_sent >= 2);
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_signed_cp_ignores_garbage_unsigned_and_forged_frames_and_keeps_serving() {
        use msg::signing::{FixedSigningClock, SigningTimestamp};
        let key = SigningKey::from_passphrase("swarm key");
        let (cp, stop_tx, server) = start_cp(40, Some(key.clone()), 4).await;
        let uav = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        // garbage, an unsigned observation, one signed with another key
        let mut junk = 12345u64;
        for _ in 0..200 {
            let bytes: Vec<u8> = (0..64)
                .map(|_| {
                    junk = junk.wrapping_mul(6364136223846793005).wrapping_add(1);
                    (junk >> 56) as u8
                })
                .collect();
            uav.send_to(&bytes, cp).await.unwrap();
        }
        uav.send_to(
            &Encoder::new(1, 191)
                .encode_hmaac(&observation(0, 0))
                .unwrap(),
            cp,
        )
        .await
        .unwrap();
        let forger = Signer::new(
            SigningKey::from_passphrase("wrong"),
            0,
            Box::new(SystemSigningClock),
        );
        uav.send_to(
            &Encoder::signed(1, 191, forger)
                .encode_hmaac(&observation(0, 0))
                .unwrap(),
            cp,
        )
        .await
        .unwrap();
        // the real UAV, signed with the key
        let signer = Signer::new(key.clone(), 3, Box::new(SystemSigningClock));
        let mut enc = Encoder::signed(1, 191, signer);
        uav.send_to(&enc.encode_hmaac(&observation(0, 0)).unwrap(), cp)
            .await
            .unwrap();
        let verifier = Verifier::new(key, Box::new(FixedSigningClock(SigningTimestamp(0))));
        let mut dec = Decoder::new().with_verifier(verifier);
        let mut buf = [0u8; 512];
        let n = tokio::time::timeout(Duration::from_secs(2), uav.recv(&mut buf))
            .await
            .unwrap()
            .unwrap();
        let (frame, m) = dec.decode_hmaac(&buf[..n]).remove(0).unwrap();
        assert!(frame.signature.is_some(), "the CP signs its replies");
        assert!(matches!(m, HmaacMessage::Coordination(a) if a.step == 0));
        stop_tx.send(()).unwrap();
        let summary = server.await.unwrap().unwrap();
        assert_eq!(
            (summary.rx.unsigned, summary.rx.forged),
            (1, 1),
            "{:?}",
            summary.rx
        );
        assert!(summary.rx.garbage_bytes > 0 || summary.rx.rejected() > 0);
        assert_eq!(summary.steps, 1);
    }

    fn observation_at(vehicle: usize, episode: u32, step: u32) -> HmaacMessage {
        let HmaacMessage::Observation(mut o) = observation(vehicle, step) else {
            unreachable!()
        };
        o.episode = episode;
        HmaacMessage::Observation(o)
    }

    /// Every UAV reports each of `keys` in turn; returns the keys of the coordination actions
    /// UAV 0 received (each step read until 250 ms pass without one).
    async fn fly(
        cp: SocketAddr,
        uavs: &[UdpSocket],
        enc: &mut [Encoder],
        keys: &[(u32, u32)],
    ) -> Vec<(u32, u32)> {
        let mut dec = Decoder::new();
        let mut buf = [0u8; 512];
        let mut got = Vec::new();
        for &(episode, step) in keys {
            for (i, s) in uavs.iter().enumerate() {
                let bytes = enc[i]
                    .encode_hmaac(&observation_at(i, episode, step))
                    .unwrap();
                s.send_to(&bytes, cp).await.unwrap();
            }
            while let Ok(Ok(n)) =
                tokio::time::timeout(Duration::from_millis(250), uavs[0].recv(&mut buf)).await
            {
                for (_, m) in dec.decode_hmaac(&buf[..n]).into_iter().flatten() {
                    if let HmaacMessage::Coordination(a) = m {
                        got.push((a.episode, a.step));
                    }
                }
                if got.last() == Some(&(episode, step)) {
                    break;
                }
            }
        }
        got
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_stranger_cannot_stop_the_cp_speak_for_a_vehicle_or_forge_its_gradients() {
        // issue 16, finding 1: one unsigned observation with episode = step = u32::MAX froze
        // the CP's steps for the whole team
        let (cp, stop_tx, server) = start_cp(50, None, 4).await;
        let (uavs, mut enc) = team(3).await;
        let before: Vec<(u32, u32)> = (0..4).map(|s| (0, s)).collect();
        assert_eq!(fly(cp, &uavs, &mut enc, &before).await, before);
        let stranger = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let mut forger = Encoder::new(9, 191);
        for message in [
            observation_at(1, u32::MAX, u32::MAX),
            observation_at(1, 0, 4),
            observation_at(5, u32::MAX, u32::MAX),
            observation_at(5, 0, 1000),
            HmaacMessage::CoordinationGradient(msg::onboard_to_ground::CoordinationGradient {
                target: Target::cp(240),
                step: 3,
                episode: 0,
                vehicle: VehicleId::new(0).unwrap(),
                gradient: vec![1.0; 4],
            }),
        ] {
            let bytes = forger.encode_hmaac(&message).unwrap();
            stranger.send_to(&bytes, cp).await.unwrap();
        }
        let after: Vec<(u32, u32)> = (4..9).map(|s| (0, s)).collect();
        assert_eq!(
            fly(cp, &uavs, &mut enc, &after).await,
            after,
            "the team keeps its steps"
        );
        stop_tx.send(()).unwrap();
        let summary = server.await.unwrap().unwrap();
        assert_eq!(summary.steps, 9);
        assert_eq!(
            summary.foreign, 3,
            "vehicle 1's two observations and vehicle 0's gradient from the stranger"
        );
        assert_eq!(summary.too_far_ahead, 2, "the unknown vehicle 5's keys");
        assert_eq!(
            summary.gradients,
            (0, 0),
            "no gradient reached the coordinator"
        );
        assert_eq!(summary.uavs.len(), 3, "vehicle 5 never joined");
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_team_that_restarts_its_step_counter_is_followed() {
        // issue 16, finding 1: UAVs that restarted at step 1 got 1 reply in 4 s
        let (cp, stop_tx, server) = start_cp(50, None, 4).await;
        let (uavs, mut enc) = team(3).await;
        let first: Vec<(u32, u32)> = (0..12).map(|s| (0, s)).collect();
        assert_eq!(fly(cp, &uavs, &mut enc, &first).await, first);
        let again: Vec<(u32, u32)> = (1..9).map(|s| (0, s)).collect();
        let got = fly(cp, &uavs, &mut enc, &again).await;
        assert_eq!(
            got,
            [(0, 4), (0, 5), (0, 6), (0, 7), (0, 8)],
            "followed after every UAV's step went back twice"
        );
        stop_tx.send(()).unwrap();
        let summary = server.await.unwrap().unwrap();
        assert_eq!(summary.team_restarts, 1);
        assert_eq!(summary.steps, 12 + 5);
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_restarted_signed_cp_refuses_frames_captured_before_the_restart() {
        // issue 16, finding 3: signed frames captured before a restart were accepted after it
        let key = SigningKey::from_passphrase("swarm key");
        let dir = std::env::temp_dir().join(format!("cp-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let state = dir.join("cp.replay");
        let uav = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let signer = Signer::new(key.clone(), 3, Box::new(SystemSigningClock));
        let mut enc = Encoder::signed(1, 191, signer);
        let captured = enc.encode_hmaac(&observation(0, 0)).unwrap();
        let mut buf = [0u8; 512];
        // the first CP serves the frame and saves its replay state when it stops
        let (cp, stop_tx, server) =
            start_cp_with(40, Some(key.clone()), 4, Some(state.clone())).await;
        uav.send_to(&captured, cp).await.unwrap();
        assert!(answered(&uav, &mut buf).await, "served before the restart");
        stop_tx.send(()).unwrap();
        assert_eq!(server.await.unwrap().unwrap().steps, 1);
        assert!(state.exists(), "saved at shutdown");
        // the restarted CP restores it: the captured frame is a replay, a new one is served
        let (cp, stop_tx, server) = start_cp_with(40, Some(key), 4, Some(state.clone())).await;
        uav.send_to(&captured, cp).await.unwrap();
        assert!(
            !answered(&uav, &mut buf).await,
            "the replayed frame got an answer"
        );
        uav.send_to(&enc.encode_hmaac(&observation(0, 1)).unwrap(), cp)
            .await
            .unwrap();
        assert!(
            answered(&uav, &mut buf).await,
            "the UAV's next frame is served"
        );
        stop_tx.send(()).unwrap();
        let summary = server.await.unwrap().unwrap();
        assert_eq!(
            (summary.rx.replayed, summary.steps),
            (1, 1),
            "{:?}",
            summary.rx
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `n` UAV sockets on free loopback ports and their unsigned encoders (system ids 1..=n).
    async fn team(n: usize) -> (Vec<UdpSocket>, Vec<Encoder>) {
        let encoders = (0..n).map(|i| Encoder::new(i as u8 + 1, 191)).collect();
        (futures_bind(n).await, encoders)
    }

    /// Whether a datagram arrives on `uav` within 400 ms.
    async fn answered(uav: &UdpSocket, buf: &mut [u8]) -> bool {
        tokio::time::timeout(Duration::from_millis(400), uav.recv(buf))
            .await
            .is_ok()
    }

    /// A CP on a free loopback port with the scripted coordinator; stop it with the sender.
    async fn start_cp(
        deadline_ms: u64,
        key: Option<SigningKey>,
        k: usize,
    ) -> (
        SocketAddr,
        tokio::sync::oneshot::Sender<()>,
        tokio::task::JoinHandle<Result<CpSummary, CpError>>,
    ) {
        start_cp_with(deadline_ms, key, k, None).await
    }

    /// [`start_cp`] keeping its replay state in `replay`.
    async fn start_cp_with(
        deadline_ms: u64,
        key: Option<SigningKey>,
        k: usize,
        replay: Option<std::path::PathBuf>,
    ) -> (
        SocketAddr,
        tokio::sync::oneshot::Sender<()>,
        tokio::task::JoinHandle<Result<CpSummary, CpError>>,
    ) {
        let socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let cp = socket.local_addr().unwrap();
        let params = CpParams {
            system_id: 240,
            max_vehicles: 200,
            step_deadline: Duration::from_millis(deadline_ms),
            stats_log_interval_steps: 0,
            replay_state_file: replay,
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(run(
            socket,
            params,
            key,
            0,
            Box::new(Scripted { k, last: 0 }),
            async move {
                let _ = stop_rx.await;
            },
        ));
        (cp, stop_tx, server)
    }

    async fn futures_bind(n: usize) -> Vec<UdpSocket> {
        let mut out = Vec::new();
        for _ in 0..n {
            out.push(UdpSocket::bind("127.0.0.1:0").await.unwrap());
        }
        out
    }
}
