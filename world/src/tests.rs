//! Tests of the whole world: hand-placed vehicles on hand-built maps, and seeded episodes.

use task::action::{ActionScaler, VelocitySetpoint};
use task::config::TaskConfig;
use task::grid::{Cell, CellKind, GridMap, GridSpec};
use task::observation::{CHANNEL_VEHICLES, ObservationBuilder};

use super::config::{DetectorConfig, WorldConfig};
use super::episode::{StepOutcome, World, WorldError};
use super::layout::Layout;
use super::seeds::{EpisodeSeed, LayoutSeed};

const HOLD: VelocitySetpoint = VelocitySetpoint::HOLD;

/// A perfect detector (no misses, no false alarms).
fn perfect() -> WorldConfig {
    WorldConfig {
        detector: DetectorConfig {
            miss_probability: 0.0,
            false_alarm_probability: 0.0,
        },
        ..WorldConfig::default()
    }
}

/// An empty 20 x 20 map with the given obstacles and victims, vehicles at the given cells.
fn layout(starts: &[(i32, i32)], obstacles: &[(i32, i32)], victims: &[(i32, i32)]) -> Layout {
    let mut map = GridMap::new(GridSpec::DEFAULT);
    for &(r, c) in obstacles {
        map.set(Cell::new(r, c), CellKind::Obstacle);
    }
    Layout {
        seed: LayoutSeed::Test(0),
        map,
        buildings: Vec::new(),
        victims: victims.iter().map(|&(r, c)| Cell::new(r, c)).collect(),
        starts: starts.iter().map(|&(r, c)| Cell::new(r, c)).collect(),
        cp_ne_m: [50.0, 110.0],
    }
}

fn world(starts: &[(i32, i32)], obstacles: &[(i32, i32)], victims: &[(i32, i32)]) -> World {
    World::with_layout(
        &perfect(),
        &TaskConfig::default(),
        layout(starts, obstacles, victims),
        0,
    )
    .unwrap()
}

/// A setpoint of `v` m/s north and `e` m/s east.
fn go(v: f64, e: f64) -> VelocitySetpoint {
    VelocitySetpoint {
        v_north_m_s: v,
        v_east_m_s: e,
        yaw_rate_rad_s: 0.0,
    }
}

#[test]
fn explored_counting_team_vs_own_and_first_explored_pays_once() {
    // UAV 0 hovers over (5, 5); UAV 1 starts two cells east and flies over (5, 5) later.
    let mut w = world(&[(5, 5), (5, 7)], &[], &[]);
    let out = w.step(&[HOLD, HOLD]).unwrap().clone();
    assert_eq!((out.uavs[0].cells_new, out.uavs[1].cells_new), (1, 1));
    assert_eq!(out.uavs[0].terms.explore, 1.0);
    assert_eq!(out.team.cells_explored, 2);
    let out = w.step(&[HOLD, HOLD]).unwrap().clone();
    assert_eq!(out.uavs[0].cells_new, 0, "the same cell pays only once");
    assert_eq!(out.uavs[0].reward(), 0.0);
    // Teleport UAV 1 over (5, 5) (external motion): nothing new for the team, but its own map
    // learns the cell.
    w.set_vehicle_pose(
        1,
        GridSpec::DEFAULT
            .cell_center(Cell::new(5, 5))
            .map(|x| x + 2.4),
        0.0,
    )
    .unwrap();
    assert!(!w.own_map(1).unwrap().is_explored(Cell::new(5, 5)));
    let out = w.evaluate_step().unwrap().clone();
    assert_eq!(out.uavs[1].cells_new, 0);
    assert_eq!(out.uavs[1].cell, Cell::new(5, 5));
    assert!(w.own_map(1).unwrap().is_explored(Cell::new(5, 5)));
    assert_eq!(w.own_map(1).unwrap().count(), 2);
    assert_eq!(w.own_map(0).unwrap().count(), 1);
    assert_eq!(w.team_map().count(), 2);
    assert_eq!(out.team.cells_explored, 2);
}

