//! `lab swarm`: the deployed stack as processes on 127.0.0.1, one search episode, its results.
//!
//! 1. The checkpoint: `--checkpoint DIR`, else the shipped model ([`crate::model`]) when it
//!    flies N UAVs with this config, else the newest HMAAC checkpoint for N UAVs under the
//!    runs directory (`--runs`, default `runs/`: every `runs/*/checkpoint.json`, newest by
//!    modification time), else one trained there first (`runs/swarm-hmaac{N}-loss{P}`, the
//!    lab config's defaults, [`crate::train::DEFAULT_EPISODES`] episodes). `--fresh` skips
//!    the shipped model and the runs found and trains.
//! 2. The binaries `sitl`, `groundstation` and `onboard` next to the running `lab`.
//! 3. Ports: a sitl port offset under which every port sitl binds is free; the CP binds port 0
//!    and its startup line names the port the kernel gave it (a port probed free here and bound
//!    later could be taken in between, by one of sitl's ephemeral sockets for one). The config
//!    of every child is generated ([`plan`]) into `OUT/configs/`, sitl's and the onboards' once
//!    the CP's port is known.
//! 4. `groundstation` (its `mu_h` from the checkpoint's `high_level`), then `sitl` (N vehicles,
//!    radio with loss P and shadow zones if asked, `--wait-for-offboard` so the episode starts
//!    once every vehicle flies OFFBOARD, `--results OUT/sitl-episode.json`), then N `onboard
//!    --pilot actor --checkpoint DIR --vehicle I`, each logging to `OUT/logs/NAME.log`.
//! 5. The episode runs to the task horizon; sitl writes its results; every child is stopped
//!    (onboards first, they land; then the CP, which writes `OUT/cp-stats.json`, and sitl):
//!    SIGTERM, a wait, SIGKILL as the last resort ([`supervisor`]).
//! 6. The report ([`results`]): printed, written to `OUT/swarm.json`, and the trajectories drawn
//!    to `OUT/trajectories.png`.
//!
//! Any child exiting before the episode ends, a timeout, or SIGINT/SIGTERM of lab stops every
//! child the same way and is an error naming the cause.

pub mod plan;
pub mod results;
pub mod supervisor;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use world::{EpisodeSeed, World};

use crate::command::{HORIZON, PROBABILITY, SPEED, TEAM, in_range};
use crate::config::Config;
use plan::{Plan, SharedTables};
use results::SwarmReport;
use supervisor::{ChildSpec, Supervisor};

/// Default runs directory searched (and trained into) without `--checkpoint`.
pub const DEFAULT_RUNS: &str = "runs";
/// Default output directory.
pub const DEFAULT_OUT: &str = "swarm";
/// sitl's default speed factor in `lab swarm`. The onboard streams its setpoints on wall time (about
/// 20 a second), so above about 10 the vehicles' offboard-loss failsafe (`COM_OF_LOSS_T`, 1 s
/// simulated) can trip on a loaded machine; 5 keeps four setpoints per simulated second.
pub const DEFAULT_SPEED: f64 = 5.0;
/// How long each child has to exit after SIGTERM before SIGKILL.
pub const GRACE: Duration = Duration::from_secs(10);
/// How long a child may take to come up.
pub const STARTUP: Duration = Duration::from_secs(60);

