//! Checkpoints: the weights *and* Adam state of a set of named networks, as one safetensors file
//! plus a JSON [`Manifest`], written atomically and checked at load.
//!
//! # Files
//!
//! For a manifest path `DIR/ckpt.json` (stem `ckpt`):
//! - `DIR/ckpt.json`: the manifest (format and version, algorithm, N, observation layout
//!   version, config hash, every network's tensor names and shapes, Adam step counts, and the
//!   name, size and FNV-1a 64 checksum of the weights file);
//! - `DIR/ckpt.<checksum>.safetensors`: little-endian `f32` tensors (header metadata `hmaac`:
//!   format, version and Adam step counts, covered by the checksum), named
//!   `{network}.{tensor}` (PyTorch `state_dict` names: `agents.0.actor.0.weight` is `[out, in]`)
//!   and, for saved optimiser state, `optim.{network}.exp_avg.{tensor}` and
//!   `optim.{network}.exp_avg_sq.{tensor}` (PyTorch's Adam state names).
//!
//! # Atomicity
//!
//! [`save`] writes the weights under a new content-addressed name (temp file, fsync, rename,
//! fsync directory), then replaces the manifest the same way. The manifest rename is the commit:
//! a crash at any point leaves the previous manifest pointing at the previous weights, which are
//! deleted only after the new manifest is in place. Temp files (`.ckpt.tmp-*`) and orphaned
//! weights left by a crash are never read by [`load`] (it opens only the file the manifest
//! names) and are swept by the next successful [`save`].
//!
//! # Loading
//!
//! [`load`] checks, in order: the manifest exists and parses, its format version, the
//! observation layout version, algorithm, N and config hash against the caller's
//! [`CheckpointMeta`], the weights file's size and checksum, then every requested network's tensor
//! names and shapes against the network it is loaded into, and that every value read is finite.
//! The manifest and the weights must be regular files (a FIFO or `/dev/zero` is refused before
//! anything is read), the manifest at most [`MAX_MANIFEST_BYTES`]. Only when everything checks out are
//! the networks and optimisers overwritten, so a failed load changes nothing. Every failure is a
//! [`CheckpointError`]; nothing here panics on file contents. [`parse_manifest`] and
//! [`load_bytes`] make the same checks on bytes already in memory (what the fuzz targets drive).
//!
//! From PyTorch: `safetensors.torch.load_file(weights)` gives the tensors; strip the
//! `{network}.` prefix and `load_state_dict` into the module written in each network's docs.

mod atomic;
mod manifest;
pub mod run;
#[cfg(test)]
mod tests;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs;
use std::io;
use std::ops::Range;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, View};

pub use manifest::{
    CheckpointMeta, FORMAT, FORMAT_VERSION, Manifest, ManifestNetwork, ManifestOptimizer,
    ManifestTensor,
};

use crate::adam::Adam;
use crate::network::Network;
use atomic::{parent_dir, temp_prefix, write_atomic};
use manifest::fnv1a64;

