//! The link/loss model: what the radio does to a message between a UAV and the Coordination Point.
//!
//! Pure and seeded: no I/O, no clock, no global RNG. Time is a [`Duration`] since an arbitrary
//! start that the caller passes in (the sitl radio passes its simulated clock, the lab its step
//! clock), so the same seed and the same calls give the same fates, bit for bit.
//!
//! # The model
//!
//! Each direction ([`Direction::Up`], UAV to CP, and [`Direction::Down`], CP to UAV) is one
//! [`Channel`]. For every message sent, in this order:
//!
//! 1. **Shadow zone.** The caller decides with an [`Occlusion`] whether the segment UAV -> CP
//!    crosses a building footprint and passes the verdict as `blocked`; a blocked message is lost
//!    and counted as [`shadowed`](ChannelStats::shadowed).
//! 2. **Loss (Gilbert-Elliott).** The channel is a two-state Markov chain, *good* or *bad*. In the
//!    good state a message is lost with probability `p = loss_probability` (an independent
//!    Bernoulli drop, [`SendFate::DroppedRandom`]); in the bad state with probability
//!    `l = loss_in_bad` ([`SendFate::DroppedBurst`]). After each message sent (blocked ones
//!    included) the state moves good -> bad with probability `p_gb = p_good_to_bad` and
//!    bad -> good with probability `p_bg = p_bad_to_good`; the first message sees the good state.
//!    The chain spends the stationary fractions
//!
//!    ```text
//!    pi_bad  = p_gb / (p_gb + p_bg)        pi_good = 1 - pi_bad
//!    ```
//!
//!    of the messages in each state, so the long-run loss rate is
//!
//!    ```text
//!    loss = pi_bad * l + pi_good * p
//!    ```
//!
//!    and a stay in the bad state lasts a geometric number of messages with mean `1 / p_bg` (with
//!    `l = 1` and `p = 0` that is the mean length of a run of consecutive losses). Without a
//!    `burst` table the chain never leaves the good state: plain Bernoulli loss `p`.
//! 3. **Latency.** A surviving message is delivered after `latency + U[-jitter, +jitter]`, clamped
//!    at zero (so the mean is exactly `latency` whenever `jitter <= latency`).
//! 4. **Reordering.** With probability `reorder_probability` the message is held `reorder_delay`
//!    longer, so messages sent after it overtake it.
//! 5. **Duplication.** With probability `duplicate_probability` a second copy is queued with its
//!    own latency sample (no reorder hold).
//! 6. **Queue overflow.** At most `max_in_flight` copies wait in the channel. A message that
//!    survives steps 1-2 while the queue is full is lost and counted as
//!    [`dropped_overflow`](ChannelStats::dropped_overflow) ([`SendFate::DroppedOverflow`]),
//!    the way a full radio buffer drops what arrives (tail drop); a duplicate copy that finds only
//!    one free slot is simply not made. Without the cap, a long latency with a flood of messages
//!    would grow the queue (and the radio's memory) without bound.
//!
//! Surviving copies wait in an in-flight queue ordered by (delivery time, send sequence, copy),
//! a [`BinaryHeap`] of [`Reverse`] keys, so ties are broken the same way every run.
//! [`Channel::poll`] and [`Channel::drain_due`] hand out what is due, in delivery order.
//!
//! Every message consumes exactly six draws from the channel's ChaCha8 generator whatever its
//! fate (common random numbers): the loss fate of message `k` depends only on the seed, `k`, the
//! loss parameters and the shadow verdicts, not on the latency, duplication or reordering settings.
//! Uniforms are built from `next_u64` in this file, not with `rand`'s distributions, so the
//! sequence does not change if `rand` changes how it samples.
//!
//! # The pieces
//!
//! - [`RawLinkConfig`] / [`RawChannelConfig`] / [`RawBurstConfig`]: the TOML tables (see
//!   the `settings` crate), validated into [`LinkConfig`] / [`ChannelConfig`] / [`BurstConfig`].
//! - [`Channel`]: one direction, owning its generator; [`SendFate`] says what happened to a message
//!   and [`ChannelStats`] counts it all.
//! - [`Link`]: the uplink and downlink channels of one vehicle, each seeded by [`channel_seed`]
//!   from (run seed, vehicle, direction), so one channel's fates never depend on how much traffic
//!   the other channels carried.
//! - [`Occlusion`] / [`NoOcclusion`]: the shadow-zone test the caller runs before [`Channel::send`].
//!
//! # Example
//!
//! ```
//! use std::time::Duration;
//! use msg::link::{Direction, Link, LinkConfig, NoOcclusion, Occlusion};
//!
//! let config = LinkConfig::bernoulli(0.2);
//! let mut link: Link<u32> = Link::new(&config, 7, 3);
//! let (uav, cp) = ([10.0, 20.0], [0.0, 0.0]);
//! for step in 0..100u32 {
//!     let now = Duration::from_secs(u64::from(step));
//!     let blocked = NoOcclusion.is_blocked(uav, cp);
//!     link.channel_mut(Direction::Up).send(now, step, blocked);
//! }
//! let mut got = Vec::new();
//! link.up_mut().drain_due(Duration::from_secs(100), &mut got);
//! let stats = link.up().stats();
//! assert_eq!(stats.sent, 100);
//! assert_eq!(stats.delivered + stats.dropped, 100);
//! assert_eq!(got.len() as u64, stats.delivered);
//! ```

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeSet, BinaryHeap};
use std::ops::{Add, AddAssign};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use settings::{InvalidValue, Validate, check_range};

