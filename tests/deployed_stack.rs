//! The deployed stack as real processes on 127.0.0.1 (free ports): `sitl`, `onboard --pilot
//! actor --checkpoint DIR` per UAV, and the `groundstation` started from the same run
//! checkpoint. The checkpoint is written here through the policy crate with the names and
//! metadata `lab train` uses (small networks, so debug builds stay quick).
//!
//! - `onboard_flies_a_checkpoint_actor_and_fine_tunes_its_critic`: one UAV, no CP: it reaches
//!   OFFBOARD, decides every simulator step with the checkpoint's actor, and its critic updates
//!   on its own thread.
//! - `a_killed_cp_resumes_from_its_checkpoint_while_the_uavs_keep_flying`: two UAVs and the CP;
//!   the CP is SIGKILLed mid-episode; the UAVs keep flying on the last `a_c` they hold; the
//!   restarted CP logs that it resumed with the checkpoint's Adam step count, and the UAVs get
//!   fresh coordination actions again.

mod common;

use common::{Proc, binary, field};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use policy::checkpoint;
use policy::checkpoint::run;

/// The `[net]` of every process here (the checkpoint is trained with it).
const NET: &str = "[net]\nactor_hidden = [32, 32]\ncritic_state_hidden = [16]\n\
critic_action_hidden = [16]\ncritic_hidden = [32]\nhigh_level = \"flat\"\nhigh_level_hidden = [32]\n\
batch_size = 8\nreplay_capacity = 1000\n";

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmaac-deployed-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sitl(vehicles: usize, offset: u16) -> Proc {
    Proc::spawn(
        "sitl",
        Command::new(binary("sitl")).args([
            "--vehicles",
            &vehicles.to_string(),
            "--speed",
            "4",
            "--port-offset",
            &offset.to_string(),
        ]),
    )
}

