//! [`SetRows`]: the per-UAV half of a [`SetPolicy`] forward pass, kept per slot so the CP can
//! compute it as each observation arrives instead of inside the decision step.
//!
//! Of the set policy's multiply-adds (see [`crate::high_level`]), everything but the pool and
//! what follows it depends on one UAV's observation alone: the encoder `e_i = phi(o_i)` and the
//! embedding half of rho's first layer, `e_i W_e^T`. A slot holds both for one UAV, with the
//! encoder's activations (which backward reads). [`SetPolicy::encode_slots`] fills slots,
//! several at a time when several observations are waiting (one batched product); the decision
//! step then reads the slots in place, pools, adds the pooled half `p W_p^T + b` once, and runs
//! the rest of the head ([`SetPolicy::forward_slots`]): at 200 UAVs and the default sizes about
//! 2 % of the multiply-adds of [`SetPolicy::forward`]. Copying the slots' rows into the step's
//! tape, which only backward needs, is left to [`SetPolicy::record_slots`], once the actions
//! are out.
//!
//! The result is [`SetPolicy::forward`]'s: the same products, summed in the same order, so the
//! same bits whenever both take the row kernels (batches of up to
//! 24 (`SMALL_BATCH_ROWS` in the kernels) rows), and at any size when the policy's products
//! are routed through the row kernels ([`crate::Route::Rows`], as the groundstation's CP does);
//! by default a larger batch goes to the gemm in either, whose rounding can differ in the last
//! bits (tests hold both). A slot is only valid for the
//! parameters it was encoded with: the owner re-encodes after every optimiser step.

use crate::high_level::{SetPolicy, SetTape};
use crate::network::Network;

/// Per-slot encodings of a [`SetPolicy`] (one slot per UAV the owner may hear from).
#[derive(Debug, Clone, Default)]
pub struct SetRows {
    slots: usize,
    /// Widths of `acts`: the observation, then every encoder layer's output.
    widths: Vec<usize>,
    /// `acts[0]` the observation rows, `acts[l + 1]` encoder layer `l`'s output, `[slots x w]`.
    acts: Vec<Vec<f32>>,
    /// `e_i W_e^T` per slot, `[slots x h]` (rho's first layer on the embedding, no bias).
    partial: Vec<f32>,
    /// The same for a batch being encoded.
    scratch: Vec<Vec<f32>>,
    scratch_partial: Vec<f32>,
}

impl SetRows {
    /// `slots` empty slots for `policy` (its observation width and layer sizes).
    pub fn new(policy: &SetPolicy, slots: usize) -> Self {
        let (phi, rho) = policy.stacks();
        let widths = phi.sizes();
        Self {
            slots,
            acts: widths.iter().map(|w| vec![0.0; slots * w]).collect(),
            partial: vec![0.0; slots * rho.layers()[0].n_out],
            widths,
            scratch: Vec::new(),
            scratch_partial: Vec::new(),
        }
    }

    /// Slots.
    pub fn slots(&self) -> usize {
        self.slots
    }

    /// Slot `slot`'s observation row, to fill before [`SetPolicy::encode_slots`].
    ///
    /// # Panics
    /// If `slot` is out of range.
    pub fn observation_mut(&mut self, slot: usize) -> &mut [f32] {
        let w = self.widths[0];
        &mut self.acts[0][slot * w..(slot + 1) * w]
    }

    /// Slot `slot`'s observation row.
    ///
    /// # Panics
    /// If `slot` is out of range.
    pub fn observation(&self, slot: usize) -> &[f32] {
        let w = self.widths[0];
        &self.acts[0][slot * w..(slot + 1) * w]
    }

    fn check(&self, policy: &SetPolicy) {
        let (phi, rho) = policy.stacks();
        let widths = std::iter::once(phi.n_in()).chain(phi.layers().iter().map(|l| l.n_out));
        assert!(
            self.widths.iter().copied().eq(widths)
                && self.partial.len() == self.slots * rho.layers()[0].n_out,
            "set rows were built for another policy's sizes"
        );
    }
}

