//! The static boustrophedon (lawn-mower) partition: the classical coverage baseline. It needs
//! no link at all.
//!
//! # The plan
//!
//! The area's cells are put in one snake order, column by column (column 0 south to north,
//! column 1 north to south, ...), and the order is cut into `N` contiguous pieces of
//! `floor`/`ceil(rows * cols / N)` cells: `N` strips of about `cols / N` columns each (a strip
//! boundary may fall inside a column). UAV `i` sweeps strip `i` pass by pass in that order,
//! starting from whichever end of the strip is nearer its start cell, so the team covers the
//! area in about `rows * cols / N` steps plus the flight to each strip.
//!
//! # Obstacles
//!
//! A UAV knows only the obstacles it has sensed ([`KnownObstacles`]). Its next goal is the
//! first cell of its strip, in sweep order, that it has not explored itself and does not know
//! to be blocked; it flies there along a 4-connected breadth-first path around the obstacles
//! it knows (a local detour), so a blocked cell is simply skipped. A goal no path reaches
//! (walled in by known obstacles) is skipped too. The same search treats the cells where the
//! UAV's own sensor sees another vehicle as blocked, a local detour around teammates that needs
//! no link; when teammates close every way, it flies the obstacle-only path (they move on). A
//! goal not reached after [`GIVE_UP_STEPS`] steps of trying (a head-on deadlock with a
//! teammate, a detour that keeps failing) is skipped. Beyond that the plan is static. After the last cell of its
//! strip the UAV hovers.

use task::Cell;
use task::action::ACTION_DIM;
use world::World;

use super::nav::{KnownObstacles, bfs, path_to, steer};

/// Steps a UAV tries to reach one goal before it skips it.
pub const GIVE_UP_STEPS: u32 = 15;

/// One UAV's strip and progress.
#[derive(Debug, Clone, PartialEq)]
struct Sweeper {
    strip: Vec<Cell>,
    next: usize,
    /// Steps spent on the current goal, and which goal that is.
    tries: (usize, u32),
    known: Option<KnownObstacles>,
}

/// The boustrophedon team (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct BoustrophedonTeam {
    uavs: Vec<Sweeper>,
}

/// The snake order of a `rows x cols` area, column by column.
pub fn snake_order(rows: i32, cols: i32) -> Vec<Cell> {
    (0..cols)
        .flat_map(|c| {
            let up = c % 2 == 0;
            (0..rows).map(move |k| Cell::new(if up { k } else { rows - 1 - k }, c))
        })
        .collect()
}

/// Cuts `order` into `n` contiguous strips whose lengths differ by at most one.
pub fn strips(order: &[Cell], n: usize) -> Vec<Vec<Cell>> {
    let n = n.max(1);
    let len = order.len();
    (0..n)
        .map(|k| order[k * len / n..(k + 1) * len / n].to_vec())
        .collect()
}

impl BoustrophedonTeam {
    /// A team of `agents` UAVs (the strips are cut at the first episode, on its area).
    pub fn new(agents: usize) -> Self {
        Self {
            uavs: vec![
                Sweeper {
                    strip: Vec::new(),
                    next: 0,
                    tries: (0, 0),
                    known: None,
                };
                agents
            ],
        }
    }

    /// UAV `i`'s strip in sweep order (empty before the first episode).
    pub fn strip(&self, i: usize) -> &[Cell] {
        self.uavs.get(i).map_or(&[], |u| &u.strip)
    }
}

impl crate::eval::TeamPolicy for BoustrophedonTeam {
    fn name(&self) -> String {
        "boustrophedon".to_owned()
    }

    fn agents(&self) -> usize {
        self.uavs.len()
    }

    fn begin_episode(&mut self, _episode: u64, world: &World) {
        let spec = *world.spec();
        let order = snake_order(i32::from(spec.rows()), i32::from(spec.cols()));
        let cut = strips(&order, self.uavs.len());
        for (i, (u, mut strip)) in self.uavs.iter_mut().zip(cut).enumerate() {
            let start = world
                .vehicles()
                .get(i)
                .map(|v| spec.cell_unbounded(v.position_ne_m))
                .unwrap_or_default();
            if let (Some(a), Some(b)) = (strip.first(), strip.last())
                && b.chebyshev(start) < a.chebyshev(start)
            {
                strip.reverse();
            }
            u.strip = strip;
            u.next = 0;
            u.tries = (0, 0);
            match &mut u.known {
                Some(k) => k.clear(),
                None => u.known = Some(KnownObstacles::new(&spec)),
            }
        }
    }

