//! The fuzz harnesses (issue 16): one pure function per target, taking any bytes.
//!
//! `fuzz/fuzz_targets/<name>.rs` hands libFuzzer's input to the function of the same name here
//! (`scripts/fuzz [SECONDS]` runs them all), and `tests/fuzz_corpus.rs` replays the committed
//! corpus `fuzz/corpus/<name>/` through the same functions on stable. A panic in a harness is a
//! finding: either the code under test panicked on its input, or one of the invariants asserted
//! here broke. Nothing here touches the filesystem, the network or the clock's effects on
//! results (the sitl endpoint signs with the system clock, as it does in flight).
//!
//! - [`frame_decoder`]: [`msg::codec::Decoder`] (unsigned, MAVLink 1 accepted, or signed with a
//!   [`Verifier`]) over any datagram, and [`StreamDecoder`] over the same bytes in chunks; the
//!   first byte picks the mode and can have the harness fix up every candidate frame's CRC and
//!   signature, so mutations reach past the checksum.
//! - [`typed_messages`]: every dialect message id (the first bytes pick it) parsed from any
//!   payload, MAVLink 2 and 1; the HMAAC ones through `HmaacMessage::try_from`, and a message
//!   accepted there must convert back, re-encode and decode to itself.
//! - [`config_loaders`]: every TOML loader of the workspace (sitl, onboard, groundstation, lab,
//!   and the tables they are built from: net, task, world, link, signing, radio) through
//!   [`settings::load_str`], and the signing replay-state text ([`ReplayState::parse`]).
//! - [`checkpoint`]: the checkpoint manifest JSON ([`policy::checkpoint::parse_manifest`]) and
//!   the weights reader ([`policy::checkpoint::load_bytes`], safetensors) on bytes, into a small
//!   actor and critic with their Adam state; a failed load must change nothing.
//! - [`sitl_endpoint`]: one sitl vehicle and its [`VehicleEndpoint`] (as `sitl`'s endpoint
//!   tests build them) driven by a script of datagrams (well-formed frames of any message and
//!   payload, or raw bytes), clock ticks and physics steps.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::path::Path;
use std::time::Duration;

use mavlink_core::MAVLinkV2MessageRaw;
use mavlink_core::consts::MAX_FRAME_SIZE;
use msg::codec::{Decoder, Encoder, StreamDecoder};
use msg::message::HMAAC_MESSAGES;
use msg::signing::{FixedSigningClock, ReplayState, SigningKey, SigningTimestamp, Verifier};
use msg::{HmaacMessage, MavMessage, MavlinkVersion, Message, MsgError};
use policy::checkpoint::run::AgentNet;
use policy::checkpoint::{
    CheckpointMeta, FORMAT, FORMAT_VERSION, LoadEntry, Manifest, ManifestNetwork,
    ManifestOptimizer, ManifestTensor,
};
use policy::network::Network;
use policy::{Activation, Actor, ActorDims, Adam, AdamConfig, Critic, CriticSizes, Init};
use sitl::autopilot::geo::Home;
use sitl::control::ControlParams;
use sitl::dynamics::{DynamicsParams, Quadrotor};
use sitl::endpoint::links::LinkKind;
use sitl::endpoint::{Outgoing, VehicleEndpoint};
use sitl::vehicle::Vehicle;

/// A harness: any bytes in, whether they were accepted out.
pub type Harness = fn(&[u8]) -> bool;

/// Every target: its name (the `fuzz_targets/` file and the `fuzz/corpus/` directory) and its
/// harness. A harness returns whether the input was accepted (see each one), which the corpus
/// test checks for the valid seeds; the fuzz targets ignore it.
pub const TARGETS: [(&str, Harness); 5] = [
    ("frame_decoder", frame_decoder),
    ("typed_messages", typed_messages),
    ("config_loaders", config_loaders),
    ("checkpoint", checkpoint),
    ("sitl_endpoint", sitl_endpoint),
];

/// The signing key of the signed modes (frames in the seeds are signed with it).
pub const FUZZ_KEY: [u8; 32] = *b"hmaac fuzzing key, not a secret!";
/// The verifier's clock in [`frame_decoder`]'s signed mode (10 us units since 2015).
pub const FUZZ_CLOCK: u64 = 1_000_000_000;

