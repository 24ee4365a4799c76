//! Learner unit tests on small networks (HMAAC here; the baselines in `maac_tests.rs` and
//! `reinforce_tests.rs`), and the helpers they share.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::config::NetConfig;
use crate::dense::Init;
use crate::high_level::HighLevelVariant;
use crate::network::Network;
use crate::random;
use crate::replay::Transition;

const OBS: usize = 6;
const ACT: usize = 3;
const K: usize = 2;

pub(super) fn small_config() -> NetConfig {
    NetConfig {
        actor_hidden: vec![16, 16],
        critic_state_hidden: vec![8],
        critic_action_hidden: vec![8],
        critic_hidden: vec![16],
        high_level_hidden: vec![16, 16],
        set_encoder_hidden: vec![8],
        set_head_hidden: vec![8],
        coord_dim: K,
        replay_capacity: 64,
        batch_size: 16,
        critic_final_init: Init::Torch,
        ..NetConfig::default()
    }
}

pub(super) fn rand_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| random::uniform(rng, -1.0, 1.0)).collect()
}

/// A fresh directory under the system temp dir with a unique name, removed on drop.
pub(super) struct TestDir(pub(super) PathBuf);

impl TestDir {
    pub(super) fn new(tag: &str) -> Self {
        static N: AtomicU64 = AtomicU64::new(0);
        let dir = std::env::temp_dir().join(format!(
            "policy-learner-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The bits of a parameter vector (for exact comparisons that also tell `-0.0` from `0.0`).
pub(super) fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// A learner whose buffer holds `rows` random transitions.
fn filled(seed: u64, rows: usize) -> (UavLearner, ChaCha8Rng) {
    filled_with(&small_config(), seed, rows)
}

/// [`filled`] with another config.
fn filled_with(config: &NetConfig, seed: u64, rows: usize) -> (UavLearner, ChaCha8Rng) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut l = UavLearner::new(config, OBS, ACT, &mut rng);
    for i in 0..rows {
        let (o, a, c) = (
            rand_vec(&mut rng, OBS),
            rand_vec(&mut rng, ACT),
            rand_vec(&mut rng, K),
        );
        let (o2, c2) = (rand_vec(&mut rng, OBS), rand_vec(&mut rng, K));
        let reward = o[0] - a[1].abs();
        l.store(&Transition {
            obs: &o,
            action: &a,
            coord: &c,
            reward,
            next_obs: &o2,
            next_coord: &c2,
            done: i % 7 == 0,
        });
    }
    (l, rng)
}

#[test]
fn critic_td_loss_falls_on_a_fixed_replay_set() {
    let (mut l, mut rng) = filled(1, 32);
    let fixed = l.replay().sample(32, &mut ChaCha8Rng::seed_from_u64(99));
    let before = l.td_loss(&fixed);
    assert!(l.update(&mut rng).is_some());
    for _ in 0..300 {
        l.update(&mut rng);
    }
    let after = l.td_loss(&fixed);
    assert!(after.is_finite());
    assert!(after < 0.5 * before, "TD loss {before} -> {after}");
}

#[test]
fn no_update_until_the_buffer_holds_a_batch() {
    let (mut l, mut rng) = filled(2, 15);
    let params = l.actor().params().to_vec();
    assert!(l.update(&mut rng).is_none());
    assert_eq!(l.actor().params(), &params[..]);
    let (mut l, mut rng) = filled(2, 16);
    assert!(l.update(&mut rng).is_some());
}

#[test]
fn actor_step_increases_q_with_the_critic_fixed() {
    let (mut l, mut rng) = filled(3, 32);
    let b = l.replay().sample(32, &mut rng);
    let critic = l.critic().clone();
    let before = l.mean_q(&b.obs, &b.coord, b.size);
    for _ in 0..20 {
        l.actor_step_on(&b);
    }
    assert_eq!(
        l.critic(),
        &critic,
        "the actor step must not touch the critic"
    );
    let after = l.mean_q(&b.obs, &b.coord, b.size);
    assert!(after > before, "mean Q {before} -> {after}");
}

#[test]
fn target_update_is_the_polyak_average() {
    let (mut l, mut rng) = filled(4, 32);
    // Move the online nets away from the targets first.
    for _ in 0..3 {
        l.update(&mut rng);
    }
    let (ta, tc) = (l.target_actor().clone(), l.target_critic().clone());
    l.update(&mut rng);
    let tau = small_config().tau;
    for ((t, &old), &o) in l
        .target_actor()
        .params()
        .iter()
        .zip(ta.params())
        .zip(l.actor().params())
    {
        assert_eq!(*t, tau * o + (1.0 - tau) * old);
    }
    for ((t, &old), &o) in l
        .target_critic()
        .params()
        .iter()
        .zip(tc.params())
        .zip(l.critic().params())
    {
        assert_eq!(*t, tau * o + (1.0 - tau) * old);
    }
    assert_ne!(l.target_actor().params(), ta.params());
}

#[test]
fn act_is_clamped_and_noise_only_when_exploring() {
    let (mut l, mut rng) = filled(5, 0);
    let o = rand_vec(&mut rng, OBS);
    let c = rand_vec(&mut rng, K);
    let greedy = l.act(&o, &c, false, &mut rng);
    assert_eq!(greedy, l.act(&o, &c, false, &mut rng));
    for _ in 0..50 {
        let a = l.act(&o, &c, true, &mut rng);
        assert_eq!(a.len(), ACT);
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
    }
    assert_ne!(greedy, l.act(&o, &c, true, &mut rng));
    assert_eq!(l.coord_gradient(&o, &c).len(), K);
}

#[test]
fn same_seed_same_bits() {
    let run = || {
        let (mut l, mut rng) = filled(6, 40);
        let o = rand_vec(&mut rng, OBS);
        let c = rand_vec(&mut rng, K);
        let mut acts = Vec::new();
        for _ in 0..10 {
            l.update(&mut rng);
            acts.push(l.act(&o, &c, true, &mut rng));
        }
        let g = l.coord_gradient(&o, &c);
        let mut cp = CpLearner::new(&small_config(), OBS, 2, 4, &mut rng);
        let obs = [o.clone(), rand_vec(&mut rng, OBS)];
        let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
        cp.coordinate((0, 0), &refs);
        assert!(cp.apply_gradient((0, 0), 1, &g));
        let ac = cp.coordinate((0, 1), &refs);
        (
            l.actor().params().to_vec(),
            l.critic().params().to_vec(),
            acts,
            g,
            cp.policy().params().to_vec(),
            ac,
        )
    };
    let (a, b) = (run(), run());
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.0), bits(&b.0));
    assert_eq!(bits(&a.1), bits(&b.1));
    assert_eq!(a.2, b.2);
    assert_eq!(bits(&a.3), bits(&b.3));
    assert_eq!(bits(&a.4), bits(&b.4));
    assert_eq!(a.5, b.5);
}

fn cp(variant: HighLevelVariant, agents: usize, window: usize) -> (CpLearner, Vec<Vec<f32>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let config = NetConfig {
        high_level: variant,
        ..small_config()
    };
    let cp = CpLearner::new(&config, OBS, agents, window, &mut rng);
    let obs = (0..agents).map(|_| rand_vec(&mut rng, OBS)).collect();
    (cp, obs)
}

#[test]
fn cp_refuses_a_gradient_for_an_evicted_step() {
    let (mut cp, obs) = cp(HighLevelVariant::Flat, 3, 2);
    let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
    for step in 0..3 {
        let ac = cp.coordinate((5, step), &refs);
        assert_eq!(ac.len(), 3);
        assert!(ac.iter().all(|a| a.len() == K));
    }
    let before = cp.policy().params().to_vec();
    assert!(!cp.is_cached((5, 0)));
    assert!(!cp.apply_gradient((5, 0), 0, &[1.0, 0.0]));
    assert!(!cp.apply_gradient((4, 2), 0, &[1.0, 0.0]), "other episode");
    assert_eq!(
        cp.policy().params(),
        &before[..],
        "a refused gradient changes nothing"
    );
    assert_eq!((cp.applied(), cp.dropped()), (0, 2));
    assert!(cp.apply_gradient((5, 1), 2, &[1.0, 0.0]));
    assert!(cp.apply_gradient((5, 2), 0, &[1.0, 0.0]));
    assert!(
        !cp.apply_gradient((5, 2), 3, &[1.0, 0.0]),
        "no such UAV in that step"
    );
    assert_eq!((cp.applied(), cp.dropped()), (2, 3));
}

#[test]
fn a_gradient_saying_more_ac0_is_better_raises_ac0() {
    for variant in [HighLevelVariant::Flat, HighLevelVariant::Set] {
        let (mut cp, obs) = cp(variant, 3, 8);
        let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
        let uav = 1;
        let before = cp.coordinate((0, 0), &refs)[uav].clone();
        for step in 0..10 {
            let key = (0, step);
            cp.coordinate(key, &refs);
            assert!(cp.apply_gradient(key, uav, &[1.0, 0.0]));
        }
        let after = cp.coordinate((0, 99), &refs)[uav].clone();
        assert!(
            after[0] > before[0] + 1e-3,
            "{variant:?}: a_c[0] {} -> {}",
            before[0],
            after[0]
        );
    }
}

#[test]
fn the_team_map_tail_of_a_c_gets_no_gradient() {
    use crate::config::{CoordContext, TEAM_MAP_CONTEXT_DIMS};
    let k = TEAM_MAP_CONTEXT_DIMS + 2;
    let config = NetConfig {
        coord_dim: k,
        coord_context: CoordContext::TeamMap,
        ..small_config()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut cp = CpLearner::new(&config, OBS, 2, 8, &mut rng);
    let obs: Vec<Vec<f32>> = (0..2).map(|_| rand_vec(&mut rng, OBS)).collect();
    let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
    let before = cp.policy().params().to_vec();
    // a gradient only on the context tail: accepted, but mu_h does not move
    let mut tail = vec![0.0; k];
    tail[2..].fill(1.0);
    cp.coordinate((0, 0), &refs);
    assert!(cp.apply_gradient((0, 0), 0, &tail));
    assert_eq!(cp.policy().params(), &before[..]);
    // one on the learned head moves it
    let mut head = vec![0.0; k];
    head[0] = 1.0;
    cp.coordinate((0, 1), &refs);
    assert!(cp.apply_gradient((0, 1), 0, &head));
    assert_ne!(cp.policy().params(), &before[..]);
}

/// The deployed CP back-propagates a step as soon as every UAV's gradient is in: the Adam step
/// that follows moves `mu_h` as the decision step's own backward would (up to float order).
#[test]
fn a_complete_step_flushed_early_takes_the_same_adam_step() {
    let (mut early, obs) = cp(HighLevelVariant::Flat, 3, 8);
    let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
    let mut late = early.clone();
    for c in [&mut early, &mut late] {
        c.coordinate((0, 0), &refs);
        c.coordinate((0, 1), &refs);
    }
    let grads = [[1.0, 0.5], [0.0, -1.0], [0.25, 0.25]];
    for (uav, g) in grads.iter().enumerate() {
        assert!(early.accumulate_gradient((0, 0), uav, g));
        assert!(late.accumulate_gradient((0, 0), uav, g));
        // complete only with the third
        assert_eq!(early.flush_if_complete((0, 0)), uav == 2, "uav {uav}");
    }
    assert!(!early.flush_if_complete((0, 1)), "nothing pending there");
    assert!(!early.flush_if_complete((9, 9)), "not cached");
    // a late one for step 1 still enters the same Adam step
    assert!(early.accumulate_gradient((0, 1), 1, &[0.5, 0.5]));
    assert!(late.accumulate_gradient((0, 1), 1, &[0.5, 0.5]));
    assert!(early.step() && late.step());
    for (x, y) in early.policy().params().iter().zip(late.policy().params()) {
        assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "{x} vs {y}");
    }
    assert_eq!(early.adam().step_count(), late.adam().step_count());
}

#[test]
fn accumulated_gradients_take_one_step_on_their_sum() {
    let (mut a, obs) = cp(HighLevelVariant::Flat, 3, 8);
    let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
    let mut b = a.clone();
    a.coordinate((0, 0), &refs);
    b.coordinate((0, 0), &refs);
    assert!(!a.step(), "nothing accumulated");
    assert!(a.accumulate_gradient((0, 0), 0, &[1.0, 0.0]));
    assert!(a.accumulate_gradient((0, 0), 2, &[0.0, -1.0]));
    assert!(!a.accumulate_gradient((0, 7), 2, &[0.0, -1.0]));
    assert!(a.step());
    assert_eq!(a.adam().step_count(), 1);
    assert_eq!((a.applied(), a.dropped()), (2, 1));
    // The same as one backward of both rows at once.
    let mut tape = crate::high_level::HighLevelTape::default();
    let input: Vec<f32> = obs.concat();
    b.policy().forward(&input, 1, 3, &mut tape);
    let mut g = b.policy().zero_gradients();
    let d = [-1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    b.policy().backward(&mut tape, &d, &mut g);
    let mut p = b.policy().clone();
    let mut adam = b.adam().clone();
    adam.step_network(&mut p, &g);
    for (x, y) in a.policy().params().iter().zip(p.params()) {
        assert!((x - y).abs() <= 1e-6, "{x} vs {y}");
    }
}

/// The old per-gradient path, kept as the reference: every accepted gradient is its own
/// backward pass (its UAV's rows of `dL/da_c` are `-g`, the others zero) through the tape of its
/// step, summed into one gradient buffer, one Adam step per decision step.
struct PerRowReference {
    policy: crate::high_level::HighLevelPolicy,
    adam: crate::adam::Adam,
    grads: crate::network::Gradients,
    window: usize,
    tapes: std::collections::VecDeque<(StepKey, usize, crate::high_level::HighLevelTape)>,
    pending: bool,
}

impl PerRowReference {
    fn new(cp: &CpLearner, window: usize) -> Self {
        Self {
            policy: cp.policy().clone(),
            adam: cp.adam().clone(),
            grads: cp.policy().zero_gradients(),
            window,
            tapes: std::collections::VecDeque::new(),
            pending: false,
        }
    }

    fn coordinate(&mut self, key: StepKey, obs: &[Vec<f32>]) -> Vec<f32> {
        if self.tapes.len() == self.window {
            self.tapes.pop_front();
        }
        let mut tape = crate::high_level::HighLevelTape::default();
        let out = self
            .policy
            .forward(&obs.concat(), 1, obs.len(), &mut tape)
            .to_vec();
        self.tapes.push_back((key, obs.len(), tape));
        out
    }

    fn accumulate(&mut self, key: StepKey, uav: usize, g: &[f32]) -> bool {
        let Some((_, agents, tape)) = self.tapes.iter_mut().find(|(k, ..)| *k == key) else {
            return false;
        };
        if uav >= *agents {
            return false;
        }
        if !self.pending {
            self.grads.zero();
        }
        let mut d = vec![0.0; *agents * K];
        for (d, g) in d[uav * K..(uav + 1) * K].iter_mut().zip(g) {
            *d = -g;
        }
        self.policy.backward(tape, &d, &mut self.grads);
        self.pending = true;
        true
    }

    fn step(&mut self) {
        if std::mem::take(&mut self.pending) {
            self.adam.step_network(&mut self.policy, &self.grads);
        }
    }
}

/// Largest `|a - b| / max(|b|, 1e-2)` over two parameter (or output) vectors.
fn max_relative_error(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1e-2))
        .fold(0.0, f32::max)
}

