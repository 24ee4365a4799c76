//! The deployed stack across two network hosts with a real lossy link between them, instead
//! of sitl's userspace radio: the groundstation in one network namespace, sitl and the
//! vehicles' onboards in another, joined by a veth pair whose two ends each run `tc netem`
//! (30 % of the datagrams dropped, 20 ms +- 5 ms delay, each way; see below for kernels
//! without netem). The onboards send to the
//! CP's address on the other host; nothing between them but the kernel's network stack.
//!
//! The swarm flies one episode (sitl `--results`), the CP's observation delivery is about
//! 0.7, the team explores, and every process exits cleanly (no panic).
//!
//! Where the kernel has no `sch_netem` (the project's VMs: `tc` answers "Specified qdisc kind
//! is unknown", and there are no modules to load), the same 30 % are dropped by an nftables
//! rule in each host's output path to the veth (`numgen random mod 100 < 30 drop`), still in
//! the kernel, without the delay; the test says which it used.
//!
//! The namespaces are private to this test, so fixed ports inside them cannot collide with
//! anything. It needs `ip netns` (root, as on the project's machines and CI) and netem or
//! `nft` (`scripts/test` installs Debian's nftables where it can); elsewhere it prints why it
//! is skipped and passes.

mod common;

use common::{Proc, binary, field};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Vehicles of the swarm.
const VEHICLES: usize = 3;
/// Decision steps of the episode.
const HORIZON: u32 = 30;
/// Datagrams netem drops on each end of the link, percent.
const LOSS_PERCENT: u32 = 30;
/// The CP's UDP port on its host.
const CP_PORT: u16 = 14_600;

/// The `[net]` of the checkpoint and of every process.
const NET: &str = "[net]\nactor_hidden = [32, 32]\ncritic_state_hidden = [16]\n\
critic_action_hidden = [16]\ncritic_hidden = [32]\nhigh_level = \"flat\"\nhigh_level_hidden = [32]\n\
batch_size = 8\nreplay_capacity = 1000\nactor_final_init = 1.0\n";

/// `ip ARGS`, its error output on failure.
fn ip(args: &[&str]) -> Result<(), String> {
    run("ip", args)
}

fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(program)
        .args(args)
        .output()
        .map_err(|e| format!("{program}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// What drops (and delays) the datagrams between the two hosts.
#[derive(Debug)]
enum Shaper {
    /// `tc netem` on both ends of the veth pair: loss and delay.
    Netem,
    /// An nftables rule in each host's output path dropping the same share of UDP datagrams
    /// sent to the veth (`numgen random`), where the kernel has no netem; no delay.
    Nftables {
        /// Why netem could not be set up.
        netem_error: String,
    },
}

/// In namespace `ns`, drops [`LOSS_PERCENT`] % of the UDP datagrams leaving through `dev`.
fn nft_drop(ns: &str, dev: &str) -> Result<(), String> {
    let nft = |args: &[&str]| {
        let mut all = vec!["netns", "exec", ns, "nft"];
        all.extend_from_slice(args);
        run("ip", &all)
    };
    nft(&["add", "table", "inet", "hmaac"])?;
    nft(&[
        "add",
        "chain",
        "inet",
        "hmaac",
        "out",
        "{ type filter hook output priority 0; }",
    ])?;
    let below = LOSS_PERCENT.to_string();
    nft(&[
        "add", "rule", "inet", "hmaac", "out", "oifname", dev, "meta", "l4proto", "udp", "numgen",
        "random", "mod", "100", "<", &below, "drop",
    ])
}

/// Two namespaces joined by a veth pair that loses datagrams; removed on drop.
struct Hosts {
    cp: String,
    uav: String,
    cp_ip: &'static str,
}

impl Hosts {
    fn new() -> Result<(Self, Shaper), String> {
        let id = std::process::id();
        let hosts = Hosts {
            cp: format!("hmaac-cp-{id}"),
            uav: format!("hmaac-uav-{id}"),
            cp_ip: "10.203.0.1",
        };
        ip(&["netns", "add", &hosts.cp])?;
        ip(&["netns", "add", &hosts.uav])?;
        // interface names are at most 15 bytes
        let (a, b) = (format!("hmc{id}"), format!("hmu{id}"));
        ip(&["link", "add", &a, "type", "veth", "peer", "name", &b])?;
        ip(&["link", "set", &a, "netns", &hosts.cp])?;
        ip(&["link", "set", &b, "netns", &hosts.uav])?;
        let ends = [
            (hosts.cp.clone(), a, "10.203.0.1/24"),
            (hosts.uav.clone(), b, "10.203.0.2/24"),
        ];
        for (ns, dev, addr) in &ends {
            ip(&["-n", ns, "addr", "add", addr, "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        let loss = format!("{LOSS_PERCENT}%");
        let netem = |ns: &str, dev: &str| {
            run(
                "ip",
                &[
                    "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "netem",
                    "delay", "20ms", "5ms", "loss", &loss,
                ],
            )
        };
        let shaper = match netem(&ends[0].0, &ends[0].1) {
            Ok(()) => {
                netem(&ends[1].0, &ends[1].1)?;
                Shaper::Netem
            }
            // a kernel built without sch_netem (this project's VMs): the same loss from
            // nftables in each host's output path, without the delay
            Err(netem_error) => {
                for (ns, dev, _) in &ends {
                    nft_drop(ns, dev).map_err(|e| format!("{netem_error}; and {e}"))?;
                }
                Shaper::Nftables { netem_error }
            }
        };
        Ok((hosts, shaper))
    }

    /// `program` run inside namespace `ns`.
    fn command(ns: &str, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]).arg(program);
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // deleting a namespace deletes its end of the veth pair, and with it the other end
        let _ = ip(&["netns", "del", &self.cp]);
        let _ = ip(&["netns", "del", &self.uav]);
    }
}

fn temp() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmaac-netem-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_swarm_flies_across_namespaces_with_netem_dropping_30_percent() {
    let (hosts, shaper) = match Hosts::new() {
        Ok(h) => h,
        Err(why) => {
            eprintln!(
                "skipped: this test needs network namespaces (root, iproute2) and either tc \
                 netem (the kernel's sch_netem) or nftables: {why}"
            );
            return;
        }
    };
    let link = match &shaper {
        Shaper::Netem => format!("tc netem, {LOSS_PERCENT} % loss and 20 +- 5 ms delay each way"),
        Shaper::Nftables { netem_error } => format!(
            "nftables, {LOSS_PERCENT} % loss each way, no delay (no netem here: {netem_error})"
        ),
    };
    eprintln!("netem hosts: the link between the hosts: {link}");
    let dir = temp();
    let ckpt = dir.join("run");
    common::write_checkpoint(&ckpt, VEHICLES, NET);

    let gs_config = dir.join("gs.toml");
    std::fs::write(
        &gs_config,
        format!(
            "max_vehicles = {VEHICLES}\nstep_deadline_ms = 150\n[network]\n\
             bind = \"{}:{CP_PORT}\"\n[checkpoint]\ndir = \"{}\"\n[stats]\n\
             log_interval_steps = 0\n{NET}",
            hosts.cp_ip,
            dir.join("cp").display()
        ),
    )
    .unwrap();
    let stats = dir.join("stats.json");
    let mut cp = Proc::spawn(
        "groundstation",
        Hosts::command(&hosts.cp, &binary("groundstation"))
            .args(["--config", gs_config.to_str().unwrap()])
            .args(["--checkpoint", ckpt.to_str().unwrap()])
            .args(["--stats-out", stats.to_str().unwrap()])
            .env("RUST_LOG", "info"),
    );
    assert!(
        cp.wait_for_line(
            "started the high-level policy from the checkpoint",
            Duration::from_secs(30)
        )
        .is_some(),
        "{}",
        cp.text()
    );

    let sitl_config = dir.join("sitl.toml");
    std::fs::write(
        &sitl_config,
        format!(
            "vehicles = {VEHICLES}\nlayout_seed = \"test:0\"\nnoise_seed = 3\n\
             [task.episode]\nhorizon_steps = {HORIZON}\n[radio]\nenabled = false\n"
        ),
    )
    .unwrap();
    let results = dir.join("episode.json");
    let mut procs = vec![Proc::spawn(
        "sitl",
        Hosts::command(&hosts.uav, &binary("sitl"))
            .args(["--config", sitl_config.to_str().unwrap()])
            .args(["--speed", "2"])
            .args(["--results", results.to_str().unwrap()])
            .arg("--wait-for-offboard"),
    )];
    for i in 0..VEHICLES {
        let config = dir.join(format!("onboard{i}.toml"));
        std::fs::write(
            &config,
            format!(
                "[autopilot]\nurl = \"udpout:127.0.0.1:{}\"\n[cp]\naddress = \"{}:{CP_PORT}\"\n\
                 [flight]\ntakeoff_alt_m = 4.0\nwait_for_simulator = true\n{NET}",
                14580 + i,
                hosts.cp_ip
            ),
        )
        .unwrap();
        procs.push(Proc::spawn(
            &format!("onboard {i}"),
            Hosts::command(&hosts.uav, &binary("onboard"))
                .args(["--config", config.to_str().unwrap()])
                .args(["--vehicle", &i.to_string(), "--pilot", "actor"])
                .args(["--checkpoint", ckpt.to_str().unwrap()]),
        ));
    }

    let deadline = Instant::now() + Duration::from_secs(240);
    while !results.exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(200));
    }
    let logs = |procs: &[Proc]| {
        procs
            .iter()
            .map(|p| p.tail(25))
            .collect::<Vec<_>>()
            .join("\n----\n")
    };
    assert!(
        results.exists(),
        "no episode within 240 s\n{}\nCP:\n{}",
        logs(&procs),
        cp.tail(25)
    );
    let episode: sitl::results::EpisodeResults =
        serde_json::from_str(&std::fs::read_to_string(&results).unwrap()).unwrap();

    let mut onboard_lines = Vec::new();
    for p in procs.iter_mut().rev() {
        let status = p.stop();
        let text = p.text();
        assert!(status.success(), "clean exit: {status}\n{text}");
        assert!(!text.contains("panicked"), "{text}");
        if let Some(line) = text.lines().find(|l| l.contains("onboard stopped")) {
            onboard_lines.push(line.to_owned());
        }
    }
    let status = cp.stop();
    let cp_text = cp.text();
    assert!(status.success(), "CP: {status}\n{cp_text}");
    assert!(!cp_text.contains("panicked"), "{cp_text}");

    // the episode was flown to its horizon, and the team searched
    assert_eq!(
        (episode.steps, episode.vehicles),
        (HORIZON, VEHICLES),
        "{episode:?}"
    );
    let start_cells = episode.explored_per_step.first().copied().unwrap_or(0);
    assert!(
        episode.explored_cells > start_cells,
        "explored {} cells, {start_cells} at the first step",
        episode.explored_cells
    );
    // the CP heard about 70 % of the observations (the link drops 30 %)
    let delivery: Vec<f64> =
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&stats).unwrap())
            .unwrap()
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|u| u.get("delivery_ratio")?.as_f64())
            .collect();
    assert_eq!(delivery.len(), VEHICLES, "{delivery:?}");
    let mean = delivery.iter().sum::<f64>() / delivery.len() as f64;
    assert!(
        (0.55..=0.85).contains(&mean),
        "observation delivery {mean:.3} ({delivery:?}), netem drops {LOSS_PERCENT} %"
    );
    // the CP's coordination reached the UAVs through the same loss
    assert_eq!(onboard_lines.len(), VEHICLES, "{onboard_lines:?}");
    for line in &onboard_lines {
        let sent: f64 = field(line, "observations_sent").unwrap().parse().unwrap();
        let received: f64 = field(line, "coordination_received")
            .unwrap()
            .parse()
            .unwrap();
        assert!(sent > 0.0 && received > 0.0, "{line}");
        assert!(received < sent, "the downlink loses some: {line}");
    }
    eprintln!(
        "netem hosts ({link}): explored {} cells in {HORIZON} steps, CP observation delivery {mean:.3} \
         ({delivery:?}); {}",
        episode.explored_cells,
        onboard_lines
            .iter()
            .map(|l| format!(
                "sent {} / a_c {}",
                field(l, "observations_sent").unwrap_or("?"),
                field(l, "coordination_received").unwrap_or("?")
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    drop(hosts);
    std::fs::remove_dir_all(&dir).unwrap();
}
