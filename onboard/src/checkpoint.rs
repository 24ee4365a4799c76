//! Loading this vehicle's networks from a run checkpoint (what `lab train` writes:
//! `DIR/checkpoint.json` + weights, networks `agents.{i}.actor|critic|target_actor|target_critic`
//! and `high_level`, see [`policy::checkpoint::run`]), or from its deployment export (`lab
//! export`: the same networks without Adam state, stored once as `agents.shared.*` when the
//! UAVs share them; the vehicle then fine-tunes with a fresh Adam,
//! [`CriticState::LoadedWithoutOptimizer`]).
//!
//! The manifest is read first, so a checkpoint of another algorithm, of fewer UAVs than this
//! vehicle's index, of another observation layout, or of other network sizes is refused with
//! an error that says which, before any weights are read. The weights file is then checked
//! (size, checksum, tensor names and shapes) by [`policy::checkpoint::load`]; a truncated or
//! altered file is a [`CheckpointError`]. Nothing here panics on file contents.
//!
//! The network sizes come from the onboard config's `[net]`, the observation width from its
//! `[task]`: they must be what the checkpoint was trained with (the config hash in the
//! manifest covers every `[net]` key and the observation width).

use std::path::{Path, PathBuf};

use msg::ids::VehicleId;
use policy::NetConfig;
use policy::checkpoint::run::{self, AgentNet, OpenedRun};
use policy::checkpoint::{self, CheckpointError};
use policy::learner::UavLearner;
use rand::Rng;
use task::{ObservationBuilder, TaskConfig};

/// The algorithm whose checkpoints the onboard flies.
pub const ALGORITHM: &str = "hmaac";

/// Why a checkpoint cannot be flown by this vehicle.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Missing, unreadable, truncated or corrupt files, another algorithm, observation layout,
    /// network sizes or settings (the run checkpoint reader's checks,
    /// [`policy::checkpoint::run::OpenedRun`]).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// This vehicle has no networks in it.
    #[error(
        "checkpoint {path} holds {agents} UAVs (vehicles 0..{agents}); vehicle {vehicle} is not one of them"
    )]
    Vehicle {
        /// The manifest.
        path: PathBuf,
        /// This vehicle's index.
        vehicle: usize,
        /// UAVs in the checkpoint.
        agents: u32,
    },
}

/// How the critic came out of the checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CriticState {
    /// Not requested, or the checkpoint holds no critic for this vehicle.
    Absent,
    /// Critic and targets loaded, Adam state of actor and critic too (their step counts).
    Loaded {
        /// Adam steps of the critic's optimiser.
        critic_adam_steps: u64,
        /// Adam steps of the actor's optimiser.
        actor_adam_steps: u64,
    },
    /// Critic and targets loaded; the checkpoint holds no optimiser state (fresh Adam).
    LoadedWithoutOptimizer,
}

/// This vehicle's networks from a checkpoint.
#[derive(Debug)]
pub struct VehiclePolicy {
    /// The manifest that was loaded.
    pub manifest_path: PathBuf,
    /// UAVs in the checkpoint.
    pub agents: u32,
    /// The learner: its actor is the checkpoint's; critic, targets and Adam per
    /// [`Self::critic`] (fresh when absent).
    pub learner: UavLearner,
    /// What was loaded besides the actor.
    pub critic: CriticState,
}

pub use policy::checkpoint::run::manifest_path;

