//! The results of one search episode flown in sitl, for `sitl --results FILE` (and `lab swarm`,
//! which reads them back with the same types).
//!
//! [`EpisodeRecorder`] is fed every world step by [`crate::sim::Sim`] (pure, no I/O): the team
//! metrics of the task ([`task::EpisodeMetrics`]), every vehicle's true position at the start of
//! the episode and after every step, and the radio counters over the episode (the counters at
//! its end minus those at its start). At the horizon it yields [`EpisodeResults`], which
//! [`write_atomic`] stores as one JSON object (temp file + rename, so a reader never sees half
//! a file).
//!
//! The JSON object (`format` = [`FORMAT`], `version` = [`VERSION`]):
//!
//! | key | meaning |
//! |---|---|
//! | `vehicles`, `layout_seed`, `noise_seed`, `episode` | what was flown (`layout_seed` as `test:K`) |
//! | `horizon_steps`, `steps`, `decision_period_s` | the task horizon and the steps scored |
//! | `started_s`, `ended_s` | simulated time of the episode's first and last step, s |
//! | `area_cells`, `explored_cells` | cells of the area, cells the team explored |
//! | `victims_total`, `victims_found` | victims placed, victims the team found |
//! | `collisions_uav`, `collisions_obstacle` | UAV-UAV collisions (pairs), UAV-obstacle collisions |
//! | `detections`, `false_alarms`, `mean_reward_per_uav` | detector reports, false ones, reward |
//! | `explored_per_step` | team explored cells after each step |
//! | `radio` | `null` without the radio; else `delivered_ratio` (datagrams delivered / sent, both directions, all vehicles; `null` if none was sent) and `links` (per vehicle and direction: sent, delivered, dropped, shadowed, overflow) |
//! | `victims` | every victim: `north_m`, `east_m`, `found` |
//! | `trajectories` | per vehicle, `[north_m, east_m, altitude_m]` at the episode start and after every step |
//! | `motion` | per vehicle, `{heading_rad, velocity_ne_m_s}` at the same instants (at the start: the world's start state, heading 0 at rest); what the world was given besides the position, so the step can be replayed (`World::set_vehicle_pose`); empty in files written before it |

use std::path::Path;

use msg::link::ChannelStats;
use serde::{Deserialize, Serialize};
use task::EpisodeMetrics;
use task::metrics::{StepMetrics, UavStep};

/// `format` of the results file.
pub const FORMAT: &str = "hmaac-sitl-episode";
/// `version` of the results file.
pub const VERSION: u32 = 1;

/// Radio counters of one direction of one vehicle's link over the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DirectionCount {
    /// Datagrams that entered the radio.
    pub sent: u64,
    /// Datagrams handed out at least once.
    pub delivered: u64,
    /// Datagrams lost (random, burst, shadow zone, queue overflow).
    pub dropped: u64,
    /// Of those, lost in a shadow zone.
    pub shadowed: u64,
    /// Of those, lost because the radio's in-flight queue was full (`max_in_flight`; absent in
    /// files written before the cap: 0).
    #[serde(default)]
    pub overflow: u64,
}

impl DirectionCount {
    fn of(s: &ChannelStats) -> Self {
        Self {
            sent: s.sent,
            delivered: s.delivered_unique,
            dropped: s.dropped,
            shadowed: s.shadowed,
            overflow: s.dropped_overflow,
        }
    }

    fn minus(self, earlier: Self) -> Self {
        Self {
            sent: self.sent.saturating_sub(earlier.sent),
            delivered: self.delivered.saturating_sub(earlier.delivered),
            dropped: self.dropped.saturating_sub(earlier.dropped),
            shadowed: self.shadowed.saturating_sub(earlier.shadowed),
            overflow: self.overflow.saturating_sub(earlier.overflow),
        }
    }
}

/// One vehicle's link over the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LinkCount {
    /// Vehicle index.
    pub vehicle: usize,
    /// UAV -> CP.
    pub up: DirectionCount,
    /// CP -> UAV.
    pub down: DirectionCount,
}

/// The radio over the episode.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RadioResults {
    /// Delivered / sent over both directions of every link; `None` when nothing was sent.
    pub delivered_ratio: Option<f64>,
    /// Per vehicle.
    pub links: Vec<LinkCount>,
}

impl RadioResults {
    /// The totals of `links`.
    pub fn of(links: Vec<LinkCount>) -> Self {
        let (sent, delivered) = links.iter().fold((0u64, 0u64), |(s, d), l| {
            (
                s + l.up.sent + l.down.sent,
                d + l.up.delivered + l.down.delivered,
            )
        });
        Self {
            delivered_ratio: (sent > 0).then(|| delivered as f64 / sent as f64),
            links,
        }
    }
}

/// A victim and whether the team found it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VictimResult {
    /// North of its cell centre, m.
    pub north_m: f64,
    /// East of its cell centre, m.
    pub east_m: f64,
    /// Found by the team in this episode.
    pub found: bool,
}