/// [`frame_decoder`]'s mode bits (the first input byte).
pub mod decoder_mode {
    /// Accept MAVLink 1 frames.
    pub const ACCEPT_V1: u8 = 1;
    /// Require signatures ([`super::FUZZ_KEY`], clock [`super::FUZZ_CLOCK`]).
    pub const SIGNED: u8 = 2;
    /// Recompute every candidate frame's CRC (and, signed, its signature) before decoding.
    pub const FIX_UP: u8 = 4;
}

/// Bytes in, frames out: see the module doc. Checks that accepted frames lie inside the input,
/// in order, are counted, and that the stream decoder accepts the same frames in chunks (a
/// prefix of them: a candidate still truncated at the end waits for bytes that never come).
/// Accepted: at least one frame was.
pub fn frame_decoder(data: &[u8]) -> bool {
    let Some((&mode, rest)) = data.split_first() else {
        return false;
    };
    let Some((&chunking, rest)) = rest.split_first() else {
        return false;
    };
    let signed = mode & decoder_mode::SIGNED != 0;
    let mut bytes = rest.to_vec();
    if mode & decoder_mode::FIX_UP != 0 {
        fix_up(&mut bytes, signed.then_some(&FUZZ_KEY));
    }
    let decoder = || {
        let d = Decoder::new().accept_mavlink1(mode & decoder_mode::ACCEPT_V1 != 0);
        if signed {
            d.with_verifier(Verifier::new(
                SigningKey::from_bytes(FUZZ_KEY),
                Box::new(FixedSigningClock(SigningTimestamp(FUZZ_CLOCK))),
            ))
        } else {
            d
        }
    };

    let mut datagram = decoder();
    let (mut accepted, mut rejected) = (Vec::new(), 0u64);
    let mut end = 0;
    for item in datagram.decode(&bytes) {
        match item {
            Ok(frame) => {
                assert!(frame.offset >= end, "frames overlap or go backwards");
                end = frame.offset + frame.wire_len;
                assert!(end <= bytes.len(), "a frame past the end of the input");
                assert!(
                    !signed || frame.signature.is_some(),
                    "unsigned frame accepted"
                );
                accepted.push(&bytes[frame.offset..end]);
            }
            Err(e) => {
                let _ = e.to_string();
                rejected += 1;
            }
        }
    }
    let stats = *datagram.stats();
    assert_eq!(stats.frames, accepted.len() as u64);
    assert_eq!(stats.rejected(), rejected);
    assert!(stats.garbage_bytes <= bytes.len() as u64);

    // the same bytes as a stream, in chunks of 1..=64 bytes (or all at once)
    let mut stream = StreamDecoder::new(decoder());
    let mut streamed: Vec<Vec<u8>> = Vec::new();
    let chunk = if chunking == 0 {
        bytes.len().max(1)
    } else {
        usize::from(chunking % 64) + 1
    };
    for piece in bytes.chunks(chunk) {
        stream.push_with(piece, |result, raw| {
            if result.is_ok() {
                streamed.push(raw.to_vec());
            }
        });
    }
    assert!(
        streamed.len() <= accepted.len() && streamed.iter().zip(&accepted).all(|(s, a)| s == a),
        "the stream decoder accepted other frames than the datagram decoder: {} vs {}",
        streamed.len(),
        accepted.len()
    );
    !accepted.is_empty()
}

