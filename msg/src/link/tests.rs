//! The link model's tests.

use std::collections::BTreeSet;
use std::time::Duration;

use settings::{ConfigError, InvalidValue, Validate, load_str};

use super::*;

const MS: Duration = Duration::from_millis(1);

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// Sends `n` messages (the index as payload), one per millisecond, never blocked, draining as it
/// goes; returns the fates, the delivered items and the final channel.
fn run(config: &ChannelConfig, seed: u64, n: u64) -> (Vec<SendFate>, Vec<u64>, Channel<u64>) {
    let mut channel = Channel::new(config, seed);
    let mut fates = Vec::with_capacity(n as usize);
    let mut got = Vec::new();
    for i in 0..n {
        let now = MS * i as u32;
        fates.push(channel.send(now, i, false));
        channel.drain_due(now, &mut got);
    }
    channel.drain_due(Duration::MAX, &mut got);
    assert_eq!(channel.in_flight(), 0);
    (fates, got, channel)
}

fn burst(p_gb: f64, p_bg: f64, loss_in_bad: f64, p: f64) -> ChannelConfig {
    ChannelConfig {
        burst: Some(BurstConfig {
            p_good_to_bad: p_gb,
            p_bad_to_good: p_bg,
            loss_in_bad,
        }),
        ..ChannelConfig::bernoulli(p)
    }
}

/// Everything switched on, for the determinism tests.
fn busy() -> ChannelConfig {
    ChannelConfig {
        latency: ms(30),
        jitter: ms(10),
        duplicate_probability: 0.1,
        reorder_probability: 0.1,
        ..burst(0.05, 0.3, 0.9, 0.1)
    }
}

#[test]
fn bernoulli_loss_matches_p_within_4_sigma() {
    let n = 200_000u64;
    for p in [0.1, 0.3, 0.6] {
        let mut channel: Channel<()> = Channel::new(&ChannelConfig::bernoulli(p), 11);
        for i in 0..n {
            channel.send(MS * i as u32, (), false);
            while channel.poll(Duration::MAX).is_some() {}
        }
        let stats = channel.stats();
        let rate = stats.dropped as f64 / n as f64;
        let sigma = (p * (1.0 - p) / n as f64).sqrt();
        assert!((rate - p).abs() < 4.0 * sigma, "p {p}: rate {rate}");
        assert_eq!(stats.dropped, stats.dropped_random);
        assert_eq!(stats.dropped_burst + stats.shadowed, 0);
        assert_eq!(stats.delivered + stats.dropped, n);
        assert!((stats.delivery_ratio() - (1.0 - rate)).abs() < 1e-12);
    }
}

#[test]
fn gilbert_elliott_stationary_loss_matches_theory() {
    // pi_bad = 0.02 / 0.22 = 1/11; loss = 0.8/11 + 0.02 * 10/11 = 1/11.
    let config = burst(0.02, 0.2, 0.8, 0.02);
    let expected = config.stationary_loss_rate();
    assert!((expected - 1.0 / 11.0).abs() < 1e-12);
    let n = 200_000u64;
    let (fates, _, channel) = run(&config, 5, n);
    let stats = channel.stats();
    let rate = stats.dropped as f64 / n as f64;
    // The chain's correlation (lambda = 1 - p_gb - p_bg = 0.78) inflates the variance of the
    // bad-state fraction by (1 + lambda) / (1 - lambda) ~ 8: sigma ~ 0.0017 here.
    assert!(
        (rate - expected).abs() < 0.007,
        "rate {rate}, theory {expected}"
    );
    let bad_losses = 0.8 / 11.0 * n as f64;
    let burst_rate = stats.dropped_burst as f64 / bad_losses;
    assert!((burst_rate - 1.0).abs() < 0.08, "burst {burst_rate}");
    assert!(stats.dropped_random > 0 && stats.dropped_burst > stats.dropped_random);
    assert_eq!(
        fates
            .iter()
            .filter(|f| **f == SendFate::DroppedBurst)
            .count() as u64,
        stats.dropped_burst
    );
}

