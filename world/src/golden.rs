//! A behaviour fingerprint of the whole env-step: seeded multi-episode rollouts of 6 UAVs
//! (collisions and resets included) whose every step's observations, rewards, counts and
//! vehicle states go into one digest, checked against values recorded from the code before
//! the speed work. Any optimisation of the world step or the observation builder must keep
//! them bit-identical.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use task::action::ActionScaler;
use task::config::{Frame, GridChannels, TaskConfig};
use task::observation::ObservationBuilder;

use super::config::{CollisionResponse, WorldConfig};
use super::episode::World;
use super::seeds::{EpisodeSeed, LayoutSeed};

/// 64-bit FNV-1a over the bit patterns of everything fed to it.
struct Digest(u64);

impl Digest {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn u64(&mut self, x: u64) {
        for b in x.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    fn f64(&mut self, x: f64) {
        self.u64(x.to_bits());
    }

    fn f32(&mut self, x: f32) {
        self.u64(u64::from(x.to_bits()));
    }
}

/// What a rollout saw besides its digest (to check it exercised collisions and resets).
#[derive(Debug, Default)]
struct Seen {
    resets: u32,
    collisions_uav: u32,
    collisions_obstacle: u32,
    victims: u32,
}

/// `steps` env-steps of a seeded random policy (new random action with probability 1/4, or
/// after a collision), resetting onto the next training layout at the horizon; the digest of
/// every step's observations, outcome and vehicle states.
fn rollout(world: &WorldConfig, task: &TaskConfig, steps: u32) -> (u64, Seen) {
    let agents = 6;
    let mut w = World::new(
        world,
        task,
        agents,
        EpisodeSeed::new(LayoutSeed::Train(0), 3),
    )
    .unwrap();
    let scaler = ActionScaler::new(task);
    let builder = ObservationBuilder::new(task);
    let len = builder.layout().len();
    let mut obs = vec![0.0f32; agents * len];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut actions = [[0.0f32; 3]; 6];
    let mut digest = Digest::new();
    let mut seen = Seen::default();
    let mut episode = 0;
    for _ in 0..steps {
        for (i, a) in actions.iter_mut().enumerate() {
            if unit() < 0.25 || w.last_outcome().uavs[i].collisions() > 0 {
                *a = [0, 1, 2].map(|_| (unit() * 2.4 - 1.2) as f32);
            }
        }
        let setpoints: Vec<_> = actions
            .iter()
            .zip(w.vehicles())
            .map(|(a, v)| scaler.scale(*a, v.heading_rad, v.position_ne_m).setpoint)
            .collect();
        let outcome = w.step(&setpoints).unwrap();
        for u in &outcome.uavs {
            for x in [
                u.cell.row as u64,
                u.cell.col as u64,
                u.cells_new.into(),
                u.detections.into(),
                u.false_alarms.into(),
                u.victims_new.into(),
                u.collisions_uav.into(),
                u.collisions_obstacle.into(),
            ] {
                digest.u64(x);
            }
            for x in [
                u.terms.explore,
                u.terms.victim,
                u.terms.collision,
                u.reward(),
            ] {
                digest.f32(x);
            }
            seen.collisions_uav += u.collisions_uav;
            seen.collisions_obstacle += u.collisions_obstacle;
        }
        let t = &outcome.team;
        for x in [
            t.step,
            t.cells_new,
            t.cells_explored,
            t.victims_new,
            t.victims_found,
        ] {
            digest.u64(x.into());
        }
        digest.f64(t.reward);
        seen.victims += t.victims_new;
        digest.u64(u64::from(outcome.done));
        if w.is_done() {
            episode += 1;
            seen.resets += 1;
            w.reset(EpisodeSeed::new(LayoutSeed::Train(episode), 3))
                .unwrap();
        }
        for v in w.vehicles() {
            for x in v.position_ne_m.iter().chain(&v.velocity_ne_m_s) {
                digest.f64(*x);
            }
            digest.f64(v.heading_rad);
        }
        for (i, out) in obs.chunks_exact_mut(len).enumerate() {
            builder
                .write(&w.observation_input(i).unwrap(), out)
                .unwrap();
        }
        for &x in &obs {
            digest.f32(x);
        }
    }
    (digest.0, seen)
}

fn short_episodes() -> TaskConfig {
    let mut task = TaskConfig::default();
    task.episode.horizon_steps = 70;
    task
}

fn check(world: &WorldConfig, task: &TaskConfig, golden: u64) {
    let (digest, seen) = rollout(world, task, 400);
    assert!(seen.resets >= 5, "{seen:?}");
    assert!(
        seen.collisions_uav > 0 && seen.collisions_obstacle > 0,
        "{seen:?}"
    );
    assert!(seen.victims > 0, "{seen:?}");
    assert_eq!(digest, golden, "digest {digest:#018x} ({seen:?})");
}

/// The bench's configuration: the defaults (world frame, full grid, bang-bang velocity).
#[test]
fn the_default_rollout_is_unchanged() {
    check(
        &WorldConfig::default(),
        &short_episodes(),
        0x10f5_722b_298c_a64b,
    );
}

/// The other paths: body frame with the coarse channel and a wider footprint, a first-order
/// velocity loop with actuation delay, fly-on collisions.
#[test]
fn the_body_frame_first_order_rollout_is_unchanged() {
    let mut task = short_episodes();
    task.observation.frame = Frame::Body;
    task.observation.channels = GridChannels::FullCoarse;
    task.observation.grid_side = 9;
    task.action.frame = Frame::Body;
    task.footprint_radius_cells = 1;
    let mut world = WorldConfig::default();
    world.kinematics.max_accel_m_s2 = 9.8;
    world.kinematics.velocity_gain_per_s = 1.8;
    world.kinematics.actuation_delay_s = 0.3;
    world.kinematics.collision_response = CollisionResponse::FlyOn;
    check(&world, &task, 0x43be_7bbe_fe03_0d8f);
}

/// The paper's obstacle-only grid.
#[test]
fn the_obstacles_only_rollout_is_unchanged() {
    let mut task = short_episodes();
    task.observation.channels = GridChannels::ObstaclesOnly;
    check(&WorldConfig::default(), &task, 0xfc24_f788_07e5_1476);
}
