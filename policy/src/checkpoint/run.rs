//! The names and metadata of a *run* checkpoint: what `lab train` writes and what `lab eval`,
//! `onboard` and `groundstation` load. One place, so every process agrees on them.
//!
//! Networks of UAV `i` are `agents.{i}.{role}` with the roles of [`AgentNet`] ([`AgentNames`]
//! builds one UAV's names once, for the learners' `checkpoint_entries`); the CP's
//! high-level policy is [`HIGH_LEVEL`]. A *deployment export* ([`save_hmaac_export`]: what a
//! deployed team flies and fine-tunes, without optimiser state or twin critics) of a run whose UAVs
//! share one network holds it once, as `agents.shared.{role}`; [`agent_net_in`] finds a UAV's
//! network in either kind of file.
//!
//! | learner | roles saved (each with its Adam state unless marked) |
//! |---|---|
//! | HMAAC [`crate::UavLearner`], MAAC [`crate::MaacLearner`] | `actor`, `critic`, `target_actor` (no Adam), `target_critic` (no Adam) |
//! | REINFORCE [`crate::ReinforceLearner`] | `actor` (the Gaussian mean, an [`crate::Actor`] without coordination input), `log_std` (a [`crate::LogStd`], one tensor `log_std`), `critic` (the value baseline `V(o)`, an [`crate::Mlp`]) | The [`CheckpointMeta::config_hash`] of a run is
//! [`config_hash`] over the network settings, the observation width and the algorithm's input
//! sizes, so a checkpoint trained with other sizes is refused at load with a clear error.

use std::path::{Path, PathBuf};

use super::{CheckpointError, CheckpointMeta, Manifest, SaveEntry};
use crate::config::NetConfig;
use crate::learner::{CpLearner, UavLearner};
use crate::network::Network;

/// The network name of the CP's high-level policy `mu_h`.
pub const HIGH_LEVEL: &str = "high_level";

/// The manifest file name `lab train` writes inside its output directory.
pub const RUN_MANIFEST: &str = "checkpoint.json";

/// The manifest of `path`: a run directory holding [`RUN_MANIFEST`], or the manifest itself.
pub fn manifest_path(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join(RUN_MANIFEST)
    } else {
        path.to_path_buf()
    }
}

/// A run checkpoint opened by a process that flies part of it (an onboard its UAV's networks,
/// the groundstation its `mu_h`): the one reader of the manifest with the checks every such
/// process makes before it loads, so that they agree on them and on their messages.
#[derive(Debug, Clone)]
pub struct OpenedRun {
    /// The manifest file read.
    pub path: PathBuf,
    /// Its contents.
    pub manifest: Manifest,
}

impl OpenedRun {
    /// Reads the manifest of `path` (a run directory or the manifest, [`manifest_path`]) and
    /// checks that `algorithm` wrote it on observation layout `layout_version`.
    pub fn open(
        path: &Path,
        algorithm: &str,
        layout_version: u32,
    ) -> Result<Self, CheckpointError> {
        let path = manifest_path(path);
        let manifest = super::read_manifest(&path)?;
        if manifest.algorithm != algorithm {
            return Err(CheckpointError::Mismatch {
                path,
                field: "algorithm",
                expected: algorithm.to_owned(),
                found: manifest.algorithm,
            });
        }
        if manifest.obs_layout_version != layout_version {
            return Err(CheckpointError::LayoutVersion {
                path,
                expected: layout_version,
                found: manifest.obs_layout_version,
            });
        }
        Ok(Self { path, manifest })
    }

    /// UAVs the run trained.
    pub fn agents(&self) -> u32 {
        self.manifest.agents
    }

    /// Whether the checkpoint holds a network `name`.
    pub fn has(&self, name: &str) -> bool {
        self.manifest.network(name).is_some()
    }

    /// Whether `name` is stored with its optimiser state.
    pub fn has_optimizer(&self, name: &str) -> bool {
        self.manifest
            .network(name)
            .is_some_and(|n| n.optimizer.is_some())
    }

    /// Checks that the stored network `name` has exactly `network`'s tensors and shapes (the
    /// first difference is the error: a tensor missing on either side counts as `absent`).
    pub fn check_network(&self, name: &str, network: &dyn Network) -> Result<(), CheckpointError> {
        super::check_network(&self.path, &self.manifest, name, network).map(|_| ())
    }

