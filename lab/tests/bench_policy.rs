//! The NumPy baseline of `lab bench --only policy` (`lab/bench/ddpg_numpy.py`) is the same actor
//! and the same DDPG update as the Rust learner, so the bench's ratios compare like with like.
//!
//! One `UavLearner` with the default sizes (actor 163 -> 256 -> 256 -> 256 -> 3, critic
//! 151 + 3 -> 64 | 64 -> 256 -> 1, minibatch 128) and random weights and replay: Rust's
//! `FrozenActor` output at batch 1, then one `UavLearner::update` (on the minibatch the test
//! draws with a copy of the learner's RNG, so it knows which rows the update used); the same
//! networks, inputs and minibatch go to `ddpg_numpy.py --parity`, and the two are compared.
//!
//! Tolerances: both compute in float32 and differ only in rounding (summation order of the
//! products). Measured: batch-1 actor output 8e-10 (bound 1e-5, as the issue asks), critic loss
//! and mean Q 3e-8 relative (bound 1e-4); after the update actor parameters 2e-8, critic
//! parameters 4e-7 (Adam's first step is about `lr * sign(g)`, so a parameter whose gradient is
//! near zero is sensitive to rounding), target actor 7e-9, updated outputs 2e-8 (bounds 1e-5).
//! An Adam step moves a parameter by up to lr = 1e-3 (actor) or 5e-3 (critic), so a wrong
//! gradient, sign, rate or step order would show up two orders of magnitude above the bounds.
//!
//! Needs Python with numpy: the workspace's `.venv/bin/python` (made by `scripts/test`) or
//! `python3`. Without numpy the test says so and passes, unless `HMAAC_REQUIRE_NUMPY` is set.

use std::process::Command;

use lab::bench::python;
use policy::NetConfig;
use serde_json::Value;

fn numpy_available(python: &std::path::Path) -> bool {
    Command::new(python)
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn floats(value: &Value, key: &str) -> Vec<f64> {
    value[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} missing"))
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect()
}

fn max_deviation(rust: &[f32], numpy: &[f64]) -> f64 {
    assert_eq!(rust.len(), numpy.len(), "lengths differ");
    rust.iter()
        .zip(numpy)
        .map(|(a, b)| (f64::from(*a) - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn numpy_ddpg_matches_the_rust_learner() {
    let python = lab::bench::default_python();
    if !numpy_available(&python) {
        assert!(
            std::env::var_os("HMAAC_REQUIRE_NUMPY").is_none(),
            "{} has no numpy",
            python.display()
        );
        eprintln!("skipped: {} has no numpy", python.display());
        return;
    }
    let net = NetConfig::default();
    let (case, rust) = lab::bench::policy::parity_case(&net, 151, 7);
    let outcome = python::run_json(
        &python,
        &lab::bench::ddpg_numpy_script(),
        &["--parity".to_owned()],
        Some(case.to_string().as_bytes()),
        &[],
    );
    let numpy = Value::Object(outcome.result.expect("ddpg_numpy.py --parity"));

    let b1 = max_deviation(&rust.actor_b1, &floats(&numpy, "actor_b1"));
    eprintln!("batch-1 actor output: max |Rust - NumPy| = {b1:e}");
    assert!(b1 <= 1e-5, "batch-1 actor output: {b1:e}");
    let rel = |a: f32, key: &str| {
        let b = numpy[key].as_f64().expect(key);
        (f64::from(a) - b).abs() / b.abs().max(1e-6)
    };
    let (loss, q) = (
        rel(rust.critic_loss, "critic_loss"),
        rel(rust.actor_q, "actor_q"),
    );
    eprintln!("critic loss, mean Q: relative deviation {loss:e}, {q:e}");
    assert!(
        loss <= 1e-4 && q <= 1e-4,
        "critic loss {loss:e}, mean Q {q:e}"
    );
    for (name, r, key, bound) in [
        ("actor parameters", &rust.actor_params, "actor_params", 1e-5),
        (
            "critic parameters",
            &rust.critic_params,
            "critic_params",
            1e-5,
        ),
        (
            "target actor parameters",
            &rust.target_actor_params,
            "target_actor_params",
            1e-5,
        ),
        (
            "updated actor output",
            &rust.actor_after,
            "actor_after",
            1e-5,
        ),
        (
            "updated critic output",
            &rust.critic_after,
            "critic_after",
            1e-5,
        ),
    ] {
        let d = max_deviation(r, &floats(&numpy, key));
        eprintln!("{name}: max |Rust - NumPy| = {d:e}");
        assert!(d <= bound, "{name}: {d:e} > {bound:e}");
    }
    // the update did move the actor, by far more than the tolerance
    let before: Vec<f64> = case["actor"]
        .as_array()
        .expect("tensors")
        .iter()
        .flat_map(|t| t["data"].as_array().expect("data").clone())
        .map(|v| v.as_f64().expect("number"))
        .collect();
    let moved = max_deviation(&rust.actor_params, &before);
    assert!(moved > 1e-4, "the update moved the actor by only {moved:e}");
}
