//! `lab bench --only quad|world|policy|cp --json` run end to end and print one well-formed JSON
//! object. Speed is measured by the bench itself and never asserted here:
//! only that the figures exist, are finite and positive, and that a missing Python is reported
//! rather than fatal.

use std::process::Command;

use serde_json::Value;

fn bench(extra: &[&str]) -> Value {
    bench_json(&["--only", "quad", "--vehicles", "4"], extra)
}

fn bench_json(which: &[&str], extra: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .arg("bench")
        .args(which)
        .args(["--json", "--seconds", "0.05"])
        .args(if extra.contains(&"--reps") {
            &[][..]
        } else {
            &["--reps", "1"][..]
        })
        .args(extra)
        // the PyTorch and VMAS baselines take seconds to start (importing torch); they have
        // their own test, lab/tests/bench_torch.rs
        .args(["--torch-python", "/nonexistent/torch-python"])
        .output()
        .expect("run lab");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "lab bench failed: {stderr}");
    let stdout = String::from_utf8(out.stdout).expect("utf-8 stdout");
    assert_eq!(
        stdout.trim_end().lines().count(),
        1,
        "one JSON line: {stdout}"
    );
    let value: Value = serde_json::from_str(stdout.trim()).expect("JSON on stdout");
    assert!(value.is_object(), "{value}");
    value
}

fn positive(value: &Value, key: &str) -> f64 {
    let x = value[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key}: {value}"));
    assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    x
}

#[test]
fn quad_bench_prints_a_positive_finite_figure() {
    let value = bench(&[]);
    positive(&value, "quad_vehicle_steps_per_s");
    assert_eq!(value["vehicles"], 4);
    assert_eq!(value["physics_hz"], 1000);
    // The NumPy side runs with whatever interpreter the machine has: either a figure and a
    // ratio, or null and a reason.
    if value["numpy_quad_vehicle_steps_per_s"].is_null() {
        assert!(value["numpy_error"].is_string(), "{value}");
    } else {
        positive(&value, "numpy_quad_vehicle_steps_per_s");
        positive(&value, "speedup_vs_numpy");
    }
}

#[test]
fn repetitions_report_the_median_and_its_spread() {
    let value = bench(&["--reps", "3"]);
    assert_eq!(value["reps"], 3, "{value}");
    let median = positive(&value, "quad_vehicle_steps_per_s");
    // three wall-clock timings differ: the spread is reported around the median
    let lo = positive(&value, "quad_vehicle_steps_per_s_min");
    let hi = positive(&value, "quad_vehicle_steps_per_s_max");
    assert!(lo <= median && median <= hi && lo < hi, "{value}");
}

#[test]
fn world_bench_prints_a_positive_finite_figure() {
    let value = bench_json(&["--only", "world"], &[]);
    let env_steps = positive(&value, "world_env_steps_per_s");
    let agent_steps = positive(&value, "world_agent_steps_per_s");
    assert_eq!(value["world_agents"], 6);
    assert!((agent_steps / env_steps - 6.0).abs() < 1e-9, "{value}");
    assert_eq!(value["world_horizon_steps"], 200);
    assert_eq!(value["world_observation_len"], 155);
    positive(&value, "world_measured_wall_s");
    positive(&value, "world_measured_env_steps");
    for phase in ["policy", "step", "reset", "observe"] {
        positive(&value, &format!("world_{phase}_ns_per_env_step"));
    }
    assert!(
        value.get("quad_vehicle_steps_per_s").is_none(),
        "--only world runs the world bench only: {value}"
    );
    // --agents changes the team.
    let value = bench_json(&["--only", "world", "--agents", "2"], &[]);
    assert_eq!(value["world_agents"], 2);
    positive(&value, "world_env_steps_per_s");
}

#[test]
fn policy_bench_prints_its_keys() {
    let value = bench_json(&["--only", "policy"], &[]);
    positive(&value, "actor_forward_b1_us");
    positive(&value, "ddpg_update_round_ms");
    positive(&value, "ddpg_update_round_2threads_ms");
    assert_eq!(value["actor_input_dim"], 163);
    assert_eq!(value["critic_state_dim"], 155);
    assert_eq!(value["action_dim"], 3);
    assert_eq!(value["ddpg_agents"], 6);
    assert_eq!(value["ddpg_batch_size"], 128);
    if value["numpy_ddpg_update_round_ms"].is_null() {
        assert!(value["numpy_policy_error"].is_string(), "{value}");
    } else {
        for key in [
            "numpy_actor_forward_b1_us",
            "numpy_ddpg_update_round_ms",
            "actor_speedup_vs_numpy",
            "ddpg_speedup_vs_numpy",
        ] {
            positive(&value, key);
        }
    }
    assert!(value.get("world_env_steps_per_s").is_none(), "{value}");
    // a missing interpreter is a reason, not a failure
    let value = bench_json(
        &["--only", "policy", "--python", "/nonexistent/python3"],
        &[],
    );
    positive(&value, "ddpg_update_round_ms");
    assert!(value["numpy_ddpg_update_round_ms"].is_null(), "{value}");
    let reason = value["numpy_policy_error"].as_str().expect("reason");
    assert!(reason.contains("/nonexistent/python3"), "{reason}");
}

