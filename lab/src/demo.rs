//! `lab demo`: the README's main job in one command. On a fresh machine it
//!
//! 1. trains HMAAC for N UAVs (default 6) with the default config and budget, and the two
//!    learned baselines next to it on a second thread (MAAC with [`MAAC_EPISODES`], REINFORCE
//!    with [`REINFORCE_EPISODES`]), all at the demo's p on training layouts, into `OUT/{algo}`
//!    (a finished run found there is reused, an interrupted one resumed);
//! 2. evaluates the shipped model ([`crate::model`], `hmaac-model`: HMAAC trained with the
//!    full default budget, when it fits N and the config and `--fresh` is not given), the three
//!    frozen learners of step 1 and the random walk on the same unseen test layouts with the
//!    same detector noise ([`crate::eval`]); HMAAC flies over the lossy link as deployed;
//! 3. flies the shipped model (else the HMAAC run of step 1) as the deployed processes in sitl
//!    over its lossy radio ([`crate::swarm`], one episode on layout `test:0`);
//! 4. prints the comparison table and writes `OUT/comparison.csv`, `OUT/comparison.json`,
//!    `OUT/explored.png` (explored cells vs step, test-layout means) and
//!    `OUT/training.png` (the three learners' training curves), next to each run's own files
//!    and the swarm's `OUT/swarm/trajectories.png`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Mutex, PoisonError};

use anyhow::{Context, Result};
use indicatif::MultiProgress;
use serde_json::{Value, json};

use crate::command::{self, HORIZON, PROBABILITY, SPEED, TEAM, TRAIN_EPISODES, in_range};
use crate::config::Config;
use crate::eval::{EvalReport, EvalSetup, evaluate};
use crate::plot::{Chart, Series, line_chart};
use crate::swarm::SwarmRequest;
use crate::swarm::results::SwarmReport;
use crate::train::{Algo, CHECKPOINT_FILE, TrainRequest};

/// HMAAC's training budget in the demo (episodes): a short run that shows the learner at work
/// inside the demo's 10 minutes (`lab train`'s default budget,
/// [`crate::train::DEFAULT_EPISODES`], is longer): 10 000 updates of the shared learner at one
/// update every 16th team step. Its measured time is in docs/learning.md.
pub const HMAAC_EPISODES: u32 = 800;
/// MAAC's training budget in the demo (episodes): HMAAC's (the same shared learner and
/// update-to-data ratio), on the second thread beside it.
pub const MAAC_EPISODES: u32 = HMAAC_EPISODES;
/// REINFORCE's training budget in the demo: HMAAC's (one policy step per episode, cheap).
pub const REINFORCE_EPISODES: u32 = HMAAC_EPISODES;
/// Test episodes of each evaluation.
pub const EVAL_EPISODES: u32 = 10;

/// What `lab demo` runs (its flags).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct DemoRequest {
    /// Number of UAVs, 1..=200.
    #[arg(long, default_value_t = 6, value_parser = in_range(TEAM))]
    pub vehicles: usize,
    /// Loss probability of both link directions (training, evaluation and the sitl radio),
    /// 0..=1.
    #[arg(long, default_value_t = 0.3, value_parser = in_range(PROBABILITY))]
    pub loss: f64,
    /// Output directory (finished runs in it are reused).
    #[arg(long, default_value = "demo")]
    pub out: PathBuf,
    /// Retrain from scratch even when finished runs are in --out, and evaluate and fly the
    /// freshly trained HMAAC instead of the shipped model (models/hmaac-n6).
    #[arg(long)]
    pub fresh: bool,
    /// HMAAC's training episodes.
    #[arg(long = "episodes", default_value_t = HMAAC_EPISODES, value_parser = in_range(TRAIN_EPISODES))]
    pub hmaac_episodes: u32,
    /// MAAC's training episodes.
    #[arg(long, default_value_t = MAAC_EPISODES, value_parser = in_range(TRAIN_EPISODES))]
    pub maac_episodes: u32,
    /// REINFORCE's training episodes.
    #[arg(long, default_value_t = REINFORCE_EPISODES, value_parser = in_range(TRAIN_EPISODES))]
    pub reinforce_episodes: u32,
    /// Test episodes of each evaluation.
    #[arg(long, default_value_t = EVAL_EPISODES, value_parser = in_range(command::EVAL_EPISODES))]
    pub eval_episodes: u32,
    /// Decision steps per episode everywhere (default: the config's horizon).
    #[arg(long, value_parser = in_range(HORIZON))]
    pub horizon: Option<u32>,
    /// sitl's speed factor for the deployed flight.
    #[arg(long, default_value_t = crate::swarm::DEFAULT_SPEED, value_parser = in_range(SPEED))]
    pub speed: f64,
}

