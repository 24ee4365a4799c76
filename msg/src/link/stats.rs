//! What happened to one message ([`SendFate`]) and a channel's counters ([`ChannelStats`]).

use std::ops::{Add, AddAssign};
use std::time::Duration;

/// What happened to one message handed to [`Channel::send`](super::Channel::send).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SendFate {
    /// It survives and will be handed out once, at `at`.
    Scheduled {
        /// Delivery time (same clock as `now`).
        at: Duration,
        /// It was held back by `reorder_delay` (later messages may overtake it).
        held: bool,
    },
    /// It survives and will be handed out twice.
    Duplicated {
        /// Delivery time of the original.
        at: Duration,
        /// Delivery time of the extra copy (its own latency sample, never held).
        duplicate_at: Duration,
        /// The original was held back by `reorder_delay`.
        held: bool,
    },
    /// Lost to the independent (good-state) loss `loss_probability`.
    DroppedRandom,
    /// Lost while the Gilbert-Elliott chain was in the bad state.
    DroppedBurst,
    /// Lost because the caller reported the UAV -> CP segment blocked (shadow zone).
    Shadowed,
    /// Survived the loss model but found the in-flight queue full (`max_in_flight`).
    DroppedOverflow,
}

impl SendFate {
    /// The message will not arrive at all.
    pub fn is_lost(&self) -> bool {
        self.copies() == 0
    }

    /// How many copies will be handed out: 0, 1 or 2.
    pub fn copies(&self) -> usize {
        match self {
            SendFate::Scheduled { .. } => 1,
            SendFate::Duplicated { .. } => 2,
            SendFate::DroppedRandom
            | SendFate::DroppedBurst
            | SendFate::Shadowed
            | SendFate::DroppedOverflow => 0,
        }
    }
}

/// Counters of one [`Channel`](super::Channel). Add two with `+` to total them (e.g. over vehicles).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelStats {
    /// Messages handed to [`Channel::send`](super::Channel::send).
    pub sent: u64,
    /// Copies handed out by [`Channel::poll`](super::Channel::poll) / [`Channel::drain_due`](super::Channel::drain_due), duplicates included.
    pub delivered: u64,
    /// Messages handed out at least once (each message counted once).
    pub delivered_unique: u64,
    /// Messages lost for any reason: `dropped_random + dropped_burst + shadowed +
    /// dropped_overflow`.
    pub dropped: u64,
    /// Messages lost to the independent loss.
    pub dropped_random: u64,
    /// Messages lost in the Gilbert-Elliott bad state.
    pub dropped_burst: u64,
    /// Messages lost in a shadow zone.
    pub shadowed: u64,
    /// Messages lost because the in-flight queue was full (`max_in_flight`).
    pub dropped_overflow: u64,
    /// Messages given an extra copy.
    pub duplicated: u64,
    /// Messages whose first copy was handed out after a copy of a message sent later.
    pub reordered: u64,
    /// Sum of the modelled delays (delivery time - send time, reorder hold included) of the
    /// copies handed out; independent of how late the caller polls.
    pub latency_sum: Duration,
    /// Number of copies in `latency_sum` (equals `delivered`).
    pub latency_count: u64,
}

impl ChannelStats {
    /// Mean modelled delay of the copies handed out; `None` before the first delivery.
    pub fn mean_latency(&self) -> Option<Duration> {
        if self.latency_count == 0 {
            return None;
        }
        let mean_ns = self.latency_sum.as_nanos() / u128::from(self.latency_count);
        Some(Duration::from_nanos(
            u64::try_from(mean_ns).unwrap_or(u64::MAX),
        ))
    }

    /// Messages handed out at least once per message sent (messages still in flight count as
    /// not delivered); 1 when nothing was sent.
    pub fn delivery_ratio(&self) -> f64 {
        if self.sent == 0 {
            1.0
        } else {
            self.delivered_unique as f64 / self.sent as f64
        }
    }
}

impl AddAssign for ChannelStats {
    fn add_assign(&mut self, other: Self) {
        self.sent += other.sent;
        self.delivered += other.delivered;
        self.delivered_unique += other.delivered_unique;
        self.dropped += other.dropped;
        self.dropped_random += other.dropped_random;
        self.dropped_burst += other.dropped_burst;
        self.shadowed += other.shadowed;
        self.dropped_overflow += other.dropped_overflow;
        self.duplicated += other.duplicated;
        self.reordered += other.reordered;
        self.latency_sum = self.latency_sum.saturating_add(other.latency_sum);
        self.latency_count += other.latency_count;
    }
}

impl Add for ChannelStats {
    type Output = Self;

    fn add(mut self, other: Self) -> Self {
        self += other;
        self
    }
}
