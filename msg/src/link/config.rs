//! The link's TOML tables (`[link.uplink]`, `[link.downlink]`, their `burst`) and their
//! validation into the typed configs.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use settings::{InvalidValue, Validate, check_range};

use super::{
    DEFAULT_LOSS_IN_BAD, DEFAULT_MAX_IN_FLIGHT, DEFAULT_REORDER_DELAY_MS, Direction, MAX_DELAY_MS,
    MAX_IN_FLIGHT_LIMIT,
};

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

/// Validated Gilbert-Elliott parameters (see the [`crate::link`] module docs for the maths).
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
