//! `lab export`: a deployment export of an HMAAC run (what a deployed team flies and fine-tunes:
//! every UAV's actor, critic and targets and the CP's `mu_h`, without Adam state or twin critics;
//! one copy of the UAV networks when the run trained one for all), written by
//! [`policy::checkpoint::run::save_hmaac_export`]. A run checkpoint of the default N = 6 team is
//! about 29 MB; its export is 3.3 MB, small enough to ship in the repository (`models/`).
//!
//! The export is checked before it is reported: loaded back, every actor and `mu_h` must equal
//! the run's to the bit.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use policy::Network;
use policy::checkpoint::run::{self, AgentNet, ExportedUavs, UavNets, manifest_path};
use policy::checkpoint::{self, LoadEntry};
use policy::learner::UavLearner;
use rand::SeedableRng;
use task::ObservationBuilder;
use task::action::ACTION_DIM;

use crate::config::Config;
use crate::train::{Algo, checkpoint_meta, load_policies};

/// What [`export`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportReport {
    /// The export's manifest.
    pub manifest: PathBuf,
    /// UAVs of the team.
    pub agents: usize,
    /// Whether the UAV networks were stored once for all.
    pub uavs: ExportedUavs,
    /// Bytes of the manifest and the weights file together.
    pub bytes: u64,
}

