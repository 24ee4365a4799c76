//! The commander: arming, flight modes and failsafes with PX4 semantics, as a pure state machine.
//!
//! Inputs: commands (arm, disarm, takeoff, land, return, mode changes), offboard setpoints already
//! converted to the local NED frame, and the vehicle's true state at every physics tick.
//! Output of [`Commander::update`]: what the motors do ([`Output`]): off, spinning at idle on the
//! ground, or flying a [`Setpoint`] through the cascaded controller.
//!
//! PX4 rules reproduced (parameter names in brackets):
//! - arming needs a valid position (the simulated GPS has a fix after [`CommanderParams::gps_fix_delay`]);
//!   otherwise TEMPORARILY_REJECTED. Disarming in the air is DENIED unless forced.
//! - an armed vehicle that has not taken off disarms after `COM_DISARM_PRFLT`; one that has
//!   flown and landed disarms after `COM_DISARM_LAND` (negative: never).
//! - takeoff is refused while disarmed; AUTO.TAKEOFF climbs at `MPC_TKO_SPEED` to
//!   `MIS_TAKEOFF_ALT` (or the asked altitude) and switches to AUTO.LOITER there.
//! - AUTO.LAND descends at `MPC_LAND_SPEED` holding its horizontal position.
//! - AUTO.RTL climbs to `RTL_RETURN_ALT` (or stays higher), flies home and lands.
//! - OFFBOARD is accepted only while setpoints arrive (the last one younger than `COM_OF_LOSS_T`);
//!   when they stop for longer, the failsafe `COM_OBL_RC_ACT` takes over (0, 1, 2: position hold
//!   reported as POSCTL, there being no RC; 3 return; 4 land; 5 hold; 6, 7 disarm).
//! - manual modes (MANUAL, ALTCTL, STABILIZED, ACRO) and AUTO.MISSION / AUTO.READY are refused
//!   with TEMPORARILY_REJECTED: there is no RC and no mission.

use std::time::Duration;

use nalgebra::{Vector2, Vector3};

use super::modes::FlightMode;
use super::params::ParamTable;
use crate::control::Setpoint;
use crate::dynamics::State;

/// Outcome of a command, mapped to `MAV_RESULT` by the endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandResult {
    /// Valid and done, or started.
    Accepted,
    /// Valid, but not possible in the present state.
    TemporarilyRejected,
    /// Not allowed.
    Denied,
}

/// `MAV_LANDED_STATE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandedState {
    /// On the ground.
    OnGround,
    /// Taking off.
    Takeoff,
    /// Flying.
    InAir,
    /// Landing.
    Landing,
}

/// What the motors do this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// Disarmed: motors stopped.
    Off,
    /// Armed on the ground: motors at idle.
    Idle,
    /// Fly this setpoint.
    Fly(Setpoint),
}

/// Something worth a STATUSTEXT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Armed.
    Armed,
    /// Disarmed (the reason).
    Disarmed(&'static str),
    /// Left the ground.
    TakeoffDetected,
    /// Touched down.
    Landed,
    /// Offboard setpoints stopped; the failsafe took over.
    OffboardLost,
}

/// What `COM_OBL_RC_ACT` asks for when offboard setpoints stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffboardLossAction {
    /// Hold position, reported as POSCTL (values 0, 1, 2: without RC they all end here).
    Position,
    /// Return to launch (3).
    Return,
    /// Land (4).
    Land,
    /// Hold, AUTO.LOITER (5).
    Hold,
    /// Disarm (6 terminate, 7 disarm).
    Disarm,
}

/// The commander's parameters, read from the vehicle's [`ParamTable`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommanderParams {
    /// `MIS_TAKEOFF_ALT`, m above home.
    pub takeoff_alt_m: f64,
    /// `COM_OF_LOSS_T`.
    pub offboard_loss_timeout: Duration,
    /// `COM_OBL_RC_ACT`.
    pub offboard_loss_action: OffboardLossAction,
    /// `COM_DISARM_LAND` (None: never).
    pub disarm_after_land: Option<Duration>,
    /// `COM_DISARM_PRFLT` (None: never).
    pub disarm_preflight: Option<Duration>,
    /// `MPC_LAND_SPEED`, m/s.
    pub land_speed_m_s: f64,
    /// `MPC_TKO_SPEED`, m/s.
    pub takeoff_speed_m_s: f64,
    /// `RTL_RETURN_ALT`, m above home.
    pub rtl_alt_m: f64,
    /// Simulated time until the GPS has a fix and the position is valid.
    pub gps_fix_delay: Duration,
}

fn seconds(value: f64) -> Option<Duration> {
    (value >= 0.0 && value.is_finite()).then(|| Duration::from_secs_f64(value))
}