/// One row of the comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Method.
    pub method: String,
    /// Where it ran (`lab, N test layouts` or `sitl, test:0`).
    pub setting: String,
    /// Explored cells at the horizon (mean).
    pub explored: f64,
    /// Collisions per episode (mean).
    pub collisions: f64,
    /// Inter-agent collisions per episode (mean).
    pub collisions_uav: f64,
    /// Victims found (mean).
    pub victims: f64,
    /// Uplink delivery ratio (`None`: sends nothing).
    pub delivered: Option<f64>,
}

impl Row {
    fn from_eval(r: &EvalReport) -> Self {
        Row {
            method: r.method.clone(),
            setting: format!("lab, {} test layouts", r.episodes.len()),
            explored: r.explored().0,
            collisions: r.collisions().0,
            collisions_uav: r.collisions_uav().0,
            victims: r.victims().0,
            delivered: r.delivered_ratio,
        }
    }

    fn from_swarm(method: &str, r: &SwarmReport) -> Self {
        Row {
            method: method.to_owned(),
            setting: "sitl + groundstation + onboard, test:0".to_owned(),
            explored: f64::from(r.episode.explored_cells),
            collisions: r.collisions() as f64,
            collisions_uav: r.episode.collisions_uav as f64,
            victims: f64::from(r.episode.victims_found),
            delivered: r.delivered_ratio(),
        }
    }

    fn json(&self) -> Value {
        json!({
            "method": self.method,
            "setting": self.setting,
            "explored": self.explored,
            "collisions": self.collisions,
            "collisions_uav": self.collisions_uav,
            "victims": self.victims,
            "delivered_ratio": self.delivered,
        })
    }
}

/// What the demo produced.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoReport {
    /// UAVs.
    pub vehicles: usize,
    /// Loss probability.
    pub loss: f64,
    /// The comparison rows (lab evaluations, then the sitl flight).
    pub rows: Vec<Row>,
    /// Wall time, s.
    pub wall_s: f64,
}

impl DemoReport {
    /// The comparison as a text table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "HMAAC demo: {} UAVs, communication loss p = {}, {:.0} s\n\n",
            self.vehicles, self.loss, self.wall_s
        );
        let _ = writeln!(
            s,
            "{:<12} {:<40} {:>9} {:>11} {:>8} {:>8} {:>9}",
            "method", "where", "explored", "collisions", "uav-uav", "victims", "delivery"
        );
        for r in &self.rows {
            let d = r
                .delivered
                .map_or_else(|| "-".to_owned(), |d| format!("{d:.2}"));
            let _ = writeln!(
                s,
                "{:<12} {:<40} {:>9.1} {:>11.1} {:>8.1} {:>8.1} {:>9}",
                r.method, r.setting, r.explored, r.collisions, r.collisions_uav, r.victims, d
            );
        }
        s
    }

    /// The comparison as one JSON object.
    pub fn json(&self) -> Value {
        json!({
            "vehicles": self.vehicles,
            "loss": self.loss,
            "wall_time_s": self.wall_s,
            "rows": self.rows.iter().map(Row::json).collect::<Vec<_>>(),
        })
    }

    fn csv(&self) -> String {
        let mut s = "method,setting,explored,collisions,collisions_uav,victims,delivered_ratio\n"
            .to_owned();
        for r in &self.rows {
            let d = r.delivered.map_or_else(String::new, |d| format!("{d:.4}"));
            let _ = writeln!(
                s,
                "{},{},{:.2},{:.2},{:.2},{:.2},{d}",
                r.method, r.setting, r.explored, r.collisions, r.collisions_uav, r.victims
            );
        }
        s
    }
}

