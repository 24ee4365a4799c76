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

/// Fastest interval a stream may be set to (1 kHz, the physics rate).
const MIN_INTERVAL: Duration = Duration::from_millis(1);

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
        let Some(s) = self.streams.iter_mut().find(|s| s.id == id) else {
            return false;
        };
        s.interval = if interval_us < -0.5 {
            None
        } else if interval_us < 0.5 {
            interval_of_rate(default_rate_hz(kind, id))
        } else if interval_us.is_finite() {
            Some(Duration::from_secs_f64(f64::from(interval_us) * 1e-6).max(MIN_INTERVAL))
        } else {
            return false;
        };
        s.next_due = now;
        true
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
