//! Telemetry streams of one link: which messages go out how often, PX4's default rates, changed
//! by MAV_CMD_SET_MESSAGE_INTERVAL. Rates are in simulated time.

use std::time::Duration;

use super::links::LinkKind;

/// Message ids of the streams a vehicle can send.
pub mod ids {
    /// HEARTBEAT.
    pub const HEARTBEAT: u32 = 0;
    /// SYS_STATUS.
    pub const SYS_STATUS: u32 = 1;
    /// GPS_RAW_INT.
    pub const GPS_RAW_INT: u32 = 24;
    /// ATTITUDE.
    pub const ATTITUDE: u32 = 30;
    /// ATTITUDE_QUATERNION.
    pub const ATTITUDE_QUATERNION: u32 = 31;
    /// LOCAL_POSITION_NED.
    pub const LOCAL_POSITION_NED: u32 = 32;
    /// GLOBAL_POSITION_INT.
    pub const GLOBAL_POSITION_INT: u32 = 33;
    /// BATTERY_STATUS.
    pub const BATTERY_STATUS: u32 = 147;
    /// EXTENDED_SYS_STATE.
    pub const EXTENDED_SYS_STATE: u32 = 245;
    /// HOME_POSITION.
    pub const HOME_POSITION: u32 = 242;
}

/// PX4's default rate (Hz) of each stream on each link (`configure_streams_to_default`, with the
/// SITL overrides of the GCS link).
fn default_rate_hz(kind: LinkKind, id: u32) -> f64 {
    use ids::*;
    match (kind, id) {
        (_, HEARTBEAT) => 1.0,
        (LinkKind::Api, SYS_STATUS | EXTENDED_SYS_STATE) => 5.0,
        (LinkKind::Gcs, SYS_STATUS | EXTENDED_SYS_STATE) => 1.0,
        (_, GLOBAL_POSITION_INT) => 50.0,
        (LinkKind::Api, LOCAL_POSITION_NED) => 30.0,
        (LinkKind::Gcs, LOCAL_POSITION_NED) => 50.0,
        (LinkKind::Api, ATTITUDE) => 100.0,
        (LinkKind::Gcs, ATTITUDE) => 50.0,
        (_, ATTITUDE_QUATERNION) => 50.0,
        (_, HOME_POSITION | BATTERY_STATUS) => 0.5,
        (LinkKind::Api, GPS_RAW_INT) => 10.0,
        (LinkKind::Gcs, GPS_RAW_INT) => 5.0,
        _ => 0.0,
    }
}

/// Every stream id.
pub const STREAM_IDS: [u32; 10] = [
    ids::HEARTBEAT,
    ids::SYS_STATUS,
    ids::EXTENDED_SYS_STATE,
    ids::GLOBAL_POSITION_INT,
    ids::LOCAL_POSITION_NED,
    ids::ATTITUDE,
    ids::ATTITUDE_QUATERNION,
    ids::HOME_POSITION,
    ids::GPS_RAW_INT,
    ids::BATTERY_STATUS,
];

/// Fastest interval a stream may be set to (200 Hz, twice PX4's fastest default stream).
const MIN_INTERVAL: Duration = Duration::from_millis(5);

/// Messages per simulated second one link's streams may send together. PX4 scales its streams
/// down to a link's data rate; here a request that would take the link past this budget gets
/// what is left of it (at least 1 Hz). The defaults use 252 (API) and 209 (GCS), so
/// a client may roughly double them; a stranger setting every stream to 1 us gets 600 datagrams a
/// second per link instead of 10 000.
pub const LINK_BUDGET_HZ: f64 = 600.0;

/// The slowest rate the budget cuts a requested stream to.
const MIN_RATE_HZ: f64 = 1.0;

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    interval: Option<Duration>,
    next_due: Duration,
}

/// The streams of one link.
#[derive(Debug, Clone)]
pub struct StreamTable {
    kind: LinkKind,
    streams: Vec<Stream>,
}

fn interval_of_rate(rate_hz: f64) -> Option<Duration> {
    (rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / rate_hz))
}

impl StreamTable {
    /// PX4's defaults for a link of kind `kind`.
    pub fn new(kind: LinkKind) -> Self {
        let streams = STREAM_IDS
            .iter()
            .map(|&id| Stream {
                id,
                interval: interval_of_rate(default_rate_hz(kind, id)),
                next_due: Duration::ZERO,
            })
            .collect();
        Self { kind, streams }
    }