#[test]
fn gilbert_elliott_mean_burst_length_is_one_over_p_bad_to_good() {
    // With loss_in_bad = 1 and no random loss, a run of losses is exactly a stay in the bad state.
    let config = burst(0.05, 0.25, 1.0, 0.0);
    assert!((config.burst.map_or(0.0, |b| b.mean_burst_length()) - 4.0).abs() < 1e-12);
    let n = 200_000u64;
    let (fates, _, _) = run(&config, 9, n);
    let mut runs = Vec::new();
    let mut current = 0u64;
    for fate in &fates {
        if fate.is_lost() {
            assert_eq!(*fate, SendFate::DroppedBurst);
            current += 1;
        } else if current > 0 {
            runs.push(current);
            current = 0;
        }
    }
    let mean = runs.iter().sum::<u64>() as f64 / runs.len() as f64;
    // ~8300 bursts of geometric length (sd 3.5): sigma of the mean ~ 0.04.
    assert!(
        (mean - 4.0).abs() < 0.2,
        "mean burst {mean} over {} bursts",
        runs.len()
    );
    let lost = fates.iter().filter(|f| f.is_lost()).count() as f64 / n as f64;
    assert!((lost - 1.0 / 6.0).abs() < 0.01, "loss {lost}");
}

#[test]
fn lossless_delivers_everything_once_in_order() {
    for config in [
        ChannelConfig::lossless(),
        ChannelConfig {
            latency: ms(40),
            ..ChannelConfig::lossless()
        },
    ] {
        let n = 5_000;
        let (fates, got, channel) = run(&config, 1, n);
        assert_eq!(got, (0..n).collect::<Vec<_>>());
        assert!(
            fates
                .iter()
                .all(|f| matches!(f, SendFate::Scheduled { held: false, .. }))
        );
        let stats = channel.stats();
        assert_eq!(stats.sent, n);
        assert_eq!(stats.delivered, n);
        assert_eq!(stats.delivered_unique, n);
        assert_eq!(stats.dropped + stats.duplicated + stats.reordered, 0);
        assert_eq!(stats.delivery_ratio(), 1.0);
        assert_eq!(stats.mean_latency(), Some(config.latency));
    }
}

fn f_at(fate: &SendFate) -> Duration {
    match fate {
        SendFate::Scheduled { at, .. } | SendFate::Duplicated { at, .. } => *at,
        _ => Duration::ZERO,
    }
}

#[test]
fn a_message_is_due_at_its_delivery_time_and_not_before() {
    let mut channel = Channel::new(
        &ChannelConfig {
            latency: ms(5),
            ..ChannelConfig::lossless()
        },
        3,
    );
    assert_eq!(channel.next_delivery_time(), None);
    assert_eq!(
        channel.send(ms(10), 'a', false),
        SendFate::Scheduled {
            at: ms(15),
            held: false
        }
    );
    assert_eq!(channel.next_delivery_time(), Some(ms(15)));
    assert_eq!(channel.poll(ms(14)), None);
    assert_eq!(channel.in_flight(), 1);
    assert_eq!(channel.poll(ms(15)), Some('a'));
    assert_eq!(channel.poll(ms(100)), None);
}

#[test]
fn latency_and_jitter_stay_in_bounds_with_mean_at_latency() {
    let latency = ms(50);
    let jitter = ms(10);
    let config = ChannelConfig {
        latency,
        jitter,
        ..ChannelConfig::lossless()
    };
    let n = 20_000u64;
    let (fates, _, channel) = run(&config, 21, n);
    let delays: Vec<Duration> = fates
        .iter()
        .enumerate()
        .map(|(i, f)| f_at(f) - MS * i as u32)
        .collect();
    let (lo, hi) = (latency - jitter, latency + jitter);
    assert!(delays.iter().all(|d| (lo..=hi).contains(d)));
    // The whole band is used.
    assert!(*delays.iter().min().unwrap() < lo + ms(1));
    assert!(*delays.iter().max().unwrap() > hi - ms(1));
    // Uniform over 20 ms: sd 5.8 ms, sigma of the mean 0.04 ms.
    let mean = channel.stats().mean_latency().unwrap();
    assert!(
        mean.abs_diff(latency) < Duration::from_micros(200),
        "{mean:?}"
    );
    // Jitter wider than the send interval reorders naturally, and that is counted.
    assert!(channel.stats().reordered > 0);
}