#[test]
fn one_backward_per_step_equals_the_sum_of_per_uav_backwards() {
    for variant in [HighLevelVariant::Flat, HighLevelVariant::Set] {
        let agents = 12;
        let window = 3;
        let (mut cp, _) = cp(variant, agents, window);
        let initial = cp.policy().params().to_vec();
        let mut reference = PerRowReference::new(&cp, window);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for t in 0..8u32 {
            // what arrived since the last decision step: a random half of the UAVs for step
            // t - 1, one of them twice, one late one for t - 2 (still cached), one for an
            // evicted step and one for a UAV outside the step (both refused)
            let mut arrivals: Vec<(StepKey, usize, Vec<f32>)> = Vec::new();
            if t >= 1 {
                for uav in 0..agents {
                    if random::uniform(&mut rng, 0.0, 1.0) < 0.5 {
                        arrivals.push(((0, t - 1), uav, rand_vec(&mut rng, K)));
                    }
                }
                arrivals.push(((0, t - 1), 3, rand_vec(&mut rng, K)));
                arrivals.push(((0, t - 1), agents, rand_vec(&mut rng, K)));
            }
            if t >= 2 {
                arrivals.push(((0, t - 2), 5, rand_vec(&mut rng, K)));
            }
            if t >= 4 {
                arrivals.push(((0, t - 4), 0, rand_vec(&mut rng, K)));
            }
            for (key, uav, g) in &arrivals {
                let accepted = cp.accumulate_gradient(*key, *uav, g);
                assert_eq!(
                    accepted,
                    reference.accumulate(*key, *uav, g),
                    "{variant:?} t {t}"
                );
            }
            reference.step();
            let obs: Vec<Vec<f32>> = (0..agents).map(|_| rand_vec(&mut rng, OBS)).collect();
            let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
            let ours = cp.decision_step((0, t), &refs).concat();
            assert_eq!(cp.pending(), 0);
            let theirs = reference.coordinate((0, t), &obs);
            let (p_err, a_err) = (
                max_relative_error(cp.policy().params(), reference.policy.params()),
                max_relative_error(&ours, &theirs),
            );
            assert!(
                p_err <= 1e-6 && a_err <= 1e-6,
                "{variant:?} t {t}: parameters {p_err:e}, a_c {a_err:e}"
            );
        }
        assert_eq!(cp.adam().step_count(), reference.adam.step_count());
        assert_eq!(
            cp.adam().step_count(),
            7,
            "one Adam step per decision step with arrivals"
        );
        assert_eq!(
            cp.dropped(),
            7 + 4,
            "out-of-range (t >= 1) and evicted (t >= 4) refused"
        );
        assert_ne!(
            cp.policy().params(),
            &initial[..],
            "the test moved the parameters"
        );
    }
}