/// Largest accepted `latency_ms`, `jitter_ms` and `reorder_delay_ms`: one minute.
pub const MAX_DELAY_MS: f64 = 60_000.0;

/// Default `reorder_delay_ms`.
pub const DEFAULT_REORDER_DELAY_MS: f64 = 20.0;

/// Default `burst.loss_in_bad`: every message sent in the bad state is lost.
pub const DEFAULT_LOSS_IN_BAD: f64 = 1.0;

/// Default `max_in_flight`: copies one direction of one vehicle's link holds at once. A UAV
/// and the CP exchange a few messages per 1 s decision step, so 1024 covers minutes of the
/// largest latency the model allows while bounding a flood to about 1024 datagrams (under 1 MB
/// of the radio's memory per direction and vehicle with the dialect's largest frames).
pub const DEFAULT_MAX_IN_FLIGHT: usize = 1024;

/// Largest accepted `max_in_flight`.
pub const MAX_IN_FLIGHT_LIMIT: usize = 1 << 20;

/// Which way a message travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Direction {
    /// UAV to Coordination Point (observations, gradients).
    Up,
    /// Coordination Point to UAV (coordination actions).
    Down,
}

impl Direction {
    /// Both directions, uplink first.
    pub const ALL: [Direction; 2] = [Direction::Up, Direction::Down];

