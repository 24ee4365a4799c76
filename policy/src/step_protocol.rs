//! The HMAAC step protocol, one set of rules for the lab, the onboard process and the
//! groundstation. Pure: no I/O, no clock.
//!
//! Every message of a decision step carries its [`StepKey`] `(episode, step)`: an observation
//! the UAV's (episode, step) of the upload, a coordination action the CP step that produced it.
//!
//! - **The newest wins** ([`Newest::offer`], the one "newer" rule): of one sender's keys, a
//!   larger `(episode, step)` (lexicographic: a new episode is newer than every step of the
//!   last) replaces the held one; an equal key is a duplicate and an older one a late or
//!   reordered copy, both ignored. A sender whose keys go back [`RESTART_AFTER`] times in a row,
//!   with no newer key between, has restarted its counter (an onboard process started again
//!   mid-episode, a simulator back at episode 0): that key is taken, and the count starts again.
//! - **Held within its episode** ([`in_episode`]): a held value counts only in the episode of
//!   its key. A UAV acts on the newest `a_c` of the episode it flies, zeros before the first
//!   one of that episode; the CP coordinates on each UAV's latest observation of the episode.
//! - **A transition waits for `a_c'`** ([`Acted`], [`Stepped`], [`PendingTransition`]): the
//!   step `(o_t, a_t, a_c,t, r_t, o_{t+1})` stays open until the UAV acts at `t + 1`, then
//!   completes with the `a_c` it acts on there: the one that arrived for `t + 1`, or the one
//!   held when the CP was silent. A world reset cuts it (no successor).
//! - **The CP keeps each UAV's latest observation** ([`ObservationTable`]): one [`Newest`] per
//!   UAV, stale for silent UAVs.

use crate::replay::OwnedTransition;

/// One CP decision step: `(episode, step)`.
pub type StepKey = (u64, u32);

/// Older keys in a row after which their sender is taken as restarted ([`Newest::offer`]).
pub const RESTART_AFTER: u32 = 3;

/// What [`Newest::offer`] made of a key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Newer than the held one (or the first): taken.
    Newer,
    /// The [`RESTART_AFTER`]-th older key in a row: the sender restarted, taken.
    Restart,
    /// The held key again: ignored.
    Duplicate,
    /// Older than the held one: ignored.
    Older,
}

impl Offer {
    /// Whether the offered value now is the held one.
    pub fn taken(self) -> bool {
        matches!(self, Offer::Newer | Offer::Restart)
    }
}

/// The newest value of one sender by its [`StepKey`] (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Newest<T> {
    held: Option<(StepKey, T)>,
    /// Older keys offered since the last one taken.
    older_in_a_row: u32,
}

impl<T> Default for Newest<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> Newest<T> {
    /// Holding nothing.
    pub const fn new() -> Self {
        Self {
            held: None,
            older_in_a_row: 0,
        }
    }

    /// Offers `value` sent at `key`: held if it is newer, or the sender has restarted.
    pub fn offer(&mut self, key: StepKey, value: T) -> Offer {
        let offer = self.judge(key);
        if offer.taken() {
            self.held = Some((key, value));
            self.older_in_a_row = 0;
        }
        offer
    }

    /// [`Self::offer`] of a borrowed `value`: when taken, the held value becomes a copy of it
    /// through [`Clone::clone_from`] (so its buffers are reused).
    pub fn offer_ref(&mut self, key: StepKey, value: &T) -> Offer
    where
        T: Clone,
    {
        let offer = self.judge(key);
        if offer.taken() {
            match &mut self.held {
                Some((held_key, held)) => {
                    *held_key = key;
                    held.clone_from(value);
                }
                None => self.held = Some((key, value.clone())),
            }
            self.older_in_a_row = 0;
        }
        offer
    }

    /// What an offer at `key` is (counting an older one towards a restart).
    fn judge(&mut self, key: StepKey) -> Offer {
        match &self.held {
            Some((held, _)) if key == *held => Offer::Duplicate,
            Some((held, _)) if key < *held => {
                self.older_in_a_row += 1;
                if self.older_in_a_row < RESTART_AFTER {
                    Offer::Older
                } else {
                    Offer::Restart
                }
            }
            _ => Offer::Newer,
        }
    }

    /// The held value with its key.
    pub fn get(&self) -> Option<(StepKey, &T)> {
        self.held.as_ref().map(|(k, v)| (*k, v))
    }

