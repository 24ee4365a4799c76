//! The radio: relays each UAV's datagrams to and from the Coordination Point through the seeded
//! link model of `msg::link` (Bernoulli and burst loss, latency, jitter, duplication,
//! reordering), with shadow zones judged on the true vehicle positions. Sans-I/O: the runtime
//! hands it datagrams and sends what [`Radio::drain_due`] returns.
//!
//! In the field an `onboard` sends to the CP's address directly; in simulation its `[cp] address`
//! is this vehicle's relay port, and nothing else changes. Datagrams are relayed whole, so MAVLink
//! signing passes through untouched.

use std::time::Duration;

use msg::dialect::hmaac::HMAAC_LINK_STATS_DATA;
use msg::ids::VehicleId;
use msg::link::{ChannelStats, Direction, Link, LinkConfig, Occlusion, RawLinkConfig};
use msg::link_stats::{DirectionCounters, LinkStatistics};
use msg::{MavMessage, MsgError};
use serde::Deserialize;
use settings::{InvalidValue, Validate, check_range};

/// `[radio]` of `config/sitl.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawRadioConfig {
    /// Relay UAV <-> CP traffic (default false).
    pub enabled: bool,
    /// Vehicle `i` relays on UDP port `relay_port + i` (+ the port offset), 1024..=60000 (default 14700).
    pub relay_port: u16,
    /// Where the CP listens (default `127.0.0.1:14600`).
    pub cp_address: String,
    /// Seed of every link's loss stream (default 1).
    pub seed: u64,
    /// Lose a message whose UAV -> CP segment crosses a building (default false).
    pub shadow_zones: bool,
    /// How often each vehicle's HMAAC_LINK_STATS is published and logged, s, 0.1..=60 (default 1).
    pub stats_period_s: f64,
    /// `[radio.link]`: the link model, per direction.
    pub link: RawLinkConfig,
}

impl Default for RawRadioConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            relay_port: 14_700,
            cp_address: "127.0.0.1:14600".to_owned(),
            seed: 1,
            shadow_zones: false,
            stats_period_s: 1.0,
            link: RawLinkConfig::default(),
        }
    }
}

/// Validated `[radio]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RadioConfig {
    /// Relaying is on.
    pub enabled: bool,
    /// First relay port (before the port offset).
    pub relay_port: u16,
    /// The CP's address.
    pub cp_address: std::net::SocketAddr,
    /// Seed of the link model.
    pub seed: u64,
    /// Shadow zones on.
    pub shadow_zones: bool,
    /// Statistics period.
    pub stats_period: Duration,
    /// The link model.
    pub link: LinkConfig,
}

impl Validate for RawRadioConfig {
    type Valid = RadioConfig;

    fn validate(self) -> Result<RadioConfig, InvalidValue> {
        Ok(RadioConfig {
            enabled: self.enabled,
            relay_port: check_range("relay_port", self.relay_port, 1024..=60_000)?,
            cp_address: settings::socket_addr("cp_address", &self.cp_address)?,
            seed: self.seed,
            shadow_zones: self.shadow_zones,
            stats_period: Duration::from_secs_f64(check_range(
                "stats_period_s",
                self.stats_period_s,
                0.1..=60.0,
            )?),
            link: self.link.validate().map_err(|e| e.within("link"))?,
        })
    }
}

/// A relayed datagram that is due.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Relayed {
    /// Vehicle index.
    pub vehicle: usize,
    /// Which way it travels.
    pub direction: Direction,
    /// The datagram, unchanged.
    pub bytes: Vec<u8>,
}

/// The radio of every vehicle; see the module doc.
#[derive(Debug)]
pub struct Radio {
    links: Vec<Link<Vec<u8>>>,
    cp_ne_m: [f64; 2],
    shadow_zones: bool,
    stats_period: Duration,
    next_stats: Duration,
    scratch: Vec<Vec<u8>>,
}

