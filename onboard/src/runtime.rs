//! The onboard event loop: one task that merges the autopilot's messages, a setpoint timer and
//! the shutdown signal (the mini-redis / dora shape), runs the start-up sequence, asks the
//! [`Pilot`] for a velocity once per decision step, and streams safe setpoints.
//!
//! The loop's state is one struct (`Runtime`, private) with one method per event: the
//! autopilot's messages, the CP's, a setpoint tick, shutdown. The clock rules it follows are the
//! pure [`crate::pacing::Pacing`].
//!
//! Timing: setpoints stream at [`SETPOINT_PERIOD`] (tokio's clock, so tests can pause it). A
//! decision step begins when the simulator's HMAAC_STEP_RESULT for the previous step arrives;
//! next to a real autopilot (no simulator: no step result ever arrived) every
//! `decision_period` of autopilot time. Once any simulator message (step result or ego grid)
//! has arrived, the timer paces no more decisions; with `wait_for_simulator` it never does, so
//! an onboard in OFFBOARD before a held world starts takes no decision whose count-keyed upload
//! would collide with the world's step 0.
//!
//! Failsafes: while the autopilot is silent for [`LINK_TIMEOUT`] no setpoint is sent, so PX4's
//! own offboard-loss failsafe takes over; when it speaks again the start-up sequence resumes
//! (re-entering OFFBOARD if needed). If the pilot has not decided for three decision periods the
//! vehicle is told to hold. On shutdown the vehicle is commanded to land (or hold) first.

use std::future::Future;
use std::time::Duration;

use msg::HmaacMessage;
use msg::MavMessage;
use msg::dialect::hmaac::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavModeFlag, MavParamType,
    MavState, MavType, PARAM_SET_DATA, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use msg::ids::VehicleId;
use msg::onboard_to_ground::Observation;
use msg::sitl_to_onboard::{EgoGrid, StepResult};
use tokio::time::{Instant, MissedTickBehavior};

use crate::autopilot_link::{AutopilotLink, LinkError};
use crate::cp_link::{CpLink, CpLinkError};
use crate::pacing::Pacing;
use crate::safety::{Command, SafetyLimits};
use crate::startup::{Phase, Request, Startup, StartupParams};
use crate::tracking::{Reference, TrajectoryParams, TrajectoryPoint};
use crate::vehicle_view::VehicleView;

/// Setpoint stream period (20 Hz, ten times PX4's minimum).
pub const SETPOINT_PERIOD: Duration = Duration::from_millis(50);
pub use crate::pacing::LINK_TIMEOUT;

/// What the pilot sees at a decision step.
#[derive(Debug, Clone, PartialEq)]
pub struct DecisionInput<'a> {
    /// Decision step: with a simulator, the world step that just ended (its step result's
    /// `step`), so that every UAV's observation of one world step carries the same key however
    /// late each onboard began to decide; without one, the count of decisions so far.
    pub step: u32,
    /// Local NED position, m.
    pub position_ned_m: [f64; 3],
    /// Local NED velocity, m/s (LOCAL_POSITION_NED's `vx, vy, vz`).
    pub velocity_ned_m_s: [f64; 3],
    /// Heading, rad.
    pub yaw_rad: f64,
    /// The simulator's ego grid, if one has arrived.
    pub ego_grid: Option<&'a EgoGrid>,
    /// The outcome of the previous step, if the simulator reported one.
    pub last_result: Option<&'a StepResult>,
    /// The last coordination action received from the CP (None before the first, or without a CP).
    pub coordination: Option<&'a [f32]>,
    /// The CP step `(episode, step)` that produced [`Self::coordination`].
    pub coordination_key: Option<(u32, u32)>,
    /// The CP's team map received for the newest episode, `(episode, map)` (`share_team_map`).
    pub team_map: Option<(u32, &'a task::ExploredMap)>,
}

/// What the pilot decided for one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Velocity request: north m/s, east m/s, yaw rate rad/s (the safety limits apply after).
    pub request: [f64; 3],
    /// The observation to upload to the CP, if the pilot builds one.
    pub upload: Option<Observation>,
}

