//! The protocol of the experiments: which methods, team sizes, loss probabilities and seeds;
//! training the learners (cached under `DIR/runs/`), freezing them, and evaluating every method
//! on the unseen test layouts.
//!
//! # Training
//!
//! One shared set of checkpoints per `(learner, N, seed)`: every learner trains with unreliable
//! communication at [`TRAIN_LOSS`] (`p = 0.4`, the paper's Fig. 4 setting) on the training
//! layouts, and the same frozen checkpoint is then evaluated at every test `p` of Figs. 5-7 (the
//! paper trains "with unreliable communication conditions" and tests the saved models). The
//! shadow-zone figure (Fig. 8) has its own set, trained on the `shadow_zones` scenario with
//! shadow zones on the link and no other loss (`p = 0`), and tested the same way. The `set`
//! HMAAC of the scaling study trains like HMAAC with `[net] high_level = "set"`.
//!
//! A run lives in `DIR/runs/{method}-n{N}-p{p}[-shadow]-h{horizon}-s{seed}`; a directory that
//! already holds a checkpoint and at least the asked episodes is reused, one with fewer is
//! resumed (`lab train --resume`), so one `all` run trains each checkpoint once and a second
//! invocation trains nothing.
//!
//! # Evaluation
//!
//! Every method flies `test_episodes` episodes on the test layouts `test:0..` with eval seed =
//! the training seed. The learners fly as deployed (HMAAC over the lossy link with the CP's
//! `mu_h`; MAAC and REINFORCE their actors alone); the baselines are the random walk, the
//! boustrophedon partition and the frontier team (over the same lossy link). Results are
//! memoised per [`EvalKey`], so figures that share an evaluation (Figs. 5, 6, 7, the summary)
//! run it once.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use policy::high_level::HighLevelVariant;
use world::Scenario;

use crate::baselines::Baseline;
use crate::config::Config;
use crate::eval::{EvalReport, EvalSetup, TeamPolicy};
use crate::train::{Algo, TrainRequest};

/// Loss probability every learner trains at (Bernoulli, both directions).
pub const TRAIN_LOSS: f64 = 0.4;

/// The test loss probabilities of Figs. 5-7.
pub const TEST_LOSSES: [f64; 3] = [0.0, 0.3, 0.6];

/// The loss probability the scaling study is evaluated at.
pub const SCALING_LOSS: f64 = 0.3;

/// A method of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// HMAAC with the paper's flat `mu_h`.
    Hmaac,
    /// MAAC.
    Maac,
    /// Decentralised REINFORCE.
    Reinforce,
    /// The random walk.
    RandomWalk,
    /// The static boustrophedon partition.
    Boustrophedon,
    /// Greedy frontier exploration over the shared map.
    Frontier,
    /// HMAAC with the `set` `mu_h` (the scaling study).
    HmaacSet,
}

/// The methods of Figs. 5-8, in legend order.
pub const FIGURE_METHODS: [Method; 6] = [
    Method::Hmaac,
    Method::Maac,
    Method::Reinforce,
    Method::RandomWalk,
    Method::Boustrophedon,
    Method::Frontier,
];

/// The learners (Fig. 4).
pub const LEARNERS: [Method; 3] = [Method::Hmaac, Method::Maac, Method::Reinforce];

impl Method {
    /// Name in CSV files and run directories.
    pub fn name(self) -> &'static str {
        match self {
            Method::Hmaac => "hmaac",
            Method::Maac => "maac",
            Method::Reinforce => "reinforce",
            Method::RandomWalk => "random_walk",
            Method::Boustrophedon => "boustrophedon",
            Method::Frontier => "frontier",
            Method::HmaacSet => "hmaac_set",
        }
    }

    /// Legend label.
    pub fn label(self) -> &'static str {
        match self {
            Method::Hmaac => "HMAAC",
            Method::Maac => "MAAC",
            Method::Reinforce => "REINFORCE",
            Method::RandomWalk => "random walk",
            Method::Boustrophedon => "boustrophedon",
            Method::Frontier => "frontier (shared map)",
            Method::HmaacSet => "HMAAC (set mu_h)",
        }
    }

    /// Palette index: the same colour for a method in every figure.
    pub fn color(self) -> usize {
        self as usize
    }

    /// The learning algorithm, for a learner.
    pub fn algo(self) -> Option<Algo> {
        match self {
            Method::Hmaac | Method::HmaacSet => Some(Algo::Hmaac),
            Method::Maac => Some(Algo::Maac),
            Method::Reinforce => Some(Algo::Reinforce),
            _ => None,
        }
    }
}

