//! Checkpoint tests: bit-exact round trip, every error kind, crash leftovers, fuzzed files.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::activation::Activation;
use crate::actor::{Actor, ActorDims};
use crate::adam::AdamConfig;
use crate::critic::{Critic, CriticSizes};
use crate::dense::Init;

/// A fresh directory under the system temp dir, removed on drop.
struct TestDir(PathBuf);

impl TestDir {
    fn new(tag: &str) -> Self {
        static N: AtomicU64 = AtomicU64::new(0);
        let dir = std::env::temp_dir().join(format!(
            "policy-ckpt-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn manifest(&self) -> PathBuf {
        self.0.join("ckpt.json")
    }

    fn files(&self) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(&self.0)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

fn meta() -> CheckpointMeta {
    CheckpointMeta {
        algorithm: "hmaac".to_owned(),
        agents: 3,
        obs_layout_version: 1,
        config_hash: "cafef00d".to_owned(),
    }
}

/// An actor, a critic (both with two Adam steps of state) and a target actor.
struct Nets {
    actor: Actor,
    critic: Critic,
    target: Actor,
    actor_adam: Adam,
    critic_adam: Adam,
}

fn nets(seed: u64, hidden: usize) -> Nets {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dims = ActorDims {
        obs: 6,
        coord: 2,
        action: 3,
    };
    let actor = Actor::new(
        dims,
        &[hidden, hidden],
        Activation::Tanh,
        Init::Torch,
        &mut rng,
    );
    let sizes = CriticSizes {
        state: vec![4],
        action: vec![4],
        trunk: vec![5],
    };
    let critic = Critic::new(6, 3, &sizes, Init::Torch, &mut rng);
    let target = Actor::new(
        dims,
        &[hidden, hidden],
        Activation::Tanh,
        Init::Torch,
        &mut rng,
    );
    let mut n = Nets {
        actor_adam: Adam::for_network(AdamConfig::with_lr(1e-3), &actor),
        critic_adam: Adam::for_network(AdamConfig::with_lr(5e-3), &critic),
        actor,
        critic,
        target,
    };
    if seed == 1 {
        for step in 0..2 {
            let g: Vec<f32> = (0..n.actor.params().len())
                .map(|i| (i as f32 * 0.37 + step as f32).sin())
                .collect();
            n.actor_adam.step(n.actor.params_mut(), &g);
            let g: Vec<f32> = (0..n.critic.params().len())
                .map(|i| (i as f32 * 0.11).cos())
                .collect();
            n.critic_adam.step(n.critic.params_mut(), &g);
        }
    }
    n
}

fn save_nets(path: &Path, n: &Nets) -> Result<(), CheckpointError> {
    save(
        path,
        &meta(),
        &[
            SaveEntry {
                name: "agents.0.actor",
                network: &n.actor,
                optimizer: Some(&n.actor_adam),
            },
            SaveEntry {
                name: "agents.0.critic",
                network: &n.critic,
                optimizer: Some(&n.critic_adam),
            },
            SaveEntry {
                name: "agents.0.target_actor",
                network: &n.target,
                optimizer: None,
            },
        ],
    )
}

fn load_nets(path: &Path, n: &mut Nets, expected: &CheckpointMeta) -> Result<(), CheckpointError> {
    load(
        path,
        expected,
        &mut [
            LoadEntry {
                name: "agents.0.actor",
                network: &mut n.actor,
                optimizer: Some(&mut n.actor_adam),
            },
            LoadEntry {
                name: "agents.0.critic",
                network: &mut n.critic,
                optimizer: Some(&mut n.critic_adam),
            },
            LoadEntry {
                name: "agents.0.target_actor",
                network: &mut n.target,
                optimizer: None,
            },
        ],
    )
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_same(a: &Nets, b: &Nets) {
    assert_eq!(bits(a.actor.params()), bits(b.actor.params()));
    assert_eq!(bits(a.critic.params()), bits(b.critic.params()));
    assert_eq!(bits(a.target.params()), bits(b.target.params()));
    for (x, y) in [
        (&a.actor_adam, &b.actor_adam),
        (&a.critic_adam, &b.critic_adam),
    ] {
        assert_eq!(x.step_count(), y.step_count());
        assert_eq!(bits(x.exp_avg()), bits(y.exp_avg()));
        assert_eq!(bits(x.exp_avg_sq()), bits(y.exp_avg_sq()));
    }
}

fn weights_path(dir: &TestDir) -> PathBuf {
    dir.0
        .join(read_manifest(&dir.manifest()).unwrap().weights_file)
}

#[test]
fn round_trip_is_bit_exact_and_names_are_pytorch_style() {
    let dir = TestDir::new("roundtrip");
    let saved = nets(1, 8);
    save_nets(&dir.manifest(), &saved).unwrap();
    let mut loaded = nets(2, 8);
    load_nets(&dir.manifest(), &mut loaded, &meta()).unwrap();
    assert_same(&saved, &loaded);
    assert_eq!(loaded.actor_adam.step_count(), 2);

    let m = read_manifest(&dir.manifest()).unwrap();
    assert_eq!(m.meta(), meta());
    let actor = m.network("agents.0.actor").unwrap();
    assert_eq!(actor.tensors[0].name, "0.weight");
    assert_eq!(actor.tensors[0].shape, vec![8, 8]);
    assert_eq!(actor.optimizer.as_ref().unwrap().step, 2);
    assert!(
        m.network("agents.0.target_actor")
            .unwrap()
            .optimizer
            .is_none()
    );
    let bytes = fs::read(weights_path(&dir)).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut names = st.names();
    names.sort();
    assert!(names.contains(&"agents.0.actor.0.weight"));
    assert!(names.contains(&"agents.0.critic.trunk.2.bias"));
    assert!(names.contains(&"optim.agents.0.actor.exp_avg.0.weight"));
    assert!(names.contains(&"optim.agents.0.critic.exp_avg_sq.state.0.weight"));
    assert!(
        !names
            .iter()
            .any(|n| n.starts_with("optim.agents.0.target_actor"))
    );
    assert_eq!(
        st.tensor("agents.0.actor.4.weight").unwrap().shape(),
        &[3, 8]
    );

    // Saving again replaces the files: one manifest, one weights file, no temp files.
    save_nets(&dir.manifest(), &nets(3, 8)).unwrap();
    let files = dir.files();
    assert_eq!(files.len(), 2, "{files:?}");
    assert!(files.contains(&"ckpt.json".to_owned()));
}

#[test]
fn load_bytes_reads_what_load_reads_and_checks_the_same() {
    let dir = TestDir::new("bytes");
    let saved = nets(1, 8);
    save_nets(&dir.manifest(), &saved).unwrap();
    let manifest = fs::read(dir.manifest()).unwrap();
    let mut weights = fs::read(weights_path(&dir)).unwrap();
    let load = |n: &mut Nets, weights: &[u8]| {
        load_bytes(
            &dir.manifest(),
            &manifest,
            weights,
            &meta(),
            &mut [
                LoadEntry {
                    name: "agents.0.actor",
                    network: &mut n.actor,
                    optimizer: Some(&mut n.actor_adam),
                },
                LoadEntry {
                    name: "agents.0.critic",
                    network: &mut n.critic,
                    optimizer: Some(&mut n.critic_adam),
                },
            ],
        )
    };
    let mut loaded = nets(2, 8);
    load(&mut loaded, &weights).unwrap();
    assert_eq!(bits(saved.actor.params()), bits(loaded.actor.params()));
    assert_eq!(
        bits(saved.critic_adam.exp_avg()),
        bits(loaded.critic_adam.exp_avg())
    );
    let last = weights.len() - 1;
    weights[last] ^= 1;
    let err = load(&mut nets(2, 8), &weights).unwrap_err();
    assert!(matches!(err, CheckpointError::Corrupt { .. }), "{err}");
    assert!(parse_manifest(&dir.manifest(), b"{").is_err());
}

#[test]
fn missing_files_are_missing_errors() {
    let dir = TestDir::new("missing");
    let mut n = nets(2, 8);
    let err = load_nets(&dir.manifest(), &mut n, &meta()).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Missing { ref path } if path == &dir.manifest()),
        "{err}"
    );
    save_nets(&dir.manifest(), &nets(1, 8)).unwrap();
    let w = weights_path(&dir);
    fs::remove_file(&w).unwrap();
    let err = load_nets(&dir.manifest(), &mut n, &meta()).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Missing { ref path } if path == &w),
        "{err}"
    );
}

