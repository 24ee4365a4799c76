//! What a step and an episode achieved: [`UavStep`] (one UAV, one step; the content of an
//! `HMAAC_STEP_RESULT`), [`StepMetrics`] (the team, one step), [`LinkCounts`] (radio traffic of
//! one UAV) and [`EpisodeMetrics`] (the totals and the explored-cells curve of the paper's Fig. 5).
//!
//! Conventions: an inter-agent collision is counted once per *pair* in the team metrics (the
//! paper's Fig. 7 counts), while each of the two UAVs gets it in its own [`UavStep`] and pays
//! for it. Detections are detector reports, false alarms included; victims found are true
//! victims reported for the first time by the team.

use std::ops::{Add, AddAssign};

use msg::ids::{Target, VehicleId};
use msg::sitl_to_onboard::StepResult;

use crate::grid::Cell;
use crate::reward::{RewardCounts, RewardTerms};
use crate::sensor::MAX_WIRE_CELL;

/// One UAV's decision step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UavStep {
    /// Area cell under the footprint's centre (possibly outside the area).
    pub cell: Cell,
    /// Cells of its footprint the team explored first.
    pub cells_new: u32,
    /// Detector reports in its footprint, false alarms included.
    pub detections: u32,
    /// Reports where no victim was.
    pub false_alarms: u32,
    /// True victims it found first for the team.
    pub victims_new: u32,
    /// Other UAVs within the collision radius.
    pub collisions_uav: u32,
    /// Obstacle or building cells entered (0 or 1 per step).
    pub collisions_obstacle: u32,
    /// Its reward terms.
    pub terms: RewardTerms,
}

/// Addressing of a step result message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepResultHeader {
    /// The UAV's companion computer.
    pub target: Target,
    /// The step that just ended.
    pub step: u32,
    /// Episode counter.
    pub episode: u32,
    /// The vehicle.
    pub vehicle: VehicleId,
}

impl UavStep {
    /// All its collisions.
    pub fn collisions(&self) -> u32 {
        self.collisions_uav + self.collisions_obstacle
    }

    /// Its total reward.
    pub fn reward(&self) -> f32 {
        self.terms.total()
    }

    /// The counts its reward was computed from.
    pub fn reward_counts(&self) -> RewardCounts {
        RewardCounts {
            cells_new: self.cells_new,
            victims_new: self.victims_new,
            collisions: self.collisions(),
        }
    }

    /// The `HMAAC_STEP_RESULT` form. Counts saturate at the wire's widths (u16 cells, u8
    /// detections and collisions) and the cell is clamped to `-1000..=1000`.
    pub fn to_step_result(&self, header: StepResultHeader, done: bool) -> StepResult {
        let cell = |x: i32| x.clamp(-MAX_WIRE_CELL, MAX_WIRE_CELL) as i16;
        let byte = |x: u32| x.min(u32::from(u8::MAX)) as u8;
        StepResult {
            target: header.target,
            step: header.step,
            episode: header.episode,
            vehicle: header.vehicle,
            reward: self.reward(),
            terms: self.terms,
            cell: (cell(self.cell.row), cell(self.cell.col)),
            cells_new: self.cells_new.min(u32::from(u16::MAX)) as u16,
            victims_detected: byte(self.detections),
            victims_new: byte(self.victims_new),
            collisions_uav: byte(self.collisions_uav),
            collisions_obstacle: byte(self.collisions_obstacle),
            done,
        }
    }
}

/// The team's decision step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepMetrics {
    /// Steps done in the episode, this one included (1 after the first step).
    pub step: u32,
    /// Cells the team explored for the first time in this step.
    pub cells_new: u32,
    /// Cells the team has explored so far.
    pub cells_explored: u32,
    /// Victims found for the first time in this step.
    pub victims_new: u32,
    /// Victims found so far.
    pub victims_found: u32,
    /// Detector reports, false alarms included.
    pub detections: u32,
    /// False alarms.
    pub false_alarms: u32,
    /// UAV pairs within the collision radius.
    pub collisions_uav: u32,
    /// UAVs that entered an obstacle or building cell.
    pub collisions_obstacle: u32,
    /// Sum of the UAVs' rewards.
    pub reward: f64,
}

/// Radio traffic of one UAV (both directions through its link), filled by whoever runs the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkCounts {
    /// Messages delivered.
    pub delivered: u64,
    /// Messages dropped (random, burst or shadow zone).
    pub dropped: u64,
    /// Bytes the UAV sent (MAVLink frames, headers included).
    pub bytes_sent: u64,
}

