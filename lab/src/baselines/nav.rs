//! Grid navigation shared by the planning baselines ([`super::boustrophedon`],
//! [`super::frontier`]): what a UAV knows of the static map, a 4-connected breadth-first search
//! over it, and a steering law that turns "fly to this cell" into an action in `[-1, 1]^3`.
//!
//! # What a UAV knows
//!
//! Nothing about the map in advance: a [`KnownObstacles`] map is filled from the UAV's own
//! ego-centric reading every step (the 7x7 obstacle channel the learners see too), so a planner
//! only avoids obstacles it has sensed. Cells never sensed count as free.
//!
//! # Steering
//!
//! [`steer`] looks down the planned path for the furthest cell reached in a straight line from
//! the UAV's cell (the next turn) and flies at it with speed `min(v_max, d / period,
//! 0.8 sqrt(2 a_max d))`, `d` the distance to that cell's centre: full speed on straight legs,
//! braking early enough for the kinematic acceleration bound before a turn. A UAV turning while
//! it still moves faster than 1 m/s towards a cell it knows to be blocked first stops over the
//! centre of its own cell (the acceleration bound forbids turning on the spot, and momentum
//! would carry it into the obstacle). The velocity is
//! written in the action frame of the task (`world`: north/east; `body`: forward/right at the
//! current heading) with zero yaw rate, so it goes through [`task::ActionScaler`] like any
//! actor's action.

use std::collections::VecDeque;

use task::action::ACTION_DIM;
use task::config::Frame;
use task::{Cell, GridSpec};
use world::World;

/// Speed above which a UAV stops over its cell before turning, m/s.
const TURN_SPEED_M_S: f64 = 1.0;
/// Fraction of the braking-distance speed `sqrt(2 a d)` flown towards a stop.
const BRAKING: f64 = 0.8;

/// Static obstacles a UAV has sensed so far (row-major over the area).
#[derive(Debug, Clone, PartialEq)]
pub struct KnownObstacles {
    spec: GridSpec,
    blocked: Vec<bool>,
}

impl KnownObstacles {
    /// Nothing known yet.
    pub fn new(spec: &GridSpec) -> Self {
        Self {
            spec: *spec,
            blocked: vec![false; spec.cell_count()],
        }
    }

    /// Forgets everything (a new episode).
    pub fn clear(&mut self) {
        self.blocked.fill(false);
    }

    /// Adds what vehicle `i` senses now.
    pub fn sense(&mut self, world: &World, i: usize) {
        let Some(reading) = world.reading(i) else {
            return;
        };
        let h = i32::from(reading.half());
        let center = reading.center();
        for dn in -h..=h {
            for de in -h..=h {
                if reading.obstacle_at(dn, de) == Some(true)
                    && let Some(k) = self.spec.index(center.offset(dn, de))
                {
                    self.blocked[k] = true;
                }
            }
        }
    }

    /// Whether `cell` is known to be blocked (cells outside the area count as blocked).
    pub fn is_blocked(&self, cell: Cell) -> bool {
        self.spec.index(cell).is_none_or(|k| self.blocked[k])
    }
}

/// The four neighbours in an order rotated by `rotate` (so UAVs break ties differently).
fn neighbours(cell: Cell, rotate: usize) -> [Cell; 4] {
    let base = [(1, 0), (0, 1), (-1, 0), (0, -1)];
    std::array::from_fn(|k| {
        let (dn, de) = base[(k + rotate) % 4];
        cell.offset(dn, de)
    })
}

/// Breadth-first search over the area's cells from `start`, 4-connected, never entering a cell
/// for which `blocked` holds (the start itself is always allowed). Returns the BFS parent of each
/// reached cell (row-major index; `usize::MAX` for unreached, the start is its own parent) and
/// the reached cells in BFS order with their distance in cells.
pub fn bfs(
    spec: &GridSpec,
    start: Cell,
    rotate: usize,
    blocked: impl Fn(Cell) -> bool,
) -> (Vec<usize>, Vec<(Cell, u32)>) {
    let mut parent = vec![usize::MAX; spec.cell_count()];
    let mut order = Vec::new();
    let Some(s) = spec.index(start) else {
        return (parent, order);
    };
    parent[s] = s;
    let mut queue = VecDeque::from([(start, 0u32)]);
    while let Some((cell, d)) = queue.pop_front() {
        order.push((cell, d));
        let here = spec.index(cell).unwrap_or(s);
        for next in neighbours(cell, rotate) {
            if let Some(k) = spec.index(next)
                && parent[k] == usize::MAX
                && !blocked(next)
            {
                parent[k] = here;
                queue.push_back((next, d + 1));
            }
        }
    }
    (parent, order)
}

