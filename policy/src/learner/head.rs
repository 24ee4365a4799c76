//! [`DdpgHead`]: the actor's output head as the two DDPG-style learners ([`super::UavLearner`]
//! and [`super::MaacLearner`]) use it, so the continuous and the discrete variant are one code
//! path in both.
//!
//! - **tanh** (continuous): the actor's output is the action. Exploring adds OU noise (or, with
//!   probability `explore_epsilon`, a uniform action) and clamps to `[-1, 1]`; the TD target's
//!   next action gets TD3's smoothing noise when configured.
//! - **Gumbel** (discrete): the actor's output are logits and the action the critic sees is a
//!   one-hot. Exploring draws a hard Gumbel-softmax sample (or a uniform move with probability
//!   `explore_epsilon`), frozen it takes the argmax; the TD target's next action is a hard
//!   Gumbel sample of the target actor's logits; the actor step evaluates the critic at a
//!   straight-through sample and takes the soft gradient back to the logits, plus an optional
//!   entropy bonus.
//!
//! Every random draw comes from the caller's RNG, in a fixed order per minibatch
//! ([`DdpgHead::draw`]).

use rand::Rng;

use crate::config::{ActorHead, NetConfig, TargetSmoothing};
use crate::gumbel::{GumbelSoftmax, GumbelTape, argmax};
use crate::noise::{OuNoise, explore_action};

/// The head's state and scratch.
#[derive(Debug, Clone)]
pub(crate) struct DdpgHead {
    /// The Gumbel-softmax of a discrete head (`None`: tanh).
    gumbel: Option<GumbelSoftmax>,
    smoothing: TargetSmoothing,
    explore_epsilon: f32,
    entropy_bonus: f32,
    /// Per-minibatch draws: the TD target's (smoothing or Gumbel) and the actor step's (Gumbel).
    target_noise: Vec<f32>,
    actor_noise: Vec<f32>,
    tape: GumbelTape,
    logits: Vec<f32>,
    d_logits: Vec<f32>,
    probs: Vec<f32>,
}

impl DdpgHead {
    /// The head `config` asks for.
    pub(crate) fn new(config: &NetConfig) -> Self {
        Self {
            gumbel: match config.actor_head {
                ActorHead::Tanh => None,
                ActorHead::Gumbel { softmax, .. } => Some(softmax),
            },
            smoothing: config.target_smoothing,
            explore_epsilon: config.explore_epsilon,
            entropy_bonus: config.entropy_bonus,
            target_noise: Vec::new(),
            actor_noise: Vec::new(),
            tape: GumbelTape::default(),
            logits: Vec::new(),
            d_logits: Vec::new(),
            probs: Vec::new(),
        }
    }

    /// The Gumbel-softmax of a discrete head.
    pub(crate) fn gumbel(&self) -> Option<GumbelSoftmax> {
        self.gumbel
    }

    /// Turns the actor's output `a` (one row) into the action to fly and store, in place:
    /// with `noise` (exploring) the noisy, clamped action or a Gumbel sample; without, the
    /// clamped output or the argmax one-hot.
    pub(crate) fn act<R: Rng + ?Sized>(
        &mut self,
        a: &mut [f32],
        noise: Option<&mut OuNoise>,
        rng: &mut R,
    ) {
        let Some(g) = self.gumbel else {
            if let Some(noise) = noise {
                explore_action(a, noise, self.explore_epsilon, rng);
            }
            a.iter_mut().for_each(|x| *x = x.clamp(-1.0, 1.0));
            return;
        };
        let n = a.len();
        let pick = match noise {
            Some(_)
                if self.explore_epsilon > 0.0
                    && crate::random::unit(rng) < f64::from(self.explore_epsilon) =>
            {
                ((crate::random::unit(rng) * n as f64) as usize).min(n - 1)
            }
            Some(_) => {
                let hard = GumbelSoftmax { hard: true, ..g };
                argmax(hard.forward(a, n, rng, &mut self.tape))
            }
            None => argmax(a),
        };
        a.fill(0.0);
        a[pick] = 1.0;
    }

