//! The shipped models through the `lab` binary: `models/hmaac-n6` (`models/train.sh`) loads with
//! the embedded config, and on the first three unseen test layouts it explores more than the
//! random walk with fewer collisions (the same layouts, detector noise and seed);
//! `models/hmaac-set-n6` (`models/train-set.sh`, trained with six UAVs) does the same with three.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/hmaac-n6")
}

fn eval(args: &[&str]) -> Value {
    eval_with(&[], args)
}

/// `lab [global...] eval args... --loss 0.3 --episodes 3 --seed 777 --json`.
fn eval_with(global: &[&str], args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(global)
        .arg("eval")
        .args(args)
        .args([
            "--loss",
            "0.3",
            "--episodes",
            "3",
            "--seed",
            "777",
            "--json",
        ])
        .output()
        .expect("run lab eval");
    assert!(
        out.status.success(),
        "lab eval {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn the_shipped_model_beats_the_random_walk_on_test_layouts() {
    let dir = model();
    let hmaac = eval(&["--checkpoint", dir.to_str().expect("utf-8 path")]);
    let walk = eval(&["--baseline", "random", "--agents", "6"]);
    assert_eq!(hmaac["agents"], 6);
    assert_eq!(hmaac["layouts"], "test");
    // Measured when it was shipped: 352.0 against 304.0 cells, 5.0 against 78.3 collisions.
    assert_beats(&hmaac, &walk);
}

/// More than 1.05x the walk's explored cells, and fewer collisions.
fn assert_beats(hmaac: &Value, walk: &Value) {
    let explored = |v: &Value| v["explored_mean"].as_f64().expect("explored_mean");
    let collisions = |v: &Value| v["collisions_mean"].as_f64().expect("collisions_mean");
    assert!(
        explored(hmaac) > 1.05 * explored(walk),
        "explored: model {hmaac} vs random walk {walk}"
    );
    assert!(
        collisions(hmaac) < collisions(walk),
        "collisions: model {hmaac} vs random walk {walk}"
    );
}

#[test]
fn the_any_size_model_trained_with_six_beats_the_random_walk_with_three() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // models/train-set.sh's config: config/lab.toml with the set mu_h
    let text = std::fs::read_to_string(root.join("config/lab.toml")).expect("config/lab.toml");
    assert!(
        text.contains("\n[net]\n"),
        "config/lab.toml has a [net] table"
    );
    let config = std::env::temp_dir().join(format!("lab-set-{}.toml", std::process::id()));
    std::fs::write(
        &config,
        text.replace("\n[net]\n", "\n[net]\nhigh_level = \"set\"\n"),
    )
    .expect("write config");
    let dir = root.join("models/hmaac-set-n6");
    let global = ["--config", config.to_str().expect("utf-8 path")];
    let hmaac = eval_with(
        &global,
        &[
            "--checkpoint",
            dir.to_str().expect("utf-8 path"),
            "--agents",
            "3",
        ],
    );
    let walk = eval(&["--baseline", "random", "--agents", "3"]);
    let _ = std::fs::remove_file(&config);
    assert_eq!(hmaac["agents"], 3);
    // Measured when it was shipped: 297.3 against 183.0 cells, 3.7 against 38.3 collisions.
    assert_beats(&hmaac, &walk);
}
