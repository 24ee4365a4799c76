//! [`PeerActions`]: what one MAAC UAV knows of its teammates' actions, from the blocks the CP
//! relays over the lossy link.
//!
//! Each relayed block holds the team's actions of one step with a validity mask (which uploads
//! reached the CP). A UAV that receives a block is connected for that step; the block's missing
//! entries are teammates whose upload was lost. Their place is taken by the most recent action
//! the UAV has received from that teammate this episode, a stale value, as a deployed MAAC
//! critic would see it. A UAV that receives no block for a step is isolated and skips that
//! step's update (the paper: an isolated UAV "cannot perform the update for both its actor and
//! critic"); so does a UAV that has not yet heard from every teammate this episode.
//!
//! The stricter reading, skipping every step where any teammate's action is missing
//! ([`super::complete_joint`]), makes MAAC's learner almost never update at the paper's training
//! loss p = 0.4 with N >= 3: a block is complete with probability about `0.6^N`.

/// One UAV's memory of the team's most recent actions: a teammate whose upload was lost stands
/// at the most recent action received from it this episode, and a step without a block (or
/// before every teammate was heard) is skipped.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerActions {
    own: usize,
    action_dim: usize,
    /// `[N x A]`, UAV order: each teammate's most recent action received.
    known: Vec<f32>,
    /// The step of each entry of `known` (`None`: not heard from this episode).
    step_of: Vec<Option<u32>>,
}

impl PeerActions {
    /// An empty memory for UAV `own` of `agents`, actions of `action_dim` values.
    ///
    /// # Panics
    /// If `own >= agents` or `action_dim == 0` (a programming error of the caller).
    pub fn new(agents: usize, action_dim: usize, own: usize) -> Self {
        assert!(own < agents, "UAV {own} is not in a team of {agents}");
        assert!(action_dim > 0, "actions need at least one value");
        Self {
            own,
            action_dim,
            known: vec![0.0; agents * action_dim],
            step_of: vec![None; agents],
        }
    }

    /// Forgets everything (a new episode).
    pub fn reset(&mut self) {
        self.known.fill(0.0);
        self.step_of.fill(None);
    }

    /// Teammates whose latest action held is older than `step` (stale in a block of `step`).
    pub fn stale_at(&self, step: u32) -> usize {
        self.step_of
            .iter()
            .enumerate()
            .filter(|&(j, s)| j != self.own && s.is_some_and(|s| s < step))
            .count()
    }

    /// Merges the relayed block of `step` (`actions` `[N x A]`, `valid` `[N]`) and returns the
    /// team action UAV `own` learns with for `step`: each teammate's action of `step` where it
    /// arrived, else its most recent one received. `None` while some teammate has not been
    /// heard from this episode, or when the block's sizes do not match the team (nothing is
    /// merged then). The own entry is unspecified: the learner overwrites it with the UAV's
    /// executed action.
    pub fn merge(&mut self, step: u32, actions: &[f32], valid: &[bool]) -> Option<Vec<f32>> {
        let a = self.action_dim;
        if valid.len() != self.step_of.len() || actions.len() != self.known.len() {
            return None;
        }
        for (j, &ok) in valid.iter().enumerate() {
            if ok && self.step_of[j].is_none_or(|s| s <= step) {
                self.known[j * a..(j + 1) * a].copy_from_slice(&actions[j * a..(j + 1) * a]);
                self.step_of[j] = Some(step);
            }
        }
        let heard_all = self
            .step_of
            .iter()
            .enumerate()
            .all(|(j, s)| j == self.own || s.is_some());
        if !heard_all {
            return None;
        }
        // Arrived entries of this block, else the latest known (which may be newer than `step`
        // when blocks arrived out of order).
        let mut team = self.known.clone();
        for (j, &ok) in valid.iter().enumerate() {
            if ok {
                team[j * a..(j + 1) * a].copy_from_slice(&actions[j * a..(j + 1) * a]);
            }
        }
        Some(team)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: usize = 2;

    fn block(values: [f32; 3]) -> Vec<f32> {
        values.iter().flat_map(|&v| [v, v + 0.5]).collect()
    }

    #[test]
    fn a_lost_teammate_is_filled_with_its_last_action_received() {
        let mut p = PeerActions::new(3, A, 0);
        let first = p.merge(0, &block([0.1, 0.2, 0.3]), &[true, true, true]);
        assert_eq!(first, Some(block([0.1, 0.2, 0.3])));
        // UAV 2's upload of step 1 was lost: its step-0 action stands in.
        let second = p.merge(1, &block([0.4, 0.5, 0.0]), &[true, true, false]);
        assert_eq!(second, Some(block([0.4, 0.5, 0.3])));
        assert_eq!(p.stale_at(1), 1);
        // Its own entry may be missing: no teammate is missing then.
        let third = p.merge(2, &block([0.0, 0.6, 0.7]), &[false, true, true]);
        assert_eq!(third.unwrap()[2 * A..], block([0.0, 0.6, 0.7])[2 * A..]);
        assert_eq!(p.stale_at(2), 0);
    }

    #[test]
    fn no_team_action_before_every_teammate_was_heard_from() {
        let mut p = PeerActions::new(3, A, 1);
        assert_eq!(
            p.merge(0, &block([0.1, 0.2, 0.3]), &[true, true, false]),
            None
        );
        // Once UAV 2 arrives, UAV 0's step-0 action fills its lost step-1 entry.
        let t = p.merge(1, &block([0.0, 0.0, 0.9]), &[false, false, true]);
        assert_eq!(t.unwrap()[..A], [0.1, 0.6]);
        p.reset();
        assert_eq!(
            p.merge(2, &block([0.1, 0.2, 0.3]), &[false, true, true]),
            None
        );
    }

    #[test]
    fn a_late_block_does_not_overwrite_newer_actions() {
        let mut p = PeerActions::new(2, A, 0);
        p.merge(5, &block([0.0, 0.5, 0.0])[..2 * A], &[true, true]);
        // The block of step 4 arrives after the one of step 5, without UAV 1's entry.
        let late = p.merge(4, &block([0.0, 0.0, 0.0])[..2 * A], &[true, false]);
        assert_eq!(late.unwrap()[A..], [0.5, 1.0]);
        // With its entry, the late block uses it for step 4 but keeps step 5's as the latest.
        let late = p.merge(4, &block([0.0, 0.25, 0.0])[..2 * A], &[true, true]);
        assert_eq!(late.unwrap()[A..], [0.25, 0.75]);
        let next = p.merge(6, &block([0.0, 0.0, 0.0])[..2 * A], &[true, false]);
        assert_eq!(next.unwrap()[A..], [0.5, 1.0]);
    }

    #[test]
    fn a_block_of_the_wrong_size_is_refused_and_merges_nothing() {
        let mut p = PeerActions::new(3, A, 0);
        assert_eq!(p.merge(0, &[0.0; 4], &[true, true, true]), None);
        assert_eq!(p.merge(0, &block([0.1, 0.2, 0.3]), &[true, true]), None);
        assert_eq!(
            p.merge(1, &block([0.1, 0.2, 0.3]), &[false, false, true]),
            None
        );
    }
}
