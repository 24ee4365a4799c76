//! `lab link`: run the link model alone and report what it does to a message stream, so a link
//! config can be checked against the loss rate and burst length it is meant to produce.

use std::time::Duration;

use msg::link::{ChannelStats, Direction, Link, LinkConfig};

/// What one direction of the link did, summed over every vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionReport {
    /// Which direction.
    pub direction: Direction,
    /// Long-run loss rate the config implies (Bernoulli and Gilbert-Elliott; shadow zones excluded).
    pub configured_loss: f64,
    /// Fraction of messages lost in this run.
    pub measured_loss: f64,
    /// Mean length of runs of consecutive lost messages (0 if none was lost).
    pub mean_loss_run: f64,
    /// Counters of every vehicle's channel added up.
    pub stats: ChannelStats,
}

/// Sends `messages` messages per vehicle and direction, one per `period`, through the link model
/// of `vehicles` vehicles seeded from `seed`, and reports per direction.
pub fn run(
    config: &LinkConfig,
    seed: u64,
    vehicles: u32,
    messages: u64,
    period: Duration,
) -> Vec<DirectionReport> {
    let mut links: Vec<Link<u64>> = (0..vehicles).map(|v| Link::new(config, seed, v)).collect();
    let mut sink = Vec::new();
    Direction::ALL
        .into_iter()
        .map(|direction| {
            let (mut runs, mut lost_in_runs) = (0u64, 0u64);
            for link in &mut links {
                let channel = link.channel_mut(direction);
                let mut previous_lost = false;
                for k in 0..messages {
                    let now = period.saturating_mul(u32::try_from(k).unwrap_or(u32::MAX));
                    let lost = channel.send(now, k, false).is_lost();
                    if lost {
                        lost_in_runs += 1;
                        if !previous_lost {
                            runs += 1;
                        }
                    }
                    previous_lost = lost;
                    channel.drain_due(now, &mut sink);
                    sink.clear();
                }
                channel.drain_due(Duration::MAX, &mut sink);
                sink.clear();
            }
            let stats = links
                .iter()
                .map(|l| l.channel(direction).stats())
                .fold(ChannelStats::default(), |a, b| a + b);
            let sent = stats.sent.max(1) as f64;
            DirectionReport {
                direction,
                configured_loss: config.channel(direction).stationary_loss_rate(),
                measured_loss: stats.dropped as f64 / sent,
                mean_loss_run: if runs == 0 {
                    0.0
                } else {
                    lost_in_runs as f64 / runs as f64
                },
                stats,
            }
        })
        .collect()
}

/// The report as a plain-text table.
pub fn table(reports: &[DirectionReport]) -> String {
    let mut out = String::from(
        "direction  sent      delivered  dropped   loss(cfg)  loss(run)  mean_loss_run  duplicated  reordered  latency_ms\n",
    );
    for r in reports {
        let latency = r
            .stats
            .mean_latency()
            .map_or(0.0, |d| d.as_secs_f64() * 1e3);
        out.push_str(&format!(
            "{:<10} {:<9} {:<10} {:<9} {:<10.4} {:<10.4} {:<14.3} {:<11} {:<10} {:.2}\n",
            r.direction.table(),
            r.stats.sent,
            r.stats.delivered_unique,
            r.stats.dropped,
            r.configured_loss,
            r.measured_loss,
            r.mean_loss_run,
            r.stats.duplicated,
            r.stats.reordered,
            latency
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::link::{BurstConfig, ChannelConfig};

    #[test]
    fn measured_loss_matches_the_configured_rate() {
        let reports = run(
            &LinkConfig::bernoulli(0.3),
            5,
            4,
            20_000,
            Duration::from_secs(1),
        );
        for r in &reports {
            assert_eq!(r.stats.sent, 80_000);
            assert!((r.measured_loss - 0.3).abs() < 0.01, "{r:?}");
            assert_eq!(r.stats.delivered_unique + r.stats.dropped, r.stats.sent);
            // Bernoulli runs have mean length 1 / (1 - p)
            assert!((r.mean_loss_run - 1.0 / 0.7).abs() < 0.05, "{r:?}");
        }
        assert!(table(&reports).contains("uplink"));
    }

    #[test]
    fn bursts_show_up_as_long_loss_runs() {
        let channel = ChannelConfig {
            burst: Some(BurstConfig {
                p_good_to_bad: 0.02,
                p_bad_to_good: 0.2,
                loss_in_bad: 1.0,
            }),
            ..ChannelConfig::lossless()
        };
        let reports = run(
            &LinkConfig::symmetric(channel),
            9,
            2,
            50_000,
            Duration::from_millis(100),
        );
        for r in &reports {
            assert!((r.measured_loss - r.configured_loss).abs() < 0.02, "{r:?}");
            assert!((r.mean_loss_run - 5.0).abs() < 0.5, "{r:?}");
        }
    }
}