/// The path from the BFS start to `goal` (start excluded, goal included), or `None` when the
/// search did not reach it.
pub fn path_to(spec: &GridSpec, parent: &[usize], goal: Cell) -> Option<Vec<Cell>> {
    let mut k = spec.index(goal)?;
    if parent[k] == usize::MAX {
        return None;
    }
    let mut path = Vec::new();
    while parent[k] != k {
        path.push(spec.cell_of_index(k));
        k = parent[k];
    }
    path.reverse();
    Some(path)
}

/// The action that flies vehicle `i` along `path` (the cells after its current one); zero
/// (hover) for an empty path; `known` are the obstacles it has sensed. See the
/// [module docs](self).
pub fn steer(world: &World, i: usize, path: &[Cell], known: &KnownObstacles) -> [f32; ACTION_DIM] {
    let (Some(v), Some(&first)) = (world.vehicles().get(i), path.first()) else {
        return [0.0; ACTION_DIM];
    };
    let spec = world.spec();
    let here = spec.cell_unbounded(v.position_ne_m);
    // The furthest cell of the straight leg that starts with the first step.
    let step = (first.row - here.row, first.col - here.col);
    let mut aim = first;
    for pair in path.windows(2) {
        if (pair[1].row - pair[0].row, pair[1].col - pair[0].col) == step {
            aim = pair[1];
        } else {
            break;
        }
    }
    // Turning: stop over the current cell first (the kinematic model cannot turn on the spot,
    // and momentum would carry the UAV into whatever lies ahead of the old heading).
    let vel = v.velocity_ne_m_s;
    let speed_now = vel[0].hypot(vel[1]);
    let along = vel[0] * f64::from(step.0) + vel[1] * f64::from(step.1);
    let ahead = |component: f64, dn: i32, de: i32| {
        component.abs() > TURN_SPEED_M_S
            && known.is_blocked(here.offset(
                dn * component.signum() as i32,
                de * component.signum() as i32,
            ))
            && spec.contains_cell(here.offset(
                dn * component.signum() as i32,
                de * component.signum() as i32,
            ))
    };
    if speed_now > TURN_SPEED_M_S
        && along < 0.7 * speed_now
        && (ahead(vel[0], 1, 0) || ahead(vel[1], 0, 1))
    {
        aim = here;
    }
    let c = spec.cell_center(aim);
    let p = v.position_ne_m;
    let d = [c[0] - p[0], c[1] - p[1]];
    let dist = d[0].hypot(d[1]);
    let task = world.task();
    let max = task.action.max_speed_m_s;
    if dist < 1e-9 || max <= 0.0 {
        return [0.0; ACTION_DIM];
    }
    let period = task.episode.decision_period.as_secs_f64().max(1e-3);
    let accel = world.config().kinematics.max_accel_m_s2.max(0.0);
    let speed = max
        .min(dist / period)
        .min(BRAKING * (2.0 * accel * dist).sqrt());
    let (vn, ve) = (d[0] / dist * speed, d[1] / dist * speed);
    let (a0, a1) = match task.action.frame {
        Frame::World => (vn, ve),
        Frame::Body => {
            let (sin, cos) = v.heading_rad.sin_cos();
            (vn * cos + ve * sin, -vn * sin + ve * cos)
        }
    };
    [
        (a0 / max).clamp(-1.0, 1.0) as f32,
        (a1 / max).clamp(-1.0, 1.0) as f32,
        0.0,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bfs_walks_around_a_wall() {
        let spec = GridSpec::new(3, 3, 5.0).unwrap();
        // A wall on column 1, rows 0..=1: from (0,0) to (0,2) the path goes over row 2.
        let wall = |c: Cell| c.col == 1 && c.row < 2;
        let (parent, order) = bfs(&spec, Cell::new(0, 0), 0, wall);
        assert_eq!(order.len(), 7);
        let path = path_to(&spec, &parent, Cell::new(0, 2)).unwrap();
        assert_eq!(path.len(), 6);
        assert!(path.iter().all(|c| !wall(*c)));
        assert_eq!(path.last(), Some(&Cell::new(0, 2)));
        assert!(path_to(&spec, &parent, Cell::new(0, 1)).is_none());
    }
}
