//! Classical baselines: policies with no learning, for honest comparison with the learners
//! (DESIGN section 4) and for drawing episodes before any learner is trained.
//!
//! - [`random_walk`]: [`RandomWalk`], each UAV flies a random direction at full speed for a
//!   random number of steps, then picks a new one.
//! - [`boustrophedon`]: [`BoustrophedonTeam`], a static partition into `N` strips, each swept
//!   lawn-mower style by one UAV; no link.
//! - [`frontier`]: [`FrontierTeam`], greedy nearest-frontier exploration over explored maps
//!   shared through the lossy radio.
//! - [`nav`]: the sensed-obstacle map, breadth-first paths and steering the last two share.
//!
//! A baseline writes actions in `[-1, 1]^3`, the actor's action space; they go through
//! [`task::ActionScaler`] like any actor's, so a baseline flies under exactly the limits and
//! frame the onboard uses.
//!
//! [`Baseline`] names the three and builds each as a [`TeamPolicy`]; `lab eval --baseline` and
//! the experiments (`crate::experiment::protocol`) both build their baselines through
//! [`Baseline::team`], so the two fly the same planners with the same seeds and link.

pub mod boustrophedon;
pub mod frontier;
pub mod nav;
pub mod random_walk;

pub use boustrophedon::BoustrophedonTeam;
pub use frontier::FrontierTeam;
pub use random_walk::{RandomWalk, RandomWalkTeam};

use std::time::Duration;

use msg::link::LinkConfig;

use crate::eval::TeamPolicy;

/// A classical baseline (the values of `lab eval --baseline`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum Baseline {
    /// Random walk: each UAV flies a random direction for 3..=10 steps; a collision ends the
    /// leg. No link.
    Random,
    /// Greedy nearest-frontier exploration over explored maps shared through the lossy link
    /// (`--loss`, `--shadow` apply to the map exchange).
    Frontier,
    /// A static partition into N strips, each swept lawn-mower style by one UAV. No link.
    Boustrophedon,
}

impl Baseline {
    /// Every baseline, in the order `lab eval --help` lists them.
    pub const ALL: [Baseline; 3] = [
        Baseline::Random,
        Baseline::Frontier,
        Baseline::Boustrophedon,
    ];

    /// The method name its reports carry ([`TeamPolicy::name`]).
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Random => "random_walk",
            Baseline::Frontier => "frontier",
            Baseline::Boustrophedon => "boustrophedon",
        }
    }

    /// The team policy of `agents` UAVs, seeded by `seed`. `link` (its loss already set),
    /// `period` (the decision period) and `shadow` (shadow zones on the link) matter only to
    /// the baselines that talk: the frontier team's map exchange goes through a
    /// [`crate::radio::Radio`] built from them.
    pub fn team(
        self,
        agents: usize,
        link: &LinkConfig,
        seed: u64,
        period: Duration,
        shadow: bool,
    ) -> Box<dyn TeamPolicy> {
        match self {
            Baseline::Random => Box::new(RandomWalkTeam::new(agents, seed)),
            Baseline::Frontier => Box::new(FrontierTeam::new(agents, link, seed, period, shadow)),
            Baseline::Boustrophedon => Box::new(BoustrophedonTeam::new(agents)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_baseline_reports_its_name_and_team_size() {
        let config = crate::config::Config::embedded().unwrap();
        for b in Baseline::ALL {
            let team = b.team(
                4,
                &config.link,
                1,
                config.task.episode.decision_period,
                false,
            );
            assert_eq!(team.name(), b.name());
            assert_eq!(team.agents(), 4);
            // Only the frontier team talks.
            assert_eq!(team.uplink().is_some(), b == Baseline::Frontier, "{b:?}");
        }
    }
}