impl CommanderParams {
    /// Reads the commander's parameters from `table`.
    pub fn from_table(table: &ParamTable) -> Self {
        let action = match table.get("COM_OBL_RC_ACT") as i64 {
            3 => OffboardLossAction::Return,
            4 => OffboardLossAction::Land,
            5 => OffboardLossAction::Hold,
            6 | 7 => OffboardLossAction::Disarm,
            _ => OffboardLossAction::Position,
        };
        Self {
            takeoff_alt_m: table.get("MIS_TAKEOFF_ALT"),
            offboard_loss_timeout: seconds(table.get("COM_OF_LOSS_T"))
                .unwrap_or(Duration::from_secs(1)),
            offboard_loss_action: action,
            disarm_after_land: seconds(table.get("COM_DISARM_LAND")),
            disarm_preflight: seconds(table.get("COM_DISARM_PRFLT")),
            land_speed_m_s: table.get("MPC_LAND_SPEED"),
            takeoff_speed_m_s: table.get("MPC_TKO_SPEED"),
            rtl_alt_m: table.get("RTL_RETURN_ALT"),
            gps_fix_delay: Duration::from_secs(1),
        }
    }
}

/// Where the return-to-launch is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlPhase {
    Climb,
    Return,
}

/// A return-to-launch in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rtl {
    phase: RtlPhase,
    /// Return altitude above home, m.
    alt_m: f64,
    yaw_rad: f64,
    /// Where the climb started.
    start_xy: Vector2<f64>,
}

/// The state machine; see the module doc.
#[derive(Debug, Clone)]
pub struct Commander {
    params: CommanderParams,
    armed: bool,
    mode: FlightMode,
    failsafe: bool,
    armed_at: Duration,
    flown_since_arming: bool,
    landed_since: Option<Duration>,
    was_landed: bool,
    hold: Option<(Vector3<f64>, f64)>,
    takeoff_target: Option<(Vector3<f64>, f64)>,
    takeoff_start_z: f64,
    takeoff_started: Duration,
    land_xy: Option<(Vector2<f64>, f64)>,
    rtl: Option<Rtl>,
    offboard: Option<(Duration, Setpoint)>,
    events: Vec<Event>,
}

impl Commander {
    /// Disarmed in AUTO.LOITER, as PX4 boots.
    pub fn new(params: CommanderParams) -> Self {
        Self {
            params,
            armed: false,
            mode: FlightMode::AutoLoiter,
            failsafe: false,
            armed_at: Duration::ZERO,
            flown_since_arming: false,
            landed_since: None,
            was_landed: true,
            hold: None,
            takeoff_target: None,
            takeoff_start_z: 0.0,
            takeoff_started: Duration::ZERO,
            land_xy: None,
            rtl: None,
            offboard: None,
            events: Vec::new(),
        }
    }

    /// Replaces the parameters (after a PARAM_SET).
    pub fn set_params(&mut self, params: CommanderParams) {
        self.params = params;
    }

    /// Armed flag.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Present mode.
    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    /// A failsafe is active.
    pub fn in_failsafe(&self) -> bool {
        self.failsafe
    }

    /// The position is valid (GPS fix).
    pub fn position_valid(&self, now: Duration) -> bool {
        now >= self.params.gps_fix_delay
    }

    /// `MAV_LANDED_STATE` of the vehicle.
    pub fn landed_state(&self, state: &State) -> LandedState {
        match (state.landed, self.armed, self.mode) {
            (true, _, _) | (_, false, _) => LandedState::OnGround,
            (false, true, FlightMode::AutoTakeoff) => LandedState::Takeoff,
            (false, true, FlightMode::AutoLand) => LandedState::Landing,
            _ => LandedState::InAir,
        }
    }

    /// Events since the last call (for STATUSTEXT).
    pub fn drain_events(&mut self) -> impl Iterator<Item = Event> + '_ {
        self.events.drain(..)
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM with param1 = 1.
    pub fn arm(&mut self, now: Duration, state: &State) -> CommandResult {
        if self.armed {
            return CommandResult::Accepted;
        }
        if !self.position_valid(now) || !state.landed {
            return CommandResult::TemporarilyRejected;
        }
        self.armed = true;
        self.armed_at = now;
        self.flown_since_arming = false;
        self.landed_since = Some(now);
        self.events.push(Event::Armed);
        if self.mode != FlightMode::Offboard {
            self.enter_hold(self.mode_or_loiter(), state);
        }
        CommandResult::Accepted
    }

