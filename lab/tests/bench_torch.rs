//! The PyTorch and VMAS baselines of `lab bench --only policy|world` (`lab/bench/torch_policy.py`,
//! `lab/bench/vmas_world.py`): with an interpreter that has torch and vmas (the workspace's
//! `.venv-bench`, made by `scripts/bench-venv`), each script runs for a very short window and
//! prints sane figures; without one the bench reports the reason instead of failing. Speed is
//! never asserted, only that the figures exist, are finite and positive, and describe the sizes
//! asked for.
//!
//! CI has no torch (`scripts/test` does not install it): the first test says so and passes,
//! unless `HMAAC_REQUIRE_TORCH` is set.

use std::path::{Path, PathBuf};
use std::process::Command;

use ::policy::NetConfig;
use lab::bench::{policy, world};
use serde_json::{Map, Value};

/// The default interpreter, when it has torch and vmas; else why not.
fn torch_python() -> Result<PathBuf, String> {
    let python = lab::bench::default_torch_python().ok_or_else(lab::bench::missing_torch_python)?;
    let ok = Command::new(&python)
        .args(["-c", "import torch, vmas"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        Ok(python)
    } else {
        Err(format!("{} has no torch or no vmas", python.display()))
    }
}

fn positive(object: &Map<String, Value>, key: &str) -> f64 {
    let x = object
        .get(key)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{key}: {object:?}"));
    assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    x
}

#[test]
fn the_torch_and_vmas_scripts_print_sane_figures() {
    let python = match torch_python() {
        Ok(python) => python,
        Err(reason) => {
            assert!(
                std::env::var_os("HMAAC_REQUIRE_TORCH").is_none(),
                "HMAAC_REQUIRE_TORCH is set: {reason}"
            );
            eprintln!("skipped: {reason}");
            return;
        }
    };
    let net = NetConfig::default();
    let obs_dim = 155;
    let outcome = policy::torch(
        &python,
        &lab::bench::torch_policy_script(),
        &net,
        obs_dim,
        0.02,
        false,
    );
    let figures = outcome.result.expect("torch_policy.py");
    let actor_us = positive(&figures, "torch_actor_forward_b1_us");
    assert!(actor_us < 1e5, "a batch-1 forward of {actor_us} us");
    positive(&figures, "torch_ddpg_update_round_ms");
    assert_eq!(figures["torch_actor_input_dim"], obs_dim + net.coord_dim);
    assert_eq!(figures["torch_threads"], 1, "{figures:?}");
    assert_eq!(figures["torch_agents"], policy::DEFAULT_AGENTS);
    assert_eq!(figures["torch_batch"], net.batch_size);
    assert!(
        figures["torch_version"]
            .as_str()
            .is_some_and(|v| v.starts_with("2.")),
        "{figures:?}"
    );

    // a short episode, so the window holds a vectorised reset
    let outcome = world::vmas(&python, &lab::bench::vmas_world_script(), 6, 2, 0.02);
    let figures = outcome.result.expect("vmas_world.py");
    let rate = positive(&figures, "vmas_env_steps_per_s");
    positive(&figures, "vmas_step_ms");
    assert!(rate < 1e9, "{rate} env-steps/s");
    assert_eq!(figures["vmas_envs"], world::VMAS_ENVS);
    assert_eq!(figures["vmas_agents"], 6);
    assert_eq!(figures["vmas_scenario"], "simple_spread");
    assert_eq!(figures["torch_threads"], 1, "{figures:?}");
    assert!(
        figures["vmas_measured_resets"]
            .as_u64()
            .is_some_and(|n| n >= 1),
        "{figures:?}"
    );
    assert!(
        figures["vmas_version"]
            .as_str()
            .is_some_and(|v| v.starts_with("1.5")),
        "{figures:?}"
    );
}

fn bench(which: &str, torch_python: &Path) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["bench", "--only", which, "--json", "--seconds", "0.02"])
        .args(["--reps", "1", "--python", "/nonexistent/python3"])
        .arg("--torch-python")
        .arg(torch_python)
        .output()
        .expect("run lab");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "lab bench failed: {stderr}");
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn a_missing_torch_interpreter_is_reported_not_fatal() {
    let missing = Path::new("/nonexistent/torch-python");
    let value = bench("policy", missing);
    assert!(
        value["actor_forward_b1_us"]
            .as_f64()
            .is_some_and(|x| x > 0.0)
    );
    for key in [
        "torch_actor_forward_b1_us",
        "torch_ddpg_update_round_ms",
        "actor_speedup_vs_torch",
        "ddpg_speedup_vs_torch",
    ] {
        assert!(value[key].is_null(), "{key}: {value}");
    }
    let reason = value["torch_error"].as_str().expect("torch_error");
    assert!(reason.contains("/nonexistent/torch-python"), "{reason}");

    let value = bench("world", missing);
    assert!(
        value["world_env_steps_per_s"]
            .as_f64()
            .is_some_and(|x| x > 0.0)
    );
    assert!(value["vmas_env_steps_per_s"].is_null(), "{value}");
    assert!(value["world_speedup_vs_vmas"].is_null(), "{value}");
    let reason = value["vmas_error"].as_str().expect("vmas_error");
    assert!(reason.contains("/nonexistent/torch-python"), "{reason}");
    assert!(
        value.get("torch_error").is_none(),
        "--only world runs VMAS only: {value}"
    );
}

#[test]
fn no_default_interpreter_names_the_venv_and_its_script() {
    let reason = lab::bench::missing_torch_python();
    assert!(reason.contains(".venv-bench"), "{reason}");
    assert!(reason.contains("scripts/bench-venv"), "{reason}");
}
