//! The in-process radio between the UAVs and the CP: one seeded [`msg::link::Link`] per UAV
//! (the config's link model, the same one the sitl radio uses), on the timeline of a decision
//! step. Every lab run that talks to the CP (HMAAC and MAAC training, HMAAC evaluation) moves
//! its messages through this one type, so loss, latency, bursts and shadow zones mean the same
//! thing everywhere.
//!
//! Decision step `t` (simulated time `t * period`, `t` counted over the whole run):
//!
//! - the UAVs send up at `t` ([`Radio::send_up`]);
//! - the CP reads what arrived by `t + 0.4 period` ([`Radio::cp_receive`]) and answers at that
//!   instant ([`Radio::send_down`]);
//! - the UAVs read what arrived by `t + 0.8 period` ([`Radio::uav_receive`]) and act.
//!
//! What crosses it is one of the traffic enums below, one per protocol (a team flies one):
//! [`HmaacTraffic`] (observations and gradients up, `a_c` and team maps down), [`MaacTraffic`]
//! (each UAV's action up, the team's actions down) and [`FrontierTraffic`] (the frontier
//! baseline's explored maps and cells).
//!
//! A message late for its step (latency, reordering) is read at a later step, as on a real
//! radio. With shadow zones on, a message whose line of sight between the UAV and the CP
//! crosses a building is lost ([`Radio::update_shadow`]).

use std::time::Duration;

use msg::link::{Link, LinkConfig, Occlusion};
use world::World;

/// Where in a decision period the CP reads and answers.
pub const CP_FRACTION: f64 = 0.4;
/// Where in a decision period the UAVs read.
pub const UAV_FRACTION: f64 = 0.8;

/// HMAAC's messages over the radio, in training and in frozen flight alike.
#[derive(Debug, Clone)]
pub enum HmaacTraffic {
    /// UAV -> CP at step `key`: the observation `o_t`, and in training the coordination
    /// gradient `g_i` computed at an earlier step, keyed by that step.
    Up {
        /// `(episode, step)`.
        key: policy::StepKey,
        /// `o_t`.
        obs: Vec<f32>,
        /// `(key of the step it belongs to, g_i)`, training only.
        grad: Option<(policy::StepKey, Vec<f32>)>,
    },
    /// CP -> UAV: `a_c` of step `key`, with the CP's team map (`share_team_map`), shared by the
    /// copies to every UAV.
    Down {
        /// `(episode, step)`.
        key: policy::StepKey,
        /// `a_c,i`.
        coord: Vec<f32>,
        /// The team map's blocks.
        map: Option<std::sync::Arc<Vec<msg::team_map::TeamMapBlock>>>,
    },
}

/// MAAC's messages over the radio (training; a frozen MAAC actor flies alone).
#[derive(Debug, Clone)]
pub enum MaacTraffic {
    /// UAV -> CP: the sender's action of `step`.
    Action {
        /// Episode.
        episode: u64,
        /// Step.
        step: u32,
        /// The action `a_i`.
        action: Vec<f32>,
    },
    /// CP -> UAV: the team's actions of `step` (`[N x A]`) and which arrived.
    Peers {
        /// Episode.
        episode: u64,
        /// Step.
        step: u32,
        /// Every UAV's action, row-major.
        actions: Vec<f32>,
        /// Whose action reached the CP.
        valid: Vec<bool>,
    },
}

/// The frontier baseline's messages over the radio: explored maps as bit rows.
#[derive(Debug, Clone)]
pub enum FrontierTraffic {
    /// UAV -> CP: its explored map and its cell.
    Up {
        /// Episode.
        episode: u64,
        /// The UAV's explored map (one bit per cell, row-major).
        map: Vec<u64>,
        /// Where the UAV is.
        cell: task::Cell,
    },
    /// CP -> UAV: the union of the maps and every UAV's last reported cell.
    Down {
        /// Episode.
        episode: u64,
        /// The team's explored map.
        map: Vec<u64>,
        /// Each UAV's last reported cell.
        cells: Vec<Option<task::Cell>>,
    },
}

/// Uplink counts of a [`Radio`] so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UplinkCounts {
    /// Messages sent up.
    pub sent: u64,
    /// Distinct messages delivered to the CP.
    pub delivered: u64,
}

impl UplinkCounts {
    /// Delivered / sent since `earlier` (0 when nothing was sent).
    pub fn ratio_since(&self, earlier: &UplinkCounts) -> f64 {
        let sent = self.sent - earlier.sent;
        if sent == 0 {
            0.0
        } else {
            (self.delivered - earlier.delivered) as f64 / sent as f64
        }
    }
}