/// A vehicle's heading and horizontal velocity at one instant of [`EpisodeResults::motion`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Motion {
    /// Heading, rad from north, clockwise positive (the pose the world scored).
    pub heading_rad: f64,
    /// Horizontal velocity, `[v_north_m_s, v_east_m_s]`.
    pub velocity_ne_m_s: [f64; 2],
}

/// What one episode did; the JSON object of the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResults {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// Vehicles.
    pub vehicles: usize,
    /// The layout, `test:K` or `train:K`.
    pub layout_seed: String,
    /// The detector's noise seed.
    pub noise_seed: u64,
    /// Episode counter of the sitl process (0: the first).
    pub episode: u32,
    /// The task horizon.
    pub horizon_steps: u32,
    /// Steps scored.
    pub steps: u32,
    /// Decision period, s.
    pub decision_period_s: f64,
    /// Simulated time of the first step, s.
    pub started_s: f64,
    /// Simulated time of the last step, s.
    pub ended_s: f64,
    /// Cells of the area.
    pub area_cells: u32,
    /// Cells the team explored.
    pub explored_cells: u32,
    /// Victims placed.
    pub victims_total: u32,
    /// Victims found.
    pub victims_found: u32,
    /// UAV-UAV collisions (pairs).
    pub collisions_uav: u64,
    /// UAV-obstacle collisions.
    pub collisions_obstacle: u64,
    /// Detector reports.
    pub detections: u64,
    /// False alarms.
    pub false_alarms: u64,
    /// Mean episode reward per UAV.
    pub mean_reward_per_uav: f64,
    /// Team explored cells after each step.
    pub explored_per_step: Vec<u32>,
    /// The radio, if it was on.
    pub radio: Option<RadioResults>,
    /// Every victim.
    pub victims: Vec<VictimResult>,
    /// Per vehicle, `[north_m, east_m, altitude_m]` at the start and after every step.
    pub trajectories: Vec<Vec<[f64; 3]>>,
    /// Per vehicle, heading and horizontal velocity at the same instants as `trajectories`
    /// (empty when read from a file written before this field).
    #[serde(default)]
    pub motion: Vec<Vec<Motion>>,
    /// How sitl kept up with the wall clock from its start to this episode's end (`None`
    /// from a simulation run without the real-time runtime, or a file written before this
    /// field).
    #[serde(default)]
    pub pacing: Option<crate::pacing::PacingResults>,
}

/// Where an episode's results come from, fixed when it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeInfo {
    /// The layout.
    pub layout_seed: String,
    /// Detector noise seed.
    pub noise_seed: u64,
    /// Episode counter.
    pub episode: u32,
    /// Horizon.
    pub horizon_steps: u32,
    /// Decision period, s.
    pub decision_period_s: f64,
    /// Cells of the area.
    pub area_cells: u32,
}

/// Records one episode; see the module docs.
#[derive(Debug, Clone)]
pub struct EpisodeRecorder {
    info: EpisodeInfo,
    metrics: EpisodeMetrics,
    trajectories: Vec<Vec<[f64; 3]>>,
    motion: Vec<Vec<Motion>>,
    radio_start: Option<Vec<LinkCount>>,
    started_s: Option<f64>,
}

impl EpisodeRecorder {
    /// Starts recording at the poses `start` (`[north, east, altitude]` per vehicle) with the
    /// radio counters so far (`None` without a radio).
    pub fn start(info: EpisodeInfo, start: &[[f64; 3]], radio: Option<Vec<LinkCount>>) -> Self {
        let horizon = info.horizon_steps;
        Self {
            metrics: EpisodeMetrics::new(start.len(), horizon),
            trajectories: start
                .iter()
                .map(|p| {
                    let mut t = Vec::with_capacity(horizon as usize + 1);
                    t.push(*p);
                    t
                })
                .collect(),
            motion: start
                .iter()
                .map(|_| {
                    let mut m = Vec::with_capacity(horizon as usize + 1);
                    m.push(Motion::default());
                    m
                })
                .collect(),
            info,
            radio_start: radio,
            started_s: None,
        }
    }

    /// One scored step at simulated time `now_s`, with the poses at its end (positions and
    /// `motion`, per vehicle).
    pub fn record(
        &mut self,
        now_s: f64,
        team: &StepMetrics,
        uavs: &[UavStep],
        poses: &[[f64; 3]],
        motion: &[Motion],
    ) {
        self.started_s.get_or_insert(now_s);
        self.metrics.record_step(team, uavs);
        for (t, p) in self.trajectories.iter_mut().zip(poses) {
            t.push(*p);
        }
        for (t, m) in self.motion.iter_mut().zip(motion) {
            t.push(*m);
        }
    }

