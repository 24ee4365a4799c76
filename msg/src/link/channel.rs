//! One direction of the radio ([`Channel`]): its generator, the draws every message consumes,
//! and the queue of copies in flight.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeSet, BinaryHeap};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{ChannelConfig, ChannelStats, SendFate};

/// One queued copy. Ordered by its key only: (delivery time, send sequence, copy index), which is
/// unique per copy, so the queue order is total and the same every run.
#[derive(Debug, Clone)]
struct InFlight<T> {
    deliver_at: Duration,
    seq: u64,
    copy: u8,
    sent_at: Duration,
    /// The message has a second copy (so "first delivered" needs tracking).
    twin: bool,
    item: T,
}

impl<T> InFlight<T> {
    fn key(&self) -> (Duration, u64, u8) {
        (self.deliver_at, self.seq, self.copy)
    }
}

impl<T> PartialEq for InFlight<T> {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}

impl<T> Eq for InFlight<T> {}

impl<T> PartialOrd for InFlight<T> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl<T> Ord for InFlight<T> {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key().cmp(&other.key())
    }
}

/// The six draws every message consumes, always all of them and in this order.
#[derive(Debug, Clone, Copy)]
struct Draws {
    loss: f64,
    transition: f64,
    latency: u64,
    reorder: f64,
    duplicate: f64,
    duplicate_latency: u64,
}

impl Draws {
    fn take(rng: &mut ChaCha8Rng) -> Self {
        Self {
            loss: unit(rng.next_u64()),
            transition: unit(rng.next_u64()),
            latency: rng.next_u64(),
            reorder: unit(rng.next_u64()),
            duplicate: unit(rng.next_u64()),
            duplicate_latency: rng.next_u64(),
        }
    }
}

/// A uniform in `[0, 1)` from the top 53 bits, so `unit(x) < p` is true with probability `p`
/// (never for `p <= 0` or NaN, always for `p >= 1`).
fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// One direction of the radio: decides each message's fate and holds survivors until they are due.
///
/// `send` needs `T: Clone` because a duplicated message is handed out twice.
#[derive(Debug, Clone)]
pub struct Channel<T> {
    config: ChannelConfig,
    rng: ChaCha8Rng,
    /// The Gilbert-Elliott state the next message sees.
    in_burst: bool,
    next_seq: u64,
    queue: BinaryHeap<Reverse<InFlight<T>>>,
    /// Duplicated messages neither of whose copies has been handed out yet.
    twins_pending: BTreeSet<u64>,
    /// Highest send sequence handed out so far (to count reordering).
    max_delivered_seq: Option<u64>,
    stats: ChannelStats,
}

impl<T> Channel<T> {
    /// A channel with its own ChaCha8 generator seeded from `seed` (for a vehicle's link use
    /// [`Link::new`](super::Link::new), which derives the seed with [`channel_seed`](super::channel_seed)).
    pub fn new(config: &ChannelConfig, seed: u64) -> Self {
        Self {
            config: *config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            in_burst: false,
            next_seq: 0,
            queue: BinaryHeap::new(),
            twins_pending: BTreeSet::new(),
            max_delivered_seq: None,
            stats: ChannelStats::default(),
        }
    }

    /// The model this channel runs.
    pub fn config(&self) -> &ChannelConfig {
        &self.config
    }

    /// Whether the Gilbert-Elliott chain is in the bad state (the state the next message sees).
    pub fn in_burst(&self) -> bool {
        self.in_burst
    }

    /// Counters so far.
    pub fn stats(&self) -> ChannelStats {
        self.stats
    }

    /// Copies sent but not yet handed out.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }

    /// When the next copy is due, if any is in flight.
    pub fn next_delivery_time(&self) -> Option<Duration> {
        self.queue.peek().map(|Reverse(entry)| entry.deliver_at)
    }

    /// Hands out the next copy due at or before `now`, in delivery order.
    pub fn poll(&mut self, now: Duration) -> Option<T> {
        if self.next_delivery_time()? > now {
            return None;
        }
        let Reverse(entry) = self.queue.pop()?;
        self.record_delivery(&entry);
        Some(entry.item)
    }

    /// Appends every copy due at or before `now` to `out`, in delivery order; returns how many.
    pub fn drain_due(&mut self, now: Duration, out: &mut Vec<T>) -> usize {
        let before = out.len();
        while let Some(item) = self.poll(now) {
            out.push(item);
        }
        out.len() - before
    }