impl LinkCounts {
    /// `delivered / (delivered + dropped)`, 1 when nothing was sent.
    pub fn delivery_ratio(&self) -> f64 {
        let sent = self.delivered + self.dropped;
        if sent == 0 {
            1.0
        } else {
            self.delivered as f64 / sent as f64
        }
    }
}

impl Add for LinkCounts {
    type Output = LinkCounts;

    fn add(self, other: LinkCounts) -> LinkCounts {
        LinkCounts {
            delivered: self.delivered + other.delivered,
            dropped: self.dropped + other.dropped,
            bytes_sent: self.bytes_sent + other.bytes_sent,
        }
    }
}

impl AddAssign for LinkCounts {
    fn add_assign(&mut self, other: LinkCounts) {
        *self = *self + other;
    }
}

/// One UAV's episode totals.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UavEpisodeMetrics {
    /// Sum of its rewards.
    pub reward: f64,
    /// Cells it explored first for the team.
    pub cells_new: u64,
    /// True victims it found first.
    pub victims_new: u64,
    /// Detector reports.
    pub detections: u64,
    /// False alarms.
    pub false_alarms: u64,
    /// Its UAV-UAV contacts.
    pub collisions_uav: u64,
    /// Its obstacle hits.
    pub collisions_obstacle: u64,
    /// Its radio traffic.
    pub link: LinkCounts,
}

/// Episode totals, per team and per UAV, and the explored-cells curve.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeMetrics {
    /// Steps recorded.
    pub steps: u32,
    /// Team explored cells after each step (`explored_per_step[t]` after step `t + 1`).
    pub explored_per_step: Vec<u32>,
    /// Team explored cells at the end.
    pub cells_explored: u32,
    /// Victims found by the team.
    pub victims_found: u32,
    /// Detector reports.
    pub detections: u64,
    /// False alarms.
    pub false_alarms: u64,
    /// Inter-agent collisions (pairs).
    pub collisions_uav: u64,
    /// UAV-obstacle collisions.
    pub collisions_obstacle: u64,
    /// Per UAV.
    pub uavs: Vec<UavEpisodeMetrics>,
}

impl EpisodeMetrics {
    /// Empty metrics for `vehicles` UAVs, with room for `horizon` steps (recording within the
    /// horizon never allocates).
    pub fn new(vehicles: usize, horizon: u32) -> Self {
        Self {
            explored_per_step: Vec::with_capacity(horizon as usize),
            uavs: vec![UavEpisodeMetrics::default(); vehicles],
            ..Self::default()
        }
    }

    /// Forgets everything, keeping the buffers (a new episode).
    pub fn reset(&mut self) {
        // Destructured so a new field cannot be forgotten here.
        let Self {
            steps,
            explored_per_step,
            cells_explored,
            victims_found,
            detections,
            false_alarms,
            collisions_uav,
            collisions_obstacle,
            uavs,
        } = self;
        *steps = 0;
        explored_per_step.clear();
        *cells_explored = 0;
        *victims_found = 0;
        *detections = 0;
        *false_alarms = 0;
        *collisions_uav = 0;
        *collisions_obstacle = 0;
        uavs.fill(UavEpisodeMetrics::default());
    }

    /// Adds one step; `uavs` beyond the UAVs these metrics were made for are ignored.
    pub fn record_step(&mut self, team: &StepMetrics, uavs: &[UavStep]) {
        self.steps += 1;
        self.explored_per_step.push(team.cells_explored);
        self.cells_explored = team.cells_explored;
        self.victims_found = team.victims_found;
        self.detections += u64::from(team.detections);
        self.false_alarms += u64::from(team.false_alarms);
        self.collisions_uav += u64::from(team.collisions_uav);
        self.collisions_obstacle += u64::from(team.collisions_obstacle);
        for (total, step) in self.uavs.iter_mut().zip(uavs) {
            total.reward += f64::from(step.reward());
            total.cells_new += u64::from(step.cells_new);
            total.victims_new += u64::from(step.victims_new);
            total.detections += u64::from(step.detections);
            total.false_alarms += u64::from(step.false_alarms);
            total.collisions_uav += u64::from(step.collisions_uav);
            total.collisions_obstacle += u64::from(step.collisions_obstacle);
        }
    }

    /// Adds radio traffic of UAV `uav`; `false` if there is no such UAV.
    pub fn record_link(&mut self, uav: usize, counts: LinkCounts) -> bool {
        match self.uavs.get_mut(uav) {
            Some(total) => {
                total.link += counts;
                true
            }
            None => false,
        }
    }