/// Loads vehicle `vehicle`'s actor from the run checkpoint at `path` (directory or manifest)
/// into a fresh [`UavLearner`] built from `net` and `task`; with `with_critic`, also its critic,
/// targets and Adam state when the checkpoint holds them. See the module docs for the checks.
pub fn load<R: Rng + ?Sized>(
    path: &Path,
    vehicle: VehicleId,
    net: &NetConfig,
    task: &TaskConfig,
    with_critic: bool,
    rng: &mut R,
) -> Result<VehiclePolicy, LoadError> {
    let layout = u32::from(task::observation::LAYOUT_VERSION);
    let ckpt = OpenedRun::open(path, ALGORITHM, layout)?;
    let i = vehicle.index();
    if i >= ckpt.agents() as usize {
        return Err(LoadError::Vehicle {
            agents: ckpt.agents(),
            path: ckpt.path,
            vehicle: i,
        });
    }
    let obs_dim = ObservationBuilder::new(task).layout().len();
    let mut learner = UavLearner::new(net, obs_dim, task::action::ACTION_DIM, rng);
    // Its own networks in a run checkpoint; the shared ones in a deployment export.
    let names = AgentNet::ALL.map(|r| {
        run::agent_net_in(&ckpt.manifest, i, r).unwrap_or_else(|| run::agent_net_name(i, r))
    });
    ckpt.check_network(&names[0], learner.actor())?;
    let critic = with_critic && names[1..].iter().all(|n| ckpt.has(n));
    if critic {
        ckpt.check_network(&names[1], learner.critic())?;
        ckpt.check_network(&names[2], learner.target_actor())?;
        ckpt.check_network(&names[3], learner.target_critic())?;
    }
    let meta = run::run_meta(ALGORITHM, net, layout, obs_dim, ckpt.agents() as usize, "");
    ckpt.check_config_hash(&meta)?;
    let optimizers = critic && names[..2].iter().all(|n| ckpt.has_optimizer(n));
    let path = ckpt.path;
    let [n0, n1, n2, n3] = [&names[0], &names[1], &names[2], &names[3]].map(String::as_str);
    if critic {
        let mut entries = learner.load_entries([n0, n1, n2, n3], optimizers);
        checkpoint::load(&path, &meta, &mut entries)?;
    } else {
        let [actor, ..] = learner.load_entries([n0, n1, n2, n3], false);
        checkpoint::load(&path, &meta, &mut [actor])?;
    }
    let state = match (critic, optimizers) {
        (false, _) => CriticState::Absent,
        (true, false) => CriticState::LoadedWithoutOptimizer,
        (true, true) => CriticState::Loaded {
            critic_adam_steps: learner.critic_adam().step_count(),
            actor_adam_steps: learner.actor_adam().step_count(),
        },
    };
    Ok(VehiclePolicy {
        manifest_path: path,
        agents: ckpt.manifest.agents,
        learner,
        critic: state,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use settings::Validate;

    fn small_net() -> NetConfig {
        let raw: policy::RawNetConfig = toml::from_str(
            "actor_hidden = [16]\ncritic_state_hidden = [8]\ncritic_action_hidden = [8]\n\
             critic_hidden = [16]\nhigh_level_hidden = [16]\nbatch_size = 4\nreplay_capacity = 64\n",
        )
        .unwrap();
        raw.validate().unwrap()
    }

    /// A run checkpoint of `agents` fresh HMAAC learners (the way `lab train` writes one).
    fn write(dir: &Path, net: &NetConfig, agents: usize, algorithm: &str) -> Vec<UavLearner> {
        let task = TaskConfig::default();
        let obs_dim = ObservationBuilder::new(&task).layout().len();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let learners: Vec<UavLearner> = (0..agents)
            .map(|_| UavLearner::new(net, obs_dim, 3, &mut rng))
            .collect();
        let high = policy::learner::CpLearner::new(net, obs_dim, agents, 8, &mut rng);
        let meta = run::run_meta(
            algorithm,
            net,
            u32::from(task::observation::LAYOUT_VERSION),
            obs_dim,
            agents,
            "",
        );
        std::fs::create_dir_all(dir).unwrap();
        let uavs: Vec<&UavLearner> = learners.iter().collect();
        run::save_hmaac(&dir.join(run::RUN_MANIFEST), &meta, &uavs, &high).unwrap();
        learners
    }

    fn temp(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("hmaac-onboard-ckpt-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn try_load(dir: &Path, vehicle: usize, net: &NetConfig) -> Result<VehiclePolicy, LoadError> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        load(
            dir,
            VehicleId::new(vehicle).unwrap(),
            net,
            &TaskConfig::default(),
            true,
            &mut rng,
        )
    }

    #[test]
    fn loads_this_vehicles_actor_critic_and_targets() {
        let dir = temp("ok");
        let net = small_net();
        let saved = write(&dir, &net, 2, "hmaac");
        let got = try_load(&dir, 1, &net).unwrap();
        assert_eq!(got.agents, 2);
        assert_eq!(got.learner.actor(), saved[1].actor());
        assert_eq!(got.learner.critic(), saved[1].critic());
        assert_eq!(got.learner.target_critic(), saved[1].target_critic());
        assert_ne!(got.learner.actor(), saved[0].actor());
        assert!(matches!(got.critic, CriticState::Loaded { .. }));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_mismatch_is_an_error_that_says_what() {
        let dir = temp("bad");
        let net = small_net();
        write(&dir, &net, 2, "hmaac");
        let err = try_load(&dir, 2, &net).unwrap_err();
        assert!(matches!(err, LoadError::Vehicle { agents: 2, .. }), "{err}");
        assert!(err.to_string().contains("vehicle 2"), "{err}");

        let mut wider = net.clone();
        wider.actor_hidden = vec![32];
        let err = try_load(&dir, 0, &wider).unwrap_err();
        assert!(
            matches!(
                err,
                LoadError::Checkpoint(CheckpointError::ShapeMismatch { .. })
            ),
            "{err}"
        );
        assert!(err.to_string().contains("agents.0.actor"), "{err}");

        let mut other_rate = net.clone();
        other_rate.gamma = 0.5;
        let err = try_load(&dir, 0, &other_rate).unwrap_err();
        assert!(
            matches!(
                err,
                LoadError::Checkpoint(CheckpointError::Mismatch {
                    field: "config_hash",
                    ..
                })
            ),
            "{err}"
        );

        // a truncated weights file
        let manifest = checkpoint::read_manifest(&dir.join(run::RUN_MANIFEST)).unwrap();
        let weights = dir.join(&manifest.weights_file);
        let bytes = std::fs::read(&weights).unwrap();
        std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
        let err = try_load(&dir, 0, &net).unwrap_err();
        assert!(err.to_string().contains("truncated or corrupt"), "{err}");

        // a corrupt manifest
        std::fs::write(dir.join(run::RUN_MANIFEST), b"{\"format\": ").unwrap();
        let err = try_load(&dir, 0, &net).unwrap_err();
        assert!(err.to_string().contains("truncated or corrupt"), "{err}");

        // another algorithm, and no checkpoint at all
        write(&dir, &net, 2, "maac");
        let err = try_load(&dir, 0, &net).unwrap_err();
        assert!(
            matches!(
                err,
                LoadError::Checkpoint(CheckpointError::Mismatch {
                    field: "algorithm",
                    ..
                })
            ),
            "{err}"
        );
        let err = try_load(&dir.join("nothing"), 0, &net).unwrap_err();
        assert!(err.to_string().contains("does not exist"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