    /// Draws the minibatch's noise for `len` action values: two Gumbel draws per value (the TD
    /// target's sample, then the actor step's) for a discrete head, the smoothing noise (if on)
    /// for a continuous one.
    pub(crate) fn draw<R: Rng + ?Sized>(&mut self, len: usize, rng: &mut R) {
        if self.gumbel.is_some() {
            self.target_noise.clear();
            self.target_noise
                .extend((0..len).map(|_| crate::random::gumbel(rng)));
            self.actor_noise.clear();
            self.actor_noise
                .extend((0..len).map(|_| crate::random::gumbel(rng)));
            return;
        }
        self.smoothing.sample_into(rng, len, &mut self.target_noise);
    }

    /// The TD target's next actions for the target actor's outputs `raw` (rows of `k`), into
    /// `out`: a hard Gumbel sample with the drawn noise, or the smoothed continuous action.
    pub(crate) fn target_actions(&mut self, raw: &[f32], k: usize, out: &mut Vec<f32>) {
        out.clear();
        match self.gumbel {
            Some(g) => {
                let hard = GumbelSoftmax { hard: true, ..g };
                out.extend_from_slice(hard.forward_with_noise(
                    raw,
                    &self.target_noise,
                    k,
                    &mut self.tape,
                ));
            }
            None => {
                out.extend_from_slice(raw);
                TargetSmoothing::apply(&self.target_noise, out);
            }
        }
    }

    /// The noise-free next actions of [`Self::target_actions`] (argmax one-hot or the output
    /// itself), for a TD loss that draws nothing.
    pub(crate) fn greedy_actions(&self, raw: &[f32], k: usize) -> Vec<f32> {
        if self.gumbel.is_none() {
            return raw.to_vec();
        }
        let mut y = vec![0.0; raw.len()];
        for (row, out) in raw.chunks_exact(k).zip(y.chunks_exact_mut(k)) {
            out[argmax(row)] = 1.0;
        }
        y
    }

    /// The actions the actor step evaluates the critic at, for the online actor's outputs
    /// `raw` (rows of `k`): the output itself, or a straight-through Gumbel sample.
    pub(crate) fn actor_actions<'a>(&'a mut self, raw: &'a [f32], k: usize) -> &'a [f32] {
        match self.gumbel {
            Some(g) => {
                self.logits.clear();
                self.logits.extend_from_slice(raw);
                g.forward_with_noise(raw, &self.actor_noise, k, &mut self.tape)
            }
            None => raw,
        }
    }

    /// Turns `d_action` (the actor loss's gradient with respect to the actions of
    /// [`Self::actor_actions`], `1/n` already applied) into its gradient with respect to the
    /// actor's outputs, in place; a discrete head adds the entropy bonus
    /// `-entropy_bonus * mean H(softmax(l))` to the loss.
    pub(crate) fn actor_backward(&mut self, d_action: &mut Vec<f32>, k: usize, inv_batch: f32) {
        let Some(g) = self.gumbel else {
            return;
        };
        self.d_logits.resize(d_action.len(), 0.0);
        g.backward(&self.tape, d_action, &mut self.d_logits);
        add_entropy_bonus(
            &self.logits,
            &mut self.d_logits,
            k,
            self.entropy_bonus * inv_batch,
            &mut self.probs,
        );
        std::mem::swap(d_action, &mut self.d_logits);
    }

    /// The entropy bonus weight `alpha` (0: off).
    pub(crate) fn entropy_bonus(&self) -> f32 {
        self.entropy_bonus
    }
}