#[test]
fn a_manifest_of_no_uavs_is_corrupt_before_anything_is_built() {
    let dir = TestDir::new("no-uavs");
    save_nets(&dir.manifest(), &nets(1, 8)).unwrap();
    let text = fs::read_to_string(dir.manifest()).unwrap();
    let zero = text.replacen(
        &format!("\"agents\": {}", meta().agents),
        "\"agents\": 0",
        1,
    );
    assert_ne!(zero, text, "the manifest names its agents");
    fs::write(dir.manifest(), zero).unwrap();
    let err = read_manifest(&dir.manifest()).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Corrupt { .. }) && err.to_string().contains("`agents` is 0"),
        "{err}"
    );
}

#[test]
fn non_finite_weights_are_refused_naming_the_tensor_and_change_nothing() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let dir = TestDir::new("non-finite");
        let mut saved = nets(1, 8);
        saved.actor.params_mut()[3] = bad;
        save_nets(&dir.manifest(), &saved).unwrap();
        let fresh = nets(2, 8);
        let mut n = nets(2, 8);
        let err = load_nets(&dir.manifest(), &mut n, &meta()).unwrap_err();
        match &err {
            CheckpointError::NonFinite { tensor, .. } => {
                assert!(tensor.starts_with("agents.0.actor."), "{tensor}");
            }
            other => panic!("{bad}: expected NonFinite, got {other}"),
        }
        assert!(err.to_string().contains("non-finite"), "{err}");
        assert_same(&n, &fresh);
    }
}

