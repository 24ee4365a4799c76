//! `lab swarm` with real processes on 127.0.0.1 (free ports): the `lab` binary of this build
//! starts the `sitl`, `groundstation` and `onboard` binaries next to it (`cargo build --bins`
//! first; scripts/test does). Each test trains a tiny checkpoint with `lab train` and flies a
//! short episode at a high speed factor.
//!
//! - `one_episode_prints_the_results_as_json_and_leaves_no_child`: p = 0.3, the JSON keys with
//!   sane values, the PNG and JSON files, every child pid gone.
//! - `an_unreachable_cp_still_flies_the_episode`: p = 1.0, nothing reaches the CP, the episode
//!   is flown to the horizon and every child exits cleanly.
//! - `sigint_stops_lab_and_every_child`: SIGINT to lab mid-episode.
//! - `a_sigkilled_lab_takes_every_child_with_it`: SIGKILL to lab mid-episode (no code of lab
//!   runs): the kernel's parent-death signal stops every child within seconds (Linux).
//! - `a_child_dying_mid_episode_is_reported_and_the_others_stopped`: onboard 1 SIGKILLed
//!   mid-episode.
//! - `a_failing_child_is_reported_and_every_child_stopped`: a checkpoint for 2 UAVs flown by 3
//!   (the CP refuses it at start-up).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;

const HORIZON: &str = "10";
// Above about 10 the onboard's wall-clock setpoint stream can trip the offboard-loss failsafe on a
// loaded machine (see `lab::swarm::DEFAULT_SPEED`).
const SPEED: &str = "5";

fn lab() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_lab"))
}

