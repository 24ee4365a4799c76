//! `lab demo` end to end on tiny budgets: it trains the three learners, evaluates the shipped
//! model (six UAVs, the embedded config), them and the random walk, flies the shipped model as
//! the deployed processes in sitl (the sibling binaries of this build; scripts/test builds them
//! first), prints one JSON object and writes its files.

use std::process::Command;

#[test]
fn a_tiny_demo_compares_every_method_and_flies_hmaac_in_sitl() {
    let out = std::env::temp_dir().join(format!("lab-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args([
            "demo",
            "--vehicles",
            "6",
            "--episodes",
            "1",
            "--maac-episodes",
            "1",
        ])
        .args([
            "--reinforce-episodes",
            "1",
            "--eval-episodes",
            "1",
            "--horizon",
            "8",
        ])
        .args(["--speed", "5", "--json", "--out"])
        .arg(&out)
        .output()
        .expect("run lab demo");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "lab demo failed: {stderr}");
    assert!(
        stderr.contains("evaluating the shipped model"),
        "the shipped model fits six UAVs and the embedded config: {stderr}"
    );
    let text = String::from_utf8(run.stdout).expect("utf-8");
    assert_eq!(text.lines().count(), 1, "one JSON object: {text}");
    let report: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let rows = report["rows"].as_array().expect("rows");
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(
        methods,
        [
            "hmaac-model",
            "hmaac",
            "maac",
            "reinforce",
            "random_walk",
            "hmaac-model"
        ]
    );
    assert!(rows[5]["setting"].as_str().unwrap().starts_with("sitl"));
    for r in rows {
        let explored = r["explored"].as_f64().expect("explored");
        assert!((1.0..=400.0).contains(&explored), "{r}");
        assert!(r["collisions"].as_f64().is_some_and(|c| c >= 0.0), "{r}");
    }
    // HMAAC talks over the lossy link in lab and in sitl; the others send nothing at test time.
    for i in [0, 1, 5] {
        let d = rows[i]["delivered_ratio"].as_f64().expect("delivery");
        assert!(d > 0.3 && d < 1.0, "p = 0.3: {d}");
    }
    assert!(rows[2]["delivered_ratio"].is_null());
    for file in [
        "comparison.csv",
        "comparison.json",
        "explored.png",
        "training.png",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    assert!(out.join("swarm").join("trajectories.png").exists());
    let _ = std::fs::remove_dir_all(&out);
}