#[test]
fn cp_bench_prints_its_keys() {
    let value = bench_json(&["--only", "cp"], &[]);
    for prefix in ["cp", "cp_grad", "cp_n6"] {
        for key in [
            "step_p50_us",
            "step_p99_us",
            "step_max_us",
            "coordinate_p50_us",
            "roundtrip_p50_us",
            "steps",
        ] {
            positive(&value, &format!("{prefix}_{key}"));
        }
        let p50 = positive(&value, &format!("{prefix}_step_p50_us"));
        let p99 = positive(&value, &format!("{prefix}_step_p99_us"));
        let p999 = positive(&value, &format!("{prefix}_step_p999_us"));
        let max = positive(&value, &format!("{prefix}_step_max_us"));
        assert!(p50 <= p99 && p99 <= p999 && p999 <= max, "{value}");
        // the lab binary counts the CP thread's heap allocations per step (the steady state
        // may need none, so a number, not necessarily positive)
        let allocs = value[format!("{prefix}_allocs_per_step")]
            .as_f64()
            .expect("allocations counted");
        assert!(allocs >= 0.0 && allocs.is_finite(), "{value}");
        // the actions go out first; the team map (the embedded config shares it) after them
        let broadcast = positive(&value, &format!("{prefix}_broadcast_p50_us"));
        assert!(broadcast >= p50, "{value}");
        let cores = &value[format!("{prefix}_cores")];
        assert!(cores.is_null() || cores["cp"] != cores["uavs"], "{value}");
        // page faults per step are counted where /proc exists
        if let Some(minor) = value[format!("{prefix}_minor_faults_per_step")].as_f64() {
            assert!(minor >= 0.0 && minor.is_finite(), "{value}");
        }
        assert_eq!(value[format!("{prefix}_unanswered_steps")], 0, "{value}");
        assert_eq!(value[format!("{prefix}_high_level")], "set", "{value}");
        // CPU use is a percentage of one core where /proc exists
        if let Some(cpu) = value[format!("{prefix}_cpu_percent")].as_f64() {
            assert!((0.0..=100.0).contains(&cpu), "{value}");
        }
    }
    assert_eq!(value["cp_uavs"], 200);
    assert_eq!(value["cp_grad_uavs"], 200);
    assert_eq!(value["cp_n6_uavs"], 6);
    // an action and a team-map block per UAV per step
    assert_eq!(value["cp_datagrams_per_step"], 400.0, "{value}");
    assert_eq!(value["cp_n6_datagrams_per_step"], 12.0, "{value}");
    // the gradient run uploads one per UAV per step, and the CP takes them
    let sent = positive(&value, "cp_grad_gradients_sent");
    let applied = positive(&value, "cp_grad_gradients_applied");
    let dropped = value["cp_grad_gradients_dropped"]
        .as_f64()
        .expect("dropped count");
    assert!(applied + dropped <= sent, "{value}");
    assert!(value.get("cp_gradients_sent").is_none(), "{value}");
    assert!(value.get("actor_forward_b1_us").is_none(), "{value}");
}

#[test]
fn a_missing_python_is_reported_not_fatal() {
    let value = bench(&["--python", "/nonexistent/python3"]);
    positive(&value, "quad_vehicle_steps_per_s");
    assert!(value["numpy_quad_vehicle_steps_per_s"].is_null(), "{value}");
    assert!(value["speedup_vs_numpy"].is_null(), "{value}");
    let reason = value["numpy_error"].as_str().expect("numpy_error string");
    assert!(reason.contains("/nonexistent/python3"), "{reason}");
}

#[test]
fn trace_json_prints_the_trajectory() {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args([
            "bench",
            "--only",
            "quad",
            "--vehicles",
            "2",
            "--trace-json",
            "20",
        ])
        .output()
        .expect("run lab");
    assert!(out.status.success());
    let value: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let rows = value["trace"].as_array().expect("trace rows");
    assert_eq!(rows.len(), 4); // steps 10 and 20, two vehicles each
    assert_eq!(
        rows[0].as_array().map(Vec::len),
        value["columns"].as_array().map(Vec::len)
    );
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    for args in [
        &["bench", "--seconds", "-1"][..],
        &["bench", "--seconds", "NaN"],
        &["bench", "--vehicles", "0"],
        &["bench", "--only", "world", "--agents", "0"],
        &["bench", "--only", "world", "--agents", "201"],
        &["bench", "--only", "nosuch"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_lab"))
            .args(args)
            .output()
            .expect("run lab");
        assert!(!out.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn train_bench_prints_both_learners_and_their_ratio() {
    let config = std::env::temp_dir().join(format!("lab-bench-train-{}.toml", std::process::id()));
    std::fs::write(
        &config,
        "[task.episode]\nhorizon_steps = 6\n[net]\nshare_uav_networks = true\n\
         updates_per_step = 3.0\nactor_hidden = [8]\ncritic_hidden = [8]\nbatch_size = 4\n",
    )
    .expect("config");
    let value = bench_json(
        &["--only", "train", "--agents", "2"],
        &["--config", config.to_str().expect("utf-8 path")],
    );
    let d = positive(&value, "train_agent_steps_per_s");
    let p = positive(&value, "paper_train_agent_steps_per_s");
    let ratio = positive(&value, "train_speedup_vs_paper");
    assert!((ratio - d / p).abs() < 1e-9 * ratio.max(1.0), "{value}");
    assert!(positive(&value, "train_agent_steps_per_s_min") <= d);
    assert!(positive(&value, "train_agent_steps_per_s_max") >= d);
    assert_eq!(value["train_agents"], 2, "{value}");
    assert!(value.get("quad_vehicle_steps_per_s").is_none(), "{value}");
    let _ = std::fs::remove_file(config);
}
