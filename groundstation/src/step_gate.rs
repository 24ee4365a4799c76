//! Which observations may start and key the CP's decision steps: a pure state machine over the
//! last step run and, per vehicle, how many of its observations in a row fell outside the
//! window of plausible keys.
//!
//! - **The window.** Once a step has run at `done`, an observation key is *fresh* when it lies
//!   after `done` and at most [`MAX_STEPS_AHEAD`] steps on (in the same episode, or early in the
//!   next one), *old* when it is at or before `done`, and *too far* beyond that. Too-far keys
//!   are refused before they reach the fleet's table, so one datagram with
//!   `episode = step = u32::MAX` cannot push the CP's step past every real vehicle's.
//! - **The team moved on.** A vehicle whose observations keep falling outside the window (two
//!   in a row, [`MOVED_ON_AFTER`]) has moved on without the CP: it restarted its step counter
//!   or came back from a long silence. When a strict majority of the vehicles the CP knows has,
//!   the CP forgets `done` and follows them; a single vehicle (or a stranger speaking for one)
//!   cannot reset the team.
//! - **The step's key** is the one most of the fresh observations carry ([`team_key`]; a tie
//!   goes to the earlier key), so one vehicle alone cannot decide the key the whole team's
//!   coordination actions are sent under.

/// An observation's `(episode, step)`.
pub type Key = (u32, u32);

/// How far past the last step run a fresh observation may lie: up to this many steps later in
/// the same episode, or up to this step of the next episode.
pub const MAX_STEPS_AHEAD: u32 = 64;

/// Out-of-window observations in a row after which a vehicle counts as having moved on.
pub const MOVED_ON_AFTER: u8 = 2;

/// The verdict on one observation key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// After the last step run and within reach: it may start or join a step.
    Fresh,
    /// At or before the last step run (late, duplicated, or a restarted counter).
    Old,
    /// Implausibly far past the last step run: refused.
    TooFar,
}

/// Where `key` lies relative to the last step run (`None`: no step yet, everything is fresh).
pub fn window(done: Option<Key>, key: Key) -> Window {
    let Some((episode, step)) = done else {
        return Window::Fresh;
    };
    if key <= (episode, step) {
        Window::Old
    } else if (key.0 == episode && key.1 - step <= MAX_STEPS_AHEAD)
        || (episode.checked_add(1) == Some(key.0) && key.1 <= MAX_STEPS_AHEAD)
    {
        Window::Fresh
    } else {
        Window::TooFar
    }
}

/// The key a decision step runs at: among the `keys` that are fresh relative to `done`, the
/// most common, a tie going to the earliest. `None` when none is fresh. `fresh` is scratch
/// space (its contents are replaced; reusing it saves the allocation).
pub fn team_key(
    keys: impl IntoIterator<Item = Key>,
    done: Option<Key>,
    fresh: &mut Vec<Key>,
) -> Option<Key> {
    fresh.clear();
    fresh.extend(
        keys.into_iter()
            .filter(|k| window(done, *k) == Window::Fresh),
    );
    fresh.sort_unstable();
    let mut best: Option<(usize, Key)> = None;
    for run in fresh.chunk_by(|a, b| a == b) {
        if best.is_none_or(|(n, _)| run.len() > n) {
            best = Some((run.len(), run[0]));
        }
    }
    best.map(|(_, k)| k)
}

/// The CP's step gate: the last step run and every vehicle's out-of-window run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StepGate {
    done: Option<Key>,
    outside: Vec<u8>,
    resets: u64,
}

impl StepGate {
    /// A gate for vehicles `0..max_vehicles`, no step run yet.
    pub fn new(max_vehicles: usize) -> Self {
        Self {
            done: None,
            outside: vec![0; max_vehicles],
            resets: 0,
        }
    }

    /// The last step run (`None` before the first and after the team moved on).
    pub fn done(&self) -> Option<Key> {
        self.done
    }

    /// Times the CP followed the team to new keys ([`Self::offer`]).
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// A step ran at `key`: the out-of-window runs start over (a team that moved on runs no
    /// step until the gate follows it, so only a vehicle out of step with a team that keeps
    /// stepping is cleared here, and it cannot count towards a reset for long).
    pub fn ran(&mut self, key: Key) {
        self.done = Some(key);
        self.outside.fill(0);
    }

    /// Vehicle `vehicle`'s observation `key`, one of `known` vehicles the CP knows (counting
    /// this one): [`Window::Fresh`] (its run of out-of-window keys ends), or [`Window::Old`] /
    /// [`Window::TooFar`] (the run grows). When the run makes a strict majority of the known
    /// vehicles moved on, the gate forgets the last step and the key is fresh. Old keys should
    /// be offered only when they are the vehicle's newest (a late duplicate says nothing about
    /// where the vehicle is).
    pub fn offer(&mut self, vehicle: usize, key: Key, known: usize) -> Window {
        let verdict = window(self.done, key);
        let Some(run) = self.outside.get_mut(vehicle) else {
            return verdict;
        };
        if verdict == Window::Fresh {
            *run = 0;
            return verdict;
        }
        *run = run.saturating_add(1);
        let moved = self
            .outside
            .iter()
            .filter(|r| **r >= MOVED_ON_AFTER)
            .count();
        if 2 * moved > known.max(1) {
            self.done = None;
            self.outside.fill(0);
            self.resets += 1;
            return Window::Fresh;
        }
        verdict
    }

