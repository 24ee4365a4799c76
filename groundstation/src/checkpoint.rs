//! Checkpoints of the CP's high-level policy `mu_h`.
//!
//! - **Start from a run checkpoint** ([`load_high_level`]): the network `high_level` of a
//!   `lab train` checkpoint (`DIR/checkpoint.json`, see [`policy::checkpoint::run`]), with its
//!   Adam state when saved. The groundstation's `[net]` decides the variant: a `flat` policy
//!   serves exactly the N UAVs it was trained for, so `max_vehicles` must equal the
//!   checkpoint's N; a `set` policy serves any N. Sizes and every other `[net]` key must be the
//!   training run's (the manifest's config hash covers them); each mismatch is a [`LoadError`]
//!   that says what differs.
//! - **Periodic checkpoints** ([`CheckpointWriter`]): every `interval_steps` decision steps the
//!   coordinator hands a copy of `mu_h` and its Adam to a writer thread, which saves them with
//!   [`policy::checkpoint::save`] (atomic: temp file, fsync, rename) as `DIR/checkpoint.json` in
//!   the same format, so a killed CP resumes from the last one ([`load_high_level`] on its own
//!   directory) and `--checkpoint` accepts either kind. The decision loop never waits for the
//!   disk: the writer keeps only the newest snapshot handed to it (an older one not yet written
//!   is replaced and counted as skipped).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::thread::JoinHandle;

use policy::checkpoint::run::{self, OpenedRun};
use policy::checkpoint::{self, CheckpointError, CheckpointMeta, SaveEntry};
use policy::high_level::{HighLevelPolicy, HighLevelVariant};
use policy::learner::CpLearner;
use policy::{Adam, NetConfig};

/// The algorithm of the checkpoints the CP reads and writes.
pub const ALGORITHM: &str = "hmaac";

/// Why `mu_h` cannot start from a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// Missing, unreadable, truncated or corrupt files, another algorithm, observation layout,
    /// network sizes or settings (the run checkpoint reader's checks,
    /// [`policy::checkpoint::run::OpenedRun`]).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A flat policy for another N.
    #[error(
        "checkpoint {path} holds a flat high-level policy for {found} UAVs, but this CP's flat policy \
         serves max_vehicles = {expected}: set max_vehicles = {found} (or train and run the `set` policy)"
    )]
    Agents {
        /// The manifest.
        path: PathBuf,
        /// `max_vehicles`.
        expected: usize,
        /// The checkpoint's N.
        found: u32,
    },
    /// The checkpoint's `mu_h` is the other variant.
    #[error(
        "checkpoint {path} holds a `{found}` high-level policy, but this config's [net] high_level is \
         `{expected}`: set [net] high_level = \"{found}\""
    )]
    Variant {
        /// The manifest.
        path: PathBuf,
        /// This config's variant.
        expected: &'static str,
        /// The checkpoint's.
        found: &'static str,
    },
}

/// What [`load_high_level`] restored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loaded {
    /// The manifest read.
    pub manifest_path: PathBuf,
    /// The checkpoint's N.
    pub agents: u32,
    /// Adam steps restored (`None`: the checkpoint held no optimiser state; Adam starts fresh).
    pub adam_steps: Option<u64>,
}

pub use policy::checkpoint::run::manifest_path;

fn variant_name(v: HighLevelVariant) -> &'static str {
    match v {
        HighLevelVariant::Flat => "flat",
        HighLevelVariant::Set => "set",
    }
}

/// The metadata the CP saves its checkpoints with (and expects of a checkpoint for `agents`).
pub fn meta(net: &NetConfig, obs_dim: usize, agents: usize) -> CheckpointMeta {
    run::run_meta(
        ALGORITHM,
        net,
        u32::from(task::observation::LAYOUT_VERSION),
        obs_dim,
        agents,
        "",
    )
}

