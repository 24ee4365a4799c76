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
    if config.net.share_uav_networks {
        // one shared learner: every UAV deploys a copy of the same actor
        assert_eq!(actors[0].params(), actors[1].params());
    } else {
        assert_ne!(actors[0].params(), actors[1].params());
    }
    assert!(high.params().iter().all(|p| p.is_finite()));
    // The wrong N is a clear error, not a panic.
    assert!(lab::train::load_policies(&path, &config, 3).is_err());
    let _ = std::fs::remove_dir_all(&out);
}

fn lab(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(args)
        .output()
        .expect("run lab")
}

fn eval_json(dir: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["eval", "--checkpoint", dir.to_str().expect("utf-8 path")];
    args.extend_from_slice(extra);
    args.push("--json");
    let run = lab(&args);
    assert!(
        run.status.success(),
        "lab eval: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = String::from_utf8(run.stdout).expect("utf-8");
    assert_eq!(text.lines().count(), 1, "one JSON object: {text}");
    serde_json::from_str(&text).expect("JSON")
}

/// Trains `dirs.0` for one 5-step episode (practically untrained) and `dirs.1` for `episodes`
/// 60-step episodes with `config` and `team` (`--agents`, `--loss`, ...), seed 5; then evaluates
/// both on 4 test layouts of 60 steps at `loss`: (explored untrained, explored trained).
fn untrained_and_trained_explored(
    config: &str,
    team: &[&str],
    dirs: (&std::path::Path, &std::path::Path),
    episodes: &str,
    loss: &str,
) -> (f64, f64) {
    for (dir, episodes, horizon) in [(dirs.0, "1", "5"), (dirs.1, episodes, "60")] {
        let mut args = vec!["train", "--config", config];
        args.extend_from_slice(team);
        let out = dir.to_str().expect("utf-8 path");
        args.extend_from_slice(&["--seed", "5", "--episodes", episodes, "--horizon", horizon]);
        args.extend_from_slice(&["--out", out]);
        let run = lab(&args);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let args = [
        "--config",
        config,
        "--episodes",
        "4",
        "--horizon",
        "60",
        "--seed",
        "9",
        "--loss",
        loss,
    ];
    let explored = |dir: &std::path::Path| {
        eval_json(dir, &args)["explored_mean"]
            .as_f64()
            .expect("number")
    };
    (explored(dirs.0), explored(dirs.1))
}

#[test]
fn maac_and_reinforce_train_evaluate_and_resume() {
    for algo in ["maac", "reinforce"] {
        let out = temp_dir(algo);
        let o = out.to_str().expect("utf-8 path");
        let base = [
            "train",
            "--algo",
            algo,
            "--agents",
            "2",
            "--loss",
            "0.3",
            "--horizon",
            "40",
            "--seed",
            "3",
            "--out",
            o,
        ];
        let mut first = base.to_vec();
        first.extend_from_slice(&["--episodes", "2"]);
        let run = lab(&first);
        assert!(
            run.status.success(),
            "{algo}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        // Resume up to 4 episodes: the two missing ones are appended.
        let mut resume = base.to_vec();
        resume.extend_from_slice(&["--episodes", "4", "--resume"]);
        let run = lab(&resume);
        assert!(
            run.status.success(),
            "{algo} resume: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let csv = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
        let episodes: Vec<&str> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(episodes, ["0", "1", "2", "3"], "{algo}: {csv}");
        // Resuming a finished run is refused.
        let run = lab(&resume);
        assert!(!run.status.success());
        assert!(String::from_utf8_lossy(&run.stderr).contains("already holds 4 episodes"));

        let report = eval_json(&out, &["--episodes", "2", "--horizon", "20"]);
        assert_eq!(report["method"], algo);
        assert_eq!(report["agents"], 2);
        for key in [
            "explored_mean",
            "explored_std",
            "collisions_mean",
            "victims_mean",
        ] {
            assert!(
                report[key].as_f64().is_some_and(f64::is_finite),
                "{algo} {key}: {report}"
            );
        }
        // Neither method talks to the CP at test time.
        assert!(report["delivered_ratio"].is_null(), "{report}");
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn eval_refuses_corrupt_and_mismatched_checkpoints_with_a_clear_error() {
    let out = temp_dir("corrupt");
    let o = out.to_str().expect("utf-8 path");
    let run = lab(&[
        "train",
        "--algo",
        "reinforce",
        "--agents",
        "2",
        "--loss",
        "0",
        "--episodes",
        "1",
        "--horizon",
        "5",
        "--out",
        o,
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let at_three = |dir: &str, config: Option<&str>| {
        let mut args = Vec::new();
        if let Some(c) = config {
            args.extend(["--config", c]);
        }
        args.extend([
            "eval",
            "--checkpoint",
            dir,
            "--agents",
            "3",
            "--episodes",
            "1",
        ]);
        lab(&args)
    };
    // the default shares one policy: its run flies any team size
    let run = at_three(o, None);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    // one policy per UAV: only its own team size
    let own_dir = out.join("own");
    let own_config = out.join("own.toml");
    std::fs::create_dir_all(&out).expect("dir");
    std::fs::write(&own_config, "[net]\nshare_uav_networks = false\n").expect("config");
    let (od, oc) = (
        own_dir.to_str().expect("utf-8 path"),
        own_config.to_str().expect("utf-8 path"),
    );
    let run = lab(&[
        "--config",
        oc,
        "train",
        "--algo",
        "reinforce",
        "--agents",
        "2",
        "--loss",
        "0",
        "--episodes",
        "1",
        "--horizon",
        "5",
        "--out",
        od,
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let run = at_three(od, Some(oc));
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("trained for 2 UAVs"));
    // Truncate the weights file the manifest names.
    let weights = std::fs::read_dir(&out)
        .expect("dir")
        .map(|e| e.expect("entry").path())
        .find(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .expect("weights file");
    let bytes = std::fs::read(&weights).expect("weights");
    std::fs::write(&weights, &bytes[..bytes.len() / 2]).expect("truncate");
    let run = lab(&["eval", "--checkpoint", o, "--episodes", "1"]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("lab:") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_short_hmaac_run_explores_clearly_more_than_its_untrained_policy() {
    // Untrained: one 5-step episode never fills a minibatch, so the networks stay as built
    // (the actor's outputs are near 0: the UAVs barely move). The run uses the paper's critic
    // rate without clipping, which learns to move within a few episodes; the defaults (critic
    // 1e-3, clip 1) are slower to start and steadier later (docs/learning.md), too slow for a debug test.
    let untrained = temp_dir("untrained");
    let trained = temp_dir("trained");
    let config = untrained.with_extension("toml");
    std::fs::write(&config, "[net]\ncritic_lr = 5e-3\nmax_grad_norm = 1e6\n").expect("config");
    let config = config.to_str().expect("utf-8 path");
    let (before, after) = untrained_and_trained_explored(
        config,
        &["--algo", "hmaac", "--agents", "3", "--loss", "0.3"],
        (&untrained, &trained),
        "4",
        "0.3",
    );
    assert!(
        after >= 2.0 * before + 10.0,
        "trained HMAAC explored {after} cells, untrained {before}"
    );
    let _ = std::fs::remove_dir_all(&untrained);
    let _ = std::fs::remove_dir_all(&trained);
    let _ = std::fs::remove_file(config);
}

/// The learning ladder, rung 1: one UAV in an empty 10 x 10 area, the discrete shared learner
/// of config/lab.toml (with small networks so a debug build trains it in seconds). Untrained,
/// its argmax move is the same everywhere and it flies into the edge; after 20 short episodes it
/// must sweep a good part of the area. Fails when the discrete learner stops learning.
#[test]
fn ladder_one_uav_in_an_empty_area_learns_to_sweep_it() {
    let untrained = temp_dir("ladder-untrained");
    let trained = temp_dir("ladder-trained");
    let config = untrained.with_extension("toml");
    std::fs::write(
        &config,
        "[task.area]\nrows = 10\ncols = 10\n[task.reward]\ncollision = -10.0\n\
         [world.layout]\nobstacle_density = 0.0\nbuildings = 0\nvictims = 0\n\
         [net]\nshare_uav_networks = true\nupdates_per_step = 1.0\nactor_head = \"gumbel\"\n\
         discrete_actions = 8\ndiscrete_hold = false\nactor_hidden = [64, 64]\n\
         critic_hidden = [64]\nbatch_size = 64\n",
    )
    .expect("config");
    let config = config.to_str().expect("utf-8 path");
    let (before, after) = untrained_and_trained_explored(
        config,
        &["--agents", "1", "--loss", "0"],
        (&untrained, &trained),
        "20",
        "0",
    );
    // measured: 10 cells untrained, 38 trained (of at most 60 in 60 steps)
    assert!(
        after >= 30.0 && after >= 2.0 * before + 10.0,
        "trained explored {after} cells of 100 in 60 steps, untrained {before}"
    );
    for d in [&untrained, &trained] {
        let _ = std::fs::remove_dir_all(d);
    }
    let _ = std::fs::remove_file(config);
}

/// `validation.csv` as `(episode, reward, explored, collisions, kept)` rows.
fn validation_rows(dir: &std::path::Path) -> Vec<(u32, f64, f64, f64, bool)> {
    let text = std::fs::read_to_string(dir.join("validation.csv")).expect("validation.csv");
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().expect(f[i]);
            (
                f[0].parse().expect(f[0]),
                num(1),
                num(2),
                num(3),
                f[5] == "1",
            )
        })
        .collect()
}

#[test]
fn a_validated_run_keeps_its_best_snapshot_and_eval_flies_exactly_that_one() {
    let out = temp_dir("validated");
    let dir = out.to_str().expect("utf-8 path");
    // small networks: what is checked here is the bookkeeping, not the learning
    let config = temp_dir("validated.toml");
    std::fs::write(
        &config,
        "[net]\nactor_hidden = [16]\ncritic_state_hidden = [16]\ncritic_action_hidden = [16]\n\
         critic_hidden = [16]\nhigh_level_hidden = [16]\nbatch_size = 16\n",
    )
    .expect("write config");
    let config = config.to_str().expect("utf-8 path");
    let team = [
        "--config",
        config,
        "--agents",
        "2",
        "--loss",
        "0.3",
        "--seed",
        "3",
        "--horizon",
        "40",
    ];
    let mut args = vec!["train", "--episodes", "9", "--validate-every", "2"];
    args.extend_from_slice(&["--validate-episodes", "3", "--out", dir]);
    args.extend_from_slice(&team);
    let run = lab(&args);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let rows = validation_rows(&out);
    // every second episode and the last
    let episodes: Vec<u32> = rows.iter().map(|r| r.0).collect();
    assert_eq!(episodes, [2, 4, 6, 8, 9]);
    // a row is kept exactly when it beats every earlier one
    let mut best = f64::NEG_INFINITY;
    for r in &rows {
        assert_eq!(r.4, r.1 > best, "{rows:?}");
        best = best.max(r.1);
    }
    let kept = rows.iter().rev().find(|r| r.4).expect("a kept snapshot");
    assert!(
        stdout.contains(&format!("snapshot of episode {}", kept.0)),
        "{stdout}"
    );
    // the run's policy is the kept snapshot, `last/` the newest: `lab eval` on the
    // validation layouts with the run's seed reproduces both rows
    let eval_args = [
        "--config",
        config,
        "--loss",
        "0.3",
        "--horizon",
        "40",
        "--seed",
        "3",
    ];
    let mut on_validation = eval_args.to_vec();
    on_validation.extend_from_slice(&["--layouts", "validation", "--episodes", "3"]);
    let policy = eval_json(&out, &on_validation);
    assert!((policy["explored_mean"].as_f64().unwrap() - kept.2).abs() < 0.01);
    assert!((policy["collisions_mean"].as_f64().unwrap() - kept.3).abs() < 0.01);
    let last_row = rows.last().unwrap();
    let last = eval_json(&out.join("last"), &on_validation);
    assert!((last["explored_mean"].as_f64().unwrap() - last_row.2).abs() < 0.01);

    // --resume continues from last/ and keeps the earlier validations
    let mut resume = vec!["train", "--episodes", "12", "--validate-every", "2"];
    resume.extend_from_slice(&["--validate-episodes", "3", "--resume", "--out", dir]);
    resume.extend_from_slice(&team);
    let run = lab(&resume);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let episodes: Vec<u32> = validation_rows(&out).iter().map(|r| r.0).collect();
    assert_eq!(episodes, [2, 4, 6, 8, 9, 10, 12]);

    // without validation the policy is the last snapshot
    let plain = temp_dir("unvalidated");
    let mut args = vec!["train", "--episodes", "3", "--validate-every", "0", "--out"];
    args.push(plain.to_str().expect("utf-8 path"));
    args.extend_from_slice(&team);
    let run = lab(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(!plain.join("validation.csv").exists());
    let mut on_test = eval_args.to_vec();
    on_test.extend_from_slice(&["--episodes", "2"]);
    assert_eq!(
        eval_json(&plain, &on_test)["explored_mean"],
        eval_json(&plain.join("last"), &on_test)["explored_mean"]
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&plain);
    let _ = std::fs::remove_file(config);
}

/// A kill between a snapshot and the next: `metrics.csv` has rows the snapshot's training does
/// not hold. `--resume` continues from the snapshot's own episode count (in its manifest) and
/// trains those episodes again; a run killed before its first snapshot starts over.
#[test]
fn resume_continues_from_the_snapshots_episode_not_from_the_csv() {
    let out = temp_dir("resume-kill");
    let o = out.to_str().expect("utf-8 path");
    let base = [
        "train",
        "--algo",
        "reinforce",
        "--agents",
        "2",
        "--loss",
        "0.3",
        "--horizon",
        "10",
        "--seed",
        "3",
        "--validate-every",
        "0",
        "--out",
        o,
    ];
    let run_with = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        let run = lab(&args);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        String::from_utf8_lossy(&run.stderr).into_owned()
    };
    let manifest_episodes = || {
        let text = std::fs::read_to_string(out.join("last/checkpoint.json")).expect("manifest");
        let v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
        v["episodes"].as_u64()
    };
    run_with(&["--episodes", "10"]);
    assert_eq!(manifest_episodes(), Some(10));
    // Episodes 10 and 11 were written to metrics.csv, then the run was killed before the next
    // snapshot: rows with a marker no real episode has (9999 cells).
    let csv_path = out.join("metrics.csv");
    let csv = std::fs::read_to_string(&csv_path).expect("metrics.csv");
    let last = csv.lines().last().expect("a row").to_owned();
    let mut fields: Vec<String> = last.split(',').map(str::to_owned).collect();
    let mut text = csv.clone();
    for ep in [10, 11] {
        fields[0] = ep.to_string();
        fields[2] = "9999".to_owned();
        text.push_str(&fields.join(","));
        text.push('\n');
    }
    std::fs::write(&csv_path, text).expect("write metrics.csv");
    let stderr = run_with(&["--episodes", "13", "--resume"]);
    assert!(
        stderr.contains("episodes 11..12 are trained again"),
        "{stderr}"
    );
    let csv = std::fs::read_to_string(&csv_path).expect("metrics.csv");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 13);
    assert!(
        rows.iter().all(|r| r.split(',').nth(2) != Some("9999")),
        "{csv}"
    );
    assert_eq!(manifest_episodes(), Some(13));
    let _ = std::fs::remove_dir_all(&out);

    // Killed before its first snapshot: --resume trains from the first episode.
    std::fs::create_dir_all(&out).expect("out dir");
    let stderr = run_with(&["--episodes", "2", "--resume"]);
    assert!(stderr.contains("holds no checkpoint yet"), "{stderr}");
    assert_eq!(manifest_episodes(), Some(2));
    let _ = std::fs::remove_dir_all(&out);
}

/// A shared learner on small networks (everything else the embedded defaults).
const SMALL_SHARED: &str = r#"
[net]
share_uav_networks = true
updates_per_step = 1.5
actor_head = "gumbel"
discrete_actions = 4
discrete_actor_gradient = "expected"
twin_critics = true
actor_hidden = [32, 32]
critic_state_hidden = [16]
critic_action_hidden = [16]
critic_hidden = [32]
high_level_hidden = [32]
batch_size = 32
"#;

/// The shared learner's updates run on their own thread beside the team's next step
/// (`lab::train::hmaac`'s pipeline); the order is fixed, so a run pinned to one core (the
/// updates in place) writes the same checkpoint, to the byte, as a run on every core.
#[test]
fn a_shared_run_writes_the_same_checkpoint_on_one_core_as_on_all() {
    let train = |name: &str, one_core: bool| {
        let out = temp_dir(name);
        let mut cmd = if one_core {
            let mut c = Command::new("taskset");
            c.args(["--cpu-list", "0"]).arg(env!("CARGO_BIN_EXE_lab"));
            c
        } else {
            Command::new(env!("CARGO_BIN_EXE_lab"))
        };
        // small networks (a debug build), a shared learner with more than one update per
        // step: 4 episodes of 60 steps of 3 UAVs, updates (batch 32) from the first episode on
        let config =
            std::env::temp_dir().join(format!("lab-train-{name}-{}.toml", std::process::id()));
        std::fs::write(&config, SMALL_SHARED).expect("write config");
        let run = cmd
            .arg("--config")
            .arg(&config)
            .args(["train", "--agents", "3", "--loss", "0.3", "--episodes", "4"])
            .args(["--horizon", "60", "--seed", "9"])
            .args(["--validate-every", "100", "--out"])
            .arg(&out)
            .output()
            .expect("run lab (taskset is util-linux's)");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "lab train failed: {stderr}");
        let csv = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
        let weights: Vec<PathBuf> = std::fs::read_dir(&out)
            .expect("run dir")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .collect();
        assert_eq!(weights.len(), 1, "{weights:?}");
        let bytes = std::fs::read(&weights[0]).expect("weights");
        let _ = std::fs::remove_dir_all(&out);
        let _ = std::fs::remove_file(&config);
        (csv, bytes)
    };
    let (csv_all, all) = train("cores-all", false);
    let (csv_one, one) = train("cores-one", true);
    assert!(csv_all.lines().count() == 5, "{csv_all}");
    let loss_col = csv_all
        .lines()
        .next()
        .expect("header")
        .split(',')
        .position(|h| h == "mean_critic_loss")
        .expect("loss column");
    let last = csv_all.lines().last().expect("row");
    let loss: f64 = last
        .split(',')
        .nth(loss_col)
        .expect("loss")
        .parse()
        .expect("number");
    assert!(loss.is_finite(), "the run updated: {last}");
    assert_eq!(csv_all, csv_one, "metrics differ between one core and all");
    assert!(
        all == one,
        "the checkpoints differ between one core and all"
    );
}

/// One model for any team size (the learner issue's item 7): the deployment export of a shared
/// run with the `set` mu_h flies any N in `lab eval`; a flat mu_h, or a run checkpoint whose
/// UAVs each have their own stored actor, is refused with a clear error.
#[test]
fn a_shared_set_run_and_its_export_fly_any_team_size_and_the_others_refuse() {
    let out = temp_dir("any-n");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).expect("temp dir");
    let write = |name: &str, text: &str| {
        let path = out.join(name);
        std::fs::write(&path, text).expect("write config");
        path
    };
    let set = write(
        "set.toml",
        &SMALL_SHARED.replace("[net]", "[net]\nhigh_level = \"set\""),
    );
    let flat = write("flat.toml", SMALL_SHARED);
    let path = |p: &std::path::Path| p.to_str().expect("utf-8 path").to_owned();
    let train_and_export = |config: &std::path::Path, name: &str| {
        let (run, export) = (out.join(name), out.join(format!("{name}-export")));
        for args in [
            vec!["train", "--agents", "3", "--loss", "0.3", "--episodes", "1"],
            vec!["export"],
        ] {
            let mut full = vec!["--config".to_owned(), path(config)];
            full.extend(args.iter().map(|a| (*a).to_owned()));
            if args[0] == "train" {
                full.extend(
                    ["--horizon", "20", "--seed", "3", "--validate-every", "0"].map(String::from),
                );
                full.extend(["--out".to_owned(), path(&run)]);
            } else {
                full.extend([
                    "--checkpoint".to_owned(),
                    path(&run),
                    "--out".to_owned(),
                    path(&export),
                ]);
            }
            let refs: Vec<&str> = full.iter().map(String::as_str).collect();
            let done = lab(&refs);
            assert!(
                done.status.success(),
                "lab {args:?}: {}",
                String::from_utf8_lossy(&done.stderr)
            );
        }
        (run, export)
    };
    let eval = |config: &std::path::Path, dir: &std::path::Path, agents: &str| {
        lab(&[
            "--config",
            &path(config),
            "eval",
            "--checkpoint",
            &path(dir),
            "--agents",
            agents,
            "--episodes",
            "1",
            "--horizon",
            "20",
            "--json",
        ])
    };
    let (set_run, set_export) = train_and_export(&set, "set");
    for n in ["1", "3", "5"] {
        let flown = eval(&set, &set_export, n);
        assert!(
            flown.status.success(),
            "N = {n}: {}",
            String::from_utf8_lossy(&flown.stderr)
        );
        let report: serde_json::Value =
            serde_json::from_slice(&flown.stdout).expect("one JSON object");
        assert_eq!(report["agents"].as_u64(), n.parse().ok(), "{report}");
    }
    // the run checkpoint stores a copy per UAV of the one shared actor: it flies any N too
    let flown = eval(&set, &set_run, "5");
    assert!(
        flown.status.success(),
        "{}",
        String::from_utf8_lossy(&flown.stderr)
    );
    // one learner per UAV: the actors differ, no team size but its own
    let own = write(
        "own.toml",
        &SMALL_SHARED.replace(
            "[net]\nshare_uav_networks = true",
            "[net]\nhigh_level = \"set\"\nshare_uav_networks = false",
        ),
    );
    let (own_run, _) = train_and_export(&own, "own");
    let refused = eval(&own, &own_run, "5");
    assert!(!refused.status.success(), "one actor per UAV");
    assert!(String::from_utf8_lossy(&refused.stderr).contains("trained for 3 UAVs"));
    let (_, flat_export) = train_and_export(&flat, "flat");
    let refused = eval(&flat, &flat_export, "5");
    assert!(!refused.status.success(), "a flat mu_h is for its own N");
    assert!(String::from_utf8_lossy(&refused.stderr).contains("set mu_h"));
    let _ = std::fs::remove_dir_all(&out);
}