    /// The held value if it belongs to `episode`.
    pub fn in_episode(&self, episode: u64) -> Option<(StepKey, &T)> {
        in_episode(self.get(), episode)
    }

    /// The held key.
    pub fn key(&self) -> Option<StepKey> {
        self.held.as_ref().map(|(k, _)| *k)
    }

    /// Forgets the held value (a new episode of the lab, a reset table).
    pub fn clear(&mut self) {
        *self = Self::new();
    }
}

impl<T: AsRef<[f32]>> Newest<T> {
    /// The values to act on in `episode`: the held ones if they belong to it, else `zeros` (a
    /// UAV before the first `a_c` of its episode).
    pub fn in_episode_or<'a>(&'a self, episode: u64, zeros: &'a [f32]) -> &'a [f32] {
        self.in_episode(episode).map_or(zeros, |(_, v)| v.as_ref())
    }
}

/// `held` if its key belongs to `episode` (a value held from another episode counts as none).
pub fn in_episode<T>(held: Option<(StepKey, T)>, episode: u64) -> Option<(StepKey, T)> {
    held.filter(|(key, _)| key.0 == episode)
}

/// One step acted, `(o_t, a_t, a_c,t)`, waiting for `r_t` and `o_{t+1}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Acted {
    /// `o_t`.
    pub obs: Vec<f32>,
    /// `a_t` as stored (the action flown, or a discrete head's one-hot move).
    pub action: Vec<f32>,
    /// `a_c,t`, the coordination action acted on.
    pub coord: Vec<f32>,
}

impl Acted {
    /// The step flown: its reward `r_t` and the next observation `o_{t+1}`.
    pub fn stepped(self, reward: f32, next_obs: Vec<f32>) -> Stepped {
        Stepped {
            acted: self,
            reward,
            next_obs,
        }
    }
}

/// One step flown and rewarded, `(o_t, a_t, a_c,t, r_t, o_{t+1})`, waiting for `a_c'`.
#[derive(Debug, Clone, PartialEq)]
pub struct Stepped {
    /// `(o_t, a_t, a_c,t)`.
    pub acted: Acted,
    /// `r_t`.
    pub reward: f32,
    /// `o_{t+1}`.
    pub next_obs: Vec<f32>,
}

impl Stepped {
    /// The transition, completed with `a_c'` (`next_coord`).
    pub fn complete(self, next_coord: &[f32]) -> OwnedTransition {
        OwnedTransition {
            obs: self.acted.obs,
            action: self.acted.action,
            coord: self.acted.coord,
            reward: self.reward,
            next_obs: self.next_obs,
            next_coord: next_coord.to_vec(),
        }
    }
}

/// A UAV's open transition (see the module doc).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PendingTransition {
    open: Option<Stepped>,
}

impl PendingTransition {
    /// Opens the transition of a step flown (one left open is replaced).
    pub fn wait(&mut self, step: Stepped) {
        self.open = Some(step);
    }

    /// The open step, if any.
    pub fn open(&self) -> Option<&Stepped> {
        self.open.as_ref()
    }

    /// At the next step: completes the open transition with the `a_c'` the UAV acts on now.
    pub fn complete(&mut self, next_coord: &[f32]) -> Option<OwnedTransition> {
        self.open.take().map(|s| s.complete(next_coord))
    }

    /// Drops the open transition: the world was reset, so it has no successor.
    pub fn cut(&mut self) {
        self.open = None;
    }
}

/// The CP's latest observation of every UAV (see the module doc), UAVs `0..len`.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationTable<T> {
    rows: Vec<Newest<T>>,
}

impl<T> ObservationTable<T> {
    /// Room for `uavs` UAVs, none heard.
    pub fn new(uavs: usize) -> Self {
        Self {
            rows: (0..uavs).map(|_| Newest::new()).collect(),
        }
    }

    /// UAVs the table has room for.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether it has room for no UAV.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Offers UAV `uav`'s observation of `key`; `None` for a UAV beyond the table.
    pub fn offer(&mut self, uav: usize, key: StepKey, observation: T) -> Option<Offer> {
        Some(self.rows.get_mut(uav)?.offer(key, observation))
    }

    /// [`Self::offer`] of a borrowed observation, copied into the held one's buffers when taken
    /// ([`Newest::offer_ref`]).
    pub fn offer_ref(&mut self, uav: usize, key: StepKey, observation: &T) -> Option<Offer>
    where
        T: Clone,
    {
        Some(self.rows.get_mut(uav)?.offer_ref(key, observation))
    }

