//! Fixed workloads for `lab bench --only actor`: built here, timed there (this crate reads no
//! clock). The ignored test at the bottom is the measurement quoted in the crate docs:
//! `cargo test --release -p policy -- --ignored --nocapture timings`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::actor::{Actor, ActorTape};
use crate::config::NetConfig;
use crate::frozen::FrozenActor;
use crate::random;
use crate::simd::SimdLevel;

/// One UAV's actor at batch 1: random weights and a random `(o, a_c)`, all from `seed`.
#[derive(Debug, Clone)]
pub struct ActorForwardBench {
    actor: Actor,
    frozen: FrozenActor,
    tape: ActorTape,
    obs: Vec<f32>,
    coord: Vec<f32>,
}

impl ActorForwardBench {
    /// The actor `cfg` describes, for `obs_dim` observations (155 for the default task),
    /// `cfg.coord_dim` coordination inputs and `action_dim` actions (3).
    pub fn new(cfg: &NetConfig, obs_dim: usize, action_dim: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = cfg.build_actor(obs_dim, cfg.coord_dim, action_dim, &mut rng);
        let obs = (0..obs_dim)
            .map(|_| random::uniform(&mut rng, -1.0, 1.0))
            .collect();
        let coord = (0..cfg.coord_dim)
            .map(|_| random::uniform(&mut rng, -1.0, 1.0))
            .collect();
        Self {
            frozen: actor.freeze(),
            actor,
            tape: ActorTape::default(),
            obs,
            coord,
        }
    }

    /// Input width `obs_dim + coord_dim` (`actor_input_dim` in the bench report).
    pub fn input_dim(&self) -> usize {
        let d = self.actor.dims();
        d.obs + d.coord
    }

    /// Output width (`action_dim` in the bench report).
    pub fn action_dim(&self) -> usize {
        self.actor.dims().action
    }

    /// The SIMD level the batch-1 kernels use on this CPU.
    pub fn simd_level(&self) -> SimdLevel {
        self.frozen.simd_level()
    }

    /// One decision through [`FrozenActor::act`], the onboard path (`actor_forward_b1_us`);
    /// returns the first action value so the work cannot be optimised away.
    pub fn run_frozen(&mut self) -> f32 {
        self.frozen.act(&self.obs, &self.coord)[0]
    }

    /// One batch-1 [`Actor::forward`], the training path (keeps the tape for backward).
    pub fn run_training(&mut self) -> f32 {
        self.actor
            .forward(&self.obs, &self.coord, 1, &mut self.tape)[0]
    }
}

#[cfg(test)]
mod tests {
    use std::hint::black_box;
    use std::time::Instant;

    use super::*;
    use crate::actor::ActorWrt;
    use crate::adam::Adam;
    use crate::critic::{CriticTape, CriticWrt};
    use crate::gradcheck::random_vec;
    use crate::network::Network;
    use crate::target::soft_update;

    /// Best per-call time over many short samples (robust to other processes on the cores).
    fn best_us(reps: usize, mut f: impl FnMut() -> f32) -> f64 {
        for _ in 0..reps {
            black_box(f());
        }
        let mut best = f64::MAX;
        for _ in 0..200 {
            let t = Instant::now();
            for _ in 0..reps {
                black_box(f());
            }
            best = best.min(t.elapsed().as_secs_f64() * 1e6 / reps as f64);
        }
        best
    }