#[test]
fn jitter_larger_than_latency_clamps_at_zero() {
    let config = ChannelConfig {
        latency: ms(5),
        jitter: ms(20),
        ..ChannelConfig::lossless()
    };
    let (fates, got, _) = run(&config, 2, 2_000);
    let delays: Vec<Duration> = fates
        .iter()
        .enumerate()
        .map(|(i, f)| f_at(f) - MS * i as u32)
        .collect();
    assert!(delays.iter().all(|d| *d <= ms(25)));
    // P(clamped) = P(U[-20, 20] ms <= -5 ms) = 15/40: 750 +- 22.
    let clamped = delays.iter().filter(|d| d.is_zero()).count();
    assert!((600..=870).contains(&clamped), "{clamped}");
    assert_eq!(got.len(), 2_000);
}

#[test]
fn duplicate_rate_matches_and_both_copies_arrive() {
    let p = 0.2;
    let config = ChannelConfig {
        duplicate_probability: p,
        latency: ms(10),
        jitter: ms(5),
        ..ChannelConfig::lossless()
    };
    let n = 50_000u64;
    let (fates, got, channel) = run(&config, 8, n);
    let stats = channel.stats();
    let rate = stats.duplicated as f64 / n as f64;
    let sigma = (p * (1.0 - p) / n as f64).sqrt();
    assert!((rate - p).abs() < 4.0 * sigma, "rate {rate}");
    assert_eq!(stats.delivered, n + stats.duplicated);
    assert_eq!(stats.delivered_unique, n);
    assert_eq!(stats.delivery_ratio(), 1.0);
    let mut count = vec![0u32; n as usize];
    for item in &got {
        count[*item as usize] += 1;
    }
    for (fate, c) in fates.iter().zip(&count) {
        assert_eq!(fate.copies(), *c as usize);
    }
}

#[test]
fn reordering_happens_at_reorder_probability_and_is_counted() {
    let p = 0.1;
    let config = ChannelConfig {
        latency: ms(10),
        reorder_probability: p,
        reorder_delay: ms(20),
        ..ChannelConfig::lossless()
    };
    let n = 50_000u64;
    let (fates, got, channel) = run(&config, 13, n);
    let held = fates
        .iter()
        .filter(|f| matches!(f, SendFate::Scheduled { held: true, .. }))
        .count() as u64;
    let sigma = (p * (1.0 - p) / n as f64).sqrt() * n as f64;
    assert!(
        (held as f64 - p * n as f64).abs() < 4.0 * sigma,
        "held {held}"
    );
    for (i, fate) in fates.iter().enumerate() {
        let extra = if matches!(fate, SendFate::Scheduled { held: true, .. }) {
            20
        } else {
            0
        };
        assert_eq!(f_at(fate), MS * i as u32 + ms(10 + extra));
    }
    // A held message is overtaken by the next ones sent within 20 ms, so every held message
    // is counted, except possibly the last few sent, which nothing follows.
    let reordered = channel.stats().reordered;
    assert!(
        reordered <= held && reordered + 20 >= held,
        "{reordered} vs {held}"
    );
    let mut sorted = got.clone();
    sorted.sort_unstable();
    assert_ne!(got, sorted);
    assert_eq!(sorted, (0..n).collect::<Vec<_>>());
}

#[test]
fn blocked_messages_are_shadowed_and_never_delivered() {
    let mut channel = Channel::new(&ChannelConfig::lossless(), 4);
    let mut got = Vec::new();
    for i in 0..300u32 {
        let fate = channel.send(MS * i, i, i % 3 == 0);
        assert_eq!(fate == SendFate::Shadowed, i % 3 == 0);
        channel.drain_due(MS * i, &mut got);
    }
    channel.drain_due(Duration::MAX, &mut got);
    assert!(got.iter().all(|i| i % 3 != 0));
    assert_eq!(got.len(), 200);
    let stats = channel.stats();
    assert_eq!(stats.shadowed, 100);
    assert_eq!(stats.dropped, 100);
    assert_eq!(stats.dropped_random + stats.dropped_burst, 0);
    assert!((stats.delivery_ratio() - 2.0 / 3.0).abs() < 1e-12);
}