    /// Checks the run's config hash against `expected`'s (the settings that shape the
    /// networks, [`config_hash`]).
    pub fn check_config_hash(&self, expected: &CheckpointMeta) -> Result<(), CheckpointError> {
        if self.manifest.config_hash == expected.config_hash {
            return Ok(());
        }
        Err(CheckpointError::Mismatch {
            path: self.path.clone(),
            field: "config_hash",
            expected: expected.config_hash.clone(),
            found: self.manifest.config_hash.clone(),
        })
    }
}

/// One UAV's networks in a run checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AgentNet {
    /// The actor (HMAAC `mu_i(o, a_c)`, MAAC `mu_i(o)`, REINFORCE's Gaussian mean).
    Actor,
    /// The critic `Q_i` (REINFORCE: the value baseline).
    Critic,
    /// The target actor (DDPG learners only).
    TargetActor,
    /// The target critic (DDPG learners only).
    TargetCritic,
    /// REINFORCE's per-dimension log standard deviations ([`crate::LogStd`]).
    LogStd,
    /// The second critic of a run trained with `twin_critics` (HMAAC training only: deployed
    /// processes never ask for it).
    TwinCritic,
    /// The second critic's target.
    TargetTwinCritic,
}

impl AgentNet {
    /// The roles of the DDPG learners (HMAAC, MAAC), in the order checkpoints store them.
    pub const ALL: [AgentNet; 4] = [
        AgentNet::Actor,
        AgentNet::Critic,
        AgentNet::TargetActor,
        AgentNet::TargetCritic,
    ];

    /// The roles of the REINFORCE learner, in the order checkpoints store them.
    pub const REINFORCE: [AgentNet; 3] = [AgentNet::Actor, AgentNet::LogStd, AgentNet::Critic];

    /// The extra roles of a learner with twin critics, after [`Self::ALL`].
    pub const TWIN: [AgentNet; 2] = [AgentNet::TwinCritic, AgentNet::TargetTwinCritic];

    /// Every role there is.
    const EVERY: [AgentNet; 7] = [
        AgentNet::Actor,
        AgentNet::Critic,
        AgentNet::TargetActor,
        AgentNet::TargetCritic,
        AgentNet::LogStd,
        AgentNet::TwinCritic,
        AgentNet::TargetTwinCritic,
    ];

    /// Position in [`Self::EVERY`].
    fn index(self) -> usize {
        match self {
            AgentNet::Actor => 0,
            AgentNet::Critic => 1,
            AgentNet::TargetActor => 2,
            AgentNet::TargetCritic => 3,
            AgentNet::LogStd => 4,
            AgentNet::TwinCritic => 5,
            AgentNet::TargetTwinCritic => 6,
        }
    }

    /// The role's name inside `agents.{i}.`.
    pub fn as_str(self) -> &'static str {
        match self {
            AgentNet::Actor => "actor",
            AgentNet::Critic => "critic",
            AgentNet::TargetActor => "target_actor",
            AgentNet::TargetCritic => "target_critic",
            AgentNet::LogStd => "log_std",
            AgentNet::TwinCritic => "twin_critic",
            AgentNet::TargetTwinCritic => "target_twin_critic",
        }
    }
}

/// `agents.{uav}.{role}`.
pub fn agent_net_name(uav: usize, role: AgentNet) -> String {
    format!("agents.{uav}.{}", role.as_str())
}

/// The UAV slot of the networks a deployment export holds once for every UAV.
pub const SHARED_UAV: &str = "shared";

/// `agents.shared.{role}`: a network every UAV of a deployment export flies.
pub fn shared_agent_net_name(role: AgentNet) -> String {
    format!("agents.{SHARED_UAV}.{}", role.as_str())
}

/// The network of `manifest` that holds UAV `uav`'s `role`: its own `agents.{uav}.{role}`, else
/// the `agents.shared.{role}` of an export whose UAVs share one network (a UAV index beyond
/// the manifest's `agents` has neither). `None` when the file holds neither.
pub fn agent_net_in(manifest: &Manifest, uav: usize, role: AgentNet) -> Option<String> {
    if uav >= manifest.agents as usize {
        return None;
    }
    [agent_net_name(uav, role), shared_agent_net_name(role)]
        .into_iter()
        .find(|name| manifest.network(name).is_some())
}

/// Every network name of one UAV, built once so checkpoint entries can borrow them.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct AgentNames {
    uav: usize,
    names: [String; 7],
}

