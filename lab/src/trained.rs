//! Trained policies flown frozen, as [`TeamPolicy`]s for `lab eval` and the experiments.
//!
//! - [`HmaacTeam`]: every UAV sends its observation up the lossy [`Radio`] each step; the CP
//!   keeps the latest observation of each UAV (stale for silent ones, zeros before the first of
//!   the episode) and computes `a_c = mu_h(o_1..o_N)`; each UAV acts with `mu_i(o_i, a_c)` on
//!   the newest `a_c` it received (zeros before the first of the episode). The rules are the
//!   step protocol's ([`policy::step_protocol`]), as in the deployed onboard and groundstation;
//!   no learning and no exploration noise.
//!
//! [`load`] reads a `lab train` output directory and builds the right one for its algorithm.

use std::path::Path;

use anyhow::{Context, Result, bail};
use msg::link::LinkConfig;
use policy::step_protocol::{Newest, ObservationTable, Offer};
use policy::{FrozenActor, HighLevelPolicy, HighLevelTape};
use task::ObservationBuilder;
use task::action::ACTION_DIM;
use world::World;

use crate::config::Config;
use crate::eval::TeamPolicy;
use crate::radio::{HmaacTraffic, Radio, UplinkCounts};

/// HMAAC flown frozen over the lossy link.
#[derive(Debug)]
pub struct HmaacTeam {
    actors: Vec<FrozenActor>,
    high: HighLevelPolicy,
    tape: HighLevelTape,
    /// The CP's team map (`coord_context = "team_map"`): the tail of every `a_c`.
    team: Option<task::team_context::CpTeamMap>,
    /// The UAVs' known maps (`share_team_map`).
    known: Option<crate::known::KnownMaps>,
    builder: ObservationBuilder,
    radio: Radio<HmaacTraffic>,
    obs: Vec<Vec<f32>>,
    /// The CP's latest observation of every UAV.
    cp_obs: ObservationTable<Vec<f32>>,
    /// Its input to `mu_h`: every UAV's row (zeros for one not heard in this episode).
    cp_input: Vec<f32>,
    /// Every UAV's newest `a_c`.
    held: Vec<Newest<Vec<f32>>>,
    /// `a_c` before the first of the episode.
    zeros: Vec<f32>,
    episode: u64,
    global_step: u64,
    coord_dim: usize,
    head: policy::ActorHead,
    /// The temperature a sampling head draws its moves at (`discrete_sample_temperature`).
    temperature: f32,
    /// The seeded draws of a sampling discrete head.
    rng: rand_chacha::ChaCha8Rng,
}

impl HmaacTeam {
    /// A team of the given actors (UAV order) and high-level policy over a radio with `link`.
    pub fn new(
        config: &Config,
        actors: Vec<FrozenActor>,
        high: HighLevelPolicy,
        link: &LinkConfig,
        seed: u64,
        shadow: bool,
    ) -> Self {
        let n = actors.len();
        let builder = ObservationBuilder::new(&config.task);
        let obs_dim = builder.layout().len();
        let coord_dim = config.net.coord_dim;
        Self {
            actors,
            high,
            tape: HighLevelTape::default(),
            team: config.team_map(n),
            known: config
                .net
                .share_team_map
                .then(|| crate::known::KnownMaps::new(&config.task.area, n)),
            builder,
            radio: Radio::new(link, seed, n, config.task.episode.decision_period, shadow),
            obs: vec![vec![0.0; obs_dim]; n],
            cp_obs: ObservationTable::new(n),
            cp_input: vec![0.0; n * obs_dim],
            held: (0..n).map(|_| Newest::new()).collect(),
            zeros: vec![0.0; coord_dim],
            episode: 0,
            global_step: 0,
            coord_dim,
            head: config.net.actor_head,
            temperature: config.net.discrete_sample_temperature,
            rng: frozen_head_rng(seed),
        }
    }
}

impl TeamPolicy for HmaacTeam {
    fn moves(&self, task: &task::TaskConfig) -> task::Moves {
        task.action.moves
    }

    fn name(&self) -> String {
        "hmaac".to_owned()
    }

    fn agents(&self) -> usize {
        self.actors.len()
    }

