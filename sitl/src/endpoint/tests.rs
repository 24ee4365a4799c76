//! Sans-I/O tests of the endpoint: datagrams in, datagrams out, no sockets.

use super::*;
use crate::control::ControlParams;
use crate::dynamics::{DynamicsParams, Quadrotor};
use msg::codec::{Decoder, Encoder};
use msg::dialect::hmaac::{COMMAND_LONG_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA};
use msg::ids::VehicleId;

const GCS: SocketAddr = SocketAddr::V4(std::net::SocketAddrV4::new(
    std::net::Ipv4Addr::LOCALHOST,
    40000,
));

fn setup() -> (VehicleEndpoint, Vehicle, Encoder) {
    let quad = Quadrotor::new(DynamicsParams::default());
    let vehicle = Vehicle::new(
        VehicleId::new(0).unwrap(),
        &quad,
        &ControlParams::default(),
        0.0,
        0.0,
        0.0,
    )
    .unwrap();
    let home = Home {
        lat_deg: 47.0,
        lon_deg: 8.0,
        alt_amsl_m: 400.0,
    };
    (
        VehicleEndpoint::new(1, home, [14540, 14550], Duration::from_secs(3600)),
        vehicle,
        Encoder::new(245, 190),
    )
}

fn exchange(
    e: &mut VehicleEndpoint,
    v: &mut Vehicle,
    bytes: &[u8],
    now: Duration,
) -> Vec<Result<msg::codec::Frame, FrameError>> {
    let mut out = Vec::new();
    e.receive(v, LinkKind::Api, GCS, bytes, now, &mut out);
    let mut decoder = Decoder::new();
    out.iter()
        .flat_map(|o| {
            assert_eq!(o.to, GCS, "replies go to the sender");
            decoder.decode(&o.bytes).collect::<Vec<_>>()
        })
        .collect()
}

fn command_long(command: MavCmd, params: [f32; 7], target: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: target,
        target_component: 1,
        confirmation: 0,
    })
}

#[test]
fn arm_is_acknowledged_to_the_sender() {
    let (mut e, mut v, mut enc) = setup();
    let arm = enc.encode(&command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        1,
    ));
    let early = exchange(&mut e, &mut v, &arm, Duration::from_millis(100));
    let MavMessage::COMMAND_ACK(ack) = &early[0].as_ref().unwrap().message else {
        panic!("{early:?}")
    };
    assert_eq!(
        ack.result,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "no GPS fix yet"
    );
    assert_eq!((ack.target_system, ack.target_component), (245, 190));
    let later = exchange(&mut e, &mut v, &arm, Duration::from_secs(2));
    let MavMessage::COMMAND_ACK(ack) = &later[0].as_ref().unwrap().message else {
        panic!()
    };
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(v.commander.armed());
}

#[test]
fn commands_for_other_systems_are_ignored() {
    let (mut e, mut v, mut enc) = setup();
    let arm = enc.encode(&command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0; 7],
        9,
    ));
    assert!(exchange(&mut e, &mut v, &arm, Duration::from_secs(2)).is_empty());
    assert_eq!(e.stats().not_for_us, 1);
    assert!(!v.commander.armed());
}

#[test]
fn param_set_echoes_and_int32_travels_bytewise() {
    let (mut e, mut v, mut enc) = setup();
    let set = enc.encode(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(4),
        target_system: 1,
        target_component: 1,
        param_id: "COM_OBL_RC_ACT".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    let replies = exchange(&mut e, &mut v, &set, Duration::from_secs(1));
    let MavMessage::PARAM_VALUE(pv) = &replies[0].as_ref().unwrap().message else {
        panic!()
    };
    assert_eq!(pv.param_id.to_str().unwrap(), "COM_OBL_RC_ACT");
    assert_eq!(pv.param_value.to_bits(), 4);
    assert_eq!(pv.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(v.params.get("COM_OBL_RC_ACT"), 4.0);

    let hash = enc.encode(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "_HASH_CHECK".into(),
    }));
    assert!(
        exchange(&mut e, &mut v, &hash, Duration::from_secs(1)).is_empty(),
        "_HASH_CHECK unanswered"
    );
}

