//! Every documented value of every enumerated option walks through `lab check-config`, a short
//! `lab train` of each algorithm and a `lab eval` of the checkpoint it wrote: a documented
//! option can never again pass `check-config` and then panic (issue: the Gumbel head did).
//!
//! Each case changes one key of `config/lab.toml` (the embedded default), with tiny networks so
//! that the updates run within a few steps. The walk covers:
//!
//! - `[net]`: `actor_head` (tanh, gumbel), `high_level` (flat, set), `discrete_hold`,
//!   `discrete_sample`, `gumbel_hard`, `share_uav_networks`, `twin_critics` and
//!   `share_team_map` (true, false each), `discrete_actor_gradient`, `coord_context` (none,
//!   team_map: with `coord_dim = 12`, which it needs);
//! - `[task.observation]`: `channels` (full, obstacles_only, full_coarse), `frame` (world, body);
//! - `[task.action]`: `frame` (world, body);
//! - `[world.layout]`: `scenario` (random, shadow_zones); `[world.kinematics]`:
//!   `collision_response` (stop, fly_on).
//!
//! Values that another key of the shipped config rules out bring the companion value they need
//! ([`COMPANIONS`]): the team map is read from a world-frame explored channel, so the
//! obstacle-only and body-frame observations turn `share_team_map` off; per-UAV learners take
//! one update per step.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The tiny networks every case trains (so a 12-step episode of 2 UAVs runs updates).
const TINY_NET: &[(&str, &str)] = &[
    ("actor_hidden", "[8]"),
    ("critic_state_hidden", "[8]"),
    ("critic_action_hidden", "[8]"),
    ("critic_hidden", "[8]"),
    ("high_level_hidden", "[8]"),
    ("set_encoder_hidden", "[8]"),
    ("set_head_hidden", "[8]"),
    ("batch_size", "4"),
];

/// (table, key, every documented value).
const OPTIONS: &[(&str, &str, &[&str])] = &[
    ("net", "actor_head", &["\"tanh\"", "\"gumbel\""]),
    ("net", "high_level", &["\"flat\"", "\"set\""]),
    ("net", "discrete_hold", &["true", "false"]),
    ("net", "discrete_sample", &["true", "false"]),
    ("net", "gumbel_hard", &["true", "false"]),
    ("net", "share_uav_networks", &["true", "false"]),
    ("net", "twin_critics", &["true", "false"]),
    ("net", "share_team_map", &["true", "false"]),
    ("net", "coord_context", &["\"none\"", "\"team_map\""]),
    (
        "net",
        "discrete_actor_gradient",
        &["\"straight_through\"", "\"expected\""],
    ),
    (
        "task.observation",
        "channels",
        &["\"full\"", "\"obstacles_only\"", "\"full_coarse\""],
    ),
    ("task.observation", "frame", &["\"world\"", "\"body\""]),
    ("task.action", "frame", &["\"world\"", "\"body\""]),
    (
        "world.layout",
        "scenario",
        &["\"random\"", "\"shadow_zones\""],
    ),
    (
        "world.kinematics",
        "collision_response",
        &["\"stop\"", "\"fly_on\""],
    ),
];

