//! The random-walk baseline: each UAV keeps a random direction at full speed for a random
//! number of decision steps, then picks a new one.
//!
//! # The policy
//!
//! Per UAV, a *leg* is a direction `d`, uniform on the unit circle, and a length `L`, uniform in
//! `min_steps..=max_steps` (default [`DEFAULT_LEG_STEPS`], `3..=10`). For the `L` steps of the
//! leg the UAV's action is
//!
//! ```text
//! a = (d_0, d_1, 0),   |d| = 1
//! ```
//!
//! The direction is drawn without trigonometry: a point `(x, y)` uniform in the square
//! `[-1, 1)^2`, rejected until it lies in the unit disc (and not at its centre), then `d = (x, y) /
//! |(x, y)|`; by the disc's symmetry `d` is uniform on the circle.
//!
//! `a` is a unit vector, so after [`task::ActionScaler`] it flies at exactly `max_speed_m_s` (the
//! scaler's cap maps the unit disc onto the speeds), with yaw rate 0. With
//! `task.action.frame = "world"` the components are (north, east); with `"body"` they are
//! (forward, right), and since the yaw rate is 0 the heading never changes, so the walk is the
//! same kind of walk, turned by the start heading. When a leg is used up the next
//! [`RandomWalk::act`] draws a new leg (a new direction, independent of the old one).
//!
//! [`RandomWalk::redirect`] ends a UAV's leg at once: the episode runner calls it for a UAV
//! that collided, because the kinematic world puts a crashed UAV back where it started the step,
//! and without a new direction it would fly into the same obstacle for the rest of its leg.
//!
//! # Randomness
//!
//! Pure: every draw comes from the generator passed to [`RandomWalk::act`], for each new leg its
//! direction (two uniforms per try, `4 / pi` tries on average) then its length, in UAV index
//! order, and nothing else. The draws are built from `next_u64` (53-bit uniforms, exact
//! rejection for the length), as `world::seeds` does, so a `rand` upgrade cannot change a
//! recorded walk. [`rng`] gives the lab's stream for a run seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use task::ActionScaler;
use task::action::ACTION_DIM;
use world::{World, WorldError};

use crate::episode::{Recording, run};

/// Default range of leg lengths, decision steps.
pub const DEFAULT_LEG_STEPS: (u32, u32) = (3, 10);

/// Domain word of the random-walk stream ("RNDWLK").
const DOMAIN_RANDOM_WALK: u64 = 0x524e_4457_4c4b;

/// The random-walk stream of run seed `seed`: a ChaCha8 generator keyed
/// `[domain, seed, 0, 0]` (little-endian words), a stream no other lab or world stream uses.
pub fn rng(seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&DOMAIN_RANDOM_WALK.to_le_bytes());
    key[8..16].copy_from_slice(&seed.to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

/// Leg lengths that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("random-walk legs of {min}..={max} steps; need 1 <= min <= max")]
pub struct BadLegSteps {
    /// Shortest leg asked for.
    pub min: u32,
    /// Longest leg asked for.
    pub max: u32,
}

/// One UAV's current leg.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Leg {
    action: [f32; ACTION_DIM],
    /// Steps of the leg still to fly; 0: draw a new leg at the next `act`.
    steps_left: u32,
}

/// The random walk of a team (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct RandomWalk {
    legs: Vec<Leg>,
    min_steps: u32,
    max_steps: u32,
}

impl RandomWalk {
    /// A walk for `agents` UAVs with legs of [`DEFAULT_LEG_STEPS`].
    pub fn new(agents: usize) -> Self {
        let (min, max) = DEFAULT_LEG_STEPS;
        Self {
            legs: vec![Leg::default(); agents],
            min_steps: min,
            max_steps: max,
        }
    }

    /// A walk for `agents` UAVs with legs of `min_steps..=max_steps` steps.
    pub fn with_leg_steps(
        agents: usize,
        min_steps: u32,
        max_steps: u32,
    ) -> Result<Self, BadLegSteps> {
        if min_steps == 0 || min_steps > max_steps {
            return Err(BadLegSteps {
                min: min_steps,
                max: max_steps,
            });
        }
        Ok(Self {
            legs: vec![Leg::default(); agents],
            min_steps,
            max_steps,
        })
    }

    /// Number of UAVs.
    pub fn agents(&self) -> usize {
        self.legs.len()
    }

    /// Leg lengths, `(min, max)` steps.
    pub fn leg_steps(&self) -> (u32, u32) {
        (self.min_steps, self.max_steps)
    }