impl AgentNames {
    /// The names `agents.{uav}.{role}` of every role.
    pub fn new(uav: usize) -> Self {
        Self {
            uav,
            names: AgentNet::EVERY.map(|r| agent_net_name(uav, r)),
        }
    }

    /// The UAV index.
    pub fn uav(&self) -> usize {
        self.uav
    }

    /// `agents.{uav}.{role}`.
    pub fn get(&self, role: AgentNet) -> &str {
        &self.names[role.index()]
    }
}

/// FNV-1a 64 over the network settings, the observation width and `extra` (the algorithm's own
/// input sizes, e.g. `"maac"`), as 16 hex digits. Settings that only steer how a run trains
/// ([`NetConfig::TRAINING_ONLY`]) or how a frozen discrete head picks its move
/// (`discrete_sample`) are left out of the hashed text altogether, so a checkpoint trained with
/// any of them loads wherever the networks' shapes and meaning agree, and adding a new
/// training-only key does not change the hash of existing checkpoints. `coord_context` and
/// `share_team_map` are hashed only away from their defaults, for the same reason.
pub fn config_hash(net: &NetConfig, obs_dim: usize, extra: &str) -> String {
    let mut net = net.clone();
    if let crate::config::ActorHead::Gumbel { sample, .. } = &mut net.actor_head {
        *sample = false;
    }
    let mut text = without_fields(&format!("{net:?}"), &NetConfig::TRAINING_ONLY);
    // how a frozen head samples, like `sample` above: not part of what was trained
    text = without_fields(&text, &["discrete_sample_temperature"]);
    // keys that came after checkpoints without them: at their defaults they are not hashed,
    // so those checkpoints still load
    if net.coord_context == crate::config::CoordContext::None {
        text = without_fields(&text, &["coord_context"]);
    }
    if !net.share_team_map {
        text = without_fields(&text, &["share_team_map"]);
    }
    let text = format!("{text}/obs={obs_dim}/{extra}");
    format!("{:016x}", super::manifest::fnv1a64(text.as_bytes()))
}

/// `debug` (a struct's `{:?}` text) without the top-level `name: value, ` entries of `names`
/// (scalar values: they hold no comma).
fn without_fields(debug: &str, names: &[&str]) -> String {
    let mut out = debug.to_owned();
    for name in names {
        let key = format!(", {name}: ");
        if let Some(start) = out.find(&key) {
            let rest = &out[start + key.len()..];
            let len = rest.find([',', '}']).unwrap_or(rest.len());
            out.replace_range(start..start + key.len() + len, "");
        }
    }
    out
}

/// The metadata of a run checkpoint of `algorithm` for `agents` UAVs whose observations have
/// layout version `obs_layout_version` (`task::observation::LAYOUT_VERSION`) and width `obs_dim`.
pub fn run_meta(
    algorithm: &str,
    net: &NetConfig,
    obs_layout_version: u32,
    obs_dim: usize,
    agents: usize,
    extra: &str,
) -> CheckpointMeta {
    CheckpointMeta {
        algorithm: algorithm.to_owned(),
        agents: u32::try_from(agents).unwrap_or(u32::MAX),
        obs_layout_version,
        config_hash: config_hash(net, obs_dim, extra),
    }
}

/// Saves an HMAAC run checkpoint atomically at `path` (a manifest such as `DIR/checkpoint.json`):
/// every UAV's networks with their Adam state under `agents.{i}.*` (in `uavs` order) and the
/// CP's `mu_h` with its Adam under [`HIGH_LEVEL`]. What `lab train --algo hmaac` writes, and what
/// the tests that need a checkpoint write.
pub fn save_hmaac(
    path: &Path,
    meta: &CheckpointMeta,
    uavs: &[&UavLearner],
    cp: &CpLearner,
) -> Result<(), CheckpointError> {
    save_hmaac_inner(path, meta, uavs, cp, None)
}

/// [`save_hmaac`], recording the `episodes` trained in the manifest ([`super::save_after`]).
pub fn save_hmaac_after(
    path: &Path,
    meta: &CheckpointMeta,
    uavs: &[&UavLearner],
    cp: &CpLearner,
    episodes: u64,
) -> Result<(), CheckpointError> {
    save_hmaac_inner(path, meta, uavs, cp, Some(episodes))
}