#[test]
fn two_uavs_on_one_new_cell_the_lower_index_gets_it() {
    // Both in cell (3, 3), 3 m apart (more than the 2 m collision radius).
    let mut w = world(&[(3, 3), (3, 8)], &[], &[]);
    w.set_vehicle_pose(0, [16.0, 16.0], 0.0).unwrap();
    w.set_vehicle_pose(1, [16.0, 19.0], 0.0).unwrap();
    let out = w.evaluate_step().unwrap();
    assert_eq!((out.uavs[0].cells_new, out.uavs[1].cells_new), (1, 0));
    assert_eq!(out.team.cells_new, 1);
    assert_eq!(out.team.collisions_uav, 0);
}

#[test]
fn obstacle_collision_is_counted_and_the_uav_bounces_back() {
    // An obstacle directly north of the UAV at (5, 5); start at the cell centre (27.5, 27.5).
    let mut w = world(&[(5, 5)], &[(6, 5)], &[]);
    let start = w.vehicles()[0].position_ne_m;
    // Full speed north for 1 s: 3 m/s^2 from rest covers 1.5 m, not enough to reach north 30.
    let out = w.step(&[go(5.0, 0.0)]).unwrap().clone();
    assert_eq!(out.uavs[0].collisions_obstacle, 0);
    // The next second covers 4.17 m more: into the obstacle cell.
    let out = w.step(&[go(5.0, 0.0)]).unwrap().clone();
    let u = out.uavs[0];
    assert_eq!(u.collisions_obstacle, 1);
    assert_eq!(u.collisions_uav, 0);
    assert_eq!(
        u.cell,
        Cell::new(6, 5),
        "the footprint at the point of impact"
    );
    assert_eq!(u.terms.collision, -100.0);
    assert_eq!(u.reward(), -99.0, "new cell + collision");
    assert_eq!(out.team.collisions_obstacle, 1);
    // Put back where the step started, stopped.
    let v = w.vehicles()[0];
    assert_eq!(v.velocity_ne_m_s, [0.0, 0.0]);
    assert!((v.position_ne_m[0] - (start[0] + 1.5)).abs() < 1e-9);
    assert_eq!(v.position_ne_m[1], start[1]);
    // Hovering where it was put back is no collision.
    let out = w.step(&[HOLD]).unwrap();
    assert_eq!(out.uavs[0].collisions_obstacle, 0);
}

#[test]
fn with_fly_on_a_colliding_uav_keeps_its_motion_and_collides_again_inside() {
    let mut config = perfect();
    config.kinematics.collision_response = super::CollisionResponse::FlyOn;
    // Obstacles at (6, 5) and (7, 5), north of the UAV at (5, 5).
    let mut w = World::with_layout(
        &config,
        &TaskConfig::default(),
        layout(&[(5, 5)], &[(6, 5), (7, 5)], &[]),
        0,
    )
    .unwrap();
    w.step(&[go(5.0, 0.0)]).unwrap();
    let out = w.step(&[go(5.0, 0.0)]).unwrap().clone();
    assert_eq!(out.uavs[0].collisions_obstacle, 1, "into (6, 5)");
    // Not put back: where the step took it, at the speed it had.
    let v = w.vehicles()[0];
    assert!(v.position_ne_m[0] > 30.0, "{:?}", v.position_ne_m);
    assert!(v.velocity_ne_m_s[0] > 4.9, "{:?}", v.velocity_ne_m_s);
    // Flying on inside the obstacles collides again, every step.
    let out = w.step(&[go(5.0, 0.0)]).unwrap().clone();
    assert_eq!(out.uavs[0].collisions_obstacle, 1);
}

