//! The `onboard` binary refuses a checkpoint it cannot fly at start-up: a non-zero exit and one
//! clear line on stderr (no panic, no flight), for each way a checkpoint can be wrong.

use std::path::{Path, PathBuf};
use std::process::Command;

use policy::checkpoint;
use policy::checkpoint::run;
use policy::learner::UavLearner;
use rand::SeedableRng;
use settings::Validate;

const NET: &str = "[net]\nactor_hidden = [16]\ncritic_state_hidden = [8]\ncritic_action_hidden = [8]\n\
critic_hidden = [16]\nhigh_level_hidden = [16]\nbatch_size = 4\nreplay_capacity = 64\n";

/// A run checkpoint of two fresh HMAAC UAVs with the sizes of `net_toml`, as `lab train` names it.
fn write_checkpoint(dir: &Path, net_toml: &str, algorithm: &str) {
    let raw: policy::RawNetConfig = toml::from_str(net_toml.trim_start_matches("[net]\n")).unwrap();
    let net = raw.validate().unwrap();
    let obs_dim = task::ObservationBuilder::new(&task::TaskConfig::default())
        .layout()
        .len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let learners: Vec<UavLearner> = (0..2)
        .map(|_| UavLearner::new(&net, obs_dim, 3, &mut rng))
        .collect();
    let high = policy::learner::CpLearner::new(&net, obs_dim, 2, 8, &mut rng);
    let meta = run::run_meta(
        algorithm,
        &net,
        u32::from(task::observation::LAYOUT_VERSION),
        obs_dim,
        2,
        "",
    );
    std::fs::create_dir_all(dir).unwrap();
    let uavs: Vec<&UavLearner> = learners.iter().collect();
    run::save_hmaac(&dir.join(run::RUN_MANIFEST), &meta, &uavs, &high).unwrap();
}

/// Runs `onboard --pilot actor` and returns (success, stderr).
fn onboard(config: &Path, vehicle: usize, checkpoint: Option<&Path>) -> (bool, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_onboard"));
    cmd.args(["--config", config.to_str().unwrap()])
        .args(["--vehicle", &vehicle.to_string(), "--pilot", "actor"])
        .env("RUST_LOG", "warn");
    if let Some(c) = checkpoint {
        cmd.args(["--checkpoint", c.to_str().unwrap()]);
    }
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn temp() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmaac-onboard-badckpt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_checkpoint_it_cannot_fly_is_a_clear_error_at_start_up() {
    let dir = temp();
    let config = dir.join("onboard.toml");
    // nothing listens on the autopilot port: a good checkpoint would hang waiting, not exit
    std::fs::write(
        &config,
        format!("[autopilot]\nurl = \"udpout:127.0.0.1:9\"\n{NET}"),
    )
    .unwrap();
    let ckpt = dir.join("run");
    write_checkpoint(&ckpt, NET, "hmaac");

    let nothing = dir.join("nothing");
    let cases = [
        (
            "no checkpoint",
            0,
            None,
            "--pilot actor needs a run checkpoint",
        ),
        (
            "vehicle beyond N",
            2,
            Some(ckpt.as_path()),
            "holds 2 UAVs (vehicles 0..2); vehicle 2 is not one of them",
        ),
        (
            "missing directory",
            0,
            Some(nothing.as_path()),
            "does not exist",
        ),
    ];
    for (what, vehicle, checkpoint, expected) in cases {
        let (ok, stderr) = onboard(&config, vehicle, checkpoint);
        assert!(!ok, "{what}: exited 0");
        assert!(stderr.contains(expected), "{what}: {stderr}");
        assert!(!stderr.contains("panicked"), "{what}: {stderr}");
    }

    // sizes of the default config (what lab trains) against this small checkpoint
    let default_net = dir.join("default-net.toml");
    std::fs::write(&default_net, "[autopilot]\nurl = \"udpout:127.0.0.1:9\"\n").unwrap();
    let (ok, stderr) = onboard(&default_net, 0, Some(&ckpt));
    assert!(!ok);
    assert!(
        stderr.contains(
            "`agents.0.actor` tensor `0.weight` is [16, 163] in the file, expected [256, 163]"
        ),
        "{stderr}"
    );

    // another algorithm
    let maac = dir.join("maac");
    write_checkpoint(&maac, NET, "maac");
    let (ok, stderr) = onboard(&config, 0, Some(&maac));
    assert!(
        !ok && stderr.contains("algorithm is maac, expected hmaac"),
        "{stderr}"
    );

    // truncated weights, then a corrupt manifest
    let manifest = checkpoint::read_manifest(&ckpt.join(run::RUN_MANIFEST)).unwrap();
    let weights = ckpt.join(&manifest.weights_file);
    let bytes = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &bytes[..bytes.len() / 3]).unwrap();
    let (ok, stderr) = onboard(&config, 1, Some(&ckpt));
    assert!(!ok && stderr.contains("truncated or corrupt"), "{stderr}");
    std::fs::write(
        ckpt.join(run::RUN_MANIFEST),
        b"{\"format\": \"hmaac-policy-ch",
    )
    .unwrap();
    let (ok, stderr) = onboard(&config, 1, Some(&ckpt));
    assert!(!ok && stderr.contains("truncated or corrupt"), "{stderr}");
    assert!(
        stderr.contains("loading vehicle 1's networks from the checkpoint"),
        "context names the vehicle: {stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