/// What `lab swarm` runs (its flags).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct SwarmRequest {
    /// Number of UAVs, 1..=200.
    #[arg(long, default_value_t = 6, value_parser = in_range(TEAM))]
    pub vehicles: usize,
    /// Loss probability of both link directions, 0..=1.
    #[arg(long, value_parser = in_range(PROBABILITY))]
    pub loss: f64,
    /// Shadow zones: datagrams whose line of sight to the CP crosses a building are lost.
    #[arg(long)]
    pub shadow: bool,
    /// A `lab train --algo hmaac` output directory (or `lab export`) for N UAVs (default: the
    /// shipped model models/hmaac-n6 when it flies N UAVs with this config, else the newest
    /// run under --runs, trained there first if there is none).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Without --checkpoint: train a new checkpoint under --runs even when the shipped
    /// model or a run there would do.
    #[arg(long, conflicts_with = "checkpoint")]
    pub fresh: bool,
    /// Fly the checkpoint frozen, as `lab eval` does: the onboards do not fine-tune their
    /// critics, so no gradients go up and the CP's mu_h stays as loaded (default: the
    /// onboard's and groundstation's online learning, as deployed).
    #[arg(long)]
    pub frozen: bool,
    /// Where to look for (and train) a checkpoint without --checkpoint.
    #[arg(long, default_value = DEFAULT_RUNS)]
    pub runs: PathBuf,
    /// Simulated seconds per wall-clock second (sitl's speed factor), 0.1..=1000.
    #[arg(long, default_value_t = DEFAULT_SPEED, value_parser = in_range(SPEED))]
    pub speed: f64,
    /// Seed: the layout S of --layouts (test:S) and the detector and radio seeds (default:
    /// layout 0, the config's seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Which layout set --seed picks from: `test` (never trained on nor chosen on: the
    /// reported numbers), `train` or `validation` (where deployment settings are chosen).
    #[arg(long, value_enum, default_value_t = crate::eval::LayoutSet::Test)]
    pub layouts: crate::eval::LayoutSet,
    /// Decision steps of the episode (default: the config's task.episode.horizon_steps).
    #[arg(long, value_parser = in_range(HORIZON))]
    pub horizon: Option<u32>,
    /// Output directory.
    #[arg(long, default_value = DEFAULT_OUT)]
    pub out: PathBuf,
}

/// The three sibling binaries.
#[derive(Debug, Clone, PartialEq)]
pub struct Binaries {
    /// `sitl`.
    pub sitl: PathBuf,
    /// `groundstation`.
    pub groundstation: PathBuf,
    /// `onboard`.
    pub onboard: PathBuf,
}

/// The directory of the running `lab` executable.
pub fn own_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("finding the lab executable")?;
    exe.parent()
        .map(Path::to_path_buf)
        .context("the lab executable has no directory")
}

/// `sitl`, `groundstation` and `onboard` in `dir`, or an error saying how to build them.
pub fn binaries(dir: &Path) -> Result<Binaries> {
    let find = |name: &str| {
        let path = dir.join(name);
        if path.is_file() {
            Ok(path)
        } else {
            bail!(
                "{} not found next to lab: build the stack first with \
                 `cargo build --release --workspace --bins` (lab swarm runs the sitl, \
                 groundstation and onboard binaries of its own directory)",
                path.display()
            )
        }
    };
    Ok(Binaries {
        sitl: find("sitl")?,
        groundstation: find("groundstation")?,
        onboard: find("onboard")?,
    })
}

/// The manifest of the checkpoint `path` (a directory or its `checkpoint.json`).
pub fn manifest(path: &Path) -> Result<(PathBuf, policy::checkpoint::Manifest)> {
    let file = policy::checkpoint::run::manifest_path(path);
    let m = policy::checkpoint::read_manifest(&file)
        .with_context(|| format!("reading the checkpoint {}", file.display()))?;
    Ok((file, m))
}

/// The newest HMAAC checkpoint for `vehicles` UAVs directly under `runs` (`runs/*/checkpoint.json`).
pub fn newest_checkpoint(runs: &Path, vehicles: usize) -> Option<PathBuf> {
    let entries = std::fs::read_dir(runs).ok()?;
    entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|dir| {
            let file = dir.join(crate::train::CHECKPOINT_FILE);
            let modified = file.metadata().ok()?.modified().ok()?;
            let (_, m) = manifest(&dir).ok()?;
            (m.algorithm == "hmaac" && m.agents as usize == vehicles).then_some((modified, dir))
        })
        .max_by_key(|(t, _)| *t)
        .map(|(_, dir)| dir)
}