/// Rewrites, in place, the CRC of every candidate frame in `bytes` whose id is in the dialect
/// (and, with `key`, the signature of every signed MAVLink 2 one), left to right.
fn fix_up(bytes: &mut [u8], key: Option<&[u8; 32]>) {
    let mut i = 0;
    while i < bytes.len() {
        let rest = &mut bytes[i..];
        let done = match rest[0] {
            0xFD if rest.len() >= 10 => {
                let len = usize::from(rest[1]);
                let signed = rest[2] & 1 != 0;
                let total = 12 + len + if signed { 13 } else { 0 };
                let id = u32::from_le_bytes([rest[7], rest[8], rest[9], 0]);
                if rest.len() >= total && MavMessage::default_message_from_id(id).is_some() {
                    let crc = msg::calculate_crc(&rest[1..10 + len], MavMessage::extra_crc(id));
                    rest[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
                    if let (true, Some(key)) = (signed, key) {
                        let mut buf = [0u8; MAX_FRAME_SIZE];
                        buf[..total].copy_from_slice(&rest[..total]);
                        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
                        let mut sig = [0u8; 6];
                        raw.calculate_signature(key, &mut sig);
                        rest[total - 6..total].copy_from_slice(&sig);
                    }
                    Some(total)
                } else {
                    None
                }
            }
            0xFE if rest.len() >= 8 => {
                let len = usize::from(rest[1]);
                let id = u32::from(rest[5]);
                if rest.len() >= 8 + len && MavMessage::default_message_from_id(id).is_some() {
                    let crc = msg::calculate_crc(&rest[1..6 + len], MavMessage::extra_crc(id));
                    rest[6 + len..8 + len].copy_from_slice(&crc.to_le_bytes());
                    Some(8 + len)
                } else {
                    None
                }
            }
            _ => None,
        };
        i += done.unwrap_or(1);
    }
}

/// The message id [`typed_messages`] and [`sitl_endpoint`] read from `data`'s first bytes: one
/// byte below 0x80 picks an HMAAC message, otherwise two bytes pick any id of the dialect.
fn pick_id(data: &[u8]) -> Option<(u32, &[u8])> {
    let (&sel, rest) = data.split_first()?;
    if sel & 0x80 == 0 {
        return Some((
            HMAAC_MESSAGES[usize::from(sel) % HMAAC_MESSAGES.len()].0,
            rest,
        ));
    }
    let (&lo, rest) = rest.split_first()?;
    let ids = MavMessage::all_ids();
    let k = (usize::from(sel & 0x7f) << 8 | usize::from(lo)) % ids.len();
    Some((ids[k], rest))
}

/// The first byte (or two) picks a message id, the rest is its payload: see the module doc.
/// Accepted: the payload parsed (MAVLink 2 or 1) and, for an HMAAC message, was a valid typed
/// message.
pub fn typed_messages(data: &[u8]) -> bool {
    let Some((id, payload)) = pick_id(data) else {
        return false;
    };
    let mut accepted = false;
    let payload = &payload[..payload.len().min(255)];
    let is_hmaac = HMAAC_MESSAGES.iter().any(|m| m.0 == id);
    for version in [MavlinkVersion::V2, MavlinkVersion::V1] {
        if version == MavlinkVersion::V1 && id > 255 {
            continue;
        }
        let Ok(message) = MavMessage::parse(version, id, payload) else {
            continue;
        };
        assert_eq!(message.message_id(), id);
        let mut buf = [0u8; 255];
        let n = message.ser(version, &mut buf);
        let _ = MavMessage::parse(version, id, &buf[..n]);
        match HmaacMessage::try_from(&message) {
            Ok(typed) => {
                assert!(is_hmaac);
                typed_round_trip(&typed);
                accepted = true;
            }
            Err(MsgError::NotHmaac { message_id }) => {
                assert!(!is_hmaac && message_id == id);
                accepted = true;
            }
            Err(e) => {
                assert!(is_hmaac, "{e}");
                let _ = e.to_string();
            }
        }
    }
    accepted
}

/// A typed message a receiver accepted is one a sender can send: it converts back, encodes,
/// decodes to itself, and its accessors stay inside their buffers.
fn typed_round_trip(typed: &HmaacMessage) {
    let wire = typed
        .to_mav()
        .unwrap_or_else(|e| panic!("accepted but not sendable: {e}: {typed:?}"));
    let back = HmaacMessage::try_from(&wire).expect("its own wire form is accepted");
    assert_eq!(&back, typed);
    let mut encoder = Encoder::new(7, 191);
    let bytes = encoder.encode_hmaac(typed).expect("encodes");
    let decoded = Decoder::new().decode_hmaac(&bytes);
    assert_eq!(decoded.len(), 1);
    let (_, again) = decoded[0].as_ref().expect("its own frame decodes");
    assert_eq!(again, typed);
    match typed {
        HmaacMessage::Observation(o) => {
            let mut v = vec![0.0; o.vector_len()];
            assert_eq!(o.write_vector(&mut v), v.len());
        }
        HmaacMessage::EgoGrid(g) => {
            let mut v = vec![0.0; g.grid.cell_count()];
            assert_eq!(g.grid.write_values(&mut v), v.len());
        }
        HmaacMessage::TeamMap(m) => {
            let rows = m.row_start()..m.row_start().saturating_add(u16::from(m.rows()));
            let _set = rows
                .flat_map(|r| (0..m.area_cols()).map(move |c| (r, c)))
                .filter(|&(r, c)| m.get(r, c))
                .count();
        }
        HmaacMessage::LinkStats(s) => {
            let _ = (s.up.delivery_ratio(), s.down.delivery_ratio());
        }
        HmaacMessage::StepResult(s) => {
            let _ = (s.terms.total(), s.collision_flags());
        }
        _ => {}
    }
}

/// Number of loaders [`config_loaders`] picks from with its first byte.
pub const CONFIG_LOADERS: u8 = 11;

/// The first byte picks a loader (modulo [`CONFIG_LOADERS`]: 0 sitl, 1 onboard, 2
/// groundstation, 3 lab, 4 `[net]`, 5 `[task]`, 6 `[world]`, 7 `[link]`, 8 `[signing]`, 9 sitl's
/// `[radio]`, 10 the replay-state text), the rest is the file (UTF-8, lossy). Accepted: it
/// loaded.
pub fn config_loaders(data: &[u8]) -> bool {
    let Some((&sel, rest)) = data.split_first() else {
        return false;
    };
    let text = String::from_utf8_lossy(rest);
    let name = "fuzz.toml";
    fn shown<T>(r: Result<T, settings::ConfigError>) -> Option<T> {
        r.map_err(|e| e.to_string()).ok()
    }
    match sel % CONFIG_LOADERS {
        0 => shown(settings::load_str::<sitl::config::RawConfig>(&text, name))
            .map(|c| c.check_ports())
            .is_some(),
        1 => shown(settings::load_str::<onboard::config::RawConfig>(
            &text, name,
        ))
        .map(|c| {
            for i in [0, 5, 199] {
                if let Some(v) = msg::ids::VehicleId::new(i) {
                    let _ = c.autopilot_for(v);
                }
            }
        })
        .is_some(),
        2 => shown(settings::load_str::<groundstation::config::RawConfig>(
            &text, name,
        ))
        .is_some(),
        3 => shown(settings::load_str::<lab::config::RawConfig>(&text, name))
            .map(|c| {
                for agents in [1, 6] {
                    let _ = c.team_map(agents);
                }
            })
            .is_some(),
        4 => shown(settings::load_str::<policy::RawNetConfig>(&text, name)).is_some(),
        5 => shown(settings::load_str::<task::RawTaskConfig>(&text, name)).is_some(),
        6 => shown(settings::load_str::<world::RawWorldConfig>(&text, name)).is_some(),
        7 => shown(settings::load_str::<msg::link::RawLinkConfig>(&text, name)).is_some(),
        8 => shown(settings::load_str::<msg::signing::RawSigningConfig>(
            &text, name,
        ))
        .map(|c| c.replay_state_file_of("vehicle3"))
        .is_some(),
        9 => shown(settings::load_str::<sitl::radio::RawRadioConfig>(
            &text, name,
        ))
        .is_some(),
        _ => match ReplayState::parse(&text) {
            Ok(state) => {
                let again = ReplayState::parse(&state.to_text()).expect("its own text parses");
                assert_eq!(again, state);
                true
            }
            Err(_) => false,
        },
    }
}

/// The meta of [`checkpoint`]'s networks.
pub fn fuzz_checkpoint_meta() -> CheckpointMeta {
    CheckpointMeta {
        algorithm: "hmaac".to_owned(),
        agents: 1,
        obs_layout_version: 2,
        config_hash: "f00d".to_owned(),
    }
}

/// [`checkpoint`]'s networks: a small actor and critic with Adam state, and a target actor.
pub struct FuzzNets {
    /// `agents.0.actor`, saved with its optimiser.
    pub actor: Actor,
    /// `agents.0.critic`, saved with its optimiser.
    pub critic: Critic,
    /// `agents.0.target_actor`, saved without.
    pub target: Actor,
    /// The actor's Adam.
    pub actor_adam: Adam,
    /// The critic's Adam.
    pub critic_adam: Adam,
}

impl std::fmt::Debug for FuzzNets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FuzzNets").finish_non_exhaustive()
    }
}