#[test]
fn a_step_leaving_the_window_with_pending_gradients_still_counts() {
    let (mut a, obs) = cp(HighLevelVariant::Set, 3, 1);
    let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
    let mut b = a.clone();
    for cp in [&mut a, &mut b] {
        cp.coordinate((0, 0), &refs);
        assert!(cp.accumulate_gradient((0, 0), 1, &[1.0, -0.5]));
    }
    // `a` evicts step 0 (window 1) before its Adam step; `b` steps first
    a.coordinate((0, 1), &refs);
    assert!(a.step());
    assert!(b.step());
    assert_eq!(a.policy().params(), b.policy().params());
    assert_eq!(a.adam().step_count(), 1);
}

#[test]
fn uav_checkpoint_entries_round_trip() {
    use crate::checkpoint::run::{AgentNames, AgentNet, run_meta};
    let (mut trained, mut rng) = filled(8, 32);
    for _ in 0..2 {
        trained.update(&mut rng);
    }
    let config = small_config();
    let meta = run_meta("hmaac", &config, 1, OBS, 1, "");
    let dir = TestDir::new("uav");
    let path = dir.0.join("ckpt.json");
    let names = AgentNames::new(0);
    let entries = trained.checkpoint_entries(&names);
    let listed: Vec<&str> = entries.iter().map(|e| e.name).collect();
    let want: Vec<String> = AgentNet::ALL
        .iter()
        .map(|&r| crate::checkpoint::run::agent_net_name(0, r))
        .collect();
    assert_eq!(listed, want);
    crate::checkpoint::save(&path, &meta, &entries).unwrap();
    let (mut fresh, _) = filled(9, 0);
    assert_ne!(fresh.actor(), trained.actor());
    crate::checkpoint::load(&path, &meta, &mut fresh.checkpoint_load_entries(&names)).unwrap();
    assert_eq!(fresh.actor(), trained.actor());
    assert_eq!(fresh.critic(), trained.critic());
    assert_eq!(fresh.target_actor(), trained.target_actor());
    assert_eq!(fresh.target_critic(), trained.target_critic());
    assert_eq!(fresh.actor_adam(), trained.actor_adam());
    assert_eq!(fresh.critic_adam(), trained.critic_adam());
}