    /// Where `key` lies, without counting it (for a key that is then not offered).
    pub fn peek(&self, key: Key) -> Window {
        window(self.done, key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_reaches_a_bounded_way_past_the_last_step() {
        assert_eq!(window(None, (u32::MAX, u32::MAX)), Window::Fresh);
        let done = Some((3, 100));
        assert_eq!(window(done, (3, 100)), Window::Old);
        assert_eq!(window(done, (2, 500)), Window::Old);
        assert_eq!(window(done, (3, 101)), Window::Fresh);
        assert_eq!(window(done, (3, 100 + MAX_STEPS_AHEAD)), Window::Fresh);
        assert_eq!(window(done, (3, 101 + MAX_STEPS_AHEAD)), Window::TooFar);
        assert_eq!(window(done, (4, 0)), Window::Fresh);
        assert_eq!(window(done, (4, MAX_STEPS_AHEAD)), Window::Fresh);
        assert_eq!(window(done, (4, MAX_STEPS_AHEAD + 1)), Window::TooFar);
        assert_eq!(window(done, (5, 0)), Window::TooFar);
        assert_eq!(window(done, (u32::MAX, u32::MAX)), Window::TooFar);
        assert_eq!(window(Some((u32::MAX, 7)), (u32::MAX, 8)), Window::Fresh);
    }

    #[test]
    fn the_step_key_is_the_one_most_vehicles_report() {
        let done = Some((0, 9));
        assert_eq!(
            team_key([(0, 10), (0, 10), (0, 11)], done, &mut Vec::new()),
            Some((0, 10))
        );
        assert_eq!(
            team_key([(0, 11), (0, 10), (0, 11)], done, &mut Vec::new()),
            Some((0, 11))
        );
        // a tie goes to the earlier key; old and too-far keys do not count
        assert_eq!(
            team_key([(0, 12), (0, 10)], done, &mut Vec::new()),
            Some((0, 10))
        );
        assert_eq!(
            team_key([(0, 9), (0, 3), (7, 7)], done, &mut Vec::new()),
            None
        );
        assert_eq!(
            team_key(
                [(0, 10), (u32::MAX, u32::MAX), (u32::MAX, u32::MAX)],
                done,
                &mut Vec::new()
            ),
            Some((0, 10))
        );
        // before the first step: one forged key against two real ones
        assert_eq!(
            team_key(
                [(u32::MAX, u32::MAX), (0, 1), (0, 1)],
                None,
                &mut Vec::new()
            ),
            Some((0, 1))
        );
    }

    #[test]
    fn one_vehicle_cannot_reset_the_team_but_a_majority_that_moved_on_does() {
        let mut gate = StepGate::new(4);
        gate.ran((0, 50));
        // vehicle 3 (or a stranger speaking for it) keeps sending implausible keys
        for _ in 0..10 {
            assert_eq!(gate.offer(3, (u32::MAX, u32::MAX), 4), Window::TooFar);
            assert_eq!(gate.offer(3, (0, 1), 4), Window::Old);
        }
        assert_eq!(gate.done(), Some((0, 50)));
        assert_eq!(gate.offer(0, (0, 51), 4), Window::Fresh);
        // the team restarts its counters at 1: vehicles 0, 1 and 2 each report twice
        gate.ran((0, 51));
        assert_eq!(gate.offer(0, (0, 1), 4), Window::Old);
        assert_eq!(gate.offer(1, (0, 1), 4), Window::Old);
        assert_eq!(gate.offer(0, (0, 2), 4), Window::Old);
        assert_eq!(
            gate.offer(1, (0, 2), 4),
            Window::Old,
            "2 of 4 is no majority"
        );
        assert_eq!(gate.offer(2, (0, 1), 4), Window::Old);
        assert_eq!(gate.offer(2, (0, 2), 4), Window::Fresh, "3 of 4 moved on");
        assert_eq!(gate.done(), None);
        assert_eq!(gate.resets(), 1);
        assert_eq!(gate.offer(0, (0, 3), 4), Window::Fresh);
    }

    #[test]
    fn a_team_back_from_a_long_silence_is_followed() {
        let mut gate = StepGate::new(2);
        gate.ran((0, 10));
        let far = (0, 10 + 5 * MAX_STEPS_AHEAD);
        assert_eq!(gate.offer(0, far, 2), Window::TooFar);
        assert_eq!(gate.offer(1, far, 2), Window::TooFar);
        assert_eq!(gate.offer(0, (far.0, far.1 + 1), 2), Window::TooFar);
        assert_eq!(gate.offer(1, (far.0, far.1 + 1), 2), Window::Fresh);
        assert_eq!(gate.done(), None);
    }

    #[test]
    fn a_lone_vehicle_that_restarts_is_followed() {
        let mut gate = StepGate::new(1);
        gate.ran((2, 80));
        // a vehicle beyond the table is judged, not counted
        assert_eq!(gate.offer(5, (0, 1), 1), Window::Old);
        assert_eq!(gate.offer(5, (0, 2), 1), Window::Old);
        assert_eq!(gate.offer(0, (0, 1), 1), Window::Old);
        assert_eq!(gate.offer(0, (0, 2), 1), Window::Fresh);
        assert_eq!(gate.done(), None);
    }
}