impl Radio {
    /// The radio of `vehicles` vehicles talking to a CP at `cp_ne_m` (north, east, m).
    pub fn new(config: &RadioConfig, vehicles: usize, cp_ne_m: [f64; 2]) -> Self {
        Self {
            links: (0..vehicles)
                .map(|v| Link::new(&config.link, config.seed, v as u32))
                .collect(),
            cp_ne_m,
            shadow_zones: config.shadow_zones,
            stats_period: config.stats_period,
            next_stats: config.stats_period,
            scratch: Vec::new(),
        }
    }

    /// A datagram entered the radio travelling `direction` for `vehicle`, at `uav_ne_m`.
    pub fn send(
        &mut self,
        vehicle: usize,
        direction: Direction,
        now: Duration,
        bytes: Vec<u8>,
        uav_ne_m: [f64; 2],
        occlusion: &dyn Occlusion,
    ) {
        let blocked = self.shadow_zones && occlusion.is_blocked(uav_ne_m, self.cp_ne_m);
        if let Some(link) = self.links.get_mut(vehicle) {
            let _fate = link.channel_mut(direction).send(now, bytes, blocked);
        }
    }

    /// Every datagram whose delivery time has come.
    pub fn drain_due(&mut self, now: Duration, out: &mut Vec<Relayed>) {
        for (vehicle, link) in self.links.iter_mut().enumerate() {
            for direction in Direction::ALL {
                self.scratch.clear();
                link.channel_mut(direction)
                    .drain_due(now, &mut self.scratch);
                out.extend(self.scratch.drain(..).map(|bytes| Relayed {
                    vehicle,
                    direction,
                    bytes,
                }));
            }
        }
    }

    /// Counters of `vehicle`'s link: (uplink, downlink).
    pub fn stats(&self, vehicle: usize) -> Option<(ChannelStats, ChannelStats)> {
        self.links
            .get(vehicle)
            .map(|l| (l.up().stats(), l.down().stats()))
    }