    /// The config table that configures this direction: `"uplink"` or `"downlink"`.
    pub fn table(self) -> &'static str {
        match self {
            Direction::Up => "uplink",
            Direction::Down => "downlink",
        }
    }

    fn lane_bit(self) -> u64 {
        match self {
            Direction::Up => 0,
            Direction::Down => 1,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Config
// ---------------------------------------------------------------------------------------------

/// The `[…burst]` table: Gilbert-Elliott burst loss, as read from TOML.
///
/// When the table is present its two transition probabilities are required (they have no
/// sensible default); `loss_in_bad` defaults to 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBurstConfig {
    /// Probability that the channel moves from the good to the bad state after a message.
    /// Range `0 ..= 1`; required.
    pub p_good_to_bad: f64,
    /// Probability that the channel moves from the bad back to the good state after a message;
    /// the mean burst is `1 / p_bad_to_good` messages. Range `0 < p ..= 1` (0 would make the
    /// first burst last forever); required.
    pub p_bad_to_good: f64,
    /// Probability that a message sent in the bad state is lost. Range `0 ..= 1`; default: `1.0`.
    #[serde(default = "default_loss_in_bad")]
    pub loss_in_bad: f64,
}

fn default_loss_in_bad() -> f64 {
    DEFAULT_LOSS_IN_BAD
}

/// One direction of the link (`[uplink]` or `[downlink]`), as read from TOML.
///
/// Every key may be left out and then takes its default; the defaults are a perfect channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawChannelConfig {
    /// Probability that a message is lost, independently of the others (in the good state when a
    /// `burst` table is given). Range `0 ..= 1`; default: `0.0`.
    pub loss_probability: f64,
    /// Optional Gilbert-Elliott burst loss; see [`RawBurstConfig`]. Default: none (no bursts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub burst: Option<RawBurstConfig>,
    /// One-way delivery delay in milliseconds. Range `0 ..= 60000`; default: `0.0`.
    pub latency_ms: f64,
    /// Half-width in milliseconds of the uniform jitter added to `latency_ms` (the delay is drawn
    /// from `[latency - jitter, latency + jitter]` and clamped at 0). Range `0 ..= 60000`;
    /// default: `0.0`.
    pub jitter_ms: f64,
    /// Probability that a delivered message arrives twice (the copy has its own latency sample).
    /// Range `0 ..= 1`; default: `0.0`.
    pub duplicate_probability: f64,
    /// Probability that a message is held back by `reorder_delay_ms` so later ones overtake it.
    /// Range `0 ..= 1`; default: `0.0`.
    pub reorder_probability: f64,
    /// Extra delay in milliseconds of a reordered message. Range `0 ..= 60000`; default: `20.0`.
    pub reorder_delay_ms: f64,
    /// Most copies waiting in this direction at once; a message arriving while it is full is
    /// lost and counted as `dropped_overflow`. Range `1 ..= 1048576`; default: `1024`.
    pub max_in_flight: usize,
}

impl Default for RawChannelConfig {
    fn default() -> Self {
        Self {
            loss_probability: 0.0,
            burst: None,
            latency_ms: 0.0,
            jitter_ms: 0.0,
            duplicate_probability: 0.0,
            reorder_probability: 0.0,
            reorder_delay_ms: DEFAULT_REORDER_DELAY_MS,
            max_in_flight: DEFAULT_MAX_IN_FLIGHT,
        }
    }
}

/// Both directions of a vehicle's link (`[uplink]` and `[downlink]`), as read from TOML.
///
/// Embedded in a bigger config it is usually its own table, e.g. `[link.uplink]`; validate it with
/// `raw.link.validate().map_err(|e| e.within("link"))`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawLinkConfig {
    /// UAV to Coordination Point. Default: a perfect channel.
    pub uplink: RawChannelConfig,
    /// Coordination Point to UAV. Default: a perfect channel.
    pub downlink: RawChannelConfig,
}

/// Validated Gilbert-Elliott parameters (see the [module docs](self) for the maths).
///
/// Validated values lie in their ranges; a hand-built value outside them never makes the model
/// panic (a probability below 0 or NaN acts as 0, above 1 as 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BurstConfig {
    /// Probability of moving good -> bad after a message, `0 ..= 1`.
    pub p_good_to_bad: f64,
    /// Probability of moving bad -> good after a message, `0 < p ..= 1`.
    pub p_bad_to_good: f64,
    /// Loss probability in the bad state, `0 ..= 1`.
    pub loss_in_bad: f64,
}

impl BurstConfig {
    /// Stationary fraction of messages sent in the bad state: `p_gb / (p_gb + p_bg)`.
    pub fn bad_fraction(&self) -> f64 {
        let total = self.p_good_to_bad + self.p_bad_to_good;
        if total > 0.0 {
            self.p_good_to_bad / total
        } else {
            0.0
        }
    }

