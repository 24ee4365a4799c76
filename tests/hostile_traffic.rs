//! Hostile traffic against the deployed stack (issue #7): real processes on 127.0.0.1 (free
//! ports) — `sitl` with its radio on (p = 0), the `groundstation`, and `onboard --pilot actor`
//! per UAV, flying — while a hostile socket sends to every UDP port the stack holds: each
//! vehicle's API and GCS links, the radio's relay ports (UAV side) and its CP-side sockets, the
//! CP's port, and both sockets of every onboard (autopilot link and CP link). Which ports exist
//! is read from `/proc`, so a socket added later without hostile coverage fails the test.
//!
//! What goes out (seeded): random bytes (up to 60 KB datagrams), MAVLink 2 frames with a broken
//! CRC, unknown message ids (CRC over a made-up CRC_EXTRA), oversized HMAAC payloads with a valid
//! CRC, MAVLink 1 frames, truncated frames, and a flood of a few thousand datagrams as fast as
//! the socket takes them; with signing on (second test), unsigned, wrongly signed and stale-signed
//! HMAAC frames too.
//!
//! Each onboard's autopilot link also gets well-formed frames in its autopilot's name (system
//! i + 1, component 1) from the hostile socket: it must drop them, since they do not come from
//! its peer, and count them as `autopilot_foreign`.
//!
//! What must hold: every process keeps working (the onboards keep deciding on the simulator's
//! steps with fresh coordination from the CP, the CP keeps running steps, HEARTBEATs keep
//! arriving on the GCS port), nobody answers the hostile socket, everybody exits 0 on SIGTERM
//! with no panic, and each process's rejected-frame counter at exit lies between what the paced
//! part of the traffic must have produced and what all of it could (the flood may be dropped by
//! the kernel). The expected counts come from a local `msg::codec::Decoder` configured as the
//! receiver's.

mod common;

use common::{Proc, binary, field, num};
use std::collections::{BTreeMap, BTreeSet};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use msg::codec::{Decoder, Encoder};
use msg::dialect::hmaac::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot,
};
use msg::grid::PackedGrid;
use msg::ids::{Target, VehicleId};
use msg::onboard_to_ground::Observation;
use msg::signing::{
    FixedSigningClock, Signer, SigningKey, SigningTimestamp, SystemSigningClock, Verifier,
};
use msg::{HmaacMessage, MavMessage, Message};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The two tests share two cores: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// The `[net]` of every process here (the checkpoint is written with it).
const NET: &str = "[net]\nactor_hidden = [32, 32]\ncritic_state_hidden = [16]\n\
critic_action_hidden = [16]\ncritic_hidden = [32]\nhigh_level = \"flat\"\nhigh_level_hidden = [32]\n\
batch_size = 8\nreplay_capacity = 1000\n";

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmaac-hostile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A `local_port=Some(P)` field.
fn local_port(line: &str) -> u16 {
    field(line, "local_port")
        .and_then(|v| v.strip_prefix("Some(")?.strip_suffix(')')?.parse().ok())
        .unwrap_or_else(|| panic!("no local port in {line}"))
}

/// Every UDP port process `pid` holds a socket on (from `/proc`; Linux only).
fn udp_ports(pid: u32) -> BTreeSet<u16> {
    let mut inodes = BTreeSet::new();
    for entry in std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .flatten()
    {
        if let Ok(target) = std::fs::read_link(entry.path()) {
            let t = target.to_string_lossy();
            if let Some(inode) = t.strip_prefix("socket:[").and_then(|r| r.strip_suffix(']')) {
                inodes.insert(inode.to_owned());
            }
        }
    }
    let mut ports = BTreeSet::new();
    for table in ["/proc/net/udp", "/proc/net/udp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for row in text.lines().skip(1) {
            let cols: Vec<&str> = row.split_whitespace().collect();
            if cols.len() > 9 && inodes.contains(cols[9]) {
                let port = cols[1].rsplit(':').next().unwrap();
                ports.insert(u16::from_str_radix(port, 16).unwrap());
            }
        }
    }
    ports
}

/// How a receiver judges frames: like the autopilot links (MAVLink 1 accepted) or like the CP
/// link (MAVLink 2 only, signed when a key is set).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Judge {
    Autopilot,
    CpLink,
}

/// Where rejections are counted: which process's exit line, which counter.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Counter {
    Sitl,
    Cp,
    OnboardAutopilot(usize),
    OnboardCp(usize),
}

