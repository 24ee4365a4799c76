//! The start-up sequence of a companion computer next to PX4, as a pure state machine: wait for
//! the autopilot's heartbeat and a valid position, stream setpoints, set `MIS_TAKEOFF_ALT`, arm,
//! take off, enter OFFBOARD. Every command is re-sent until the vehicle's state shows it took effect (MAVLink
//! is lossy), and the sequence fails with a reason after a timeout.
//!
//! The runtime calls [`Startup::step`] at its setpoint rate with the latest [`VehicleView`] and
//! sends what it asks for; it streams hold setpoints the whole time, which PX4 needs before it
//! accepts OFFBOARD.

use std::time::Duration;

use crate::vehicle_view::VehicleView;

/// What the runtime should send now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// PARAM_SET `MIS_TAKEOFF_ALT` to this height, m.
    SetTakeoffAltitude(f64),
    /// MAV_CMD_COMPONENT_ARM_DISARM (arm).
    Arm,
    /// MAV_CMD_NAV_TAKEOFF to this height above home, m.
    Takeoff(f64),
    /// DO_SET_MODE OFFBOARD.
    Offboard,
}

/// Where the sequence is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No heartbeat yet.
    WaitHeartbeat,
    /// Heartbeat, but no position or no GPS fix.
    WaitPosition,
    /// Streaming setpoints before asking for anything.
    Prime,
    /// Setting the take-off height parameter.
    SettingTakeoffAltitude,
    /// Asking to arm.
    Arming,
    /// Asking to take off and climbing.
    TakingOff,
    /// Asking for OFFBOARD.
    EnteringOffboard,
    /// In OFFBOARD: the decision loop flies.
    Ready,
    /// Gave up.
    Failed(&'static str),
}

/// Timing of the sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartupParams {
    /// Take-off height above home, m.
    pub takeoff_alt_m: f64,
    /// Setpoints streamed before the first command.
    pub prime: Duration,
    /// A command is re-sent this often until it takes effect.
    pub retry: Duration,
    /// Each phase may take at most this long.
    pub timeout: Duration,
}

impl Default for StartupParams {
    fn default() -> Self {
        Self {
            takeoff_alt_m: 10.0,
            prime: Duration::from_secs(1),
            retry: Duration::from_secs(1),
            timeout: Duration::from_secs(60),
        }
    }
}

/// The start-up state machine.
#[derive(Debug, Clone)]
pub struct Startup {
    params: StartupParams,
    phase: Phase,
    entered: Duration,
    last_request: Option<Duration>,
}

impl Startup {
    /// At the beginning.
    pub fn new(params: StartupParams) -> Self {
        Self {
            params,
            phase: Phase::WaitHeartbeat,
            entered: Duration::ZERO,
            last_request: None,
        }
    }