impl SetPolicy {
    /// Encodes the slots `slots` of `rows` (their observation rows already written) in one
    /// batch: the encoder's activations and `e_i W_e^T` of each.
    ///
    /// # Panics
    /// If `rows` was built for other sizes or a slot is out of range.
    pub fn encode_slots(&self, rows: &mut SetRows, slots: &[usize]) {
        rows.check(self);
        let n = slots.len();
        if n == 0 {
            return;
        }
        let (phi, rho) = self.stacks();
        let params = self.params();
        let SetRows {
            widths,
            acts,
            partial,
            scratch,
            scratch_partial,
            ..
        } = rows;
        scratch.resize_with(widths.len(), Vec::new);
        for (buf, w) in scratch.iter_mut().zip(widths.iter()) {
            buf.resize(n * w, 0.0);
        }
        let w0 = widths[0];
        for (row, &s) in scratch[0].chunks_exact_mut(w0).zip(slots) {
            row.copy_from_slice(&acts[0][s * w0..(s + 1) * w0]);
        }
        for (l, layer) in phi.layers().iter().enumerate() {
            let (before, after) = scratch.split_at_mut(l + 1);
            layer.forward(phi.route(), params, &before[l], n, &mut after[0]);
            phi.activation(l).apply(&mut after[0]);
        }
        let first = &rho.layers()[0];
        let (h, e_dim) = (first.n_out, phi.n_out());
        scratch_partial.clear();
        scratch_partial.resize(n * h, 0.0);
        let embedding = &scratch[widths.len() - 1];
        first.forward_cols(rho.route(), params, embedding, n, 0..e_dim, scratch_partial);
        for (j, &s) in slots.iter().enumerate() {
            for (l, &w) in widths.iter().enumerate().skip(1) {
                acts[l][s * w..(s + 1) * w].copy_from_slice(&scratch[l][j * w..(j + 1) * w]);
            }
            partial[s * h..(s + 1) * h].copy_from_slice(&scratch_partial[j * h..(j + 1) * h]);
        }
    }

