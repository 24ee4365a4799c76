//! MAAC learner tests on small networks.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::tests::{TestDir, bits, rand_vec, small_config};
use super::*;
use crate::checkpoint::run::{AgentNames, run_meta};
use crate::checkpoint::{self, LoadEntry};
use crate::config::NetConfig;
use crate::critic::CriticTape;
use crate::dense::Init;
use crate::gradcheck::check_param_grad;
use crate::network::Network;
use crate::replay::Batch;
use crate::{Actor, ActorTape};

const OBS: usize = 6;
const ACT: usize = 3;
const N: usize = 3;
const ME: usize = 1;
const TEAM: usize = N * ACT;

fn learner(seed: u64, config: &NetConfig) -> (MaacLearner, ChaCha8Rng) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let l = MaacLearner::new(config, OBS, ACT, N, ME, &mut rng);
    (l, rng)
}

/// Stores `rows` random complete transitions (every 7th terminal).
fn fill(l: &mut MaacLearner, rng: &mut ChaCha8Rng, rows: usize) {
    for i in 0..rows {
        let (o, a, team) = (rand_vec(rng, OBS), rand_vec(rng, ACT), rand_vec(rng, TEAM));
        let (o2, team2) = (rand_vec(rng, OBS), rand_vec(rng, TEAM));
        let reward = o[0] - a[1].abs() + 0.5 * team[0];
        assert!(l.store(&MaacTransition {
            obs: &o,
            action: &a,
            joint: Some(&team),
            reward,
            next_obs: &o2,
            next_joint: Some(&team2),
            done: i % 7 == 0,
        }));
    }
}

fn filled(seed: u64, rows: usize) -> (MaacLearner, ChaCha8Rng) {
    let (mut l, mut rng) = learner(seed, &small_config());
    fill(&mut l, &mut rng, rows);
    (l, rng)
}

#[test]
fn complete_joint_needs_every_other_uav() {
    let team = [0.5; TEAM];
    assert!(complete_joint(&team, &[true, true, true], ME).is_some());
    assert!(
        complete_joint(&team, &[true, false, true], ME).is_some(),
        "the UAV's own upload may be lost"
    );
    assert!(complete_joint(&team, &[false, true, true], ME).is_none());
    assert!(complete_joint(&team, &[true, true, false], ME).is_none());
}

#[test]
fn an_isolated_uav_stores_nothing_and_skips_its_update() {
    let (mut l, mut rng) = filled(1, 16);
    assert!(l.ready());
    let (actor, critic) = (l.actor().clone(), l.critic().clone());
    let (o, a, o2) = (
        rand_vec(&mut rng, OBS),
        rand_vec(&mut rng, ACT),
        rand_vec(&mut rng, OBS),
    );
    let team = rand_vec(&mut rng, TEAM);
    let lost_peer = [true, true, false];
    let step = |joint, next_joint, done| MaacTransition {
        obs: &o,
        action: &a,
        joint,
        reward: 1.0,
        next_obs: &o2,
        next_joint,
        done,
    };
    let cases = [
        step(None, Some(&team[..]), false),
        step(None, None, true),
        step(Some(&team[..]), None, false),
        step(
            complete_joint(&team, &lost_peer, ME),
            Some(&team[..]),
            false,
        ),
        step(
            Some(&team[..]),
            complete_joint(&team, &lost_peer, ME),
            false,
        ),
    ];
    for (i, t) in cases.iter().enumerate() {
        assert_eq!(l.step(t, &mut rng), MaacStep::Skipped, "case {i}");
    }
    assert_eq!((l.stored(), l.skipped()), (16, 5));
    assert_eq!(l.replay().len(), 16, "nothing was stored");
    assert_eq!(l.actor(), &actor, "no actor update");
    assert_eq!(l.critic(), &critic, "no critic update");
    assert_eq!(
        (l.actor_adam().step_count(), l.critic_adam().step_count()),
        (0, 0)
    );
    // Back in contact (its own upload lost, which does not matter): stores and learns.
    let own_lost = [true, false, true];
    let t = step(complete_joint(&team, &own_lost, ME), Some(&team[..]), false);
    assert!(matches!(l.step(&t, &mut rng), MaacStep::Updated(_)));
    assert_eq!((l.stored(), l.skipped()), (17, 5));
    assert_ne!(l.actor(), &actor);
}

