//! Snapshot selection: every [`Validation::every`] episodes the run's current snapshot is
//! frozen, loaded back from its checkpoint exactly as `lab eval` loads one, and flown on the
//! validation layouts (`validation:0..K`, [`LayoutSet::Validation`]: drawn like the training
//! layouts, never trained on, disjoint from the test layouts). The snapshot with the highest mean
//! reward per UAV (the task's own reward, the quantity the learners maximise) becomes the run's
//! policy, `--out/checkpoint.json`; the newest snapshot, what `--resume` continues from, is
//! kept in `--out/last/`.
//!
//! Why: an off-policy learner updated hundreds of times per episode keeps changing, and the
//! frozen policy of its last update can be far worse than the episodes it explored (the learner
//! log, seed 12: training episodes of 260-323 cells, a frozen final policy of about 205). Every
//! validation flies the same layouts with the same detector, link and sampling seeds, so two
//! snapshots are compared on equal terms; `validation.csv` holds every score.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use msg::link::LinkConfig;

use crate::config::Config;
use crate::eval::{EvalSetup, LayoutSet, evaluate};

/// Default episodes between two validations (at least; longer runs space them out to
/// [`MAX_DEFAULT_VALIDATIONS`], [`Validation::for_run`]).
pub const DEFAULT_EVERY: u32 = 10;

/// Validations of a run at the default spacing, at most: a validation costs about as much as
/// 20 training episodes' worth of frozen flying plus a checkpoint round trip, so a long run
/// validates less often rather than more times.
pub const MAX_DEFAULT_VALIDATIONS: u32 = 60;

/// Default validation episodes (layouts `validation:0..K`).
pub const DEFAULT_EPISODES: u32 = 20;

/// Columns of `validation.csv`.
pub const VALIDATION_HEADER: &str =
    "episode,mean_reward_per_agent,explored_cells,collisions,victims_found,kept";

/// The file of every validation, inside `--out`.
pub const VALIDATION_FILE: &str = "validation.csv";

/// The directory of the newest snapshot (the resume state), inside `--out`.
pub const LAST_DIR: &str = "last";

/// How often, and on how many layouts, snapshots are validated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Validation {
    /// Episodes between two validations (the run's last episode is always validated), >= 1.
    pub every: u32,
    /// Validation episodes, >= 1.
    pub episodes: u32,
}

impl Default for Validation {
    fn default() -> Self {
        Self {
            every: DEFAULT_EVERY,
            episodes: DEFAULT_EPISODES,
        }
    }
}

impl Validation {
    /// The default plan for a run of `episodes`: every [`DEFAULT_EVERY`] episodes, or every
    /// `ceil(episodes / MAX_DEFAULT_VALIDATIONS)` when that is more (600 episodes: every 10;
    /// 2400: every 40), on [`DEFAULT_EPISODES`] layouts.
    pub fn for_run(episodes: u32) -> Self {
        Self {
            every: DEFAULT_EVERY.max(episodes.div_ceil(MAX_DEFAULT_VALIDATIONS)),
            episodes: DEFAULT_EPISODES,
        }
    }
}

/// One validation of one snapshot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidationRow {
    /// Episodes trained when the snapshot was taken.
    pub episode: u32,
    /// Mean over the validation episodes of the mean reward per UAV: the score.
    pub reward: f64,
    /// Mean explored cells.
    pub explored: f64,
    /// Mean collisions (UAV-UAV and obstacle).
    pub collisions: f64,
    /// Mean victims found.
    pub victims: f64,
    /// Whether this snapshot became the run's policy (the best so far).
    pub kept: bool,
}

impl ValidationRow {
    fn csv(&self) -> String {
        format!(
            "{},{:.4},{:.2},{:.2},{:.2},{}",
            self.episode,
            self.reward,
            self.explored,
            self.collisions,
            self.victims,
            u8::from(self.kept)
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 6 {
            return None;
        }
        let num = |i: usize| f[i].parse::<f64>().ok().filter(|v| v.is_finite());
        Some(Self {
            episode: f[0].parse().ok()?,
            reward: num(1)?,
            explored: num(2)?,
            collisions: num(3)?,
            victims: num(4)?,
            kept: match f[5] {
                "0" => false,
                "1" => true,
                _ => return None,
            },
        })
    }
}

/// The validations of one run and the best snapshot so far.
#[derive(Debug)]
pub(crate) struct Validator {
    plan: Validation,
    path: PathBuf,
    rows: Vec<ValidationRow>,
    seed: u64,
}

impl Validator {
    /// A run's validator; with `resume`, the rows of `out/validation.csv` up to `episodes_done`
    /// (later rows belong to episodes the resumed run repeats).
    pub(crate) fn new(
        plan: Validation,
        out: &Path,
        seed: u64,
        resume: bool,
        episodes_done: u32,
    ) -> Result<Self> {
        let path = out.join(VALIDATION_FILE);
        let mut rows = Vec::new();
        if resume && path.exists() {
            let text =
                fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
            for (i, line) in text.lines().enumerate().skip(1) {
                let row = ValidationRow::parse(line)
                    .with_context(|| format!("{}: bad row {}: {line:?}", path.display(), i + 1))?;
                if row.episode <= episodes_done {
                    rows.push(row);
                }
            }
        }
        Ok(Self {
            plan,
            path,
            rows,
            seed,
        })
    }