    /// `a_c [n x k]` for the UAVs whose encoded slots are `order` (row `i` is slot
    /// `order[i]`, `n = order.len() >= 1`), every slot encoded with the current parameters.
    /// Reads the slots in place: the pool of their embeddings, the pooled half of rho's first
    /// layer once, each slot's own half added, the rest of the head. The tape records the head
    /// only; [`Self::record_slots`] (after the actions are sent, before the slots change) copies
    /// the slots' rows in, and only then may [`Self::backward`] use it (it panics before).
    ///
    /// # Panics
    /// If `order` is empty, a slot is out of range, or `rows` was built for other sizes.
    pub fn forward_slots<'t>(
        &self,
        rows: &SetRows,
        order: &[usize],
        tape: &'t mut SetTape,
    ) -> &'t [f32] {
        rows.check(self);
        let agents = order.len();
        assert!(agents > 0, "set policy needs at least one UAV");
        let (phi, rho) = self.stacks();
        let params = self.params();
        let e_dim = phi.n_out();
        let embedding = &rows.acts[rows.widths.len() - 1];
        tape.agents = agents;
        tape.unrecorded = true;
        // the pool, summed in the order forward sums it
        let pool = &mut tape.pool;
        pool.clear();
        pool.resize(e_dim, 0.0);
        for &s in order {
            let ej = &embedding[s * e_dim..(s + 1) * e_dim];
            pool.iter_mut().zip(ej).for_each(|(p, v)| *p += v);
        }
        let inv = 1.0 / agents as f32;
        pool.iter_mut().for_each(|p| *p *= inv);
        // rho's input is sized here and written by `record_slots`
        rho.input(&mut tape.rho, agents);
        let (pool, partial) = (&tape.pool, &rows.partial);
        rho.run_with_first(params, &mut tape.rho, |layer, _z, _rows, y| {
            let n_out = layer.n_out;
            let (pooled, rest) = y.split_at_mut(n_out);
            pooled.copy_from_slice(layer.bias(params));
            layer.forward_cols(rho.route(), params, pool, 1, e_dim..2 * e_dim, pooled);
            for row in rest.chunks_exact_mut(n_out) {
                row.copy_from_slice(pooled);
            }
            for (row, &s) in y.chunks_exact_mut(n_out).zip(order) {
                let own = &partial[s * n_out..(s + 1) * n_out];
                row.iter_mut().zip(own).for_each(|(v, p)| *v += p);
            }
        })
    }

    /// Completes a tape of [`Self::forward_slots`] on the same `rows` and `order` (unchanged
    /// since): the encoder's activations of each slot and rho's input `[e_i | p]`, as
    /// [`Self::forward`] records them; the tape is then ready for [`Self::backward`].
    ///
    /// # Panics
    /// If `order` does not match the tape's UAV count, or as [`Self::forward_slots`].
    pub fn record_slots(&self, rows: &SetRows, order: &[usize], tape: &mut SetTape) {
        rows.check(self);
        let agents = order.len();
        assert_eq!(agents, tape.agents, "record_slots: another step's order");
        let (phi, rho) = self.stacks();
        let e_dim = phi.n_out();
        let acts = phi.acts_mut(&mut tape.phi, agents);
        for ((act, src), &w) in acts.iter_mut().zip(&rows.acts).zip(&rows.widths) {
            for (row, &s) in act.chunks_exact_mut(w).zip(order) {
                row.copy_from_slice(&src[s * w..(s + 1) * w]);
            }
        }
        let embedding = &rows.acts[rows.widths.len() - 1];
        let input = rho.input(&mut tape.rho, agents);
        for (row, &s) in input.chunks_exact_mut(2 * e_dim).zip(order) {
            row[..e_dim].copy_from_slice(&embedding[s * e_dim..(s + 1) * e_dim]);
            row[e_dim..].copy_from_slice(&tape.pool);
        }
        tape.unrecorded = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense::Init;
    use crate::gradcheck::random_vec;
    use crate::high_level::SetTape;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn policy(rng: &mut ChaCha8Rng) -> SetPolicy {
        SetPolicy::new(9, 3, &[16, 12], &[10], Init::Torch, rng)
    }

    /// Slots encoded in several batches, in any order, give `forward`'s actions and a tape
    /// whose backward gives `forward`'s gradients.
    fn agrees_with_forward(agents: usize, exact: bool, route: crate::Route) {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let mut p = policy(&mut rng);
        p.set_route(route);
        let obs = random_vec(&mut rng, agents * 9, 1.0);
        let mut tape = SetTape::default();
        let want = p.forward(&obs, 1, agents, &mut tape).to_vec();
        let d = random_vec(&mut rng, agents * 3, 1.0);
        let mut want_g = p.zero_gradients();
        p.backward(&mut tape, &d, &mut want_g);

        // UAV i sits in slot (7 i + 3) mod slots, encoded in three uneven batches
        let slots = agents * 7 + 5;
        let order: Vec<usize> = (0..agents).map(|i| (7 * i + 3) % slots).collect();
        let mut rows = SetRows::new(&p, slots);
        for (i, &s) in order.iter().enumerate() {
            rows.observation_mut(s)
                .copy_from_slice(&obs[i * 9..(i + 1) * 9]);
        }
        let (a, b) = (agents / 3, agents / 2);
        p.encode_slots(&mut rows, &order[b..]);
        p.encode_slots(&mut rows, &order[..a]);
        p.encode_slots(&mut rows, &order[a..b]);
        let mut ours_tape = SetTape::default();
        let got = p.forward_slots(&rows, &order, &mut ours_tape).to_vec();
        p.record_slots(&rows, &order, &mut ours_tape);
        let mut got_g = p.zero_gradients();
        p.backward(&mut ours_tape, &d, &mut got_g);
        if exact {
            assert_eq!(got, want, "{agents} UAVs: the same bits");
            assert_eq!(got_g.as_slice(), want_g.as_slice());
        } else {
            for (x, y) in got.iter().zip(&want) {
                assert!((x - y).abs() < 1e-5, "{agents} UAVs: {x} vs {y}");
            }
            for (x, y) in got_g.as_slice().iter().zip(want_g.as_slice()) {
                assert!((x - y).abs() < 1e-4 * (1.0 + y.abs()), "{x} vs {y}");
            }
        }
    }

    #[test]
    fn encoded_slots_give_forwards_actions_and_gradients_to_the_bit_for_small_teams() {
        for agents in [1, 2, 6, 24] {
            agrees_with_forward(agents, true, crate::Route::Auto);
        }
    }

    #[test]
    fn encoded_slots_agree_with_the_gemm_forward_of_large_teams() {
        agrees_with_forward(200, false, crate::Route::Auto);
    }

    /// The groundstation's route: the row kernels at any size, so the same bits at 200 too.
    #[test]
    fn on_the_row_route_large_teams_match_to_the_bit() {
        agrees_with_forward(200, true, crate::Route::Rows);
    }

    #[test]
    #[should_panic(expected = "before record_slots")]
    fn a_tape_not_yet_recorded_is_refused_by_backward() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let p = policy(&mut rng);
        let mut rows = SetRows::new(&p, 3);
        p.encode_slots(&mut rows, &[0, 2]);
        let mut tape = SetTape::default();
        p.forward_slots(&rows, &[2, 0], &mut tape);
        let mut g = p.zero_gradients();
        p.backward(&mut tape, &[0.0; 6], &mut g);
    }

    #[test]
    #[should_panic(expected = "another policy's sizes")]
    fn rows_of_other_sizes_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let p = policy(&mut rng);
        let other = SetPolicy::new(9, 3, &[8], &[10], Init::Torch, &mut rng);
        let mut rows = SetRows::new(&other, 2);
        p.encode_slots(&mut rows, &[0]);
    }
}