#[test]
fn update_critic_steps_only_the_critic_and_its_target() {
    let (mut l, mut rng) = filled(11, 32);
    let (actor, target_actor) = (l.actor().clone(), l.target_actor().clone());
    let (critic, target_critic) = (l.critic().clone(), l.target_critic().clone());
    let stats = l.update_critic(&mut rng).expect("a batch is ready");
    assert!(stats.critic_loss.is_finite());
    assert_eq!(l.actor(), &actor);
    assert_eq!(l.target_actor(), &target_actor);
    assert_ne!(l.critic().params(), critic.params());
    assert_ne!(l.target_critic().params(), target_critic.params());
    assert_eq!(
        (l.critic_adam().step_count(), l.actor_adam().step_count()),
        (1, 0)
    );
}

#[test]
fn policy_delay_steps_the_actor_and_the_targets_every_other_update() {
    let config = NetConfig {
        policy_delay: 2,
        ..small_config()
    };
    let (mut l, mut rng) = filled_with(&config, 12, 32);
    let (actor, target_actor, target_critic) = (
        l.actor().clone(),
        l.target_actor().clone(),
        l.target_critic().clone(),
    );
    let first = l.update(&mut rng).expect("a batch is ready");
    assert_eq!((first.actor_q, first.actor_grad_norm), (0.0, 0.0));
    assert_eq!(l.actor(), &actor, "no actor step on the first update");
    assert_eq!(l.target_actor(), &target_actor);
    assert_eq!(l.target_critic(), &target_critic, "targets wait too");
    l.update(&mut rng).expect("a batch is ready");
    assert_ne!(l.actor().params(), actor.params());
    assert_ne!(l.target_actor().params(), target_actor.params());
    assert_ne!(l.target_critic().params(), target_critic.params());
    assert_eq!(
        (l.critic_adam().step_count(), l.actor_adam().step_count()),
        (2, 1)
    );
}