struct Target_ {
    port: u16,
    judge: Judge,
    counter: Counter,
    /// Bytes of a datagram the receiver reads (the rest is cut off by the socket).
    limit: usize,
    /// Signed-looking HMAAC frames go here (not to the radio's relay ports: the simulated radio
    /// takes the last sender of well-formed frames for the onboard and has no key to tell).
    signing_extras: bool,
}

/// The seeded hostile datagrams for one kind of receiver; with `key`, signed-looking HMAAC frames
/// (unsigned, another key, a stale timestamp) too.
fn battery(rng: &mut ChaCha8Rng, judge: Judge, key: Option<&SigningKey>) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = Encoder::new(77, 1);
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let command = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    // random bytes, a few of them big
    for _ in 0..40 {
        let len = rng.random_range(1..300);
        out.push((0..len).map(|_| rng.random()).collect());
    }
    for len in [1500, 9000, 60_000] {
        out.push((0..len).map(|_| rng.random()).collect());
    }
    // valid-looking MAVLink 2 frames with a wrong CRC
    for i in 0..30 {
        let mut f = enc.encode(if i % 2 == 0 { &heartbeat } else { &command });
        let at = f.len() - 1 - (i % 2);
        f[at] ^= rng.random_range(1..=255u8);
        out.push(f);
    }
    // unknown message ids, CRC over a made-up CRC_EXTRA
    for i in 0..30u32 {
        let id = 0x0A_BC00 + i;
        assert!(MavMessage::default_message_from_id(id).is_none());
        let len = rng.random_range(0..40u8);
        let mut f = vec![0xFD, len, 0, 0, i as u8, 77, 1];
        f.extend_from_slice(&id.to_le_bytes()[..3]);
        f.extend((0..len).map(|_| rng.random_range(0..0xF0u8)));
        let crc = msg::calculate_crc(&f[1..], 0x42);
        f.extend_from_slice(&crc.to_le_bytes());
        out.push(f);
    }
    // oversized HMAAC payloads with a valid CRC (the real CRC_EXTRA)
    let short: Vec<u32> = (61_000..=61_006)
        .filter(|&id| msg::message::hmaac_max_payload(id).is_some_and(|m| m < 255))
        .collect();
    assert!(!short.is_empty());
    for i in 0..20u8 {
        let id = short[usize::from(i) % short.len()];
        let max = msg::message::hmaac_max_payload(id).unwrap();
        let len = rng.random_range(max + 1..=255) as u8;
        let mut f = vec![0xFD, len, 0, 0, i, 77, 1];
        f.extend_from_slice(&id.to_le_bytes()[..3]);
        f.extend((0..len).map(|_| rng.random_range(0..0xF0u8)));
        let crc = msg::calculate_crc(&f[1..], MavMessage::extra_crc(id));
        f.extend_from_slice(&crc.to_le_bytes());
        out.push(f);
    }
    // MAVLink 1 frames: a broken CRC everywhere; valid ones only where MAVLink 1 is refused (an
    // autopilot link accepts them, and a valid HEARTBEAT is not hostile there)
    for i in 0..20u8 {
        let mut f = vec![0xFE, 9, i, 77, 1, 0];
        f.extend((0..9).map(|_| rng.random_range(0..0xF0u8)));
        let crc = msg::calculate_crc(&f[1..], MavMessage::extra_crc(0));
        let crc = if judge == Judge::CpLink && i % 2 == 0 {
            crc
        } else {
            crc ^ 0x0101
        };
        f.extend_from_slice(&crc.to_le_bytes());
        out.push(f);
    }
    // truncated frames
    for i in 0..30 {
        let f = enc.encode(if i % 2 == 0 { &heartbeat } else { &command });
        let cut = rng.random_range(1..f.len());
        out.push(f[..cut].to_vec());
    }
    if let (Some(key), Judge::CpLink) = (key, judge) {
        let obs = |step| {
            HmaacMessage::Observation(Observation {
                target: Target::cp(240),
                step,
                episode: 0,
                vehicle: VehicleId::new(0).unwrap(),
                layout: 2,
                scalars: vec![0.1, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                grid: PackedGrid::new(7, 3).unwrap(),
            })
        };
        let wrong = SigningKey::from_passphrase("not the swarm's key");
        let mut unsigned = Encoder::new(1, 191);
        let mut forger =
            Encoder::signed(1, 191, Signer::new(wrong, 0, Box::new(SystemSigningClock)));
        // the right key, but a timestamp from 2015: a replay
        let mut stale = Encoder::signed(
            1,
            191,
            Signer::new(
                key.clone(),
                9,
                Box::new(FixedSigningClock(SigningTimestamp(1))),
            ),
        );
        for step in 0..20 {
            out.push(unsigned.encode_hmaac(&obs(1_000_000 + step)).unwrap());
            out.push(forger.encode_hmaac(&obs(1_000_000 + step)).unwrap());
            out.push(stale.encode_hmaac(&obs(1_000_000 + step)).unwrap());
        }
    }
    out
}

