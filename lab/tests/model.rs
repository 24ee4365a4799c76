//! The shipped model (`models/hmaac-n6`, `models/train.sh`) through the `lab` binary: it loads
//! with the embedded config, and on the first three unseen test layouts it explores more than
//! the random walk with fewer collisions (the same layouts, detector noise and seed).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/hmaac-n6")
}

fn eval(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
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
    let explored = |v: &Value| v["explored_mean"].as_f64().expect("explored_mean");
    let collisions = |v: &Value| v["collisions_mean"].as_f64().expect("collisions_mean");
    // Measured when it was shipped: 348.3 against 304.0 cells, 5.7 against 78.3 collisions.
    assert!(
        explored(&hmaac) > 1.05 * explored(&walk),
        "explored: model {hmaac} vs random walk {walk}"
    );
    assert!(
        collisions(&hmaac) < collisions(&walk),
        "collisions: model {hmaac} vs random walk {walk}"
    );
}