#[test]
fn steps_store_before_the_buffer_holds_a_batch() {
    let (mut l, mut rng) = filled(2, 15);
    let params = l.actor().params().to_vec();
    assert!(l.update(&mut rng).is_none());
    assert_eq!(l.actor().params(), &params[..]);
    let v = rand_vec(&mut rng, TEAM);
    let t = MaacTransition {
        obs: &v[..OBS],
        action: &v[..ACT],
        joint: Some(&v),
        reward: 0.0,
        next_obs: &v[1..=OBS],
        next_joint: Some(&v),
        done: false,
    };
    assert!(matches!(l.step(&t, &mut rng), MaacStep::Updated(_)));
    let (mut l, mut rng) = filled(2, 3);
    assert_eq!(l.step(&t, &mut rng), MaacStep::Stored);
}

#[test]
fn the_stored_team_action_holds_the_executed_own_action() {
    let (mut l, mut rng) = learner(3, &small_config());
    let (o, o2) = (rand_vec(&mut rng, OBS), rand_vec(&mut rng, OBS));
    let a = [0.1, -0.2, 0.3];
    let team: Vec<f32> = (0..TEAM).map(|i| i as f32).collect();
    let next: Vec<f32> = (0..TEAM).map(|i| 100.0 + i as f32).collect();
    let own = ME * ACT..(ME + 1) * ACT;
    assert!(l.store(&MaacTransition {
        obs: &o,
        action: &a,
        joint: Some(&team),
        reward: 2.0,
        next_obs: &o2,
        next_joint: Some(&next),
        done: false,
    }));
    // A terminal step needs no next team action; zeros stand in for it.
    assert!(l.store(&MaacTransition {
        obs: &o2,
        action: &a,
        joint: Some(&team),
        reward: -1.0,
        next_obs: &o,
        next_joint: None,
        done: true,
    }));
    let b = l.replay().sample(64, &mut rng);
    for r in 0..b.size {
        let (c, c2) = (
            &b.coord[r * TEAM..(r + 1) * TEAM],
            &b.next_coord[r * TEAM..(r + 1) * TEAM],
        );
        assert_eq!(&b.action[r * ACT..(r + 1) * ACT], &a);
        assert_eq!(&c[own.clone()], &a, "own block is the executed action");
        assert_eq!(&c[..own.start], &team[..own.start]);
        assert_eq!(&c[own.end..], &team[own.end..]);
        assert_eq!(&c2[own.clone()], &[0.0; ACT], "own next block is unused");
        if b.done[r] == 1.0 {
            assert!(c2.iter().all(|&x| x == 0.0));
        } else {
            assert_eq!(&c2[..own.start], &next[..own.start]);
            assert_eq!(&c2[own.end..], &next[own.end..]);
        }
    }
}

/// `y = r + gamma (1 - done) Q'(o', A')` with the others' received next actions and the own
/// target actor's; a terminal row's target is `r` whatever its next fields hold.
#[test]
fn the_td_target_uses_the_own_target_actor_and_masks_episode_ends() {
    let (mut l, mut rng) = filled(4, 32);
    for _ in 0..5 {
        l.update(&mut rng);
    }
    let n = 4;
    let mut b = Batch {
        size: n,
        obs: rand_vec(&mut rng, n * OBS),
        action: Vec::new(),
        coord: rand_vec(&mut rng, n * TEAM),
        reward: rand_vec(&mut rng, n),
        next_obs: rand_vec(&mut rng, n * OBS),
        next_coord: rand_vec(&mut rng, n * TEAM),
        done: vec![1.0, 0.0, 1.0, 0.0],
    };
    let gamma = small_config().gamma;
    let own = ME * ACT..(ME + 1) * ACT;
    let expected = |l: &MaacLearner, b: &Batch| {
        let next_own = l
            .target_actor()
            .forward(&b.next_obs, &[], n, &mut ActorTape::default())
            .to_vec();
        let mut next = b.next_coord.clone();
        for r in 0..n {
            next[r * TEAM + own.start..r * TEAM + own.end]
                .copy_from_slice(&next_own[r * ACT..(r + 1) * ACT]);
        }
        let next_q = l
            .target_critic()
            .forward(&b.next_obs, &next, n, &mut CriticTape::default())
            .to_vec();
        let q = l
            .critic()
            .forward(&b.obs, &b.coord, n, &mut CriticTape::default())
            .to_vec();
        (0..n)
            .map(|r| {
                let y = b.reward[r] + gamma * (1.0 - b.done[r]) * next_q[r];
                f64::from((q[r] - y) * (q[r] - y))
            })
            .sum::<f64>()
            / n as f64
    };
    let loss = l.td_loss(&b);
    assert!((f64::from(loss) - expected(&l, &b)).abs() < 1e-5 * (1.0 + f64::from(loss)));
    // The own next block is never read (the target actor replaces it).
    let mut c = b.clone();
    for r in 0..n {
        c.next_coord[r * TEAM + own.start..r * TEAM + own.end].fill(5.0);
    }
    assert_eq!(l.td_loss(&c).to_bits(), loss.to_bits());
    // Terminal rows (0 and 2) ignore their next observation and next team action.
    let mut c = b.clone();
    for r in [0, 2] {
        c.next_obs[r * OBS..(r + 1) * OBS].fill(3.0);
        c.next_coord[r * TEAM..(r + 1) * TEAM].fill(-0.9);
    }
    assert_eq!(l.td_loss(&c).to_bits(), loss.to_bits());
    // A non-terminal row's target depends on the others' next actions.
    b.next_coord[TEAM] += 0.8;
    b.next_coord[TEAM + 2 * ACT] -= 0.8;
    assert_ne!(l.td_loss(&b).to_bits(), loss.to_bits());
}