fn siblings_built() {
    let dir = lab().parent().unwrap().to_path_buf();
    for name in ["sitl", "groundstation", "onboard"] {
        assert!(
            dir.join(name).exists(),
            "{} missing: build the binaries first (`cargo build --bins`; scripts/test does)",
            dir.join(name).display()
        );
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lab-swarm-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `lab train --agents N --episodes 1 --horizon 5` into `dir/ckpt`.
fn tiny_checkpoint(dir: &Path, agents: usize) -> PathBuf {
    let ckpt = dir.join("ckpt");
    let out = Command::new(lab())
        .args(["train", "--agents", &agents.to_string(), "--episodes", "1"])
        .args(["--horizon", "5", "--loss", "0.3", "--out"])
        .arg(&ckpt)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    ckpt
}

fn swarm(dir: &Path, ckpt: &Path, vehicles: usize, loss: &str, extra: &[&str]) -> Command {
    let horizon = if extra.contains(&"--horizon") {
        &[][..]
    } else {
        &["--horizon", HORIZON][..]
    };
    let mut cmd = Command::new(lab());
    cmd.args(["swarm", "--vehicles", &vehicles.to_string(), "--loss", loss])
        .args(["--speed", SPEED])
        .args(horizon)
        .arg("--checkpoint")
        .arg(ckpt)
        .arg("--out")
        .arg(dir.join("out"))
        .args(extra)
        .env("RUST_LOG", "lab=debug")
        .env("NO_COLOR", "1");
    cmd
}

fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// `(name, pid)` of every "child started" debug line.
fn started_children(stderr: &str) -> Vec<(String, u32)> {
    stderr
        .lines()
        .filter(|l| l.contains("child started"))
        .filter_map(|l| {
            let name = l.split(" name=").nth(1)?.split(' ').next()?.to_owned();
            let pid = l.split(" pid=").nth(1)?.split(' ').next()?.parse().ok()?;
            Some((name, pid))
        })
        .collect()
}

fn json_of(out: &Output) -> Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "lab swarm failed: {}\nstdout: {stdout}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "exactly one JSON object: {stdout}");
    serde_json::from_str(lines[0]).unwrap()
}

fn assert_children_gone(v: &Value, expected: usize) {
    let children = v["children"].as_array().unwrap();
    assert_eq!(children.len(), expected, "{children:?}");
    for c in children {
        let pid = c["pid"].as_u64().unwrap() as u32;
        assert!(!alive(pid), "child {c} is still running");
        assert_eq!(c["clean"], true, "{c}");
    }
}

#[test]
fn one_episode_prints_the_results_as_json_and_leaves_no_child() {
    siblings_built();
    let dir = temp("json");
    let ckpt = tiny_checkpoint(&dir, 2);
    let out = swarm(&dir, &ckpt, 2, "0.3", &["--json"])
        .env("LAB_CHILD_LOG", "onboard=debug")
        .output()
        .unwrap();
    let v = json_of(&out);
    for key in [
        "explored",
        "collisions",
        "victims",
        "delivered_ratio",
        "vehicles",
        "loss",
        "wall_time_s",
    ] {
        assert!(v.get(key).is_some(), "{key} missing: {v}");
    }
    assert_eq!(v["vehicles"], 2);
    assert_eq!(v["loss"], 0.3);
    assert_eq!(v["steps"], 10, "{v}");
    let explored = v["explored"].as_u64().unwrap();
    assert!((1..=400).contains(&explored), "{v}");
    assert!(v["victims"].as_u64().unwrap() <= v["victims_total"].as_u64().unwrap());
    assert!(v["collisions"].as_u64().is_some());
    let ratio = v["delivered_ratio"].as_f64().unwrap();
    assert!(ratio > 0.3 && ratio < 0.97, "p = 0.3: {v}");
    assert!(v["wall_time_s"].as_f64().unwrap() > 0.0);
    assert_children_gone(&v, 4);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(started_children(&stderr).len(), 4, "{stderr}");
    let png = std::fs::read(dir.join("out/trajectories.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let written: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/swarm.json")).unwrap())
            .unwrap();
    assert_eq!(written["explored"], v["explored"]);
    // the CP started from the checkpoint's flat high_level
    let cp_log = std::fs::read_to_string(dir.join("out/logs/groundstation.log")).unwrap();
    assert!(
        cp_log.contains("started the high-level policy from the checkpoint"),
        "{cp_log}"
    );
    // every onboard's first decision paced by the world is taken on sitl's step 0 (the start,
    // nothing scored yet), and each later one on the world step that just ended
    for i in 0..2 {
        let log = std::fs::read_to_string(dir.join(format!("out/logs/onboard-{i}.log"))).unwrap();
        let paced: Vec<&str> = log
            .lines()
            .filter(|l| l.contains("decision step=") && l.contains("reward="))
            .collect();
        assert!(!paced.is_empty(), "onboard {i}: {log}");
        assert!(
            paced[0].contains("decision step=0 ") && paced[0].contains("reward=0.0"),
            "onboard {i}'s first paced decision: {}",
            paced[0]
        );
        let last = paced.last().unwrap();
        assert!(
            last.contains("decision step=10 "),
            "onboard {i}'s last: {last}"
        );
    }
    // the generated configs load in their processes' loaders
    let configs = dir.join("out/configs");
    groundstation::config::Config::load(Some(&configs.join("groundstation.toml"))).unwrap();
    onboard::config::Config::load(Some(&configs.join("onboard-1.toml"))).unwrap();
    sitl::config::Config::load(Some(&configs.join("sitl.toml"))).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_unreachable_cp_still_flies_the_episode() {
    siblings_built();
    let dir = temp("p1");
    let ckpt = tiny_checkpoint(&dir, 2);
    let out = swarm(&dir, &ckpt, 2, "1.0", &["--json"]).output().unwrap();
    let v = json_of(&out);
    assert_eq!(v["steps"], 10, "{v}");
    assert_eq!(v["delivered_ratio"], 0.0, "{v}");
    assert_eq!(v["cp_observation_delivery"], Value::Null, "{v}");
    assert_children_gone(&v, 4);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Spawns `cmd` with its stderr collected line by line.
fn spawn_collecting(cmd: &mut Command) -> (std::process::Child, Arc<Mutex<String>>) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let text = Arc::new(Mutex::new(String::new()));
    let sink = text.clone();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let mut t = sink.lock().unwrap();
            t.push_str(&line);
            t.push('\n');
        }
    });
    (child, text)
}

fn wait_exit(child: &mut std::process::Child, timeout: Duration) -> std::process::ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("lab did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Starts a long episode and returns once sitl's world is stepping.
fn long_episode(dir: &Path) -> (std::process::Child, Arc<Mutex<String>>) {
    let ckpt = tiny_checkpoint(dir, 2);
    let mut cmd = swarm(dir, &ckpt, 2, "0.3", &["--horizon", "100000"]);
    let (child, stderr) = spawn_collecting(&mut cmd);
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let sitl_log = std::fs::read_to_string(dir.join("out/logs/sitl.log")).unwrap_or_default();
        if sitl_log.contains("the world starts") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the episode never started: {}",
            stderr.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(500));
    (child, stderr)
}

