//! REINFORCE learner tests on small networks.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::reinforce::{discounted_returns, normalise};
use super::tests::{TestDir, bits, rand_vec, small_config};
use super::*;
use crate::actor::{Actor, ActorTape};
use crate::checkpoint::run::{AgentNames, AgentNet, run_meta};
use crate::checkpoint::{self, LoadEntry};
use crate::config::NetConfig;
use crate::dense::Init;
use crate::gaussian::{LOG_STD_MAX, LOG_STD_MIN, log_prob};
use crate::gradcheck::{check_input_grad, check_param_grad};
use crate::network::Network;

const OBS: usize = 5;
const ACT: usize = 3;

fn learner(seed: u64, config: &NetConfig) -> (ReinforceLearner, ChaCha8Rng) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let l = ReinforceLearner::new(config, OBS, ACT, &mut rng);
    (l, rng)
}

/// Records `steps` exploring steps on random observations with a reward that prefers
/// `a_0 = 0.5`.
fn play(l: &mut ReinforceLearner, rng: &mut ChaCha8Rng, steps: usize) {
    for _ in 0..steps {
        let o = rand_vec(rng, OBS);
        let a = l.act(&o, true, rng);
        let r = -(a[0].clamp(-1.0, 1.0) - 0.5).powi(2) + 0.1 * o[1];
        l.record(&o, &a, r);
    }
}

#[test]
fn returns_are_discounted_to_the_end_of_the_episode() {
    let mut g = Vec::new();
    discounted_returns(&[1.0, 0.0, 2.0], 0.5, &mut g);
    assert_eq!(g, [1.5, 1.0, 2.0]);
    discounted_returns(&[1.0, 1.0], 0.0, &mut g);
    assert_eq!(g, [1.0, 1.0]);
    discounted_returns(&[], 0.9, &mut g);
    assert!(g.is_empty());
}

#[test]
fn advantages_are_normalised_when_there_are_two_or_more() {
    let mut a = [1.0, 2.0, 3.0, 4.0];
    normalise(&mut a);
    let mean: f32 = a.iter().sum::<f32>() / 4.0;
    let var: f32 = a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
    assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5, "{a:?}");
    let mut same = [5.0, 5.0, 5.0];
    normalise(&mut same);
    assert_eq!(same, [0.0; 3]);
    let mut one = [3.0];
    normalise(&mut one);
    assert_eq!(one, [3.0]);
}

/// `L_pi = -(1/T) sum_t A_t log pi(a_t | o_t)` against central differences in the mean
/// network's parameters and in the log standard deviations.
#[test]
fn the_policy_gradient_matches_finite_differences() {
    let config = NetConfig {
        actor_final_init: Init::Torch,
        reinforce_log_std_init: -0.3,
        ..small_config()
    };
    let (mut l, mut rng) = learner(1, &config);
    let t = 6;
    play(&mut l, &mut rng, t);
    let adv = rand_vec(&mut rng, t);
    let (loss, d_mean, d_log_std) = l.policy_gradient_with(&adv);
    let (obs, actions) = {
        let (o, a) = l.episode();
        (o.to_vec(), a.to_vec())
    };
    let value = |mean: &Actor, log_std: &[f32]| {
        let mu = mean
            .forward(&obs, &[], t, &mut ActorTape::default())
            .to_vec();
        -(0..t)
            .map(|r| {
                let rows = r * ACT..(r + 1) * ACT;
                f64::from(adv[r]) * log_prob(&mu[rows.clone()], log_std, &actions[rows])
            })
            .sum::<f64>()
            / t as f64
    };
    let log_std = l.log_std().params().to_vec();
    assert!((f64::from(loss) - value(l.mean(), &log_std)).abs() < 1e-5);
    let mut mean = l.mean().clone();
    check_param_grad(
        d_mean.as_slice(),
        &mut mean,
        |m| value(m, &log_std),
        "REINFORCE mean",
    );
    check_input_grad(
        d_log_std.as_slice(),
        &log_std,
        |s| value(l.mean(), s),
        "REINFORCE log_std",
    );
}

