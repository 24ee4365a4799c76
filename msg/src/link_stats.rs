//! Link statistics as published by the radio (`HMAAC_LINK_STATS`).

use crate::checks;
use crate::dialect::hmaac::HMAAC_LINK_STATS_DATA;
use crate::error::MsgError;
use crate::ids::{Target, VehicleId};

const STATS: &str = "HMAAC_LINK_STATS";

/// Cumulative counters of one direction of a vehicle's link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DirectionCounters {
    /// Messages offered to the link.
    pub sent: u32,
    /// Deliveries (duplicates included).
    pub delivered: u32,
    /// Messages lost (random, burst, shadow and in-flight queue overflow).
    pub dropped: u32,
    /// The part of `dropped` lost to shadow zones.
    pub shadowed: u32,
    /// Extra copies delivered.
    pub duplicated: u32,
    /// Mean one-way latency of deliveries, ms, in 0..=60000.
    pub latency_mean_ms: f32,
}

impl DirectionCounters {
    /// Unique messages delivered per message sent (1.0 when nothing was sent).
    pub fn delivery_ratio(&self) -> f64 {
        if self.sent == 0 {
            1.0
        } else {
            f64::from(self.delivered.saturating_sub(self.duplicated)) / f64::from(self.sent)
        }
    }
}

/// A snapshot of one vehicle's link counters.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkStatistics {
    /// Receiver (0 = anyone).
    pub target: Target,
    /// Time of the snapshot since boot, ms.
    pub time_boot_ms: u32,
    /// The vehicle whose link this is.
    pub vehicle: VehicleId,
    /// UAV to CP.
    pub up: DirectionCounters,
    /// CP to UAV.
    pub down: DirectionCounters,
}

fn latency(field: &'static str, value: f32) -> Result<f32, MsgError> {
    checks::floats(
        STATS,
        field,
        &[value],
        1,
        Some((0.0, 60_000.0)),
        "finite, 0..=60000 ms",
    )?;
    Ok(value)
}

impl TryFrom<&HMAAC_LINK_STATS_DATA> for LinkStatistics {
    type Error = MsgError;

    fn try_from(w: &HMAAC_LINK_STATS_DATA) -> Result<Self, MsgError> {
        Ok(Self {
            target: Target {
                system: w.target_system,
                component: w.target_component,
            },
            time_boot_ms: w.time_boot_ms,
            vehicle: VehicleId::from_wire(STATS, "vehicle", w.vehicle)?,
            up: DirectionCounters {
                sent: w.up_sent,
                delivered: w.up_delivered,
                dropped: w.up_dropped,
                shadowed: w.up_shadowed,
                duplicated: w.up_duplicated,
                latency_mean_ms: latency("up_latency_mean", w.up_latency_mean)?,
            },
            down: DirectionCounters {
                sent: w.down_sent,
                delivered: w.down_delivered,
                dropped: w.down_dropped,
                shadowed: w.down_shadowed,
                duplicated: w.down_duplicated,
                latency_mean_ms: latency("down_latency_mean", w.down_latency_mean)?,
            },
        })
    }
}

impl TryFrom<&LinkStatistics> for HMAAC_LINK_STATS_DATA {
    type Error = MsgError;

    fn try_from(s: &LinkStatistics) -> Result<Self, MsgError> {
        Ok(Self {
            time_boot_ms: s.time_boot_ms,
            up_sent: s.up.sent,
            up_delivered: s.up.delivered,
            up_dropped: s.up.dropped,
            up_shadowed: s.up.shadowed,
            up_duplicated: s.up.duplicated,
            down_sent: s.down.sent,
            down_delivered: s.down.delivered,
            down_dropped: s.down.dropped,
            down_shadowed: s.down.shadowed,
            down_duplicated: s.down.duplicated,
            up_latency_mean: latency("up_latency_mean", s.up.latency_mean_ms)?,
            down_latency_mean: latency("down_latency_mean", s.down.latency_mean_ms)?,
            target_system: s.target.system,
            target_component: s.target.component,
            vehicle: s.vehicle.as_u8(),
        })
    }
}

impl DirectionCounters {
    /// Counters of one link-model channel, saturated to the wire's 32 bits.
    pub fn from_channel(stats: &crate::link::ChannelStats) -> Self {
        let c = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        let latency_ms = stats
            .mean_latency()
            .map_or(0.0, |d| (d.as_secs_f64() * 1e3).min(60_000.0) as f32);
        Self {
            sent: c(stats.sent),
            delivered: c(stats.delivered),
            dropped: c(stats.dropped),
            shadowed: c(stats.shadowed),
            duplicated: c(stats.duplicated),
            latency_mean_ms: latency_ms,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{Link, LinkConfig};
    use std::time::Duration;

    #[test]
    fn counters_from_a_channel_match_its_stats() {
        let mut link: Link<u8> = Link::new(&LinkConfig::bernoulli(0.5), 3, 0);
        for i in 0..1000 {
            link.up_mut().send(Duration::from_millis(i), 0, false);
        }
        let mut out = Vec::new();
        link.up_mut().drain_due(Duration::from_secs(10), &mut out);
        let up = DirectionCounters::from_channel(&link.up().stats());
        assert_eq!(up.sent, 1000);
        assert_eq!(u64::from(up.delivered), out.len() as u64);
        assert_eq!(up.sent, up.delivered + up.dropped);
        assert!((up.delivery_ratio() - link.up().stats().delivery_ratio()).abs() < 1e-12);
    }
}