#[test]
fn clipping_an_obstacle_corner_between_free_cells_collides() {
    // Obstacle at (6, 6); the UAV moves diagonally from the centre of (5, 5) past the
    // obstacle's south-west corner.
    let mut w = world(&[(5, 5)], &[(6, 6)], &[]);
    // From (27.5, 27.5) to (31.0, 31.5): the segment enters (6, 6) = north 30..35, east 30..35.
    w.set_vehicle_pose(0, [31.0, 31.5], 0.0).unwrap();
    assert_eq!(w.evaluate_step().unwrap().uavs[0].collisions_obstacle, 1);
    // From there (inside) to a free cell: still a collision (it was inside).
    w.set_vehicle_pose(0, [31.0, 27.5], 0.0).unwrap();
    assert_eq!(w.evaluate_step().unwrap().uavs[0].collisions_obstacle, 1);
    // Along the obstacle's western edge: no collision.
    w.set_vehicle_pose(0, [31.0, 30.0], 0.0).unwrap();
    w.evaluate_step().unwrap();
    w.set_vehicle_pose(0, [34.0, 30.0], 0.0).unwrap();
    assert_eq!(w.evaluate_step().unwrap().uavs[0].collisions_obstacle, 0);
}

#[test]
fn uav_uav_collision_within_the_radius() {
    // Two UAVs in adjacent cells flying at each other.
    let mut w = world(&[(5, 5), (5, 6)], &[], &[]);
    let starts: Vec<_> = w.vehicles().iter().map(|v| v.position_ne_m).collect();
    let out = w.step(&[go(0.0, 5.0), go(0.0, -5.0)]).unwrap().clone();
    // 1.5 m each: 5 - 3 = 2 m apart, exactly the radius.
    assert_eq!(out.team.collisions_uav, 1, "one pair");
    assert_eq!(
        (out.uavs[0].collisions_uav, out.uavs[1].collisions_uav),
        (1, 1)
    );
    assert_eq!(out.uavs[0].terms.collision, -100.0);
    assert_eq!(out.uavs[0].collisions_obstacle, 0);
    // Both put back and stopped.
    for (v, s) in w.vehicles().iter().zip(&starts) {
        assert_eq!(&v.position_ne_m, s);
        assert_eq!(v.velocity_ne_m_s, [0.0, 0.0]);
    }
    let out = w.step(&[HOLD, HOLD]).unwrap();
    assert_eq!(out.team.collisions_uav, 0);
    // Three in a row, 1.5 m apart: two pairs, the middle one charged twice.
    let mut w = world(&[(1, 1), (1, 5), (1, 9)], &[], &[]);
    for (i, e) in [10.0, 11.5, 13.0].into_iter().enumerate() {
        w.set_vehicle_pose(i, [7.5, e], 0.0).unwrap();
    }
    let out = w.evaluate_step().unwrap();
    assert_eq!(out.team.collisions_uav, 2);
    let per_uav: Vec<u32> = out.uavs.iter().map(|u| u.collisions_uav).collect();
    assert_eq!(per_uav, vec![1, 2, 1]);
    assert_eq!(out.uavs[1].reward(), -200.0);
}

#[test]
fn paper_example_new_cell_and_teammate_collision_is_minus_99() {
    // First a collision in a cell the team knows: UAV 1 has explored (4, 6); UAV 0 moves into
    // it, 1.8 m from UAV 1.
    let mut w = world(&[(5, 5), (4, 6)], &[], &[]);
    w.step(&[HOLD, HOLD]).unwrap();
    w.set_vehicle_pose(0, [24.0, 31.5], 0.0).unwrap();
    w.set_vehicle_pose(1, [22.5, 32.5], 0.0).unwrap();
    let out = w.evaluate_step().unwrap();
    let u = out.uavs[0];
    assert_eq!(
        (u.cells_new, u.collisions_uav),
        (0, 1),
        "(4, 6) is explored already"
    );
    // Now the real example: a new cell and a collision in the same step.
    let mut w = world(&[(5, 5), (10, 10)], &[], &[]);
    w.step(&[HOLD, HOLD]).unwrap();
    w.set_vehicle_pose(0, [37.6, 37.6], 0.0).unwrap(); // cell (7, 7), new
    w.set_vehicle_pose(1, [38.0, 39.0], 0.0).unwrap(); // cell (7, 7), 1.46 m away
    let out = w.evaluate_step().unwrap();
    let u = out.uavs[0];
    assert_eq!(
        (u.cells_new, u.collisions_uav, u.collisions_obstacle),
        (1, 1, 0)
    );
    assert_eq!(u.terms.explore, 1.0);
    assert_eq!(u.terms.collision, -100.0);
    assert_eq!(u.reward(), -99.0);
    assert_eq!(
        out.uavs[1].reward(),
        -100.0,
        "the lower index took the cell"
    );
}

