//! `lab experiment fig4|fig5|fig6|fig7|fig8|scaling|all [--quick] [--seeds K] --out DIR`: the
//! paper's Section IV figures, regenerated from in-process runs, plus a scaling study.
//!
//! - [`protocol`]: methods, sizes, seeds, the training cache under `DIR/runs/` and the memoised
//!   evaluations on test layouts;
//! - [`figures`]: Figs. 4-8 (`DIR/figN.csv` + `DIR/figN.png`);
//! - [`scaling`]: the `set` `mu_h` up to large N with MAVLink bytes per UAV per step
//!   (`DIR/scaling.csv` + `.png`);
//! - [`summary`]: `DIR/summary.md`, the table and the ordering verdict;
//! - [`panels`]: the multi-panel PNG charts.
//!
//! Every figure of one invocation shares the checkpoints and evaluations, and a later
//! invocation with the same `DIR` reuses the trained runs.

pub mod figures;
pub mod panels;
pub mod protocol;
pub mod scaling;
pub mod summary;

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use crate::config::Config;
use protocol::{
    EvalKey, FIGURE_METHODS, LEARNERS, Lab, Method, Plan, SCALING_LOSS, TEST_LOSSES, permille,
};

/// What to produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum Figure {
    /// Total reward per agent vs training episode (N = 3, 6, 9; p = 0.4).
    Fig4,
    /// Explored cells vs step (N = 6; p = 0, 0.3, 0.6).
    Fig5,
    /// Explored cells at the horizon vs number of agents.
    Fig6,
    /// Inter-agent collisions per episode vs number of agents.
    Fig7,
    /// Shadow zones: explored cells and collisions vs number of agents.
    Fig8,
    /// The set high-level policy up to large N, with bytes per UAV per step.
    Scaling,
    /// Every figure, the scaling study and the summary.
    All,
}

impl Figure {
    /// The figures `self` stands for.
    pub fn expand(self) -> Vec<Figure> {
        use Figure::*;
        match self {
            All => vec![Fig4, Fig5, Fig6, Fig7, Fig8, Scaling],
            f => vec![f],
        }
    }
}

/// One `lab experiment` invocation (its flags).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct ExperimentRequest {
    /// What to produce.
    #[arg(value_enum)]
    pub figure: Figure,
    /// Smoke-test sizes ([`Plan::quick`]): N in {2, 3}, 1 seed, 2 training episodes, 30-step
    /// horizons.
    #[arg(long)]
    pub quick: bool,
    /// Seeds (default 1 with --quick, else 2).
    #[arg(long)]
    pub seeds: Option<u32>,
    /// Training episodes per run, every learner (default 2 with --quick, else `lab train`'s
    /// default, 2400).
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Decision steps per episode, training and test (default 30 with --quick, else the config's).
    #[arg(long)]
    pub horizon: Option<u32>,
    /// Test episodes per evaluation (default 2 with --quick, else 10).
    #[arg(long)]
    pub test_episodes: Option<u32>,
    /// Team sizes of Figs. 4 and 6-8, comma separated (default 2,3 with --quick, else 3,6,9).
    #[arg(long, value_delimiter = ',')]
    pub agents: Option<Vec<usize>>,
    /// Team sizes of the scaling study (default 3,6 with --quick, else 6,12,25).
    #[arg(long, value_delimiter = ',')]
    pub scaling_agents: Option<Vec<usize>>,
    /// Train the scaling study's learners at each of its team sizes (the paper's protocol)
    /// instead of once, at N = 6 (3 with --quick), flying that one shared actor at every N.
    #[arg(long)]
    pub scaling_train_each: bool,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Write every training the plan needs to FILE, one self-contained command a line (this
    /// binary, the same flags, `--out` made absolute, `--job K`), and train nothing: run the
    /// lines with GNU parallel, a Slurm job array or any batch scheduler on machines that share
    /// `--out`; a later invocation with the same flags finds every run in the cache and only
    /// evaluates and draws.
    #[arg(long, value_name = "FILE", conflicts_with = "job")]
    pub emit_jobs: Option<PathBuf>,
    /// Train only job K (0-based, in `--emit-jobs` order) of the plan into `--out`'s cache, and
    /// nothing else.
    #[arg(long, value_name = "K")]
    pub job: Option<usize>,
}

/// What an invocation did.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentSummary {
    /// Files written, relative to `out`.
    pub files: Vec<String>,
    /// Training runs done (not cached).
    pub trainings_run: u32,
    /// Training runs reused from `DIR/runs`.
    pub trainings_cached: u32,
    /// Evaluations run.
    pub evaluations: usize,
    /// Wall time.
    pub elapsed: Duration,
}