fn onboard(dir: &Path, vehicle: usize, offset: u16, cp_port: u16, checkpoint: &Path) -> Proc {
    let config = dir.join(format!("onboard{vehicle}.toml"));
    std::fs::write(
        &config,
        format!(
            "[autopilot]\nurl = \"udpout:127.0.0.1:{}\"\n[cp]\naddress = \"127.0.0.1:{cp_port}\"\n\
             [flight]\ntakeoff_alt_m = 4.0\n{NET}",
            14580 + vehicle as u16 + offset
        ),
    )
    .unwrap();
    Proc::spawn(
        "onboard",
        Command::new(binary("onboard"))
            .args(["--config", config.to_str().unwrap()])
            .args(["--vehicle", &vehicle.to_string(), "--pilot", "actor"])
            .args(["--checkpoint", checkpoint.to_str().unwrap()])
            .env("RUST_LOG", "info,onboard::runtime=debug"),
    )
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `(decision step, held CP step)` of a debug "decision" line of the onboard runtime.
fn decision(line: &str) -> Option<(u64, Option<String>)> {
    let line = &line[line.find(": decision ")? + ": decision".len()..];
    let step = field(line, "step")?.parse().ok()?;
    let at = line.find(" cp_step=")? + " cp_step=".len();
    let rest = &line[at..];
    let held = rest.split(" reward=").next()?.trim();
    Some((step, (held != "None").then(|| held.to_owned())))
}

#[test]
fn onboard_flies_a_checkpoint_actor_and_fine_tunes_its_critic() {
    let dir = temp("one");
    let ckpt = dir.join("run");
    common::write_checkpoint(&ckpt, 2, NET);
    let offset = hmaac::ports::free_offset(&[14580, 14581, 18570, 18571, 14540, 14541, 14550])
        .expect("free ports");
    let _sitl = sitl(2, offset);
    // vehicle 1 flies agents.1.actor; nothing listens on its CP port
    let mut uav = onboard(&dir, 1, offset, free_udp_port(), &ckpt);
    let loaded = uav.wait_for_line("loaded the actor agents.1.actor", Duration::from_secs(30));
    assert!(loaded.is_some(), "{}", uav.text());
    let deadline = Instant::now() + Duration::from_secs(120);
    while uav.log().iter().filter_map(|(_, l)| decision(l)).count() < 20
        && Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(100));
    }
    let status = uav.stop();
    let log = uav.text();
    assert!(status.success(), "clean exit: {status}\n{log}");
    let stopped = log
        .lines()
        .find(|l| l.contains("onboard stopped"))
        .unwrap_or_else(|| panic!("{log}"));
    assert_eq!(
        field(stopped, "reached_offboard"),
        Some("true"),
        "{stopped}"
    );
    let decisions: u64 = field(stopped, "decisions").unwrap().parse().unwrap();
    assert!(decisions >= 20, "{stopped}");
    let learner = log
        .lines()
        .find(|l| l.contains("learner stopped"))
        .unwrap_or_else(|| panic!("{log}"));
    let updates: u64 = field(learner, "critic_updates").unwrap().parse().unwrap();
    assert!(updates > 0, "the critic fine-tuned: {learner}");
    assert_eq!(
        field(learner, "gradients"),
        Some("0"),
        "no CP, no a_c, no gradient"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_cp_resumes_from_its_checkpoint_while_the_uavs_keep_flying() {
    let dir = temp("two");
    let ckpt = dir.join("run");
    common::write_checkpoint(&ckpt, 2, NET);
    let offset = hmaac::ports::free_offset(&[14580, 14581, 18570, 18571, 14540, 14541, 14550])
        .expect("free ports");
    let cp_port = free_udp_port();
    let cp_dir = dir.join("cp");
    let gs_config = dir.join("gs.toml");
    std::fs::write(
        &gs_config,
        format!(
            "max_vehicles = 2\nstep_deadline_ms = 100\n[network]\nbind = \"127.0.0.1:{cp_port}\"\n\
             [checkpoint]\ndir = \"{}\"\ninterval_steps = 5\n[stats]\nlog_interval_steps = 0\n{NET}",
            cp_dir.display()
        ),
    )
    .unwrap();
    let gs = |extra: &[&str]| {
        Proc::spawn(
            "groundstation",
            Command::new(binary("groundstation"))
                .args(["--config", gs_config.to_str().unwrap()])
                .args(extra)
                .env("RUST_LOG", "info"),
        )
    };
    let _sitl = sitl(2, offset);
    let mut cp = gs(&["--checkpoint", ckpt.to_str().unwrap()]);
    assert!(
        cp.wait_for_line(
            "started the high-level policy from the checkpoint",
            Duration::from_secs(20)
        )
        .is_some(),
        "{}",
        cp.text()
    );
    let mut uavs: Vec<Proc> = (0..2)
        .map(|i| onboard(&dir, i, offset, cp_port, &ckpt))
        .collect();

    // fly until the CP has checkpointed a policy that learned from uploaded gradients
    let manifest = cp_dir.join(run::RUN_MANIFEST);
    let adam_step = |m: &Path| {
        checkpoint::read_manifest(m).ok().and_then(|m| {
            m.network(run::HIGH_LEVEL)
                .and_then(|n| n.optimizer.as_ref())
                .map(|o| o.step)
        })
    };
    let deadline = Instant::now() + Duration::from_secs(150);
    while adam_step(&manifest).is_none_or(|s| s == 0) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(
        adam_step(&manifest).is_some_and(|s| s > 0),
        "a checkpoint with applied gradients\nCP:\n{}\nUAV 0:\n{}",
        cp.text(),
        uavs[0].text()
    );

    // SIGKILL mid-episode: nothing gets to run on the CP's side
    let _ = cp.child.kill();
    let _ = cp.child.wait();
    let killed = Instant::now();
    let saved_step = adam_step(&manifest).unwrap();
    // The outage lasts until every UAV has decided 5 times without its CP (at least 4 s; a
    // loaded machine stretches the decision period in wall time).
    let settled = killed + Duration::from_millis(500);
    let outage_decisions = |u: &Proc| {
        u.log()
            .into_iter()
            .filter(|(t, _)| *t > settled)
            .filter_map(|(_, l)| decision(&l))
            .count()
    };
    let deadline = killed + Duration::from_secs(30);
    while Instant::now() < killed + Duration::from_secs(4)
        || (Instant::now() < deadline && uavs.iter().any(|u| outage_decisions(u) < 5))
    {
        std::thread::sleep(Duration::from_millis(100));
    }
    for (i, u) in uavs.iter_mut().enumerate() {
        assert!(
            u.child.try_wait().unwrap().is_none(),
            "UAV {i} keeps running without its CP\n{}",
            u.text()
        );
    }
    let restarted = Instant::now();
    let cp2 = gs(&[]);
    let resumed = cp2
        .wait_for_line(
            "resumed the high-level policy from its checkpoint",
            Duration::from_secs(20),
        )
        .unwrap_or_else(|| panic!("{}", cp2.text()));
    assert_eq!(
        field(&resumed, "adam_step"),
        Some(saved_step.to_string().as_str()),
        "{resumed}"
    );

    // the UAVs flew on the a_c they held while the CP was down, then get fresh ones again
    for (i, u) in uavs.iter().enumerate() {
        let outage: Vec<(u64, Option<String>)> = u
            .log()
            .into_iter()
            .filter(|(t, _)| *t > settled && *t < restarted)
            .filter_map(|(_, l)| decision(&l))
            .collect();
        assert!(
            outage.len() >= 5,
            "UAV {i} kept deciding: {outage:?}\n{}",
            u.log()
                .into_iter()
                .filter(|(t, _)| *t > killed)
                .take(30)
                .map(|(_, l)| l)
                .collect::<Vec<_>>()
                .join("\n")
        );
        let held = &outage[0].1;
        assert!(held.is_some(), "UAV {i} held an a_c: {outage:?}");
        assert!(
            outage.iter().all(|(_, h)| h == held),
            "UAV {i} flew on the last a_c: {outage:?}"
        );
        let deadline = Instant::now() + Duration::from_secs(30);
        let fresh = loop {
            let newer = u
                .log()
                .into_iter()
                .filter(|(t, _)| *t > restarted)
                .filter_map(|(_, l)| decision(&l))
                .any(|(_, h)| h.is_some() && h != *held);
            if newer || Instant::now() > deadline {
                break newer;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        assert!(
            fresh,
            "UAV {i} gets coordination from the restarted CP\n{}",
            u.text()
        );
    }

    let mut cp2 = cp2;
    for (i, u) in uavs.iter_mut().enumerate() {
        let status = u.stop();
        assert!(status.success(), "UAV {i}: {status}\n{}", u.text());
        let log = u.text();
        let stopped = log.lines().find(|l| l.contains("onboard stopped")).unwrap();
        assert_eq!(
            field(stopped, "reached_offboard"),
            Some("true"),
            "{stopped}"
        );
        let sent: u64 = field(stopped, "gradients_sent").unwrap().parse().unwrap();
        assert!(sent > 0, "UAV {i} uploaded dQ/da_c: {stopped}");
    }
    let status = cp2.stop();
    assert!(status.success(), "CP: {status}\n{}", cp2.text());
    assert!(
        adam_step(&manifest).unwrap() >= saved_step,
        "the shutdown checkpoint continues from the resumed one"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