    /// Mean stay in the bad state, in messages: `1 / p_bg` (infinite when `p_bg` is 0).
    pub fn mean_burst_length(&self) -> f64 {
        1.0 / self.p_bad_to_good
    }
}

impl Validate for RawBurstConfig {
    type Valid = BurstConfig;

    fn validate(self) -> Result<BurstConfig, InvalidValue> {
        let p_good_to_bad = check_range("p_good_to_bad", self.p_good_to_bad, 0.0..=1.0)?;
        let p_bad_to_good = check_range("p_bad_to_good", self.p_bad_to_good, 0.0..=1.0)?;
        if p_bad_to_good <= 0.0 {
            return Err(InvalidValue::new(
                "p_bad_to_good",
                p_bad_to_good,
                "0 < p ..= 1 (0 makes the first burst last forever)",
            ));
        }
        let loss_in_bad = check_range("loss_in_bad", self.loss_in_bad, 0.0..=1.0)?;
        Ok(BurstConfig {
            p_good_to_bad,
            p_bad_to_good,
            loss_in_bad,
        })
    }
}

/// Validated model of one direction. [`Default`] is [`ChannelConfig::lossless`], the same as an
/// empty TOML table.
///
/// Validated values lie in their ranges; a hand-built value outside them never makes the model
/// panic (a probability below 0 or NaN acts as 0, above 1 as 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelConfig {
    /// Independent loss probability (good state), `0 ..= 1`.
    pub loss_probability: f64,
    /// Gilbert-Elliott bursts, if any.
    pub burst: Option<BurstConfig>,
    /// Mean one-way delay, `0 ..= 60 s`.
    pub latency: Duration,
    /// Half-width of the uniform jitter around `latency`, `0 ..= 60 s`.
    pub jitter: Duration,
    /// Probability of a second copy, `0 ..= 1`.
    pub duplicate_probability: f64,
    /// Probability that a message is held back by `reorder_delay`, `0 ..= 1`.
    pub reorder_probability: f64,
    /// Extra delay of a held-back message, `0 ..= 60 s`.
    pub reorder_delay: Duration,
    /// Most copies in flight at once, `1 ..= 1048576` (a hand-built 0 acts as 1).
    pub max_in_flight: usize,
}

impl ChannelConfig {
    /// A perfect channel: no loss, no delay, no duplicates, no reordering.
    pub fn lossless() -> Self {
        Self {
            loss_probability: 0.0,
            burst: None,
            latency: Duration::ZERO,
            jitter: Duration::ZERO,
            duplicate_probability: 0.0,
            reorder_probability: 0.0,
            reorder_delay: Duration::from_millis(DEFAULT_REORDER_DELAY_MS as u64),
            max_in_flight: DEFAULT_MAX_IN_FLIGHT,
        }
    }

    /// Independent loss with probability `p` and nothing else. `p` is clamped to `0 ..= 1`
    /// (NaN becomes 0); configs read from files go through [`Validate`] instead, which rejects it.
    pub fn bernoulli(p: f64) -> Self {
        Self {
            loss_probability: clamp_probability(p),
            ..Self::lossless()
        }
    }

    /// Long-run fraction of messages lost (shadow zones aside):
    /// `pi_bad * loss_in_bad + pi_good * loss_probability`.
    pub fn stationary_loss_rate(&self) -> f64 {
        match &self.burst {
            None => self.loss_probability,
            Some(burst) => {
                let bad = burst.bad_fraction();
                bad * burst.loss_in_bad + (1.0 - bad) * self.loss_probability
            }
        }
    }
}

impl Default for ChannelConfig {
    fn default() -> Self {
        Self::lossless()
    }
}

/// Validated model of a vehicle's link, one [`ChannelConfig`] per direction.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkConfig {
    /// UAV to Coordination Point.
    pub uplink: ChannelConfig,
    /// Coordination Point to UAV.
    pub downlink: ChannelConfig,
}

impl LinkConfig {
    /// Perfect channels both ways.
    pub fn lossless() -> Self {
        Self::symmetric(ChannelConfig::lossless())
    }