    fn mode_or_loiter(&self) -> FlightMode {
        match self.mode {
            FlightMode::Posctl => FlightMode::Posctl,
            _ => FlightMode::AutoLoiter,
        }
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM with param1 = 0 (`force` = param2 21196).
    pub fn disarm(&mut self, state: &State, force: bool) -> CommandResult {
        if !self.armed {
            return CommandResult::Accepted;
        }
        if !state.landed && !force {
            return CommandResult::Denied;
        }
        self.do_disarm(if force { "forced" } else { "commanded" });
        CommandResult::Accepted
    }

    fn do_disarm(&mut self, why: &'static str) {
        self.armed = false;
        self.failsafe = false;
        self.takeoff_target = None;
        self.rtl = None;
        self.events.push(Event::Disarmed(why));
        if matches!(self.mode, FlightMode::AutoTakeoff | FlightMode::AutoRtl) {
            self.mode = FlightMode::AutoLoiter;
        }
    }

    /// MAV_CMD_NAV_TAKEOFF; `altitude_m` above home, `None` = `MIS_TAKEOFF_ALT`.
    pub fn takeoff(
        &mut self,
        now: Duration,
        state: &State,
        altitude_m: Option<f64>,
    ) -> CommandResult {
        if !self.armed || !self.position_valid(now) {
            return CommandResult::TemporarilyRejected;
        }
        let altitude = altitude_m
            .filter(|a| a.is_finite() && *a > 0.0)
            .unwrap_or(self.params.takeoff_alt_m);
        let p = state.position_ned_m;
        self.takeoff_target = Some((Vector3::new(p.x, p.y, -altitude), state.yaw_rad()));
        self.takeoff_start_z = p.z;
        self.takeoff_started = now;
        self.set(FlightMode::AutoTakeoff);
        CommandResult::Accepted
    }

    /// MAV_CMD_NAV_LAND.
    pub fn land(&mut self, state: &State) -> CommandResult {
        if !self.armed {
            return CommandResult::TemporarilyRejected;
        }
        self.land_xy = Some((state.position_ned_m.xy(), state.yaw_rad()));
        self.set(FlightMode::AutoLand);
        CommandResult::Accepted
    }

    /// MAV_CMD_NAV_RETURN_TO_LAUNCH.
    pub fn return_to_launch(&mut self, state: &State) -> CommandResult {
        if !self.armed || state.landed {
            return CommandResult::TemporarilyRejected;
        }
        self.rtl = Some(Rtl {
            phase: RtlPhase::Climb,
            alt_m: (-state.position_ned_m.z).max(self.params.rtl_alt_m),
            yaw_rad: state.yaw_rad(),
            start_xy: state.position_ned_m.xy(),
        });
        self.set(FlightMode::AutoRtl);
        CommandResult::Accepted
    }

    /// A stored offboard setpoint (already in local NED) arrived at `now`.
    pub fn offboard_setpoint(&mut self, now: Duration, setpoint: Setpoint) {
        self.offboard = Some((now, setpoint));
    }

    fn offboard_fresh(&self, now: Duration) -> bool {
        self.offboard
            .is_some_and(|(t, _)| now.saturating_sub(t) <= self.params.offboard_loss_timeout)
    }

    /// DO_SET_MODE / SET_MODE.
    pub fn set_mode(&mut self, now: Duration, state: &State, mode: FlightMode) -> CommandResult {
        match mode {
            FlightMode::Offboard => {
                if !self.offboard_fresh(now) {
                    return CommandResult::TemporarilyRejected;
                }
                self.set(FlightMode::Offboard);
                CommandResult::Accepted
            }
            FlightMode::AutoLoiter | FlightMode::Posctl => {
                self.enter_hold(mode, state);
                CommandResult::Accepted
            }
            FlightMode::AutoTakeoff => self.takeoff(now, state, None),
            FlightMode::AutoLand => self.land(state),
            FlightMode::AutoRtl => self.return_to_launch(state),
            FlightMode::Manual
            | FlightMode::Altctl
            | FlightMode::Stabilized
            | FlightMode::Acro
            | FlightMode::AutoMission
            | FlightMode::AutoReady => CommandResult::TemporarilyRejected,
        }
    }

    fn set(&mut self, mode: FlightMode) {
        self.mode = mode;
        self.failsafe = false;
    }

    fn enter_hold(&mut self, mode: FlightMode, state: &State) {
        self.hold = Some((state.position_ned_m, state.yaw_rad()));
        self.set(mode);
    }

    /// One tick: failsafes, mode transitions, auto-disarm, and what the motors should do.
    pub fn update(&mut self, now: Duration, state: &State) -> Output {
        self.track_ground(now, state);
        if !self.armed {
            return Output::Off;
        }
        if self.mode == FlightMode::Offboard && !self.offboard_fresh(now) {
            self.offboard_lost(state);
            if !self.armed {
                return Output::Off;
            }
        }
        let setpoint = match self.mode {
            FlightMode::Offboard => self.offboard.map(|(_, sp)| sp),
            FlightMode::AutoTakeoff => self.takeoff_setpoint(now, state),
            FlightMode::AutoLand => self.land_xy.map(|(xy, yaw)| Setpoint {
                position_xy_ned_m: Some(xy),
                velocity_z_ned_m_s: Some(self.params.land_speed_m_s),
                yaw_rad: Some(yaw),
                ..Setpoint::default()
            }),
            FlightMode::AutoRtl => self.rtl_setpoint(state),
            _ => self
                .hold
                .map(|(p, yaw)| Setpoint::position(p).with_yaw(yaw)),
        };
        match setpoint {
            // on the ground, a setpoint that does not ask to climb keeps the motors at idle
            Some(sp) if state.landed && !asks_to_climb(&sp, state) => Output::Idle,
            Some(sp) => Output::Fly(sp),
            None => Output::Idle,
        }
    }

    fn track_ground(&mut self, now: Duration, state: &State) {
        if state.landed != self.was_landed {
            self.was_landed = state.landed;
            if state.landed {
                self.landed_since = Some(now);
                if self.armed {
                    self.events.push(Event::Landed);
                }
            } else if self.armed {
                self.flown_since_arming = true;
                self.landed_since = None;
                self.events.push(Event::TakeoffDetected);
            }
        }
        if !self.armed || !state.landed {
            return;
        }
        let on_ground_for = now.saturating_sub(self.landed_since.unwrap_or(now));
        let limit = if self.flown_since_arming {
            self.params.disarm_after_land
        } else if self.mode == FlightMode::AutoTakeoff {
            None
        } else {
            self.params.disarm_preflight
        };
        if limit.is_some_and(|limit| on_ground_for >= limit) {
            self.do_disarm(if self.flown_since_arming {
                "landed"
            } else {
                "no takeoff"
            });
        }
    }

    fn offboard_lost(&mut self, state: &State) {
        self.events.push(Event::OffboardLost);
        match self.params.offboard_loss_action {
            OffboardLossAction::Position => self.enter_hold(FlightMode::Posctl, state),
            OffboardLossAction::Hold => self.enter_hold(FlightMode::AutoLoiter, state),
            OffboardLossAction::Land => {
                let _ = self.land(state);
            }
            OffboardLossAction::Return => {
                if self.return_to_launch(state) != CommandResult::Accepted {
                    let _ = self.land(state);
                }
            }
            OffboardLossAction::Disarm => self.do_disarm("offboard lost"),
        }
        self.failsafe = self.armed;
    }

    fn takeoff_setpoint(&mut self, now: Duration, state: &State) -> Option<Setpoint> {
        let (target, yaw) = self.takeoff_target?;
        if (state.position_ned_m.z - target.z).abs() < 0.2 && !state.landed {
            self.hold = Some((target, yaw));
            self.takeoff_target = None;
            self.set(FlightMode::AutoLoiter);
            return Some(Setpoint::position(target).with_yaw(yaw));
        }
        // climb along a ramp at MPC_TKO_SPEED, as PX4's takeoff does
        let climbed =
            self.params.takeoff_speed_m_s * now.saturating_sub(self.takeoff_started).as_secs_f64();
        let z = (self.takeoff_start_z - 0.5 - climbed).max(target.z);
        Some(Setpoint::position(Vector3::new(target.x, target.y, z)).with_yaw(yaw))
    }

    fn rtl_setpoint(&mut self, state: &State) -> Option<Setpoint> {
        let mut rtl = self.rtl?;
        let p = state.position_ned_m;
        let (alt, yaw) = (rtl.alt_m, rtl.yaw_rad);
        match rtl.phase {
            RtlPhase::Climb => {
                if -p.z >= alt - 0.5 {
                    rtl.phase = RtlPhase::Return;
                    self.rtl = Some(rtl);
                }
                let xy = rtl.start_xy;
                Some(Setpoint::position(Vector3::new(xy.x, xy.y, -alt)).with_yaw(yaw))
            }
            RtlPhase::Return => {
                if p.xy().norm() < 0.5 {
                    self.rtl = None;
                    self.land_xy = Some((Vector2::zeros(), yaw));
                    self.set(FlightMode::AutoLand);
                }
                Some(Setpoint::position(Vector3::new(0.0, 0.0, -alt)).with_yaw(yaw))
            }
        }
    }
}

/// Whether a setpoint would lift a landed vehicle off.
fn asks_to_climb(sp: &Setpoint, state: &State) -> bool {
    let climb_by_position = sp
        .position_z_ned_m
        .is_some_and(|z| z < state.position_ned_m.z - 0.1);
    let climb_by_velocity =
        sp.position_z_ned_m.is_none() && sp.velocity_z_ned_m_s.is_some_and(|vz| vz < -0.05);
    climb_by_position || climb_by_velocity
}

#[cfg(test)]
#[path = "commander_tests.rs"]
mod tests;
