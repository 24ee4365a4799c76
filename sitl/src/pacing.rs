//! How the simulation keeps up with the wall clock, sans-I/O: the runtime tells a
//! [`LagMonitor`] after every chunk how far simulated time (divided by the speed factor) runs
//! behind the wall clock and how long the chunk's work took; the monitor says when to report
//! (on falling behind, every [`REPORT_EVERY`] while behind, on catching up) and keeps the
//! counters that go into the exit summary and every episode's results ([`PacingResults`]).

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Lag past which the simulation counts as behind the wall clock (25 chunks of 2 ms).
pub const BEHIND_THRESHOLD: Duration = Duration::from_millis(50);
/// While behind, a report this often (wall time).
pub const REPORT_EVERY: Duration = Duration::from_secs(5);

/// What the runtime should log after a chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LagReport {
    /// The lag just passed [`BEHIND_THRESHOLD`].
    FellBehind {
        /// The lag now.
        lag: Duration,
        /// Times the simulation has fallen behind since the start, this one included.
        events: u64,
    },
    /// Still behind, [`REPORT_EVERY`] after the last report.
    StillBehind {
        /// The lag now.
        lag: Duration,
        /// Wall time behind in this spell.
        for_: Duration,
        /// Falling-behind events since the start.
        events: u64,
        /// Wall time behind since the start.
        total: Duration,
    },
    /// The lag fell back under the threshold.
    CaughtUp {
        /// How long this spell lasted (wall time).
        after: Duration,
    },
}

/// The pacing figures of a run, as written in each episode's results and the exit summary.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PacingResults {
    /// Simulated seconds per wall-clock second since the start, divided by the speed factor
    /// (1: kept up exactly).
    pub realtime_factor: f64,
    /// Share of the wall time the simulation thread spent working (physics, the vehicles'
    /// MAVLink, the radio), not waiting for the clock: the margin is `1 - load`.
    pub load: f64,
    /// Times the simulation fell more than [`BEHIND_THRESHOLD`] behind.
    pub behind_events: u64,
    /// Wall time spent behind, s.
    pub behind_s: f64,
    /// The largest lag seen, s.
    pub max_behind_s: f64,
}

/// Follows the lag; see the module doc.
#[derive(Debug, Clone, Default)]
pub struct LagMonitor {
    /// Wall time (since the start) when the current spell began, while behind.
    behind_since: Option<Duration>,
    last_report: Duration,
    events: u64,
    /// Wall time behind in finished spells.
    behind_closed: Duration,
    max_lag: Duration,
    busy: Duration,
    wall: Duration,
}

impl LagMonitor {
    /// A monitor at the start of a run.
    pub fn new() -> Self {
        Self::default()
    }

    /// After a chunk: `wall` since the start, the `lag` behind the wall clock (zero when
    /// ahead), and the chunk's working time `busy`.
    pub fn observe(&mut self, wall: Duration, lag: Duration, busy: Duration) -> Option<LagReport> {
        self.wall = self.wall.max(wall);
        self.busy += busy;
        self.max_lag = self.max_lag.max(lag);
        let behind = lag > BEHIND_THRESHOLD;
        match (self.behind_since, behind) {
            (None, true) => {
                self.behind_since = Some(wall);
                self.last_report = wall;
                self.events += 1;
                Some(LagReport::FellBehind {
                    lag,
                    events: self.events,
                })
            }
            (Some(since), true) if wall.saturating_sub(self.last_report) >= REPORT_EVERY => {
                self.last_report = wall;
                let for_ = wall.saturating_sub(since);
                Some(LagReport::StillBehind {
                    lag,
                    for_,
                    events: self.events,
                    total: self.behind_closed + for_,
                })
            }
            (Some(since), false) => {
                self.behind_since = None;
                let after = wall.saturating_sub(since);
                self.behind_closed += after;
                Some(LagReport::CaughtUp { after })
            }
            _ => None,
        }
    }

    /// The figures so far, with `simulated` time reached at `speed`.
    pub fn results(&self, simulated: Duration, speed: f64) -> PacingResults {
        let wall = self.wall.as_secs_f64();
        let open = self
            .behind_since
            .map_or(Duration::ZERO, |since| self.wall.saturating_sub(since));
        PacingResults {
            realtime_factor: if wall > 0.0 {
                simulated.as_secs_f64() / speed / wall
            } else {
                1.0
            },
            load: if wall > 0.0 {
                (self.busy.as_secs_f64() / wall).min(1.0)
            } else {
                0.0
            },
            behind_events: self.events,
            behind_s: (self.behind_closed + open).as_secs_f64(),
            max_behind_s: self.max_lag.as_secs_f64(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn keeping_up_reports_nothing_and_counts_the_load() {
        let mut m = LagMonitor::new();
        for k in 1..=1000 {
            assert_eq!(
                m.observe(ms(2 * k), ms(1), Duration::from_micros(500)),
                None
            );
        }
        let r = m.results(Duration::from_secs(2), 1.0);
        assert_eq!(r.behind_events, 0);
        assert_eq!(r.behind_s, 0.0);
        assert!((r.load - 0.25).abs() < 1e-9, "{r:?}");
        assert!((r.realtime_factor - 1.0).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn a_long_spell_behind_is_reported_when_it_starts_every_five_seconds_and_when_it_ends() {
        let mut m = LagMonitor::new();
        let mut reports = Vec::new();
        // 1 s on time, 12 s behind, 1 s on time again, then 1 s behind that stays open
        for k in 0..15_000u64 {
            let lag = if (1000..13_000).contains(&k) || k >= 14_000 {
                ms(200)
            } else {
                ms(0)
            };
            if let Some(r) = m.observe(ms(k), lag, ms(1)) {
                reports.push((k, r));
            }
        }
        let kinds: Vec<_> = reports
            .iter()
            .map(|(k, r)| match r {
                LagReport::FellBehind { events, .. } => (*k, "fell", *events),
                LagReport::StillBehind { events, .. } => (*k, "still", *events),
                LagReport::CaughtUp { .. } => (*k, "caught up", 0),
            })
            .collect();
        assert_eq!(
            kinds,
            [
                (1000, "fell", 1),
                (6000, "still", 1),
                (11_000, "still", 1),
                (13_000, "caught up", 0),
                (14_000, "fell", 2),
            ]
        );
        let r = m.results(ms(15_000), 1.0);
        assert_eq!(r.behind_events, 2);
        // 12 s closed, 1 s (minus the last millisecond) open
        assert!((r.behind_s - 12.999).abs() < 1e-9, "{r:?}");
        assert!((r.max_behind_s - 0.2).abs() < 1e-12);
        assert!(
            (r.load - 15.0 / 14.999).abs() < 1e-3 || r.load == 1.0,
            "{r:?}"
        );
    }

    #[test]
    fn lag_at_the_threshold_is_not_behind() {
        let mut m = LagMonitor::new();
        assert_eq!(m.observe(ms(10), BEHIND_THRESHOLD, ms(1)), None);
        assert!(matches!(
            m.observe(ms(12), BEHIND_THRESHOLD + ms(1), ms(1)),
            Some(LagReport::FellBehind { events: 1, .. })
        ));
    }
}