#[test]
fn shadowing_takes_precedence_and_still_advances_the_burst_chain() {
    // Blocking every message must not change the loss fates of a twin channel's later
    // messages: the chain and the draws advance the same way. (Nothing is drained, so the
    // cap is lifted: a full queue in one twin would be a different fate, rightly.)
    let config = ChannelConfig {
        max_in_flight: MAX_IN_FLIGHT_LIMIT,
        ..busy()
    };
    let mut a: Channel<u32> = Channel::new(&config, 77);
    let mut b: Channel<u32> = Channel::new(&config, 77);
    for i in 0..500 {
        let fate = a.send(MS * i, i, true);
        assert_eq!(fate, SendFate::Shadowed);
        b.send(MS * i, i, false);
        assert_eq!(a.in_burst(), b.in_burst());
    }
    let later_a: Vec<_> = (500..1500).map(|i| a.send(MS * i, i, false)).collect();
    let later_b: Vec<_> = (500..1500).map(|i| b.send(MS * i, i, false)).collect();
    assert_eq!(later_a, later_b);
}

#[test]
fn same_seed_same_fates_different_seed_different_fates() {
    let config = busy();
    let (fates_a, got_a, chan_a) = run(&config, 42, 3_000);
    let (fates_b, got_b, chan_b) = run(&config, 42, 3_000);
    assert_eq!(fates_a, fates_b);
    assert_eq!(got_a, got_b);
    assert_eq!(chan_a.stats(), chan_b.stats());
    let (fates_c, got_c, _) = run(&config, 43, 3_000);
    assert_ne!(fates_a, fates_c);
    assert_ne!(got_a, got_c);
}

#[test]
fn loss_fates_do_not_depend_on_delay_settings() {
    let lossy = burst(0.05, 0.3, 0.9, 0.1);
    let (plain, _, _) = run(&lossy, 6, 2_000);
    let (noisy, _, _) = run(&busy(), 6, 2_000);
    let lost = |f: &Vec<SendFate>| f.iter().map(SendFate::is_lost).collect::<Vec<_>>();
    assert_eq!(lost(&plain), lost(&noisy));
}

#[test]
fn per_vehicle_channels_are_independent_of_other_traffic() {
    let config = LinkConfig::symmetric(busy());
    let seed = 2024;
    // Vehicle 3's uplink alone.
    let mut alone: Link<u32> = Link::new(&config, seed, 3);
    let quiet: Vec<_> = (0..1_000)
        .map(|i| alone.up_mut().send(MS * i, i, false))
        .collect();
    // The same uplink while its downlink and other vehicles carry heavy traffic.
    let mut fleet: Vec<Link<u32>> = (0..6).map(|v| Link::new(&config, seed, v)).collect();
    let mut busy_fates = Vec::new();
    for i in 0..1_000u32 {
        for link in &mut fleet {
            for _ in 0..(link.vehicle() + 1) {
                link.channel_mut(Direction::Down).send(MS * i, i, false);
            }
            if link.vehicle() != 3 {
                link.up_mut().send(MS * i, i, i % 2 == 0);
            }
        }
        busy_fates.push(fleet[3].channel_mut(Direction::Up).send(MS * i, i, false));
    }
    assert_eq!(quiet, busy_fates);
    // Different vehicles and directions do not share a fate sequence.
    let fates = |link: &mut Link<u32>, d: Direction| -> Vec<SendFate> {
        (0..1_000)
            .map(|i| link.channel_mut(d).send(MS * i, i, false))
            .collect()
    };
    let mut a = Link::new(&config, seed, 3);
    let mut b = Link::new(&config, seed, 4);
    let up3 = fates(&mut a, Direction::Up);
    assert_ne!(up3, fates(&mut a, Direction::Down));
    assert_ne!(up3, fates(&mut b, Direction::Up));
}

#[test]
fn channel_seeds_are_distinct_per_vehicle_and_direction() {
    let mut seeds = BTreeSet::new();
    for vehicle in 0..256 {
        for direction in Direction::ALL {
            assert!(seeds.insert(channel_seed(1, vehicle, direction)));
        }
    }
    assert_ne!(
        channel_seed(1, 0, Direction::Up),
        channel_seed(2, 0, Direction::Up)
    );
    // Reference values pin the mixing function (changing it changes every recorded run).
    assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    assert_eq!(splitmix64(1), 0x910A_2DEC_8902_5CC1);
}

#[test]
fn stats_add_up() {
    let (_, _, a) = run(&busy(), 1, 500);
    let (_, _, b) = run(&busy(), 2, 700);
    let total = a.stats() + b.stats();
    assert_eq!(total.sent, 1_200);
    assert_eq!(total.delivered, a.stats().delivered + b.stats().delivered);
    assert_eq!(
        total.dropped,
        total.dropped_random + total.dropped_burst + total.shadowed + total.dropped_overflow
    );
    assert_eq!(ChannelStats::default().delivery_ratio(), 1.0);
    assert_eq!(ChannelStats::default().mean_latency(), None);
}

