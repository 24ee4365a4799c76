//! `lab render`: one episode of the kinematic world with the random walk, drawn as a PNG.

use std::fmt;
use std::path::PathBuf;

use anyhow::{Context, Result};
use task::ActionScaler;
use world::{EpisodeSeed, LayoutSeed, Scenario, World};

use super::{HORIZON, Loaded, ScenarioArg, TEAM, in_range, print_stdout};
use crate::baselines::RandomWalk;
use crate::baselines::random_walk::{self, run_random_walk};
use crate::config::Config;
use crate::episode::figure;
use crate::render::draw;

/// `lab render` flags.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RenderArgs {
    /// Run seed: detector noise and the random walk's stream (default: the config's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// The layout: train:K or test:K (the two sets never share a layout).
    #[arg(long, default_value = "test:0")]
    layout: LayoutSeed,
    /// Layout generator (default: the config's world.layout.scenario).
    #[arg(long, value_enum)]
    scenario: Option<ScenarioArg>,
    /// Number of UAVs, 1..=200.
    #[arg(long, default_value_t = 6, value_parser = in_range(TEAM))]
    agents: usize,
    /// Decision steps of the episode (default: the config's task.episode.horizon_steps).
    #[arg(long, value_parser = in_range(HORIZON))]
    steps: Option<u32>,
    /// The PNG to write.
    #[arg(long, default_value = "render.png")]
    out: PathBuf,
}

impl RenderArgs {
    /// Renders the episode and prints its one-line summary.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let summary = render_random_walk(&loaded.config, &self)?;
        print_stdout(&format!("{summary}\n"))
    }
}

/// The one-line result of `lab render`.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSummary {
    /// The request.
    request: RenderArgs,
    /// The run seed used.
    seed: u64,
    /// The scenario that ran.
    scenario: Scenario,
    /// Steps flown.
    steps: u32,
    /// Cells of the area.
    area_cells: usize,
    /// Team explored cells at the end.
    cells_explored: u32,
    /// Victims in the layout.
    victims: usize,
    /// Victims the team found.
    victims_found: u32,
    /// UAV-UAV collisions (pairs).
    collisions_uav: u64,
    /// UAV-obstacle collisions.
    collisions_obstacle: u64,
}

fn scenario_name(s: Scenario) -> &'static str {
    match s {
        Scenario::Random => "random",
        Scenario::ShadowZones => "shadow_zones",
    }
}

impl fmt::Display for RenderSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.request;
        write!(
            f,
            "{}: random walk, {} UAVs, {} steps, layout {} ({}), seed {}: explored {}/{} cells, \
             victims found {}/{}, collisions {} ({} UAV-UAV, {} obstacle)",
            r.out.display(),
            r.agents,
            self.steps,
            r.layout,
            scenario_name(self.scenario),
            self.seed,
            self.cells_explored,
            self.area_cells,
            self.victims_found,
            self.victims,
            self.collisions_uav + self.collisions_obstacle,
            self.collisions_uav,
            self.collisions_obstacle,
        )
    }
}

/// One episode of the kinematic world with the random walk, drawn to `request.out`.
fn render_random_walk(config: &Config, request: &RenderArgs) -> Result<RenderSummary> {
    let mut task = config.task;
    if let Some(steps) = request.steps {
        task.episode.horizon_steps = steps;
    }
    let mut world_config = config.world;
    if let Some(s) = request.scenario {
        world_config.layout.scenario = s.into();
    }
    let seed = request.seed.unwrap_or(config.seed);
    let mut world = World::new(
        &world_config,
        &task,
        request.agents,
        EpisodeSeed::new(request.layout, seed),
    )
    .with_context(|| format!("building the world of layout {}", request.layout))?;
    let scaler = ActionScaler::with_moves(&task, task::Moves::Velocity);
    let mut walk = RandomWalk::new(request.agents);
    let mut rng = random_walk::rng(seed);
    let recording = run_random_walk(&mut world, &scaler, &mut walk, &mut rng)?;
    let m = &recording.metrics;
    let summary = RenderSummary {
        request: request.clone(),
        seed,
        scenario: world_config.layout.scenario,
        steps: m.steps,
        area_cells: world.spec().cell_count(),
        cells_explored: m.cells_explored,
        victims: world.victims().len(),
        victims_found: m.victims_found,
        collisions_uav: m.collisions_uav,
        collisions_obstacle: m.collisions_obstacle,
    };
    // Short enough for the figure's width; the counts are in the printed summary and the
    // victims in the figure's legend.
    let title = format!(
        "Random walk, {} UAVs, {} steps, layout {} ({}), seed {seed}",
        request.agents,
        summary.steps,
        request.layout,
        scenario_name(summary.scenario),
    );
    draw(&request.out, &figure(&world, &recording, title))?;
    Ok(summary)
}