/// Loads `high_level` (with its Adam state when the file holds it) from the checkpoint at
/// `path` into `learner`, built from `net` for `obs_dim` observations and `max_vehicles` UAVs.
/// On error `learner` is unchanged.
pub fn load_high_level(
    path: &Path,
    learner: &mut CpLearner,
    net: &NetConfig,
    obs_dim: usize,
    max_vehicles: usize,
) -> Result<Loaded, LoadError> {
    let ckpt = OpenedRun::open(
        path,
        ALGORITHM,
        u32::from(task::observation::LAYOUT_VERSION),
    )?;
    let agents = ckpt.agents() as usize;
    let ours = meta(net, obs_dim, agents);
    if ckpt.manifest.config_hash != ours.config_hash {
        // the usual mistake: the other variant (lab trains `flat`, the shipped CP runs `set`)
        let mut other = net.clone();
        other.high_level = match net.high_level {
            HighLevelVariant::Flat => HighLevelVariant::Set,
            HighLevelVariant::Set => HighLevelVariant::Flat,
        };
        if meta(&other, obs_dim, agents).config_hash == ckpt.manifest.config_hash {
            return Err(LoadError::Variant {
                path: ckpt.path,
                expected: variant_name(net.high_level),
                found: variant_name(other.high_level),
            });
        }
    }
    if net.high_level == HighLevelVariant::Flat && agents != max_vehicles {
        return Err(LoadError::Agents {
            expected: max_vehicles,
            found: ckpt.agents(),
            path: ckpt.path,
        });
    }
    ckpt.check_network(run::HIGH_LEVEL, learner.policy())?;
    ckpt.check_config_hash(&ours)?;
    let with_adam = ckpt.has_optimizer(run::HIGH_LEVEL);
    let path = ckpt.path;
    checkpoint::load(
        &path,
        &ours,
        &mut [learner.load_entry(run::HIGH_LEVEL, with_adam)],
    )?;
    Ok(Loaded {
        manifest_path: path,
        agents: ckpt.manifest.agents,
        adam_steps: with_adam.then(|| learner.adam().step_count()),
    })
}

/// A copy of `mu_h` and its optimiser to save.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// Decision steps the CP had run (this process).
    pub step: u64,
    /// `mu_h`.
    pub policy: HighLevelPolicy,
    /// Its Adam.
    pub adam: Adam,
}

impl Snapshot {
    /// A copy of `learner`'s policy and optimiser.
    pub fn of(learner: &CpLearner, step: u64) -> Self {
        Self {
            step,
            policy: learner.policy().clone(),
            adam: learner.adam().clone(),
        }
    }
}

#[derive(Debug, Default)]
struct Slot {
    newest: Option<Snapshot>,
    closed: bool,
    skipped: u64,
}

type Shared = Arc<(Mutex<Slot>, Condvar)>;

/// The coordinator's end of the writer: hands over snapshots without waiting.
#[derive(Debug, Clone)]
pub struct CheckpointSink {
    shared: Shared,
}

impl CheckpointSink {
    /// Hands `snapshot` to the writer, replacing (and counting) one not yet written.
    pub fn offer(&self, snapshot: Snapshot) {
        let (lock, cv) = &*self.shared;
        let mut slot = lock.lock().unwrap_or_else(PoisonError::into_inner);
        if slot.newest.replace(snapshot).is_some() {
            slot.skipped += 1;
        }
        cv.notify_one();
    }
}

/// What the writer did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriterReport {
    /// Checkpoints written.
    pub saved: u64,
    /// Saves that failed (logged).
    pub failed: u64,
    /// Snapshots replaced by a newer one before they were written.
    pub skipped: u64,
}

/// The writer thread; see the module docs.
#[derive(Debug)]
pub struct CheckpointWriter {
    shared: Shared,
    handle: JoinHandle<(u64, u64)>,
}

impl CheckpointWriter {
    /// Starts a writer saving to `dir/checkpoint.json` (the directory is created) with `meta`.
    pub fn start(dir: &Path, meta: CheckpointMeta) -> std::io::Result<(Self, CheckpointSink)> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(run::RUN_MANIFEST);
        let shared: Shared = Arc::default();
        let theirs = shared.clone();
        let handle = std::thread::Builder::new()
            .name("cp-checkpoints".to_owned())
            .spawn(move || write_loop(&theirs, &path, &meta))?;
        Ok((
            Self {
                shared: shared.clone(),
                handle,
            },
            CheckpointSink { shared },
        ))
    }

    /// Writes whatever snapshot is still pending, stops the thread and reports.
    pub fn finish(self) -> WriterReport {
        {
            let (lock, cv) = &*self.shared;
            lock.lock().unwrap_or_else(PoisonError::into_inner).closed = true;
            cv.notify_one();
        }
        let (saved, failed) = self.handle.join().unwrap_or_else(|_| {
            tracing::error!("the checkpoint writer panicked");
            (0, 1)
        });
        let skipped = self
            .shared
            .0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .skipped;
        WriterReport {
            saved,
            failed,
            skipped,
        }
    }
}