    /// The results at the episode's end: `radio` holds the counters now, `victims` every
    /// victim.
    pub fn finish(
        self,
        now_s: f64,
        radio: Option<Vec<LinkCount>>,
        victims: Vec<VictimResult>,
    ) -> EpisodeResults {
        let radio = match (radio, self.radio_start) {
            (Some(now), Some(start)) => Some(RadioResults::of(
                now.into_iter()
                    .zip(start)
                    .map(|(n, s)| LinkCount {
                        vehicle: n.vehicle,
                        up: n.up.minus(s.up),
                        down: n.down.minus(s.down),
                    })
                    .collect(),
            )),
            (Some(now), None) => Some(RadioResults::of(now)),
            (None, _) => None,
        };
        let m = &self.metrics;
        EpisodeResults {
            format: FORMAT.to_owned(),
            version: VERSION,
            vehicles: self.trajectories.len(),
            layout_seed: self.info.layout_seed,
            noise_seed: self.info.noise_seed,
            episode: self.info.episode,
            horizon_steps: self.info.horizon_steps,
            steps: m.steps,
            decision_period_s: self.info.decision_period_s,
            started_s: self.started_s.unwrap_or(now_s),
            ended_s: now_s,
            area_cells: self.info.area_cells,
            explored_cells: m.cells_explored,
            victims_total: victims.len() as u32,
            victims_found: m.victims_found,
            collisions_uav: m.collisions_uav,
            collisions_obstacle: m.collisions_obstacle,
            detections: m.detections,
            false_alarms: m.false_alarms,
            mean_reward_per_uav: m.mean_reward_per_uav(),
            explored_per_step: m.explored_per_step.clone(),
            radio,
            victims,
            trajectories: self.trajectories,
            motion: self.motion,
            pacing: None,
        }
    }
}

/// The counters of one link, for [`EpisodeRecorder`].
pub fn link_count(vehicle: usize, up: &ChannelStats, down: &ChannelStats) -> LinkCount {
    LinkCount {
        vehicle,
        up: DirectionCount::of(up),
        down: DirectionCount::of(down),
    }
}

/// Writes `results` to `path` as pretty JSON, atomically (a temp file beside it, then rename).
pub fn write_atomic(path: &Path, results: &EpisodeResults) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(results).map_err(std::io::Error::other)?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> EpisodeInfo {
        EpisodeInfo {
            layout_seed: "test:0".into(),
            noise_seed: 1,
            episode: 0,
            horizon_steps: 2,
            decision_period_s: 1.0,
            area_cells: 400,
        }
    }

    fn count(sent: u64, delivered: u64) -> DirectionCount {
        DirectionCount {
            sent,
            delivered,
            dropped: sent - delivered,
            shadowed: 0,
            overflow: 0,
        }
    }

    #[test]
    fn records_steps_poses_and_the_radio_over_the_episode_only() {
        let before = vec![LinkCount {
            vehicle: 0,
            up: count(10, 10),
            down: count(10, 0),
        }];
        let mut r = EpisodeRecorder::start(info(), &[[0.0, 0.0, 0.0]], Some(before));
        let team = StepMetrics {
            step: 1,
            cells_new: 1,
            cells_explored: 1,
            collisions_obstacle: 1,
            ..StepMetrics::default()
        };
        let uav = UavStep {
            cells_new: 1,
            collisions_obstacle: 1,
            ..UavStep::default()
        };
        let m = Motion {
            heading_rad: 0.5,
            velocity_ne_m_s: [1.0, 1.0],
        };
        r.record(1.0, &team, &[uav], &[[1.0, 2.0, 10.0]], &[m]);
        r.record(
            2.0,
            &StepMetrics {
                step: 2,
                cells_explored: 1,
                ..StepMetrics::default()
            },
            &[UavStep::default()],
            &[[2.0, 3.0, 10.0]],
            &[m],
        );
        let after = vec![LinkCount {
            vehicle: 0,
            up: count(20, 17),
            down: count(20, 3),
        }];
        let victim = VictimResult {
            north_m: 1.0,
            east_m: 1.0,
            found: false,
        };
        let res = r.finish(2.0, Some(after), vec![victim]);
        assert_eq!(res.steps, 2);
        assert_eq!(res.explored_cells, 1);
        assert_eq!(res.collisions_obstacle, 1);
        assert_eq!(res.started_s, 1.0);
        assert_eq!(res.trajectories[0].len(), 3);
        assert_eq!(res.motion[0], vec![Motion::default(), m, m]);
        let radio = res.radio.as_ref().unwrap();
        // 10 up, 10 down sent in the episode; 7 + 3 delivered
        assert_eq!(radio.links[0].up, count(10, 7));
        assert_eq!(radio.delivered_ratio, Some(0.5));
        let text = serde_json::to_string(&res).unwrap();
        let back: EpisodeResults = serde_json::from_str(&text).unwrap();
        assert_eq!(back, res);
        // a file without `motion` (written before it) still reads
        let mut value: serde_json::Value = serde_json::from_str(&text).unwrap();
        value.as_object_mut().unwrap().remove("motion");
        let old: EpisodeResults = serde_json::from_value(value).unwrap();
        assert!(old.motion.is_empty());
    }

    #[test]
    fn nothing_sent_has_no_ratio() {
        assert_eq!(RadioResults::of(Vec::new()).delivered_ratio, None);
    }
}