#[test]
fn only_regular_files_of_bounded_size_are_read() {
    let err = read_manifest(Path::new("/dev/zero")).unwrap_err();
    assert!(err.to_string().contains("not a regular file"), "{err}");
    let dir = TestDir::new("not-regular");
    let err = read_manifest(&dir.0).unwrap_err();
    assert!(err.to_string().contains("not a regular file"), "{err}");
    // A FIFO with no writer would block a plain read forever.
    let fifo = dir.0.join("fifo.json");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.is_ok_and(|s| s.success()) {
        let err = read_manifest(&fifo).unwrap_err();
        assert!(err.to_string().contains("not a regular file"), "{err}");
    }
    // A sparse manifest past the cap is refused from its size, not read.
    let big = dir.0.join("big.json");
    fs::File::create(&big)
        .unwrap()
        .set_len(MAX_MANIFEST_BYTES + 1)
        .unwrap();
    let err = read_manifest(&big).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Corrupt { .. }) && err.to_string().contains("bytes"),
        "{err}"
    );
}

#[test]
fn truncated_and_flipped_files_are_corrupt_errors_and_change_nothing() {
    let dir = TestDir::new("corrupt");
    save_nets(&dir.manifest(), &nets(1, 8)).unwrap();
    let w = weights_path(&dir);
    let good = fs::read(&w).unwrap();
    let manifest = fs::read(dir.manifest()).unwrap();
    let fresh = nets(2, 8);
    let mut n = nets(2, 8);
    let mut cases: Vec<(&str, PathBuf, Vec<u8>)> = vec![
        (
            "truncated weights",
            w.clone(),
            good[..good.len() - 10].to_vec(),
        ),
        ("weights cut inside header", w.clone(), good[..20].to_vec()),
        (
            "truncated manifest",
            dir.manifest(),
            manifest[..manifest.len() / 2].to_vec(),
        ),
        ("empty manifest", dir.manifest(), Vec::new()),
    ];
    for at in [3, 40, good.len() / 2, good.len() - 1] {
        let mut flipped = good.clone();
        flipped[at] ^= 0x10;
        cases.push(("flipped weights byte", w.clone(), flipped));
    }
    for (what, path, bytes) in cases {
        let orig = fs::read(&path).unwrap();
        fs::write(&path, &bytes).unwrap();
        let err = load_nets(&dir.manifest(), &mut n, &meta()).unwrap_err();
        assert!(
            matches!(err, CheckpointError::Corrupt { .. }),
            "{what}: {err}"
        );
        assert!(err.to_string().contains("corrupt"), "{err}");
        assert_same(&n, &fresh);
        fs::write(&path, orig).unwrap();
    }
    load_nets(&dir.manifest(), &mut n, &meta()).unwrap();
}