/// Decides a velocity each step. [`crate::pilot::ActorPilot`] (the frozen HMAAC actor) is one;
/// tests use scripted ones.
pub trait Pilot: Send {
    /// The decision for this step.
    fn decide(&mut self, input: &DecisionInput<'_>) -> Decision;

    /// Messages for the CP that became ready since the last call (coordination gradients
    /// computed off the decision loop); polled after every decision and every setpoint tick.
    /// Must not block.
    fn poll_uploads(&mut self, _out: &mut Vec<HmaacMessage>) {}
}

/// What to do when asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnShutdown {
    /// MAV_CMD_NAV_LAND.
    Land,
    /// DO_SET_MODE AUTO.LOITER.
    Hold,
}

/// The runtime's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuntimeParams {
    /// The vehicle.
    pub vehicle: VehicleId,
    /// Setpoint limits and geofence.
    pub safety: SafetyLimits,
    /// Start-up timing and take-off height.
    pub startup: StartupParams,
    /// Decision period without a simulator.
    pub decision_period: Duration,
    /// What to command on shutdown.
    pub on_shutdown: OnShutdown,
    /// Fly each request as the lab world's trajectory from it ([`crate::tracking`]), or `None`:
    /// as a velocity setpoint.
    pub trajectory: Option<TrajectoryParams>,
    /// Only the simulator's step results pace decisions (`[flight] wait_for_simulator`).
    pub wait_for_simulator: bool,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunSummary {
    /// Decision steps taken.
    pub decisions: u32,
    /// Setpoints sent.
    pub setpoints: u64,
    /// Setpoints the safety layer changed.
    pub interventions: u64,
    /// Times the autopilot link was lost.
    pub link_losses: u32,
    /// The start-up reached OFFBOARD.
    pub reached_offboard: bool,
    /// Observations uploaded to the CP.
    pub observations_sent: u64,
    /// Coordination actions accepted from the CP.
    pub coordination_received: u64,
    /// Team-map blocks merged from the CP (`share_team_map`).
    pub team_map_blocks: u64,
    /// Coordination gradients uploaded to the CP.
    pub gradients_sent: u64,
    /// Datagrams to the CP the socket refused (counted as lost, see `CpLink::send`).
    pub cp_send_failures: u64,
    /// Frame-level counters of the autopilot link (rejected frames by reason).
    pub autopilot_rx: msg::codec::RxStats,
    /// Frame-level counters of the CP link (zero without one).
    pub cp_rx: msg::codec::RxStats,
}

/// Why the runtime stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The autopilot link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The CP link failed (sending; a silent CP is not an error).
    #[error(transparent)]
    Cp(#[from] CpLinkError),
    /// The start-up sequence gave up.
    #[error("start-up failed: {0}")]
    Startup(&'static str),
}

fn command(vehicle: VehicleId, command: MavCmd, params: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: vehicle.system_id(),
        target_component: 1,
        confirmation: 0,
    })
}