/// The checkpoint to fly: the request's, the shipped model, the newest under the runs
/// directory, or a new one trained there (progress lines go to `progress`).
pub fn resolve_checkpoint(
    config: &Config,
    request: &SwarmRequest,
    mut progress: impl FnMut(&str),
) -> Result<PathBuf> {
    if let Some(dir) = &request.checkpoint {
        return Ok(dir.clone());
    }
    if !request.fresh {
        match crate::model::shipped(config, request.vehicles) {
            Ok(manifest) => {
                progress(&format!("flying the shipped model {}", manifest.display()));
                return Ok(manifest);
            }
            Err(why) => progress(&format!("not flying the shipped model: {why}")),
        }
        if let Some(dir) = newest_checkpoint(&request.runs, request.vehicles) {
            progress(&format!("using the newest checkpoint {}", dir.display()));
            return Ok(dir);
        }
    }
    let out = (1..)
        .map(|k| {
            let base = format!("swarm-hmaac{}-loss{}", request.vehicles, request.loss);
            request
                .runs
                .join(if k == 1 { base } else { format!("{base}-{k}") })
        })
        .find(|d| !d.exists())
        .context("no free run directory name")?;
    progress(&format!(
        "no HMAAC checkpoint for {} UAVs under {}: training one into {} ({} episodes)",
        request.vehicles,
        request.runs.display(),
        out.display(),
        crate::train::DEFAULT_EPISODES
    ));
    let train = crate::train::TrainRequest {
        algo: crate::train::Algo::Hmaac,
        agents: request.vehicles,
        loss: request.loss,
        shadow: request.shadow,
        episodes: crate::train::DEFAULT_EPISODES,
        seed: config.seed,
        horizon: None,
        out: out.clone(),
        resume: false,
        validation: Some(crate::train::validate::Validation::for_run(
            crate::train::DEFAULT_EPISODES,
        )),
    };
    crate::train::train(config, &train, |_, _, line| {
        if let Some(line) = line {
            progress(line);
        }
    })
    .context("training the checkpoint for lab swarm")?;
    Ok(out)
}

/// A sitl port offset under which every port sitl binds for `vehicles` is free now.
fn free_offset(vehicles: usize) -> Result<u16> {
    let ports = plan::sitl_ports(vehicles);
    let start = u64::from(std::process::id()).wrapping_mul(48_271)
        ^ std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos().into());
    plan::offset_candidates(start)
        .find(|offset| {
            ports
                .iter()
                .all(|&p| std::net::UdpSocket::bind(("127.0.0.1", p + offset)).is_ok())
        })
        .context("no free port offset for sitl")
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn args<const K: usize>(items: [&dyn AsRef<std::ffi::OsStr>; K]) -> Vec<OsString> {
    items.iter().map(|a| a.as_ref().to_owned()).collect()
}