/// Adds the gradient of `-w_total H(softmax(l))` summed over the rows of `logits` (rows of
/// `k`) to `d_logits`, with `w` = alpha / n already applied: `dL/dl_j += w p_j (ln p_j + H)`.
/// Nothing when `w` is 0. `probs` is scratch.
pub(crate) fn add_entropy_bonus(
    logits: &[f32],
    d_logits: &mut [f32],
    k: usize,
    w: f32,
    probs: &mut Vec<f32>,
) {
    if w == 0.0 {
        return;
    }
    probs.resize(k, 0.0);
    for (row, d) in logits.chunks_exact(k).zip(d_logits.chunks_exact_mut(k)) {
        crate::activation::softmax_rows(row, k, probs);
        let h: f32 = -probs.iter().map(|&q| q * q.max(1e-12).ln()).sum::<f32>();
        for (dj, &pj) in d.iter_mut().zip(probs.iter()) {
            *dj += w * pj * (pj.max(1e-12).ln() + h);
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::super::tests::{rand_vec, small_config};
    use super::super::{MaacLearner, MaacTransition, UavLearner};
    use crate::config::{ActorHead, NetConfig};
    use crate::gumbel::{GumbelSoftmax, argmax};
    use crate::replay::Transition;

    const OBS: usize = 6;
    const MOVES: usize = 5;
    /// The one move that pays.
    const GOOD: usize = 3;

    fn discrete(entropy_bonus: f32) -> NetConfig {
        NetConfig {
            actor_head: ActorHead::Gumbel {
                actions: MOVES,
                hold: false,
                sample: false,
                softmax: GumbelSoftmax {
                    temperature: 1.0,
                    hard: true,
                },
            },
            replay_capacity: 256,
            batch_size: 32,
            entropy_bonus,
            ..small_config()
        }
    }

    fn one_hot(j: usize) -> Vec<f32> {
        let mut a = vec![0.0; MOVES];
        a[j] = 1.0;
        a
    }

    fn is_one_hot(a: &[f32]) -> bool {
        a.len() == MOVES
            && a.iter().filter(|&&x| x == 1.0).count() == 1
            && a.iter().all(|&x| x == 0.0 || x == 1.0)
    }

    /// A UAV learner whose replay holds the bandit below (256 rows, every move equally often).
    fn uav_bandit(config: &NetConfig, seed: u64) -> (UavLearner, ChaCha8Rng) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut l = UavLearner::new(config, OBS, 3, &mut rng);
        let coord = vec![0.0; config.coord_dim];
        for i in 0..256 {
            let o = rand_vec(&mut rng, OBS);
            let j = i % MOVES;
            l.store(&Transition {
                obs: &o,
                action: &one_hot(j),
                coord: &coord,
                reward: if j == GOOD { 100.0 } else { 0.0 },
                next_obs: &o,
                next_coord: &coord,
                done: true,
            });
        }
        (l, rng)
    }

    /// A one-step bandit: every move tried equally often, reward 1 for [`GOOD`], 0 otherwise,
    /// every transition terminal. The critic learns `Q(o, a) = [a = GOOD]` and the actor's
    /// argmax must move to it, through the straight-through Gumbel sample.
    #[test]
    fn the_uav_learner_with_the_gumbel_head_learns_the_paying_move() {
        let config = discrete(0.0);
        let (mut l, mut rng) = uav_bandit(&config, 3);
        assert_eq!(l.action_dim(), MOVES);
        let coord = vec![0.0; config.coord_dim];
        let probe: Vec<Vec<f32>> = (0..20).map(|_| rand_vec(&mut rng, OBS)).collect();
        for _ in 0..600 {
            assert!(l.update(&mut rng).is_some());
        }
        for o in &probe {
            let greedy = l.act(o, &coord, false, &mut rng);
            assert!(is_one_hot(&greedy), "{greedy:?}");
            assert_eq!(argmax(&greedy), GOOD, "{greedy:?}");
            assert!(is_one_hot(&l.act(o, &coord, true, &mut rng)));
        }
    }

    /// The same bandit for MAAC: the team's other blocks are random one-hots that do not matter.
    #[test]
    fn the_maac_learner_with_the_gumbel_head_learns_the_paying_move() {
        maac_bandit(&discrete(0.0), 4);
    }

    /// MAAC with the expected gradient: each move valued beside the team's stored actions.
    #[test]
    fn the_maac_learner_with_the_expected_gradient_learns_the_paying_move() {
        let config = NetConfig {
            discrete_actor_gradient: crate::config::DiscreteActorGradient::Expected,
            ..discrete(0.0)
        };
        maac_bandit(&config, 5);
    }

    fn maac_bandit(config: &NetConfig, seed: u64) {
        let (agents, me) = (3, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut l = MaacLearner::new(config, OBS, 3, agents, me, &mut rng);
        assert_eq!(l.action_dim(), MOVES);
        for i in 0..256 {
            let o = rand_vec(&mut rng, OBS);
            let j = i % MOVES;
            let team: Vec<f32> = (0..agents)
                .flat_map(|u| one_hot(if u == me { j } else { (i * 7 + u) % MOVES }))
                .collect();
            assert!(l.store(&MaacTransition {
                obs: &o,
                action: &one_hot(j),
                joint: Some(&team),
                reward: if j == GOOD { 100.0 } else { 0.0 },
                next_obs: &o,
                next_joint: None,
                done: true,
            }));
        }
        for _ in 0..600 {
            assert!(l.update(&mut rng).is_some());
        }
        for _ in 0..20 {
            let o = rand_vec(&mut rng, OBS);
            let greedy = l.act(&o, false, &mut rng);
            assert!(is_one_hot(&greedy), "{greedy:?}");
            assert_eq!(argmax(&greedy), GOOD, "{greedy:?}");
            assert!(is_one_hot(&l.act(&o, true, &mut rng)));
        }
    }

    /// The expected gradient (`discrete_actor_gradient = "expected"`) learns the same bandit,
    /// with no sample in the actor step.
    #[test]
    fn the_expected_gradient_learns_the_paying_move() {
        let config = NetConfig {
            discrete_actor_gradient: crate::config::DiscreteActorGradient::Expected,
            ..discrete(0.0)
        };
        let (mut l, mut rng) = uav_bandit(&config, 6);
        let coord = vec![0.0; config.coord_dim];
        let probe: Vec<Vec<f32>> = (0..20).map(|_| rand_vec(&mut rng, OBS)).collect();
        for _ in 0..600 {
            assert!(l.update(&mut rng).is_some());
        }
        for o in &probe {
            let greedy = l.act(o, &coord, false, &mut rng);
            assert_eq!(argmax(&greedy), GOOD, "{greedy:?}");
        }
    }

    /// With the expected gradient the CP's `dQ/da_c` is the derivative of the policy-weighted
    /// value `V(a_c) = sum_j pi_j(o, a_c) Q(o, e_j)`: central differences agree.
    #[test]
    fn the_expected_coordination_gradient_is_the_derivative_of_the_expected_value() {
        use crate::actor::ActorTape;
        use crate::critic::CriticTape;
        let config = NetConfig {
            discrete_actor_gradient: crate::config::DiscreteActorGradient::Expected,
            ..discrete(0.0)
        };
        let (mut l, mut rng) = uav_bandit(&config, 7);
        for _ in 0..50 {
            l.update(&mut rng);
        }
        let o = rand_vec(&mut rng, OBS);
        let c = rand_vec(&mut rng, config.coord_dim);
        let value = |l: &UavLearner, c: &[f32]| -> f64 {
            let logits = l
                .actor()
                .forward(&o, c, 1, &mut ActorTape::default())
                .to_vec();
            let mut p = vec![0.0; MOVES];
            crate::activation::softmax_rows(&logits, MOVES, &mut p);
            (0..MOVES)
                .map(|j| {
                    let q = l
                        .critic()
                        .forward(&o, &one_hot(j), 1, &mut CriticTape::default())[0];
                    f64::from(p[j]) * f64::from(q)
                })
                .sum()
        };
        let g = l.coord_gradient(&o, &c);
        assert_eq!(g.len(), config.coord_dim);
        let h = 1e-2f32;
        let mut largest = 0.0f64;
        for i in 0..c.len() {
            let (mut up, mut down) = (c.clone(), c.clone());
            up[i] += h;
            down[i] -= h;
            let fd = (value(&l, &up) - value(&l, &down)) / f64::from(2.0 * h);
            let tol = 0.05 * fd.abs().max(1e-4) + 1e-5;
            assert!(
                (f64::from(g[i]) - fd).abs() < tol,
                "dV/da_c[{i}]: {} vs {fd}",
                g[i]
            );
            largest = largest.max(fd.abs());
        }
        assert!(largest > 1e-4, "a_c moves the value: {largest}");
    }

    /// The team's batched calls (`act_rows`, `coord_gradients`) give every UAV what its own
    /// call gives: the same moves from the same streams, the same gradients to float rounding,
    /// for the expected gradient (one batched pass) and the straight-through one (per row).
    #[test]
    fn batched_team_calls_match_one_call_per_uav() {
        for gradient in [
            crate::config::DiscreteActorGradient::Expected,
            crate::config::DiscreteActorGradient::StraightThrough,
        ] {
            let config = NetConfig {
                discrete_actor_gradient: gradient,
                ..discrete(0.0)
            };
            let (mut l, mut rng) = uav_bandit(&config, 8);
            for _ in 0..30 {
                l.update(&mut rng);
            }
            let n = 5;
            let obs: Vec<f32> = rand_vec(&mut rng, n * OBS);
            let coord: Vec<f32> = rand_vec(&mut rng, n * config.coord_dim);
            let rows = || {
                obs.chunks_exact(OBS)
                    .zip(coord.chunks_exact(config.coord_dim))
            };
            let batched = l.coord_gradients(&obs, &coord, n);
            let single: Vec<f32> = rows().flat_map(|(o, c)| l.coord_gradient(o, c)).collect();
            assert_eq!(batched.len(), n * config.coord_dim);
            let scale = single.iter().fold(0.0f32, |m, g| m.max(g.abs()));
            assert!(scale > 0.0, "{gradient:?}: a_c moves the value");
            for (b, s) in batched.iter().zip(&single) {
                assert!(
                    (b - s).abs() <= 1e-5 * scale.max(1.0),
                    "{gradient:?}: {b} vs {s}"
                );
            }
            // exploring from per-UAV streams, and greedily
            let mut noises: Vec<_> = (0..n).map(|_| l.new_noise()).collect();
            let mut rngs: Vec<_> = (0..n)
                .map(|i| ChaCha8Rng::seed_from_u64(40 + i as u64))
                .collect();
            let explored = l.act_rows(
                &obs,
                &coord,
                noises.iter_mut().map(Some).zip(rngs.iter_mut()),
            );
            let mut noises: Vec<_> = (0..n).map(|_| l.new_noise()).collect();
            let mut rngs: Vec<_> = (0..n)
                .map(|i| ChaCha8Rng::seed_from_u64(40 + i as u64))
                .collect();
            for (i, (o, c)) in rows().enumerate() {
                let one = l.act_with_noise(o, c, Some(&mut noises[i]), &mut rngs[i]);
                assert_eq!(argmax(&one), argmax(&explored[i]), "{gradient:?} UAV {i}");
            }
            let greedy = l.act_rows(&obs, &coord, rngs.iter_mut().map(|r| (None, r)));
            let mut other = ChaCha8Rng::seed_from_u64(1);
            for (i, (o, c)) in rows().enumerate() {
                assert_eq!(
                    greedy[i],
                    l.act(o, c, false, &mut other),
                    "{gradient:?} UAV {i}"
                );
            }
        }
    }

    /// With the entropy bonus the policy stays more spread over the moves than without.
    #[test]
    fn the_entropy_bonus_keeps_the_policy_spread() {
        let entropy_after = |bonus: f32| {
            let config = discrete(bonus);
            let (mut l, mut rng) = uav_bandit(&config, 5);
            let coord = vec![0.0; config.coord_dim];
            for _ in 0..400 {
                l.update(&mut rng);
            }
            let o = rand_vec(&mut rng, OBS);
            let logits = l.actor().clone().freeze().act(&o, &coord).to_vec();
            let mut p = vec![0.0; MOVES];
            crate::activation::softmax_rows(&logits, MOVES, &mut p);
            -p.iter().map(|&q| q * q.max(1e-12).ln()).sum::<f32>()
        };
        let (plain, bonus) = (entropy_after(0.0), entropy_after(0.5));
        assert!(
            bonus > plain + 0.1,
            "entropy {plain} without, {bonus} with the bonus"
        );
    }
}