fn request_message(vehicle: VehicleId, request: Request) -> MavMessage {
    match request {
        Request::SetTakeoffAltitude(alt) => MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: alt as f32,
            target_system: vehicle.system_id(),
            target_component: 1,
            param_id: "MIS_TAKEOFF_ALT".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
        Request::Arm => command(
            vehicle,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        // NaN altitude: PX4 climbs to MIS_TAKEOFF_ALT; the height is checked by the start-up
        Request::Takeoff(_) => command(
            vehicle,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        ),
        Request::Offboard => command(
            vehicle,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    }
}

/// Velocity north/east and yaw rate at a fixed altitude (position z used).
const VELOCITY_AT_ALTITUDE: u16 = 1 | 2 | 32 | 64 | 128 | 256 | 1024;
/// Position and yaw (hold).
const POSITION_AND_YAW: u16 = 8 | 16 | 32 | 64 | 128 | 256 | 2048;
/// Position, velocity and acceleration north/east with a yaw rate, at a fixed altitude (a
/// trajectory point).
const TRAJECTORY_AT_ALTITUDE: u16 = 32 | 256 | 1024;

/// The trajectory setpoint for `point` with yaw rate `yaw_rate_rad_s` at `altitude_m`.
fn trajectory_setpoint(
    vehicle: VehicleId,
    point: &TrajectoryPoint,
    yaw_rate_rad_s: f64,
    altitude_m: f64,
) -> MavMessage {
    let [n, e] = point.position_ne_m;
    let [vn, ve] = point.velocity_ne_m_s;
    let [an, ae] = point.acceleration_ne_m_s2;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: n as f32,
        y: e as f32,
        z: -altitude_m as f32,
        vx: vn as f32,
        vy: ve as f32,
        afx: an as f32,
        afy: ae as f32,
        yaw_rate: yaw_rate_rad_s as f32,
        type_mask: PositionTargetTypemask::from_bits_retain(TRAJECTORY_AT_ALTITUDE),
        target_system: vehicle.system_id(),
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

fn setpoint(
    vehicle: VehicleId,
    command: Command,
    hold: ([f64; 3], f64),
    altitude_m: f64,
) -> MavMessage {
    let (type_mask, x, y, vx, vy, yaw, yaw_rate) = match command {
        Command::Velocity {
            north_m_s,
            east_m_s,
            yaw_rate_rad_s,
        } => (
            VELOCITY_AT_ALTITUDE,
            0.0,
            0.0,
            north_m_s,
            east_m_s,
            0.0,
            yaw_rate_rad_s,
        ),
        Command::Hold => (
            POSITION_AND_YAW,
            hold.0[0],
            hold.0[1],
            0.0,
            0.0,
            hold.1,
            0.0,
        ),
    };
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: x as f32,
        y: y as f32,
        z: -altitude_m as f32,
        vx: vx as f32,
        vy: vy as f32,
        yaw: yaw as f32,
        yaw_rate: yaw_rate as f32,
        type_mask: PositionTargetTypemask::from_bits_retain(type_mask),
        target_system: vehicle.system_id(),
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

/// The setpoint for `cmd` of the vehicle as `view` shows it (`None` before its position is
/// known): with a reference a velocity is flown as the reference's next trajectory point (a
/// hold clears the reference); otherwise as [`setpoint`]; a hold is flown at the fence's hold
/// point for the vehicle's position, at the current height and heading.
fn setpoint_at(
    params: &RuntimeParams,
    reference: Option<&mut Reference>,
    cmd: Command,
    view: &VehicleView,
) -> Option<MavMessage> {
    let (position, at) = view.position_ned_m?;
    let [n, e, _] = position;
    let [vn, ve, _] = view.velocity_ned_m_s;
    match (cmd, reference) {
        (
            Command::Velocity {
                north_m_s,
                east_m_s,
                yaw_rate_rad_s,
            },
            Some(reference),
        ) => {
            reference.set_target([north_m_s, east_m_s]);
            let point = reference.advance(at, [n, e], [vn, ve]);
            return Some(trajectory_setpoint(
                params.vehicle,
                &point,
                yaw_rate_rad_s,
                params.startup.takeoff_alt_m,
            ));
        }
        (Command::Hold, Some(reference)) => reference.clear(),
        _ => {}
    }
    let yaw_rad = view.yaw_rad;
    let [hold_n, hold_e] = params.safety.hold_point([position[0], position[1]]);
    let hold = ([hold_n, hold_e, position[2]], yaw_rad.unwrap_or(0.0));
    Some(setpoint(
        params.vehicle,
        cmd,
        hold,
        params.startup.takeoff_alt_m,
    ))
}

/// The key of a decision's observation ([`DecisionInput::step`]): the simulator's step that just
/// ended when it reported one, else the count of decisions so far. An onboard that began deciding
/// a step after the others (its startup finished a step later) would otherwise label every
/// observation one step behind theirs, and the CP would pair its observation of step `t + 1`
/// with theirs of step `t`.
fn decision_step(last_result: Option<&StepResult>, decisions: u32) -> u32 {
    last_result.map_or(decisions, |r| r.step)
}

/// What to stream between decisions: the last request within the safety limits at the latest
/// position while `flying` (OFFBOARD reached, the pilot deciding), else a hold.
fn streamed_command(
    params: &RuntimeParams,
    current: Option<[f64; 3]>,
    flying: bool,
    view: &VehicleView,
) -> Command {
    match (current, view.position_ned_m) {
        (Some(request), Some((p, _))) if flying => params.safety.apply([p[0], p[1]], request).0,
        _ => Command::Hold,
    }
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// Decisions between two info-level "flying" log lines (every decision is logged at debug).
const LOG_EVERY_DECISIONS: u32 = 10;

/// The event loop's state: the links, the pilot, what the autopilot's stream shows, the
/// start-up sequence, the clock rules, and the last request.
struct Runtime {
    link: AutopilotLink,
    cp: Option<CpLink>,
    params: RuntimeParams,
    pilot: Box<dyn Pilot>,
    start: Instant,
    view: VehicleView,
    startup: Startup,
    pacing: Pacing,
    summary: RunSummary,
    /// The last decision's velocity request; the safety limits are applied to it again at every
    /// setpoint with the latest position, so the fence acts between decisions too.
    current: Option<[f64; 3]>,
    reference: Option<Reference>,
    uploads: Vec<HmaacMessage>,
}

/// The CP link's next messages, or never without a CP.
async fn recv_cp(cp: Option<&mut CpLink>) -> Result<Vec<HmaacMessage>, CpLinkError> {
    match cp {
        Some(cp) => cp.recv().await,
        None => std::future::pending().await,
    }
}

impl Runtime {
    fn new(
        link: AutopilotLink,
        cp: Option<CpLink>,
        params: RuntimeParams,
        pilot: Box<dyn Pilot>,
    ) -> Self {
        Self {
            link,
            cp,
            params,
            pilot,
            start: Instant::now(),
            view: VehicleView::new(),
            startup: Startup::new(params.startup),
            pacing: Pacing::new(params.decision_period, params.wait_for_simulator),
            summary: RunSummary::default(),
            current: None,
            reference: params
                .trajectory
                .map(|t| Reference::new(t, params.safety.fence, params.safety.brake_accel_m_s2)),
            uploads: Vec::new(),
        }
    }

    fn vehicle(&self) -> usize {
        self.params.vehicle.index()
    }

    /// Whether the pilot is flying: OFFBOARD reached and the pilot deciding.
    fn flying(&self) -> bool {
        self.startup.phase() == Phase::Ready && !self.pacing.stalled(Instant::now())
    }

    /// The CP link delivered (or failed to): the link keeps the newest coordination action
    /// itself; other messages (MAAC peers) are not used here.
    fn on_cp(&self, received: Result<Vec<HmaacMessage>, CpLinkError>) {
        if let Err(err) = received {
            tracing::warn!(vehicle = self.vehicle(), %err, "CP link receive failed");
        }
    }

    /// The autopilot's messages: the view, the link's liveness, trajectory points at the
    /// autopilot's position rate, and a decision when one is due.
    async fn on_autopilot(&mut self, messages: Vec<MavMessage>) -> Result<(), RuntimeError> {
        if !messages.is_empty() && self.pacing.heard(Instant::now()) {
            tracing::info!(vehicle = self.vehicle(), "autopilot link back");
            if self.startup.phase() == Phase::Ready && !self.view.in_offboard() {
                self.startup = Startup::new(self.params.startup);
            }
        }
        let before = self.view.step_results.len();
        let measured_before = self.view.position_ned_m.map(|(_, at)| at);
        for m in &messages {
            self.view.update(m);
        }
        let new_result = self.view.step_results.len() > before;
        // A trajectory is streamed at the autopilot's position rate (its clock, not the
        // setpoint timer's: with the simulator ahead of the wall clock the timer's 20 Hz
        // would be a few points per simulated second).
        let measured = self.view.position_ned_m.map(|(_, at)| at);
        let flying = self.flying() && self.current.is_some();
        if self.reference.is_some() && measured != measured_before && flying {
            let cmd = streamed_command(&self.params, self.current, flying, &self.view);
            self.send_setpoint(cmd).await?;
        }
        if new_result || self.view.ego_grid.is_some() {
            self.pacing.simulator_seen();
        }
        // a result no decision has taken yet (they are cleared at each decision): the one just
        // in, or one that came before this onboard was ready, such as sitl's step 0 at the
        // world's start
        let due = self
            .pacing
            .decision_due(!self.view.step_results.is_empty(), self.view.time_boot_ms);
        if self.startup.phase() == Phase::Ready && due {
            self.decide().await?;
        }
        Ok(())
    }

    /// One decision step: the pilot's request, made safe and sent at once, the observation and
    /// whatever else the pilot has for the CP uploaded. Nothing before the position and heading
    /// are known.
    async fn decide(&mut self) -> Result<(), RuntimeError> {
        let Some(((p, _), yaw)) = self.view.position_ned_m.zip(self.view.yaw_rad) else {
            return Ok(());
        };
        let vehicle = self.vehicle();
        let coordination = self.cp.as_ref().and_then(|c| c.coordination());
        let input = DecisionInput {
            step: decision_step(self.view.step_results.last(), self.summary.decisions),
            position_ned_m: p,
            velocity_ned_m_s: self.view.velocity_ned_m_s,
            yaw_rad: yaw,
            ego_grid: self.view.ego_grid.as_ref(),
            last_result: self.view.step_results.last(),
            coordination: coordination.map(|a| a.action.as_slice()),
            coordination_key: coordination.map(|a| (a.episode, a.step)),
            team_map: self.cp.as_ref().and_then(|c| c.team_map()),
        };
        let decision = {
            let _step = tracing::debug_span!("step", vehicle, step = input.step).entered();
            let decision = self.pilot.decide(&input);
            tracing::debug!(
                step = input.step,
                cp_step = ?input.coordination_key,
                reward = input.last_result.map(|r| r.reward),
                "decision"
            );
            if (input.step + 1).is_multiple_of(LOG_EVERY_DECISIONS) {
                tracing::info!(
                    vehicle,
                    step = input.step,
                    cp_step = ?input.coordination_key,
                    coordination_received = self.cp.as_ref().map_or(0, |c| c.stats().coordination_received),
                    gradients_sent = self.summary.gradients_sent,
                    "flying"
                );
            }
            decision
        };
        let (cmd, why) = self.params.safety.apply([p[0], p[1]], decision.request);
        if why != Default::default() {
            self.summary.interventions += 1;
        }
        // The new velocity goes out at once, not at the next setpoint tick: with the simulator
        // ahead of the wall clock (its speed factor) a tick's wait would be an actuation delay
        // of up to SETPOINT_PERIOD x speed of simulated time.
        self.send_setpoint(cmd).await?;
        self.current = Some(decision.request);
        self.summary.decisions += 1;
        self.pacing.decided(Instant::now(), self.view.time_boot_ms);
        self.view.step_results.clear();
        if let (Some(cp), Some(obs)) = (self.cp.as_mut(), decision.upload) {
            cp.send(&HmaacMessage::Observation(obs)).await?;
        }
        self.send_uploads().await
    }

    /// A setpoint tick: uploads, the heartbeat, the link's failsafe, the start-up sequence and
    /// the streamed setpoint.
    async fn on_tick(&mut self) -> Result<(), RuntimeError> {
        self.send_uploads().await?;
        let now = Instant::now();
        let tick = self.pacing.tick(now);
        if tick.heartbeat {
            self.link.send(&heartbeat()).await?;
        }
        if tick.lost_now {
            self.summary.link_losses += 1;
            tracing::warn!(
                vehicle = self.vehicle(),
                "autopilot link lost: setpoints stop, PX4's failsafe takes over"
            );
        }
        if tick.silent {
            return Ok(());
        }
        if let Some(request) = self.startup.step(now - self.start, &self.view) {
            self.link
                .send(&request_message(self.params.vehicle, request))
                .await?;
        }
        if let Phase::Failed(why) = self.startup.phase() {
            return Err(RuntimeError::Startup(why));
        }
        self.summary.reached_offboard |= self.startup.phase() == Phase::Ready;
        let cmd = streamed_command(&self.params, self.current, self.flying(), &self.view);
        self.send_setpoint(cmd).await
    }

    /// Sends the setpoint of `cmd` (none before the position is known) and counts it.
    async fn send_setpoint(&mut self, cmd: Command) -> Result<(), RuntimeError> {
        if let Some(m) = setpoint_at(&self.params, self.reference.as_mut(), cmd, &self.view) {
            self.link.send(&m).await?;
            self.summary.setpoints += 1;
        }
        Ok(())
    }

    /// Sends what the pilot has ready for the CP (dropped without a CP link).
    async fn send_uploads(&mut self) -> Result<(), RuntimeError> {
        self.uploads.clear();
        self.pilot.poll_uploads(&mut self.uploads);
        if let Some(cp) = self.cp.as_mut() {
            for m in self.uploads.drain(..) {
                cp.send(&m).await?;
                if matches!(m, HmaacMessage::CoordinationGradient(_)) {
                    self.summary.gradients_sent += 1;
                }
            }
        }
        Ok(())
    }

    /// Commands the shutdown action, closes the links and returns what the run did.
    async fn shut_down(mut self) -> Result<RunSummary, RuntimeError> {
        let vehicle = self.params.vehicle;
        let last = match self.params.on_shutdown {
            OnShutdown::Land => command(
                vehicle,
                MavCmd::MAV_CMD_NAV_LAND,
                [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
            ),
            OnShutdown::Hold => command(
                vehicle,
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
            ),
        };
        // commands are not acknowledged reliably over UDP: send it a few times
        for _ in 0..3 {
            self.link.send(&last).await?;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        self.link.flush()?;
        self.link.close().await;
        let mut summary = self.summary;
        summary.autopilot_rx = self.link.rx_stats();
        if let Some(cp) = self.cp.as_mut() {
            cp.close().await;
            summary.coordination_received = cp.stats().coordination_received;
            summary.team_map_blocks = cp.stats().team_map_blocks;
            summary.observations_sent = cp.stats().sent;
            summary.cp_send_failures = cp.stats().send_failures;
            summary.cp_rx = *cp.rx_stats();
        }
        Ok(summary)
    }
}

/// Runs until `shutdown` completes (or the start-up fails).
pub async fn run(
    link: AutopilotLink,
    cp: Option<CpLink>,
    params: RuntimeParams,
    pilot: Box<dyn Pilot>,
    shutdown: impl Future<Output = ()>,
) -> Result<RunSummary, RuntimeError> {
    let mut rt = Runtime::new(link, cp, params, pilot);
    let mut ticker = tokio::time::interval(SETPOINT_PERIOD);
    ticker.set_missed_tick_behavior(MissedTickBehavior::Delay);
    tokio::pin!(shutdown);
    tracing::info!(vehicle = rt.vehicle(), cp = rt.cp.is_some(), "runtime up");
    // Speak first: PX4 latches the first sender on a link.
    rt.link.send(&heartbeat()).await?;
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            received = recv_cp(rt.cp.as_mut()) => rt.on_cp(received),
            received = rt.link.recv() => rt.on_autopilot(received?).await?,
            _ = ticker.tick() => rt.on_tick().await?,
        }
    }
    rt.shut_down().await
}

#[cfg(test)]
mod tests {
    use super::decision_step;

    use crate::pilot::tests::result;

    #[test]
    fn a_late_starter_keys_its_observations_by_the_world_step_not_its_decision_count() {
        // two onboards see world step 37 end; one has decided 37 times, the other (its startup
        // finished a step later) 36 times: both upload the observation of step 37
        assert_eq!(decision_step(Some(&result(37, (0, 0))), 37), 37);
        assert_eq!(decision_step(Some(&result(37, (0, 0))), 36), 37);
        // without a simulator the count of decisions is all there is
        assert_eq!(decision_step(None, 5), 5);
    }
}