    /// UAV `uav`'s latest observation with its key.
    pub fn get(&self, uav: usize) -> Option<(StepKey, &T)> {
        self.rows.get(uav)?.get()
    }

    /// UAV `uav`'s latest observation if it is of `episode`.
    pub fn in_episode(&self, uav: usize, episode: u64) -> Option<&T> {
        Some(self.rows.get(uav)?.in_episode(episode)?.1)
    }

    /// Every UAV heard, with its latest observation, in UAV order.
    pub fn iter(&self) -> impl Iterator<Item = (usize, StepKey, &T)> {
        self.rows
            .iter()
            .enumerate()
            .filter_map(|(i, r)| r.get().map(|(k, o)| (i, k, o)))
    }

    /// Forgets every observation.
    pub fn clear(&mut self) {
        self.rows.iter_mut().for_each(Newest::clear);
    }
}

impl<T: AsRef<[f32]>> ObservationTable<T> {
    /// UAV `uav`'s latest observation of `episode` as the CP's row, `zeros` if it has none
    /// (not heard in this episode, or beyond the table).
    pub fn in_episode_or<'a>(&'a self, uav: usize, episode: u64, zeros: &'a [f32]) -> &'a [f32] {
        self.in_episode(uav, episode).map_or(zeros, AsRef::as_ref)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_newer_step_or_episode_replaces_the_held_value_and_older_or_equal_keys_do_not() {
        let mut n = Newest::new();
        assert_eq!(n.get(), None);
        assert_eq!(n.offer((0, 4), 'a'), Offer::Newer);
        assert_eq!(n.offer((0, 4), 'b'), Offer::Duplicate);
        assert_eq!(n.offer((0, 3), 'c'), Offer::Older);
        assert_eq!(n.get(), Some(((0, 4), &'a')));
        assert_eq!(n.offer((0, 5), 'd'), Offer::Newer);
        // a new episode is newer than every step of the last
        assert_eq!(n.offer((1, 0), 'e'), Offer::Newer);
        assert_eq!(n.offer((0, 90), 'f'), Offer::Older);
        assert_eq!(n.get(), Some(((1, 0), &'e')));
    }

    /// A borrowed offer is judged exactly as an owned one, and a taken one reuses the held
    /// value's buffer.
    #[test]
    fn offers_by_reference_follow_the_same_rule_and_reuse_the_held_buffer() {
        let keys = [
            (0, 4),
            (0, 4),
            (0, 3),
            (0, 5),
            (0, 2),
            (0, 1),
            (0, 0),
            (1, 0),
        ];
        let (mut owned, mut borrowed) = (Newest::new(), Newest::new());
        for (i, key) in keys.into_iter().enumerate() {
            let value = vec![i as f32; 8];
            assert_eq!(
                owned.offer(key, value.clone()),
                borrowed.offer_ref(key, &value)
            );
            assert_eq!(owned.get(), borrowed.get());
        }
        let before = borrowed.get().unwrap().1.as_ptr();
        assert!(borrowed.offer_ref((1, 1), &vec![9.0; 8]).taken());
        assert_eq!(
            borrowed.get().unwrap().1.as_ptr(),
            before,
            "the same buffer"
        );
    }

    #[test]
    fn a_sender_whose_keys_go_back_several_times_in_a_row_has_restarted() {
        let mut n = Newest::new();
        n.offer((2, 500), 0);
        // an onboard process restarted mid-episode: its steps count from 0 again
        assert_eq!(n.offer((2, 0), 1), Offer::Older);
        assert_eq!(n.offer((2, 1), 2), Offer::Older);
        assert_eq!(n.offer((2, 2), 3), Offer::Restart);
        assert_eq!(n.get(), Some(((2, 2), &3)));
        assert_eq!(n.offer((2, 3), 4), Offer::Newer);
        // a late copy from before the restart is newer by its key, then the count restarts
        assert_eq!(n.offer((2, 499), 5), Offer::Newer);
        assert_eq!(n.offer((2, 4), 6), Offer::Older);
        assert_eq!(n.offer((2, 5), 7), Offer::Older);
        assert_eq!(n.offer((2, 6), 8), Offer::Restart);
        // a simulator back at episode 0
        assert_eq!(n.offer((0, 7), 9), Offer::Older);
        assert_eq!(n.offer((0, 8), 9), Offer::Older);
        assert_eq!(n.offer((0, 9), 9), Offer::Restart);
        assert_eq!(n.key(), Some((0, 9)));
    }

    #[test]
    fn reordered_copies_between_newer_keys_and_duplicates_are_no_restart() {
        let mut n = Newest::new();
        for step in 0..50u32 {
            assert_eq!(n.offer((0, step + 2), step), Offer::Newer);
            assert_eq!(n.offer((0, step + 1), step), Offer::Older, "late copy");
            assert_eq!(n.offer((0, step), step), Offer::Older, "later copy");
            assert_eq!(n.offer((0, step + 2), step), Offer::Duplicate);
        }
        assert_eq!(n.key(), Some((0, 51)));
    }

    #[test]
    fn a_held_value_counts_only_in_the_episode_of_its_key() {
        let mut n = Newest::new();
        n.offer((3, 7), "a_c");
        assert_eq!(n.in_episode(3), Some(((3, 7), &"a_c")));
        assert_eq!(n.in_episode(4), None);
        let mut coord = Newest::new();
        coord.offer((3, 7), vec![0.5f32]);
        assert_eq!(coord.in_episode_or(3, &[0.0]), &[0.5]);
        assert_eq!(
            coord.in_episode_or(4, &[0.0]),
            &[0.0],
            "zeros in another episode"
        );
        n.clear();
        assert_eq!(n.get(), None);
        assert_eq!(in_episode(Some(((1, 0), 5)), 1), Some(((1, 0), 5)));
        assert_eq!(in_episode(Some(((1, 0), 5)), 0), None);
    }

    fn stepped(t: f32) -> Stepped {
        Acted {
            obs: vec![t],
            action: vec![t, t, t],
            coord: vec![t, -t],
        }
        .stepped(t + 1.0, vec![t + 1.0])
    }

    #[test]
    fn a_transition_completes_with_the_coordination_action_acted_on_next() {
        let mut p = PendingTransition::default();
        assert_eq!(p.complete(&[9.0, 9.0]), None, "nothing open");
        p.wait(stepped(1.0));
        assert_eq!(p.open().map(|s| s.reward), Some(2.0));
        let t = p.complete(&[0.5, 0.25]).unwrap();
        assert_eq!(
            (t.obs, t.coord, t.reward, t.next_obs, t.next_coord),
            (vec![1.0], vec![1.0, -1.0], 2.0, vec![2.0], vec![0.5, 0.25])
        );
        assert!(p.open().is_none());
        p.wait(stepped(2.0));
        p.cut();
        assert_eq!(p.complete(&[0.0, 0.0]), None, "a reset leaves no successor");
    }

    #[test]
    fn the_cp_keeps_each_uavs_latest_observation_of_the_episode() {
        let mut table = ObservationTable::new(3);
        assert_eq!(table.len(), 3);
        assert_eq!(table.offer(0, (0, 1), "o0@1"), Some(Offer::Newer));
        assert_eq!(table.offer(2, (0, 2), "o2@2"), Some(Offer::Newer));
        assert_eq!(table.offer(2, (0, 1), "o2@1"), Some(Offer::Older));
        assert_eq!(table.offer(3, (0, 1), "beyond"), None);
        assert_eq!(table.get(2), Some(((0, 2), &"o2@2")));
        assert_eq!(table.get(1), None, "not heard");
        let heard: Vec<usize> = table.iter().map(|(i, _, _)| i).collect();
        assert_eq!(heard, vec![0, 2]);
        table.offer(0, (1, 0), "o0 next episode");
        assert_eq!(table.in_episode(0, 1), Some(&"o0 next episode"));
        assert_eq!(table.in_episode(2, 1), None, "stale from the last episode");
        assert_eq!(table.in_episode(2, 0), Some(&"o2@2"));
        let mut rows = ObservationTable::new(2);
        rows.offer(1, (0, 3), vec![1.0f32]);
        assert_eq!(rows.in_episode_or(1, 0, &[0.0]), &[1.0]);
        assert_eq!(rows.in_episode_or(0, 0, &[0.0]), &[0.0], "not heard");
        assert_eq!(rows.in_episode_or(1, 1, &[0.0]), &[0.0], "another episode");
        table.clear();
        assert_eq!(table.iter().count(), 0);
    }
}