fn invalid(text: &str) -> InvalidValue {
    match load_str::<RawLinkConfig>(text, "link.toml") {
        Err(ConfigError::Invalid { invalid, .. }) => invalid,
        other => panic!("expected an invalid value, got {other:?}"),
    }
}

#[test]
fn validation_rejects_bad_values_naming_the_key() {
    let err = invalid("[uplink]\nloss_probability = 1.5");
    assert_eq!(err.key, "uplink.loss_probability");
    assert_eq!(err.value, "1.5");
    assert_eq!(err.allowed, "0 ..= 1");

    let err = invalid("[downlink]\nduplicate_probability = nan");
    assert_eq!(err.key, "downlink.duplicate_probability");

    let err = invalid("[uplink.burst]\np_good_to_bad = 0.1\np_bad_to_good = 0.0");
    assert_eq!(err.key, "uplink.burst.p_bad_to_good");

    let err =
        invalid("[downlink.burst]\np_good_to_bad = 0.1\np_bad_to_good = 0.5\nloss_in_bad = -0.1");
    assert_eq!(err.key, "downlink.burst.loss_in_bad");

    let err = invalid("[downlink]\nlatency_ms = -1");
    assert_eq!(err.key, "downlink.latency_ms");
    let err = invalid("[uplink]\njitter_ms = 60001");
    assert_eq!(err.key, "uplink.jitter_ms");
    let err = invalid("[uplink]\nreorder_delay_ms = inf");
    assert_eq!(err.key, "uplink.reorder_delay_ms");
    let err = invalid("[downlink]\nmax_in_flight = 0");
    assert_eq!(err.key, "downlink.max_in_flight");
    assert_eq!(err.allowed, "1 ..= 1048576");
    let err = invalid("[uplink]\nmax_in_flight = 1048577");
    assert_eq!(err.key, "uplink.max_in_flight");

    let text = load_str::<RawLinkConfig>("[uplink]\nloss_probability = 1.5", "link.toml")
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("link.toml") && text.contains("uplink.loss_probability"),
        "{text}"
    );
}

#[test]
fn unknown_and_missing_keys_are_parse_errors_naming_them() {
    for (text, key) in [
        ("[uplink]\nloss_prob = 0.1", "loss_prob"),
        (
            "[uplink.burst]\np_good_to_bad = 0.1\np_bad_to_good = 0.5\nlength = 3",
            "length",
        ),
        ("[sidelink]\nloss_probability = 0.1", "sidelink"),
        ("[downlink.burst]\np_good_to_bad = 0.1", "p_bad_to_good"),
        ("[uplink]\nmax_in_flight = -1", "max_in_flight"),
        ("[uplink]\nmax_in_flight = 2.5", "max_in_flight"),
    ] {
        let err = load_str::<RawLinkConfig>(text, "link.toml").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
        assert!(err.to_string().contains(key), "{err}");
    }
}

#[test]
fn toml_example_parses_into_the_typed_config() {
    let text = r#"
        [uplink]
        loss_probability = 0.05
        latency_ms = 40
        jitter_ms = 7.5
        duplicate_probability = 0.01
        reorder_probability = 0.02

        [uplink.burst]
        p_good_to_bad = 0.01
        p_bad_to_good = 0.25

        [downlink]
        loss_probability = 0.1
        reorder_delay_ms = 5
        max_in_flight = 64
    "#;
    let config = load_str::<RawLinkConfig>(text, "link.toml").unwrap();
    let expected = LinkConfig {
        uplink: ChannelConfig {
            loss_probability: 0.05,
            burst: Some(BurstConfig {
                p_good_to_bad: 0.01,
                p_bad_to_good: 0.25,
                loss_in_bad: 1.0,
            }),
            latency: ms(40),
            jitter: Duration::from_micros(7_500),
            duplicate_probability: 0.01,
            reorder_probability: 0.02,
            reorder_delay: ms(20),
            max_in_flight: DEFAULT_MAX_IN_FLIGHT,
        },
        downlink: ChannelConfig {
            reorder_delay: ms(5),
            max_in_flight: 64,
            ..ChannelConfig::bernoulli(0.1)
        },
    };
    assert_eq!(config, expected);
    assert_eq!(
        load_str::<RawLinkConfig>("", "empty.toml").unwrap(),
        LinkConfig::lossless()
    );
    assert_eq!(
        RawChannelConfig::default().validate(),
        Ok(ChannelConfig::default())
    );
}

