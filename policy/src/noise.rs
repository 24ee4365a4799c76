//! [`OuNoise`]: Ornstein-Uhlenbeck exploration noise added to the actor's output, and
//! [`explore_action`], the exploring step of the DDPG learners (OU noise, or with probability
//! `epsilon` a uniform random action).
//!
//! Euler-Maruyama steps of `dx = theta (mu - x) dt + sigma dW`, one per decision:
//!
//! ```text
//! x <- x + theta (mu - x) dt + sigma sqrt(dt) z,   z ~ N(0, I)
//! ```
//!
//! With the defaults `theta = 0.15`, `sigma = 0.2`, `dt = 1` (one decision period, as in the
//! original DDPG code) the noise is correlated over about `1 / (theta dt) = 6.7` steps and has
//! stationary standard deviation `sigma sqrt(dt / (1 - (1 - theta dt)^2)) = 0.38`.
//! [`OuNoise::reset`] returns the state to `mu` at the start of each episode. The normal draws
//! come from the caller's seeded RNG (two `next_u64` per entry, entries in order).

use rand::Rng;

use crate::random;

/// OU parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OuConfig {
    /// Mean reversion rate (1/s).
    pub theta: f32,
    /// Diffusion scale.
    pub sigma: f32,
    /// Time step (s); the decision period.
    pub dt: f32,
    /// Long-run mean (0 for exploration noise).
    pub mu: f32,
}

impl Default for OuConfig {
    fn default() -> Self {
        Self {
            theta: 0.15,
            sigma: 0.2,
            dt: 1.0,
            mu: 0.0,
        }
    }
}

/// OU noise over `dim` independent channels.
#[derive(Debug, Clone, PartialEq)]
pub struct OuNoise {
    config: OuConfig,
    state: Vec<f32>,
}

impl OuNoise {
    /// Noise for `dim` channels, starting at `mu`.
    pub fn new(dim: usize, config: OuConfig) -> Self {
        Self {
            config,
            state: vec![config.mu; dim],
        }
    }

    /// The parameters.
    pub fn config(&self) -> &OuConfig {
        &self.config
    }

    /// Back to `mu` (call at each episode start).
    pub fn reset(&mut self) {
        self.state.fill(self.config.mu);
    }

    /// The current state without advancing.
    pub fn state(&self) -> &[f32] {
        &self.state
    }

    /// Advances one step and returns the new state.
    pub fn sample<R: Rng + ?Sized>(&mut self, rng: &mut R) -> &[f32] {
        let OuConfig {
            theta,
            sigma,
            dt,
            mu,
        } = self.config;
        let diffusion = f64::from(sigma) * f64::from(dt).sqrt();
        for x in &mut self.state {
            let z = random::standard_normal(rng);
            *x += theta * (mu - *x) * dt + (diffusion * z) as f32;
        }
        &self.state
    }
}

/// Turns the actor's deterministic `action` into an exploring one: the OU process steps
/// (always, so its trajectory does not depend on `epsilon`), then with probability `epsilon` the
/// action is replaced by a uniform draw from `[-1, 1]` per component, otherwise the OU state is
/// added. Draws: the OU step, then (only when `epsilon > 0`) one uniform, then (only when it
/// hits) one uniform per component. The caller clamps to `[-1, 1]`.
pub fn explore_action<R: Rng + ?Sized>(
    action: &mut [f32],
    noise: &mut OuNoise,
    epsilon: f32,
    rng: &mut R,
) {
    let ou = noise.sample(rng);
    if epsilon > 0.0 && random::unit(rng) < f64::from(epsilon) {
        action
            .iter_mut()
            .for_each(|x| *x = random::uniform(rng, -1.0, 1.0));
    } else {
        for (x, n) in action.iter_mut().zip(ou) {
            *x += n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn epsilon_exploration_replaces_the_action_at_the_configured_rate() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut noise = OuNoise::new(3, OuConfig::default());
        let (mut replaced, trials) = (0, 20_000);
        for _ in 0..trials {
            // an action no OU step reaches from 5: only a uniform draw lands in [-1, 1]
            let mut a = [5.0f32; 3];
            explore_action(&mut a, &mut noise, 0.25, &mut rng);
            if a.iter().all(|x| (-1.0..=1.0).contains(x)) {
                replaced += 1;
            }
        }
        let rate = f64::from(replaced) / f64::from(trials);
        assert!((rate - 0.25).abs() < 0.015, "rate {rate}");
        // epsilon = 0: exactly the OU noise, and the same OU trajectory as plain sampling
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        let (mut n1, mut n2) = (
            OuNoise::new(3, OuConfig::default()),
            OuNoise::new(3, OuConfig::default()),
        );
        for _ in 0..50 {
            let mut a = [0.1f32, -0.2, 0.3];
            explore_action(&mut a, &mut n1, 0.0, &mut r1);
            let ou = n2.sample(&mut r2);
            assert_eq!(a, [0.1 + ou[0], -0.2 + ou[1], 0.3 + ou[2]]);
        }
    }

    #[test]
    fn noise_is_seeded_resets_and_has_the_stationary_spread() {
        let cfg = OuConfig::default();
        let (mut a, mut b) = (OuNoise::new(3, cfg), OuNoise::new(3, cfg));
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(7), ChaCha8Rng::seed_from_u64(7));
        for _ in 0..50 {
            let x = a.sample(&mut ra).to_vec();
            assert_eq!(x, b.sample(&mut rb));
        }
        a.reset();
        assert_eq!(a.state(), &[0.0; 3]);
        let mut n = OuNoise::new(1, cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (mut s2, steps) = (0.0f64, 200_000);
        for _ in 0..steps {
            s2 += f64::from(n.sample(&mut rng)[0]).powi(2);
        }
        let std = (s2 / steps as f64).sqrt();
        let want = 0.2 / (1.0f64 - 0.85f64.powi(2)).sqrt();
        assert!((std - want).abs() < 0.02, "{std} vs {want}");
    }
}