/// A probability as an exact key (per mille).
pub fn permille(p: f64) -> u32 {
    (p * 1000.0).round().clamp(0.0, 1000.0) as u32
}

/// One evaluation: a method on `agents` UAVs at test loss `loss_permille`, in the shadow-zone
/// scenario or not, with one seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EvalKey {
    /// The method.
    pub method: Method,
    /// UAVs.
    pub agents: usize,
    /// Test loss probability, per mille.
    pub loss_permille: u32,
    /// The shadow-zone scenario (shadow zones on the link).
    pub shadow: bool,
    /// Seed (training and evaluation).
    pub seed: u64,
    /// The team size a learner was trained with (`agents` but in the scaling study, whose
    /// learners train at [`Plan::scaling_train_agents`] and fly at every N).
    pub trained_agents: usize,
}

impl EvalKey {
    /// The test loss probability.
    pub fn loss(&self) -> f64 {
        f64::from(self.loss_permille) / 1000.0
    }
}

/// Training episodes per run of the full-size protocol: `lab train`'s default, the same for
/// every learner.
pub const FULL_TRAIN_EPISODES: u32 = crate::train::DEFAULT_EPISODES;

/// Seeds of the full-size protocol.
pub const FULL_SEEDS: u32 = 2;

/// What to run: sizes, seeds and budgets.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Team sizes of Figs. 6-8 and the summary.
    pub agents: Vec<usize>,
    /// Team sizes of Fig. 4.
    pub fig4_agents: Vec<usize>,
    /// Team size of Fig. 5.
    pub fig5_agents: usize,
    /// Team sizes of the scaling study.
    pub scaling_agents: Vec<usize>,
    /// The team size the scaling study's learners train with, each flying its one shared
    /// actor (and HMAAC its `set` `mu_h`) at every N of [`Self::scaling_agents`]; `None`: a
    /// learner trained at each N (the paper's protocol, `--scaling-train-each`).
    pub scaling_train_agents: Option<usize>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Training episodes per run.
    pub train_episodes: u32,
    /// Decision steps per episode (training and test).
    pub horizon: u32,
    /// Test episodes per evaluation.
    pub test_episodes: u32,
}

impl Plan {
    /// The full-size protocol: what docs/results.md shows, with its measured time (every
    /// learner at `lab train`'s default budget; the scaling study's learners trained at N = 6
    /// and flown at 6, 12 and 25). Larger protocols (N = 12, three
    /// seeds, a learner trained at each N of the scaling study) are the flags away.
    pub fn full(config: &Config, seeds: u32) -> Self {
        Self {
            agents: vec![3, 6, 9],
            fig4_agents: vec![3, 6, 9],
            fig5_agents: 6,
            scaling_agents: vec![6, 12, 25],
            scaling_train_agents: Some(6),
            seeds: (1..=u64::from(seeds.max(1))).collect(),
            train_episodes: FULL_TRAIN_EPISODES,
            horizon: config.task.episode.horizon_steps,
            test_episodes: 10,
        }
    }

    /// The team size `method` trains with for the scaling study's point at `agents` UAVs (see
    /// [`Self::scaling_train_agents`]; a baseline has no training: `agents`).
    pub fn scaling_trained(&self, method: Method, agents: usize) -> usize {
        match (method.algo(), self.scaling_train_agents) {
            (Some(_), Some(n)) => n,
            _ => agents,
        }
    }

    /// The smoke-test protocol: tiny teams, one seed, a few short episodes.
    pub fn quick(seeds: u32) -> Self {
        Self {
            agents: vec![2, 3],
            fig4_agents: vec![2, 3],
            fig5_agents: 3,
            scaling_agents: vec![3, 6],
            scaling_train_agents: Some(3),
            seeds: (1..=u64::from(seeds.max(1))).collect(),
            train_episodes: 2,
            horizon: 30,
            test_episodes: 2,
        }
    }
}

/// Trains, caches and evaluates; every result is kept for the figures and the summary.
#[derive(Debug)]
pub struct Lab<'a> {
    config: &'a Config,
    plan: &'a Plan,
    runs: PathBuf,
    bar: ProgressBar,
    trained: BTreeSet<(Method, usize, bool, u64)>,
    results: BTreeMap<EvalKey, EvalReport>,
    /// Training runs done by this invocation (not taken from the cache).
    pub trainings_run: u32,
    /// Training runs found complete in the cache.
    pub trainings_cached: u32,
}

impl<'a> Lab<'a> {
    /// A lab writing its runs under `out/runs`, reporting on `bar`.
    pub fn new(config: &'a Config, plan: &'a Plan, out: &Path, bar: ProgressBar) -> Self {
        Self {
            config,
            plan,
            runs: out.join("runs"),
            bar,
            trained: BTreeSet::new(),
            results: BTreeMap::new(),
            trainings_run: 0,
            trainings_cached: 0,
        }
    }