#[test]
fn victims_are_found_once_by_the_first_uav() {
    let mut w = world(&[(2, 2), (2, 4)], &[], &[(2, 3), (9, 9)]);
    let out = w.step(&[HOLD, HOLD]).unwrap();
    assert_eq!(out.team.victims_new, 0);
    // Both UAVs over the victim at (2, 3) in one step.
    w.set_vehicle_pose(0, [12.5, 16.0], 0.0).unwrap();
    w.set_vehicle_pose(1, [12.5, 19.0], 0.0).unwrap();
    let out = w.evaluate_step().unwrap().clone();
    assert_eq!((out.uavs[0].detections, out.uavs[1].detections), (1, 1));
    assert_eq!((out.uavs[0].victims_new, out.uavs[1].victims_new), (1, 0));
    assert_eq!(out.uavs[0].terms.victim, 5.0);
    assert_eq!(out.uavs[0].reward(), 1.0 + 5.0);
    assert_eq!(out.team.victims_found, 1);
    // Seen again: a detection, not a find.
    let out = w.evaluate_step().unwrap();
    assert_eq!(out.uavs[0].detections, 1);
    assert_eq!(out.uavs[0].victims_new, 0);
    assert_eq!(out.uavs[0].reward(), 0.0);
    assert!(w.victims().is_found(0) && !w.victims().is_found(1));
}

#[test]
fn detector_misses_and_false_alarms_follow_the_config() {
    let blind = WorldConfig {
        detector: DetectorConfig {
            miss_probability: 1.0,
            false_alarm_probability: 1.0,
        },
        ..WorldConfig::default()
    };
    let l = layout(&[(2, 3), (8, 8)], &[], &[(2, 3)]);
    let mut w = World::with_layout(&blind, &TaskConfig::default(), l, 0).unwrap();
    let out = w.step(&[HOLD, HOLD]).unwrap();
    // UAV 0 over the victim never reports it; UAV 1 over nothing always reports something.
    assert_eq!((out.uavs[0].detections, out.uavs[0].victims_new), (0, 0));
    assert_eq!((out.uavs[1].detections, out.uavs[1].false_alarms), (1, 1));
    assert_eq!(out.uavs[1].victims_new, 0);
    assert_eq!(out.uavs[1].reward(), 1.0, "false alarms are never paid");
    assert_eq!((out.team.detections, out.team.false_alarms), (1, 1));
}

#[test]
fn footprint_radius_explores_a_square() {
    let task = TaskConfig {
        footprint_radius_cells: 1,
        ..TaskConfig::default()
    };
    let l = layout(&[(0, 0), (10, 10)], &[], &[]);
    let mut w = World::with_layout(&perfect(), &task, l, 0).unwrap();
    let out = w.step(&[HOLD, HOLD]).unwrap();
    assert_eq!(
        out.uavs[0].cells_new, 4,
        "a corner: 4 of 9 cells are in the area"
    );
    assert_eq!(out.uavs[1].cells_new, 9);
    assert_eq!(out.team.cells_explored, 13);
}

#[test]
fn horizon_ends_the_episode() {
    let mut task = TaskConfig::default();
    task.episode.horizon_steps = 3;
    let mut w = World::with_layout(&perfect(), &task, layout(&[(1, 1)], &[], &[]), 0).unwrap();
    assert!(!w.step(&[HOLD]).unwrap().done);
    assert!(!w.step(&[HOLD]).unwrap().done);
    let out = w.step(&[HOLD]).unwrap();
    assert!(out.done);
    assert_eq!(out.step, 3);
    assert!(w.is_done());
    assert_eq!(w.step(&[HOLD]), Err(WorldError::EpisodeOver(3)));
    assert_eq!(
        w.evaluate_step().map(|_| ()),
        Err(WorldError::EpisodeOver(3))
    );
    w.reset(EpisodeSeed::new(LayoutSeed::Train(0), 0)).unwrap();
    assert_eq!(w.steps(), 0);
    assert!(!w.step(&[HOLD]).unwrap().done);
}

