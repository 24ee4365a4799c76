//! One episode of the kinematic world driven by a policy, recorded: every UAV's trajectory and
//! the task's episode metrics. [`figure`] turns a recording into the [`EpisodeFigure`] that
//! [`crate::render::draw`] paints.
//!
//! A step is exactly the onboard's: the policy writes `a_i in [-1, 1]^3` for every UAV, each goes
//! through [`ActionScaler::scale`] with the UAV's heading, and [`World::step`] flies the
//! setpoints. No second scaling path.

use task::action::{ACTION_DIM, ActionCounters, VelocitySetpoint};
use task::{ActionScaler, CellKind, EpisodeMetrics};
use world::{World, WorldError};

use crate::render::{CellFill, EpisodeFigure};

/// What one episode did.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Per UAV, its position `[north_m, east_m]` at the start and after every step.
    pub trajectories: Vec<Vec<[f64; 2]>>,
    /// The task's episode totals.
    pub metrics: EpisodeMetrics,
    /// Actions that had to be fixed by the scaler (NaN, out of range).
    pub actions: ActionCounters,
}

/// Runs `world` from its current state to the horizon. Every step `policy(world, actions)`
/// writes one action per UAV (`actions[i]` for vehicle `i`, the buffer starts at zero and keeps
/// the last step's values); they are scaled with `scaler` at each UAV's heading and stepped.
pub fn run(
    world: &mut World,
    scaler: &ActionScaler,
    mut policy: impl FnMut(&World, &mut [[f32; ACTION_DIM]]),
) -> Result<Recording, WorldError> {
    let n = world.vehicle_count();
    let left = world
        .task()
        .episode
        .horizon_steps
        .saturating_sub(world.steps());
    let mut trajectories: Vec<Vec<[f64; 2]>> = world
        .vehicles()
        .iter()
        .map(|v| {
            let mut t = Vec::with_capacity(left as usize + 1);
            t.push(v.position_ne_m);
            t
        })
        .collect();
    let mut metrics = EpisodeMetrics::new(n, left);
    let mut counters = ActionCounters::default();
    let mut actions = vec![[0.0; ACTION_DIM]; n];
    let mut setpoints = vec![VelocitySetpoint::HOLD; n];
    while !world.is_done() {
        policy(world, &mut actions);
        for ((sp, a), v) in setpoints.iter_mut().zip(&actions).zip(world.vehicles()) {
            let scaled = scaler.scale(*a, v.heading_rad, v.position_ne_m);
            counters.record(&scaled);
            *sp = scaled.setpoint;
        }
        let outcome = world.step(&setpoints)?;
        metrics.record_step(&outcome.team, &outcome.uavs);
        for (t, v) in trajectories.iter_mut().zip(world.vehicles()) {
            t.push(v.position_ne_m);
        }
    }
    Ok(Recording {
        trajectories,
        metrics,
        actions: counters,
    })
}

/// The figure of `recording` on `world`'s layout: cells, shadow zones of the CP, the CP,
/// trajectories, and each victim found (by the team, so far) or missed.
pub fn figure(world: &World, recording: &Recording, title: String) -> EpisodeFigure {
    let spec = *world.spec();
    let map = world.map();
    let cp = world.cp_ne_m();
    let shadow_map = world.occlusion().shadow_map(&spec, cp);
    let cells: Vec<_> = spec.cells().collect();
    let victims = world.victims();
    EpisodeFigure {
        title,
        rows: spec.rows().into(),
        cols: spec.cols().into(),
        cell_m: spec.cell_m(),
        cells: cells
            .iter()
            .map(|&c| match map.kind(c) {
                Some(CellKind::Obstacle) => CellFill::Obstacle,
                Some(CellKind::Building) => CellFill::Building,
                _ => CellFill::Free,
            })
            .collect(),
        shadow: cells
            .iter()
            .map(|c| shadow_map.get(c.row, c.col).unwrap_or(false))
            .collect(),
        cp_ne_m: cp,
        trajectories: recording
            .trajectories
            .iter()
            .map(|t| without_repeats(t))
            .collect(),
        victims: victims
            .cells()
            .iter()
            .enumerate()
            .map(|(i, &c)| (spec.cell_center(c), victims.is_found(i)))
            .collect(),
    }
}

/// Points closer than this to the previous kept point are dropped from a drawn trajectory, m.
pub const DRAW_MIN_SEGMENT_M: f64 = 0.01;