    /// Forgets every leg (a new episode): the next [`Self::act`] draws new ones for all.
    pub fn reset(&mut self) {
        self.legs.fill(Leg::default());
    }

    /// Ends UAV `agent`'s leg: its next action starts a new direction (out of range: ignored).
    pub fn redirect(&mut self, agent: usize) {
        if let Some(leg) = self.legs.get_mut(agent) {
            leg.steps_left = 0;
        }
    }

    /// Writes this step's action of UAV `i` into `actions[i]`, for every UAV that has a slot
    /// (`min(agents, actions.len())` of them), drawing new legs from `rng` where a leg ended.
    pub fn act(&mut self, rng: &mut impl Rng, actions: &mut [[f32; ACTION_DIM]]) {
        let (min, max) = (self.min_steps, self.max_steps);
        for (leg, out) in self.legs.iter_mut().zip(actions) {
            if leg.steps_left == 0 {
                let [x, y] = direction(rng);
                leg.action = [x as f32, y as f32, 0.0];
                leg.steps_left = between(rng, min, max);
            }
            leg.steps_left -= 1;
            *out = leg.action;
        }
    }
}

/// Runs `world` to the horizon with `walk`, drawing from `rng`; a UAV that collided in the last
/// step is redirected (see [`RandomWalk::redirect`]).
pub fn run_random_walk(
    world: &mut World,
    scaler: &ActionScaler,
    walk: &mut RandomWalk,
    rng: &mut impl Rng,
) -> Result<Recording, WorldError> {
    run(world, scaler, |world, actions| {
        for (i, u) in world.last_outcome().uavs.iter().enumerate() {
            if u.collisions() > 0 {
                walk.redirect(i);
            }
        }
        walk.act(rng, actions);
    })
}

/// A unit vector uniform on the circle, by rejection from the square (see the module docs).
fn direction(rng: &mut impl Rng) -> [f64; 2] {
    loop {
        let x = 2.0 * unit(rng) - 1.0;
        let y = 2.0 * unit(rng) - 1.0;
        let r2 = x * x + y * y;
        if r2 <= 1.0 && r2 > 1e-12 {
            let r = r2.sqrt();
            return [x / r, y / r];
        }
    }
}