impl FuzzNets {
    /// The same networks every time (seeded).
    pub fn new() -> Self {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        let dims = ActorDims {
            obs: 5,
            coord: 2,
            action: 3,
        };
        let actor = Actor::new(dims, &[4], Activation::Tanh, Init::Torch, &mut rng);
        let sizes = CriticSizes {
            state: vec![3],
            action: vec![2],
            trunk: vec![4],
        };
        let critic = Critic::new(5, 3, &sizes, Init::Torch, &mut rng);
        let target = Actor::new(dims, &[4], Activation::Tanh, Init::Torch, &mut rng);
        Self {
            actor_adam: Adam::for_network(AdamConfig::with_lr(1e-3), &actor),
            critic_adam: Adam::for_network(AdamConfig::with_lr(1e-3), &critic),
            actor,
            critic,
            target,
        }
    }

    /// Every parameter and moment, bit for bit.
    pub fn bits(&self) -> Vec<u32> {
        let nets: [&dyn Network; 3] = [&self.actor, &self.critic, &self.target];
        let adams = [&self.actor_adam, &self.critic_adam];
        nets.iter()
            .flat_map(|n| n.params().iter())
            .chain(adams.iter().flat_map(|a| a.exp_avg().iter()))
            .chain(adams.iter().flat_map(|a| a.exp_avg_sq().iter()))
            .map(|x| x.to_bits())
            .chain(adams.iter().map(|a| a.step_count() as u32))
            .collect()
    }

