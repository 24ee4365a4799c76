//! Greedy frontier exploration over a map shared through the lossy link: the classical
//! "go to the nearest unexplored cell" baseline, given the same radio as HMAAC.
//!
//! # The link
//!
//! Every step each UAV sends its own explored map and its cell up its [`Radio`] link (the run's
//! loss, latency and shadow zones, as HMAAC's observations); the CP keeps the union of every map
//! that reached it and each UAV's last reported cell, and sends both down to every UAV. A UAV's
//! *known map* is its own explored map merged with every union it has received this episode;
//! a lost message just leaves it staler.
//!
//! # The policy
//!
//! Each UAV runs a 4-connected breadth-first search from its cell over the cells it does not
//! know to be blocked ([`KnownObstacles`], from its own sensing) and that are not the last
//! known cell of another UAV (from the CP) or a cell where its own sensor sees a vehicle now.
//! Among the unexplored cells of its known map reached within two cells of the nearest one, it
//! heads for the one furthest (Chebyshev) from the other UAVs' last known cells, which spreads a
//! team that starts bunched at the CP; it flies there along the BFS path ([`steer`]). With no
//! reachable unexplored cell it hovers. The search's neighbour order is rotated by the UAV's
//! index, so UAVs in the same spot break ties differently.

use task::Cell;
use task::action::ACTION_DIM;
use world::World;

use super::nav::{KnownObstacles, bfs, path_to, steer};
use crate::radio::{FrontierTraffic, Radio, UplinkCounts};

/// A map as row-major bits.
type Bits = Vec<u64>;

fn bit(bits: &[u64], k: usize) -> bool {
    bits.get(k / 64).is_some_and(|w| w >> (k % 64) & 1 == 1)
}

fn set(bits: &mut [u64], k: usize) {
    if let Some(w) = bits.get_mut(k / 64) {
        *w |= 1 << (k % 64);
    }
}

fn merge(into: &mut [u64], from: &[u64]) {
    for (a, b) in into.iter_mut().zip(from) {
        *a |= b;
    }
}

/// One UAV's knowledge.
#[derive(Debug, Clone)]
struct Explorer {
    known: Bits,
    others: Vec<Option<Cell>>,
    obstacles: Option<KnownObstacles>,
}

/// The frontier team (see the [module docs](self)).
#[derive(Debug)]
pub struct FrontierTeam {
    uavs: Vec<Explorer>,
    radio: Radio<FrontierTraffic>,
    cp_map: Bits,
    cp_cells: Vec<Option<Cell>>,
    episode: u64,
    global_step: u64,
}

impl FrontierTeam {
    /// A team of `agents` UAVs talking over `link` (seeded by `seed`, decision period
    /// `period`, shadow zones when `shadow`).
    pub fn new(
        agents: usize,
        link: &msg::link::LinkConfig,
        seed: u64,
        period: std::time::Duration,
        shadow: bool,
    ) -> Self {
        Self {
            uavs: vec![
                Explorer {
                    known: Vec::new(),
                    others: vec![None; agents],
                    obstacles: None,
                };
                agents
            ],
            radio: Radio::new(link, seed, agents, period, shadow),
            cp_map: Vec::new(),
            cp_cells: vec![None; agents],
            episode: 0,
            global_step: 0,
        }
    }

    /// How many cells UAV `i` knows to be explored (its own and what reached it).
    pub fn known_explored(&self, i: usize) -> u32 {
        self.uavs
            .get(i)
            .map_or(0, |u| u.known.iter().map(|w| w.count_ones()).sum())
    }

    fn exchange(&mut self, world: &World) {
        let spec = *world.spec();
        let (step, episode) = (self.global_step, self.episode);
        self.radio.update_shadow(world);
        for (i, u) in self.uavs.iter_mut().enumerate() {
            let (Some(own), Some(v)) = (world.own_map(i), world.vehicles().get(i)) else {
                continue;
            };
            let mut map = vec![0u64; u.known.len()];
            for c in spec.cells() {
                if own.is_explored(c)
                    && let Some(k) = spec.index(c)
                {
                    set(&mut map, k);
                }
            }
            merge(&mut u.known, &map);
            let cell = spec.cell_unbounded(v.position_ne_m);
            self.radio
                .send_up(step, i, FrontierTraffic::Up { episode, map, cell });
        }
        let (cp_map, cp_cells) = (&mut self.cp_map, &mut self.cp_cells);
        self.radio.cp_receive(step, |i, m| {
            if let FrontierTraffic::Up {
                episode: e,
                map,
                cell,
            } = m
                && e == episode
            {
                merge(cp_map, &map);
                if let Some(slot) = cp_cells.get_mut(i) {
                    *slot = Some(cell);
                }
            }
        });
        for i in 0..self.uavs.len() {
            let down = FrontierTraffic::Down {
                episode,
                map: self.cp_map.clone(),
                cells: self.cp_cells.clone(),
            };
            self.radio.send_down(step, i, down);
        }
        let uavs = &mut self.uavs;
        self.radio.uav_receive(step, |i, m| {
            if let FrontierTraffic::Down {
                episode: e,
                map,
                cells,
            } = m
                && e == episode
                && let Some(u) = uavs.get_mut(i)
            {
                merge(&mut u.known, &map);
                u.others = cells;
            }
        });
    }
}