    /// Independent loss with the same probability `p` both ways (clamped like
    /// [`ChannelConfig::bernoulli`]); the paper's link model.
    pub fn bernoulli(p: f64) -> Self {
        Self::symmetric(ChannelConfig::bernoulli(p))
    }

    /// The same channel model both ways.
    pub fn symmetric(channel: ChannelConfig) -> Self {
        Self {
            uplink: channel,
            downlink: channel,
        }
    }

    /// The model of one direction.
    pub fn channel(&self, direction: Direction) -> &ChannelConfig {
        match direction {
            Direction::Up => &self.uplink,
            Direction::Down => &self.downlink,
        }
    }
}

fn clamp_probability(p: f64) -> f64 {
    if p.is_nan() { 0.0 } else { p.clamp(0.0, 1.0) }
}

/// Checks a millisecond key and converts it.
fn delay_ms(key: &str, value_ms: f64) -> Result<Duration, InvalidValue> {
    let ms = check_range(key, value_ms, 0.0..=MAX_DELAY_MS)?;
    Duration::try_from_secs_f64(ms / 1000.0)
        .map_err(|_| InvalidValue::new(key, value_ms, format!("0 ..= {MAX_DELAY_MS}")))
}

impl Validate for RawChannelConfig {
    type Valid = ChannelConfig;

    fn validate(self) -> Result<ChannelConfig, InvalidValue> {
        let loss_probability = check_range("loss_probability", self.loss_probability, 0.0..=1.0)?;
        let burst = match self.burst {
            None => None,
            Some(raw) => Some(raw.validate().map_err(|e| e.within("burst"))?),
        };
        Ok(ChannelConfig {
            loss_probability,
            burst,
            latency: delay_ms("latency_ms", self.latency_ms)?,
            jitter: delay_ms("jitter_ms", self.jitter_ms)?,
            duplicate_probability: check_range(
                "duplicate_probability",
                self.duplicate_probability,
                0.0..=1.0,
            )?,
            reorder_probability: check_range(
                "reorder_probability",
                self.reorder_probability,
                0.0..=1.0,
            )?,
            reorder_delay: delay_ms("reorder_delay_ms", self.reorder_delay_ms)?,
            max_in_flight: check_range(
                "max_in_flight",
                self.max_in_flight,
                1..=MAX_IN_FLIGHT_LIMIT,
            )?,
        })
    }
}

impl Validate for RawLinkConfig {
    type Valid = LinkConfig;

