//! [`ExpectedGradient`]: the DDPG learners' actor step for a Gumbel head with
//! `discrete_actor_gradient = "expected"` (HMAAC's and MAAC's; MAAC's critic values each move
//! beside the team's stored actions), and HMAAC's coordination gradient that goes with it.
//!
//! The actor ascends the policy-weighted value of every move, `V(o, a_c) = sum_j pi_j(o, a_c)
//! Q(o, e_j)` with `pi = softmax(mu(o, a_c))` and `e_j` the one-hot of move `j`: one critic pass
//! over the `K` moves of every row and no sampling noise. Its loss gradient at the logits is
//! `-(1/n) p_j (Q_j - V)`; the CP's `dQ_i/da_c` is `dV/da_c`.

use super::critic_action::CriticAction;
use super::ddpg::DdpgCore;

/// The scratch of the expected gradient: every row's observation `K` times, the `K` one-hots,
/// the logits and their softmax.
#[derive(Debug, Clone, Default)]
pub(super) struct ExpectedGradient {
    every_move_obs: Vec<f32>,
    every_move: Vec<f32>,
    logits: Vec<f32>,
    probs: Vec<f32>,
}

impl ExpectedGradient {
    /// The actor step on the core's minibatch: loss
    /// `-mean_rows sum_j pi_j Q(o, e_j) - alpha mean H(pi) + preact_l2 * mean(z^2)`; returns
    /// (mean `V` before the step, gradient norm).
    pub(super) fn actor_step(&mut self, core: &mut DdpgCore) -> (f32, f32) {
        let n = core.batch.size;
        let k = core.action_dim();
        let actor_coord = core.critic_action().actor_input(&core.batch.coord);
        let logits = core
            .actor
            .forward(&core.batch.obs, actor_coord, n, &mut core.actor_tape);
        self.logits.clear();
        self.logits.extend_from_slice(logits);
        let obs = std::mem::take(&mut core.batch.obs);
        let coord = std::mem::take(&mut core.batch.coord);
        let q = self.every_move_q(core, &obs, &coord, n, k).to_vec();
        core.batch.obs = obs;
        core.batch.coord = coord;
        let mean_v = self.logit_gradient(&q, n, k, &mut core.d_action);
        let w = core.head.entropy_bonus() / n as f32;
        super::head::add_entropy_bonus(&self.logits, &mut core.d_action, k, w, &mut self.probs);
        core.backprop_actor();
        (mean_v, core.step_actor())
    }

    /// `d/da_c` of `V(o, a_c)` for each of the `n` rows of `obs` and `coord`, `[n x k]`.
    pub(super) fn coord_gradients(
        &mut self,
        core: &mut DdpgCore,
        obs: &[f32],
        coord: &[f32],
        n: usize,
    ) -> Vec<f32> {
        let k = core.action_dim();
        let logits = core.actor.forward(obs, coord, n, &mut core.actor_tape);
        self.logits.clear();
        self.logits.extend_from_slice(logits);
        let q = self.every_move_q(core, obs, &[], n, k).to_vec();
        self.logit_gradient(&q, n, k, &mut core.d_action);
        // ascend (the loss gradient's sign flipped), and undo the mean over rows: each row is
        // its own UAV's gradient (for one row, exactly the negation)
        let scale = -(n as f32);
        let d: Vec<f32> = core.d_action.iter().map(|g| g * scale).collect();
        core.actor
            .backward(
                &mut core.actor_tape,
                &d,
                None,
                crate::actor::ActorWrt::Coord,
            )
            .coord
            .to_vec()
    }

    /// The critic's value of every one of the `k` moves for each of the `n` observations
    /// `obs` (rows of `obs_dim`): `[n x k]`, row-major. A critic over the team's action (MAAC)
    /// takes each row's stored team action `team` (`[n x width]`) with the own block set to the
    /// move; HMAAC's critic takes the move alone (`team` is not read).
    fn every_move_q<'c>(
        &mut self,
        core: &'c mut DdpgCore,
        obs: &[f32],
        team: &[f32],
        n: usize,
        k: usize,
    ) -> &'c [f32] {
        let d = obs.len() / n.max(1);
        let critic_action = core.critic_action();
        let (width, own) = (critic_action.width(k), critic_action.own_block(k));
        self.every_move_obs.clear();
        self.every_move.clear();
        for (r, row) in obs.chunks_exact(d).enumerate() {
            for j in 0..k {
                self.every_move_obs.extend_from_slice(row);
                let at = self.every_move.len();
                match critic_action {
                    CriticAction::Own => self.every_move.resize(at + k, 0.0),
                    CriticAction::Team { .. } => self
                        .every_move
                        .extend_from_slice(&team[r * width..(r + 1) * width]),
                }
                for (m, x) in self.every_move[at + own.start..at + own.end]
                    .iter_mut()
                    .enumerate()
                {
                    *x = f32::from(m == j);
                }
            }
        }
        core.critic.forward(
            &self.every_move_obs,
            &self.every_move,
            n * k,
            &mut core.critic_tape,
        )
    }

    /// `dL/dl` of `L = -(1/n) sum_rows sum_j p_j Q_j` (`p = softmax(l)`) into `d_logits`:
    /// `-(1/n) p_j (Q_j - V)`, `V = sum_j p_j Q_j`; returns the mean `V`. `self.logits` holds
    /// the logits, `q` every move's value (`[n x k]`).
    fn logit_gradient(&mut self, q: &[f32], n: usize, k: usize, d_logits: &mut Vec<f32>) -> f32 {
        let inv = 1.0 / n as f32;
        d_logits.clear();
        self.probs.resize(k, 0.0);
        let mut mean_v = 0.0f64;
        for (l, qs) in self.logits.chunks_exact(k).zip(q.chunks_exact(k)) {
            crate::activation::softmax_rows(l, k, &mut self.probs);
            let v: f32 = self.probs.iter().zip(qs).map(|(&p, &q)| p * q).sum();
            mean_v += f64::from(v);
            d_logits.extend(self.probs.iter().zip(qs).map(|(&p, &q)| -inv * p * (q - v)));
        }
        (mean_v / n as f64) as f32
    }
}
