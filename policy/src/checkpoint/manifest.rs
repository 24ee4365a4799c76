//! The JSON manifest written next to the weights: what was saved, for which run, and the size and
//! checksum of the weights file it commits to.

use serde::{Deserialize, Serialize};

/// The `format` string of every manifest.
pub const FORMAT: &str = "hmaac-policy-checkpoint";
/// The manifest/tensor-naming version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// What a checkpoint belongs to; checked field by field at load.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Learner name, e.g. `hmaac`, `maac`, `reinforce`.
    pub algorithm: String,
    /// Number of UAVs N.
    pub agents: u32,
    /// The observation layout version the networks were trained on (`task`'s).
    pub obs_layout_version: u32,
    /// A hash of the run's configuration, computed by the caller.
    pub config_hash: String,
}

/// One tensor as listed in the manifest (name relative to its network).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestTensor {
    /// E.g. `0.weight`.
    pub name: String,
    /// E.g. `[256, 159]`.
    pub shape: Vec<usize>,
}

/// Optimiser state saved with a network.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestOptimizer {
    /// Always `adam` in this version.
    pub kind: String,
    /// Adam steps applied.
    pub step: u64,
}

/// One saved network.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestNetwork {
    /// Dotted name, the prefix of its tensors in the weights file (e.g. `agents.0.actor`).
    pub name: String,
    /// Its tensors in storage order.
    pub tensors: Vec<ManifestTensor>,
    /// Adam state, if saved (`optim.{name}.exp_avg.*` / `optim.{name}.exp_avg_sq.*`).
    pub optimizer: Option<ManifestOptimizer>,
}

/// The manifest file.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// See [`CheckpointMeta::algorithm`].
    pub algorithm: String,
    /// See [`CheckpointMeta::agents`].
    pub agents: u32,
    /// See [`CheckpointMeta::obs_layout_version`].
    pub obs_layout_version: u32,
    /// See [`CheckpointMeta::config_hash`].
    pub config_hash: String,
    /// File name (same directory) of the safetensors file this manifest commits to.
    pub weights_file: String,
    /// Its exact size in bytes.
    pub weights_bytes: u64,
    /// FNV-1a 64 of its bytes, 16 lowercase hex digits (detects corruption, not tampering).
    pub weights_fnv1a64: String,
    /// The saved networks.
    pub networks: Vec<ManifestNetwork>,
    /// Training episodes behind the networks when they were saved (what `lab train --resume`
    /// continues from); absent when the writer did not say ([`super::save`]) and in
    /// checkpoints written before this field existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes: Option<u64>,
}

impl Manifest {
    /// The run identity recorded in the manifest.
    pub fn meta(&self) -> CheckpointMeta {
        CheckpointMeta {
            algorithm: self.algorithm.clone(),
            agents: self.agents,
            obs_layout_version: self.obs_layout_version,
            config_hash: self.config_hash.clone(),
        }
    }

    /// The saved network called `name`.
    pub fn network(&self, name: &str) -> Option<&ManifestNetwork> {
        self.networks.iter().find(|n| n.name == name)
    }
}

/// FNV-1a, 64-bit: any single changed byte changes the result.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_published_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
