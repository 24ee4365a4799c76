//! Every file in `config/` loads through the loader of the process it configures (the copper
//! `config_matrix` habit): a shipped config that no longer parses, or a config file nobody loads,
//! fails here.

use std::path::{Path, PathBuf};

mod common;

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config")
}

fn load(path: &Path) -> Result<(), String> {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let outcome = match name {
        "groundstation.toml" => groundstation::config::Config::load(Some(path)).map(drop),
        "onboard.toml" => onboard::config::Config::load(Some(path)).map(drop),
        "lab.toml" | "paper.toml" => lab::config::Config::load(Some(path)).map(drop),
        "sitl.toml" => sitl::config::Config::load(Some(path)).map(drop),
        other => {
            return Err(format!(
                "no loader knows config/{other}; add it to this test"
            ));
        }
    };
    outcome.map_err(|e| e.to_string())
}

#[test]
fn every_config_file_loads() {
    let mut seen = 0;
    let mut entries: Vec<_> = std::fs::read_dir(config_dir())
        .expect("config/ exists")
        .map(|e| e.expect("readable entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.extension().is_some_and(|e| e == "toml") {
            load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            seen += 1;
        }
    }
    assert!(seen >= 4, "expected a config per binary, found {seen}");
}

#[test]
fn a_typo_in_any_config_is_an_error_naming_file_and_key() {
    let dir = std::env::temp_dir().join(format!("hmaac-config-typo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in [
        "groundstation.toml",
        "onboard.toml",
        "lab.toml",
        "sitl.toml",
    ] {
        let original = std::fs::read_to_string(config_dir().join(name)).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, format!("{original}\nnot_a_key = 1\n")).unwrap();
        let err = load(&path).unwrap_err();
        assert!(err.contains("not_a_key"), "{name}: {err}");
        assert!(err.contains(&*path.to_string_lossy()), "{name}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_onboard_ships_the_networks_lab_trains() {
    // a default `lab train` checkpoint loads into the default onboard (its [net] and [task])
    // (the training-only keys, such as share_uav_networks, are the lab's alone)
    let onboard = onboard::config::Config::embedded().unwrap();
    let lab = lab::config::Config::embedded().expect("lab config");
    assert_eq!(onboard.net.deployed(), lab.net.deployed());
    assert_eq!(onboard.task.observation, lab.task.observation);
    assert_eq!(onboard.task.reward, lab.task.reward);
    let gs = groundstation::config::Config::embedded().unwrap();
    assert_eq!(gs.net.actor_head, lab.net.actor_head);
    // the CP sends the team map the lab's UAVs learned to read
    assert_eq!(gs.net.share_team_map, lab.net.share_team_map);
    assert_eq!(gs.net.coord_context, lab.net.coord_context);
}

#[test]
fn the_paper_preset_is_the_code_defaults_and_differs_from_lab_toml_in_the_learner() {
    // config/paper.toml: the paper's reward and per-UAV tanh learners, i.e. the code defaults
    let paper = lab::config::Config::load(Some(&config_dir().join("paper.toml"))).unwrap();
    assert_eq!(paper.task, task::TaskConfig::default());
    assert_eq!(paper.task.reward.collision, -100.0);
    assert_eq!(paper.net, policy::NetConfig::default());
    assert_eq!(paper.net.actor_head, policy::ActorHead::Tanh);
    let lab = lab::config::Config::embedded().unwrap();
    assert_ne!(lab.net, paper.net);
    assert!(lab.net.share_uav_networks && !paper.net.share_uav_networks);
    assert!(lab.net.share_team_map && !paper.net.share_team_map);
    // everything but the learner and the reward weights is the same
    assert_eq!(lab.world, paper.world);
    assert_eq!(lab.link, paper.link);
    assert_eq!(lab.task.observation, paper.task.observation);
}

/// `--check-config` refuses what the start would (the hostile-probe issue's finding 8), once,
/// naming the file and the key: sitl's world that its buildings do not fit, a relay port past
/// 65535 from the command line's offset, the groundstation's `coordination_dim` against its
/// `[net] coord_dim` and a `[checkpoint] dir` that cannot be made (under a file).
#[test]
fn check_config_refuses_what_the_start_would_naming_file_and_key() {
    let dir = std::env::temp_dir().join(format!("config-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let blocker = dir.join("a-file");
    std::fs::write(&blocker, "not a directory").expect("write a file");
    let under_a_file = format!("[checkpoint]\ndir = \"{}/cp\"\n", blocker.display());
    let cases: [(&str, &str, &[&str], &str); 6] = [
        (
            "sitl",
            "[task.area]\nrows = 4\ncols = 4\n[world.layout]\nbuildings = 50\n",
            &[],
            "found no free spot",
        ),
        (
            "sitl",
            "[signing]\nkey_file = \"no-such-dir/lab.key\"\n",
            &[],
            "no-such-dir/lab.key",
        ),
        (
            "sitl",
            "[signing]\nkey_file = \"lab.key\"\nreplay_state_file = \"x\"\n",
            &[],
            "signing.replay_state_file",
        ),
        (
            "sitl",
            "[radio]\nenabled = true\nrelay_port = 60000\n",
            &["--port-offset", "5600"],
            "radio.relay_port",
        ),
        (
            "groundstation",
            "coordination_dim = 4\n",
            &[],
            "coordination_dim",
        ),
        ("groundstation", &under_a_file, &[], "Not a directory"),
    ];
    for (k, (binary, text, args, needle)) in cases.into_iter().enumerate() {
        let file = dir.join(format!("case{k}.toml"));
        std::fs::write(&file, text).expect("write config");
        let out = std::process::Command::new(common::binary(binary))
            .arg("--config")
            .arg(&file)
            .args(args)
            .arg("--check-config")
            .output()
            .expect("run the binary");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{binary} {text:?}: exit 0");
        assert!(
            stderr.contains(&*file.to_string_lossy()),
            "{binary}: the file is named: {stderr}"
        );
        assert_eq!(
            stderr.matches(needle).count(),
            1,
            "{binary}: once: {stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