    fn act(&mut self, world: &World, actions: &mut [[f32; ACTION_DIM]]) {
        let spec = *world.spec();
        for (i, (u, out)) in self.uavs.iter_mut().zip(actions.iter_mut()).enumerate() {
            *out = [0.0; ACTION_DIM];
            let (Some(known), Some(v), Some(own)) =
                (u.known.as_mut(), world.vehicles().get(i), world.own_map(i))
            else {
                continue;
            };
            known.sense(world, i);
            let here = spec.cell_unbounded(v.position_ne_m);
            let reading = world.reading(i);
            let vehicle_near = |c: Cell| {
                reading.is_some_and(|r| {
                    let center = r.center();
                    r.vehicle_at(c.row - center.row, c.col - center.col) == Some(true)
                })
            };
            let (parent, _) = bfs(&spec, here, i, |c| {
                known.is_blocked(c) || (c != here && vehicle_near(c))
            });
            // Only obstacles make a goal unreachable; teammates in the way just force the
            // path through them (they move on).
            let (static_parent, _) = bfs(&spec, here, i, |c| known.is_blocked(c));
            // A goal tried for too long (a deadlock with a teammate, a detour that keeps
            // failing) is given up.
            if u.tries.0 == u.next {
                u.tries.1 += 1;
                if u.tries.1 > GIVE_UP_STEPS {
                    u.next += 1;
                }
            }
            if u.tries.0 != u.next {
                u.tries = (u.next, 0);
            }
            while let Some(&goal) = u.strip.get(u.next) {
                if own.is_explored(goal) || known.is_blocked(goal) {
                    u.next += 1;
                    continue;
                }
                let path =
                    path_to(&spec, &parent, goal).or_else(|| path_to(&spec, &static_parent, goal));
                match path {
                    Some(path) if !path.is_empty() => {
                        *out = steer(world, i, &path, known);
                        break;
                    }
                    // On the goal but not explored yet (it is marked after the step): hold.
                    Some(_) => break,
                    None => u.next += 1,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use task::{ActionScaler, RawTaskConfig};
    use world::{EpisodeSeed, LayoutSeed, RawWorldConfig};

    use super::*;
    use crate::eval::TeamPolicy;

    #[test]
    fn strips_partition_the_snake_order() {
        let order = snake_order(3, 4);
        assert_eq!(order.len(), 12);
        assert_eq!(
            &order[..4],
            &[
                Cell::new(0, 0),
                Cell::new(1, 0),
                Cell::new(2, 0),
                Cell::new(2, 1)
            ]
        );
        for n in [1, 3, 5, 12, 20] {
            let s = strips(&order, n);
            assert_eq!(s.len(), n);
            assert_eq!(s.concat(), order);
            let (lo, hi) = (
                s.iter().map(Vec::len).min().unwrap(),
                s.iter().map(Vec::len).max().unwrap(),
            );
            assert!(hi - lo <= 1, "{n}: {lo}..{hi}");
        }
    }

    /// An empty `rows x cols` area (no obstacles, buildings or victims) and `n` UAVs.
    pub(crate) fn empty_world(rows: u16, cols: u16, n: usize, horizon: u32) -> World {
        let mut task = RawTaskConfig::default();
        task.area.rows = rows;
        task.area.cols = cols;
        task.episode.horizon_steps = horizon;
        let task = settings::Validate::validate(task).unwrap();
        let mut world = RawWorldConfig::default();
        world.layout.obstacle_density = 0.0;
        world.layout.buildings = 0;
        world.layout.victims = 0;
        world.cp.north_m = 0.0;
        world.cp.east_m = f64::from(cols) * 5.0 + 10.0;
        let world = settings::Validate::validate(world).unwrap();
        World::new(&world, &task, n, EpisodeSeed::new(LayoutSeed::Test(0), 1)).unwrap()
    }

    fn fly(world: &mut World, team: &mut dyn TeamPolicy) -> Vec<u32> {
        let scaler = ActionScaler::with_moves(world.task(), task::Moves::Velocity);
        team.begin_episode(0, world);
        crate::episode::run(world, &scaler, |w, a| team.act(w, a))
            .unwrap()
            .metrics
            .explored_per_step
    }

    #[test]
    fn one_uav_covers_an_empty_area_in_about_rows_times_cols_steps() {
        let (rows, cols) = (8u16, 8u16);
        let cells = u32::from(rows) * u32::from(cols);
        let mut world = empty_world(rows, cols, 1, 2 * cells);
        let explored = fly(&mut world, &mut BoustrophedonTeam::new(1));
        let full = explored
            .iter()
            .position(|&e| e == cells)
            .expect("covers every cell");
        // One cell per step on the passes, a few more for the flight to the strip and turns.
        assert!(full < cells as usize + cells as usize / 2, "{full} steps");
    }

    #[test]
    fn on_layouts_with_obstacles_it_detours_and_beats_the_random_walk() {
        use crate::eval::{EvalSetup, evaluate};
        let config = crate::config::Config::embedded().unwrap();
        let setup = EvalSetup {
            agents: 3,
            loss: 0.0,
            shadow: false,
            episodes: 3,
            seed: 5,
            horizon: Some(150),
            scenario: None,
            layouts: crate::eval::LayoutSet::Test,
        };
        let mut sweep = BoustrophedonTeam::new(3);
        let b = evaluate(&config, &setup, &mut sweep, |_| {}).unwrap();
        let mut walk = crate::baselines::RandomWalkTeam::new(3, 5);
        let r = evaluate(&config, &setup, &mut walk, |_| {}).unwrap();
        assert!(
            b.explored().0 > r.explored().0,
            "{:?} {} vs {}",
            b.episodes
                .iter()
                .map(|m| m.cells_explored)
                .collect::<Vec<_>>(),
            b.line(),
            r.line()
        );
        // Obstacles are sensed before they are reached, so hardly any is hit.
        let obstacle_hits: f64 = b
            .episodes
            .iter()
            .map(|m| m.collisions_obstacle as f64)
            .sum::<f64>()
            / 3.0;
        assert!(
            obstacle_hits < 5.0,
            "{obstacle_hits} obstacle hits per episode"
        );
        assert_eq!(
            sweep.strip(0).len() + sweep.strip(1).len() + sweep.strip(2).len(),
            400
        );
    }

    #[test]
    fn more_uavs_cover_faster() {
        let (rows, cols) = (10u16, 10u16);
        let mut one = empty_world(rows, cols, 1, 60);
        let mut four = empty_world(rows, cols, 4, 60);
        let e1 = *fly(&mut one, &mut BoustrophedonTeam::new(1))
            .last()
            .unwrap();
        let e4 = *fly(&mut four, &mut BoustrophedonTeam::new(4))
            .last()
            .unwrap();
        assert!(e4 > e1 + 20, "4 UAVs {e4} vs 1 UAV {e1}");
    }
}