/// Why a checkpoint could not be saved or loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// The manifest or the weights file it names does not exist.
    #[error("checkpoint file {path} does not exist")]
    Missing {
        /// The missing file.
        path: PathBuf,
    },
    /// Reading or writing failed for another reason.
    #[error("checkpoint file {path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error (shown in the message, so not chained as a source).
        error: io::Error,
    },
    /// A file is truncated, altered or not a checkpoint.
    #[error("checkpoint file {path} is truncated or corrupt: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// Written by an incompatible version of this crate.
    #[error("checkpoint {path} has format version {found}; this build reads version {supported}")]
    FormatVersion {
        /// The manifest.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// Trained on a different observation layout.
    #[error(
        "checkpoint {path} was trained on observation layout version {found}, expected {expected}"
    )]
    LayoutVersion {
        /// The manifest.
        path: PathBuf,
        /// Version the caller runs.
        expected: u32,
        /// Version in the file.
        found: u32,
    },
    /// Algorithm, number of UAVs or config hash differ from the caller's.
    #[error(
        "checkpoint {path}: {field} is {found}, expected {expected}{}",
        mismatch_hint(field)
    )]
    Mismatch {
        /// The manifest.
        path: PathBuf,
        /// `algorithm`, `agents` or `config_hash`.
        field: &'static str,
        /// The caller's value.
        expected: String,
        /// The file's value.
        found: String,
    },
    /// A requested network is not in the checkpoint.
    #[error("checkpoint {path} has no network named `{network}`")]
    MissingNetwork {
        /// The manifest.
        path: PathBuf,
        /// The requested name.
        network: String,
    },
    /// A tensor's shape differs (or it exists on only one side).
    #[error(
        "checkpoint {path}: network `{network}` tensor `{tensor}` is {found} in the file, expected {expected} \
         (the sizes this config's [net] and [task] build: set them to the training run's)"
    )]
    ShapeMismatch {
        /// The manifest.
        path: PathBuf,
        /// The network.
        network: String,
        /// The tensor (relative to the network).
        tensor: String,
        /// The caller's shape, or `absent`.
        expected: String,
        /// The file's shape, or `absent`.
        found: String,
    },
    /// Optimiser state was requested but not saved.
    #[error("checkpoint {path}: network `{network}` was saved without optimiser state")]
    MissingOptimizer {
        /// The manifest.
        path: PathBuf,
        /// The network.
        network: String,
    },
    /// A tensor holds NaN or an infinity (a diverged run, or a file written by other means).
    #[error("checkpoint {path}: tensor `{tensor}` holds a non-finite value (NaN or infinity)")]
    NonFinite {
        /// The weights file.
        path: PathBuf,
        /// The tensor's full name in the weights file.
        tensor: String,
    },
    /// The caller's entries are unusable (bad or duplicate name, optimiser of the wrong size).
    #[error("checkpoint entry `{name}`: {reason}")]
    InvalidEntry {
        /// The entry's name.
        name: String,
        /// What is wrong.
        reason: String,
    },
}

/// A network (and optionally its optimiser) to save under `name`.
#[derive(Clone, Copy)]
pub struct SaveEntry<'a> {
    /// Dotted name (`[A-Za-z0-9_.]`, no empty segment, not starting with `optim`).
    pub name: &'a str,
    /// The network.
    pub network: &'a dyn Network,
    /// Its Adam state, if it should be saved.
    pub optimizer: Option<&'a Adam>,
}

impl std::fmt::Debug for SaveEntry<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SaveEntry")
            .field("name", &self.name)
            .field("params", &self.network.params().len())
            .field("optimizer", &self.optimizer.is_some())
            .finish()
    }
}

/// A network (and optionally its optimiser) to fill from the entry `name`.
pub struct LoadEntry<'a> {
    /// The saved name.
    pub name: &'a str,
    /// The network to overwrite; its layout is the expected shape.
    pub network: &'a mut dyn Network,
    /// The optimiser to restore, if wanted (the file must then hold its state).
    pub optimizer: Option<&'a mut Adam>,
}

impl std::fmt::Debug for LoadEntry<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadEntry")
            .field("name", &self.name)
            .field("params", &self.network.params().len())
            .field("optimizer", &self.optimizer.is_some())
            .finish()
    }
}