    /// Mean over UAVs of the episode reward (the paper's Fig. 4 quantity); 0 with no UAVs.
    pub fn mean_reward_per_uav(&self) -> f64 {
        if self.uavs.is_empty() {
            0.0
        } else {
            self.uavs.iter().map(|u| u.reward).sum::<f64>() / self.uavs.len() as f64
        }
    }

    /// Bytes UAV `uav` sent per recorded step; `None` if there is no such UAV or no step.
    pub fn bytes_per_step(&self, uav: usize) -> Option<f64> {
        let u = self.uavs.get(uav)?;
        (self.steps > 0).then(|| u.link.bytes_sent as f64 / f64::from(self.steps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward::{RewardWeights, reward};

    fn uav_step(cells_new: u32, victims_new: u32, uav: u32, obstacle: u32) -> UavStep {
        let mut s = UavStep {
            cell: Cell::new(3, 4),
            cells_new,
            victims_new,
            detections: victims_new,
            collisions_uav: uav,
            collisions_obstacle: obstacle,
            ..UavStep::default()
        };
        s.terms = reward(&RewardWeights::PAPER, &s.reward_counts());
        s
    }

    #[test]
    fn step_result_carries_the_counts_and_saturates() {
        let vehicle = VehicleId::new(4).unwrap();
        let header = StepResultHeader {
            target: Target::onboard(vehicle),
            step: 7,
            episode: 1,
            vehicle,
        };
        let s = uav_step(1, 0, 1, 0);
        let r = s.to_step_result(header, true);
        assert_eq!(r.reward, -99.0);
        assert_eq!(r.terms, s.terms);
        assert_eq!(r.cell, (3, 4));
        assert_eq!(
            (r.cells_new, r.collisions_uav, r.collisions_obstacle),
            (1, 1, 0)
        );
        assert!(r.done);
        let big = UavStep {
            cell: Cell::new(-5000, 7),
            cells_new: 70_000,
            collisions_uav: 300,
            ..UavStep::default()
        };
        let r = big.to_step_result(header, false);
        assert_eq!(r.cell, (-1000, 7));
        assert_eq!((r.cells_new, r.collisions_uav), (u16::MAX, u8::MAX));
        // It encodes: msg accepts what we produce.
        let data = msg::dialect::hmaac::HMAAC_STEP_RESULT_DATA::try_from(&r).unwrap();
        assert_eq!(StepResult::try_from(&data).unwrap(), r);
    }

    #[test]
    fn episode_totals_add_up() {
        let mut m = EpisodeMetrics::new(2, 200);
        let team = StepMetrics {
            step: 1,
            cells_new: 2,
            cells_explored: 2,
            victims_new: 1,
            victims_found: 1,
            detections: 1,
            collisions_uav: 1,
            ..StepMetrics::default()
        };
        m.record_step(&team, &[uav_step(1, 1, 1, 0), uav_step(1, 0, 1, 0)]);
        let team2 = StepMetrics {
            step: 2,
            cells_explored: 2,
            victims_found: 1,
            collisions_obstacle: 1,
            ..StepMetrics::default()
        };
        m.record_step(&team2, &[uav_step(0, 0, 0, 1), uav_step(0, 0, 0, 0)]);
        assert_eq!(m.steps, 2);
        assert_eq!(m.explored_per_step, vec![2, 2]);
        assert_eq!((m.collisions_uav, m.collisions_obstacle), (1, 1));
        assert_eq!(m.uavs[0].reward, 1.0 + 5.0 - 100.0 - 100.0);
        assert_eq!(m.uavs[1].reward, -99.0);
        assert_eq!(m.mean_reward_per_uav(), (-194.0 - 99.0) / 2.0);
        assert!(m.record_link(
            1,
            LinkCounts {
                delivered: 3,
                dropped: 1,
                bytes_sent: 400
            }
        ));
        assert!(!m.record_link(2, LinkCounts::default()));
        assert_eq!(m.uavs[1].link.delivery_ratio(), 0.75);
        assert_eq!(m.bytes_per_step(1), Some(200.0));
        assert_eq!(LinkCounts::default().delivery_ratio(), 1.0);
        let capacity = m.explored_per_step.capacity();
        m.reset();
        assert_eq!(m.steps, 0);
        assert_eq!(m.uavs.len(), 2);
        assert_eq!(m.uavs[1], UavEpisodeMetrics::default());
        assert!(m.explored_per_step.is_empty());
        assert_eq!(m.explored_per_step.capacity(), capacity);
    }
}