#[test]
fn default_episode_is_200_steps() {
    let seed = EpisodeSeed::new(LayoutSeed::Train(2), 1);
    let mut w = World::new(&WorldConfig::default(), &TaskConfig::default(), 6, seed).unwrap();
    let setpoints = [HOLD; 6];
    let mut steps = 0;
    while !w.step(&setpoints).unwrap().done {
        steps += 1;
    }
    assert_eq!(steps + 1, 200);
}

/// Step `t`'s setpoints of a deterministic wandering policy for every vehicle of `w`.
fn wander(w: &World, scaler: &ActionScaler, t: u32) -> Vec<VelocitySetpoint> {
    w.vehicles()
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let x = (t as f32 * 0.37 + i as f32 * 1.3).sin();
            let y = (t as f32 * 0.23 + i as f32 * 0.7).cos();
            scaler
                .scale([x, y, 0.5 * x * y], v.heading_rad, v.position_ne_m)
                .setpoint
        })
        .collect()
}

/// Runs `steps` steps of a seeded random-ish policy and returns every outcome and final state.
fn run(seed: EpisodeSeed, steps: u32) -> (Vec<StepOutcome>, Vec<super::motion::VehicleState>) {
    let task = TaskConfig::default();
    let mut w = World::new(&WorldConfig::default(), &task, 6, seed).unwrap();
    let scaler = ActionScaler::new(&task);
    let mut outcomes = Vec::new();
    for t in 0..steps {
        let setpoints = wander(&w, &scaler, t);
        outcomes.push(w.step(&setpoints).unwrap().clone());
    }
    (outcomes, w.vehicles().to_vec())
}

#[test]
fn same_seed_and_actions_give_identical_outcomes() {
    let seed = EpisodeSeed::new(LayoutSeed::Train(7), 42);
    let (a, va) = run(seed, 150);
    let (b, vb) = run(seed, 150);
    assert_eq!(a, b);
    assert_eq!(va, vb);
    let explored = a.last().unwrap().team.cells_explored;
    assert!(explored > 20, "the policy moves: {explored} cells");
    // Another layout gives another episode.
    let (c, _) = run(EpisodeSeed::new(LayoutSeed::Test(7), 42), 150);
    assert_ne!(a, c);
}

#[test]
fn external_motion_scores_like_the_kinematic_model() {
    // Fly world A with the kinematic model; replay its poses into world B through
    // set_vehicle_pose + evaluate_step. Away from collisions (which A answers by moving the
    // vehicle back) the outcomes are identical.
    let seed = EpisodeSeed::new(LayoutSeed::Train(1), 3);
    let mut world_config = WorldConfig::default();
    world_config.layout.obstacle_density = 0.0;
    world_config.layout.buildings = 0;
    let task = TaskConfig::default();
    let mut a = World::new(&world_config, &task, 3, seed).unwrap();
    let mut b = World::new(&world_config, &task, 3, seed).unwrap();
    let setpoints = [go(-2.0, -3.0), go(1.0, -4.0), go(-3.0, -1.0)];
    for _ in 0..12 {
        let out_a = a.step(&setpoints).unwrap().clone();
        assert_eq!(
            out_a.team.collisions_uav + out_a.team.collisions_obstacle,
            0
        );
        for (i, v) in a.vehicles().iter().enumerate() {
            b.set_vehicle_pose(i, v.position_ne_m, v.heading_rad)
                .unwrap();
        }
        let out_b = b.evaluate_step().unwrap();
        assert_eq!(&out_a, out_b);
    }
    assert!(a.team_map().count() > 3);
    assert_eq!(a.team_map(), b.team_map());
    for i in 0..3 {
        assert_eq!(a.reading(i), b.reading(i));
    }
}

