//! [`GumbelSoftmax`]: the differentiable categorical head of the discrete-action actor variant
//! (Jang et al. 2017, the trick the paper cites).
//!
//! For logits `l [B x n]`, Gumbel noise `g_j = -ln(-ln u_j)` and temperature `tau`:
//!
//! ```text
//! y_soft = softmax((l + g) / tau)                                   [B x n]
//! y      = y_soft                         (soft)
//! y      = one_hot(argmax y_soft)         (hard, straight-through: forward one-hot,
//!                                          backward as if y = y_soft)
//! dL/dl  = (1 / tau) * y_soft * (dL/dy - sum_j dL/dy_j y_soft_j)
//! ```
//!
//! Ties in the hard argmax go to the lowest index.

use rand::Rng;

use crate::activation::{softmax_backward_rows, softmax_rows};
use crate::random;

/// Gumbel-softmax settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GumbelSoftmax {
    /// Softmax temperature `tau > 0` (lower is closer to one-hot).
    pub temperature: f32,
    /// Straight-through: emit one-hot samples, backpropagate the soft gradient.
    pub hard: bool,
}

/// Forward record of a [`GumbelSoftmax`] head.
#[derive(Debug, Clone, Default)]
pub struct GumbelTape {
    n: usize,
    noise: Vec<f32>,
    soft: Vec<f32>,
    out: Vec<f32>,
    scratch: Vec<f32>,
}

impl GumbelTape {
    /// The soft sample `y_soft` of the last forward pass.
    pub fn soft(&self) -> &[f32] {
        &self.soft
    }

    /// The Gumbel noise drawn in the last forward pass.
    pub fn noise(&self) -> &[f32] {
        &self.noise
    }
}

impl GumbelSoftmax {
    /// Samples `y [batch x n]` for `logits [batch x n]`, drawing one Gumbel per entry from `rng`
    /// (row-major order).
    pub fn forward<'t, R: Rng + ?Sized>(
        &self,
        logits: &[f32],
        n: usize,
        rng: &mut R,
        tape: &'t mut GumbelTape,
    ) -> &'t [f32] {
        tape.noise.clear();
        tape.noise
            .extend((0..logits.len()).map(|_| random::gumbel(rng)));
        self.run(logits, n, tape)
    }

    /// As [`GumbelSoftmax::forward`] with given noise (for tests and replays).
    pub fn forward_with_noise<'t>(
        &self,
        logits: &[f32],
        noise: &[f32],
        n: usize,
        tape: &'t mut GumbelTape,
    ) -> &'t [f32] {
        tape.noise.clear();
        tape.noise.extend_from_slice(noise);
        self.run(logits, n, tape)
    }

    /// The forward pass with the noise already on the tape.
    fn run<'t>(&self, logits: &[f32], n: usize, tape: &'t mut GumbelTape) -> &'t [f32] {
        assert!(
            n > 0 && logits.len().is_multiple_of(n),
            "logits must be [batch x {n}]"
        );
        assert_eq!(logits.len(), tape.noise.len(), "one Gumbel draw per logit");
        tape.n = n;
        let inv_t = 1.0 / self.temperature;
        tape.scratch.clear();
        tape.scratch
            .extend(logits.iter().zip(&tape.noise).map(|(l, g)| (l + g) * inv_t));
        tape.soft.resize(logits.len(), 0.0);
        softmax_rows(&tape.scratch, n, &mut tape.soft);
        tape.out.clear();
        if self.hard {
            for row in tape.soft.chunks_exact(n) {
                let best = argmax(row);
                tape.out
                    .extend((0..n).map(|j| if j == best { 1.0 } else { 0.0 }));
            }
        } else {
            tape.out.extend_from_slice(&tape.soft);
        }
        &tape.out
    }

    /// `dL/dlogits` for `dL/dy` (straight-through when hard), written into `d_logits`.
    pub fn backward(&self, tape: &GumbelTape, d_y: &[f32], d_logits: &mut [f32]) {
        softmax_backward_rows(&tape.soft, d_y, tape.n, d_logits);
        let inv_t = 1.0 / self.temperature;
        d_logits.iter_mut().for_each(|d| *d *= inv_t);
    }
}

/// Index of the largest entry (the first of equal maxima; NaN never wins).
pub fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (j, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = j;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{check_input_grad, dot, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Soft Gumbel-softmax gradient against central differences with the noise held fixed; the
    /// hard variant emits one-hot rows and backpropagates exactly the soft gradient.
    #[test]
    fn gumbel_softmax_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 5;
        let logits = random_vec(&mut rng, 2 * n, 2.0);
        let noise: Vec<f32> = (0..2 * n).map(|_| random::gumbel(&mut rng)).collect();
        let c = random_vec(&mut rng, 2 * n, 1.0);
        let soft = GumbelSoftmax {
            temperature: 0.7,
            hard: false,
        };
        let mut tape = GumbelTape::default();
        soft.forward_with_noise(&logits, &noise, n, &mut tape);
        let mut d = vec![0.0; 2 * n];
        soft.backward(&tape, &c, &mut d);
        check_input_grad(
            &d,
            &logits,
            |l| {
                dot(
                    &c,
                    soft.forward_with_noise(l, &noise, n, &mut GumbelTape::default()),
                )
            },
            "gumbel soft",
        );

        let hard = GumbelSoftmax { hard: true, ..soft };
        let y = hard
            .forward_with_noise(&logits, &noise, n, &mut tape)
            .to_vec();
        for (row, s) in y.chunks(n).zip(tape.soft().chunks(n)) {
            assert_eq!(row.iter().sum::<f32>(), 1.0);
            assert_eq!(row[argmax(s)], 1.0);
        }
        let mut dh = vec![0.0; 2 * n];
        hard.backward(&tape, &c, &mut dh);
        assert_eq!(dh, d, "straight-through uses the soft gradient");
    }

    #[test]
    fn hard_samples_follow_softmax_probabilities() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let logits = [0.0f32, 1.0, -1.0];
        let mut probs = [0.0f32; 3];
        softmax_rows(&logits, 3, &mut probs);
        let head = GumbelSoftmax {
            temperature: 1.0,
            hard: true,
        };
        let mut tape = GumbelTape::default();
        let mut counts = [0usize; 3];
        let draws = 30_000;
        for _ in 0..draws {
            let y = head.forward(&logits, 3, &mut rng, &mut tape);
            counts[argmax(y)] += 1;
        }
        for (c, p) in counts.iter().zip(probs) {
            assert!(
                (*c as f32 / draws as f32 - p).abs() < 0.01,
                "{counts:?} vs {probs:?}"
            );
        }
        assert_eq!(tape.noise().len(), 3);
    }
}