/// `trajectory` without the points that repeat the previous one (within
/// [`DRAW_MIN_SEGMENT_M`]): a UAV put back after a collision stands still for a step. The
/// repeat adds nothing to the picture, and a zero-length segment has no direction for the join
/// of a thick line. The path drawn is the same.
fn without_repeats(trajectory: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut kept: Vec<[f64; 2]> = Vec::with_capacity(trajectory.len());
    for &p in trajectory {
        let repeat = kept
            .last()
            .is_some_and(|q| (p[0] - q[0]).hypot(p[1] - q[1]) < DRAW_MIN_SEGMENT_M);
        if !repeat {
            kept.push(p);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use task::TaskConfig;
    use world::{EpisodeSeed, LayoutSeed, WorldConfig};

    use super::*;
    use crate::baselines::RandomWalk;
    use crate::baselines::random_walk::{self, run_random_walk};

    fn world(agents: usize, horizon: u32) -> World {
        let mut task = TaskConfig::default();
        task.episode.horizon_steps = horizon;
        let seed = EpisodeSeed::new(LayoutSeed::Test(0), 1);
        World::new(&WorldConfig::default(), &task, agents, seed).unwrap()
    }

    #[test]
    fn a_recording_has_every_position_and_the_worlds_totals() {
        let mut w = world(4, 30);
        let scaler = ActionScaler::with_moves(w.task(), task::Moves::Velocity);
        let mut walk = RandomWalk::new(4);
        let rec = run_random_walk(&mut w, &scaler, &mut walk, &mut random_walk::rng(3)).unwrap();
        assert_eq!(rec.trajectories.len(), 4);
        assert!(rec.trajectories.iter().all(|t| t.len() == 31));
        for (t, v) in rec.trajectories.iter().zip(w.vehicles()) {
            assert_eq!(t.last(), Some(&v.position_ne_m));
        }
        assert_eq!(rec.metrics.steps, 30);
        assert_eq!(rec.metrics.cells_explored, w.team_map().count());
        assert_eq!(rec.metrics.victims_found, w.victims().found_count());
        assert_eq!(rec.actions.actions, 4 * 30);
        assert_eq!(rec.actions.clamped + rec.actions.with_nan, 0);
        // The UAVs moved: full speed is a cell per step.
        assert!(rec.metrics.cells_explored > 30, "{:?}", rec.metrics);
    }

    #[test]
    fn the_same_seeds_give_the_same_recording() {
        let go = || {
            let mut w = world(6, 50);
            let scaler = ActionScaler::with_moves(w.task(), task::Moves::Velocity);
            let mut walk = RandomWalk::new(6);
            run_random_walk(&mut w, &scaler, &mut walk, &mut random_walk::rng(9)).unwrap()
        };
        assert_eq!(go(), go());
    }

    #[test]
    fn drawn_trajectories_skip_repeated_points() {
        let t = [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.001], [2.0, 0.0]];
        assert_eq!(
            without_repeats(&t),
            vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
        );
        assert!(without_repeats(&[]).is_empty());
    }

    #[test]
    fn the_figure_shows_the_worlds_layout() {
        let mut w = world(3, 10);
        let scaler = ActionScaler::with_moves(w.task(), task::Moves::Velocity);
        let rec = run(&mut w, &scaler, |_, a| a.fill([0.0, 1.0, 0.0])).unwrap();
        let fig = figure(&w, &rec, "t".into());
        let spec = *w.spec();
        assert_eq!(fig.cells.len(), spec.cell_count());
        assert_eq!(fig.shadow.len(), spec.cell_count());
        let buildings = fig
            .cells
            .iter()
            .filter(|c| **c == CellFill::Building)
            .count();
        assert_eq!(buildings, w.map().count(CellKind::Building));
        let obstacles = fig
            .cells
            .iter()
            .filter(|c| **c == CellFill::Obstacle)
            .count();
        assert_eq!(obstacles, w.map().count(CellKind::Obstacle));
        // Row-major from the south-west, as the figure expects.
        for (i, c) in spec.cells().enumerate() {
            let kind = w.map().kind(c).unwrap();
            assert_eq!(
                fig.cells[i] == CellFill::Building,
                kind == CellKind::Building
            );
        }
        assert_eq!(fig.victims.len(), w.victims().len());
        assert_eq!(
            fig.victims.iter().filter(|v| v.1).count(),
            w.victims().found_count() as usize
        );
        assert_eq!(fig.cp_ne_m, w.cp_ne_m());
        // Every building cell is shadowed (a UAV inside a footprint cannot reach the CP).
        for (i, fill) in fig.cells.iter().enumerate() {
            if *fill == CellFill::Building {
                assert!(fig.shadow[i]);
            }
        }
    }
}