    /// The entries [`policy::checkpoint::load`] fills.
    pub fn entries(&mut self) -> [LoadEntry<'_>; 3] {
        [
            LoadEntry {
                name: "agents.0.actor",
                network: &mut self.actor,
                optimizer: Some(&mut self.actor_adam),
            },
            LoadEntry {
                name: "agents.0.critic",
                network: &mut self.critic,
                optimizer: Some(&mut self.critic_adam),
            },
            LoadEntry {
                name: "agents.0.target_actor",
                network: &mut self.target,
                optimizer: None,
            },
        ]
    }

    /// The manifest `policy::checkpoint::save` writes for these networks (Adam at step 0) and
    /// weights of `weights_bytes` bytes with checksum `fnv`.
    pub fn manifest(&self, weights_bytes: u64, fnv: u64) -> Manifest {
        let network = |name: &str, net: &dyn Network, optimizer: bool| ManifestNetwork {
            name: name.to_owned(),
            tensors: net
                .layout()
                .iter()
                .map(|(spec, _)| ManifestTensor {
                    name: spec.name.clone(),
                    shape: spec.shape.clone(),
                })
                .collect(),
            optimizer: optimizer.then(|| ManifestOptimizer {
                kind: "adam".to_owned(),
                step: 0,
            }),
        };
        let meta = fuzz_checkpoint_meta();
        Manifest {
            format: FORMAT.to_owned(),
            format_version: FORMAT_VERSION,
            algorithm: meta.algorithm,
            agents: meta.agents,
            obs_layout_version: meta.obs_layout_version,
            config_hash: meta.config_hash,
            weights_file: format!("ckpt.{fnv:016x}.safetensors"),
            weights_bytes,
            weights_fnv1a64: format!("{fnv:016x}"),
            networks: vec![
                network("agents.0.actor", &self.actor, true),
                network("agents.0.critic", &self.critic, true),
                network("agents.0.target_actor", &self.target, false),
            ],
            episodes: None,
        }
    }
}

impl Default for FuzzNets {
    fn default() -> Self {
        Self::new()
    }
}

/// FNV-1a 64, the weights checksum of the manifest.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// [`checkpoint`]'s modes (the first byte, modulo 3).
pub mod checkpoint_mode {
    /// The rest is a manifest.
    pub const MANIFEST: u8 = 0;
    /// The rest is a weights file for [`super::FuzzNets`] (the harness writes the manifest).
    pub const WEIGHTS: u8 = 1;
    /// A little-endian `u16` manifest length, the manifest, then the weights file; the harness
    /// sets the manifest's size and checksum to the weights'.
    pub const BOTH: u8 = 2;
}

