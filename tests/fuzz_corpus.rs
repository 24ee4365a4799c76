//! The committed fuzz corpus (`fuzz/corpus/<target>/`, issue 16) replayed through the same
//! harnesses the cargo-fuzz targets run (`hmaac::fuzzing`), on stable in every `cargo test`:
//! every file must go through without a panic, and the seeds named `valid-*` must be accepted
//! (a frame decodes, a message converts, a config loads, a checkpoint loads, the vehicle
//! answers).
//!
//! The seeds are written by `cargo test -p hmaac --test fuzz_corpus -- --ignored
//! write_seed_corpus` (from the codec, the repository's config files, a checkpoint saved by
//! `policy::checkpoint::save`); the rest of the corpus is what `cargo fuzz cmin` kept of the
//! fuzzer's inputs (`scripts/fuzz`).

// PX4 clients still send the deprecated PING and SET_MODE, which the seeds exercise.
#![allow(deprecated)]

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use hmaac::fuzzing::{
    self, CONFIG_LOADERS, ENDPOINT_SIGNED, FUZZ_CLOCK, FUZZ_KEY, FuzzNets, TARGETS,
    checkpoint_mode, decoder_mode, endpoint_op,
};
use msg::codec::Encoder;
use msg::dialect::hmaac::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavParamType, PARAM_REQUEST_LIST_DATA,
    PARAM_SET_DATA, PING_DATA, SET_MODE_DATA, TIMESYNC_DATA,
};
use msg::message::HMAAC_MESSAGES;
use msg::signing::{FixedSigningClock, Signer, SigningKey, SigningTimestamp};
use msg::{MavMessage, MavlinkVersion, Message};

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus")
}

#[test]
fn every_corpus_file_replays_through_its_harness() {
    let started = Instant::now();
    let mut total = 0;
    for (target, harness) in TARGETS {
        let dir = corpus_dir().join(target);
        let mut files: Vec<PathBuf> = fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        let valid = files
            .iter()
            .filter(|p| file_name(p).starts_with("valid-"))
            .count();
        assert!(
            valid > 0,
            "{target}: no valid-* seeds (write_seed_corpus writes them)"
        );
        for file in &files {
            let data = fs::read(file).unwrap();
            let accepted = harness(&data);
            if file_name(file).starts_with("valid-") {
                assert!(accepted, "{target}: seed {} not accepted", file.display());
            }
        }
        total += files.len();
    }
    eprintln!(
        "replayed {total} corpus files in {:.2} s",
        started.elapsed().as_secs_f64()
    );
}