fn write_loop(shared: &Shared, path: &Path, meta: &CheckpointMeta) -> (u64, u64) {
    let (lock, cv) = &**shared;
    let (mut saved, mut failed) = (0, 0);
    loop {
        let snapshot = {
            let mut slot = lock.lock().unwrap_or_else(PoisonError::into_inner);
            loop {
                if let Some(s) = slot.newest.take() {
                    break Some(s);
                }
                if slot.closed {
                    break None;
                }
                slot = cv.wait(slot).unwrap_or_else(PoisonError::into_inner);
            }
        };
        let Some(s) = snapshot else {
            return (saved, failed);
        };
        let entries = [SaveEntry {
            name: run::HIGH_LEVEL,
            network: &s.policy,
            optimizer: Some(&s.adam),
        }];
        match checkpoint::save(path, meta, &entries) {
            Ok(()) => {
                saved += 1;
                tracing::info!(
                    checkpoint = %path.display(),
                    cp_steps = s.step,
                    adam_step = s.adam.step_count(),
                    "checkpoint saved"
                );
            }
            Err(err) => {
                failed += 1;
                tracing::error!(%err, "saving the checkpoint failed");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use settings::Validate;

    fn net(variant: &str) -> NetConfig {
        let raw: policy::RawNetConfig = toml::from_str(&format!(
            "high_level = \"{variant}\"\nhigh_level_hidden = [16]\nset_encoder_hidden = [8]\nset_head_hidden = [8]\n"
        ))
        .unwrap();
        raw.validate().unwrap()
    }

    fn learner(net: &NetConfig, agents: usize, seed: u64) -> CpLearner {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        CpLearner::new(net, 151, agents, 8, &mut rng)
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hmaac-gs-ckpt-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn the_writer_saves_what_the_loader_resumes_with_the_adam_step() {
        let dir = temp("resume");
        let net = net("set");
        let mut trained = learner(&net, 3, 1);
        let obs = vec![0.5f32; 151];
        for step in 0..4 {
            trained.coordinate((0, step), &[&obs, &obs]);
            assert!(trained.apply_gradient((0, step), 1, &[0.1; 8]));
        }
        let (writer, sink) = CheckpointWriter::start(&dir, meta(&net, 151, 3)).unwrap();
        sink.offer(Snapshot::of(&trained, 4));
        let report = writer.finish();
        assert_eq!(report.saved, 1, "{report:?}");

        let mut fresh = learner(&net, 3, 2);
        let loaded = load_high_level(&dir, &mut fresh, &net, 151, 3).unwrap();
        assert_eq!(loaded.adam_steps, Some(4));
        assert_eq!(fresh.policy(), trained.policy());
        assert_eq!(fresh.adam().step_count(), 4);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn mismatches_say_what_differs() {
        let dir = temp("bad");
        let flat = net("flat");
        let (writer, sink) = CheckpointWriter::start(&dir, meta(&flat, 151, 2)).unwrap();
        sink.offer(Snapshot::of(&learner(&flat, 2, 1), 0));
        writer.finish();

        let set = net("set");
        let err = load_high_level(&dir, &mut learner(&set, 2, 1), &set, 151, 2).unwrap_err();
        assert!(
            matches!(err, LoadError::Variant { found: "flat", .. }),
            "{err}"
        );
        let err = load_high_level(&dir, &mut learner(&flat, 5, 1), &flat, 151, 5).unwrap_err();
        assert!(matches!(err, LoadError::Agents { found: 2, .. }), "{err}");
        assert!(err.to_string().contains("max_vehicles = 2"), "{err}");
        let mut wide = flat.clone();
        wide.high_level_hidden = vec![32];
        let err = load_high_level(&dir, &mut learner(&wide, 2, 1), &wide, 151, 2).unwrap_err();
        assert!(
            matches!(
                err,
                LoadError::Checkpoint(CheckpointError::ShapeMismatch { .. })
            ),
            "{err}"
        );
        let mut rate = flat.clone();
        rate.gamma = 0.5;
        let err = load_high_level(&dir, &mut learner(&rate, 2, 1), &rate, 151, 2).unwrap_err();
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
        // truncated weights: a clear error, the learner untouched
        let manifest = checkpoint::read_manifest(&dir.join(run::RUN_MANIFEST)).unwrap();
        let weights = dir.join(&manifest.weights_file);
        let bytes = std::fs::read(&weights).unwrap();
        std::fs::write(&weights, &bytes[..bytes.len() - 7]).unwrap();
        let mut l = learner(&flat, 2, 9);
        let before = l.policy().clone();
        let err = load_high_level(&dir, &mut l, &flat, 151, 2).unwrap_err();
        assert!(err.to_string().contains("truncated or corrupt"), "{err}");
        assert_eq!(l.policy(), &before);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