/// Flies one episode as described in the module docs. `config_text` is the lab config's text
/// (its `[task]`, `[world]`, `[net]` and `[link]` go to the children); `interrupted` is polled.
pub fn run(
    config: &Config,
    config_text: &str,
    request: &SwarmRequest,
    bin_dir: &Path,
    checkpoint: &Path,
    interrupted: &AtomicBool,
) -> Result<SwarmReport> {
    let bins = binaries(bin_dir)?;
    let (manifest_file, m) = manifest(checkpoint)?;
    if m.algorithm != "hmaac" {
        bail!(
            "{} was trained by `{}`; lab swarm flies HMAAC checkpoints (the onboard runs an \
             HMAAC actor, the CP its high_level)",
            manifest_file.display(),
            m.algorithm
        );
    }
    if m.agents as usize != request.vehicles {
        tracing::warn!(
            checkpoint_uavs = m.agents,
            vehicles = request.vehicles,
            "the checkpoint was trained for another N: the children will refuse it"
        );
    }
    let shared = SharedTables::parse(config_text)?;
    let area = config.task.area;
    let seed = request.seed.unwrap_or(config.seed);
    let layout = request.layouts.layout(request.seed.unwrap_or(0));
    let horizon = request.horizon.unwrap_or(config.task.episode.horizon_steps);
    let mut plan = Plan {
        vehicles: request.vehicles,
        loss: request.loss,
        shadow: request.shadow,
        speed: request.speed,
        layout: layout.to_string(),
        seed,
        horizon,
        decision_period_s: config.task.episode.decision_period.as_secs_f64(),
        port_offset: free_offset(request.vehicles)?,
        // the CP binds port 0; `fly` reads the port it got before writing the others' configs
        cp_port: 0,
        coord_dim: config.net.coord_dim,
        area_m: [
            f64::from(area.rows()) * area.cell_m(),
            f64::from(area.cols()) * area.cell_m(),
        ],
        frozen: request.frozen,
        velocity_law: (
            config.world.kinematics.max_accel_m_s2,
            config.world.kinematics.velocity_gain_per_s,
        ),
    };
    let out = &request.out;
    let (configs, logs) = (out.join("configs"), out.join("logs"));
    for d in [&configs, &logs] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let results_file = out.join("sitl-episode.json");
    let stats_file = out.join("cp-stats.json");
    for stale in [&results_file, &stats_file] {
        if stale.exists() {
            std::fs::remove_file(stale)
                .with_context(|| format!("removing the old {}", stale.display()))?;
        }
    }
    let sitl_toml = configs.join("sitl.toml");
    let gs_toml = configs.join("groundstation.toml");
    write(&gs_toml, &plan.groundstation_config(&shared)?)?;
    let onboard_tomls: Vec<PathBuf> = (0..request.vehicles)
        .map(|i| configs.join(format!("onboard-{i}.toml")))
        .collect();

    // the children log at `info` (lab waits for their startup lines), plus the directives of
    // LAB_CHILD_LOG (e.g. `groundstation=debug`); RUST_LOG stays lab's own
    let log_filter = match std::env::var(CHILD_LOG_ENV) {
        Ok(extra) if !extra.trim().is_empty() => format!("info,{extra}"),
        _ => "info".to_owned(),
    };
    let env = vec![
        ("RUST_LOG".to_owned(), log_filter),
        ("NO_COLOR".to_owned(), "1".to_owned()),
    ];
    let spec = |name: &str, program: &Path, args: Vec<OsString>| ChildSpec {
        name: name.to_owned(),
        program: program.to_path_buf(),
        args,
        env: env.clone(),
        log: logs.join(format!("{name}.log")),
    };
    let started = Instant::now();
    let mut sup = Supervisor::new();
    let outcome = fly(
        &mut sup,
        &mut plan,
        &shared,
        &bins,
        checkpoint,
        &FlyFiles {
            sitl_toml: &sitl_toml,
            gs_toml: &gs_toml,
            onboard_tomls: &onboard_tomls,
            results: &results_file,
            stats: &stats_file,
        },
        &spec,
        interrupted,
    );
    // onboards first (they land while sitl still flies them), then the CP and sitl
    let onboards: Vec<usize> = (2..2 + request.vehicles).collect();
    let children = sup.stop_all(&[onboards, vec![CP_CHILD], vec![SITL_CHILD]], GRACE);
    let wall_s = started.elapsed().as_secs_f64();
    for c in &children {
        tracing::debug!(name = %c.name, pid = c.pid, exit = %c.exit, "child stopped");
    }
    let episode = outcome?;

    let cp_observation_delivery = std::fs::read_to_string(&stats_file)
        .ok()
        .and_then(|t| results::cp_delivery(&t));
    let mut report = SwarmReport {
        vehicles: request.vehicles,
        loss: request.loss,
        shadow: request.shadow,
        speed: request.speed,
        checkpoint: checkpoint.display().to_string(),
        wall_s,
        episode,
        cp_observation_delivery,
        children,
        files: Vec::new(),
    };
    let mut task = config.task;
    task.episode.horizon_steps = horizon;
    let world = World::new(
        &config.world,
        &task,
        request.vehicles,
        EpisodeSeed::new(layout, seed),
    )
    .context("building the episode's layout for the figure")?;
    let png = out.join("trajectories.png");
    crate::render::draw(&png, &report.figure(&world))
        .with_context(|| format!("drawing {}", png.display()))?;
    let json_file = out.join("swarm.json");
    report.files = [&png, &json_file, &results_file, &logs]
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    write(&json_file, &format!("{:#}\n", report.json()))?;
    Ok(report)
}

struct FlyFiles<'a> {
    sitl_toml: &'a Path,
    gs_toml: &'a Path,
    onboard_tomls: &'a [PathBuf],
    results: &'a Path,
    stats: &'a Path,
}

/// Extra tracing directives for every child (`info` always comes first).
pub const CHILD_LOG_ENV: &str = "LAB_CHILD_LOG";

/// The groundstation's child index.
const CP_CHILD: usize = 0;
/// sitl's child index (onboard I is 2 + I).
const SITL_CHILD: usize = 1;

/// The port in the groundstation's startup line (`... bind=127.0.0.1:PORT ...`).
fn bound_port(line: &str) -> Option<u16> {
    let addr = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("bind="))?;
    addr.parse::<std::net::SocketAddr>().ok().map(|a| a.port())
}

