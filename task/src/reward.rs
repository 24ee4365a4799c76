//! The paper's reward (section IV, "Environment Setup"): `r_i = w_explore * cells_new +
//! w_victim * victims_new + w_collision * collisions`, with the paper's weights +1, +5 and -100.
//!
//! - `cells_new`: cells of UAV i's footprint the *team* had not explored before this step.
//! - `victims_new`: true victims UAV i's detector reported that the team had not found before
//!   (false alarms are never paid: the simulator knows the truth).
//! - `collisions`: UAV-UAV contacts of UAV i (one per other UAV within the collision radius)
//!   plus its UAV-obstacle collision (at most one per step).
//!
//! The terms simply add, so a step that explores a new cell and collides with a teammate earns
//! `1 - 100 = -99`, the paper's example. The weights are deliberately lopsided: one collision
//! costs as much as exploring a quarter of the default 400-cell area, so a policy that learns
//! to explore must learn to keep apart first.

pub use msg::sitl_to_onboard::RewardTerms;

/// Weights of the three reward terms (reward units per event).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeights {
    /// Per cell explored first by the team. Paper: `+1`.
    pub explore: f32,
    /// Per victim found first by the team. Paper: `+5`.
    pub victim: f32,
    /// Per collision; negative. Paper: `-100`.
    pub collision: f32,
}

impl RewardWeights {
    /// The paper's weights: +1 per new cell, +5 per new victim, -100 per collision.
    pub const PAPER: RewardWeights = RewardWeights {
        explore: 1.0,
        victim: 5.0,
        collision: -100.0,
    };
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self::PAPER
    }
}

/// What one UAV achieved in one step, as far as the reward is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RewardCounts {
    /// Cells it explored first for the team.
    pub cells_new: u32,
    /// True victims it found first for the team.
    pub victims_new: u32,
    /// Its collisions (UAV-UAV contacts plus obstacle hits).
    pub collisions: u32,
}

/// The reward terms of one UAV's step.
pub fn reward(weights: &RewardWeights, counts: &RewardCounts) -> RewardTerms {
    RewardTerms {
        explore: weights.explore * counts.cells_new as f32,
        victim: weights.victim * counts.victims_new as f32,
        collision: weights.collision * counts.collisions as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(cells_new: u32, victims_new: u32, collisions: u32) -> RewardCounts {
        RewardCounts {
            cells_new,
            victims_new,
            collisions,
        }
    }

    #[test]
    fn each_term_alone() {
        let w = RewardWeights::PAPER;
        assert_eq!(reward(&w, &counts(1, 0, 0)).total(), 1.0);
        assert_eq!(reward(&w, &counts(0, 1, 0)).total(), 5.0);
        assert_eq!(reward(&w, &counts(0, 0, 1)).total(), -100.0);
        assert_eq!(reward(&w, &counts(0, 0, 0)).total(), 0.0);
        assert_eq!(reward(&w, &counts(3, 2, 2)).total(), 3.0 + 10.0 - 200.0);
    }

    #[test]
    fn paper_example_new_cell_and_collision_is_minus_99() {
        let terms = reward(&RewardWeights::PAPER, &counts(1, 0, 1));
        assert_eq!(terms.explore, 1.0);
        assert_eq!(terms.victim, 0.0);
        assert_eq!(terms.collision, -100.0);
        assert_eq!(terms.total(), -99.0);
    }

    #[test]
    fn weights_come_from_config() {
        let w = RewardWeights {
            explore: 0.5,
            victim: 10.0,
            collision: -1.0,
        };
        assert_eq!(reward(&w, &counts(2, 1, 3)).total(), 1.0 + 10.0 - 3.0);
    }
}
