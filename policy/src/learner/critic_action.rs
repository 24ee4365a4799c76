//! [`CriticAction`]: what a DDPG-style learner's critic takes as its action input, the one
//! difference between HMAAC's [`super::UavLearner`] and MAAC's [`super::MaacLearner`] in their
//! shared [`super::ddpg::DdpgCore`].
//!
//! HMAAC's critic `Q_i(o_i, a_i)` takes the UAV's own action, and the replay's `coord` columns
//! hold the coordination action `a_c`, the actor's second input. MAAC's critic
//! `Q_i(o_i, a_1..a_N)` takes the team's action (`[N x A]`, blocks in UAV order) held in those
//! columns, whose own block is the UAV's action, and its actor takes no second input.

use std::ops::Range;

use crate::replay::Batch;

/// The critic's action input, and with it what the replay's `coord` columns hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum CriticAction {
    /// HMAAC: the own action; `coord` holds the coordination action `a_c`, the actor's second
    /// input.
    Own,
    /// MAAC: the team's action of `agents` UAVs (`[N x A]`, blocks in UAV order), held in
    /// `coord`, with block `uav` the own action; the actor has no second input.
    Team {
        /// This UAV's index in the team.
        uav: usize,
        /// Team size `N`.
        agents: usize,
    },
}

impl CriticAction {
    /// Width of the critic's action input for actions `k` wide.
    pub(super) fn width(self, k: usize) -> usize {
        match self {
            Self::Own => k,
            Self::Team { agents, .. } => agents * k,
        }
    }

    /// The columns of the own block in a row of the critic's action input.
    pub(super) fn own_block(self, k: usize) -> Range<usize> {
        match self {
            Self::Own => 0..k,
            Self::Team { uav, .. } => uav * k..(uav + 1) * k,
        }
    }

    /// The actor's second input of rows whose `coord` columns are `coord`.
    pub(super) fn actor_input(self, coord: &[f32]) -> &[f32] {
        match self {
            Self::Own => coord,
            Self::Team { .. } => &[],
        }
    }

    /// The critic's action input of the own actions `own` (rows of `k`) beside the `coord`
    /// columns of the same rows: `own` itself, or the team's action with the own block
    /// replaced, built in `scratch`.
    pub(super) fn input<'a>(
        self,
        own: &'a [f32],
        coord: &'a [f32],
        k: usize,
        scratch: &'a mut Vec<f32>,
    ) -> &'a [f32] {
        match self {
            Self::Own => own,
            Self::Team { .. } => {
                with_own_block(scratch, coord, own, self.width(k), self.own_block(k));
                scratch
            }
        }
    }

    /// The critic's action input as stored in `batch`: its own actions, or its team actions
    /// (whose own block is the executed action).
    pub(super) fn stored(self, batch: &Batch) -> &[f32] {
        match self {
            Self::Own => &batch.action,
            Self::Team { .. } => &batch.coord,
        }
    }

    /// `-inv` times the own block of each row of the critic's action gradient `dq` into `out`:
    /// the loss gradient at the own actions (the others' actions are constants).
    pub(super) fn own_gradient(self, dq: &[f32], k: usize, inv: f32, out: &mut Vec<f32>) {
        let own = self.own_block(k);
        out.clear();
        for row in dq.chunks_exact(self.width(k)) {
            out.extend(row[own.clone()].iter().map(|g| -g * inv));
        }
    }
}

/// `out = team` (`[B x width]`) with the columns `own` of every row replaced by the matching
/// row of `own_actions` (`[B x own.len()]`).
fn with_own_block(
    out: &mut Vec<f32>,
    team: &[f32],
    own_actions: &[f32],
    width: usize,
    own: Range<usize>,
) {
    out.clear();
    out.extend_from_slice(team);
    for (row, a) in out
        .chunks_exact_mut(width)
        .zip(own_actions.chunks_exact(own.len()))
    {
        row[own.clone()].copy_from_slice(a);
    }
}