/// The plan of a request, checked.
pub fn plan(config: &Config, request: &ExperimentRequest) -> Result<Plan> {
    let seeds = request.seeds.unwrap_or(if request.quick {
        1
    } else {
        protocol::FULL_SEEDS
    });
    if !(1..=100).contains(&seeds) {
        bail!("--seeds must be in 1..=100");
    }
    let mut plan = if request.quick {
        Plan::quick(seeds)
    } else {
        Plan::full(config, seeds)
    };
    if let Some(e) = request.episodes {
        if !(1..=1_000_000).contains(&e) {
            bail!("--episodes must be in 1..=1000000");
        }
        plan.train_episodes = e;
    }
    if let Some(h) = request.horizon {
        if !(1..=task::config::MAX_HORIZON_STEPS).contains(&h) {
            bail!(
                "--horizon must be in 1..={}",
                task::config::MAX_HORIZON_STEPS
            );
        }
        plan.horizon = h;
    }
    if request.scaling_train_each {
        plan.scaling_train_agents = None;
    }
    if let Some(t) = request.test_episodes {
        if !(1..=100_000).contains(&t) {
            bail!("--test-episodes must be in 1..=100000");
        }
        plan.test_episodes = t;
    }
    let check = |flag: &str, list: &[usize]| -> Result<Vec<usize>> {
        if list.is_empty()
            || list
                .iter()
                .any(|n| !(1..=msg::ids::MAX_VEHICLES).contains(n))
        {
            bail!(
                "{flag}: give team sizes in 1..={}, comma separated",
                msg::ids::MAX_VEHICLES
            );
        }
        let mut v = list.to_vec();
        v.sort_unstable();
        v.dedup();
        Ok(v)
    };
    if let Some(a) = &request.agents {
        plan.agents = check("--agents", a)?;
        plan.fig4_agents = plan.agents.clone();
        plan.fig5_agents = if plan.agents.contains(&6) {
            6
        } else {
            plan.agents[plan.agents.len() / 2]
        };
    }
    if let Some(a) = &request.scaling_agents {
        plan.scaling_agents = check("--scaling-agents", a)?;
    }
    Ok(plan)
}

/// A training run: (learner, N, shadow zones, seed).
pub type TrainKey = (Method, usize, bool, u64);

/// The trainings and evaluations `figures` need.
pub fn jobs(plan: &Plan, figures: &[Figure]) -> (BTreeSet<TrainKey>, BTreeSet<EvalKey>) {
    let mut trains = BTreeSet::new();
    let mut evals = BTreeSet::new();
    let mut eval = |method: Method, agents: usize, trained_agents: usize, loss: f64, shadow| {
        for &seed in &plan.seeds {
            evals.insert(EvalKey {
                method,
                agents,
                loss_permille: permille(loss),
                shadow,
                seed,
                trained_agents,
            });
        }
    };
    for f in figures {
        match f {
            Figure::Fig4 | Figure::All => {}
            Figure::Fig5 => {
                for m in FIGURE_METHODS {
                    for p in TEST_LOSSES {
                        eval(m, plan.fig5_agents, plan.fig5_agents, p, false);
                    }
                }
            }
            Figure::Fig6 | Figure::Fig7 => {
                for m in FIGURE_METHODS {
                    for p in TEST_LOSSES {
                        for &n in &plan.agents {
                            eval(m, n, n, p, false);
                        }
                    }
                }
            }
            Figure::Fig8 => {
                for m in FIGURE_METHODS {
                    for &n in &plan.agents {
                        eval(m, n, n, 0.0, true);
                    }
                }
            }
            Figure::Scaling => {
                for m in scaling::SCALING_METHODS {
                    for &n in &plan.scaling_agents {
                        eval(m, n, plan.scaling_trained(m, n), SCALING_LOSS, false);
                    }
                }
            }
        }
        if *f == Figure::Fig4 {
            for m in LEARNERS {
                for &n in &plan.fig4_agents {
                    for &seed in &plan.seeds {
                        trains.insert((m, n, false, seed));
                    }
                }
            }
        }
    }
    for k in &evals {
        if k.method.algo().is_some() {
            trains.insert((k.method, k.trained_agents, k.shadow, k.seed));
        }
    }
    (trains, evals)
}