/// A (table, key, value) setting.
type Setting = (&'static str, &'static str, &'static str);

/// A setting -> the setting it needs beside the shipped config.
const COMPANIONS: &[(Setting, Setting)] = &[
    (
        ("task.observation", "channels", "\"obstacles_only\""),
        ("net", "share_team_map", "false"),
    ),
    (
        ("task.observation", "frame", "\"body\""),
        ("net", "share_team_map", "false"),
    ),
    (
        ("net", "coord_context", "\"team_map\""),
        ("net", "coord_dim", "12"),
    ),
    // one learner per UAV takes the paper's one update per step: at the shared learner's
    // 0.0625, a MAAC UAV (whose credit grows per step it stores) would not reach one update
    // in this walk's 24 steps
    (
        ("net", "share_uav_networks", "false"),
        ("net", "updates_per_step", "1.0"),
    ),
];

fn lab(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(args)
        .output()
        .expect("run lab")
}

/// `config/lab.toml` with the tiny networks and `table.key = value` on top.
fn write_config(path: &Path, table: &str, key: &str, value: &str) {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/lab.toml");
    let mut doc: toml::Table = std::fs::read_to_string(shipped)
        .expect("config/lab.toml")
        .parse()
        .expect("config/lab.toml parses");
    let mut set = |table: &str, key: &str, value: &str| {
        let mut t = &mut doc;
        for part in table.split('.') {
            t = t
                .entry(part)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("a table");
        }
        let v: toml::Table = format!("v = {value}").parse().expect("a TOML value");
        t.insert(key.to_owned(), v["v"].clone());
    };
    for (k, v) in TINY_NET {
        set("net", k, v);
    }
    set(table, key, value);
    for ((t, k, v), (ct, ck, cv)) in COMPANIONS {
        if (*t, *k, *v) == (table, key, value) {
            set(ct, ck, cv);
        }
    }
    std::fs::write(path, toml::to_string(&doc).expect("TOML")).expect("write config");
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("lab-option-walk-{}-{name}", std::process::id()))
}

#[test]
fn every_documented_option_value_trains_and_evaluates_with_every_algorithm() {
    let mut failures = Vec::new();
    let mut cases = 0;
    for (table, key, values) in OPTIONS {
        for value in *values {
            let tag = format!("{table}.{key}={}", value.trim_matches('"'));
            let config = temp(&format!("{cases}.toml"));
            write_config(&config, table, key, value);
            let c = config.to_str().expect("utf-8 path");
            let check = lab(&["--config", c, "check-config"]);
            if !check.status.success() {
                failures.push(format!(
                    "{tag}: check-config refused a documented value: {}",
                    String::from_utf8_lossy(&check.stderr)
                ));
                continue;
            }
            for algo in ["hmaac", "maac", "reinforce"] {
                cases += 1;
                let out = temp(&format!("{cases}-{algo}"));
                let o = out.to_str().expect("utf-8 path");
                let train = lab(&[
                    "--config",
                    c,
                    "train",
                    "--algo",
                    algo,
                    "--agents",
                    "2",
                    "--loss",
                    "0.3",
                    "--episodes",
                    "2",
                    "--horizon",
                    "12",
                    "--seed",
                    "3",
                    "--out",
                    o,
                ]);
                let eval = train.status.success().then(|| {
                    lab(&[
                        "--config",
                        c,
                        "eval",
                        "--checkpoint",
                        o,
                        "--episodes",
                        "1",
                        "--horizon",
                        "12",
                        "--json",
                    ])
                });
                match eval {
                    None => failures.push(format!(
                        "{tag}, {algo}: train failed: {}",
                        String::from_utf8_lossy(&train.stderr)
                    )),
                    Some(e) if !e.status.success() => failures.push(format!(
                        "{tag}, {algo}: eval failed: {}",
                        String::from_utf8_lossy(&e.stderr)
                    )),
                    Some(e) => {
                        // the learners updated: the last episode's critic (or value) loss is finite
                        let csv =
                            std::fs::read_to_string(out.join("metrics.csv")).unwrap_or_default();
                        let loss = csv
                            .lines()
                            .last()
                            .and_then(|l| l.rsplit(',').next())
                            .and_then(|v| v.parse::<f64>().ok());
                        if !loss.is_some_and(f64::is_finite) {
                            failures.push(format!("{tag}, {algo}: no update ran: {csv}"));
                        }
                        let text = String::from_utf8_lossy(&e.stdout);
                        let json: serde_json::Value =
                            serde_json::from_str(text.trim()).expect("eval JSON");
                        let explored = json["explored_mean"].as_f64().unwrap_or(-1.0);
                        if !(1.0..=400.0).contains(&explored) {
                            failures.push(format!("{tag}, {algo}: explored {explored}"));
                        }
                    }
                }
                let _ = std::fs::remove_dir_all(&out);
            }
            let _ = std::fs::remove_file(&config);
        }
    }
    assert!(cases >= 60, "walked {cases} cases");
    assert!(
        failures.is_empty(),
        "{} of {cases} cases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