#[test]
fn wrong_shapes_networks_and_optimiser_state_are_named() {
    let dir = TestDir::new("shapes");
    save_nets(&dir.manifest(), &nets(1, 8)).unwrap();
    let mut wider = nets(2, 9);
    let before = bits(wider.actor.params());
    let err = load_nets(&dir.manifest(), &mut wider, &meta()).unwrap_err();
    match &err {
        CheckpointError::ShapeMismatch {
            network,
            tensor,
            expected,
            found,
            ..
        } => {
            assert_eq!(
                (network.as_str(), tensor.as_str()),
                ("agents.0.actor", "0.weight")
            );
            assert_eq!((expected.as_str(), found.as_str()), ("[9, 8]", "[8, 8]"));
        }
        other => panic!("expected a shape mismatch, got {other}"),
    }
    assert_eq!(
        bits(wider.actor.params()),
        before,
        "a failed load changed the network"
    );

    let mut n = nets(2, 8);
    let err = load(
        &dir.manifest(),
        &meta(),
        &mut [LoadEntry {
            name: "agents.1.actor",
            network: &mut n.actor,
            optimizer: None,
        }],
    )
    .unwrap_err();
    assert!(
        matches!(err, CheckpointError::MissingNetwork { ref network, .. } if network == "agents.1.actor")
    );
    let err = load(
        &dir.manifest(),
        &meta(),
        &mut [LoadEntry {
            name: "agents.0.target_actor",
            network: &mut n.target,
            optimizer: Some(&mut n.actor_adam),
        }],
    )
    .unwrap_err();
    assert!(
        matches!(err, CheckpointError::MissingOptimizer { .. }),
        "{err}"
    );
    // A critic into an actor slot: the first tensor name differs.
    let err = load(
        &dir.manifest(),
        &meta(),
        &mut [LoadEntry {
            name: "agents.0.critic",
            network: &mut n.actor,
            optimizer: None,
        }],
    )
    .unwrap_err();
    assert!(
        matches!(err, CheckpointError::ShapeMismatch { ref found, .. } if found == "absent"),
        "{err}"
    );
}

#[test]
fn layout_version_and_run_identity_mismatches_are_errors() {
    let dir = TestDir::new("meta");
    save_nets(&dir.manifest(), &nets(1, 8)).unwrap();
    let mut n = nets(2, 8);
    let newer = CheckpointMeta {
        obs_layout_version: 2,
        ..meta()
    };
    let err = load_nets(&dir.manifest(), &mut n, &newer).unwrap_err();
    assert!(
        matches!(
            err,
            CheckpointError::LayoutVersion {
                expected: 2,
                found: 1,
                ..
            }
        ),
        "{err}"
    );
    for (expected, field) in [
        (
            CheckpointMeta {
                algorithm: "maac".to_owned(),
                ..meta()
            },
            "algorithm",
        ),
        (
            CheckpointMeta {
                agents: 6,
                ..meta()
            },
            "agents",
        ),
        (
            CheckpointMeta {
                config_hash: "0".to_owned(),
                ..meta()
            },
            "config_hash",
        ),
    ] {
        let err = load_nets(&dir.manifest(), &mut n, &expected).unwrap_err();
        assert!(
            matches!(err, CheckpointError::Mismatch { field: f, .. } if f == field),
            "{err}"
        );
    }
    let text = fs::read_to_string(dir.manifest()).unwrap();
    fs::write(
        dir.manifest(),
        text.replace("\"format_version\": 1", "\"format_version\": 7"),
    )
    .unwrap();
    let err = load_nets(&dir.manifest(), &mut n, &meta()).unwrap_err();
    assert!(
        matches!(err, CheckpointError::FormatVersion { found: 7, .. }),
        "{err}"
    );
}