/// The `--emit-jobs` lines of `request`: one `lab experiment` command per training of its plan,
/// each with the same flags (and `--config config_path` when given), the absolute output
/// directory and `--job K`. `lab` is the program path written.
pub fn job_lines(
    config: &Config,
    request: &ExperimentRequest,
    lab: &std::path::Path,
    config_path: Option<&std::path::Path>,
) -> Result<Vec<String>> {
    let plan = plan(config, request)?;
    let (trains, _) = jobs(&plan, &request.figure.expand());
    let absolute = |p: &std::path::Path| -> Result<PathBuf> {
        std::path::absolute(p).with_context(|| format!("making {} absolute", p.display()))
    };
    let mut common = vec![quote(&absolute(lab)?.display().to_string())];
    if let Some(path) = config_path {
        common.push("--config".into());
        common.push(quote(&absolute(path)?.display().to_string()));
    }
    common.push("experiment".into());
    let figure = clap::ValueEnum::to_possible_value(&request.figure)
        .map(|v| v.get_name().to_owned())
        .context("the figure's name")?;
    common.push(figure);
    if request.quick {
        common.push("--quick".into());
    }
    let list = |v: &[usize]| v.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    let mut flag = |name: &str, value: Option<String>| {
        if let Some(v) = value {
            common.push(name.into());
            common.push(v);
        }
    };
    flag("--seeds", request.seeds.map(|v| v.to_string()));
    flag("--episodes", request.episodes.map(|v| v.to_string()));
    flag("--horizon", request.horizon.map(|v| v.to_string()));
    flag(
        "--test-episodes",
        request.test_episodes.map(|v| v.to_string()),
    );
    flag("--agents", request.agents.as_deref().map(list));
    flag(
        "--scaling-agents",
        request.scaling_agents.as_deref().map(list),
    );
    if request.scaling_train_each {
        common.push("--scaling-train-each".into());
    }
    common.push("--out".into());
    common.push(quote(&absolute(&request.out)?.display().to_string()));
    let common = common.join(" ");
    Ok((0..trains.len())
        .map(|k| format!("{common} --job {k}"))
        .collect())
}