#[test]
fn target_smoothing_changes_the_critic_step_and_stays_seeded() {
    let smooth = NetConfig {
        target_smoothing: crate::config::TargetSmoothing {
            std: 0.3,
            clip: 0.5,
        },
        ..small_config()
    };
    let run = |config: &NetConfig| {
        let (mut l, mut rng) = filled_with(config, 21, 32);
        l.update(&mut rng).unwrap();
        bits(l.critic().params())
    };
    let plain = run(&small_config());
    let (a, b) = (run(&smooth), run(&smooth));
    assert_eq!(a, b, "seeded");
    assert_ne!(a, plain, "the noise reaches the TD target");
}

#[test]
fn target_noise_is_clipped() {
    let s = crate::config::TargetSmoothing {
        std: 1.0,
        clip: 0.1,
    };
    let mut out = Vec::new();
    s.sample_into(&mut ChaCha8Rng::seed_from_u64(4), 1000, &mut out);
    assert_eq!(out.len(), 1000);
    assert!(out.iter().all(|z| z.abs() <= 0.1));
    assert!(
        out.iter().filter(|z| z.abs() == 0.1).count() > 500,
        "std 10x the clip"
    );
    let mut actions = vec![0.95, -0.95, 0.0];
    crate::config::TargetSmoothing::apply(&[0.1, -0.1, 0.05], &mut actions);
    assert_eq!(actions, vec![1.0, -1.0, 0.05]);
    assert!(
        !crate::config::TargetSmoothing {
            std: 0.0,
            clip: 0.5
        }
        .is_on()
    );
}