/// One link per UAV carrying messages `M` both ways.
#[derive(Debug)]
pub struct Radio<M> {
    links: Vec<Link<M>>,
    period: Duration,
    shadow: bool,
    blocked: Vec<bool>,
    inbox: Vec<M>,
}

impl<M: Clone> Radio<M> {
    /// `n` links seeded from `seed` (link `i` belongs to UAV `i`); `shadow` turns the shadow
    /// zones on.
    pub fn new(config: &LinkConfig, seed: u64, n: usize, period: Duration, shadow: bool) -> Self {
        Self {
            links: (0..n).map(|i| Link::new(config, seed, i as u32)).collect(),
            period,
            shadow,
            blocked: vec![false; n],
            inbox: Vec::new(),
        }
    }

    /// Recomputes which UAVs are in a shadow zone (call once per step, before sending).
    pub fn update_shadow(&mut self, world: &World) {
        let cp = world.cp_ne_m();
        for (b, v) in self.blocked.iter_mut().zip(world.vehicles()) {
            *b = self.shadow && world.occlusion().is_blocked(v.position_ne_m, cp);
        }
    }

    /// Whether UAV `i` was in a shadow zone at the last [`Self::update_shadow`].
    pub fn is_blocked(&self, i: usize) -> bool {
        self.blocked[i]
    }

    fn at(&self, step: u64, fraction: f64) -> Duration {
        self.period.mul_f64(step as f64 + fraction)
    }

    /// UAV `i` sends `m` to the CP at the start of `step`.
    pub fn send_up(&mut self, step: u64, i: usize, m: M) {
        let now = self.at(step, 0.0);
        let blocked = self.blocked[i];
        self.links[i].up_mut().send(now, m, blocked);
    }

    /// The CP reads every uplink message due by `t + 0.4 period`: `f(uav, message)`.
    pub fn cp_receive(&mut self, step: u64, mut f: impl FnMut(usize, M)) {
        let now = self.at(step, CP_FRACTION);
        for (i, link) in self.links.iter_mut().enumerate() {
            self.inbox.clear();
            link.up_mut().drain_due(now, &mut self.inbox);
            for m in self.inbox.drain(..) {
                f(i, m);
            }
        }
    }

    /// The CP sends `m` to UAV `i` at `t + 0.4 period`.
    pub fn send_down(&mut self, step: u64, i: usize, m: M) {
        let now = self.at(step, CP_FRACTION);
        let blocked = self.blocked[i];
        self.links[i].down_mut().send(now, m, blocked);
    }

    /// Every UAV reads the downlink messages due by `t + 0.8 period`: `f(uav, message)`.
    pub fn uav_receive(&mut self, step: u64, mut f: impl FnMut(usize, M)) {
        let now = self.at(step, UAV_FRACTION);
        for (i, link) in self.links.iter_mut().enumerate() {
            self.inbox.clear();
            link.down_mut().drain_due(now, &mut self.inbox);
            for m in self.inbox.drain(..) {
                f(i, m);
            }
        }
    }

    /// Uplink totals over every UAV so far.
    pub fn uplink(&self) -> UplinkCounts {
        self.links.iter().fold(UplinkCounts::default(), |c, l| {
            let s = l.up().stats();
            UplinkCounts {
                sent: c.sent + s.sent,
                delivered: c.delivered + s.delivered_unique,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lossless_radio_delivers_each_direction_within_its_step() {
        let config = LinkConfig::lossless();
        let mut r: Radio<u32> = Radio::new(&config, 1, 2, Duration::from_secs(1), false);
        r.send_up(0, 0, 10);
        r.send_up(0, 1, 11);
        let mut got = Vec::new();
        r.cp_receive(0, |i, m| got.push((i, m)));
        assert_eq!(got, vec![(0, 10), (1, 11)]);
        r.send_down(0, 1, 21);
        let mut down = Vec::new();
        r.uav_receive(0, |i, m| down.push((i, m)));
        assert_eq!(down, vec![(1, 21)]);
        assert_eq!(
            r.uplink(),
            UplinkCounts {
                sent: 2,
                delivered: 2
            }
        );
    }

    #[test]
    fn the_delivery_ratio_follows_the_loss_probability() {
        let config = LinkConfig::bernoulli(0.3);
        let mut r: Radio<u32> = Radio::new(&config, 7, 3, Duration::from_secs(1), false);
        for step in 0..2000 {
            for i in 0..3 {
                r.send_up(step, i, 0);
            }
            r.cp_receive(step, |_, _| {});
        }
        let ratio = r.uplink().ratio_since(&UplinkCounts::default());
        assert!((ratio - 0.7).abs() < 0.03, "{ratio}");
    }
}