#[test]
fn bernoulli_constructor_clamps() {
    assert_eq!(LinkConfig::bernoulli(0.3).uplink.loss_probability, 0.3);
    assert_eq!(LinkConfig::bernoulli(0.3).downlink.loss_probability, 0.3);
    assert_eq!(ChannelConfig::bernoulli(1.5).loss_probability, 1.0);
    assert_eq!(ChannelConfig::bernoulli(f64::NAN).loss_probability, 0.0);
    let (fates, got, _) = run(&ChannelConfig::bernoulli(1.0), 0, 100);
    assert!(fates.iter().all(SendFate::is_lost) && got.is_empty());
}

#[test]
fn extreme_values_do_not_panic() {
    let config = ChannelConfig {
        latency: ms(60_000),
        jitter: ms(60_000),
        reorder_probability: 1.0,
        reorder_delay: ms(60_000),
        duplicate_probability: 1.0,
        ..burst(1.0, 1.0, 1.0, 0.0)
    };
    let mut channel = Channel::new(&config, 0);
    for i in 0..10 {
        channel.send(Duration::MAX - MS * i, i, false);
    }
    let mut got = Vec::new();
    channel.drain_due(Duration::MAX, &mut got);
    assert_eq!(channel.in_flight(), 0);
    let stats = channel.stats();
    // The chain alternates good, bad, good, ...: every second message is lost.
    assert_eq!(stats.dropped_burst, 5);
    assert_eq!(stats.delivered, 10);
}

/// A 10 s latency and a message per millisecond: without the cap 10 000 would wait.
fn flooded(cap: usize) -> ChannelConfig {
    ChannelConfig {
        latency: ms(10_000),
        jitter: ms(5_000),
        max_in_flight: cap,
        ..ChannelConfig::bernoulli(0.2)
    }
}

#[test]
fn the_in_flight_queue_is_capped_and_overflow_is_counted_apart_from_loss() {
    let cap = 100;
    let mut channel = Channel::new(&flooded(cap), 9);
    let mut got = Vec::new();
    let mut peak = 0;
    for i in 0..20_000u64 {
        let now = MS * i as u32;
        let fate = channel.send(now, i, false);
        if fate == SendFate::DroppedOverflow {
            assert_eq!(channel.in_flight(), cap, "overflow only when full");
        }
        channel.drain_due(now, &mut got);
        peak = peak.max(channel.in_flight());
    }
    assert_eq!(peak, cap, "the queue never holds more than max_in_flight");
    channel.drain_due(Duration::MAX, &mut got);
    let s = channel.stats();
    assert!(s.dropped_overflow > 10_000, "{s:?}");
    // overflow is its own counter, part of `dropped`; random loss keeps its rate
    assert_eq!(s.dropped, s.dropped_random + s.dropped_overflow);
    let rate = s.dropped_random as f64 / s.sent as f64;
    assert!((rate - 0.2).abs() < 0.02, "random loss {rate}");
    assert_eq!(s.delivered + s.dropped, s.sent);
    assert_eq!(got.len() as u64, s.delivered);
    // the loss model's own fates are those of the uncapped channel (common random numbers)
    let (uncapped, _, _) = run(&flooded(MAX_IN_FLIGHT_LIMIT), 9, 20_000);
    let (capped, _, _) = run(&flooded(cap), 9, 20_000);
    for (a, b) in uncapped.iter().zip(&capped) {
        if *a == SendFate::DroppedRandom {
            assert_eq!(b, a);
        } else {
            assert_ne!(*b, SendFate::DroppedRandom);
        }
    }
}

#[test]
fn a_capped_channel_is_deterministic() {
    let config = ChannelConfig {
        max_in_flight: 16,
        latency: ms(200),
        ..busy()
    };
    let (fates_a, got_a, chan_a) = run(&config, 5, 5_000);
    let (fates_b, got_b, chan_b) = run(&config, 5, 5_000);
    assert_eq!(fates_a, fates_b);
    assert_eq!(got_a, got_b);
    assert_eq!(chan_a.stats(), chan_b.stats());
    assert!(chan_a.stats().dropped_overflow > 0);
    assert!(fates_a.contains(&SendFate::DroppedOverflow));
}

