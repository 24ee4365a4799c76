//! The shipped model: `models/hmaac-n6`, the deployment export ([`crate::export`]) of the
//! default HMAAC run for six UAVs at p = 0.3, committed with the command that trains it
//! (`models/train.sh`, `models/README.md`). `lab swarm` and `lab demo` fly it when it matches
//! their team and config; anything else (another N, other network sizes or observations, a
//! corrupt file) falls back to training, with the reason in the progress line.

use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::train::{Algo, checkpoint_meta};

/// The shipped model's directory inside the repository.
pub const DIR: &str = "models/hmaac-n6";
/// The team size it was trained for.
pub const AGENTS: usize = 6;
/// What the demo's and the swarm's rows call it.
pub const METHOD: &str = "hmaac-model";

/// Where the shipped model is looked for, in order: [`DIR`] under the working directory, then
/// under the workspace this binary was built from.
pub fn candidates() -> [PathBuf; 2] {
    [
        PathBuf::from(DIR),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(DIR),
    ]
}

/// The shipped model's manifest when it flies `agents` UAVs with `config`'s networks and
/// observations; otherwise why not (one line, for a progress message).
pub fn shipped(config: &Config, agents: usize) -> Result<PathBuf, String> {
    let Some(dir) = candidates().into_iter().find(|d| d.is_dir()) else {
        return Err(format!("no {DIR} here or in the source tree"));
    };
    compatible(&dir, config, agents)
}

/// The manifest in `dir` when it is an HMAAC model for `agents` UAVs trained with `config`'s
/// networks and observation layout; otherwise why not.
pub fn compatible(dir: &Path, config: &Config, agents: usize) -> Result<PathBuf, String> {
    let path = policy::checkpoint::run::manifest_path(dir);
    let manifest = policy::checkpoint::read_manifest(&path)
        .map_err(|e| format!("the shipped model is unreadable: {e}"))?;
    let want = checkpoint_meta(Algo::Hmaac, config, agents);
    if manifest.algorithm != want.algorithm {
        return Err(format!(
            "{} is a `{}` checkpoint",
            path.display(),
            manifest.algorithm
        ));
    }
    if manifest.agents as usize != agents {
        return Err(format!(
            "the shipped model flies {} UAVs, not {agents}",
            manifest.agents
        ));
    }
    if manifest.obs_layout_version != want.obs_layout_version
        || manifest.config_hash != want.config_hash
    {
        return Err(format!(
            "the shipped model was trained with other [net] or [task] settings (config hash {}, this config's {})",
            manifest.config_hash, want.config_hash
        ));
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_model_matches_the_embedded_config_for_six_uavs_only() {
        let config = Config::embedded().expect("embedded config");
        let path = shipped(&config, AGENTS).expect("the shipped model matches the default");
        assert!(path.ends_with("checkpoint.json"));
        let err = shipped(&config, 3).unwrap_err();
        assert!(err.contains("6 UAVs, not 3"), "{err}");
        let mut wider = config.clone();
        wider.net.actor_hidden = vec![128, 128];
        let err = shipped(&wider, AGENTS).unwrap_err();
        assert!(err.contains("config hash"), "{err}");
        let err = compatible(Path::new("/nonexistent"), &config, AGENTS).unwrap_err();
        assert!(err.contains("unreadable"), "{err}");
    }
}