#[test]
fn readings_show_obstacles_and_vehicles_in_range() {
    let mut w = world(&[(5, 5), (5, 7), (5, 12)], &[(6, 5)], &[]);
    let r = w.reading(0).unwrap();
    assert_eq!(r.center(), Cell::new(5, 5));
    assert_eq!(r.obstacle_at(1, 0), Some(true));
    assert_eq!(r.vehicle_at(0, 2), Some(true), "UAV 1 two cells east");
    assert_eq!(r.vehicle_at(0, 0), Some(false), "not itself");
    // UAV 2 is 7 cells east: out of the 3-cell range, and not in the reading.
    assert_eq!(w.reading(2).unwrap().vehicle_at(0, -5), None);
    assert!((0..7).all(|k| w.reading(2).unwrap().vehicle_row(k) == 0));
    // The observation built from the world shows UAV 1 at grid (3, 5).
    let builder = ObservationBuilder::new(w.task());
    let grid = builder.grid(&w.observation_input(0).unwrap());
    assert_eq!(grid.get(CHANNEL_VEHICLES, 3, 5), Some(true));
    // After a step the readings follow the vehicles.
    w.set_vehicle_pose(1, [27.5, 47.5], 0.0).unwrap(); // cell (5, 9)
    w.evaluate_step().unwrap();
    assert_eq!(w.reading(0).unwrap().vehicle_at(0, 2), Some(false));
    assert_eq!(w.reading(2).unwrap().vehicle_at(0, -3), Some(true));
    assert!(w.observation_input(3).is_none());
    // All of them at once are the same inputs, in vehicle order.
    let all: Vec<_> = w.observation_inputs().collect();
    assert_eq!(all.len(), 3);
    for (i, input) in all.iter().enumerate() {
        let one = w.observation_input(i).unwrap();
        assert_eq!(input.position_ne_m, one.position_ne_m);
        assert_eq!(input.velocity_ne_m_s, one.velocity_ne_m_s);
        assert_eq!(input.heading_rad, one.heading_rad);
        assert!(std::ptr::eq(input.reading, one.reading));
        assert!(std::ptr::eq(input.own_map, one.own_map));
    }
}