    fn begin_episode(&mut self, episode: u64, _world: &World) {
        self.episode = episode;
        self.cp_obs.clear();
        if let Some(team) = &mut self.team {
            team.context_mut().reset();
        }
        if let Some(known) = &mut self.known {
            known.reset();
        }
        self.held.iter_mut().for_each(Newest::clear);
    }

    fn act(&mut self, world: &World, actions: &mut [[f32; ACTION_DIM]]) {
        let n = self.actors.len();
        let step = self.global_step;
        let episode = self.episode;
        let t = world.steps();
        let key = (episode, t);
        match &mut self.known {
            Some(known) => known.write_observations(world, &self.builder, &mut self.obs),
            None => crate::train::write_observations(world, &self.builder, &mut self.obs),
        }
        self.radio.update_shadow(world);
        for i in 0..n {
            let obs = self.obs[i].clone();
            self.radio.send_up(
                step,
                i,
                HmaacTraffic::Up {
                    key,
                    obs,
                    grad: None,
                },
            );
        }
        let obs_dim = self.obs[0].len();
        let (cp_obs, team) = (&mut self.cp_obs, &mut self.team);
        self.radio.cp_receive(step, |i, m| {
            if let HmaacTraffic::Up { key, obs, .. } = m
                && cp_obs.offer(i, key, obs).is_some_and(Offer::taken)
                && let (Some(team), Some(o)) = (team.as_mut(), cp_obs.in_episode(i, episode))
            {
                team.context_mut().observe(i, o);
            }
        });
        for (i, row) in self.cp_input.chunks_exact_mut(obs_dim).enumerate() {
            match self.cp_obs.in_episode(i, episode) {
                Some(o) => row.copy_from_slice(o),
                None => row.fill(0.0),
            }
        }
        let coords = self
            .high
            .forward(&self.cp_input, 1, n, &mut self.tape)
            .to_vec();
        let k = self.coord_dim;
        let map = self
            .team
            .as_ref()
            .and_then(|team| team.shared_blocks((t, episode as u32)))
            .map(std::sync::Arc::new);
        for i in 0..n {
            let mut coord = coords[i * k..(i + 1) * k].to_vec();
            if let Some(team) = &self.team {
                team.complete(i, &mut coord);
            }
            self.radio.send_down(
                step,
                i,
                HmaacTraffic::Down {
                    key,
                    coord,
                    map: map.clone(),
                },
            );
        }
        let (held, known) = (&mut self.held, &mut self.known);
        self.radio.uav_receive(step, |i, m| {
            if let HmaacTraffic::Down { key, coord, map } = m {
                if key.0 == episode
                    && let (Some(known), Some(map)) = (known.as_mut(), map)
                {
                    known.receive(i, &map);
                }
                held[i].offer(key, coord);
            }
        });
        for (i, out) in actions.iter_mut().enumerate().take(n) {
            let coord = self.held[i].in_episode_or(episode, &self.zeros);
            let a = self.actors[i].act(&self.obs[i], coord);
            *out = self.head.frozen_action(a, self.temperature, &mut self.rng);
        }
        self.global_step += 1;
    }

    fn uplink(&self) -> Option<UplinkCounts> {
        Some(self.radio.uplink())
    }
}

/// The stream a sampling discrete head draws its moves from in a frozen team of run `seed`.
fn frozen_head_rng(seed: u64) -> rand_chacha::ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(msg::link::splitmix64(seed ^ 0xd15c))
}

/// Actors flown alone, each on its own observation (MAAC and REINFORCE at test time: MAAC's
/// action exchange only feeds its critics, REINFORCE never talks).
///
/// Each flies its policy as it was trained to act, as HMAAC's sampling head does: a discrete
/// head samples its move (`discrete_sample`: MAAC's, and REINFORCE's categorical policy), and
/// REINFORCE's Gaussian policy draws `a = mu(o) + sigma z` ([`Self::with_gaussian`]) rather than
/// flying the mean, whose deterministic action pushed the UAVs into walls (35 cells explored
/// against 240 collisions).
#[derive(Debug)]
pub struct ActorTeam {
    name: String,
    actors: Vec<FrozenActor>,
    /// The actors' head (tanh, or the discrete moves).
    head: policy::ActorHead,
    /// The temperature a sampling head draws its moves at (`discrete_sample_temperature`).
    temperature: f32,
    /// Per UAV the standard deviations of a Gaussian policy's action (REINFORCE), else none.
    sigma: Option<Vec<Vec<f32>>>,
    /// The seeded draws of a sampling discrete head (and of a Gaussian policy).
    rng: rand_chacha::ChaCha8Rng,
    builder: ObservationBuilder,
    obs: Vec<f32>,
}

