//! The discrete-action variant's moves: what each of the Gumbel head's `n` actions means as the
//! continuous action `a in [-1, 1]^3` the rest of the stack (action scaling, setpoints, the
//! autopilot) takes.
//!
//! With hold (`discrete_hold = true`, the default):
//!
//! | index | move | `a = (v0, v1, yaw_rate)` |
//! |---|---|---|
//! | 0 | hold | `(0, 0, 0)` |
//! | `j = 1..n-1` | full speed along the bearing `b = 2 pi (j - 1) / (n - 1)` from the first axis toward the second | `(cos b, sin b, 0)` |
//!
//! Without hold, move `j = 0..n-1` flies along `b = 2 pi j / n`.
//!
//! With the default `n = 9` and the world-frame action these are hold and the eight compass
//! moves N, NE, E, SE, S, SW, W, NW at the full speed of a unit action (`task.action
//! .max_speed_m_s`; a diagonal is capped to that speed, not faster); `n = 8` without hold is the
//! eight compass moves alone, and `n = 4` without hold (`config/lab.toml`'s setting) the four
//! axis moves N, E, S, W. In the body frame the axes are forward and right. The yaw rate
//! is always 0.
//!
//! [`ActorHead::to_action`] turns an actor output into the continuous action: a tanh head's
//! output is the action itself; a Gumbel head's output (logits, or a one-hot sample) becomes
//! the move of its largest entry.

use crate::config::ActorHead;
use crate::gumbel::argmax;

/// The continuous action of discrete move `index` among `actions` moves, move 0 being hold when
/// `hold` (see the module docs); `index` past the last move is hold.
pub fn move_action(index: usize, actions: usize, hold: bool) -> [f32; 3] {
    let (j, moves) = if hold {
        if index == 0 {
            return [0.0; 3];
        }
        (index - 1, actions.saturating_sub(1))
    } else {
        (index, actions)
    };
    if index >= actions || moves == 0 {
        return [0.0; 3];
    }
    let bearing = std::f64::consts::TAU * j as f64 / moves as f64;
    let (s, c) = bearing.sin_cos();
    // exact zeros on the axes, so N is (1, 0) and not (1, 1e-17)
    let clean = |x: f64| if x.abs() < 1e-12 { 0.0 } else { x as f32 };
    [clean(c), clean(s), 0.0]
}

/// `l / T`, and `l` itself at `T = 1` (so the default keeps the bits it always had).
#[inline]
pub fn scaled_logit(l: f32, temperature: f32) -> f32 {
    if temperature == 1.0 {
        l
    } else {
        l / temperature
    }
}

impl ActorHead {
    /// The continuous action (first three components) for the actor output `out`: a tanh
    /// head's first three values, or the move of a Gumbel head's largest entry. `out` shorter
    /// than three values (a tanh head) fills the rest with 0.
    pub fn to_action(&self, out: &[f32]) -> [f32; 3] {
        match self {
            ActorHead::Tanh => {
                let mut a = [0.0; 3];
                for (x, &v) in a.iter_mut().zip(out) {
                    *x = v;
                }
                a
            }
            ActorHead::Gumbel { actions, hold, .. } => move_action(argmax(out), *actions, *hold),
        }
    }

    /// What a frozen actor flies for the output `out`: [`Self::to_action`], except that a
    /// Gumbel head with `discrete_sample` draws its move from its categorical policy at
    /// `temperature` (the Gumbel-max trick, `argmax(l / T + g)`, one draw per logit from `rng`;
    /// at `T = 1` exactly `argmax(l + g)`).
    pub fn frozen_action<R: rand::Rng + ?Sized>(
        &self,
        out: &[f32],
        temperature: f32,
        rng: &mut R,
    ) -> [f32; 3] {
        match self {
            ActorHead::Gumbel {
                actions,
                hold,
                sample: true,
                ..
            } => {
                let mut best = (0, f32::NEG_INFINITY);
                for (j, &l) in out.iter().enumerate() {
                    let v = scaled_logit(l, temperature) + crate::random::gumbel(rng);
                    if v > best.1 {
                        best = (j, v);
                    }
                }
                move_action(best.0, *actions, *hold)
            }
            _ => self.to_action(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gumbel::GumbelSoftmax;

    #[test]
    fn four_moves_without_hold_are_north_east_south_west() {
        let moves: Vec<[f32; 3]> = (0..4).map(|j| move_action(j, 4, false)).collect();
        assert_eq!(
            moves,
            vec![
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0]
            ]
        );
    }

    #[test]
    fn nine_moves_are_hold_and_the_compass_at_full_speed() {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let want = [
            [0.0, 0.0],
            [1.0, 0.0],
            [h, h],
            [0.0, 1.0],
            [-h, h],
            [-1.0, 0.0],
            [-h, -h],
            [0.0, -1.0],
            [h, -h],
        ];
        for (j, w) in want.iter().enumerate() {
            let a = move_action(j, 9, true);
            assert!(
                (a[0] - w[0]).abs() < 1e-6 && (a[1] - w[1]).abs() < 1e-6,
                "{j}: {a:?}"
            );
            assert_eq!(a[2], 0.0);
        }
        assert_eq!(move_action(9, 9, true), [0.0; 3], "out of range is hold");
        // without hold, eight moves from north
        assert_eq!(move_action(0, 8, false), [1.0, 0.0, 0.0]);
        assert_eq!(move_action(2, 8, false), [0.0, 1.0, 0.0]);
    }

    #[test]
    fn heads_turn_outputs_into_actions() {
        assert_eq!(
            ActorHead::Tanh.to_action(&[0.5, -0.25, 1.0]),
            [0.5, -0.25, 1.0]
        );
        let g = ActorHead::Gumbel {
            actions: 9,
            hold: true,
            sample: false,
            softmax: GumbelSoftmax {
                temperature: 1.0,
                hard: true,
            },
        };
        let mut logits = [0.0f32; 9];
        logits[3] = 2.0;
        assert_eq!(g.to_action(&logits), [0.0, 1.0, 0.0], "east");
        assert_eq!(g.to_action(&[0.0; 9]), [0.0; 3], "ties go to hold");
    }

    #[test]
    fn a_sampling_head_draws_moves_at_the_softmax_rates() {
        use rand::SeedableRng;
        let g = ActorHead::Gumbel {
            actions: 2,
            hold: false,
            sample: true,
            softmax: GumbelSoftmax {
                temperature: 1.0,
                hard: true,
            },
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // logits (ln 3, 0): move 0 (north) with probability 3/4
        let logits = [3.0f32.ln(), 0.0];
        let trials = 20_000;
        let north = (0..trials)
            .filter(|_| g.frozen_action(&logits, 1.0, &mut rng)[0] > 0.5)
            .count();
        let rate = north as f64 / f64::from(trials);
        assert!((rate - 0.75).abs() < 0.015, "rate {rate}");
    }
}