/// A crash leaves temp files, or new weights without their manifest: the last committed
/// checkpoint still loads, and the next save sweeps the leftovers.
#[test]
fn crash_leftovers_do_not_shadow_the_committed_checkpoint() {
    let dir = TestDir::new("crash");
    let committed = nets(1, 8);
    save_nets(&dir.manifest(), &committed).unwrap();
    fs::write(dir.0.join(".ckpt.tmp-999-0"), b"half a file").unwrap();
    fs::write(dir.0.join("ckpt.0123456789abcdef.safetensors"), b"garbage").unwrap();
    // New weights renamed into place, manifest not yet replaced.
    let newer = nets(3, 8);
    let other = TestDir::new("crash-other");
    save_nets(&other.manifest(), &newer).unwrap();
    let orphan = read_manifest(&other.manifest()).unwrap().weights_file;
    fs::copy(other.0.join(&orphan), dir.0.join(&orphan)).unwrap();

    let mut n = nets(2, 8);
    load_nets(&dir.manifest(), &mut n, &meta()).unwrap();
    assert_same(&n, &committed);

    save_nets(&dir.manifest(), &newer).unwrap();
    let mut want = vec!["ckpt.json".to_owned(), orphan];
    want.sort();
    assert_eq!(dir.files(), want, "leftovers were not swept");
    load_nets(&dir.manifest(), &mut n, &meta()).unwrap();
    assert_same(&n, &newer);
}

#[test]
fn bad_entry_names_are_rejected_before_writing() {
    let dir = TestDir::new("names");
    let n = nets(1, 8);
    for name in ["", "a..b", ".a", "optim.x", "a/b", "sp ace"] {
        let err = save(
            &dir.manifest(),
            &meta(),
            &[SaveEntry {
                name,
                network: &n.actor,
                optimizer: None,
            }],
        )
        .unwrap_err();
        assert!(
            matches!(err, CheckpointError::InvalidEntry { .. }),
            "{name:?}: {err}"
        );
    }
    let twice = SaveEntry {
        name: "a",
        network: &n.actor,
        optimizer: None,
    };
    assert!(matches!(
        save(&dir.manifest(), &meta(), &[twice, twice]),
        Err(CheckpointError::InvalidEntry { .. })
    ));
    assert!(dir.files().is_empty());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Truncating or overwriting any byte of either file never panics; it is an error, or (for a
    /// change the checks cannot see, such as JSON whitespace) a load of the original data.
    #[test]
    fn damaged_files_never_panic(which in 0usize..2, at in 0.0f64..1.0, byte in any::<u8>(), truncate in any::<bool>()) {
        let dir = TestDir::new("fuzz");
        let saved = nets(1, 4);
        save_nets(&dir.manifest(), &saved).unwrap();
        let path = if which == 0 { dir.manifest() } else { weights_path(&dir) };
        let mut bytes = fs::read(&path).unwrap();
        let i = ((bytes.len() - 1) as f64 * at) as usize;
        if truncate { bytes.truncate(i) } else { bytes[i] = byte }
        fs::write(&path, &bytes).unwrap();
        let mut n = nets(2, 4);
        if load_nets(&dir.manifest(), &mut n, &meta()).is_ok() {
            assert_same(&n, &saved);
        }
    }
}