#[test]
fn unknown_command_ids_get_a_valid_unsupported_ack() {
    let (mut e, mut v, mut enc) = setup();
    // COMMAND_LONG with command 31999, which common.xml does not define: build it from a known one.
    let mut frame = enc.encode(&command_long(MavCmd::MAV_CMD_NAV_WAYPOINT, [0.5; 7], 1));
    let len = usize::from(frame[1]);
    frame[10 + 28..10 + 30].copy_from_slice(&31_999u16.to_le_bytes());
    let crc = msg::calculate_crc(
        &frame[1..10 + len],
        <msg::MavMessage as msg::Message>::extra_crc(76),
    );
    frame[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    let replies = exchange(&mut e, &mut v, &frame, Duration::from_secs(1));
    // Our own decoder cannot hold command 31999 in MavCmd either: it must see a well-formed
    // frame (checksum right) that does not parse, whose first payload bytes are the command.
    match &replies[0] {
        Err(FrameError::Parse {
            message_id: 77,
            payload,
            ..
        }) => {
            assert_eq!(u16::from_le_bytes([payload[0], payload[1]]), 31_999);
            assert_eq!(payload[2], MavResult::MAV_RESULT_UNSUPPORTED as u8);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn telemetry_follows_the_default_rates_until_a_peer_is_heard() {
    let (mut e, mut v, _) = setup();
    let mut out = Vec::new();
    for ms in 0..1000 {
        e.tick(&mut v, Duration::from_millis(ms), &mut out);
    }
    let api: Vec<_> = out.iter().filter(|o| o.link == LinkKind::Api).collect();
    assert!(api.iter().all(|o| o.to.port() == 14540));
    let mut decoder = Decoder::new();
    let attitudes = api
        .iter()
        .flat_map(|o| decoder.decode(&o.bytes).collect::<Vec<_>>())
        .filter(|f| matches!(f, Ok(f) if matches!(f.message, MavMessage::ATTITUDE(_))))
        .count();
    assert_eq!(attitudes, 100, "ATTITUDE at 100 Hz on the API link");
}

#[test]
fn noise_does_not_make_its_sender_a_peer() {
    let (mut e, mut v, mut enc) = setup();
    let mut out = Vec::new();
    // garbage and a frame with a broken checksum: counted, not answered, default remote kept
    let mut bad = enc.encode(&MavMessage::HEARTBEAT(Default::default()));
    let last = bad.len() - 1;
    bad[last] ^= 0xFF;
    e.receive(
        &mut v,
        LinkKind::Gcs,
        GCS,
        &[0xFD, 1, 2, 3],
        Duration::ZERO,
        &mut out,
    );
    e.receive(&mut v, LinkKind::Gcs, GCS, &bad, Duration::ZERO, &mut out);
    assert!(e.stats().rejected >= 2, "{:?}", e.stats());
    out.clear();
    for ms in 0..1100 {
        e.tick(&mut v, Duration::from_millis(ms), &mut out);
    }
    let gcs: Vec<_> = out.iter().filter(|o| o.link == LinkKind::Gcs).collect();
    assert!(!gcs.is_empty() && gcs.iter().all(|o| o.to.port() == 14550));
    // a valid frame does make its sender a peer
    let good = enc.encode(&MavMessage::HEARTBEAT(Default::default()));
    e.receive(
        &mut v,
        LinkKind::Gcs,
        GCS,
        &good,
        Duration::from_millis(1100),
        &mut out,
    );
    out.clear();
    for ms in 1100..2200 {
        e.tick(&mut v, Duration::from_millis(ms), &mut out);
    }
    assert!(
        out.iter()
            .filter(|o| o.link == LinkKind::Gcs)
            .all(|o| o.to == GCS)
    );
}

/// Issue 16, finding 2: a lab can require signing on sitl's links. Signed, the endpoint
/// answers a signed command with a signed ACK, and drops (and counts) an unsigned one and one
/// signed with another key.
#[test]
fn signed_links_answer_only_signed_frames_and_sign_their_own() {
    use msg::signing::{Signer, SigningKey, SystemSigningClock, Verifier};
    let (mut e, mut v, mut unsigned) = setup();
    let key = SigningKey::from_passphrase("lab");
    e.sign(&key, 3);
    let arm = command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        1,
    );
    let mut out = Vec::new();
    e.receive(
        &mut v,
        LinkKind::Api,
        GCS,
        &unsigned.encode(&arm),
        Duration::from_millis(100),
        &mut out,
    );
    let mut stranger = Encoder::signed(
        245,
        190,
        Signer::new(
            SigningKey::from_passphrase("not the lab's"),
            0,
            Box::new(SystemSigningClock),
        ),
    );
    e.receive(
        &mut v,
        LinkKind::Api,
        GCS,
        &stranger.encode(&arm),
        Duration::from_millis(110),
        &mut out,
    );
    assert!(out.is_empty(), "no answer to an unsigned or forged frame");
    let rx = e.rx_stats(LinkKind::Api);
    assert_eq!((rx.unsigned, rx.forged), (1, 1), "{rx:?}");

    let mut client = Encoder::signed(
        245,
        190,
        Signer::new(key.clone(), 0, Box::new(SystemSigningClock)),
    );
    e.receive(
        &mut v,
        LinkKind::Api,
        GCS,
        &client.encode(&arm),
        Duration::from_millis(120),
        &mut out,
    );
    assert!(!out.is_empty(), "a signed command is answered");
    // the answer verifies with the key
    let mut verifying =
        Decoder::new().with_verifier(Verifier::new(key, Box::new(SystemSigningClock)));
    let acks: Vec<_> = out
        .iter()
        .flat_map(|o| verifying.decode(&o.bytes).collect::<Vec<_>>())
        .filter_map(Result::ok)
        .filter(|f| matches!(f.message, MavMessage::COMMAND_ACK(_)))
        .collect();
    assert_eq!(acks.len(), 1, "one signed ACK");
}