impl ActorTeam {
    /// A team called `name` of `actors` (UAV order) with output `head`; `seed` seeds a
    /// sampling discrete head's draws.
    pub fn new(
        config: &Config,
        name: &str,
        actors: Vec<FrozenActor>,
        head: policy::ActorHead,
        seed: u64,
    ) -> Self {
        let builder = ObservationBuilder::new(&config.task);
        let obs = vec![0.0; builder.layout().len()];
        Self {
            name: name.to_owned(),
            actors,
            head,
            temperature: config.net.discrete_sample_temperature,
            sigma: None,
            rng: frozen_head_rng(seed),
            builder,
            obs,
        }
    }

    /// The team drawing each UAV's action from a Gaussian of standard deviations `sigma[i]`
    /// around its actor's output (REINFORCE's policy).
    pub fn with_gaussian(mut self, sigma: Vec<Vec<f32>>) -> Self {
        self.sigma = Some(sigma);
        self
    }
}

impl TeamPolicy for ActorTeam {
    fn moves(&self, task: &task::TaskConfig) -> task::Moves {
        task.action.moves
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn agents(&self) -> usize {
        self.actors.len()
    }

    fn begin_episode(&mut self, _episode: u64, _world: &World) {}

    fn act(&mut self, world: &World, actions: &mut [[f32; ACTION_DIM]]) {
        for (i, out) in actions.iter_mut().enumerate().take(self.actors.len()) {
            let input = world.observation_input(i).expect("vehicle index in range");
            self.builder
                .write(&input, &mut self.obs)
                .expect("buffer sized to the layout");
            let a = self.actors[i].act(&self.obs, &[]);
            *out = self.head.frozen_action(a, self.temperature, &mut self.rng);
            if let Some(sigma) = self.sigma.as_ref().and_then(|s| s.get(i)) {
                for (x, s) in out.iter_mut().zip(sigma) {
                    *x = (f64::from(*x)
                        + f64::from(*s) * policy::random::standard_normal(&mut self.rng))
                        as f32;
                }
            }
            out.iter_mut().for_each(|x| *x = x.clamp(-1.0, 1.0));
        }
    }
}

/// Whether every UAV holds the same values (the copies a shared learner saves, one per UAV).
pub(crate) fn all_equal<T: PartialEq>(per_uav: &[T]) -> bool {
    per_uav.windows(2).all(|w| w[0] == w[1])
}

/// The actors (`agents.{i}.actor`, no coordination input) of a MAAC or REINFORCE checkpoint.
pub fn load_plain_actors(
    path: &Path,
    config: &Config,
    algo: crate::train::Algo,
    agents: usize,
) -> Result<Vec<policy::Actor>> {
    let net = &config.net;
    let obs_dim = ObservationBuilder::new(&config.task).layout().len();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    // REINFORCE's Gaussian mean is a tanh actor, its categorical policy a logits one: the
    // actors of the head, as MAAC's
    let mut actors: Vec<policy::Actor> = (0..agents)
        .map(|_| net.build_actor(obs_dim, 0, ACTION_DIM, &mut rng))
        .collect();
    load_agent_nets(
        path,
        config,
        algo,
        policy::checkpoint::run::AgentNet::Actor,
        &mut actors,
    )?;
    Ok(actors)
}

/// Fills `nets[i]` with `agents.{i}.{role}` of the `algo` checkpoint at `path` (no optimiser
/// state), checking the checkpoint against `config`.
fn load_agent_nets<N: policy::Network>(
    path: &Path,
    config: &Config,
    algo: crate::train::Algo,
    role: policy::checkpoint::run::AgentNet,
    nets: &mut [N],
) -> Result<()> {
    let agents = nets.len();
    let names: Vec<String> = (0..agents)
        .map(|i| policy::checkpoint::run::agent_net_name(i, role))
        .collect();
    let mut entries: Vec<policy::LoadEntry<'_>> = nets
        .iter_mut()
        .zip(&names)
        .map(|(net, name)| policy::LoadEntry {
            name,
            network: net as &mut dyn policy::Network,
            optimizer: None,
        })
        .collect();
    policy::checkpoint::load(
        path,
        &crate::train::checkpoint_meta(algo, config, agents),
        &mut entries,
    )
    .with_context(|| format!("loading the checkpoint {}", path.display()))
}

/// The standard deviations (`exp` of the effective `agents.{i}.log_std`) of a REINFORCE
/// checkpoint's Gaussian policies.
pub fn load_gaussian_sigmas(path: &Path, config: &Config, agents: usize) -> Result<Vec<Vec<f32>>> {
    let algo = crate::train::Algo::Reinforce;
    let init = config.net.reinforce_log_std_init;
    let mut stds: Vec<policy::LogStd> = (0..agents)
        .map(|_| policy::LogStd::new(ACTION_DIM, init))
        .collect();
    load_agent_nets(
        path,
        config,
        algo,
        policy::checkpoint::run::AgentNet::LogStd,
        &mut stds,
    )?;
    Ok(stds
        .iter()
        .map(|s| s.effective().map(f32::exp).collect())
        .collect())
}

/// The team a `lab train` output directory (or its manifest) holds, flown over `link`.
pub fn load(
    path: &Path,
    config: &Config,
    link: &LinkConfig,
    seed: u64,
    shadow: bool,
) -> Result<Box<dyn TeamPolicy>> {
    load_team(path, config, link, seed, shadow, None)
}

/// [`load`] with `team` UAVs instead of the checkpoint's own N (`None`: its N): an error unless
/// the checkpoint serves any N: one actor every UAV shares (a `share_uav_networks` run, whose
/// per-UAV copies are equal, or its `lab export`), and for HMAAC the `set` `mu_h`
/// ([`crate::train::load_policies_for`]). Every UAV of the team flies a copy.
pub fn load_team(
    path: &Path,
    config: &Config,
    link: &LinkConfig,
    seed: u64,
    shadow: bool,
    team: Option<usize>,
) -> Result<Box<dyn TeamPolicy>> {
    let manifest_path = policy::checkpoint::run::manifest_path(path);
    let manifest = policy::checkpoint::read_manifest(&manifest_path)
        .with_context(|| format!("reading the checkpoint {}", manifest_path.display()))?;
    let agents = manifest.agents as usize;
    match manifest.algorithm.as_str() {
        "hmaac" => {
            let (actors, high) = crate::train::load_policies_for(
                &manifest_path,
                config,
                agents,
                team.unwrap_or(agents),
            )?;
            Ok(Box::new(HmaacTeam::new(
                config,
                actors.iter().map(policy::Actor::freeze).collect(),
                high,
                link,
                seed,
                shadow,
            )))
        }
        name @ ("maac" | "reinforce") => {
            let algo = if name == "maac" {
                crate::train::Algo::Maac
            } else {
                crate::train::Algo::Reinforce
            };
            let n = team.unwrap_or(agents);
            let actors = load_plain_actors(&manifest_path, config, algo, agents)?;
            let head = config.net.actor_head;
            let gaussian = algo == crate::train::Algo::Reinforce && head == policy::ActorHead::Tanh;
            let sigmas = if gaussian {
                Some(load_gaussian_sigmas(&manifest_path, config, agents)?)
            } else {
                None
            };
            if n != agents && !(all_equal(&actors) && sigmas.as_deref().is_none_or(all_equal)) {
                bail!(
                    "--agents {n}: {} was trained for {agents} UAVs with one learner each; only a \
                     shared learner's actor (share_uav_networks) flies another team size",
                    manifest_path.display()
                );
            }
            let team = ActorTeam::new(
                config,
                name,
                (0..n).map(|i| actors[i % agents].freeze()).collect(),
                head,
                seed,
            );
            Ok(Box::new(match sigmas {
                Some(s) => team.with_gaussian((0..n).map(|i| s[i % agents].clone()).collect()),
                None => team,
            }))
        }
        other => bail!(
            "{}: algorithm {other:?} cannot be evaluated by this build",
            manifest_path.display()
        ),
    }
}