#[test]
fn act_samples_around_the_mean_and_is_the_mean_when_frozen() {
    let config = NetConfig {
        reinforce_log_std_init: -1.0,
        ..small_config()
    };
    let (mut l, mut rng) = learner(2, &config);
    let o = rand_vec(&mut rng, OBS);
    let before = rng.clone().next_u64();
    let mean = l.act(&o, false, &mut rng);
    assert_eq!(rng.clone().next_u64(), before, "the mean draws nothing");
    assert_eq!(mean, l.act(&o, false, &mut rng));
    assert!(mean.iter().all(|m| m.abs() < 1.0));
    let n = 4000;
    let (mut s, mut s2) = ([0.0f64; ACT], [0.0f64; ACT]);
    for _ in 0..n {
        let a = l.act(&o, true, &mut rng);
        for d in 0..ACT {
            let x = f64::from(a[d] - mean[d]);
            s[d] += x;
            s2[d] += x * x;
        }
    }
    let sigma = (-1.0f64).exp();
    for d in 0..ACT {
        let m = s[d] / f64::from(n);
        let sd = (s2[d] / f64::from(n) - m * m).sqrt();
        assert!(m.abs() < 0.03, "dim {d}: offset {m}");
        assert!((sd - sigma).abs() < 0.03, "dim {d}: std {sd} vs {sigma}");
    }
}

#[test]
fn finishing_learns_once_and_starts_a_new_episode() {
    let (mut l, mut rng) = learner(3, &small_config());
    assert!(l.finish_episode().is_none(), "nothing recorded");
    assert_eq!(l.mean_adam().step_count(), 0);
    play(&mut l, &mut rng, 10);
    assert_eq!(l.episode_len(), 10);
    let mean = l.mean().clone();
    let stats = l.finish_episode().unwrap();
    assert_eq!(stats.steps, 10);
    assert!(stats.policy_loss.is_finite() && stats.value_loss.is_finite());
    assert!(stats.policy_grad_norm > 0.0 && stats.value_grad_norm > 0.0);
    assert_eq!(l.episode_len(), 0);
    assert_ne!(l.mean(), &mean);
    for adam in [l.mean_adam(), l.log_std_adam(), l.value_adam()] {
        assert_eq!(adam.step_count(), 1);
    }
    let epochs = NetConfig {
        reinforce_epochs: 3,
        ..small_config()
    };
    let (mut l, mut rng) = learner(3, &epochs);
    play(&mut l, &mut rng, 10);
    l.discard_episode();
    assert!(l.finish_episode().is_none());
    play(&mut l, &mut rng, 10);
    l.finish_episode().unwrap();
    assert_eq!(l.value_adam().step_count(), 3);
}

#[test]
fn the_log_std_stays_in_its_range() {
    let config = NetConfig {
        reinforce_policy_lr: 0.5,
        reinforce_log_std_init: LOG_STD_MAX,
        ..small_config()
    };
    let (mut l, mut rng) = learner(4, &config);
    for _ in 0..40 {
        play(&mut l, &mut rng, 8);
        let stats = l.finish_episode().unwrap();
        assert!(
            l.log_std()
                .params()
                .iter()
                .all(|s| (LOG_STD_MIN..=LOG_STD_MAX).contains(s)),
            "{:?}",
            l.log_std().params()
        );
        assert!(stats.mean_std <= LOG_STD_MAX.exp() + 1e-6);
    }
}