/// A uniform draw in `[0, 1)` with 53 random bits.
fn unit(rng: &mut impl Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform integer in `lo..=hi` (`lo <= hi`), by rejection, so exactly uniform.
fn between(rng: &mut impl Rng, lo: u32, hi: u32) -> u32 {
    let n = u64::from(hi - lo) + 1;
    // The largest multiple of n that fits in a u64, minus one; draws above it are rejected.
    let zone = u64::MAX - (u64::MAX % n + 1) % n;
    loop {
        let x = rng.next_u64();
        if x <= zone {
            return lo + (x % n) as u32;
        }
    }
}

#[cfg(test)]
mod tests {
    use task::{ActionScaler, TaskConfig};

    use super::*;

    fn run(seed: u64, agents: usize, steps: usize) -> Vec<Vec<[f32; ACTION_DIM]>> {
        let mut walk = RandomWalk::new(agents);
        let mut rng = rng(seed);
        let mut actions = vec![[0.0; ACTION_DIM]; agents];
        (0..steps)
            .map(|_| {
                walk.act(&mut rng, &mut actions);
                actions.clone()
            })
            .collect()
    }

    #[test]
    fn same_seed_same_walk_other_seed_other_walk() {
        assert_eq!(run(7, 6, 200), run(7, 6, 200));
        assert_ne!(run(7, 6, 200), run(8, 6, 200));
        // The UAVs do not walk in lockstep.
        let walk = run(7, 6, 1);
        assert_ne!(walk[0][0], walk[0][1]);
    }

    #[test]
    fn actions_are_unit_directions_in_range_at_full_speed() {
        let scaler = ActionScaler::new(&TaskConfig::default());
        let max = scaler.config().max_speed_m_s;
        for step in run(3, 6, 500) {
            for a in step {
                assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)), "{a:?}");
                assert_eq!(a[2], 0.0, "no yaw");
                let norm = f64::from(a[0]).hypot(f64::from(a[1]));
                assert!((norm - 1.0).abs() < 1e-6, "{a:?}");
                let s = scaler.scale(a, 0.0, [0.0; 2]);
                assert!(!s.clamped && s.nan_components == 0);
                assert!((s.setpoint.speed_m_s() - max).abs() < 1e-5, "{s:?}");
            }
        }
    }

    #[test]
    fn legs_last_min_to_max_steps_then_the_direction_changes() {
        let (min, max) = DEFAULT_LEG_STEPS;
        let walk = run(11, 4, 2_000);
        for agent in 0..4 {
            let mut lengths = Vec::new();
            let mut current = 1;
            for t in 1..walk.len() {
                if walk[t][agent] == walk[t - 1][agent] {
                    current += 1;
                } else {
                    lengths.push(current);
                    current = 1;
                }
            }
            // Every completed leg (a new direction is never the old one, almost surely) lasts
            // min..=max steps, and every length occurs.
            assert!(lengths.len() > 100, "agent {agent}: {} legs", lengths.len());
            assert!(
                lengths.iter().all(|l| (min..=max).contains(l)),
                "{lengths:?}"
            );
            for l in min..=max {
                assert!(lengths.contains(&l), "agent {agent}: no leg of {l} steps");
            }
        }
    }

    #[test]
    fn directions_are_uniform_on_the_circle() {
        // Each leg's direction, binned into 16 equal sectors: uniform within a few percent.
        let mut rng = rng(5);
        let n = 64_000;
        let mut sectors = [0u32; 16];
        for _ in 0..n {
            let [x, y] = direction(&mut rng);
            assert!((x.hypot(y) - 1.0).abs() < 1e-12);
            let angle = y.atan2(x).rem_euclid(std::f64::consts::TAU);
            sectors[((angle / std::f64::consts::TAU * 16.0) as usize).min(15)] += 1;
        }
        let expected = f64::from(n) / 16.0;
        for s in sectors {
            assert!((f64::from(s) / expected - 1.0).abs() < 0.06, "{sectors:?}");
        }
    }

    #[test]
    fn redirect_and_reset_start_new_legs() {
        let mut walk = RandomWalk::with_leg_steps(2, 50, 50).unwrap();
        let mut rng = rng(1);
        let mut a = [[0.0; ACTION_DIM]; 2];
        walk.act(&mut rng, &mut a);
        let first = a;
        walk.act(&mut rng, &mut a);
        assert_eq!(a, first, "a 50-step leg keeps its direction");
        walk.redirect(1);
        walk.redirect(99); // ignored
        walk.act(&mut rng, &mut a);
        assert_eq!(a[0], first[0]);
        assert_ne!(a[1], first[1], "redirected");
        let before_reset = a;
        walk.reset();
        walk.act(&mut rng, &mut a);
        assert_ne!(a[0], before_reset[0]);
        assert_ne!(a[1], before_reset[1]);
    }

    #[test]
    fn bad_leg_lengths_are_refused() {
        assert_eq!(
            RandomWalk::with_leg_steps(1, 0, 3),
            Err(BadLegSteps { min: 0, max: 3 })
        );
        assert!(RandomWalk::with_leg_steps(1, 4, 3).is_err());
        assert_eq!(
            RandomWalk::with_leg_steps(1, 2, 2).unwrap().leg_steps(),
            (2, 2)
        );
        assert_eq!(RandomWalk::new(3).agents(), 3);
    }
}

/// The random walk as an evaluation [`crate::eval::TeamPolicy`]: a collision ends the UAV's leg;
/// episode `k` draws from `rng(seed ^ k)`.
#[derive(Debug)]
pub struct RandomWalkTeam {
    walk: RandomWalk,
    seed: u64,
    rng: ChaCha8Rng,
}

impl RandomWalkTeam {
    /// A walk for `agents` UAVs seeded by `seed`.
    pub fn new(agents: usize, seed: u64) -> Self {
        Self {
            walk: RandomWalk::new(agents),
            seed,
            rng: rng(seed),
        }
    }
}

impl crate::eval::TeamPolicy for RandomWalkTeam {
    fn name(&self) -> String {
        "random_walk".to_owned()
    }

    fn agents(&self) -> usize {
        self.walk.agents()
    }

    fn begin_episode(&mut self, episode: u64, _world: &world::World) {
        self.walk.reset();
        self.rng = rng(msg::link::splitmix64(self.seed ^ episode));
    }

    fn act(&mut self, world: &world::World, actions: &mut [[f32; ACTION_DIM]]) {
        if world.steps() > 0 {
            for (i, u) in world.last_outcome().uavs.iter().enumerate() {
                if u.collisions() > 0 {
                    self.walk.redirect(i);
                }
            }
        }
        self.walk.act(&mut self.rng, actions);
    }
}