/// Exports the HMAAC run checkpoint at `from` (a `lab train` directory or its manifest) into the
/// directory `to` (created if missing; its `checkpoint.json` is replaced atomically).
pub fn export(config: &Config, from: &Path, to: &Path) -> Result<ExportReport> {
    let from = manifest_path(from);
    let manifest = checkpoint::read_manifest(&from)
        .with_context(|| format!("reading the checkpoint {}", from.display()))?;
    if manifest.algorithm != Algo::Hmaac.name() {
        bail!(
            "{}: a `{}` checkpoint; lab export writes HMAAC deployments",
            from.display(),
            manifest.algorithm
        );
    }
    let agents = manifest.agents as usize;
    ensure!(
        agents > 0,
        "{}: the checkpoint holds no UAVs",
        from.display()
    );
    let meta = checkpoint_meta(Algo::Hmaac, config, agents);
    let obs_dim = ObservationBuilder::new(&config.task).layout().len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    // Each UAV's stored networks; UAVs of an export (already shared) name the same ones, which
    // are loaded once. One load reads and checks the weights file once.
    let mut stored: Vec<[String; 4]> = Vec::new();
    let mut of_uav = Vec::with_capacity(agents);
    for i in 0..agents {
        let names = AgentNet::ALL.map(|r| {
            run::agent_net_in(&manifest, i, r).unwrap_or_else(|| run::agent_net_name(i, r))
        });
        let k = stored.iter().position(|n| *n == names).unwrap_or_else(|| {
            stored.push(names);
            stored.len() - 1
        });
        of_uav.push(k);
    }
    let mut loaded: Vec<UavLearner> = stored
        .iter()
        .map(|_| UavLearner::new(&config.net, obs_dim, ACTION_DIM, &mut rng))
        .collect();
    let mut high = config.net.build_high_level(obs_dim, agents, &mut rng);
    let mut entries: Vec<LoadEntry<'_>> = loaded
        .iter_mut()
        .zip(&stored)
        .flat_map(|(learner, n)| {
            let [a, c, ta, tc] = [&n[0], &n[1], &n[2], &n[3]].map(String::as_str);
            learner.load_entries([a, c, ta, tc], false)
        })
        .collect();
    entries.push(LoadEntry {
        name: run::HIGH_LEVEL,
        network: &mut high,
        optimizer: None,
    });
    checkpoint::load(&from, &meta, &mut entries)
        .with_context(|| format!("loading {}", from.display()))?;
    let uavs: Vec<&UavLearner> = of_uav.iter().map(|&k| &loaded[k]).collect();

    std::fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
    let out = to.join(run::RUN_MANIFEST);
    let nets: Vec<UavNets<'_>> = uavs
        .iter()
        .map(|l| {
            [
                l.actor() as &dyn Network,
                l.critic(),
                l.target_actor(),
                l.target_critic(),
            ]
        })
        .collect();
    let kind = run::save_hmaac_export(&out, &meta, &nets, &high)
        .with_context(|| format!("writing the export {}", out.display()))?;

    // Read back: the same actors and mu_h, to the bit.
    let (actors, high_back) = load_policies(&out, config, agents)?;
    let bits = |n: &dyn Network| n.params().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (i, (back, learner)) in actors.iter().zip(&uavs).enumerate() {
        ensure!(
            bits(back) == bits(learner.actor()),
            "the export's actor of UAV {i} differs from the run's"
        );
    }
    ensure!(
        bits(&high_back) == bits(&high),
        "the export's mu_h differs from the run's"
    );
    let written = checkpoint::read_manifest(&out)
        .with_context(|| format!("reading the export {}", out.display()))?;
    let bytes = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0) + written.weights_bytes;
    Ok(ExportReport {
        manifest: out,
        agents,
        uavs: kind,
        bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{TrainRequest, train};

    fn temp(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("lab-export-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn tiny_config(shared: bool) -> Config {
        let mut config = Config::embedded().expect("embedded config");
        let net = &mut config.net;
        net.actor_hidden = vec![16];
        net.critic_state_hidden = vec![8];
        net.critic_action_hidden = vec![8];
        net.critic_hidden = vec![16];
        net.high_level_hidden = vec![16];
        net.batch_size = 8;
        net.share_uav_networks = shared;
        config
    }

    fn trained(config: &Config, dir: &Path) {
        let request = TrainRequest {
            algo: Algo::Hmaac,
            agents: 3,
            loss: 0.3,
            shadow: false,
            episodes: 1,
            seed: 5,
            horizon: Some(12),
            out: dir.to_path_buf(),
            resume: false,
            validation: None,
        };
        train(config, &request, |_, _, _| {}).expect("training runs");
    }

    #[test]
    fn a_shared_run_exports_once_and_flies_the_same_actors() {
        let config = tiny_config(true);
        let (run_dir, out) = (temp("run-shared"), temp("out-shared"));
        trained(&config, &run_dir);
        let report = export(&config, &run_dir, &out).expect("exports");
        assert_eq!(report.uavs, ExportedUavs::Shared);
        assert_eq!(report.agents, 3);
        let m = checkpoint::read_manifest(&report.manifest).expect("manifest");
        let names: Vec<&str> = m.networks.iter().map(|n| n.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "agents.shared.actor",
                "agents.shared.critic",
                "agents.shared.target_actor",
                "agents.shared.target_critic",
                "high_level"
            ]
        );
        assert!(m.networks.iter().all(|n| n.optimizer.is_none()));
        let run_m = checkpoint::read_manifest(&manifest_path(&run_dir)).expect("run manifest");
        assert!(m.weights_bytes * 3 < run_m.weights_bytes);
        // An export of the export is the same export.
        let again = export(&config, &out, &temp("out-again")).expect("re-exports");
        let m2 = checkpoint::read_manifest(&again.manifest).expect("manifest");
        assert_eq!(m2.weights_fnv1a64, m.weights_fnv1a64);
        let (a, h) = load_policies(&report.manifest, &config, 3).expect("loads");
        let (b, g) = load_policies(&manifest_path(&run_dir), &config, 3).expect("loads");
        assert_eq!(a, b);
        assert_eq!(h.params(), g.params());
        for d in [run_dir, out, again.manifest.parent().unwrap().to_path_buf()] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    #[test]
    fn per_uav_runs_keep_their_own_networks_and_other_learners_are_refused() {
        let config = tiny_config(false);
        let (run_dir, out) = (temp("run-own"), temp("out-own"));
        trained(&config, &run_dir);
        let report = export(&config, &run_dir, &out).expect("exports");
        assert_eq!(report.uavs, ExportedUavs::PerUav);
        let m = checkpoint::read_manifest(&report.manifest).expect("manifest");
        assert_eq!(m.networks.len(), 3 * 4 + 1);
        assert!(m.network("agents.2.target_critic").is_some());
        // A config the run was not trained with is refused by the hash check.
        let wider = {
            let mut c = config.clone();
            c.net.actor_hidden = vec![32];
            c
        };
        let err = export(&wider, &run_dir, &temp("out-wider")).unwrap_err();
        assert!(format!("{err:#}").contains("config_hash"), "{err:#}");
        let _ = std::fs::remove_dir_all(&run_dir);
        let _ = std::fs::remove_dir_all(&out);
    }
}