/// A one-step bandit (`gamma = 0`, constant observation, one action dimension, reward
/// `-(clamp(a) - 0.6)^2`): the mean return of an episode clearly improves and the mean action
/// moves to the optimum.
#[test]
fn reinforce_improves_on_a_bandit() {
    let config = NetConfig {
        actor_hidden: vec![8],
        critic_state_hidden: vec![8],
        critic_hidden: vec![8],
        gamma: 0.0,
        reinforce_policy_lr: 1e-2,
        reinforce_value_adam: crate::AdamConfig::with_lr(1e-2),
        ..small_config()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut l = ReinforceLearner::new(&config, 2, 1, &mut rng);
    let o = [1.0, -0.5];
    let mut returns = Vec::new();
    for _ in 0..300 {
        for _ in 0..16 {
            let a = l.act(&o, true, &mut rng);
            let r = -(a[0].clamp(-1.0, 1.0) - 0.6).powi(2);
            l.record(&o, &a, r);
        }
        returns.push(l.finish_episode().unwrap().episode_return);
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (first, last) = (mean(&returns[..20]), mean(&returns[280..]));
    // Regret (minus the return) falls at least fourfold.
    assert!(-last < 0.25 * -first, "mean return {first} -> {last}");
    let greedy = l.act(&o, false, &mut rng)[0];
    assert!((greedy - 0.6).abs() < 0.1, "greedy action {greedy}");
}

#[test]
fn same_seed_same_bits() {
    let run = || {
        let (mut l, mut rng) = learner(6, &small_config());
        let mut acts = Vec::new();
        for _ in 0..5 {
            play(&mut l, &mut rng, 7);
            l.finish_episode().unwrap();
            acts.push(bits(&l.act(&[0.1; OBS], true, &mut rng)));
        }
        [
            bits(l.mean().params()),
            bits(l.log_std().params()),
            bits(l.value().params()),
            acts.concat(),
        ]
    };
    assert_eq!(run(), run());
}

#[test]
fn checkpoint_entries_round_trip() {
    let config = small_config();
    let (mut trained, mut rng) = learner(7, &config);
    for _ in 0..2 {
        play(&mut trained, &mut rng, 9);
        trained.finish_episode().unwrap();
    }
    let meta = run_meta("reinforce", &config, 1, OBS, 2, "reinforce");
    let dir = TestDir::new("reinforce");
    let path = dir.0.join("ckpt.json");
    let names = AgentNames::new(0);
    let entries = trained.checkpoint_entries(&names);
    let listed: Vec<&str> = entries.iter().map(|e| e.name).collect();
    assert_eq!(
        listed,
        ["agents.0.actor", "agents.0.log_std", "agents.0.critic"]
    );
    checkpoint::save(&path, &meta, &entries).unwrap();
    let manifest = checkpoint::read_manifest(&path).unwrap();
    let log_std = manifest.network("agents.0.log_std").unwrap();
    assert_eq!(log_std.tensors[0].name, "log_std");
    assert_eq!(log_std.tensors[0].shape, vec![ACT]);

    let (mut fresh, _) = learner(8, &config);
    assert_ne!(fresh.mean(), trained.mean());
    checkpoint::load(&path, &meta, &mut fresh.checkpoint_load_entries(&names)).unwrap();
    assert_eq!(fresh.mean(), trained.mean());
    assert_eq!(fresh.log_std(), trained.log_std());
    assert_eq!(fresh.value(), trained.value());
    for (a, b) in [
        (fresh.mean_adam(), trained.mean_adam()),
        (fresh.log_std_adam(), trained.log_std_adam()),
        (fresh.value_adam(), trained.value_adam()),
    ] {
        assert_eq!(a.step_count(), 2);
        assert_eq!(bits(a.exp_avg()), bits(b.exp_avg()));
        assert_eq!(bits(a.exp_avg_sq()), bits(b.exp_avg_sq()));
    }
    // The mean network is a plain actor without coordination input (the eval path).
    let mut actor = config.build_actor(OBS, 0, ACT, &mut rng);
    checkpoint::load(
        &path,
        &meta,
        &mut [LoadEntry {
            name: names.get(AgentNet::Actor),
            network: &mut actor,
            optimizer: None,
        }],
    )
    .unwrap();
    assert_eq!(&actor, trained.mean());
}

#[test]
fn a_batch_of_trajectories_sums_each_return_to_its_own_end() {
    let config = NetConfig {
        gamma: 0.5,
        reward_scale: 1.0,
        ..small_config()
    };
    let (mut l, mut rng) = learner(4, &config);
    for steps in [3, 2] {
        for _ in 0..steps {
            let o = rand_vec(&mut rng, OBS);
            let a = l.act(&o, true, &mut rng);
            l.record(&o, &a, 1.0);
        }
        l.end_trajectory();
    }
    l.end_trajectory(); // closing an empty trajectory adds none
    assert_eq!(l.finish_episode().unwrap().steps, 5);
    assert_eq!(l.last_returns(), [1.75, 1.5, 1.0, 1.5, 1.0]);
    // one trajectory, as a UAV's own learner records it: discounted to the episode's end
    for _ in 0..3 {
        let o = rand_vec(&mut rng, OBS);
        let a = l.act(&o, true, &mut rng);
        l.record(&o, &a, 1.0);
    }
    l.finish_episode().unwrap();
    assert_eq!(l.last_returns(), [1.75, 1.5, 1.0]);
}

#[test]
fn the_categorical_log_prob_gradient_matches_finite_differences() {
    use super::reinforce::categorical_log_prob_backward;
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let k = 4;
    let logits: Vec<f32> = rand_vec(&mut rng, 3 * k).iter().map(|x| 4.0 * x).collect();
    let actions: Vec<f32> = [2, 0, 3]
        .iter()
        .flat_map(|&j| (0..k).map(move |m| f32::from(m == j)))
        .collect();
    let weights = [0.7, -1.3, 0.4];
    let mut d = Vec::new();
    let loss = categorical_log_prob_backward(&logits, &actions, &weights, &mut d);
    assert!(loss.is_finite());
    let eps = 1e-3f32;
    for i in 0..logits.len() {
        let (mut up, mut down) = (logits.clone(), logits.clone());
        up[i] += eps;
        down[i] -= eps;
        let mut scratch = Vec::new();
        let fd = (categorical_log_prob_backward(&up, &actions, &weights, &mut scratch)
            - categorical_log_prob_backward(&down, &actions, &weights, &mut scratch))
            / f64::from(2.0 * eps);
        assert!(
            (fd - f64::from(d[i])).abs() < 1e-3,
            "logit {i}: finite differences {fd}, backward {}",
            d[i]
        );
    }
}

/// With the Gumbel head the policy is categorical: it acts in one-hots and a one-step bandit
/// paying only move 2 turns its greedy move to 2.
#[test]
fn the_categorical_policy_learns_the_paying_move() {
    let config = NetConfig {
        actor_head: crate::config::ActorHead::Gumbel {
            actions: 4,
            hold: false,
            sample: false,
            softmax: crate::GumbelSoftmax {
                temperature: 1.0,
                hard: true,
            },
        },
        actor_hidden: vec![16],
        ..small_config()
    };
    let (mut l, mut rng) = learner(8, &config);
    assert_eq!(l.categorical(), Some(4));
    let probe: Vec<Vec<f32>> = (0..10).map(|_| rand_vec(&mut rng, OBS)).collect();
    for _ in 0..300 {
        for _ in 0..16 {
            let o = rand_vec(&mut rng, OBS);
            let a = l.act(&o, true, &mut rng);
            assert_eq!(a.iter().filter(|&&x| x == 1.0).count(), 1, "{a:?}");
            let r = if a[2] == 1.0 { 1.0 } else { 0.0 };
            l.record(&o, &a, r);
            l.end_trajectory();
        }
        l.finish_episode().unwrap();
    }
    for o in &probe {
        let greedy = l.act(o, false, &mut rng);
        assert_eq!(greedy, [0.0, 0.0, 1.0, 0.0], "{o:?}");
    }
    // nothing is stored under log_std
    let names = AgentNames::new(0);
    assert_eq!(l.checkpoint_entries(&names).len(), 2);
}