fn signal(pid: u32, signal: nix::sys::signal::Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), signal).unwrap();
}

#[test]
fn sigint_stops_lab_and_every_child() {
    siblings_built();
    let dir = temp("sigint");
    let (mut child, stderr) = long_episode(&dir);
    signal(child.id(), nix::sys::signal::Signal::SIGINT);
    let status = wait_exit(&mut child, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(200));
    let text = stderr.lock().unwrap().clone();
    assert!(!status.success(), "interrupted is a failure: {text}");
    assert!(text.contains("interrupted"), "{text}");
    let children = started_children(&text);
    assert_eq!(children.len(), 4, "{text}");
    for (name, pid) in children {
        assert!(!alive(pid), "{name} (pid {pid}) is still running");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Whether `pid` runs: it exists and is not a zombie (an orphan is reaped by whoever adopted it,
/// and a container's init may never do that).
fn running(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // `pid (comm) S ...`: the state follows the last ')'
    let state = stat
        .rsplit(')')
        .next()
        .and_then(|r| r.split_whitespace().next());
    !matches!(state, Some("Z" | "X"))
}

#[cfg(target_os = "linux")]
#[test]
fn a_sigkilled_lab_takes_every_child_with_it() {
    siblings_built();
    let dir = temp("sigkill");
    let (mut child, stderr) = long_episode(&dir);
    let children = started_children(&stderr.lock().unwrap());
    assert_eq!(children.len(), 4, "{}", stderr.lock().unwrap());
    for (name, pid) in &children {
        assert!(running(*pid), "{name} (pid {pid}) runs before the kill");
    }
    signal(child.id(), nix::sys::signal::Signal::SIGKILL);
    let status = wait_exit(&mut child, Duration::from_secs(10));
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(9)
    );
    let killed = Instant::now();
    let deadline = killed + Duration::from_secs(10);
    loop {
        let left: Vec<&(String, u32)> = children.iter().filter(|(_, p)| running(*p)).collect();
        if left.is_empty() {
            break;
        }
        if Instant::now() > deadline {
            // leave nothing behind for the next test, then fail
            for (_, pid) in &left {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(*pid as i32),
                    nix::sys::signal::Signal::SIGKILL,
                );
            }
            panic!("still running 10 s after lab's SIGKILL: {left:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!(
        "every child gone {:?} after lab's SIGKILL",
        killed.elapsed()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_child_dying_mid_episode_is_reported_and_the_others_stopped() {
    siblings_built();
    let dir = temp("dies");
    let (mut child, stderr) = long_episode(&dir);
    let children = started_children(&stderr.lock().unwrap());
    let (_, victim) = children
        .iter()
        .find(|(n, _)| n == "onboard-1")
        .cloned()
        .unwrap();
    signal(victim, nix::sys::signal::Signal::SIGKILL);
    let status = wait_exit(&mut child, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(200));
    let text = stderr.lock().unwrap().clone();
    assert!(!status.success(), "{text}");
    assert!(
        text.contains("onboard-1") && text.contains("signal 9 before the episode ended"),
        "{text}"
    );
    for (name, pid) in started_children(&text) {
        assert!(!alive(pid), "{name} (pid {pid}) is still running");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_failing_child_is_reported_and_every_child_stopped() {
    siblings_built();
    let dir = temp("fail");
    // trained for 2 UAVs, flown by 3: the CP's flat policy and onboard 2 refuse it
    let ckpt = tiny_checkpoint(&dir, 2);
    let out = swarm(&dir, &ckpt, 3, "0.3", &["--json"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(out.stdout.is_empty(), "no JSON on failure");
    // Both refuse it at start-up; whichever exits first is the one reported.
    let groundstation = stderr.contains("max_vehicles = 3");
    let onboard = stderr.contains("onboard-2") && stderr.contains("vehicle 2 is not one of them");
    assert!(
        stderr.contains("exited with exit 1") && (groundstation || onboard),
        "names the child and the cause: {stderr}"
    );
    let children = started_children(&stderr);
    assert!(!children.is_empty(), "{stderr}");
    for (name, pid) in children {
        assert!(!alive(pid), "{name} (pid {pid}) is still running");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