/// Episodes a run directory holds: the rows of its `metrics.csv` (0 without one), but no more
/// than its newest snapshot says are behind it (a kill after a row and before the snapshot).
fn episodes_done(dir: &Path) -> usize {
    let rows = std::fs::read_to_string(dir.join("metrics.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0);
    let snapshot = policy::checkpoint::read_manifest(
        &dir.join(crate::train::validate::LAST_DIR)
            .join(CHECKPOINT_FILE),
    )
    .ok()
    .and_then(|m| m.episodes);
    snapshot.map_or(rows, |e| rows.min(usize::try_from(e).unwrap_or(usize::MAX)))
}

/// Trains `algo` into `dir` unless a finished run is there (resumes an interrupted one); its
/// bar joins `bars`.
fn ensure_trained(
    config: &Config,
    algo: Algo,
    episodes: u32,
    request: &DemoRequest,
    dir: &Path,
    progress: &(dyn Fn(&str) + Sync),
    bars: &MultiProgress,
) -> Result<()> {
    let done = episodes_done(dir);
    let have_checkpoint = dir.join(CHECKPOINT_FILE).exists();
    if !request.fresh && have_checkpoint && done >= episodes as usize {
        progress(&format!(
            "{}: reusing the finished run in {} ({done} episodes)",
            algo.name(),
            dir.display()
        ));
        return Ok(());
    }
    let resume = !request.fresh && have_checkpoint && done > 0;
    if request.fresh && dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    progress(&format!(
        "{}: training {episodes} episodes into {}{}",
        algo.name(),
        dir.display(),
        if resume { " (resuming)" } else { "" }
    ));
    let train = TrainRequest {
        algo,
        agents: request.vehicles,
        loss: request.loss,
        shadow: false,
        episodes,
        seed: config.seed,
        horizon: request.horizon,
        out: dir.to_path_buf(),
        resume,
        validation: Some(crate::train::validate::Validation::for_run(episodes)),
    };
    let bar = bars.add(crate::progress::bar(u64::from(episodes), algo.name()));
    crate::train::train(config, &train, |done, _, line| {
        bar.set_position(u64::from(done));
        if let Some(line) = line {
            crate::progress::line(&bar, &format!("  {}: {line}", algo.name()));
        }
    })
    .with_context(|| format!("training {}", algo.name()))?;
    bar.finish_and_clear();
    Ok(())
}

/// Trains HMAAC and, on a second thread beside it, MAAC then REINFORCE (`budgets[0]` is HMAAC's).
/// The overlap saves part of MAAC's time, not all of it: measured on 2 cores, 30 MAAC episodes
/// beside HMAAC's 60 added about 50 s to HMAAC's own 340 s. Every run has its own seeded
/// streams, so the results do not depend on the overlap.
fn train_all(
    config: &Config,
    request: &DemoRequest,
    budgets: &[(Algo, u32)],
    progress: &(dyn Fn(&str) + Sync),
) -> Result<()> {
    let bars = MultiProgress::new();
    let say = |line: &str| bars.suspend(|| progress(line));
    let train = |list: &[(Algo, u32)]| -> Result<()> {
        for &(algo, episodes) in list {
            let dir = request.out.join(algo.name());
            ensure_trained(config, algo, episodes, request, &dir, &say, &bars)?;
        }
        Ok(())
    };
    let (first, rest) = budgets.split_at(budgets.len().min(1));
    std::thread::scope(|s| {
        let baselines = s.spawn(|| train(rest));
        let hmaac = train(first);
        let baselines = baselines
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the baselines' training thread panicked")));
        hmaac.and(baselines)
    })
}

/// Runs the demo as described in the module docs; `progress` gets one line per stage.
pub fn run(
    config: &Config,
    config_text: &str,
    request: &DemoRequest,
    bin_dir: &Path,
    interrupted: &AtomicBool,
    progress: impl FnMut(&str) + Send,
) -> Result<DemoReport> {
    let started = std::time::Instant::now();
    crate::swarm::binaries(bin_dir)?;
    std::fs::create_dir_all(&request.out)
        .with_context(|| format!("creating {}", request.out.display()))?;
    let budgets = [
        (Algo::Hmaac, request.hmaac_episodes),
        (Algo::Maac, request.maac_episodes),
        (Algo::Reinforce, request.reinforce_episodes),
    ];
    let sink = Mutex::new(progress);
    let progress = |line: &str| (sink.lock().unwrap_or_else(PoisonError::into_inner))(line);
    train_all(config, request, &budgets, &progress)?;

    let mut link = config.link;
    link.uplink.loss_probability = request.loss;
    link.downlink.loss_probability = request.loss;
    let setup = EvalSetup {
        agents: request.vehicles,
        loss: request.loss,
        shadow: false,
        episodes: request.eval_episodes,
        seed: config.seed,
        horizon: request.horizon,
        scenario: None,
        layouts: crate::eval::LayoutSet::Test,
    };
    let model = if request.fresh {
        Err("--fresh".to_owned())
    } else {
        crate::model::shipped(config, request.vehicles)
    };
    let mut reports = Vec::new();
    match &model {
        Ok(path) => {
            progress(&format!(
                "{}: evaluating the shipped model {} on {} test layouts",
                crate::model::METHOD,
                path.display(),
                request.eval_episodes
            ));
            let mut team = crate::trained::load(path, config, &link, config.seed, false)?;
            let mut report = evaluate(config, &setup, team.as_mut(), |_| {})?;
            report.method = crate::model::METHOD.to_owned();
            reports.push(report);
        }
        Err(why) => progress(&format!("not using the shipped model: {why}")),
    }
    for (algo, _) in budgets {
        progress(&format!(
            "{}: evaluating on {} test layouts",
            algo.name(),
            request.eval_episodes
        ));
        let dir = request.out.join(algo.name());
        let mut team = crate::trained::load(&dir, config, &link, config.seed, false)?;
        reports.push(evaluate(config, &setup, team.as_mut(), |_| {})?);
    }
    progress("random walk: evaluating on the same test layouts");
    let mut walk = crate::baselines::RandomWalkTeam::new(request.vehicles, config.seed);
    reports.push(evaluate(config, &setup, &mut walk, |_| {})?);

    let (method, checkpoint) = match model {
        Ok(path) => (crate::model::METHOD, path),
        Err(_) => (Algo::Hmaac.name(), request.out.join(Algo::Hmaac.name())),
    };
    progress(&format!(
        "{method}: flying the deployed stack in sitl ({} onboard processes, groundstation, radio p = {})",
        request.vehicles, request.loss
    ));
    let swarm = SwarmRequest {
        vehicles: request.vehicles,
        loss: request.loss,
        shadow: false,
        checkpoint: Some(checkpoint.clone()),
        fresh: false,
        frozen: false,
        runs: request.out.clone(),
        speed: request.speed,
        seed: None,
        layouts: crate::eval::LayoutSet::Test,
        horizon: request.horizon,
        out: request.out.join("swarm"),
    };
    let flown = crate::swarm::run(
        config,
        config_text,
        &swarm,
        bin_dir,
        &checkpoint,
        interrupted,
    )
    .context("flying HMAAC in sitl")?;

    let mut rows: Vec<Row> = reports.iter().map(Row::from_eval).collect();
    rows.push(Row::from_swarm(method, &flown));
    let report = DemoReport {
        vehicles: request.vehicles,
        loss: request.loss,
        rows,
        wall_s: started.elapsed().as_secs_f64(),
    };
    write_figures(request, &reports, &budgets.map(|b| b.0))?;
    let csv = request.out.join("comparison.csv");
    std::fs::write(&csv, report.csv()).with_context(|| format!("writing {}", csv.display()))?;
    let js = request.out.join("comparison.json");
    std::fs::write(&js, format!("{}\n", report.json()))
        .with_context(|| format!("writing {}", js.display()))?;
    Ok(report)
}

fn write_figures(request: &DemoRequest, reports: &[EvalReport], algos: &[Algo]) -> Result<()> {
    let series: Vec<Series> = reports
        .iter()
        .map(|r| Series {
            name: r.method.clone(),
            points: r
                .explored_per_step()
                .iter()
                .enumerate()
                .map(|(t, &e)| ((t + 1) as f64, e))
                .collect(),
            band: None,
        })
        .collect();
    let title = format!(
        "Explored cells, {} UAVs, p = {}, {} test layouts",
        request.vehicles, request.loss, request.eval_episodes
    );
    let png = request.out.join("explored.png");
    line_chart(
        &png,
        &Chart {
            title: &title,
            x_label: "step",
            y_label: "explored cells",
        },
        &series,
    )
    .with_context(|| format!("drawing {}", png.display()))?;
    let mut curves = Vec::new();
    for algo in algos {
        let path = request.out.join(algo.name()).join("metrics.csv");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let points: Vec<(f64, f64)> = text
            .lines()
            .skip(1)
            .filter_map(|l| {
                let mut f = l.split(',');
                Some((f.next()?.parse().ok()?, f.next()?.parse().ok()?))
            })
            .collect();
        curves.push(Series {
            name: algo.name().to_owned(),
            points,
            band: None,
        });
    }
    let title = format!(
        "Training, {} UAVs, p = {}: mean reward per agent",
        request.vehicles, request.loss
    );
    let png = request.out.join("training.png");
    line_chart(
        &png,
        &Chart {
            title: &title,
            x_label: "episode",
            y_label: "mean reward per agent",
        },
        &curves,
    )
    .with_context(|| format!("drawing {}", png.display()))?;
    Ok(())
}