    fn record_delivery(&mut self, entry: &InFlight<T>) {
        let stats = &mut self.stats;
        stats.delivered += 1;
        stats.latency_sum = stats
            .latency_sum
            .saturating_add(entry.deliver_at.saturating_sub(entry.sent_at));
        stats.latency_count += 1;
        // The first copy of a duplicated message removes it from the pending set; the second
        // finds it gone.
        let first = !entry.twin || self.twins_pending.remove(&entry.seq);
        if first {
            stats.delivered_unique += 1;
            match self.max_delivered_seq {
                Some(max) if entry.seq < max => stats.reordered += 1,
                Some(max) if entry.seq <= max => {}
                _ => self.max_delivered_seq = Some(entry.seq),
            }
        }
    }

    /// One delay sample: `latency + U[-jitter, +jitter]` (uniform over whole nanoseconds), clamped
    /// at zero.
    fn delay(&self, bits: u64) -> Duration {
        let jitter = u128::from(nanos(self.config.jitter));
        let span = 2 * jitter + 1;
        // Multiply-high maps 64 random bits onto 0 ..= 2 * jitter with a bias below 2^-40.
        let offset = ((u128::from(bits) * span) >> 64) as u64;
        let ns = nanos(self.config.latency)
            .saturating_add(offset)
            .saturating_sub(jitter as u64);
        Duration::from_nanos(ns)
    }

    /// Moves the Gilbert-Elliott chain one message on.
    fn advance_burst(&mut self, u: f64) {
        if let Some(burst) = &self.config.burst {
            self.in_burst = if self.in_burst {
                u >= burst.p_bad_to_good
            } else {
                u < burst.p_good_to_bad
            };
        }
    }
}

impl<T: Clone> Channel<T> {
    /// Sends `item` at `now`. `blocked` is the caller's shadow-zone verdict ([`Occlusion`](super::Occlusion)); a
    /// blocked message is lost and counted as shadowed. Returns what happens to the message; the
    /// survivors come out of [`poll`](Self::poll) when due.
    pub fn send(&mut self, now: Duration, item: T, blocked: bool) -> SendFate {
        let draws = Draws::take(&mut self.rng);
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        self.stats.sent += 1;

        let in_burst = self.in_burst;
        self.advance_burst(draws.transition);

        let lost = if blocked {
            self.stats.shadowed += 1;
            Some(SendFate::Shadowed)
        } else if in_burst {
            let loss_in_bad = self.config.burst.map_or(0.0, |b| b.loss_in_bad);
            (draws.loss < loss_in_bad).then(|| {
                self.stats.dropped_burst += 1;
                SendFate::DroppedBurst
            })
        } else {
            (draws.loss < self.config.loss_probability).then(|| {
                self.stats.dropped_random += 1;
                SendFate::DroppedRandom
            })
        };
        // the cap comes last, so the loss fate of message k never depends on the queue
        let room = self
            .config
            .max_in_flight
            .max(1)
            .saturating_sub(self.queue.len());
        let lost = lost.or_else(|| {
            (room == 0).then(|| {
                self.stats.dropped_overflow += 1;
                SendFate::DroppedOverflow
            })
        });
        if let Some(fate) = lost {
            self.stats.dropped += 1;
            return fate;
        }

        let held = draws.reorder < self.config.reorder_probability;
        let mut at = now.saturating_add(self.delay(draws.latency));
        if held {
            at = at.saturating_add(self.config.reorder_delay);
        }
        let duplicate = draws.duplicate < self.config.duplicate_probability && room >= 2;
        let duplicate_at = now.saturating_add(self.delay(draws.duplicate_latency));

        let copy = |copy: u8, deliver_at: Duration, item: T| {
            Reverse(InFlight {
                deliver_at,
                seq,
                copy,
                sent_at: now,
                twin: duplicate,
                item,
            })
        };
        if duplicate {
            self.stats.duplicated += 1;
            self.twins_pending.insert(seq);
            self.queue.push(copy(1, duplicate_at, item.clone()));
            self.queue.push(copy(0, at, item));
            SendFate::Duplicated {
                at,
                duplicate_at,
                held,
            }
        } else {
            self.queue.push(copy(0, at, item));
            SendFate::Scheduled { at, held }
        }
    }
}