    /// When the statistics period has passed: every vehicle's HMAAC_LINK_STATS (also logged).
    pub fn stats_due(&mut self, now: Duration) -> Result<Vec<(usize, MavMessage)>, MsgError> {
        if now < self.next_stats {
            return Ok(Vec::new());
        }
        self.next_stats = now + self.stats_period;
        let mut messages = Vec::with_capacity(self.links.len());
        for (index, link) in self.links.iter().enumerate() {
            let Some(vehicle) = VehicleId::new(index) else {
                break;
            };
            let (up, down) = (link.up().stats(), link.down().stats());
            tracing::info!(
                vehicle = index,
                up_sent = up.sent,
                up_delivery = up.delivery_ratio(),
                down_sent = down.sent,
                down_delivery = down.delivery_ratio(),
                shadowed = up.shadowed + down.shadowed,
                overflow = up.dropped_overflow + down.dropped_overflow,
                "radio link"
            );
            let stats = LinkStatistics {
                target: msg::ids::Target::onboard(vehicle),
                time_boot_ms: (now.as_millis() % (u128::from(u32::MAX) + 1)) as u32,
                vehicle,
                up: DirectionCounters::from_channel(&up),
                down: DirectionCounters::from_channel(&down),
            };
            messages.push((
                index,
                MavMessage::HMAAC_LINK_STATS(HMAAC_LINK_STATS_DATA::try_from(&stats)?),
            ));
        }
        Ok(messages)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::link::NoOcclusion;

    struct Wall;
    impl Occlusion for Wall {
        fn is_blocked(&self, uav_ne_m: [f64; 2], _cp: [f64; 2]) -> bool {
            uav_ne_m[1] > 50.0
        }
    }

    fn config(p: f64, shadow: bool) -> RadioConfig {
        let raw = RawRadioConfig {
            shadow_zones: shadow,
            ..RawRadioConfig::default()
        };
        let mut c = raw.validate().unwrap();
        c.link = LinkConfig::bernoulli(p);
        c
    }

    #[test]
    fn lossless_relay_delivers_everything_unchanged() {
        let mut radio = Radio::new(&config(0.0, false), 2, [0.0, 0.0]);
        for i in 0..10u8 {
            radio.send(
                1,
                Direction::Up,
                Duration::from_millis(u64::from(i)),
                vec![i],
                [0.0, 0.0],
                &NoOcclusion,
            );
        }
        let mut out = Vec::new();
        radio.drain_due(Duration::from_secs(1), &mut out);
        assert_eq!(out.len(), 10);
        assert!(
            out.iter()
                .all(|r| r.vehicle == 1 && r.direction == Direction::Up)
        );
        assert_eq!(
            out.iter().map(|r| r.bytes[0]).collect::<Vec<_>>(),
            (0..10).collect::<Vec<_>>()
        );
    }

    #[test]
    fn empirical_loss_through_the_radio_matches_p() {
        let mut radio = Radio::new(&config(0.3, false), 1, [0.0, 0.0]);
        let mut out = Vec::new();
        for i in 0..20_000u64 {
            let now = Duration::from_millis(i);
            radio.send(0, Direction::Down, now, vec![0], [0.0, 0.0], &NoOcclusion);
            // relayed as it comes due, as the sitl loop does (and within max_in_flight)
            radio.drain_due(now, &mut out);
        }
        radio.drain_due(Duration::from_secs(100), &mut out);
        let delivered = out.len() as f64 / 20_000.0;
        assert!((delivered - 0.7).abs() < 0.015, "{delivered}");
        let (_, down) = radio.stats(0).unwrap();
        assert_eq!(down.sent, 20_000);
    }

    #[test]
    fn a_flood_under_a_long_latency_is_capped_by_max_in_flight() {
        let raw: RawRadioConfig =
            toml::from_str("[link.uplink]\nlatency_ms = 5000\nmax_in_flight = 50\n").unwrap();
        let mut radio = Radio::new(&raw.validate().unwrap(), 1, [0.0, 0.0]);
        for i in 0..1_000u64 {
            radio.send(
                0,
                Direction::Up,
                Duration::from_millis(i),
                vec![0; 200],
                [0.0, 0.0],
                &NoOcclusion,
            );
        }
        let (up, _) = radio.stats(0).unwrap();
        assert_eq!((up.dropped_overflow, up.dropped_random), (950, 0));
        let mut out = Vec::new();
        radio.drain_due(Duration::from_secs(10), &mut out);
        assert_eq!(out.len(), 50);
        let bad = "[link.downlink]\nmax_in_flight = 0\n";
        let err = toml::from_str::<RawRadioConfig>(bad)
            .unwrap()
            .validate()
            .unwrap_err();
        assert_eq!(err.key, "link.downlink.max_in_flight", "{err}");
    }

    #[test]
    fn shadow_zones_block_by_true_position_only_when_enabled() {
        for (shadow, expected) in [(true, 0), (false, 1)] {
            let mut radio = Radio::new(&config(0.0, shadow), 1, [0.0, 0.0]);
            radio.send(
                0,
                Direction::Up,
                Duration::ZERO,
                vec![1],
                [10.0, 80.0],
                &Wall,
            );
            let mut out = Vec::new();
            radio.drain_due(Duration::from_secs(1), &mut out);
            assert_eq!(out.len(), expected);
            if shadow {
                assert_eq!(radio.stats(0).unwrap().0.shadowed, 1);
            }
        }
    }

    #[test]
    fn link_stats_are_published_once_per_period() {
        let mut radio = Radio::new(&config(0.5, false), 3, [0.0, 0.0]);
        assert!(
            radio
                .stats_due(Duration::from_millis(500))
                .unwrap()
                .is_empty()
        );
        let messages = radio.stats_due(Duration::from_secs(1)).unwrap();
        assert_eq!(messages.len(), 3);
        assert!(
            radio
                .stats_due(Duration::from_millis(1500))
                .unwrap()
                .is_empty()
        );
        assert!(matches!(messages[2].1, MavMessage::HMAAC_LINK_STATS(ref d) if d.vehicle == 2));
    }
}