fn save_hmaac_inner(
    path: &Path,
    meta: &CheckpointMeta,
    uavs: &[&UavLearner],
    cp: &CpLearner,
    episodes: Option<u64>,
) -> Result<(), CheckpointError> {
    let names: Vec<AgentNames> = (0..uavs.len()).map(AgentNames::new).collect();
    let mut entries: Vec<SaveEntry<'_>> = uavs
        .iter()
        .zip(&names)
        .flat_map(|(l, n)| l.checkpoint_entries(n))
        .collect();
    entries.push(SaveEntry {
        name: HIGH_LEVEL,
        network: cp.policy(),
        optimizer: Some(cp.adam()),
    });
    match episodes {
        Some(n) => super::save_after(path, meta, &entries, n),
        None => super::save(path, meta, &entries),
    }
}

/// How a deployment export stored the UAVs' networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ExportedUavs {
    /// Every UAV's networks had the same parameters, to the bit: stored once, `agents.shared.*`.
    Shared,
    /// Stored per UAV, `agents.{i}.*`.
    PerUav,
}

/// One UAV's networks for [`save_hmaac_export`], in [`AgentNet::ALL`] order: actor, critic,
/// target actor, target critic.
pub type UavNets<'a> = [&'a dyn Network; 4];

/// Saves a deployment export of an HMAAC run atomically at `path`: every UAV's actor, critic and
/// targets (what an onboard flies and fine-tunes) and the CP's `mu_h`, without optimiser state
/// or twin critics (a deployed UAV that fine-tunes starts Adam afresh). UAVs whose networks are
/// all the same to the bit (a run trained with `share_uav_networks`) are stored once, as
/// `agents.shared.*`. `meta` is the run's: an export loads wherever the run checkpoint does.
pub fn save_hmaac_export(
    path: &Path,
    meta: &CheckpointMeta,
    uavs: &[UavNets<'_>],
    high: &dyn Network,
) -> Result<ExportedUavs, CheckpointError> {
    let same = |a: &dyn Network, b: &dyn Network| {
        a.layout() == b.layout()
            && a.params()
                .iter()
                .zip(b.params())
                .all(|(p, q)| p.to_bits() == q.to_bits())
    };
    let kind = match uavs.split_first() {
        Some((first, rest))
            if rest
                .iter()
                .all(|u| u.iter().zip(first).all(|(a, b)| same(*a, *b))) =>
        {
            ExportedUavs::Shared
        }
        _ => ExportedUavs::PerUav,
    };
    let stored = match kind {
        ExportedUavs::Shared => &uavs[..1],
        ExportedUavs::PerUav => uavs,
    };
    let names: Vec<[String; 4]> = (0..stored.len())
        .map(|i| {
            AgentNet::ALL.map(|role| match kind {
                ExportedUavs::Shared => shared_agent_net_name(role),
                ExportedUavs::PerUav => agent_net_name(i, role),
            })
        })
        .collect();
    let mut entries: Vec<SaveEntry<'_>> = names
        .iter()
        .zip(stored)
        .flat_map(|(names, nets)| {
            names.iter().zip(nets).map(|(name, network)| SaveEntry {
                name,
                network: *network,
                optimizer: None,
            })
        })
        .collect();
    entries.push(SaveEntry {
        name: HIGH_LEVEL,
        network: high,
        optimizer: None,
    });
    super::save(path, meta, &entries)?;
    Ok(kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_stable() {
        assert_eq!(agent_net_name(3, AgentNet::Actor), "agents.3.actor");
        assert_eq!(
            agent_net_name(0, AgentNet::TargetCritic),
            "agents.0.target_critic"
        );
        assert_eq!(HIGH_LEVEL, "high_level");
        let names = AgentNames::new(2);
        assert_eq!(names.uav(), 2);
        for role in AgentNet::EVERY {
            assert_eq!(names.get(role), agent_net_name(2, role));
        }
        assert_eq!(names.get(AgentNet::LogStd), "agents.2.log_std");
    }

    #[test]
    fn a_uav_finds_its_own_network_before_the_shared_one_and_none_beyond_the_team() {
        let net = |name: &str| super::super::ManifestNetwork {
            name: name.to_owned(),
            tensors: Vec::new(),
            optimizer: None,
        };
        let mut m = Manifest {
            format: super::super::FORMAT.to_owned(),
            format_version: super::super::FORMAT_VERSION,
            algorithm: "hmaac".to_owned(),
            agents: 3,
            obs_layout_version: 2,
            config_hash: "0".repeat(16),
            weights_file: "w.safetensors".to_owned(),
            weights_bytes: 0,
            weights_fnv1a64: "0".repeat(16),
            networks: vec![net("agents.shared.actor"), net("agents.1.actor")],
            episodes: None,
        };
        assert_eq!(
            agent_net_in(&m, 0, AgentNet::Actor).as_deref(),
            Some("agents.shared.actor")
        );
        assert_eq!(
            agent_net_in(&m, 1, AgentNet::Actor).as_deref(),
            Some("agents.1.actor")
        );
        assert_eq!(agent_net_in(&m, 3, AgentNet::Actor), None, "UAV 3 of 3");
        assert_eq!(agent_net_in(&m, 0, AgentNet::Critic), None);
        m.networks.clear();
        assert_eq!(agent_net_in(&m, 0, AgentNet::Actor), None);
        assert_eq!(
            shared_agent_net_name(AgentNet::TargetCritic),
            "agents.shared.target_critic"
        );
    }

    #[test]
    fn the_hash_changes_with_any_size() {
        let net = NetConfig::default();
        let base = config_hash(&net, 151, "");
        assert_eq!(base, config_hash(&net, 151, ""));
        assert_ne!(base, config_hash(&net, 152, ""));
        assert_ne!(base, config_hash(&net, 151, "maac"));
        let mut other = net.clone();
        other.coord_dim += 1;
        assert_ne!(base, config_hash(&other, 151, ""));
    }
    const PINNED_DEFAULT_HASH: &str = "77c3ad7cdf37f7bb";

    #[test]
    fn keys_added_later_are_hashed_only_away_from_their_defaults() {
        // pinned: the hash of checkpoints written before coord_context and share_team_map
        let net = NetConfig::default();
        assert_eq!(config_hash(&net, 155, ""), PINNED_DEFAULT_HASH);
        let k16 = NetConfig {
            coord_dim: 16,
            ..net.clone()
        };
        let team = NetConfig {
            coord_context: crate::config::CoordContext::TeamMap,
            ..k16.clone()
        };
        let shared = NetConfig {
            share_team_map: true,
            ..k16.clone()
        };
        let base = config_hash(&k16, 155, "");
        assert_ne!(base, config_hash(&team, 155, ""));
        assert_ne!(base, config_hash(&shared, 155, ""));
        assert_ne!(config_hash(&team, 155, ""), config_hash(&shared, 155, ""));
    }

    #[test]
    fn training_only_settings_leave_the_hash_alone() {
        let net = NetConfig::default();
        let base = config_hash(&net, 151, "");
        let trained = NetConfig {
            share_uav_networks: true,
            updates_per_step: 0.5,
            n_step: 3,
            lr_decay_final: 0.1,
            shaping_unexplored: 1.0,
            entropy_bonus: 0.01,
            ..net.clone()
        };
        assert_eq!(base, config_hash(&trained, 151, ""));
        // a key that shapes learning outside the list still counts
        let other = NetConfig {
            gamma: 0.9,
            ..net.clone()
        };
        assert_ne!(base, config_hash(&other, 151, ""));
        let head = |sample| NetConfig {
            actor_head: crate::config::ActorHead::Gumbel {
                actions: 8,
                hold: false,
                sample,
                softmax: crate::gumbel::GumbelSoftmax {
                    temperature: 1.0,
                    hard: true,
                },
            },
            ..net.clone()
        };
        assert_ne!(base, config_hash(&head(false), 151, ""));
        assert_eq!(
            config_hash(&head(false), 151, ""),
            config_hash(&head(true), 151, "")
        );
    }

    #[test]
    fn the_hashed_text_holds_no_training_only_key() {
        let text = without_fields(
            &format!("{:?}", NetConfig::default()),
            &NetConfig::TRAINING_ONLY,
        );
        for name in NetConfig::TRAINING_ONLY {
            assert!(
                format!("{:?}", NetConfig::default()).contains(&format!(", {name}: ")),
                "{name} is not a NetConfig field"
            );
            assert!(!text.contains(name), "{name} left in {text}");
        }
        // the neighbours survive intact
        assert!(text.contains("policy_delay: 1, "), "{text}");
        assert!(text.contains("reinforce_log_std_init: "), "{text}");
    }
}