    /// Where it is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    fn enter(&mut self, phase: Phase, now: Duration) {
        self.phase = phase;
        self.entered = now;
        self.last_request = None;
    }

    fn ask(&mut self, now: Duration, request: Request) -> Option<Request> {
        let due = self
            .last_request
            .is_none_or(|t| now.saturating_sub(t) >= self.params.retry);
        if due {
            self.last_request = Some(now);
            Some(request)
        } else {
            None
        }
    }

    /// Advances with the vehicle as `view` shows it at `now` (the runtime's clock); returns
    /// the command to send, if any.
    pub fn step(&mut self, now: Duration, view: &VehicleView) -> Option<Request> {
        if matches!(self.phase, Phase::Ready | Phase::Failed(_)) {
            return None;
        }
        if self.phase != Phase::WaitHeartbeat
            && now.saturating_sub(self.entered) > self.params.timeout
        {
            let why = match self.phase {
                Phase::WaitPosition => "no valid position",
                Phase::SettingTakeoffAltitude => "MIS_TAKEOFF_ALT not set",
                Phase::Arming => "arming refused",
                Phase::TakingOff => "take-off did not reach its height",
                Phase::EnteringOffboard => "OFFBOARD refused",
                _ => "start-up stalled",
            };
            self.phase = Phase::Failed(why);
            return None;
        }
        match self.phase {
            Phase::WaitHeartbeat if view.heartbeats > 0 => self.enter(Phase::WaitPosition, now),
            Phase::WaitPosition if view.gps_ok && view.position_ned_m.is_some() => {
                self.enter(Phase::Prime, now)
            }
            Phase::Prime if now.saturating_sub(self.entered) >= self.params.prime => {
                let next = if view.in_offboard() && view.armed && !view.on_ground {
                    Phase::Ready
                } else {
                    Phase::SettingTakeoffAltitude
                };
                self.enter(next, now);
            }
            Phase::SettingTakeoffAltitude => {
                let want = self.params.takeoff_alt_m as f32;
                if view
                    .takeoff_alt_param
                    .is_some_and(|alt| (alt - want).abs() < 1e-3)
                {
                    let next = if view.armed {
                        Phase::TakingOff
                    } else {
                        Phase::Arming
                    };
                    self.enter(next, now);
                } else {
                    return self.ask(now, Request::SetTakeoffAltitude(self.params.takeoff_alt_m));
                }
            }
            Phase::Arming => {
                if view.armed {
                    self.enter(Phase::TakingOff, now);
                } else {
                    return self.ask(now, Request::Arm);
                }
            }
            Phase::TakingOff => {
                let high_enough = view
                    .altitude_m()
                    .is_some_and(|alt| alt >= self.params.takeoff_alt_m - 0.5);
                if high_enough && !view.on_ground {
                    self.enter(Phase::EnteringOffboard, now);
                } else if !view.armed {
                    // disarmed again (PX4 auto-disarms when no take-off follows): arm again
                    self.enter(Phase::Arming, now);
                } else {
                    return self.ask(now, Request::Takeoff(self.params.takeoff_alt_m));
                }
            }
            Phase::EnteringOffboard => {
                if view.in_offboard() {
                    self.enter(Phase::Ready, now);
                } else {
                    return self.ask(now, Request::Offboard);
                }
            }
            _ => {}
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn walks_through_every_phase_and_retries() {
        let mut s = Startup::new(StartupParams::default());
        let mut v = VehicleView::new();
        assert_eq!(s.step(ms(0), &v), None);
        v.heartbeats = 1;
        s.step(ms(100), &v);
        assert_eq!(s.phase(), Phase::WaitPosition);
        v.gps_ok = true;
        v.position_ned_m = Some(([0.0, 0.0, 0.0], ms(100)));
        s.step(ms(200), &v);
        assert_eq!(s.phase(), Phase::Prime);
        assert_eq!(s.step(ms(700), &v), None, "still priming");
        s.step(ms(1300), &v);
        assert_eq!(s.phase(), Phase::SettingTakeoffAltitude);
        assert_eq!(
            s.step(ms(1300), &v),
            Some(Request::SetTakeoffAltitude(10.0))
        );
        v.takeoff_alt_param = Some(10.0);
        s.step(ms(1300), &v);
        assert_eq!(s.phase(), Phase::Arming);
        assert_eq!(s.step(ms(1300), &v), Some(Request::Arm));
        assert_eq!(
            s.step(ms(1800), &v),
            None,
            "no resend before the retry period"
        );
        assert_eq!(s.step(ms(2400), &v), Some(Request::Arm), "resent");
        v.armed = true;
        s.step(ms(2500), &v);
        assert_eq!(s.phase(), Phase::TakingOff);
        assert_eq!(s.step(ms(2500), &v), Some(Request::Takeoff(10.0)));
        v.on_ground = false;
        v.position_ned_m = Some(([0.0, 0.0, -9.8], ms(9000)));
        s.step(ms(9000), &v);
        assert_eq!(s.phase(), Phase::EnteringOffboard);
        assert_eq!(s.step(ms(9000), &v), Some(Request::Offboard));
        v.custom_mode = crate::vehicle_view::PX4_OFFBOARD;
        s.step(ms(9100), &v);
        assert_eq!(s.phase(), Phase::Ready);
        assert_eq!(s.step(ms(9200), &v), None);
    }

    #[test]
    fn gives_up_with_a_reason() {
        let mut s = Startup::new(StartupParams {
            timeout: Duration::from_secs(5),
            ..StartupParams::default()
        });
        let mut v = VehicleView::new();
        v.heartbeats = 1;
        s.step(ms(0), &v);
        s.step(ms(6000), &v);
        assert_eq!(s.phase(), Phase::Failed("no valid position"));
    }

    #[test]
    fn an_auto_disarm_during_take_off_goes_back_to_arming() {
        let mut s = Startup::new(StartupParams::default());
        let mut v = VehicleView::new();
        v.heartbeats = 1;
        v.gps_ok = true;
        v.position_ned_m = Some(([0.0; 3], ms(0)));
        v.armed = true;
        v.takeoff_alt_param = Some(10.0);
        s.step(ms(0), &v);
        s.step(ms(10), &v);
        s.step(ms(1100), &v);
        s.step(ms(1200), &v);
        assert_eq!(s.phase(), Phase::TakingOff);
        v.armed = false;
        s.step(ms(1300), &v);
        assert_eq!(s.phase(), Phase::Arming);
    }
}