impl crate::eval::TeamPolicy for FrontierTeam {
    fn name(&self) -> String {
        "frontier".to_owned()
    }

    fn agents(&self) -> usize {
        self.uavs.len()
    }

    fn begin_episode(&mut self, episode: u64, world: &World) {
        let spec = *world.spec();
        let words = spec.cell_count().div_ceil(64);
        self.episode = episode;
        self.cp_map = vec![0; words];
        self.cp_cells.fill(None);
        for u in &mut self.uavs {
            u.known = vec![0; words];
            u.others.fill(None);
            match &mut u.obstacles {
                Some(o) => o.clear(),
                None => u.obstacles = Some(KnownObstacles::new(&spec)),
            }
        }
    }

    fn act(&mut self, world: &World, actions: &mut [[f32; ACTION_DIM]]) {
        self.exchange(world);
        self.global_step += 1;
        let spec = *world.spec();
        for (i, (u, out)) in self.uavs.iter_mut().zip(actions.iter_mut()).enumerate() {
            *out = [0.0; ACTION_DIM];
            let (Some(obstacles), Some(v), Some(reading)) = (
                u.obstacles.as_mut(),
                world.vehicles().get(i),
                world.reading(i),
            ) else {
                continue;
            };
            obstacles.sense(world, i);
            let here = spec.cell_unbounded(v.position_ne_m);
            let mut occupied: Vec<Cell> = u
                .others
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .filter_map(|(_, c)| *c)
                .collect();
            let h = i32::from(reading.half());
            let center = reading.center();
            for dn in -h..=h {
                for de in -h..=h {
                    if reading.vehicle_at(dn, de) == Some(true) {
                        occupied.push(center.offset(dn, de));
                    }
                }
            }
            let (parent, order) = bfs(&spec, here, i, |c| {
                obstacles.is_blocked(c) || (c != here && occupied.contains(&c))
            });
            let unexplored = |c: Cell| spec.index(c).is_some_and(|k| !bit(&u.known, k));
            let mut nearest = None;
            let mut best: Option<(u32, Cell)> = None;
            for &(c, d) in &order {
                if !unexplored(c) {
                    continue;
                }
                let d0 = *nearest.get_or_insert(d);
                if d > d0 + 2 {
                    break;
                }
                let spread = occupied
                    .iter()
                    .map(|o| o.chebyshev(c))
                    .min()
                    .unwrap_or(u32::MAX);
                if best.is_none_or(|(s, _)| spread > s) {
                    best = Some((spread, c));
                }
            }
            if let Some((_, goal)) = best
                && let Some(path) = path_to(&spec, &parent, goal)
            {
                *out = steer(world, i, &path, obstacles);
            }
        }
    }

    fn uplink(&self) -> Option<UplinkCounts> {
        Some(self.radio.uplink())
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use msg::link::LinkConfig;

    use super::*;
    use crate::baselines::RandomWalkTeam;
    use crate::eval::{EvalSetup, TeamPolicy, evaluate};

    #[test]
    fn bits_merge_and_count() {
        let mut a = vec![0u64; 2];
        set(&mut a, 3);
        set(&mut a, 70);
        set(&mut a, 999); // outside: ignored
        let mut b = vec![0u64; 2];
        set(&mut b, 4);
        merge(&mut b, &a);
        assert!(bit(&b, 3) && bit(&b, 4) && bit(&b, 70) && !bit(&b, 5));
    }

    fn explored(policy: &mut dyn TeamPolicy, loss: f64) -> f64 {
        let config = crate::config::Config::embedded().unwrap();
        let setup = EvalSetup {
            agents: policy.agents(),
            loss,
            shadow: false,
            episodes: 2,
            seed: 3,
            horizon: Some(80),
            scenario: None,
            layouts: crate::eval::LayoutSet::Test,
        };
        evaluate(&config, &setup, policy, |_| {})
            .unwrap()
            .explored()
            .0
    }

    #[test]
    fn frontier_over_a_perfect_link_beats_the_random_walk() {
        let period = Duration::from_secs(1);
        let mut frontier = FrontierTeam::new(4, &LinkConfig::lossless(), 3, period, false);
        let f = explored(&mut frontier, 0.0);
        let r = explored(&mut RandomWalkTeam::new(4, 3), 0.0);
        assert!(f > r * 1.3, "frontier {f} vs random walk {r}");
        assert!(frontier.known_explored(0) > 0);
        // With every message lost the UAVs still explore (their own maps), just less well spread.
        let mut deaf = FrontierTeam::new(4, &LinkConfig::bernoulli(1.0), 3, period, false);
        let d = explored(&mut deaf, 1.0);
        assert!(d > r, "deaf frontier {d} vs random walk {r}");
        assert_eq!(deaf.uplink().unwrap().delivered, 0);
    }
}