#[test]
fn critic_td_loss_falls_on_a_fixed_replay_set() {
    let (mut l, mut rng) = filled(5, 32);
    let fixed = l.replay().sample(32, &mut ChaCha8Rng::seed_from_u64(99));
    let before = l.td_loss(&fixed);
    for _ in 0..300 {
        assert!(l.update(&mut rng).is_some());
    }
    let after = l.td_loss(&fixed);
    assert!(after.is_finite());
    assert!(after < 0.5 * before, "TD loss {before} -> {after}");
}

/// The actor gradient (through the own block of `dQ_i/dA` only) against central differences
/// of `-mean Q_i(o, A with block i = mu(o))` in the actor's parameters.
#[test]
fn the_actor_gradient_through_the_own_action_block_matches_finite_differences() {
    let config = NetConfig {
        actor_final_init: Init::Torch,
        ..small_config()
    };
    let (mut l, mut rng) = learner(6, &config);
    fill(&mut l, &mut rng, 16);
    let b = l.replay().sample(5, &mut rng);
    let analytic = l.actor_gradient_on(&b);
    let critic = l.critic().clone();
    let own = ME * ACT..(ME + 1) * ACT;
    let loss = |actor: &Actor| {
        let a = actor
            .forward(&b.obs, &[], b.size, &mut ActorTape::default())
            .to_vec();
        let mut team = b.coord.clone();
        for r in 0..b.size {
            team[r * TEAM + own.start..r * TEAM + own.end]
                .copy_from_slice(&a[r * ACT..(r + 1) * ACT]);
        }
        -critic
            .forward(&b.obs, &team, b.size, &mut CriticTape::default())
            .iter()
            .map(|&q| f64::from(q))
            .sum::<f64>()
            / b.size as f64
    };
    let mut actor = l.actor().clone();
    check_param_grad(analytic.as_slice(), &mut actor, loss, "MAAC actor");
}

#[test]
fn the_actor_step_raises_q_and_leaves_the_critic() {
    let (mut l, mut rng) = filled(7, 32);
    let b = l.replay().sample(32, &mut rng);
    let critic = l.critic().clone();
    let before = l.mean_q(&b.obs, &b.coord, b.size);
    for _ in 0..20 {
        l.actor_step_on(&b);
    }
    assert_eq!(l.critic(), &critic);
    let after = l.mean_q(&b.obs, &b.coord, b.size);
    assert!(after > before, "mean Q {before} -> {after}");
}

#[test]
fn act_is_clamped_and_noise_only_when_exploring() {
    let (mut l, mut rng) = learner(8, &small_config());
    let o = rand_vec(&mut rng, OBS);
    let greedy = l.act(&o, false, &mut rng);
    assert_eq!(greedy, l.act(&o, false, &mut rng));
    for _ in 0..50 {
        let a = l.act(&o, true, &mut rng);
        assert_eq!(a.len(), ACT);
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
    }
    assert_ne!(greedy, l.act(&o, true, &mut rng));
}

#[test]
fn same_seed_same_bits() {
    let run = || {
        let (mut l, mut rng) = filled(9, 40);
        let o = rand_vec(&mut rng, OBS);
        let mut acts = Vec::new();
        for _ in 0..10 {
            l.update(&mut rng);
            acts.push(bits(&l.act(&o, true, &mut rng)));
        }
        [
            bits(l.actor().params()),
            bits(l.critic().params()),
            bits(l.target_actor().params()),
            bits(l.target_critic().params()),
            acts.concat(),
        ]
    };
    assert_eq!(run(), run());
}