/// Frames [`impostor`] sends to each onboard's autopilot link.
const IMPOSTOR_FRAMES: u64 = 20;

/// Valid HEARTBEATs and LOCAL_POSITION_NEDs of system `system_id`'s autopilot (component 1), one
/// frame per datagram: an onboard's autopilot link drops them (not from its peer) and counts
/// them as `autopilot_foreign`.
fn impostor(system_id: u8) -> Vec<Vec<u8>> {
    let mut enc = Encoder::new(system_id, 1);
    (0..IMPOSTOR_FRAMES)
        .map(|i| {
            enc.encode(&if i % 2 == 0 {
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                    ..HEARTBEAT_DATA::default()
                })
            } else {
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    x: 400.0,
                    y: -400.0,
                    ..Default::default()
                })
            })
        })
        .collect()
}

fn decoder(judge: Judge, key: Option<&SigningKey>) -> Decoder {
    match (judge, key) {
        (Judge::Autopilot, _) => Decoder::new().accept_mavlink1(true),
        (Judge::CpLink, None) => Decoder::new(),
        (Judge::CpLink, Some(k)) => {
            Decoder::new().with_verifier(Verifier::new(k.clone(), Box::new(SystemSigningClock)))
        }
    }
}

/// Rejections a receiver of kind `judge` reading at most `limit` bytes per datagram counts for
/// `datagrams` (and the frames it would accept, which must be none).
fn expected(judge: Judge, key: Option<&SigningKey>, limit: usize, datagrams: &[Vec<u8>]) -> u64 {
    let mut d = decoder(judge, key);
    for g in datagrams {
        let _ = d.decode(&g[..g.len().min(limit)]).count();
    }
    assert_eq!(d.stats().frames, 0, "the battery holds no acceptable frame");
    d.stats().rejected()
}

/// A socket bound to the GCS port that counts HEARTBEATs per system id with their arrival time.
struct GcsWatch {
    heartbeats: Arc<Mutex<Vec<(Instant, u8)>>>,
    stop: Arc<AtomicBool>,
}

impl GcsWatch {
    fn start(port: u16) -> Self {
        let socket = UdpSocket::bind(("127.0.0.1", port)).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let heartbeats = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (sink, done) = (heartbeats.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut decoder = Decoder::new().accept_mavlink1(true);
            let mut buf = vec![0u8; 65_536];
            while !done.load(Ordering::Relaxed) {
                if let Ok(n) = socket.recv(&mut buf) {
                    for f in decoder.decode(&buf[..n]).flatten() {
                        if matches!(f.message, MavMessage::HEARTBEAT(_)) {
                            sink.lock().unwrap().push((Instant::now(), f.system_id()));
                        }
                    }
                }
            }
        });
        Self { heartbeats, stop }
    }

    fn count(&self, system_id: u8, from: Instant, to: Instant) -> usize {
        self.heartbeats
            .lock()
            .unwrap()
            .iter()
            .filter(|(t, s)| *s == system_id && *t >= from && *t <= to)
            .count()
    }
}

impl Drop for GcsWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// `(decision step, held CP step)` of the onboard runtime's debug "decision" lines after `since`.
fn decisions_since(uav: &Proc, since: Instant) -> Vec<(u64, String)> {
    decisions_between(uav, since, Instant::now() + Duration::from_secs(3600))
}

/// The same, logged from `from` to `to`.
fn decisions_between(uav: &Proc, from: Instant, to: Instant) -> Vec<(u64, String)> {
    uav.log()
        .into_iter()
        .filter(|(t, _)| *t >= from && *t <= to)
        .filter_map(|(_, l)| {
            let rest = &l[l.find(": decision ")? + ": decision".len()..];
            let step = field(rest, "step")?.parse().ok()?;
            let at = rest.find(" cp_step=")? + " cp_step=".len();
            let held = rest[at..].split(" reward=").next()?.trim().to_owned();
            Some((step, held))
        })
        .collect()
}