/// The first byte picks a mode ([`checkpoint_mode`]); see the module doc. A load that fails
/// must leave the networks and optimisers as they were; one that succeeds leaves them finite.
/// Accepted: the manifest parsed (mode [`checkpoint_mode::MANIFEST`]) or the load succeeded.
pub fn checkpoint(data: &[u8]) -> bool {
    let Some((&mode, rest)) = data.split_first() else {
        return false;
    };
    let path = Path::new("fuzz/ckpt.json");
    let mut nets = FuzzNets::new();
    let (manifest, weights): (Vec<u8>, &[u8]) = match mode % 3 {
        checkpoint_mode::MANIFEST => {
            let Ok(m) = policy::checkpoint::parse_manifest(path, rest) else {
                return false;
            };
            let _ = m.meta();
            for uav in 0..m.agents.min(8) as usize {
                for role in AgentNet::ALL.iter().chain(&AgentNet::TWIN) {
                    let _ = policy::checkpoint::run::agent_net_in(&m, uav, *role);
                }
            }
            (rest.to_vec(), &[])
        }
        checkpoint_mode::WEIGHTS => {
            let m = nets.manifest(rest.len() as u64, fnv1a64(rest));
            (serde_json::to_vec(&m).expect("serialises"), rest)
        }
        _ => {
            let Some((len, rest)) = rest.split_first_chunk::<2>() else {
                return false;
            };
            let len = usize::from(u16::from_le_bytes(*len)).min(rest.len());
            let (manifest, weights) = rest.split_at(len);
            let Ok(mut m) = policy::checkpoint::parse_manifest(path, manifest) else {
                return false;
            };
            m.weights_bytes = weights.len() as u64;
            m.weights_fnv1a64 = format!("{:016x}", fnv1a64(weights));
            (serde_json::to_vec(&m).expect("serialises"), weights)
        }
    };
    let before = nets.bits();
    let meta = fuzz_checkpoint_meta();
    let result =
        policy::checkpoint::load_bytes(path, &manifest, weights, &meta, &mut nets.entries());
    match result {
        Ok(()) => {
            let nets_f32: [&dyn Network; 3] = [&nets.actor, &nets.critic, &nets.target];
            assert!(
                nets_f32
                    .iter()
                    .all(|n| n.params().iter().all(|x| x.is_finite())),
                "a load left a non-finite parameter"
            );
            true
        }
        Err(e) => {
            let _ = e.to_string();
            assert!(
                nets.bits() == before,
                "a failed load changed the networks: {e}"
            );
            mode % 3 == checkpoint_mode::MANIFEST
        }
    }
}

/// The datagram sources [`sitl_endpoint`] picks from.
const SOURCES: [SocketAddr; 4] = [
    SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 14540)),
    SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 14550)),
    SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 40000)),
    SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::new(10, 0, 0, 9), 40001)),
];

/// The messages a PX4 vehicle answers, which [`sitl_endpoint`]'s frames favour.
const ANSWERED: [u32; 14] = [
    0,   // HEARTBEAT
    4,   // PING
    11,  // SET_MODE
    20,  // PARAM_REQUEST_READ
    21,  // PARAM_REQUEST_LIST
    23,  // PARAM_SET
    43,  // MISSION_REQUEST_LIST
    44,  // MISSION_COUNT
    45,  // MISSION_CLEAR_ALL
    66,  // REQUEST_DATA_STREAM
    75,  // COMMAND_INT
    76,  // COMMAND_LONG
    84,  // SET_POSITION_TARGET_LOCAL_NED
    111, // TIMESYNC
];

/// [`sitl_endpoint`]'s script operations (the low three bits of an op byte).
pub mod endpoint_op {
    /// Advance the clock by `next byte` x 4 ms in physics steps of 4 ms, then `tick`.
    pub const TICK: u8 = 0;
    /// A raw datagram: a length byte, then that many bytes.
    pub const RAW: u8 = 1;
    /// Anything else: a well-formed frame (bit 3: the GCS link; bits 4-5: the source; bit 6:
    /// MAVLink 1 when the id fits), then sender system, component, a message id as
    /// [`super::typed_messages`] picks it (but favouring the answered messages), a length byte
    /// and the payload.
    pub const FRAME: u8 = 2;
}

