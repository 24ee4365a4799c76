//! `lab eval --baseline random|frontier|boustrophedon` end to end through the real binary: each
//! prints one JSON object with its method name and setup; the two planners explore more than
//! the random walk on the same test layouts; the same seed gives the same numbers; `--loss` and
//! `--shadow` reach the frontier team's map exchange; bad arguments are clear errors, never
//! panics.

use std::process::{Command, Output};

use serde_json::Value;

fn lab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(args)
        .output()
        .expect("run lab")
}

/// `lab eval --baseline <baseline> --json <extra>`: the parsed JSON and its raw text.
fn eval(baseline: &str, extra: &[&str]) -> (Value, String) {
    let mut args = vec!["eval", "--baseline", baseline, "--json"];
    args.extend_from_slice(extra);
    let out = lab(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "lab {args:?} failed: {stderr}");
    let stdout = String::from_utf8(out.stdout).expect("utf-8 stdout");
    assert_eq!(stdout.lines().count(), 1, "one JSON line: {stdout}");
    let json: Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("lab {args:?}: not JSON ({e}): {stdout}"));
    (json, stdout)
}

fn num(json: &Value, key: &str) -> f64 {
    json[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {json}"))
}

const SHORT: [&str; 8] = [
    "--agents",
    "3",
    "--episodes",
    "2",
    "--horizon",
    "30",
    "--seed",
    "5",
];

#[test]
fn every_baseline_prints_its_json_report() {
    for (baseline, method) in [
        ("random", "random_walk"),
        ("frontier", "frontier"),
        ("boustrophedon", "boustrophedon"),
    ] {
        let (json, _) = eval(baseline, &SHORT);
        assert_eq!(json["method"], method, "{json}");
        assert_eq!(json["agents"], 3, "{json}");
        assert_eq!(json["episodes"], 2, "{json}");
        assert_eq!(json["seed"], 5, "{json}");
        assert_eq!(json["shadow"], false, "{json}");
        for key in [
            "explored_mean",
            "explored_std",
            "collisions_mean",
            "collisions_std",
            "collisions_uav_mean",
            "victims_mean",
            "reward_mean",
        ] {
            assert!(num(&json, key).is_finite(), "{key} in {json}");
        }
        // 3 UAVs in 30 steps: more than the 3 start cells, at most 3 x 30 cells.
        let explored = num(&json, "explored_mean");
        assert!(explored > 3.0 && explored <= 90.0, "{json}");
        // Only the frontier team talks.
        if baseline == "frontier" {
            let d = num(&json, "delivered_ratio");
            assert!((0.0..=1.0).contains(&d), "{json}");
        } else {
            assert!(json["delivered_ratio"].is_null(), "{json}");
        }
    }
}

#[test]
fn the_planners_explore_more_than_the_random_walk_on_the_same_layouts() {
    let setup = [
        "--agents",
        "4",
        "--episodes",
        "3",
        "--horizon",
        "120",
        "--seed",
        "11",
        "--loss",
        "0.3",
    ];
    let (random, _) = eval("random", &setup);
    let walk = num(&random, "explored_mean");
    for planner in ["frontier", "boustrophedon"] {
        let (json, _) = eval(planner, &setup);
        let explored = num(&json, "explored_mean");
        assert!(
            explored > walk * 1.1,
            "{planner} explored {explored:.1}, random walk {walk:.1}"
        );
    }
}

#[test]
fn the_same_seed_gives_the_same_report() {
    for baseline in ["random", "frontier", "boustrophedon"] {
        let args = [&SHORT[..], &["--loss", "0.3"]].concat();
        let (_, first) = eval(baseline, &args);
        let (_, second) = eval(baseline, &args);
        assert_eq!(first, second, "{baseline}");
    }
    // The random walk's stream is the seed's.
    let (a, _) = eval("random", &SHORT);
    let mut other = SHORT;
    other[7] = "6";
    let (b, _) = eval("random", &other);
    assert_ne!(a["explored_mean"], b["explored_mean"], "{a} vs {b}");
}

#[test]
fn loss_and_shadow_reach_the_frontier_map_exchange() {
    let with_loss = |p: &str| eval("frontier", &[&SHORT[..], &["--loss", p]].concat()).0;
    let clean = with_loss("0");
    assert_eq!(num(&clean, "delivered_ratio"), 1.0, "{clean}");
    assert_eq!(num(&clean, "loss"), 0.0);
    let lossy = with_loss("0.5");
    let d = num(&lossy, "delivered_ratio");
    // 3 UAVs x 30 steps x 2 episodes = 180 uplink messages at p = 0.5.
    assert!((0.3..=0.7).contains(&d), "{lossy}");
    assert_eq!(num(&lossy, "loss"), 0.5);
    let dead = with_loss("1");
    assert_eq!(num(&dead, "delivered_ratio"), 0.0, "{dead}");

    // Shadow zones without other loss: the buildings of the shadow-zone scenario hide some
    // UAVs from the CP.
    let (shadowed, _) = eval(
        "frontier",
        &[
            &SHORT[..],
            &["--loss", "0", "--shadow", "--scenario", "shadow_zones"],
        ]
        .concat(),
    );
    assert_eq!(shadowed["shadow"], true);
    assert!(num(&shadowed, "delivered_ratio") < 1.0, "{shadowed}");

    // The baselines that send nothing do not notice the link.
    for baseline in ["random", "boustrophedon"] {
        let (a, _) = eval(baseline, &[&SHORT[..], &["--loss", "0"]].concat());
        let (b, _) = eval(baseline, &[&SHORT[..], &["--loss", "1"]].concat());
        assert_eq!(a["explored_mean"], b["explored_mean"], "{baseline}");
        assert_eq!(a["collisions_mean"], b["collisions_mean"], "{baseline}");
    }
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    for args in [
        &["eval", "--baseline", "spiral"][..],
        &["eval", "--baseline", "frontier", "--agents", "0"],
        &["eval", "--baseline", "frontier", "--agents", "9999"],
        &["eval", "--baseline", "boustrophedon", "--loss", "1.5"],
        &["eval", "--baseline", "frontier", "--loss", "NaN"],
        &["eval", "--baseline", "frontier", "--episodes", "0"],
        &["eval", "--baseline", "boustrophedon", "--horizon", "0"],
        &[
            "eval",
            "--baseline",
            "random",
            "--checkpoint",
            "/nonexistent",
        ],
    ] {
        let out = lab(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(!stderr.trim().is_empty(), "{args:?}: no message");
    }
    let out = lab(&["eval", "--baseline", "spiral"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    for name in ["random", "frontier", "boustrophedon"] {
        assert!(stderr.contains(name), "possible values listed: {stderr}");
    }
}

#[test]
fn training_and_validation_layouts_are_sets_apart_from_the_test_layouts() {
    let (test, _) = eval("random", &SHORT);
    let mut args = SHORT.to_vec();
    args.push("--training-layouts");
    let (train, _) = eval("random", &args);
    assert_eq!(test["layouts"], "test");
    assert_eq!(train["layouts"], "train");
    // other maps, so other totals (same walk seed, same detector seed)
    assert_ne!(
        (num(&test, "explored_mean"), num(&test, "collisions_mean")),
        (num(&train, "explored_mean"), num(&train, "collisions_mean"))
    );
    let (again, _) = eval("random", &args);
    assert_eq!(num(&again, "explored_mean"), num(&train, "explored_mean"));
    let mut args = SHORT.to_vec();
    args.extend(["--layouts", "validation"]);
    let (validation, _) = eval("random", &args);
    assert_eq!(validation["layouts"], "validation");
    let explored = |r: &serde_json::Value| num(r, "explored_mean");
    assert_ne!(explored(&validation), explored(&test));
    assert_ne!(explored(&validation), explored(&train));
}