#[test]
fn observations_through_the_wire_equal_the_direct_ones() {
    // What the onboard does: it gets the reading as HMAAC_EGO_GRID and keeps its own map from
    // the footprint centres in HMAAC_STEP_RESULT. Its observation must equal the lab's.
    use msg::ids::{Target, VehicleId};
    use task::explored::ExploredMap;
    use task::metrics::StepResultHeader;
    use task::sensor::{EgoGridHeader, EgoReading};

    let task = TaskConfig::default();
    let seed = EpisodeSeed::new(LayoutSeed::Test(4), 9);
    let mut w = World::new(&WorldConfig::default(), &task, 3, seed).unwrap();
    let builder = ObservationBuilder::new(&task);
    let mut onboard_maps: Vec<ExploredMap> = (0..3).map(|_| ExploredMap::new(&task.area)).collect();
    let scaler = ActionScaler::new(&task);
    for t in 0..60 {
        let setpoints: Vec<VelocitySetpoint> = (0..3)
            .map(|i| {
                let a = [
                    (t as f32 * 0.3 + i as f32).sin(),
                    (t as f32 * 0.2).cos(),
                    0.2,
                ];
                scaler
                    .scale(
                        a,
                        w.vehicles()[i].heading_rad,
                        w.vehicles()[i].position_ne_m,
                    )
                    .setpoint
            })
            .collect();
        let out = w.step(&setpoints).unwrap().clone();
        for (i, onboard_map) in onboard_maps.iter_mut().enumerate() {
            let vehicle = VehicleId::new(i).unwrap();
            let header = StepResultHeader {
                target: Target::onboard(vehicle),
                step: out.step,
                episode: 0,
                vehicle,
            };
            let result = out.uavs[i].to_step_result(header, out.done);
            let cell = Cell::new(result.cell.0.into(), result.cell.1.into());
            onboard_map.mark_footprint(cell, task.footprint_radius_cells);
            assert_eq!(&*onboard_map, w.own_map(i).unwrap(), "step {t} vehicle {i}");

            let ego = w.reading(i).unwrap().to_wire(EgoGridHeader {
                target: Target::onboard(vehicle),
                step: out.step,
                time_boot_ms: 0,
                vehicle,
            });
            let reading = EgoReading::from_wire(&ego.unwrap()).unwrap();
            let direct = w.observation_input(i).unwrap();
            let onboard = task::observation::ObservationInput {
                reading: &reading,
                own_map: onboard_map,
                ..direct
            };
            let len = builder.layout().len();
            let (mut a, mut b) = (vec![0.0; len], vec![0.0; len]);
            builder.write(&direct, &mut a).unwrap();
            builder.write(&onboard, &mut b).unwrap();
            assert_eq!(a, b, "step {t} vehicle {i}");
        }
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut w = world(&[(5, 5), (5, 7)], &[], &[]);
    assert_eq!(
        w.step(&[HOLD]).map(|_| ()),
        Err(WorldError::SetpointCount {
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        w.set_vehicle_pose(2, [0.0, 0.0], 0.0),
        Err(WorldError::NoSuchVehicle {
            index: 2,
            vehicles: 2
        })
    );
    assert_eq!(
        w.set_vehicle_pose(0, [f64::NAN, 0.0], 0.0),
        Err(WorldError::NonFinitePose(0))
    );
    assert_eq!(
        w.set_vehicle_pose(0, [0.0, 0.0], f64::INFINITY),
        Err(WorldError::NonFinitePose(0))
    );
    // A NaN setpoint holds.
    let nan = VelocitySetpoint {
        v_north_m_s: f64::NAN,
        v_east_m_s: 1.0,
        yaw_rate_rad_s: f64::NAN,
    };
    let before = w.vehicles()[0].position_ne_m;
    w.step(&[nan, HOLD]).unwrap();
    assert_eq!(w.vehicles()[0].position_ne_m[0], before[0]);
    // Too many vehicles, a radius of a cell, an unplaceable layout.
    let seed = EpisodeSeed::new(LayoutSeed::Train(0), 0);
    let task = TaskConfig::default();
    assert_eq!(
        World::new(&WorldConfig::default(), &task, 0, seed).map(|_| ()),
        Err(WorldError::Vehicles(0))
    );
    assert!(World::new(&WorldConfig::default(), &task, 201, seed).is_err());
    let wide = WorldConfig {
        collision_radius_m: 5.0,
        ..WorldConfig::default()
    };
    match World::new(&wide, &task, 2, seed) {
        Err(WorldError::Config(invalid)) => assert_eq!(invalid.key, "world.collision_radius_m"),
        other => panic!("{other:?}"),
    }
    let mut crowded = WorldConfig::default();
    crowded.layout.victims = 1000;
    assert!(matches!(
        World::new(&crowded, &task, 2, seed),
        Err(WorldError::Layout(_))
    ));
}

#[test]
fn shadow_zones_come_from_the_true_positions() {
    let mut config = WorldConfig::default();
    config.layout.scenario = super::config::Scenario::ShadowZones;
    let seed = EpisodeSeed::new(LayoutSeed::Test(1), 0);
    let mut w = World::new(&config, &TaskConfig::default(), 2, seed).unwrap();
    assert!(!w.is_shadowed(0), "the starts are beside the CP");
    // Behind the building at rows 4..7, columns 12..15 (seen from the CP east of the area).
    w.set_vehicle_pose(0, [27.5, 52.5], 0.0).unwrap();
    assert!(w.is_shadowed(0));
    assert!(!w.is_shadowed(1));
    assert!(!w.is_shadowed(9));
}

#[test]
fn stepping_does_not_grow_buffers() {
    // A proxy for "no allocation per step": every per-step buffer keeps its capacity.
    let seed = EpisodeSeed::new(LayoutSeed::Train(3), 0);
    let mut w = World::new(&WorldConfig::default(), &TaskConfig::default(), 6, seed).unwrap();
    let before = w.last_outcome().uavs.capacity();
    for _ in 0..50 {
        w.step(&[go(1.0, -1.0); 6]).unwrap();
    }
    assert_eq!(w.last_outcome().uavs.capacity(), before);
    assert_eq!(w.last_outcome().uavs.len(), 6);
}

/// Every reading's vehicle channel is what all pairs of cells say.
fn assert_readings_match_all_pairs(w: &World, range: i32, context: &str) {
    let spec = *w.spec();
    let cells: Vec<Cell> = w
        .vehicles()
        .iter()
        .map(|v| spec.cell_unbounded(v.position_ne_m))
        .collect();
    for (i, &center) in cells.iter().enumerate() {
        let reading = w.reading(i).unwrap();
        for dn in -range..=range {
            for de in -range..=range {
                let here = Cell::new(center.row.saturating_add(dn), center.col.saturating_add(de));
                let other = cells.iter().enumerate().any(|(j, &c)| j != i && c == here);
                assert_eq!(
                    reading.vehicle_at(dn, de),
                    Some(other),
                    "{context}, vehicle {i}, offset ({dn}, {de})"
                );
            }
        }
    }
}

/// Small teams compare every pair, large teams count vehicles per cell: either way every
/// reading's vehicle channel is what all pairs say, step after step, in a crowd that collides
/// (the contacts' spatial hash is checked against all pairs in `collisions`).
#[test]
fn every_team_senses_what_all_pairs_say() {
    let task = TaskConfig::default();
    let range = i32::from(task.observation.vehicle_range_cells);
    let scaler = ActionScaler::new(&task);
    for n in [6, 40, 80] {
        let seed = EpisodeSeed::new(LayoutSeed::Train(4), 2);
        let mut w = World::new(&WorldConfig::default(), &task, n, seed).unwrap();
        let mut contacts_seen = 0;
        for t in 0..40 {
            let setpoints = wander(&w, &scaler, t);
            contacts_seen += w.step(&setpoints).unwrap().team.collisions_uav;
            assert_readings_match_all_pairs(&w, range, &format!("{n} UAVs, step {t}"));
        }
        assert!(contacts_seen > 0, "{n} UAVs: the crowd collides");
    }
}

/// Poses set from outside may lie far off the area, where cells saturate: the sensing pairs
/// still see exactly the vehicles within range (no difference of cells wraps).
#[test]
fn far_off_poses_sense_what_all_pairs_say() {
    let task = TaskConfig::default();
    let range = i32::from(task.observation.vehicle_range_cells);
    let seed = EpisodeSeed::new(LayoutSeed::Train(1), 3);
    let mut w = World::new(&WorldConfig::default(), &task, 6, seed).unwrap();
    let poses = [
        [1e12, 1e12],
        [-1e12, -1e12],
        [1e12, -1e12],
        [50.0, 50.0],
        [52.0, 61.0], // two cells east of the one before
        [-1e12, 1e12],
    ];
    for (i, p) in poses.into_iter().enumerate() {
        w.set_vehicle_pose(i, p, 0.0).unwrap();
    }
    w.evaluate_step().unwrap();
    assert_readings_match_all_pairs(&w, range, "far off");
    assert_eq!(w.reading(3).unwrap().vehicle_at(0, 2), Some(true));
    // Their observations build too: off the area every obstacle cell is set.
    let builder = ObservationBuilder::new(&task);
    let mut out = vec![f32::NAN; builder.layout().len()];
    for i in 0..6 {
        builder
            .write(&w.observation_input(i).unwrap(), &mut out)
            .unwrap();
        assert!(out.iter().all(|x| x.is_finite()), "vehicle {i}");
    }
    assert_eq!(w.reading(0).unwrap().obstacle_row(0).count_ones(), 7);
}