/// The script [`sitl_endpoint`] runs when its first byte has bit 0 set: both links signed with
/// [`FUZZ_KEY`], and the frames it builds signed too.
pub const ENDPOINT_SIGNED: u8 = 1;

/// One vehicle and its endpoint driven by a script; see the module doc and [`endpoint_op`].
/// Checks that every reply goes to a known source and is one frame that decodes. Accepted: the
/// endpoint sent something.
pub fn sitl_endpoint(data: &[u8]) -> bool {
    let Some((&flags, mut rest)) = data.split_first() else {
        return false;
    };
    let quad = Quadrotor::new(DynamicsParams::default());
    let Ok(mut vehicle) = Vehicle::new(
        msg::ids::VehicleId::new(0).expect("vehicle 0"),
        &quad,
        &ControlParams::default(),
        0.0,
        0.0,
        0.0,
    ) else {
        panic!("the default vehicle builds");
    };
    let home = Home {
        lat_deg: 47.0,
        lon_deg: 8.0,
        alt_amsl_m: 400.0,
    };
    let mut endpoint = VehicleEndpoint::new(1, home, [14540, 14550], Duration::from_secs(5));
    let signed = flags & ENDPOINT_SIGNED != 0;
    let key = SigningKey::from_bytes(FUZZ_KEY);
    if signed {
        endpoint.sign(&key, 3);
    }
    let mut now = Duration::ZERO;
    let mut out: Vec<Outgoing> = Vec::new();
    let mut sequence = 0u8;
    let mut timestamp = 0u64;
    let mut frame = Vec::with_capacity(MAX_FRAME_SIZE);
    let mut steps = 0usize;
    let mut replies = 0usize;
    while let Some((&op, tail)) = rest.split_first() {
        rest = tail;
        match op & 7 {
            endpoint_op::TICK => {
                let n = rest.split_first().map_or(1, |(&n, tail)| {
                    rest = tail;
                    usize::from(n)
                });
                for _ in 0..n.max(1) {
                    // a bound on the physics per input, so no input runs for long
                    if steps >= 2_000 {
                        break;
                    }
                    steps += 1;
                    now += Duration::from_millis(4);
                    vehicle.step(&quad, now);
                }
                endpoint.tick(&mut vehicle, now, &mut out);
            }
            endpoint_op::RAW => {
                let Some((&len, tail)) = rest.split_first() else {
                    break;
                };
                let (datagram, tail) = tail.split_at(usize::from(len).min(tail.len()));
                rest = tail;
                let from = SOURCES[usize::from(op >> 4) % SOURCES.len()];
                let kind = if op & 8 == 0 {
                    LinkKind::Api
                } else {
                    LinkKind::Gcs
                };
                endpoint.receive(&mut vehicle, kind, from, datagram, now, &mut out);
            }
            _ => {
                let Some((&[system, component, sel], tail)) = rest.split_first_chunk::<3>() else {
                    break;
                };
                rest = tail;
                let id = if sel & 0x80 == 0 {
                    ANSWERED[usize::from(sel) % ANSWERED.len()]
                } else {
                    // the selector byte is the first of `pick_id`'s two
                    let Some((id, tail)) =
                        pick_id(&[&[sel], rest].concat()).map(|(id, t)| (id, t.len()))
                    else {
                        break;
                    };
                    rest = &rest[rest.len() - tail..];
                    id
                };
                let Some((&len, tail)) = rest.split_first() else {
                    break;
                };
                let (payload, tail) = tail.split_at(usize::from(len).min(tail.len()));
                rest = tail;
                sequence = sequence.wrapping_add(1);
                frame.clear();
                let v1 = op & 0x40 != 0 && id <= 255;
                if v1 {
                    push_v1_frame(&mut frame, sequence, (system, component), id, payload);
                } else {
                    let signature = signed.then(|| {
                        // fresh for the endpoint's system-clock verifier, and growing
                        use msg::signing::SigningClock as _;
                        let now = msg::signing::SystemSigningClock.now().0;
                        timestamp = now.max(timestamp + 1);
                        (&FUZZ_KEY, 3u8, timestamp)
                    });
                    push_v2_frame(
                        &mut frame,
                        sequence,
                        (system, component),
                        id,
                        payload,
                        signature,
                    );
                }
                let from = SOURCES[usize::from(op >> 4 & 3)];
                let kind = if op & 8 == 0 {
                    LinkKind::Api
                } else {
                    LinkKind::Gcs
                };
                endpoint.receive(&mut vehicle, kind, from, &frame, now, &mut out);
            }
        }
        replies += check_replies(&mut out, signed);
    }
    let _ = endpoint.stats();
    let _ = endpoint.rx_stats(LinkKind::Api);
    replies > 0
}