    /// The plan.
    pub fn plan(&self) -> &Plan {
        self.plan
    }

    /// The progress bar.
    pub fn bar(&self) -> &ProgressBar {
        &self.bar
    }

    /// Every evaluation done so far.
    pub fn results(&self) -> &BTreeMap<EvalKey, EvalReport> {
        &self.results
    }

    /// The config a method trains and is evaluated with (`set` `mu_h`, shadow-zone layouts).
    fn config_for(&self, method: Method, shadow: bool) -> Config {
        let mut config = self.config.clone();
        if method == Method::HmaacSet {
            config.net.high_level = HighLevelVariant::Set;
        }
        if shadow {
            config.world.layout.scenario = Scenario::ShadowZones;
        }
        config
    }

    /// The run directory of a learner's checkpoint.
    pub fn run_dir(&self, method: Method, agents: usize, shadow: bool, seed: u64) -> PathBuf {
        let loss = if shadow { 0.0 } else { TRAIN_LOSS };
        self.runs.join(format!(
            "{}-n{agents}-p{loss:.2}{}-h{}-s{seed}",
            method.name(),
            if shadow { "-shadow" } else { "" },
            self.plan.horizon
        ))
    }

    /// Episodes a run directory's `metrics.csv` holds (0 when absent or unreadable).
    fn episodes_done(dir: &Path) -> u32 {
        fs::read_to_string(dir.join("metrics.csv"))
            .map(|t| t.lines().skip(1).filter(|l| !l.is_empty()).count() as u32)
            .unwrap_or(0)
    }

    /// Trains a learner unless its run is cached; returns its directory.
    pub fn ensure_trained(
        &mut self,
        method: Method,
        agents: usize,
        shadow: bool,
        seed: u64,
    ) -> Result<PathBuf> {
        let dir = self.run_dir(method, agents, shadow, seed);
        if !self.trained.insert((method, agents, shadow, seed)) {
            return Ok(dir);
        }
        let Some(algo) = method.algo() else {
            return Ok(dir);
        };
        let episodes = self.plan.train_episodes;
        let has_checkpoint = dir.join(crate::train::CHECKPOINT_FILE).exists();
        let done = Self::episodes_done(&dir);
        self.bar.set_message(format!(
            "training {} N={agents}{} seed {seed}",
            method.label(),
            if shadow { " shadow" } else { "" }
        ));
        if has_checkpoint && done >= episodes {
            self.trainings_cached += 1;
            self.bar.inc(1);
            return Ok(dir);
        }
        let request = TrainRequest {
            algo,
            agents,
            loss: if shadow { 0.0 } else { TRAIN_LOSS },
            shadow,
            episodes,
            seed,
            horizon: Some(self.plan.horizon),
            out: dir.clone(),
            resume: has_checkpoint && done > 0,
            validation: Some(crate::train::validate::Validation::for_run(episodes)),
        };
        let config = self.config_for(method, shadow);
        let bar = self.bar.clone();
        crate::train::train(&config, &request, |_, _, line| {
            if let Some(line) = line {
                crate::progress::line(&bar, &format!("  {}: {line}", dir_name(&request.out)));
            }
        })
        .with_context(|| format!("training {}", request.out.display()))?;
        self.trainings_run += 1;
        self.bar.inc(1);
        Ok(dir)
    }

    /// The policy of an evaluation (training it first for a learner).
    fn policy(&mut self, key: &EvalKey) -> Result<Box<dyn TeamPolicy>> {
        let mut link = self.config.link;
        link.uplink.loss_probability = key.loss();
        link.downlink.loss_probability = key.loss();
        let period = self.config.task.episode.decision_period;
        Ok(match key.method {
            Method::RandomWalk => {
                Baseline::Random.team(key.agents, &link, key.seed, period, key.shadow)
            }
            Method::Boustrophedon => {
                Baseline::Boustrophedon.team(key.agents, &link, key.seed, period, key.shadow)
            }
            Method::Frontier => {
                Baseline::Frontier.team(key.agents, &link, key.seed, period, key.shadow)
            }
            learner => {
                let dir = self.ensure_trained(learner, key.trained_agents, key.shadow, key.seed)?;
                let config = self.config_for(learner, key.shadow);
                crate::trained::load_team(
                    &dir,
                    &config,
                    &link,
                    key.seed,
                    key.shadow,
                    Some(key.agents),
                )
                .with_context(|| format!("loading {}", dir.display()))?
            }
        })
    }