    /// Whether the snapshot after `done` of `total` episodes is validated.
    pub(crate) fn due(&self, done: u32, total: u32) -> bool {
        done.is_multiple_of(self.plan.every) || done == total
    }

    /// The best validation so far.
    pub(crate) fn best(&self) -> Option<&ValidationRow> {
        self.rows
            .iter()
            .filter(|r| r.kept)
            .max_by(|a, b| a.reward.total_cmp(&b.reward))
    }

    /// Every validation so far.
    pub(crate) fn rows(&self) -> &[ValidationRow] {
        &self.rows
    }

    /// Flies the snapshot whose checkpoint is `snapshot` on the validation layouts and records
    /// the row (kept when it beats every earlier one). The caller copies a kept snapshot.
    pub(crate) fn validate(
        &mut self,
        config: &Config,
        snapshot: &Path,
        link: &LinkConfig,
        setup: (usize, f64, bool, Option<u32>),
        done: u32,
    ) -> Result<ValidationRow> {
        let (agents, loss, shadow, horizon) = setup;
        let mut policy = crate::trained::load(snapshot, config, link, self.seed, shadow)
            .with_context(|| format!("loading the snapshot {} to validate", snapshot.display()))?;
        let setup = EvalSetup {
            agents,
            loss,
            shadow,
            episodes: self.plan.episodes,
            seed: self.seed,
            horizon,
            scenario: None,
            layouts: LayoutSet::Validation,
        };
        let report = evaluate(config, &setup, policy.as_mut(), |_| {})
            .with_context(|| format!("validating the snapshot of episode {done}"))?;
        let reward = report.reward().0;
        let kept = self.best().is_none_or(|b| reward > b.reward);
        let row = ValidationRow {
            episode: done,
            reward,
            explored: report.explored().0,
            collisions: report.collisions().0,
            victims: report.victims().0,
            kept,
        };
        self.rows.retain(|r| r.episode != done);
        self.rows.push(row);
        let mut csv = format!("{VALIDATION_HEADER}\n");
        for r in &self.rows {
            writeln!(csv, "{}", r.csv()).expect("writing to a String");
        }
        fs::write(&self.path, csv).with_context(|| format!("writing {}", self.path.display()))?;
        Ok(row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_validation_row_round_trips_through_csv_and_bad_rows_are_refused() {
        let row = ValidationRow {
            episode: 40,
            reward: 51.25,
            explored: 330.5,
            collisions: 12.25,
            victims: 6.5,
            kept: true,
        };
        assert_eq!(ValidationRow::parse(&row.csv()), Some(row));
        for bad in [
            "",
            "40,1,2,3,4",
            "40,1,2,3,4,2",
            "x,1,2,3,4,1",
            "40,NaN,2,3,4,1",
        ] {
            assert_eq!(ValidationRow::parse(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn validations_fall_due_every_k_episodes_and_at_the_end() {
        let dir = std::env::temp_dir();
        let plan = Validation {
            every: 10,
            episodes: 1,
        };
        let v = Validator::new(plan, &dir, 1, false, 0).unwrap();
        let due: Vec<u32> = (1..=25).filter(|&d| v.due(d, 25)).collect();
        assert_eq!(due, [10, 20, 25]);
    }

    #[test]
    fn a_long_run_validates_at_most_sixty_times_by_default() {
        assert_eq!(Validation::for_run(200).every, 10);
        assert_eq!(Validation::for_run(600).every, 10);
        assert_eq!(Validation::for_run(601).every, 11);
        assert_eq!(Validation::for_run(2400).every, 40);
        assert_eq!(Validation::for_run(2400).episodes, DEFAULT_EPISODES);
    }
}