#[test]
fn twin_critics_bootstrap_from_the_smaller_target_value() {
    use crate::actor::ActorTape;
    use crate::critic::CriticTape;
    // tau = 1: the targets are the online critics, whose values meet within a few updates
    let config = NetConfig {
        twin_critics: true,
        tau: 1.0,
        ..small_config()
    };
    let (mut l, mut rng) = filled_with(&config, 21, 32);
    let (twin, twin_target) = l.twin_critic().expect("a twin");
    assert_ne!(twin.params(), l.critic().params(), "drawn apart");
    assert_eq!(
        twin.params(),
        twin_target.params(),
        "its target starts as a copy"
    );
    // trained a little, so the two targets' values cross from row to row
    for _ in 0..60 {
        l.update(&mut rng);
    }
    let twin_before = l.twin_critic().unwrap().0.params().to_vec();
    let (_, twin_target) = l.twin_critic().unwrap();
    // the minibatch the next update draws, and the TD target it must regress on
    let b = l.replay().sample(config.batch_size, &mut rng.clone());
    let n = b.size;
    let next_a = l
        .target_actor()
        .forward(&b.next_obs, &b.next_coord, n, &mut ActorTape::default())
        .to_vec();
    let q1 = l
        .target_critic()
        .forward(&b.next_obs, &next_a, n, &mut CriticTape::default())
        .to_vec();
    let q2 = twin_target
        .forward(&b.next_obs, &next_a, n, &mut CriticTape::default())
        .to_vec();
    // each is the smaller one in some rows: the min is neither target alone
    assert!(q1.iter().zip(&q2).any(|(a, b)| b < a), "{q1:?} {q2:?}");
    assert!(q1.iter().zip(&q2).any(|(a, b)| a < b), "{q1:?} {q2:?}");
    let q = l
        .critic()
        .forward(&b.obs, &b.action, n, &mut CriticTape::default())
        .to_vec();
    let gamma = config.gamma;
    let want: f64 = (0..n)
        .map(|i| {
            let y = b.reward[i] + gamma * (1.0 - b.done[i]) * q1[i].min(q2[i]);
            f64::from((q[i] - y) * (q[i] - y))
        })
        .sum::<f64>()
        / n as f64;
    let stats = l.update(&mut rng).expect("a batch is ready");
    assert!(
        (f64::from(stats.critic_loss) - want).abs() < 1e-6 * want.max(1e-3),
        "{} vs {want}",
        stats.critic_loss
    );
    // the twin stepped too, and its target followed (tau = 1)
    let (twin_after, target_after) = l.twin_critic().unwrap();
    assert_ne!(twin_after.params(), &twin_before[..]);
    assert_eq!(target_after.params(), twin_after.params());
}