/// Starts the children (indices: groundstation [`CP_CHILD`], sitl [`SITL_CHILD`], onboard I at
/// 2 + I), writing sitl's and the onboards' configs once the CP's port is known, and waits for
/// the episode's results. The caller stops the children whatever this returns.
#[allow(clippy::too_many_arguments)]
fn fly(
    sup: &mut Supervisor,
    plan: &mut Plan,
    shared: &SharedTables,
    bins: &Binaries,
    checkpoint: &Path,
    files: &FlyFiles<'_>,
    spec: &dyn Fn(&str, &Path, Vec<OsString>) -> ChildSpec,
    interrupted: &AtomicBool,
) -> Result<sitl::results::EpisodeResults> {
    const UP: &str = "Coordination Point up";
    let gs = sup.spawn(spec(
        "groundstation",
        &bins.groundstation,
        args([
            &"--config",
            &files.gs_toml,
            &"--checkpoint",
            &checkpoint,
            &"--stats-out",
            &files.stats,
        ]),
    ))?;
    debug_assert_eq!(gs, CP_CHILD);
    sup.wait_for_line(gs, UP, STARTUP, interrupted)?;
    let line = sup.line_with(gs, UP).unwrap_or_default();
    plan.cp_port = bound_port(&line)
        .with_context(|| format!("the groundstation's startup line names no bound port: {line}"))?;
    write(files.sitl_toml, &plan.sitl_config(shared)?)?;
    for (i, toml) in files.onboard_tomls.iter().enumerate() {
        write(toml, &plan.onboard_config(shared, i)?)?;
    }
    let sitl = sup.spawn(spec(
        "sitl",
        &bins.sitl,
        args([
            &"--config",
            &files.sitl_toml,
            &"--vehicles",
            &plan.vehicles.to_string(),
            &"--speed",
            &plan.speed.to_string(),
            &"--port-offset",
            &plan.port_offset.to_string(),
            &"--results",
            &files.results,
            &"--wait-for-offboard",
        ]),
    ))?;
    debug_assert_eq!(sitl, SITL_CHILD);
    sup.wait_for_line(sitl, "sitl running", STARTUP, interrupted)?;
    for (i, toml) in files.onboard_tomls.iter().enumerate() {
        sup.spawn(spec(
            &format!("onboard-{i}"),
            &bins.onboard,
            args([
                &"--config",
                toml,
                &"--vehicle",
                &i.to_string(),
                &"--pilot",
                &"actor",
                &"--checkpoint",
                &checkpoint,
            ]),
        ))?;
    }
    // start-up (take-off to OFFBOARD) plus ten times the episode's wall time: a debug build
    // or a busy machine runs sitl behind its speed factor
    let allowed = STARTUP + plan.episode_wall() * 10;
    let deadline = Instant::now() + allowed;
    loop {
        if interrupted.load(Ordering::Relaxed) {
            bail!("interrupted (SIGINT/SIGTERM): every child was stopped");
        }
        if let Some((i, status)) = sup.poll_exit()? {
            bail!(
                "{}",
                sup.exit_message(i, status, "before the episode ended")
            );
        }
        if files.results.exists() {
            let text = std::fs::read_to_string(files.results)
                .with_context(|| format!("reading {}", files.results.display()))?;
            let episode: sitl::results::EpisodeResults = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", files.results.display()))?;
            return Ok(episode);
        }
        if Instant::now() > deadline {
            let started = sup.has_line(sitl, "the world starts");
            bail!(
                "no episode results after {:.0} s ({}); sitl's last lines:\n{}",
                allowed.as_secs_f64(),
                if started {
                    "the world started: sitl may not keep up with --speed"
                } else {
                    "not every vehicle reached OFFBOARD"
                },
                sup.tail(sitl, 10).join("\n")
            );
        }
        std::thread::sleep(supervisor::POLL);
    }
}

#[cfg(test)]
mod tests {
    use super::bound_port;

    #[test]
    fn the_cp_port_is_read_off_its_startup_line() {
        let line = "2026-12-23T21:56:07.297025Z  INFO groundstation: Coordination Point up \
                    (learning online) bind=127.0.0.1:41686 obs_dim=155 policy=\"from checkpoint\"";
        assert_eq!(bound_port(line), Some(41686));
        assert_eq!(bound_port("Coordination Point up bind=nonsense"), None);
        assert_eq!(bound_port("Coordination Point up"), None);
    }
}