/// An owned little-endian `f32` tensor for the safetensors writer.
struct RawTensor {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl RawTensor {
    fn new(shape: &[usize], values: &[f32]) -> Self {
        Self {
            shape: shape.to_vec(),
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

impl View for &RawTensor {
    fn dtype(&self) -> Dtype {
        Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// The safetensors `__metadata__` key holding this crate's JSON (format, version, Adam steps).
const METADATA_KEY: &str = "hmaac";

fn step_key(network: &str) -> String {
    format!("optim.{network}.step")
}

fn exp_avg_name(network: &str, tensor: &str) -> String {
    format!("optim.{network}.exp_avg.{tensor}")
}

fn exp_avg_sq_name(network: &str, tensor: &str) -> String {
    format!("optim.{network}.exp_avg_sq.{tensor}")
}

fn check_name(name: &str) -> Result<(), CheckpointError> {
    let reason = if name.is_empty() {
        Some("empty")
    } else if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
    {
        Some("only ASCII letters, digits, `_` and `.` are allowed")
    } else if name.split('.').any(str::is_empty) {
        Some("empty segment between dots")
    } else if name == "optim" || name.starts_with("optim.") {
        Some("`optim` is reserved for optimiser state")
    } else {
        None
    };
    match reason {
        Some(r) => Err(CheckpointError::InvalidEntry {
            name: name.to_owned(),
            reason: r.to_owned(),
        }),
        None => Ok(()),
    }
}

fn check_unique<'a>(names: impl Iterator<Item = &'a str>) -> Result<(), CheckpointError> {
    let mut seen = HashSet::new();
    for n in names {
        check_name(n)?;
        if !seen.insert(n) {
            return Err(CheckpointError::InvalidEntry {
                name: n.to_owned(),
                reason: "listed twice".to_owned(),
            });
        }
    }
    Ok(())
}

/// The manifest's stem: its file name without a trailing `.json`.
fn stem(path: &Path) -> Result<String, CheckpointError> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .filter(|n| !n.is_empty() && !n.starts_with('.'))
        .ok_or_else(|| CheckpointError::InvalidEntry {
            name: path.display().to_string(),
            reason: "a checkpoint path needs a UTF-8 file name not starting with `.`".to_owned(),
        })?;
    Ok(name.strip_suffix(".json").unwrap_or(name).to_owned())
}

fn io_error(path: &Path, error: io::Error) -> CheckpointError {
    if error.kind() == io::ErrorKind::NotFound {
        CheckpointError::Missing {
            path: path.to_path_buf(),
        }
    } else {
        CheckpointError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}

fn corrupt(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Saves `entries` as the checkpoint whose manifest is `path` (see the module docs for the
/// files and the commit order). Cleanup of the previous weights and of crash leftovers is best
/// effort and never fails a save that has committed.
pub fn save(
    path: &Path,
    meta: &CheckpointMeta,
    entries: &[SaveEntry<'_>],
) -> Result<(), CheckpointError> {
    save_inner(path, meta, entries, None)
}

/// [`save`], recording in the manifest ([`Manifest::episodes`]) that the networks have been
/// trained for `episodes` episodes, in the same atomic commit.
pub fn save_after(
    path: &Path,
    meta: &CheckpointMeta,
    entries: &[SaveEntry<'_>],
    episodes: u64,
) -> Result<(), CheckpointError> {
    save_inner(path, meta, entries, Some(episodes))
}

fn save_inner(
    path: &Path,
    meta: &CheckpointMeta,
    entries: &[SaveEntry<'_>],
    episodes: Option<u64>,
) -> Result<(), CheckpointError> {
    check_unique(entries.iter().map(|e| e.name))?;
    let stem = stem(path)?;
    let mut tensors: Vec<(String, RawTensor)> = Vec::new();
    let mut networks = Vec::with_capacity(entries.len());
    for e in entries {
        let layout = e.network.layout();
        let params = e.network.params();
        let mut listed = Vec::with_capacity(layout.tensors().len());
        for (spec, range) in layout.iter() {
            tensors.push((
                format!("{}.{}", e.name, spec.name),
                RawTensor::new(&spec.shape, &params[range]),
            ));
            listed.push(ManifestTensor {
                name: spec.name.clone(),
                shape: spec.shape.clone(),
            });
        }
        let optimizer = match e.optimizer {
            Some(adam) => {
                if adam.len() != params.len() {
                    return Err(CheckpointError::InvalidEntry {
                        name: e.name.to_owned(),
                        reason: format!(
                            "optimiser holds {} parameters, the network {}",
                            adam.len(),
                            params.len()
                        ),
                    });
                }
                for (spec, range) in layout.iter() {
                    let (m, v) = (&adam.exp_avg()[range.clone()], &adam.exp_avg_sq()[range]);
                    tensors.push((
                        exp_avg_name(e.name, &spec.name),
                        RawTensor::new(&spec.shape, m),
                    ));
                    tensors.push((
                        exp_avg_sq_name(e.name, &spec.name),
                        RawTensor::new(&spec.shape, v),
                    ));
                }
                Some(ManifestOptimizer {
                    kind: "adam".to_owned(),
                    step: adam.step_count(),
                })
            }
            None => None,
        };
        networks.push(ManifestNetwork {
            name: e.name.to_owned(),
            tensors: listed,
            optimizer,
        });
    }
    // One metadata key, so the header bytes are deterministic (safetensors writes the metadata
    // map in HashMap order). The step counts also live here, inside the checksummed file, so a
    // damaged manifest cannot silently change Adam's bias correction.
    let mut info = BTreeMap::from([
        ("format".to_owned(), FORMAT.to_owned()),
        ("format_version".to_owned(), FORMAT_VERSION.to_string()),
    ]);
    for n in &networks {
        if let Some(opt) = &n.optimizer {
            info.insert(step_key(&n.name), opt.step.to_string());
        }
    }
    let info = serde_json::to_string(&info).map_err(|e| CheckpointError::InvalidEntry {
        name: path.display().to_string(),
        reason: format!("encoding the metadata: {e}"),
    })?;
    let metadata = HashMap::from([(METADATA_KEY.to_owned(), info)]);
    let bytes =
        safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), Some(metadata))
            .map_err(|e| CheckpointError::InvalidEntry {
                name: path.display().to_string(),
                reason: format!("encoding the weights: {e}"),
            })?;
    let checksum = format!("{:016x}", fnv1a64(&bytes));
    let weights_file = format!("{stem}.{checksum}.safetensors");
    let dir = parent_dir(path);
    let weights_path = dir.join(&weights_file);
    let previous = read_manifest(path).ok().map(|m| m.weights_file);

    write_atomic(&weights_path, &stem, &bytes).map_err(|e| io_error(&weights_path, e))?;
    let manifest = Manifest {
        format: FORMAT.to_owned(),
        format_version: FORMAT_VERSION,
        algorithm: meta.algorithm.clone(),
        agents: meta.agents,
        obs_layout_version: meta.obs_layout_version,
        config_hash: meta.config_hash.clone(),
        weights_file: weights_file.clone(),
        weights_bytes: bytes.len() as u64,
        weights_fnv1a64: checksum,
        networks,
        episodes,
    };
    let json = serde_json::to_vec_pretty(&manifest).map_err(|e| CheckpointError::InvalidEntry {
        name: path.display().to_string(),
        reason: format!("encoding the manifest: {e}"),
    })?;
    write_atomic(path, &stem, &json).map_err(|e| io_error(path, e))?;

    // Committed. Remove the previous weights, orphans of crashed saves, and temp files.
    if let Some(prev) = previous.filter(|p| *p != weights_file && is_weights_name(&stem, p)) {
        let _ = fs::remove_file(dir.join(prev));
    }
    sweep(&dir, &stem, &weights_file);
    Ok(())
}

/// Whether `name` is `{stem}.<16 lowercase hex>.safetensors`.
fn is_weights_name(stem: &str, name: &str) -> bool {
    name.strip_prefix(stem)
        .and_then(|r| r.strip_prefix('.'))
        .and_then(|r| r.strip_suffix(".safetensors"))
        .is_some_and(|h| {
            h.len() == 16
                && h.bytes()
                    .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        })
}

fn sweep(dir: &Path, stem: &str, keep: &str) {
    let Ok(read) = fs::read_dir(dir) else { return };
    let tmp = temp_prefix(stem);
    for entry in read.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if name != keep && (name.starts_with(&tmp) || is_weights_name(stem, name)) {
            let _ = fs::remove_file(entry.path());
        }
    }
}

/// Reads and parses the manifest at `path` (format and version checked), without the weights:
/// for finding out what a checkpoint holds before building the networks to load it into.
pub fn read_manifest(path: &Path) -> Result<Manifest, CheckpointError> {
    let bytes = read_regular(path, MAX_MANIFEST_BYTES)?;
    parse_manifest(path, &bytes)
}

/// Parses and checks a manifest held in memory, as [`read_manifest`] does after reading the
/// file; `path` only names it in errors.
pub fn parse_manifest(path: &Path, bytes: &[u8]) -> Result<Manifest, CheckpointError> {
    let manifest: Manifest =
        serde_json::from_slice(bytes).map_err(|e| corrupt(path, format!("manifest: {e}")))?;
    if manifest.format != FORMAT {
        return Err(corrupt(
            path,
            format!("format is {:?}, not {FORMAT:?}", manifest.format),
        ));
    }
    if manifest.format_version != FORMAT_VERSION {
        return Err(CheckpointError::FormatVersion {
            path: path.to_path_buf(),
            found: manifest.format_version,
            supported: FORMAT_VERSION,
        });
    }
    if manifest.agents == 0 {
        // Every writer saves at least one UAV; a team of none would reach the policies'
        // constructors, which need one.
        return Err(corrupt(
            path,
            "`agents` is 0: a checkpoint holds at least one UAV",
        ));
    }
    Ok(manifest)
}

fn check_meta(path: &Path, m: &Manifest, expected: &CheckpointMeta) -> Result<(), CheckpointError> {
    if m.obs_layout_version != expected.obs_layout_version {
        return Err(CheckpointError::LayoutVersion {
            path: path.to_path_buf(),
            expected: expected.obs_layout_version,
            found: m.obs_layout_version,
        });
    }
    let fields: [(&'static str, String, String); 3] = [
        ("algorithm", expected.algorithm.clone(), m.algorithm.clone()),
        ("agents", expected.agents.to_string(), m.agents.to_string()),
        (
            "config_hash",
            expected.config_hash.clone(),
            m.config_hash.clone(),
        ),
    ];
    for (field, expected, found) in fields {
        if expected != found {
            return Err(CheckpointError::Mismatch {
                path: path.to_path_buf(),
                field,
                expected,
                found,
            });
        }
    }
    Ok(())
}

/// What a [`CheckpointError::Mismatch`] of `field` asks the user to do.
fn mismatch_hint(field: &str) -> &'static str {
    match field {
        "config_hash" => {
            " (trained with other [net] or [task] settings than this config's: every key that \
             shapes the networks must match the training run's)"
        }
        "algorithm" => " (a checkpoint of another learner)",
        _ => "",
    }
}

/// The stored network `name` of `manifest` (read from `path`), checked to have exactly
/// `network`'s tensors and shapes (the first difference is the error: a tensor missing on
/// either side counts as `absent`).
fn check_network<'m>(
    path: &Path,
    manifest: &'m Manifest,
    name: &str,
    network: &dyn Network,
) -> Result<&'m ManifestNetwork, CheckpointError> {
    let saved = manifest
        .network(name)
        .ok_or_else(|| CheckpointError::MissingNetwork {
            path: path.to_path_buf(),
            network: name.to_owned(),
        })?;
    let mismatch = |tensor: &str, want: Option<&[usize]>, found: Option<&[usize]>| {
        CheckpointError::ShapeMismatch {
            path: path.to_path_buf(),
            network: name.to_owned(),
            tensor: tensor.to_owned(),
            expected: shape_text(want),
            found: shape_text(found),
        }
    };
    let layout = network.layout();
    for (spec, _) in layout.iter() {
        let found = saved
            .tensors
            .iter()
            .find(|t| t.name == spec.name)
            .map(|t| t.shape.as_slice());
        if found != Some(spec.shape.as_slice()) {
            return Err(mismatch(&spec.name, Some(&spec.shape), found));
        }
    }
    match saved
        .tensors
        .iter()
        .find(|t| layout.range(&t.name).is_none())
    {
        Some(extra) => Err(mismatch(&extra.name, None, Some(&extra.shape))),
        None => Ok(saved),
    }
}

fn shape_text(shape: Option<&[usize]>) -> String {
    shape.map_or_else(|| "absent".to_owned(), |s| format!("{s:?}"))
}

/// `(range, exp_avg bytes, exp_avg_sq bytes)` per tensor.
type Moments<'b> = Vec<(Range<usize>, &'b [u8], &'b [u8])>;

/// What [`load`] will copy for one entry once everything has been checked.
struct Planned<'b> {
    params: Vec<(Range<usize>, &'b [u8])>,
    optimizer: Option<(u64, Moments<'b>)>,
}

/// Loads the networks (and optimisers) named in `entries` from the checkpoint whose manifest is
/// `path`, after checking everything listed in the module docs against `expected` and the
/// entries' own layouts. On error nothing is modified.
pub fn load(
    path: &Path,
    expected: &CheckpointMeta,
    entries: &mut [LoadEntry<'_>],
) -> Result<(), CheckpointError> {
    check_unique(entries.iter().map(|e| e.name))?;
    let manifest = read_manifest(path)?;
    check_meta(path, &manifest, expected)?;
    let weights_path = weights_path_of(path, &manifest)?;
    let bytes = read_regular(&weights_path, manifest.weights_bytes)?;
    load_weights(path, &manifest, &weights_path, &bytes, entries)
}

/// [`load`] from the bytes of the manifest and of the weights file it names, already in memory:
/// the same checks in the same order, the same errors (`path`, the manifest's path, only names
/// the files in them), and nothing modified on error.
pub fn load_bytes(
    path: &Path,
    manifest: &[u8],
    weights: &[u8],
    expected: &CheckpointMeta,
    entries: &mut [LoadEntry<'_>],
) -> Result<(), CheckpointError> {
    check_unique(entries.iter().map(|e| e.name))?;
    let manifest = parse_manifest(path, manifest)?;
    check_meta(path, &manifest, expected)?;
    let weights_path = weights_path_of(path, &manifest)?;
    load_weights(path, &manifest, &weights_path, weights, entries)
}

/// The weights file `manifest` (read from `path`) names, which must be a plain file name.
fn weights_path_of(path: &Path, manifest: &Manifest) -> Result<PathBuf, CheckpointError> {
    let wf = &manifest.weights_file;
    if wf.is_empty() || wf.starts_with('.') || wf.contains(['/', '\\']) {
        return Err(corrupt(
            path,
            format!("weights_file {wf:?} is not a plain file name"),
        ));
    }
    Ok(parent_dir(path).join(wf))
}

/// The part of [`load`] after the files are read: size, checksum, tensors, then the copy.
fn load_weights(
    path: &Path,
    manifest: &Manifest,
    weights_path: &Path,
    bytes: &[u8],
    entries: &mut [LoadEntry<'_>],
) -> Result<(), CheckpointError> {
    if bytes.len() as u64 != manifest.weights_bytes {
        return Err(corrupt(
            weights_path,
            format!(
                "{} bytes, the manifest says {}",
                bytes.len(),
                manifest.weights_bytes
            ),
        ));
    }
    let checksum = format!("{:016x}", fnv1a64(bytes));
    if checksum != manifest.weights_fnv1a64 {
        return Err(corrupt(
            weights_path,
            format!(
                "checksum {checksum}, the manifest says {}",
                manifest.weights_fnv1a64
            ),
        ));
    }
    let st = SafeTensors::deserialize(bytes).map_err(|e| corrupt(weights_path, e.to_string()))?;
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|e| corrupt(weights_path, e.to_string()))?;
    let header: BTreeMap<String, String> = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(METADATA_KEY))
        .and_then(|s| serde_json::from_str(s).ok())
        .ok_or_else(|| corrupt(weights_path, format!("no `{METADATA_KEY}` metadata")))?;
    let tensor = |name: &str, shape: &[usize]| tensor_data(&st, weights_path, name, shape);

    let mut plans = Vec::with_capacity(entries.len());
    for e in entries.iter() {
        let saved = check_network(path, manifest, e.name, e.network)?;
        let layout = e.network.layout();
        let mut params = Vec::new();
        for (spec, range) in layout.iter() {
            params.push((
                range,
                tensor(&format!("{}.{}", e.name, spec.name), &spec.shape)?,
            ));
        }
        let optimizer = match &e.optimizer {
            None => None,
            Some(adam) => {
                let Some(opt) = &saved.optimizer else {
                    return Err(CheckpointError::MissingOptimizer {
                        path: path.to_path_buf(),
                        network: e.name.to_owned(),
                    });
                };
                let stored = header
                    .get(&step_key(e.name))
                    .and_then(|s| s.parse::<u64>().ok());
                if opt.kind != "adam" || stored != Some(opt.step) {
                    return Err(corrupt(
                        path,
                        format!(
                            "optimiser of `{}` is {:?} step {} in the manifest, step {stored:?} in the weights",
                            e.name, opt.kind, opt.step
                        ),
                    ));
                }
                if adam.len() != layout.len() {
                    return Err(CheckpointError::InvalidEntry {
                        name: e.name.to_owned(),
                        reason: format!(
                            "optimiser holds {} parameters, the network {}",
                            adam.len(),
                            layout.len()
                        ),
                    });
                }
                let mut moments = Vec::new();
                for (spec, range) in layout.iter() {
                    let m = tensor(&exp_avg_name(e.name, &spec.name), &spec.shape)?;
                    let v = tensor(&exp_avg_sq_name(e.name, &spec.name), &spec.shape)?;
                    moments.push((range, m, v));
                }
                Some((opt.step, moments))
            }
        };
        plans.push(Planned { params, optimizer });
    }

    for (e, plan) in entries.iter_mut().zip(plans) {
        let params = e.network.params_mut();
        for (range, data) in plan.params {
            decode(data, &mut params[range]);
        }
        if let (Some(adam), Some((step, moments))) = (e.optimizer.as_deref_mut(), plan.optimizer) {
            let n = adam.len();
            let (mut m, mut v) = (vec![0.0; n], vec![0.0; n]);
            for (range, md, vd) in moments {
                decode(md, &mut m[range.clone()]);
                decode(vd, &mut v[range]);
            }
            adam.restore(step, &m, &v);
        }
    }
    Ok(())
}

/// The largest manifest [`read_manifest`] reads, bytes (a run of 200 UAVs writes about 1.5 MB).
pub const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// The bytes of the regular file at `path`, which may hold at most `cap` bytes: a FIFO, a
/// device (`/dev/zero`) or a directory is refused before anything is read, and a file longer
/// than `cap` is corrupt without being read whole.
fn read_regular(path: &Path, cap: u64) -> Result<Vec<u8>, CheckpointError> {
    use std::io::Read as _;
    let meta = fs::metadata(path).map_err(|e| io_error(path, e))?;
    if !meta.is_file() {
        return Err(corrupt(path, "not a regular file"));
    }
    if meta.len() > cap {
        return Err(corrupt(
            path,
            format!("{} bytes, more than the {cap} expected", meta.len()),
        ));
    }
    let file = fs::File::open(path).map_err(|e| io_error(path, e))?;
    let mut bytes = Vec::with_capacity(usize::try_from(meta.len()).unwrap_or(0));
    // `take`: a file that grows between the check and the read is still bounded.
    file.take(cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| io_error(path, e))?;
    if bytes.len() as u64 > cap {
        return Err(corrupt(path, format!("more than the {cap} bytes expected")));
    }
    Ok(bytes)
}

/// The bytes of tensor `name`, which must be `F32` with `shape` and hold finite values only.
fn tensor_data<'b>(
    st: &SafeTensors<'b>,
    path: &Path,
    name: &str,
    shape: &[usize],
) -> Result<&'b [u8], CheckpointError> {
    let view = st
        .tensor(name)
        .map_err(|_| corrupt(path, format!("tensor `{name}` is listed but missing")))?;
    if view.dtype() != Dtype::F32 || view.shape() != shape {
        return Err(corrupt(
            path,
            format!(
                "tensor `{name}` is {:?} {:?}, expected F32 {shape:?}",
                view.dtype(),
                view.shape()
            ),
        ));
    }
    let data = view.data();
    let finite = data
        .chunks_exact(4)
        .all(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite());
    if !finite {
        return Err(CheckpointError::NonFinite {
            path: path.to_path_buf(),
            tensor: name.to_owned(),
        });
    }
    Ok(data)
}

/// Little-endian `f32` bytes into `out` (lengths were checked against the shape).
fn decode(data: &[u8], out: &mut [f32]) {
    for (o, c) in out.iter_mut().zip(data.chunks_exact(4)) {
        *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
}