/// Every datagram the endpoint sent goes to a known peer (a source or a default remote) and
/// is exactly one frame our decoder accepts (or, for an unknown command's COMMAND_ACK, one whose
/// checksum holds); returns how many there were.
fn check_replies(out: &mut Vec<Outgoing>, signed: bool) -> usize {
    let n = out.len();
    for o in out.drain(..) {
        let known = SOURCES.contains(&o.to) || [14540, 14550].contains(&o.to.port());
        assert!(known, "a reply to {}", o.to);
        let mut decoder = Decoder::new();
        let frames: Vec<_> = decoder.decode(&o.bytes).collect();
        assert_eq!(frames.len(), 1, "{frames:?}");
        match &frames[0] {
            Ok(frame) => {
                assert_eq!(frame.wire_len, o.bytes.len());
                assert_eq!(frame.signature.is_some(), signed);
            }
            // the COMMAND_ACK of a command id the dialect does not know carries that id
            Err(msg::codec::FrameError::Parse { message_id: 77, .. }) => {}
            Err(e) => panic!("a reply the decoder rejects: {e}"),
        }
    }
    n
}

/// Appends a MAVLink 2 frame of message `id` with `payload` (cut to 255 bytes) and a correct
/// CRC; with `signature` = `(key, link_id, timestamp)` signed.
pub fn push_v2_frame(
    out: &mut Vec<u8>,
    sequence: u8,
    (system, component): (u8, u8),
    id: u32,
    payload: &[u8],
    signature: Option<(&[u8; 32], u8, u64)>,
) {
    let payload = &payload[..payload.len().min(255)];
    let start = out.len();
    let id_bytes = id.to_le_bytes();
    out.extend_from_slice(&[
        0xFD,
        payload.len() as u8,
        u8::from(signature.is_some()),
        0,
        sequence,
        system,
        component,
        id_bytes[0],
        id_bytes[1],
        id_bytes[2],
    ]);
    out.extend_from_slice(payload);
    let crc = msg::calculate_crc(&out[start + 1..], MavMessage::extra_crc(id));
    out.extend_from_slice(&crc.to_le_bytes());
    if let Some((key, link_id, timestamp)) = signature {
        out.push(link_id);
        out.extend_from_slice(&timestamp.to_le_bytes()[..6]);
        out.extend_from_slice(&[0; 6]);
        let frame = &mut out[start..];
        let mut buf = [0u8; MAX_FRAME_SIZE];
        buf[..frame.len()].copy_from_slice(frame);
        let mut sig = [0u8; 6];
        MAVLinkV2MessageRaw::from_bytes_unparsed(buf).calculate_signature(key, &mut sig);
        let n = frame.len();
        frame[n - 6..].copy_from_slice(&sig);
    }
}

/// Appends a MAVLink 1 frame of message `id` (at most 255) with `payload` and a correct CRC.
pub fn push_v1_frame(
    out: &mut Vec<u8>,
    sequence: u8,
    (system, component): (u8, u8),
    id: u32,
    payload: &[u8],
) {
    let payload = &payload[..payload.len().min(255)];
    let start = out.len();
    out.extend_from_slice(&[
        0xFE,
        payload.len() as u8,
        sequence,
        system,
        component,
        id as u8,
    ]);
    out.extend_from_slice(payload);
    let crc = msg::calculate_crc(&out[start + 1..], MavMessage::extra_crc(id));
    out.extend_from_slice(&crc.to_le_bytes());
}
