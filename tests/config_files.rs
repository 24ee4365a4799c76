//! Every file in `config/` loads through the loader of the process it configures (the copper
//! `config_matrix` habit): a shipped config that no longer parses, or a config file nobody loads,
//! fails here.

use std::path::{Path, PathBuf};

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
        "lab.toml" => lab::config::Config::load(Some(path)).map(drop),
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
    let onboard = onboard::config::Config::embedded().unwrap();
    assert_eq!(
        onboard.net,
        lab::config::Config::embedded().expect("lab config").net
    );
    let lab = lab::config::Config::embedded().unwrap();
    assert_eq!(onboard.task.observation, lab.task.observation);
}