#[test]
fn without_twin_critics_the_draws_are_unchanged_and_with_them_the_checkpoint_carries_the_twin() {
    use crate::checkpoint::run::{AgentNames, AgentNet, agent_net_name, run_meta};
    // the twin is drawn after everything else: a learner without it is the one it always was
    let plain = filled_with(&small_config(), 22, 0).0;
    let config = NetConfig {
        twin_critics: true,
        ..small_config()
    };
    let (mut twin, mut rng) = filled_with(&config, 22, 32);
    assert_eq!(plain.actor(), twin.actor());
    assert_eq!(plain.critic(), twin.critic());
    assert!(plain.twin_critic().is_none());
    for _ in 0..2 {
        twin.update(&mut rng);
    }
    let names = AgentNames::new(0);
    let entries = twin.checkpoint_entries(&names);
    let listed: Vec<&str> = entries.iter().map(|e| e.name).collect();
    let want: Vec<String> = AgentNet::ALL
        .iter()
        .chain(&AgentNet::TWIN)
        .map(|&r| agent_net_name(0, r))
        .collect();
    assert_eq!(listed, want);
    let meta = run_meta("hmaac", &config, 1, OBS, 1, "");
    let dir = TestDir::new("twin");
    let path = dir.0.join("ckpt.json");
    crate::checkpoint::save(&path, &meta, &entries).unwrap();
    let (mut fresh, _) = filled_with(&config, 23, 0);
    crate::checkpoint::load(&path, &meta, &mut fresh.checkpoint_load_entries(&names)).unwrap();
    assert_eq!(fresh.twin_critic(), twin.twin_critic());
    assert_eq!(fresh.critic(), twin.critic());
    // a one-critic learner (a deployed UAV) loads the same file and ignores the twin
    let (mut one, _) = filled_with(&small_config(), 24, 0);
    crate::checkpoint::load(&path, &meta, &mut one.checkpoint_load_entries(&names)).unwrap();
    assert_eq!(one.actor(), twin.actor());
}

#[test]
fn a_cp_that_updates_every_third_step_sums_the_gradients_of_the_three() {
    // the same CP twice: one steps itself every third decision step
    // (`high_level_update_every = 3`), the other is stepped by hand at those decision steps;
    // gradients arrive for the previous step at every decision step, some for a step that has
    // left the window (back-propagated as it leaves) before the Adam step that takes them
    let build = |every: usize| {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let config = NetConfig {
            high_level_update_every: every,
            ..small_config()
        };
        CpLearner::new(&config, OBS, 3, 2, &mut rng)
    };
    let (mut spaced, mut by_hand) = (build(3), build(1));
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for t in 1..=10u32 {
        if t >= 2 {
            for uav in 0..3 {
                let g = rand_vec(&mut rng, K);
                assert!(spaced.accumulate_gradient((0, t - 1), uav, &g));
                assert!(by_hand.accumulate_gradient((0, t - 1), uav, &g));
            }
        }
        let obs: Vec<Vec<f32>> = (0..3).map(|_| rand_vec(&mut rng, OBS)).collect();
        let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
        let ours = spaced.decision_step((0, t), &refs);
        if t % 3 == 0 {
            by_hand.step();
        }
        let theirs = by_hand.coordinate((0, t), &refs);
        assert_eq!(bits(&ours.concat()), bits(&theirs.concat()), "t {t}");
        assert_eq!(spaced.pending(), by_hand.pending(), "t {t}");
        assert_eq!(
            spaced.adam().step_count(),
            u64::from(t / 3),
            "one Adam step per three decision steps, t {t}"
        );
    }
    assert_eq!(
        bits(spaced.policy().params()),
        bits(by_hand.policy().params())
    );
    assert_eq!(
        spaced.pending(),
        3,
        "step 9's gradients wait for the 12th decision step"
    );
    assert_eq!(spaced.dropped(), 0);
}