    /// Streams due at `now`, each rescheduled one interval later.
    pub fn due(&mut self, now: Duration, out: &mut Vec<u32>) {
        for s in &mut self.streams {
            if let Some(interval) = s.interval
                && now >= s.next_due
            {
                out.push(s.id);
                // skip missed slots rather than bursting to catch up
                s.next_due = (s.next_due + interval).max(now);
            }
        }
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: `interval_us` -1 stops, 0 restores the default, else the
    /// interval. `false` for a message this vehicle does not stream (PX4 answers FAILED).
    pub fn set_interval(&mut self, id: u32, interval_us: f32, now: Duration) -> bool {
        let kind = self.kind;
        if !self.streams.iter().any(|s| s.id == id) {
            return false;
        }
        let wanted = if interval_us < -0.5 {
            None
        } else if interval_us < 0.5 {
            interval_of_rate(default_rate_hz(kind, id))
        } else if interval_us.is_finite() {
            Some(Duration::from_secs_f64(f64::from(interval_us) * 1e-6).max(MIN_INTERVAL))
        } else {
            return false;
        };
        // what the link's other streams already send, and what the budget leaves this one
        let others: f64 = self
            .streams
            .iter()
            .filter(|s| s.id != id)
            .filter_map(|s| s.interval)
            .map(|d| 1.0 / d.as_secs_f64())
            .sum();
        let left = (LINK_BUDGET_HZ - others).max(MIN_RATE_HZ);
        let interval = wanted.map(|d| d.max(Duration::from_secs_f64(1.0 / left)));
        if let Some(s) = self.streams.iter_mut().find(|s| s.id == id) {
            s.interval = interval;
            s.next_due = now;
        }
        true
    }

    /// Messages per simulated second all streams of the link send.
    pub fn total_rate_hz(&self) -> f64 {
        self.streams
            .iter()
            .filter_map(|s| s.interval)
            .map(|d| 1.0 / d.as_secs_f64())
            .sum()
    }

    /// The interval for MESSAGE_INTERVAL: µs, -1 when stopped, `None` if not a stream.
    pub fn interval_us(&self, id: u32) -> Option<i32> {
        self.streams.iter().find(|s| s.id == id).map(|s| {
            s.interval
                .map_or(-1, |d| i32::try_from(d.as_micros()).unwrap_or(i32::MAX))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(table: &mut StreamTable, id: u32, seconds: u64) -> usize {
        let mut out = Vec::new();
        for ms in 0..seconds * 1000 {
            table.due(Duration::from_millis(ms), &mut out);
        }
        out.iter().filter(|&&x| x == id).count()
    }

    /// Issue 16, finding 2: 160 SET_MESSAGE_INTERVAL(1 us) commands made sitl send about
    /// 119 000 datagrams/s; now no stream runs past 200 Hz and a link's streams together stay
    /// within its budget, while the defaults and a client's moderate requests are untouched.
    #[test]
    fn requested_rates_are_clamped_per_stream_and_within_the_links_budget() {
        for kind in [LinkKind::Api, LinkKind::Gcs] {
            let mut t = StreamTable::new(kind);
            assert!(
                t.total_rate_hz() < 260.0,
                "PX4's defaults: {}",
                t.total_rate_hz()
            );
            // a client asking LOCAL_POSITION_NED at 100 Hz gets it
            assert!(t.set_interval(ids::LOCAL_POSITION_NED, 10_000.0, Duration::ZERO));
            assert_eq!(t.interval_us(ids::LOCAL_POSITION_NED), Some(10_000));
            // a flood of 1 us requests on every stream, twice over
            for _ in 0..2 {
                for id in STREAM_IDS {
                    assert!(t.set_interval(id, 1.0, Duration::ZERO));
                }
            }
            for id in STREAM_IDS {
                let us = t.interval_us(id).unwrap();
                assert!(us >= 5_000, "{kind:?} stream {id} at {us} us");
            }
            let sent = count(&mut t, ids::ATTITUDE, 1) as f64;
            assert!(sent <= 200.0, "{sent}");
            let mut all = Vec::new();
            for ms in 0..1000 {
                t.due(Duration::from_millis(ms), &mut all);
            }
            assert!(
                all.len() as f64 <= LINK_BUDGET_HZ + 10.0 * MIN_RATE_HZ,
                "{kind:?}: {} messages in a simulated second",
                all.len()
            );
            // restoring the defaults brings the link back to PX4's rates
            for id in STREAM_IDS {
                assert!(t.set_interval(id, 0.0, Duration::ZERO));
            }
            assert_eq!(
                t.total_rate_hz(),
                StreamTable::new(kind).total_rate_hz(),
                "{kind:?}"
            );
        }
    }

    #[test]
    fn default_rates_are_px4s() {
        let mut api = StreamTable::new(LinkKind::Api);
        assert_eq!(count(&mut api, ids::HEARTBEAT, 10), 10);
        let mut api = StreamTable::new(LinkKind::Api);
        assert_eq!(count(&mut api, ids::ATTITUDE, 2), 200);
        let mut gcs = StreamTable::new(LinkKind::Gcs);
        assert_eq!(count(&mut gcs, ids::SYS_STATUS, 4), 4);
    }

    #[test]
    fn set_message_interval_changes_stops_and_restores() {
        let mut t = StreamTable::new(LinkKind::Api);
        assert!(t.set_interval(ids::LOCAL_POSITION_NED, 100_000.0, Duration::ZERO));
        assert_eq!(t.interval_us(ids::LOCAL_POSITION_NED), Some(100_000));
        assert_eq!(count(&mut t, ids::LOCAL_POSITION_NED, 2), 20);
        assert!(t.set_interval(ids::LOCAL_POSITION_NED, -1.0, Duration::ZERO));
        assert_eq!(t.interval_us(ids::LOCAL_POSITION_NED), Some(-1));
        assert!(t.set_interval(ids::LOCAL_POSITION_NED, 0.0, Duration::ZERO));
        assert_eq!(t.interval_us(ids::LOCAL_POSITION_NED), Some(33_333));
        assert!(!t.set_interval(999, 1000.0, Duration::ZERO));
        assert_eq!(t.interval_us(999), None);
    }
}