/// `s` as one POSIX shell word.
fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-,=+:@".contains(c))
    {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// `--job K`: trains job `k` of the plan into the cache (or finds it there); returns its run
/// directory, and whether it was trained now (`false`: cached).
pub fn run_job(config: &Config, request: &ExperimentRequest, k: usize) -> Result<(PathBuf, bool)> {
    let plan = plan(config, request)?;
    let (trains, _) = jobs(&plan, &request.figure.expand());
    let Some(&(method, agents, shadow, seed)) = trains.iter().nth(k) else {
        bail!(
            "--job {k}: the plan of `experiment {:?}` with these flags has {} trainings (jobs 0..={})",
            request.figure,
            trains.len(),
            trains.len().saturating_sub(1)
        );
    };
    let out = &request.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = crate::progress::bar(1, "job");
    let mut lab = Lab::new(config, &plan, out, bar.clone());
    let dir = lab.ensure_trained(method, agents, shadow, seed)?;
    bar.finish_and_clear();
    Ok((dir, lab.trainings_run == 1))
}

/// Runs `request` (see the [module docs](self)).
pub fn run(config: &Config, request: &ExperimentRequest) -> Result<ExperimentSummary> {
    let started = Instant::now();
    let plan = plan(config, request)?;
    let figures = request.figure.expand();
    let out = &request.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (trains, evals) = jobs(&plan, &figures);
    let bar = crate::progress::bar((trains.len() + evals.len()) as u64, "jobs");
    crate::progress::line(
        &bar,
        &format!(
            "experiment {:?}: {} trainings ({} episodes of {} steps), {} evaluations ({} test \
             episodes), seeds {:?}, agents {:?}, scaling {:?} ({}), into {}",
            request.figure,
            trains.len(),
            plan.train_episodes,
            plan.horizon,
            evals.len(),
            plan.test_episodes,
            plan.seeds,
            plan.agents,
            plan.scaling_agents,
            plan.scaling_train_agents.map_or_else(
                || "learners trained at each N".to_owned(),
                |n| format!("learners trained at N = {n}")
            ),
            out.display()
        ),
    );
    let mut lab = Lab::new(config, &plan, out, bar.clone());
    let mut files = Vec::new();
    for f in &figures {
        let written: &[&str] = match f {
            Figure::Fig4 => {
                figures::fig4(&mut lab, out)?;
                &["fig4.csv", "fig4.png"]
            }
            Figure::Fig5 => {
                figures::fig5(&mut lab, out)?;
                &["fig5.csv", "fig5.png"]
            }
            Figure::Fig6 => {
                figures::fig6(&mut lab, out)?;
                &["fig6.csv", "fig6.png"]
            }
            Figure::Fig7 => {
                figures::fig7(&mut lab, out)?;
                &["fig7.csv", "fig7.png"]
            }
            Figure::Fig8 => {
                figures::fig8(&mut lab, out)?;
                &["fig8.csv", "fig8.png"]
            }
            Figure::Scaling => {
                scaling::scaling(&mut lab, config, out)?;
                &["scaling.csv", "scaling.png"]
            }
            Figure::All => &[],
        };
        files.extend(written.iter().map(|s| (*s).to_owned()));
        crate::progress::line(
            &bar,
            &format!(
                "{:?} done ({:.0} s): {}",
                f,
                started.elapsed().as_secs_f64(),
                written.join(", ")
            ),
        );
    }
    summary::write_summary(&lab, &plan, out, started.elapsed().as_secs_f64())?;
    files.push("summary.md".to_owned());
    bar.finish_and_clear();
    Ok(ExperimentSummary {
        files,
        trainings_run: lab.trainings_run,
        trainings_cached: lab.trainings_cached,
        evaluations: lab.results().len(),
        elapsed: started.elapsed(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn request(quick: bool) -> ExperimentRequest {
        ExperimentRequest {
            figure: Figure::All,
            quick,
            seeds: None,
            episodes: None,
            horizon: None,
            test_episodes: None,
            agents: None,
            scaling_agents: None,
            scaling_train_each: false,
            out: PathBuf::from("unused"),
            emit_jobs: None,
            job: None,
        }
    }

    #[test]
    fn emitted_jobs_repeat_the_flags_and_number_every_training() {
        let config = Config::embedded().unwrap();
        let mut r = request(true);
        r.figure = Figure::Fig6;
        r.seeds = Some(2);
        r.agents = Some(vec![3, 2]);
        r.out = PathBuf::from("/tmp/x y");
        let lines = job_lines(
            &config,
            &r,
            Path::new("/opt/lab"),
            Some(Path::new("/etc/lab.toml")),
        )
        .unwrap();
        let plan = plan(&config, &r).unwrap();
        assert_eq!(lines.len(), jobs(&plan, &[Figure::Fig6]).0.len());
        assert_eq!(
            lines[0],
            "/opt/lab --config /etc/lab.toml experiment fig6 --quick --seeds 2 --agents 3,2 \
             --out '/tmp/x y' --job 0"
        );
        assert!(
            lines
                .last()
                .unwrap()
                .ends_with(&format!("--job {}", lines.len() - 1))
        );
        assert_eq!(quote("it's"), "'it'\\''s'");
        r.job = Some(lines.len());
        let err = run_job(&config, &r, lines.len()).unwrap_err().to_string();
        assert!(
            err.contains(&format!("has {} trainings", lines.len())),
            "{err}"
        );
    }

    #[test]
    fn the_full_plan_is_the_one_the_readme_reports() {
        let config = Config::embedded().unwrap();
        let plan = plan(&config, &request(false)).unwrap();
        assert_eq!(plan.agents, [3, 6, 9]);
        assert_eq!(plan.scaling_agents, [6, 12, 25]);
        assert_eq!(plan.seeds, [1, 2]);
        assert_eq!(plan.train_episodes, crate::train::DEFAULT_EPISODES);
        assert_eq!(plan.horizon, config.task.episode.horizon_steps);
        assert_eq!(plan.scaling_train_agents, Some(6));
        let (trains, evals) = jobs(&plan, &Figure::All.expand());
        // 3 learners x {3, 6, 9} x {Bernoulli, shadow} x 2 seeds, plus the set mu_h at N = 6
        // for the scaling study (MAAC's N = 6 run is Fig. 6's), each with 2 seeds.
        assert_eq!(trains.len(), 38);
        assert_eq!(evals.len(), 162);
        // trained at each N (the paper's protocol): the set mu_h at {6, 12, 25} and MAAC at
        // {12, 25} too
        let each = super::plan(
            &config,
            &ExperimentRequest {
                scaling_train_each: true,
                ..request(false)
            },
        )
        .unwrap();
        assert_eq!(jobs(&each, &Figure::All.expand()).0.len(), 46);
    }

    #[test]
    fn flags_override_the_plan_and_bad_sizes_are_refused() {
        let config = Config::embedded().unwrap();
        let mut r = request(false);
        r.agents = Some(vec![9, 3, 3]);
        r.seeds = Some(1);
        let p = plan(&config, &r).unwrap();
        assert_eq!(p.agents, [3, 9]);
        assert_eq!(p.fig5_agents, 9);
        assert_eq!(p.seeds, [1]);
        r.agents = Some(vec![0]);
        assert!(plan(&config, &r).is_err());
        r.agents = None;
        r.seeds = Some(0);
        assert!(plan(&config, &r).is_err());
        let q = plan(&config, &request(true)).unwrap();
        assert_eq!(q.seeds, [1]);
        assert_eq!(q.agents, [2, 3]);
    }
}