fn file_name(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

/// Writes (overwrites) the seed files of every target. Run by hand after the harnesses' input
/// formats change; the fuzzer's own finds stay as they are.
#[test]
#[ignore = "writes the seed corpus into fuzz/corpus"]
fn write_seed_corpus() {
    let seeds: [(&str, Seeds); 5] = [
        ("frame_decoder", frame_seeds()),
        ("typed_messages", typed_seeds()),
        ("config_loaders", config_seeds()),
        ("checkpoint", checkpoint_seeds()),
        ("sitl_endpoint", endpoint_seeds()),
    ];
    for (target, files) in seeds {
        let dir = corpus_dir().join(target);
        fs::create_dir_all(&dir).unwrap();
        for (name, bytes) in files {
            fs::write(dir.join(name), bytes).unwrap();
        }
    }
}

/// One target's seed files: name and bytes.
type Seeds = Vec<(String, Vec<u8>)>;

fn signer(link_id: u8) -> Signer {
    Signer::new(
        SigningKey::from_bytes(FUZZ_KEY),
        link_id,
        Box::new(FixedSigningClock(SigningTimestamp(FUZZ_CLOCK + 10))),
    )
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
}

fn frame_seeds() -> Seeds {
    let messages = hmaac::sample::messages(16, 8);
    let mut unsigned = Encoder::new(240, 190);
    let mut signed = Encoder::signed(240, 190, signer(2));
    let mut plain = Vec::new();
    let mut sig = Vec::new();
    for m in &messages {
        plain.extend(unsigned.encode_hmaac(m).unwrap());
        sig.extend(signed.encode_hmaac(m).unwrap());
    }
    plain.extend(unsigned.encode(&heartbeat()));
    let mut v1 = Vec::new();
    let mut payload = [0u8; 255];
    let n = heartbeat().ser(MavlinkVersion::V1, &mut payload);
    fuzzing::push_v1_frame(&mut v1, 1, (1, 1), 0, &payload[..n]);
    let mut noisy = b"\x00\xfd\x09garbage\xfe".to_vec();
    noisy.extend(&plain[..plain.len() / 2]);
    noisy.extend(b"\xfd\xff\x01");
    noisy.extend(&plain);
    // a signed stream with its CRCs spoilt: only the fix-up mode repairs them
    let mut spoilt = sig.clone();
    let mut at = 0;
    while at + 10 < spoilt.len() {
        let len = usize::from(spoilt[at + 1]);
        spoilt[at + 10 + len] ^= 0x55;
        at += 12 + len + 13;
    }
    let m = |mode: u8, chunking: u8, bytes: &[u8]| [&[mode, chunking][..], bytes].concat();
    vec![
        ("valid-hmaac-unsigned".into(), m(0, 0, &plain)),
        ("valid-hmaac-unsigned-chunks-7".into(), m(0, 6, &plain)),
        (
            "valid-hmaac-signed".into(),
            m(decoder_mode::SIGNED, 0, &sig),
        ),
        (
            "valid-signed-fixed-up".into(),
            m(decoder_mode::SIGNED | decoder_mode::FIX_UP, 12, &spoilt),
        ),
        (
            "valid-mavlink1".into(),
            m(decoder_mode::ACCEPT_V1, 1, &[&v1[..], &plain].concat()),
        ),
        ("valid-noise-around-frames".into(), m(0, 3, &noisy)),
        ("seed-signed-unverified".into(), m(0, 0, &sig)),
    ]
}

fn typed_seeds() -> Seeds {
    let mut out = Vec::new();
    for (k, message) in hmaac::sample::messages(7, 16).iter().enumerate() {
        let wire = message.to_mav().unwrap();
        let id = wire.message_id();
        let index = HMAAC_MESSAGES.iter().position(|m| m.0 == id).unwrap() as u8;
        let mut payload = [0u8; 255];
        let n = wire.ser(MavlinkVersion::V2, &mut payload);
        let name = HMAAC_MESSAGES[usize::from(index)].1.to_lowercase();
        out.push((
            format!("valid-{name}-{k}"),
            [&[index][..], &payload[..n]].concat(),
        ));
    }
    let ids = MavMessage::all_ids();
    let common = [
        heartbeat(),
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::PING(PING_DATA::default()),
    ];
    for message in common {
        let k = ids.iter().position(|&i| i == message.message_id()).unwrap();
        let mut payload = [0u8; 255];
        let n = message.ser(MavlinkVersion::V2, &mut payload);
        out.push((
            format!("valid-{}", message.message_name().to_lowercase()),
            [&[0x80 | (k >> 8) as u8, k as u8][..], &payload[..n]].concat(),
        ));
    }
    out
}

fn config_seeds() -> Seeds {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let file = |name: &str| fs::read(root.join("config").join(name)).unwrap();
    let lab: toml::Table = toml::from_str(&String::from_utf8(file("lab.toml")).unwrap()).unwrap();
    let sitl: toml::Table = toml::from_str(&String::from_utf8(file("sitl.toml")).unwrap()).unwrap();
    let onboard: toml::Table =
        toml::from_str(&String::from_utf8(file("onboard.toml")).unwrap()).unwrap();
    let table = |t: &toml::Table, key: &str| {
        toml::to_string(t[key].as_table().unwrap())
            .unwrap()
            .into_bytes()
    };
    let with = |sel: u8, bytes: &[u8]| [&[sel][..], bytes].concat();
    let mut out = vec![
        ("valid-sitl.toml".into(), with(0, &file("sitl.toml"))),
        ("valid-onboard.toml".into(), with(1, &file("onboard.toml"))),
        (
            "valid-groundstation.toml".into(),
            with(2, &file("groundstation.toml")),
        ),
        ("valid-lab.toml".into(), with(3, &file("lab.toml"))),
        ("valid-paper.toml".into(), with(3, &file("paper.toml"))),
        ("valid-lab-net".into(), with(4, &table(&lab, "net"))),
        ("valid-lab-task".into(), with(5, &table(&lab, "task"))),
        ("valid-lab-world".into(), with(6, &table(&lab, "world"))),
        ("valid-lab-link".into(), with(7, &table(&lab, "link"))),
        (
            "valid-onboard-signing".into(),
            with(8, &table(&onboard, "signing")),
        ),
        ("valid-sitl-radio".into(), with(9, &table(&sitl, "radio"))),
        (
            "valid-replay-state".into(),
            with(
                10,
                b"newest 123456\nstream 0 240 190 123000\nstream 3 1 1 99\n",
            ),
        ),
        (
            "seed-lab-out-of-range".into(),
            with(3, b"seed = 3\n[world]\ncollision_radius_m = 1e9\n"),
        ),
    ];
    for sel in 0..CONFIG_LOADERS {
        out.push((format!("valid-defaults-{sel}"), vec![sel]));
    }
    out
}

fn checkpoint_seeds() -> Seeds {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("hmaac-fuzz-seeds-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let nets = FuzzNets::new();
    let manifest_path = dir.join("ckpt.json");
    policy::checkpoint::save(
        &manifest_path,
        &fuzzing::fuzz_checkpoint_meta(),
        &[
            policy::SaveEntry {
                name: "agents.0.actor",
                network: &nets.actor,
                optimizer: Some(&nets.actor_adam),
            },
            policy::SaveEntry {
                name: "agents.0.critic",
                network: &nets.critic,
                optimizer: Some(&nets.critic_adam),
            },
            policy::SaveEntry {
                name: "agents.0.target_actor",
                network: &nets.target,
                optimizer: None,
            },
        ],
    )
    .unwrap();
    let manifest = fs::read(&manifest_path).unwrap();
    let parsed = policy::checkpoint::read_manifest(&manifest_path).unwrap();
    let weights = fs::read(dir.join(&parsed.weights_file)).unwrap();
    fs::remove_dir_all(&dir).unwrap();
    let shipped = fs::read(root.join("models/hmaac-n6/checkpoint.json")).unwrap();
    let both = [
        &[checkpoint_mode::BOTH][..],
        &(manifest.len() as u16).to_le_bytes(),
        &manifest,
        &weights,
    ]
    .concat();
    vec![
        (
            "valid-manifest-small".into(),
            [&[checkpoint_mode::MANIFEST][..], &manifest].concat(),
        ),
        (
            "valid-manifest-hmaac-n6".into(),
            [&[checkpoint_mode::MANIFEST][..], &shipped].concat(),
        ),
        (
            "valid-weights-small".into(),
            [&[checkpoint_mode::WEIGHTS][..], &weights].concat(),
        ),
        ("valid-manifest-and-weights".into(), both),
    ]
}

/// One endpoint script frame op: link `gcs`, source `source`, the answered message at index
/// `answered` of the harness's list (COMMAND_LONG is 11), and the message's payload.
fn frame_op(gcs: bool, source: u8, answered: u8, message: &MavMessage) -> Vec<u8> {
    let op = endpoint_op::FRAME | u8::from(gcs) << 3 | source << 4;
    let mut payload = [0u8; 255];
    let n = message.ser(MavlinkVersion::V2, &mut payload);
    [&[op, 245, 190, answered, n as u8][..], &payload[..n]].concat()
}

fn endpoint_seeds() -> Seeds {
    let command = |command: MavCmd, param1: f32| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    let tick = |n: u8| vec![endpoint_op::TICK, n];
    let flight = [
        frame_op(false, 0, 0, &heartbeat()),
        tick(250),
        tick(250),
        frame_op(
            false,
            0,
            11,
            &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
        ),
        frame_op(false, 0, 11, &command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0)),
        tick(200),
        frame_op(false, 0, 11, &command(MavCmd::MAV_CMD_NAV_LAND, 0.0)),
        tick(100),
    ]
    .concat();
    let params = [
        frame_op(
            true,
            2,
            4,
            &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            }),
        ),
        frame_op(
            true,
            2,
            5,
            &MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 2.5,
                target_system: 1,
                target_component: 1,
                param_id: "MPC_XY_VEL_MAX".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
        ),
        tick(10),
    ]
    .concat();
    let misc = [
        frame_op(false, 1, 1, &MavMessage::PING(PING_DATA::default())),
        frame_op(
            false,
            1,
            13,
            &MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: 77,
                ..Default::default()
            }),
        ),
        frame_op(
            false,
            3,
            2,
            &MavMessage::SET_MODE(SET_MODE_DATA {
                target_system: 1,
                custom_mode: 6 << 16,
                ..Default::default()
            }),
        ),
        vec![endpoint_op::RAW, 6, 0xfd, 9, 0, 0, 0, 1],
        tick(3),
    ]
    .concat();
    // an unknown command id: the payload does not parse, the vehicle still acknowledges it
    let mut unknown = frame_op(false, 0, 11, &command(MavCmd::MAV_CMD_NAV_LAND, 0.0));
    let cmd_at = 5 + 28;
    unknown[cmd_at..cmd_at + 2].copy_from_slice(&60_000u16.to_le_bytes());
    vec![
        (
            "valid-arm-takeoff-land".into(),
            [&[0][..], &flight].concat(),
        ),
        (
            "valid-signed-arm-takeoff-land".into(),
            [&[ENDPOINT_SIGNED][..], &flight].concat(),
        ),
        ("valid-params".into(), [&[0][..], &params].concat()),
        (
            "valid-ping-timesync-mode".into(),
            [&[0][..], &misc].concat(),
        ),
        (
            "valid-unknown-command".into(),
            [&[0][..], &unknown].concat(),
        ),
    ]
}