    /// Evaluates `key` (once; later calls return the kept report).
    pub fn evaluate(&mut self, key: EvalKey) -> Result<&EvalReport> {
        if !self.results.contains_key(&key) {
            let mut policy = self.policy(&key)?;
            self.bar.set_message(format!(
                "testing {} N={} p={}{} seed {}",
                key.method.label(),
                key.agents,
                key.loss(),
                if key.shadow { " shadow" } else { "" },
                key.seed
            ));
            let setup = EvalSetup {
                agents: key.agents,
                loss: key.loss(),
                shadow: key.shadow,
                episodes: self.plan.test_episodes,
                seed: key.seed,
                horizon: Some(self.plan.horizon),
                scenario: Some(if key.shadow {
                    Scenario::ShadowZones
                } else {
                    Scenario::Random
                }),
                layouts: crate::eval::LayoutSet::Test,
            };
            let config = self.config_for(key.method, key.shadow);
            let report = crate::eval::evaluate(&config, &setup, policy.as_mut(), |_| {})
                .with_context(|| {
                    format!(
                        "evaluating {} with {} UAVs at p = {}",
                        key.method.name(),
                        key.agents,
                        key.loss()
                    )
                })?;
            self.results.insert(key, report);
            self.bar.inc(1);
        }
        self.results
            .get(&key)
            .context("an evaluation just stored is missing")
    }

    /// Every seed's report of `(method, agents, loss, shadow)`, evaluating what is missing.
    pub fn over_seeds(
        &mut self,
        method: Method,
        agents: usize,
        loss: f64,
        shadow: bool,
    ) -> Result<Vec<EvalReport>> {
        self.over_seeds_trained_at(method, agents, agents, loss, shadow)
    }

    /// [`Self::over_seeds`] for a learner trained with `trained_agents` UAVs and flown with
    /// `agents` (the scaling study).
    pub fn over_seeds_trained_at(
        &mut self,
        method: Method,
        agents: usize,
        trained_agents: usize,
        loss: f64,
        shadow: bool,
    ) -> Result<Vec<EvalReport>> {
        let seeds = self.plan.seeds.clone();
        seeds
            .into_iter()
            .map(|seed| {
                self.evaluate(EvalKey {
                    method,
                    agents,
                    loss_permille: permille(loss),
                    shadow,
                    seed,
                    trained_agents,
                })
                .cloned()
            })
            .collect()
    }
}

fn dir_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into(),
    )
}

/// Mean and population standard deviation (0, 0 for no values).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The experiments' baselines are the ones `lab eval --baseline` builds: the same team
    /// from [`Baseline::team`], with the key's link, seed and shadow zones, on the same
    /// layouts, give episode for episode the same totals.
    #[test]
    fn experiment_baselines_are_the_eval_baselines() {
        let config = Config::embedded().unwrap();
        let plan = Plan::quick(1);
        let out = std::env::temp_dir().join(format!("lab-protocol-{}", std::process::id()));
        let mut lab = Lab::new(&config, &plan, &out, ProgressBar::hidden());
        for (method, baseline) in [
            (Method::RandomWalk, Baseline::Random),
            (Method::Frontier, Baseline::Frontier),
            (Method::Boustrophedon, Baseline::Boustrophedon),
        ] {
            for (loss, shadow) in [(0.3, false), (0.0, true)] {
                let key = EvalKey {
                    method,
                    agents: 3,
                    loss_permille: permille(loss),
                    shadow,
                    seed: 4,
                    trained_agents: 3,
                };
                let from_experiment = lab.evaluate(key).unwrap().clone();
                let mut link = config.link;
                link.uplink.loss_probability = loss;
                link.downlink.loss_probability = loss;
                let mut team =
                    baseline.team(3, &link, 4, config.task.episode.decision_period, shadow);
                let setup = EvalSetup {
                    agents: 3,
                    loss,
                    shadow,
                    episodes: plan.test_episodes,
                    seed: 4,
                    horizon: Some(plan.horizon),
                    scenario: Some(if shadow {
                        Scenario::ShadowZones
                    } else {
                        Scenario::Random
                    }),
                    layouts: crate::eval::LayoutSet::Test,
                };
                let from_eval =
                    crate::eval::evaluate(&config, &setup, team.as_mut(), |_| {}).unwrap();
                assert_eq!(from_experiment.method, method.name());
                assert_eq!(from_eval.method, method.name());
                assert_eq!(from_experiment.episodes, from_eval.episodes, "{method:?}");
                assert_eq!(from_experiment.delivered_ratio, from_eval.delivered_ratio);
            }
        }
        assert!(!out.exists(), "baselines train nothing");
    }
}