    fn median_us(samples: usize, mut f: impl FnMut() -> f32) -> f64 {
        let mut v: Vec<f64> = (0..samples)
            .map(|_| {
                let t = Instant::now();
                black_box(f());
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    #[test]
    fn bench_workload_runs() {
        let mut b = ActorForwardBench::new(&NetConfig::default(), 151, 3, 1);
        assert_eq!((b.input_dim(), b.action_dim()), (159, 3));
        assert!((b.run_frozen() - b.run_training()).abs() < 1e-5);
    }

    /// Prints the timings quoted in the crate docs; run in release, alone on the machine.
    #[test]
    #[ignore = "timing, run with --release --ignored --nocapture"]
    fn timings() {
        let cfg = NetConfig::default();
        let mut b = ActorForwardBench::new(&cfg, 151, 3, 1);
        println!("detected SIMD level: {}", SimdLevel::detect().name());
        for level in [SimdLevel::Portable, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
            let mut f = b.actor.freeze().with_simd_level(level);
            let (obs, coord) = (b.obs.clone(), b.coord.clone());
            let best = best_us(2000, || f.act(&obs, &coord)[0]);
            let med = median_us(20_000, || f.act(&obs, &coord)[0]);
            println!(
                "frozen actor b1 [{}]: best {best:.2} us, median {med:.2} us",
                f.simd_level().name()
            );
        }
        let best = best_us(2000, || b.run_training());
        let med = median_us(20_000, || b.run_training());
        println!(
            "Actor::forward b1 (rows kernel, {}): best {best:.2} us, median {med:.2} us",
            SimdLevel::detect().name()
        );

        // One agent's DDPG-style update at minibatch 128 (critic eq. 6-7, actor eq. 2, soft updates).
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (obs_dim, k, n) = (151, cfg.coord_dim, cfg.batch_size);
        let mut actor = cfg.build_actor(obs_dim, k, 3, &mut rng);
        let mut critic = cfg.build_critic(obs_dim, 3, &mut rng);
        let mut actor_t = actor.clone();
        let mut critic_t = critic.clone();
        let (mut a_opt, mut c_opt) = (
            Adam::for_network(cfg.actor_adam, &actor),
            Adam::for_network(cfg.critic_adam, &critic),
        );
        let (mut ag, mut cg) = (actor.zero_gradients(), critic.zero_gradients());
        let (mut at, mut ct) = (ActorTape::default(), CriticTape::default());
        let obs = random_vec(&mut rng, n * obs_dim, 1.0);
        let next_obs = random_vec(&mut rng, n * obs_dim, 1.0);
        let coord = random_vec(&mut rng, n * k, 1.0);
        let act = random_vec(&mut rng, n * 3, 1.0);
        let reward = random_vec(&mut rng, n, 1.0);
        let mut update = || {
            let a2 = actor_t.forward(&next_obs, &coord, n, &mut at).to_vec();
            let q2 = critic_t.forward(&next_obs, &a2, n, &mut ct).to_vec();
            let q = critic.forward(&obs, &act, n, &mut ct).to_vec();
            let dq: Vec<f32> = (0..n)
                .map(|i| 2.0 * (q[i] - (reward[i] + cfg.gamma * q2[i])) / n as f32)
                .collect();
            cg.zero();
            critic.backward(&mut ct, &dq, Some(&mut cg), CriticWrt::Params);
            c_opt.step_network(&mut critic, &cg);
            let a = actor.forward(&obs, &coord, n, &mut at).to_vec();
            critic.forward(&obs, &a, n, &mut ct);
            let d_q = vec![-1.0 / n as f32; n];
            let da = critic
                .backward(&mut ct, &d_q, None, CriticWrt::Action)
                .action
                .to_vec();
            ag.zero();
            actor.backward(&mut at, &da, Some(&mut ag), ActorWrt::Params);
            a_opt.step_network(&mut actor, &ag);
            soft_update(&mut actor_t, &actor, cfg.tau);
            soft_update(&mut critic_t, &critic, cfg.tau);
            q[0]
        };
        let med = median_us(200, &mut update);
        println!(
            "one agent's DDPG update at batch {n}: median {:.2} ms; 6 agents on one core: {:.1} ms",
            med / 1e3,
            6.0 * med / 1e3
        );

        // The CP's set high-level policy over 200 UAVs (the `lab bench --only cp` step), back to
        // back and after 100 ms idle (the CP's rhythm at 10 Hz: cold caches).
        let mut set_cfg = cfg.clone();
        set_cfg.high_level = crate::high_level::HighLevelVariant::Set;
        let uavs = 200;
        let policy = set_cfg.build_high_level(obs_dim, uavs, &mut rng);
        let obs = random_vec(&mut rng, uavs * obs_dim, 1.0);
        let mut tape = crate::high_level::HighLevelTape::default();
        let mut forward = || policy.forward(&obs, 1, uavs, &mut tape)[0];
        let hot = median_us(200, &mut forward);
        let mut idle: Vec<f64> = (0..30)
            .map(|_| {
                std::thread::sleep(std::time::Duration::from_millis(100));
                let t = Instant::now();
                black_box(forward());
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        idle.sort_by(f64::total_cmp);
        println!(
            "set high-level forward, {uavs} UAVs: median {hot:.0} us back to back, {:.0} us after 100 ms idle",
            idle[idle.len() / 2]
        );
    }
}
