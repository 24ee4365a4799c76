//! The onboard's clock rules, pure: when a decision is due, when a heartbeat goes out, when the
//! autopilot counts as lost (and back), and when the pilot has stalled. Every method takes the
//! time it is asked at, so the rules are tested without a runtime; [`crate::runtime`] feeds
//! it the events and acts on its answers.
//!
//! Decisions: a step result no decision has taken yet is due at once. While no simulator has
//! shown itself (no step result, no ego grid) and the timer may pace (`!wait_for_simulator`),
//! a decision is also due every `decision_period` of autopilot time (its `time_boot_ms`, not the
//! wall clock: a simulator runs faster than real time). Once a simulator has shown itself its
//! step results alone pace the decisions: a timer-paced decision racing a step result would
//! split one world step in two.

use std::time::Duration;

use tokio::time::Instant;

/// The autopilot counts as lost after this long without a message.
pub const LINK_TIMEOUT: Duration = Duration::from_secs(3);
/// Heartbeats to the autopilot, as a companion computer sends them.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// The pilot counts as stalled after this many decision periods without a decision.
pub const STALL_PERIODS: u32 = 3;

/// What a setpoint tick should do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Send a heartbeat now.
    pub heartbeat: bool,
    /// The autopilot has been silent for [`LINK_TIMEOUT`] (or never spoke): send no setpoint.
    pub silent: bool,
    /// The link was lost at this tick (it had been heard before).
    pub lost_now: bool,
}

/// The onboard's timing state.
#[derive(Debug, Clone, PartialEq)]
pub struct Pacing {
    decision_period: Duration,
    wait_for_simulator: bool,
    last_heard: Option<Instant>,
    lost: bool,
    last_heartbeat: Option<Instant>,
    last_decision: Option<Instant>,
    last_decision_boot_ms: u32,
    simulator_seen: bool,
}

impl Pacing {
    /// Nothing heard, nothing decided yet.
    pub fn new(decision_period: Duration, wait_for_simulator: bool) -> Self {
        Self {
            decision_period,
            wait_for_simulator,
            last_heard: None,
            lost: false,
            last_heartbeat: None,
            last_decision: None,
            last_decision_boot_ms: 0,
            simulator_seen: false,
        }
    }

    /// The autopilot spoke at `now`; `true` when this ends a loss of the link.
    pub fn heard(&mut self, now: Instant) -> bool {
        self.last_heard = Some(now);
        std::mem::replace(&mut self.lost, false)
    }

    /// A setpoint tick at `now`: whether a heartbeat is due (it counts as sent), whether the
    /// autopilot is silent, and whether the link was lost just now.
    pub fn tick(&mut self, now: Instant) -> Tick {
        let heartbeat = self
            .last_heartbeat
            .is_none_or(|t| now - t >= HEARTBEAT_PERIOD);
        if heartbeat {
            self.last_heartbeat = Some(now);
        }
        let silent = self.last_heard.is_none_or(|t| now - t > LINK_TIMEOUT);
        let lost_now = silent && !self.lost && self.last_heard.is_some();
        if lost_now {
            self.lost = true;
        }
        Tick {
            heartbeat,
            silent,
            lost_now,
        }
    }

    /// A simulator message arrived (a new step result or an ego grid): the timer paces no more.
    pub fn simulator_seen(&mut self) {
        self.simulator_seen = true;
    }

    /// Whether a decision is due (see the module docs): `undecided_result` when a step result
    /// no decision has taken yet is held, `time_boot_ms` the autopilot's clock.
    pub fn decision_due(&self, undecided_result: bool, time_boot_ms: u32) -> bool {
        let since = time_boot_ms.saturating_sub(self.last_decision_boot_ms);
        undecided_result
            || (!self.simulator_seen
                && !self.wait_for_simulator
                && u128::from(since) >= self.decision_period.as_millis())
    }

    /// A decision was taken at `now`, autopilot time `time_boot_ms`.
    pub fn decided(&mut self, now: Instant, time_boot_ms: u32) {
        self.last_decision = Some(now);
        self.last_decision_boot_ms = time_boot_ms;
    }

    /// The pilot has not decided for [`STALL_PERIODS`] decision periods (or never has): the
    /// vehicle is told to hold.
    pub fn stalled(&self, now: Instant) -> bool {
        self.last_decision
            .is_none_or(|t| now - t > self.decision_period * STALL_PERIODS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_secs(1);

    #[test]
    fn the_timer_paces_decisions_only_until_a_simulator_shows_itself_and_never_when_told_to_wait() {
        // next to a real autopilot: every period of autopilot time
        let mut p = Pacing::new(PERIOD, false);
        assert!(!p.decision_due(false, 999));
        assert!(p.decision_due(false, 1000));
        p.decided(Instant::now(), 1000);
        assert!(!p.decision_due(false, 1999));
        assert!(p.decision_due(false, 2000));
        // an ego grid or step result arrived: the timer is done, results alone decide
        p.simulator_seen();
        assert!(!p.decision_due(false, 60_000));
        assert!(p.decision_due(true, 0));
        // waiting for a held world: nothing before its first step result, then its results
        let p = Pacing::new(PERIOD, true);
        assert!(!p.decision_due(false, 60_000));
        assert!(p.decision_due(true, 0));
    }

    #[test]
    fn heartbeats_go_out_once_a_period_and_the_first_tick_sends_one() {
        let t0 = Instant::now();
        let mut p = Pacing::new(PERIOD, false);
        assert!(p.tick(t0).heartbeat);
        assert!(!p.tick(t0 + Duration::from_millis(999)).heartbeat);
        assert!(p.tick(t0 + HEARTBEAT_PERIOD).heartbeat);
    }

    #[test]
    fn the_link_is_lost_once_after_the_timeout_and_back_when_heard() {
        let t0 = Instant::now();
        let mut p = Pacing::new(PERIOD, false);
        // never heard: silent, but nothing was lost
        let tick = p.tick(t0);
        assert!(tick.silent && !tick.lost_now);
        assert!(!p.heard(t0), "a first message ends no loss");
        assert!(!p.tick(t0 + LINK_TIMEOUT).silent);
        let late = t0 + LINK_TIMEOUT + Duration::from_millis(1);
        let tick = p.tick(late);
        assert!(tick.silent && tick.lost_now);
        // lost once, not at every silent tick
        let tick = p.tick(late + SECOND);
        assert!(tick.silent && !tick.lost_now);
        assert!(p.heard(late + SECOND), "the link is back");
        assert!(!p.heard(late + SECOND), "and back only once");
    }

    const SECOND: Duration = Duration::from_secs(1);

    #[test]
    fn the_pilot_stalls_after_three_periods_without_a_decision() {
        let t0 = Instant::now();
        let mut p = Pacing::new(PERIOD, false);
        assert!(p.stalled(t0), "no decision yet");
        p.decided(t0, 0);
        assert!(!p.stalled(t0 + PERIOD * 3));
        assert!(p.stalled(t0 + PERIOD * 3 + Duration::from_millis(1)));
    }
}
