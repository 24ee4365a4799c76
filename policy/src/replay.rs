//! [`ReplayBuffer`]: a UAV's local experience `D_i` of transitions `<o, a, a_c, r, o', a_c', done>`,
//! a fixed-capacity ring of flat `f32` rows, sampled uniformly with replacement into a named
//! [`Batch`] from the caller's seeded RNG.
//!
//! Row layout (width `2 obs + action + 2 coord + 2`):
//! `[o | a | a_c | r | o' | a_c' | done]`, `done` stored as `1.0` or `0.0`. Once full, each push
//! overwrites the oldest row. Sampling draws `batch` indices with [`crate::random::index`]
//! (one `next_u64` each) over the rows held, so a seed fixes the batch bit for bit.
//!
//! `done` should mark true terminal states only; an episode cut by the fixed horizon is not
//! terminal and its target should still bootstrap (`y = r + gamma (1 - done) Q'(o', mu'(o', a_c'))`).
//! The learner decides what it stores.

use rand::Rng;

use crate::random;

/// Widths of the stored vectors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TransitionDims {
    /// Observation width (`o`, `o'`).
    pub obs: usize,
    /// Action width (`a`; `3 N` for a MAAC joint action).
    pub action: usize,
    /// Coordination width (`a_c`, `a_c'`; 0 when unused).
    pub coord: usize,
}

impl TransitionDims {
    /// Floats per stored row.
    pub const fn row_len(&self) -> usize {
        2 * self.obs + self.action + 2 * self.coord + 2
    }
}

/// One transition to store (borrowed).
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// `o_t`.
    pub obs: &'a [f32],
    /// `a_t` as executed (with noise, clamped).
    pub action: &'a [f32],
    /// `a_c` the UAV acted on (the latest it held).
    pub coord: &'a [f32],
    /// `r_t`.
    pub reward: f32,
    /// `o_{t+1}`.
    pub next_obs: &'a [f32],
    /// `a_c` held at `t + 1` (the target of eq. 7 uses it).
    pub next_coord: &'a [f32],
    /// Whether `o_{t+1}` is terminal.
    pub done: bool,
}

/// One non-terminal transition, owned: what waits to be stored while the learner is busy
/// elsewhere (the onboard's learning thread, the lab's shared learner on its own thread).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedTransition {
    /// `o`.
    pub obs: Vec<f32>,
    /// `a` as flown, in `[-1, 1]^3` (or the one-hot of a discrete head).
    pub action: Vec<f32>,
    /// `a_c` acted on.
    pub coord: Vec<f32>,
    /// `r`.
    pub reward: f32,
    /// `o'`.
    pub next_obs: Vec<f32>,
    /// `a_c'`, the coordination action held at the next step.
    pub next_coord: Vec<f32>,
}

impl OwnedTransition {
    /// A copy of `t` (its `done` is dropped: the world has no terminal states).
    pub fn of(t: &Transition<'_>) -> Self {
        Self {
            obs: t.obs.to_vec(),
            action: t.action.to_vec(),
            coord: t.coord.to_vec(),
            reward: t.reward,
            next_obs: t.next_obs.to_vec(),
            next_coord: t.next_coord.to_vec(),
        }
    }

    /// The transition to store, `done = false`.
    pub fn as_transition(&self) -> Transition<'_> {
        Transition {
            obs: &self.obs,
            action: &self.action,
            coord: &self.coord,
            reward: self.reward,
            next_obs: &self.next_obs,
            next_coord: &self.next_coord,
            done: false,
        }
    }
}

/// A sampled minibatch, row-major, `size` rows per field.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// Number of rows.
    pub size: usize,
    /// `[size x obs]`.
    pub obs: Vec<f32>,
    /// `[size x action]`.
    pub action: Vec<f32>,
    /// `[size x coord]`.
    pub coord: Vec<f32>,
    /// `[size]`.
    pub reward: Vec<f32>,
    /// `[size x obs]`.
    pub next_obs: Vec<f32>,
    /// `[size x coord]`.
    pub next_coord: Vec<f32>,
    /// `[size]`, `1.0` where the next state is terminal, else `0.0` (a mask for the target).
    pub done: Vec<f32>,
}