fn fly_under_fire(vehicles: usize, signed: bool) {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let started = Instant::now();
    let dir = temp(if signed { "signed" } else { "plain" });
    let ckpt = dir.join("run");
    common::write_checkpoint(&ckpt, vehicles, NET);
    let mut base = Vec::new();
    for i in 0..vehicles as u16 {
        base.extend([14580 + i, 18570 + i, 14540 + i, 14700 + i]);
    }
    base.push(14550);
    let offset = hmaac::ports::free_offset(&base).expect("free ports");
    let cp_port = free_udp_port();
    let key = signed.then(|| SigningKey::from_passphrase("hostile-traffic test key"));
    let signing = match &key {
        Some(k) => {
            let path = dir.join("swarm.key");
            std::fs::write(&path, k.to_hex()).unwrap();
            format!("[signing]\nkey_file = \"{}\"\n", path.display())
        }
        None => String::new(),
    };

    let gcs = GcsWatch::start(14550 + offset);
    let sitl_config = dir.join("sitl.toml");
    std::fs::write(
        &sitl_config,
        format!(
            "vehicles = {vehicles}\n[radio]\nenabled = true\ncp_address = \"127.0.0.1:{cp_port}\"\n\
             seed = 3\n"
        ),
    )
    .unwrap();
    let mut sitl = Proc::spawn(
        "sitl",
        Command::new(binary("sitl"))
            .args(["--config", sitl_config.to_str().unwrap(), "--speed", "4"])
            .args(["--port-offset", &offset.to_string()])
            .env("RUST_LOG", "info"),
    );
    let gs_config = dir.join("gs.toml");
    std::fs::write(
        &gs_config,
        format!(
            "max_vehicles = {vehicles}\nstep_deadline_ms = 100\n[network]\nbind = \"127.0.0.1:{cp_port}\"\n\
             [stats]\nlog_interval_steps = 0\n{signing}{NET}"
        ),
    )
    .unwrap();
    let mut cp = Proc::spawn(
        "groundstation",
        Command::new(binary("groundstation"))
            .args(["--config", gs_config.to_str().unwrap()])
            .args(["--checkpoint", ckpt.to_str().unwrap()])
            .env("RUST_LOG", "info,groundstation::runtime=debug"),
    );
    let mut uavs: Vec<Proc> = (0..vehicles)
        .map(|i| {
            let config = dir.join(format!("onboard{i}.toml"));
            std::fs::write(
                &config,
                format!(
                    "[autopilot]\nurl = \"udpout:127.0.0.1:{}\"\n[cp]\naddress = \"127.0.0.1:{}\"\n\
                     [flight]\ntakeoff_alt_m = 4.0\n{signing}{NET}",
                    14580 + i as u16 + offset,
                    14700 + i as u16 + offset
                ),
            )
            .unwrap();
            Proc::spawn(
                &format!("onboard {i}"),
                Command::new(binary("onboard"))
                    .args(["--config", config.to_str().unwrap()])
                    .args(["--vehicle", &i.to_string(), "--pilot", "actor"])
                    .args(["--checkpoint", ckpt.to_str().unwrap()])
                    .env("RUST_LOG", "info,onboard::runtime=debug"),
            )
        })
        .collect();

    // flying: every onboard decides with coordination from the CP
    let deadline = Instant::now() + Duration::from_secs(60);
    for u in &uavs {
        while !decisions_since(u, started)
            .iter()
            .any(|(s, held)| *s >= 3 && held != "None")
        {
            assert!(
                Instant::now() < deadline,
                "{} flies with coordination\n{}\nCP:\n{}",
                u.name,
                u.tail(60),
                cp.tail(60)
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    let flying = Instant::now();
    eprintln!("flying after {:?}", flying - started);
    let held_at_attack: Vec<String> = uavs
        .iter()
        .map(|u| decisions_since(u, started).last().unwrap().1.clone())
        .collect();

    // every port of the stack, and how its receiver judges frames
    let mut targets: Vec<Target_> = Vec::new();
    // read sizes: sitl 64 KiB, the CP 4 KiB, an onboard's autopilot link 4 KiB, its CP link 2 KiB
    let mut add = |port: u16, judge: Judge, counter: Counter, limit: usize, extras: bool| {
        targets.push(Target_ {
            port,
            judge,
            counter,
            limit,
            signing_extras: extras,
        })
    };
    for (i, u) in uavs.iter().enumerate() {
        let radio = sitl.line(&format!("vehicle={i} relay=")).unwrap();
        let n = i as u16;
        add(
            14580 + n + offset,
            Judge::Autopilot,
            Counter::Sitl,
            65_536,
            true,
        );
        add(
            18570 + n + offset,
            Judge::Autopilot,
            Counter::Sitl,
            65_536,
            true,
        );
        // the relay forwards to the CP; its CP side forwards down to the onboard
        add(14700 + n + offset, Judge::CpLink, Counter::Cp, 4096, false);
        let cp_side = num(&radio, "cp_side") as u16;
        add(cp_side, Judge::CpLink, Counter::OnboardCp(i), 2048, true);
        let autopilot = local_port(&u.line("connected").unwrap());
        let cp_link = local_port(&u.line("CP link open").unwrap());
        add(
            autopilot,
            Judge::Autopilot,
            Counter::OnboardAutopilot(i),
            4096,
            true,
        );
        add(cp_link, Judge::CpLink, Counter::OnboardCp(i), 2048, true);
    }
    add(cp_port, Judge::CpLink, Counter::Cp, 4096, true);
    let mut held: BTreeSet<u16> = BTreeSet::new();
    for p in std::iter::once(&sitl)
        .chain(&uavs)
        .chain(std::iter::once(&cp))
    {
        held.extend(udp_ports(p.pid()));
    }
    let covered: BTreeSet<u16> = targets.iter().map(|t| t.port).collect();
    assert_eq!(
        held, covered,
        "every UDP port of the stack gets hostile traffic"
    );

    // the paced battery, then the flood; expected rejections per counter
    let hostile = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0x5EED_0007 + u64::from(signed));
    let mut paced: BTreeMap<Counter, u64> = BTreeMap::new();
    let mut flooded: BTreeMap<Counter, u64> = BTreeMap::new();
    let mut sent = 0usize;
    for t in &targets {
        let extras = key.as_ref().filter(|_| t.signing_extras);
        let mut datagrams = battery(&mut rng, t.judge, extras);
        *paced.entry(t.counter).or_default() +=
            expected(t.judge, key.as_ref(), t.limit, &datagrams);
        if let Counter::OnboardAutopilot(i) = t.counter {
            // well-formed frames in the vehicle's autopilot's name, from the wrong address
            datagrams.extend(impostor(i as u8 + 1));
            *paced.entry(t.counter).or_default() += IMPOSTOR_FRAMES;
        }
        for d in &datagrams {
            hostile.send_to(d, ("127.0.0.1", t.port)).unwrap();
            sent += 1;
            // let the receivers drain: a 60 KB datagram alone fills a quarter of a socket buffer
            std::thread::sleep(Duration::from_micros(if d.len() > 1000 {
                20_000
            } else {
                300
            }));
        }
    }
    let flood: Vec<Vec<u8>> = (0..4)
        .flat_map(|_| battery(&mut rng, Judge::Autopilot, None))
        .collect();
    let flood: Vec<&Vec<u8>> = flood.iter().filter(|d| d.len() < 1000).collect();
    let flood_start = Instant::now();
    let mut flood_sent = 0usize;
    for round in 0..6 {
        for t in &targets {
            for d in flood.iter().skip(round * 97 % 50).take(60) {
                // a full socket buffer is not our problem: as fast as it goes
                if hostile.send_to(d, ("127.0.0.1", t.port)).is_ok() {
                    flood_sent += 1;
                    let mut one = decoder(t.judge, key.as_ref());
                    let _ = one.decode(d).count();
                    *flooded.entry(t.counter).or_default() += one.stats().rejected();
                }
            }
        }
    }
    let hostile_end = Instant::now();
    eprintln!(
        "sent {sent} paced datagrams to {} ports in {:?}, then {flood_sent} in a flood of {:?}",
        targets.len(),
        flood_start - flying,
        hostile_end - flood_start
    );

    // still flying afterwards: decisions with fresh coordination, CP steps, GCS heartbeats. The
    // window is at least 3 s and lasts until every UAV and the CP have 4 steps in it (up to
    // 30 s: a loaded machine stretches the decision period in wall time).
    let settled = hostile_end + Duration::from_millis(500);
    let deadline = hostile_end + Duration::from_secs(30);
    while Instant::now() < hostile_end + Duration::from_secs(3)
        || (Instant::now() < deadline
            && (cp.count_since("decision step", settled) < 4
                || uavs.iter().any(|u| decisions_since(u, settled).len() < 4)))
    {
        std::thread::sleep(Duration::from_millis(100));
    }
    let after = Instant::now();
    for (i, u) in uavs.iter().enumerate() {
        let later = decisions_since(u, hostile_end + Duration::from_millis(500));
        assert!(
            later.len() >= 4,
            "{} keeps deciding after the attack: {later:?}\n{}",
            u.name,
            u.tail(60)
        );
        let during = decisions_between(u, flying, hostile_end);
        assert!(
            during.len() >= 2,
            "{} decided during the attack: {during:?}",
            u.name
        );
        assert!(
            later
                .iter()
                .any(|(_, h)| h != "None" && *h != held_at_attack[i]),
            "{} gets fresh coordination after the attack: {later:?}",
            u.name
        );
        let system_id = i as u8 + 1;
        assert!(
            gcs.count(system_id, hostile_end + Duration::from_millis(500), after) >= 2,
            "vehicle {i}'s HEARTBEATs still reach the GCS port"
        );
        assert!(
            gcs.count(system_id, flying, hostile_end) >= 1,
            "and did during the attack"
        );
    }
    assert!(
        cp.count_since("decision step", hostile_end + Duration::from_millis(500)) >= 4,
        "the CP keeps running steps\n{}",
        cp.tail(60)
    );
    // nobody answers noise
    hostile.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 2048];
    let mut answers = 0;
    while hostile.recv(&mut buf).is_ok() {
        answers += 1;
    }
    assert_eq!(answers, 0, "datagrams came back to the hostile socket");

    // clean exits, no panic, and the drops counted
    let mut exits = BTreeMap::new();
    for u in &mut uavs {
        let status = u.stop();
        assert!(status.success(), "{}: {status}\n{}", u.name, u.tail(60));
        exits.insert(u.name.clone(), u.line("onboard stopped").unwrap());
    }
    let status = cp.stop();
    assert!(status.success(), "CP: {status}\n{}", cp.tail(60));
    let status = sitl.stop();
    assert!(status.success(), "sitl: {status}\n{}", sitl.tail(60));
    for p in std::iter::once(&sitl)
        .chain(&uavs)
        .chain(std::iter::once(&cp))
    {
        assert!(
            !p.log().iter().any(|(_, l)| l.contains("panicked")),
            "{} panicked\n{}",
            p.name,
            p.tail(60)
        );
    }
    let sitl_line = sitl.line("sitl stopped").unwrap();
    let cp_line = cp.line("Coordination Point stopped").unwrap();
    eprintln!("{sitl_line}\n{cp_line}");
    let mut observed: BTreeMap<Counter, u64> = BTreeMap::new();
    observed.insert(Counter::Sitl, num(&sitl_line, "rejected"));
    observed.insert(Counter::Cp, num(&cp_line, "rx_rejected"));
    for i in 0..vehicles {
        let line = &exits[&format!("onboard {i}")];
        eprintln!("{line}");
        assert_eq!(field(line, "reached_offboard"), Some("true"), "{line}");
        assert!(num(line, "setpoints") > 0, "{line}");
        observed.insert(
            Counter::OnboardAutopilot(i),
            num(line, "autopilot_rejected"),
        );
        let foreign = num(line, "autopilot_foreign");
        assert!(
            (IMPOSTOR_FRAMES * 95 / 100..=IMPOSTOR_FRAMES).contains(&foreign),
            "{line}"
        );
        observed.insert(Counter::OnboardCp(i), num(line, "cp_rejected"));
        if signed {
            assert!(num(line, "cp_signing_rejected") > 0, "{line}");
        }
    }
    if signed {
        assert!(num(&cp_line, "rx_signing_rejected") > 0, "{cp_line}");
    }
    for (counter, seen) in &observed {
        let low = paced[counter];
        let high = low + flooded.get(counter).copied().unwrap_or(0);
        eprintln!("{counter:?}: rejected {seen}, paced traffic {low}, with the flood {high}");
        assert!(
            *seen >= low * 95 / 100 && *seen <= high,
            "{counter:?}: {seen} rejected, expected {low}..={high}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("total {:?}", started.elapsed());
}

#[test]
fn the_stack_keeps_flying_through_hostile_traffic_on_every_port() {
    fly_under_fire(2, false);
}

#[test]
fn a_signed_stack_drops_unsigned_forged_and_stale_frames_and_keeps_flying() {
    fly_under_fire(1, true);
}
