//! `lab train --algo hmaac` end to end on a tiny run: the metrics file has its columns and finite
//! values, the chart is a PNG, and the checkpoint loads back with `policy::checkpoint::load`.

use std::path::PathBuf;
use std::process::Command;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lab-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn hmaac_tiny_run_writes_metrics_chart_and_a_loadable_checkpoint() {
    let out = temp_dir("hmaac");
    // 3 episodes of 50 steps: 150 transitions per UAV, so updates start (batch 128) in the last.
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["train", "--algo", "hmaac", "--agents", "2", "--loss", "0.3"])
        .args(["--episodes", "3", "--horizon", "50", "--seed", "7", "--out"])
        .arg(&out)
        .output()
        .expect("run lab");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "lab train failed: {stderr}");
    assert!(stderr.contains("episode 3/3"), "progress line: {stderr}");

    let csv = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let required = [
        "episode",
        "mean_reward_per_agent",
        "explored_cells",
        "victims_found",
        "collisions",
        "uplink_delivery_ratio",
    ];
    assert_eq!(&header[..required.len()], &required);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().expect(v)).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    for (e, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), header.len());
        assert_eq!(row[0], e as f64);
        assert!(
            row[..required.len()].iter().all(|v| v.is_finite()),
            "{row:?}"
        );
        assert!((0.0..=1.0).contains(&row[5]), "delivery ratio {}", row[5]);
        assert!(
            row[5] > 0.4 && row[5] < 0.95,
            "p = 0.3: delivery {}",
            row[5]
        );
    }
    let loss = header
        .iter()
        .position(|h| *h == "mean_critic_loss")
        .expect("loss column");
    assert!(rows[2][loss].is_finite(), "the last episode ran updates");

    let png = std::fs::read(out.join("training.png")).expect("training.png");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");

    let config = lab::config::Config::embedded().expect("embedded config");
    let path = out.join(lab::train::CHECKPOINT_FILE);
    let (actors, high) = lab::train::load_policies(&path, &config, 2).expect("checkpoint loads");
    assert_eq!(actors.len(), 2);
    use policy::Network as _;
    assert_ne!(actors[0].params(), actors[1].params());
    assert!(high.params().iter().all(|p| p.is_finite()));
    // The wrong N is a clear error, not a panic.
    assert!(lab::train::load_policies(&path, &config, 3).is_err());
    let _ = std::fs::remove_dir_all(&out);
}