#[test]
fn a_duplicate_needs_two_free_slots() {
    let config = ChannelConfig {
        latency: ms(1_000),
        duplicate_probability: 1.0,
        max_in_flight: 3,
        ..ChannelConfig::lossless()
    };
    let mut channel = Channel::new(&config, 1);
    assert!(matches!(
        channel.send(Duration::ZERO, 0, false),
        SendFate::Duplicated { .. }
    ));
    // one slot left: the copy is not made, the message still goes
    assert!(matches!(
        channel.send(Duration::ZERO, 1, false),
        SendFate::Scheduled { .. }
    ));
    assert_eq!(
        channel.send(Duration::ZERO, 2, false),
        SendFate::DroppedOverflow
    );
    assert_eq!(channel.in_flight(), 3);
    let s = channel.stats();
    assert_eq!((s.duplicated, s.dropped_overflow, s.dropped), (1, 1, 1));
    let mut got = Vec::new();
    channel.drain_due(Duration::MAX, &mut got);
    assert_eq!(got, vec![0, 0, 1]);
    // freed slots take messages again
    assert!(!channel.send(ms(2_000), 3, false).is_lost());
}

mod props {
    use super::*;
    use proptest::prelude::*;

    fn probability() -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), Just(1.0), 0.0..=1.0f64]
    }

    fn raw_channel() -> impl Strategy<Value = RawChannelConfig> {
        let burst = proptest::option::of((probability(), probability(), 1e-6..=1.0f64).prop_map(
            |(gb, lb, bg)| RawBurstConfig {
                p_good_to_bad: gb,
                p_bad_to_good: bg,
                loss_in_bad: lb,
            },
        ));
        (
            probability(),
            burst,
            0.0..=MAX_DELAY_MS,
            0.0..=MAX_DELAY_MS,
            probability(),
            probability(),
            0.0..=MAX_DELAY_MS,
            prop_oneof![Just(1usize), 1usize..50, Just(DEFAULT_MAX_IN_FLIGHT)],
        )
            .prop_map(
                |(loss, burst, lat, jit, dup, reo, delay, cap)| RawChannelConfig {
                    loss_probability: loss,
                    burst,
                    latency_ms: lat,
                    jitter_ms: jit,
                    duplicate_probability: dup,
                    reorder_probability: reo,
                    reorder_delay_ms: delay,
                    max_in_flight: cap,
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Any validated config runs without panicking and every message is accounted for:
        /// each is delivered (once or twice) or dropped, and copies come out in time order.
        #[test]
        fn every_message_is_accounted_for(
            raw in raw_channel(),
            seed in any::<u64>(),
            steps in proptest::collection::vec((0u64..5_000, any::<bool>()), 1..200),
        ) {
            let config = raw.validate().expect("generated configs are valid");
            let mut channel = Channel::new(&config, seed);
            let mut now = Duration::ZERO;
            let mut copies = 0u64;
            let mut last_due = Duration::ZERO;
            let mut got = Vec::new();
            for (i, (gap_us, blocked)) in steps.iter().enumerate() {
                now += Duration::from_micros(*gap_us);
                copies += channel.send(now, i, *blocked).copies() as u64;
                prop_assert!(channel.in_flight() <= config.max_in_flight);
                while let Some(due) = channel.next_delivery_time().filter(|t| *t <= now) {
                    prop_assert!(due >= last_due);
                    last_due = due;
                    got.push(channel.poll(now).expect("due"));
                }
            }
            channel.drain_due(Duration::MAX, &mut got);
            let stats = channel.stats();
            prop_assert_eq!(stats.sent, steps.len() as u64);
            prop_assert_eq!(stats.delivered_unique + stats.dropped, stats.sent);
            prop_assert_eq!(stats.delivered, stats.delivered_unique + stats.duplicated);
            prop_assert_eq!(stats.delivered, copies);
            prop_assert_eq!(got.len() as u64, copies);
            prop_assert_eq!(
                stats.dropped,
                stats.dropped_random + stats.dropped_burst + stats.shadowed
                    + stats.dropped_overflow
            );
            prop_assert!(stats.shadowed <= steps.iter().filter(|(_, b)| *b).count() as u64);
        }
    }
}