/// The deployed CP's path: observations encoded into slots as they arrive, the next decision
/// step's Adam step taken as soon as a step's gradients are all in. Over several steps it
/// gives the lab's `decision_step` its actions and parameters to the bit (small teams take the
/// same kernels), with one Adam step per decision step, and stale slots are detected by the
/// version.
#[test]
fn encoding_ahead_and_stepping_ahead_follow_decision_step_to_the_bit() {
    let (mut lab, obs) = cp(HighLevelVariant::Set, 4, 8);
    let mut deployed = lab.clone();
    let mut rows = deployed.set_rows(10).expect("set policy");
    assert!(cp(HighLevelVariant::Flat, 4, 8).0.set_rows(10).is_none());
    // UAV i in slot 9 - 2 i
    let order: Vec<usize> = (0..4).map(|i| 9 - 2 * i).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut obs = obs;
    for t in 0..5u32 {
        let key = (0, t);
        let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
        let want = lab.decision_step(key, &refs);
        // deployed: the observations arrive (encoded with the current parameters), then
        // the decision step
        for (i, &s) in order.iter().enumerate() {
            rows.observation_mut(s).copy_from_slice(&obs[i]);
        }
        deployed.encode_slots(&mut rows, &order[..2]);
        let version = deployed.version();
        deployed.encode_slots(&mut rows, &order[2..]);
        deployed.begin_decision();
        assert_eq!(
            deployed.version(),
            version,
            "the step was taken ahead: nothing stale"
        );
        let got = deployed.coordinate_slots(key, &rows, &order);
        assert_eq!(got, want, "step {t}");
        deployed.record_slots(&rows);
        // every UAV's gradient for this step: the deployed CP steps ahead on the last one
        for uav in 0..4 {
            let g = rand_vec(&mut rng, K);
            assert!(lab.accumulate_gradient(key, uav, &g));
            assert!(deployed.accumulate_gradient(key, uav, &g));
        }
        assert!(deployed.flush_if_complete(key));
        let before = deployed.version();
        assert!(
            deployed.step_ahead(),
            "step {t}: the next decision's step, taken now"
        );
        assert_ne!(deployed.version(), before, "the parameters changed");
        assert!(
            !deployed.step_ahead(),
            "only one step ahead per decision step"
        );
        obs = (0..4).map(|_| rand_vec(&mut rng, OBS)).collect();
    }
    lab.step();
    deployed.step();
    assert_eq!(lab.policy().params(), deployed.policy().params());
    assert_eq!(lab.adam().step_count(), deployed.adam().step_count());
}

/// A step taken ahead makes every earlier encoding stale; a decision step without a step
/// ahead takes its own Adam step (gradients still wait for it) and changes the version too.
#[test]
fn the_version_tells_stale_encodings_and_a_missed_step_ahead_is_taken_at_the_decision() {
    let (mut cp, obs) = cp(HighLevelVariant::Set, 2, 8);
    let refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
    cp.decision_step((0, 0), &refs);
    assert!(cp.accumulate_gradient((0, 0), 0, &[1.0, -1.0]));
    // only one of two UAVs: not complete, nothing ahead
    assert!(!cp.flush_if_complete((0, 0)));
    let v = cp.version();
    cp.begin_decision();
    assert_ne!(cp.version(), v, "the decision step took the Adam step");
    assert_eq!(cp.adam().step_count(), 1);
    assert!(!cp.step_ahead(), "nothing pending");
    let _ = cp.policy_mut();
    assert_ne!(
        cp.version(),
        v + 1,
        "a mutable borrow may change the parameters"
    );
}