#[test]
fn checkpoint_entries_round_trip() {
    let (mut trained, mut rng) = filled(10, 32);
    for _ in 0..3 {
        trained.update(&mut rng);
    }
    let config = small_config();
    let meta = run_meta("maac", &config, 1, OBS, N, "maac");
    let dir = TestDir::new("maac");
    let path = dir.0.join("ckpt.json");
    let names = AgentNames::new(ME);
    checkpoint::save(&path, &meta, &trained.checkpoint_entries(&names)).unwrap();
    let (mut fresh, _) = learner(11, &config);
    assert_ne!(fresh.actor(), trained.actor());
    checkpoint::load(&path, &meta, &mut fresh.checkpoint_load_entries(&names)).unwrap();
    assert_eq!(fresh.actor(), trained.actor());
    assert_eq!(fresh.critic(), trained.critic());
    assert_eq!(fresh.target_actor(), trained.target_actor());
    assert_eq!(fresh.target_critic(), trained.target_critic());
    for (a, b) in [
        (fresh.actor_adam(), trained.actor_adam()),
        (fresh.critic_adam(), trained.critic_adam()),
    ] {
        assert_eq!(a.step_count(), 3);
        assert_eq!(bits(a.exp_avg()), bits(b.exp_avg()));
        assert_eq!(bits(a.exp_avg_sq()), bits(b.exp_avg_sq()));
    }
    // The actor loads on its own into a plain actor without coordination input (for eval).
    let mut actor = config.build_actor(OBS, 0, ACT, &mut rng);
    checkpoint::load(
        &path,
        &meta,
        &mut [LoadEntry {
            name: "agents.1.actor",
            network: &mut actor,
            optimizer: None,
        }],
    )
    .unwrap();
    assert_eq!(&actor, trained.actor());
}

#[test]
fn own_block_first_rotates_the_team_so_every_uav_reads_its_own_block_at_zero() {
    let team: Vec<f32> = (0..TEAM).map(|v| v as f32).collect();
    let mut out = Vec::new();
    own_block_first(&team, 0, ACT, &mut out);
    assert_eq!(out, team, "UAV 0's view is the team as it is");
    own_block_first(&team, 1, ACT, &mut out);
    assert_eq!(out, [3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 0.0, 1.0, 2.0]);
    own_block_first(&team, 2, ACT, &mut out);
    assert_eq!(out, [6.0, 7.0, 8.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
}

#[test]
#[should_panic(expected = "not in a team")]
fn own_block_first_refuses_a_uav_outside_the_team() {
    own_block_first(&[0.0; TEAM], N, ACT, &mut Vec::new());
}

#[test]
fn a_twin_critic_regresses_beside_the_first_and_round_trips_through_the_checkpoint() {
    let config = NetConfig {
        twin_critics: true,
        ..small_config()
    };
    let (mut trained, mut rng) = learner(12, &config);
    fill(&mut trained, &mut rng, 32);
    let (twin0, _) = trained.twin_critic().expect("twin_critics builds one");
    let (twin0, critic0) = (twin0.clone(), trained.critic().clone());
    assert_ne!(&twin0, &critic0, "the twin is drawn on its own");
    for _ in 0..3 {
        trained.update(&mut rng);
    }
    let (twin, _) = trained.twin_critic().unwrap();
    assert_ne!(twin, &twin0, "the twin stepped");
    assert_ne!(trained.critic(), &critic0, "the critic stepped");
    let meta = run_meta("maac", &config, 1, OBS, N, "maac");
    let dir = TestDir::new("maac-twin");
    let path = dir.0.join("ckpt.json");
    let names = AgentNames::new(ME);
    checkpoint::save(&path, &meta, &trained.checkpoint_entries(&names)).unwrap();
    let (mut fresh, _) = learner(13, &config);
    checkpoint::load(&path, &meta, &mut fresh.checkpoint_load_entries(&names)).unwrap();
    assert_eq!(fresh.twin_critic(), trained.twin_critic());
    // without twin_critics nothing changes: the paper's learner draws what it always drew
    let (plain, _) = learner(12, &small_config());
    assert!(plain.twin_critic().is_none());
    assert_eq!(plain.critic(), &critic0);
}