/// A fixed-capacity ring buffer of transitions.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    dims: TransitionDims,
    capacity: usize,
    data: Vec<f32>,
    len: usize,
    next: usize,
    pushed: u64,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` rows (allocated up front).
    ///
    /// # Panics
    /// If `capacity` is 0.
    pub fn new(dims: TransitionDims, capacity: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be at least 1");
        Self {
            dims,
            capacity,
            data: vec![0.0; capacity * dims.row_len()],
            len: 0,
            next: 0,
            pushed: 0,
        }
    }

    /// The stored widths.
    pub fn dims(&self) -> TransitionDims {
        self.dims
    }

    /// Rows currently held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum rows held.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions pushed over the buffer's life (including overwritten ones).
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Stores a transition, overwriting the oldest when full.
    ///
    /// # Panics
    /// If a slice length does not match the dims.
    pub fn push(&mut self, t: &Transition<'_>) {
        let d = self.dims;
        assert!(
            t.obs.len() == d.obs
                && t.next_obs.len() == d.obs
                && t.action.len() == d.action
                && t.coord.len() == d.coord
                && t.next_coord.len() == d.coord,
            "transition lengths do not match {d:?}"
        );
        let w = d.row_len();
        let row = &mut self.data[self.next * w..(self.next + 1) * w];
        let mut at = 0;
        for part in [
            t.obs,
            t.action,
            t.coord,
            &[t.reward],
            t.next_obs,
            t.next_coord,
        ] {
            row[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        row[at] = if t.done { 1.0 } else { 0.0 };
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
    }

    /// `batch` rows drawn uniformly with replacement.
    ///
    /// # Panics
    /// If the buffer is empty.
    pub fn sample<R: Rng + ?Sized>(&self, batch: usize, rng: &mut R) -> Batch {
        let mut out = Batch::default();
        self.sample_into(batch, rng, &mut out);
        out
    }

    /// As [`ReplayBuffer::sample`], reusing `out`'s allocations.
    pub fn sample_into<R: Rng + ?Sized>(&self, batch: usize, rng: &mut R, out: &mut Batch) {
        assert!(!self.is_empty(), "sampling from an empty replay buffer");
        let d = self.dims;
        let w = d.row_len();
        out.size = batch;
        for v in [
            &mut out.obs,
            &mut out.action,
            &mut out.coord,
            &mut out.reward,
            &mut out.next_obs,
            &mut out.next_coord,
            &mut out.done,
        ] {
            v.clear();
        }
        for _ in 0..batch {
            let i = random::index(rng, self.len);
            let row = &self.data[i * w..(i + 1) * w];
            let (o, rest) = row.split_at(d.obs);
            let (a, rest) = rest.split_at(d.action);
            let (c, rest) = rest.split_at(d.coord);
            let (r, rest) = rest.split_at(1);
            let (o2, rest) = rest.split_at(d.obs);
            let (c2, done) = rest.split_at(d.coord);
            out.obs.extend_from_slice(o);
            out.action.extend_from_slice(a);
            out.coord.extend_from_slice(c);
            out.reward.extend_from_slice(r);
            out.next_obs.extend_from_slice(o2);
            out.next_coord.extend_from_slice(c2);
            out.done.extend_from_slice(done);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const DIMS: TransitionDims = TransitionDims {
        obs: 2,
        action: 3,
        coord: 1,
    };

    /// Transition `id` has every field derived from `id`, so sampled rows can be checked.
    fn push_id(buf: &mut ReplayBuffer, id: f32) {
        buf.push(&Transition {
            obs: &[id, id + 0.1],
            action: &[-id, 0.5, 1.0],
            coord: &[id * 2.0],
            reward: id + 0.5,
            next_obs: &[id + 1.0, id + 1.1],
            next_coord: &[id * 3.0],
            done: (id as u32).is_multiple_of(2),
        });
    }

    #[test]
    fn sampling_is_seeded_and_covers_the_ring_after_wrap_around() {
        let mut buf = ReplayBuffer::new(DIMS, 16);
        for id in 0..40 {
            push_id(&mut buf, id as f32);
        }
        assert_eq!((buf.len(), buf.pushed()), (16, 40));
        let a = buf.sample(4000, &mut ChaCha8Rng::seed_from_u64(1));
        let b = buf.sample(4000, &mut ChaCha8Rng::seed_from_u64(1));
        let c = buf.sample(4000, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(a, b);
        assert_ne!(a.obs, c.obs);
        let mut seen = [0usize; 40];
        for r in 0..a.size {
            let id = a.obs[2 * r];
            // Every field of the row belongs to the same transition.
            assert_eq!(a.obs[2 * r + 1], id + 0.1);
            assert_eq!(&a.action[3 * r..3 * r + 3], &[-id, 0.5, 1.0]);
            assert_eq!(a.coord[r], id * 2.0);
            assert_eq!(a.reward[r], id + 0.5);
            assert_eq!(&a.next_obs[2 * r..2 * r + 2], &[id + 1.0, id + 1.1]);
            assert_eq!(a.next_coord[r], id * 3.0);
            assert_eq!(
                a.done[r],
                if (id as u32).is_multiple_of(2) {
                    1.0
                } else {
                    0.0
                }
            );
            seen[id as usize] += 1;
        }
        assert!(
            seen[..24].iter().all(|&n| n == 0),
            "overwritten rows were sampled"
        );
        assert!(
            seen[24..].iter().all(|&n| n > 150),
            "live rows not all sampled: {seen:?}"
        );
    }

    #[test]
    fn partial_buffer_samples_only_stored_rows() {
        let mut buf = ReplayBuffer::new(DIMS, 100);
        push_id(&mut buf, 7.0);
        push_id(&mut buf, 8.0);
        let mut batch = Batch::default();
        buf.sample_into(50, &mut ChaCha8Rng::seed_from_u64(3), &mut batch);
        assert_eq!(batch.size, 50);
        assert_eq!(batch.done.len(), 50);
        assert!(batch.obs.chunks(2).all(|o| o[0] == 7.0 || o[0] == 8.0));
    }

    #[test]
    #[should_panic(expected = "empty replay buffer")]
    fn sampling_an_empty_buffer_panics_with_a_message() {
        ReplayBuffer::new(DIMS, 4).sample(1, &mut ChaCha8Rng::seed_from_u64(0));
    }
}