    fn validate(self) -> Result<LinkConfig, InvalidValue> {
        Ok(LinkConfig {
            uplink: self.uplink.validate().map_err(|e| e.within("uplink"))?,
            downlink: self.downlink.validate().map_err(|e| e.within("downlink"))?,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Seeds
// ---------------------------------------------------------------------------------------------

/// The splitmix64 finalizer (Steele, Lea & Flood 2014): a bijection on `u64` that spreads every
/// input bit over the whole output.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of one channel: `splitmix64(splitmix64(seed) ^ (vehicle << 1 | direction))`, with
/// `direction` 0 for up and 1 for down.
///
/// For a given run `seed` every (vehicle, direction) pair gets a different channel seed (the
/// inner xor is injective in the pair and splitmix64 is a bijection), and nearby run seeds or
/// vehicle numbers give unrelated ones. Each channel then owns its own generator, so its fates
/// depend on nothing but this seed and its own traffic.
pub fn channel_seed(seed: u64, vehicle: u32, direction: Direction) -> u64 {
    let lane = (u64::from(vehicle) << 1) | direction.lane_bit();
    splitmix64(splitmix64(seed) ^ lane)
}

// ---------------------------------------------------------------------------------------------
// Channel
// ---------------------------------------------------------------------------------------------

/// What happened to one message handed to [`Channel::send`].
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

/// Counters of one [`Channel`]. Add two with `+` to total them (e.g. over vehicles).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelStats {
    /// Messages handed to [`Channel::send`].
    pub sent: u64,
    /// Copies handed out by [`Channel::poll`] / [`Channel::drain_due`], duplicates included.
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
    /// [`Link::new`], which derives the seed with [`channel_seed`]).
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
    /// Sends `item` at `now`. `blocked` is the caller's shadow-zone verdict ([`Occlusion`]); a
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

// ---------------------------------------------------------------------------------------------
// Shadow zones and the per-vehicle link
// ---------------------------------------------------------------------------------------------

/// Shadow zones: whether the straight segment between a UAV and the CP is blocked (in the search
/// world: it crosses a building footprint). Positions are north/east metres in the local NED frame.
pub trait Occlusion {
    /// `true` when a message between `uav_ne_m` and `cp_ne_m` is lost to the shadow zone.
    fn is_blocked(&self, uav_ne_m: [f64; 2], cp_ne_m: [f64; 2]) -> bool;
}

impl<O: Occlusion + ?Sized> Occlusion for &O {
    fn is_blocked(&self, uav_ne_m: [f64; 2], cp_ne_m: [f64; 2]) -> bool {
        (**self).is_blocked(uav_ne_m, cp_ne_m)
    }
}

/// Open sky: nothing is ever blocked.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoOcclusion;

impl Occlusion for NoOcclusion {
    fn is_blocked(&self, _uav_ne_m: [f64; 2], _cp_ne_m: [f64; 2]) -> bool {
        false
    }
}

/// One vehicle's link: its uplink and downlink [`Channel`]s.
#[derive(Debug, Clone)]
pub struct Link<T> {
    vehicle: u32,
    up: Channel<T>,
    down: Channel<T>,
}

impl<T> Link<T> {
    /// The link of `vehicle` in a run seeded with `seed`; each direction's generator is seeded
    /// with [`channel_seed`]`(seed, vehicle, direction)`.
    pub fn new(config: &LinkConfig, seed: u64, vehicle: u32) -> Self {
        Self {
            vehicle,
            up: Channel::new(&config.uplink, channel_seed(seed, vehicle, Direction::Up)),
            down: Channel::new(
                &config.downlink,
                channel_seed(seed, vehicle, Direction::Down),
            ),
        }
    }

    /// The vehicle this link belongs to.
    pub fn vehicle(&self) -> u32 {
        self.vehicle
    }

    /// UAV to CP.
    pub fn up(&self) -> &Channel<T> {
        &self.up
    }

    /// CP to UAV.
    pub fn down(&self) -> &Channel<T> {
        &self.down
    }

    /// UAV to CP, mutably.
    pub fn up_mut(&mut self) -> &mut Channel<T> {
        &mut self.up
    }

    /// CP to UAV, mutably.
    pub fn down_mut(&mut self) -> &mut Channel<T> {
        &mut self.down
    }

    /// The channel of one direction.
    pub fn channel(&self, direction: Direction) -> &Channel<T> {
        match direction {
            Direction::Up => &self.up,
            Direction::Down => &self.down,
        }
    }

    /// The channel of one direction, mutably.
    pub fn channel_mut(&mut self, direction: Direction) -> &mut Channel<T> {
        match direction {
            Direction::Up => &mut self.up,
            Direction::Down => &mut self.down,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use settings::{ConfigError, load_str};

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

        let err = invalid(
            "[downlink.burst]\np_good_to_bad = 0.1\np_bad_to_good = 0.5\nloss_in_bad = -0.1",
        );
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
            let burst =
                proptest::option::of((probability(), probability(), 1e-6..=1.0f64).prop_map(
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
                .prop_map(|(loss, burst, lat, jit, dup, reo, delay, cap)| {
                    RawChannelConfig {
                        loss_probability: loss,
                        burst,
                        latency_ms: lat,
                        jitter_ms: jit,
                        duplicate_probability: dup,
                        reorder_probability: reo,
                        reorder_delay_ms: delay,
                        max_in_flight: cap,
                    }
                })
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
}
