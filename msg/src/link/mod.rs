//! The link/loss model: what the radio does to a message between a UAV and the Coordination Point.
//!
//! Pure and seeded: no I/O, no clock, no global RNG. Time is a [`Duration`](std::time::Duration) since an arbitrary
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
//! a [`BinaryHeap`](std::collections::BinaryHeap) of [`Reverse`](std::cmp::Reverse) keys, so ties are broken the same way every run.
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
//!
//! # Files
//!
//! `config.rs` holds the TOML tables and their validation, `channel.rs` one direction (its
//! queue and draws), `stats.rs` what happened to each message and the counters; this file the
//! seeds, the shadow-zone trait and the per-vehicle [`Link`]; `tests.rs` the tests.

mod channel;
mod config;
mod stats;
#[cfg(test)]
mod tests;

pub use channel::Channel;
pub use config::{
    BurstConfig, ChannelConfig, LinkConfig, RawBurstConfig, RawChannelConfig, RawLinkConfig,
};
pub use stats::{ChannelStats, SendFate};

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
