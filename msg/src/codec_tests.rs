//! Tests of the codec: round trips of every message (proptest), bad input of every kind, signing.
//!
//! What each property catches:
//! - `roundtrip_*`: any field that the typed layer, the generated code or the framing loses or
//!   reorders (including MAVLink 2 trailing-zero truncation of the payload);
//! - `random_bytes_never_panic`: indexing or arithmetic on attacker-controlled lengths;
//! - `every_single_bit_flip_is_rejected`: CRC and signature coverage of every byte of a frame;
//! - `truncations_are_rejected`: framing on short buffers.

use super::*;
use crate::dialect::hmaac::{HEARTBEAT_DATA, HMAAC_COORDINATION_DATA, HMAAC_STEP_RESULT_DATA};
use crate::signing::{FixedSigningClock, SigningKey, SigningTimestamp, Verifier};
use crate::strategies;
use proptest::prelude::*;

const NOW: SigningTimestamp = SigningTimestamp(600_000_000_000); // about 2016-11, any fixed time works

fn key() -> SigningKey {
    SigningKey::from_passphrase("hmaac test key")
}

fn signer(link_id: u8) -> Signer {
    Signer::new(key(), link_id, Box::new(FixedSigningClock(NOW)))
}

fn verifier() -> Verifier {
    Verifier::new(key(), Box::new(FixedSigningClock(NOW)))
}

fn decode_all(decoder: &mut Decoder, bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
    decoder.decode(bytes).collect()
}

fn sample_coordination() -> HmaacMessage {
    HmaacMessage::Coordination(crate::ground_to_onboard::CoordinationAction {
        target: crate::ids::Target {
            system: 3,
            component: 191,
        },
        step: 17,
        episode: 2,
        action: vec![0.5, -0.25, 1.0, -1.0, 0.0, 0.125, 0.75, -0.5],
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn roundtrip_unsigned(msg in strategies::hmaac_message(), sys in 1u8..=255, comp in any::<u8>()) {
        let mut enc = Encoder::new(sys, comp);
        let bytes = enc.encode_hmaac(&msg).unwrap();
        let mut dec = Decoder::new();
        let out = dec.decode_hmaac(&bytes);
        prop_assert_eq!(out.len(), 1);
        let (frame, typed) = out.into_iter().next().unwrap().unwrap();
        prop_assert_eq!(typed, msg);
        prop_assert_eq!(frame.system_id(), sys);
        prop_assert_eq!(frame.header.component_id, comp);
        prop_assert_eq!(frame.wire_len, bytes.len());
        prop_assert_eq!(dec.stats().frames, 1);
        prop_assert_eq!(dec.stats().rejected(), 0);
    }

    #[test]
    fn roundtrip_signed(msgs in proptest::collection::vec(strategies::hmaac_message(), 1..6), link in any::<u8>()) {
        let mut enc = Encoder::signed(5, 191, signer(link));
        let mut bytes = Vec::new();
        for m in &msgs {
            enc.encode_into(&m.to_mav().unwrap(), &mut bytes);
        }
        let mut dec = Decoder::new().with_verifier(verifier());
        let out: Vec<_> = dec.decode_hmaac(&bytes).into_iter().map(|r| r.unwrap()).collect();
        prop_assert_eq!(out.len(), msgs.len());
        for ((frame, typed), sent) in out.iter().zip(&msgs) {
            prop_assert_eq!(typed, sent);
            prop_assert_eq!(frame.signature.map(|s| s.link_id), Some(link));
        }
        prop_assert_eq!(dec.stats().signing_rejected(), 0);
    }

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut dec = Decoder::new().accept_mavlink1(true);
        let results = decode_all(&mut dec, &bytes);
        let ok = results.iter().filter(|r| r.is_ok()).count() as u64;
        prop_assert_eq!(dec.stats().frames, ok);
        prop_assert_eq!(dec.stats().rejected(), results.len() as u64 - ok);
        let mut signed = Decoder::new().with_verifier(verifier());
        let _ = decode_all(&mut signed, &bytes);
    }

    #[test]
    fn random_bytes_after_a_frame_start_never_panic(
        head in prop_oneof![Just(0xFDu8), Just(0xFEu8)],
        bytes in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        let mut framed = vec![head];
        framed.extend_from_slice(&bytes);
        let mut dec = Decoder::new().accept_mavlink1(true);
        let _ = decode_all(&mut dec, &framed);
    }

    #[test]
    fn garbage_around_frames_hides_nothing(
        msg in strategies::hmaac_message(),
        before in proptest::collection::vec(any::<u8>(), 0..40),
        after in proptest::collection::vec(any::<u8>(), 0..40),
    ) {
        let frame = Encoder::new(9, 191).encode_hmaac(&msg).unwrap();
        let mut bytes = before.clone();
        bytes.extend_from_slice(&frame);
        bytes.extend_from_slice(&after);
        let mut dec = Decoder::new();
        let found = dec
            .decode_hmaac(&bytes)
            .into_iter()
            .filter_map(Result::ok)
            .any(|(_, typed)| typed == msg);
        prop_assert!(found);
    }
}

#[test]
fn every_single_bit_flip_is_rejected() {
    let frame = Encoder::signed(4, 191, signer(1))
        .encode_hmaac(&sample_coordination())
        .unwrap();
    for bit in 0..frame.len() * 8 {
        let mut bad = frame.clone();
        bad[bit / 8] ^= 1 << (bit % 8);
        let mut dec = Decoder::new().with_verifier(verifier());
        let results = decode_all(&mut dec, &bad);
        assert!(
            results.iter().all(Result::is_err),
            "bit {bit} flipped and a frame was still accepted"
        );
    }
}

#[test]
fn truncations_are_rejected() {
    let frame = Encoder::new(4, 191)
        .encode_hmaac(&sample_coordination())
        .unwrap();
    for len in 0..frame.len() {
        let mut dec = Decoder::new();
        let results = decode_all(&mut dec, &frame[..len]);
        assert!(
            results.iter().all(Result::is_err),
            "prefix of {len} bytes accepted"
        );
        if len > 0 {
            assert!(
                dec.stats().truncated >= 1,
                "prefix of {len}: {:?}",
                dec.stats()
            );
        }
    }
}

#[test]
fn wrong_crc_is_counted() {
    let mut frame = Encoder::new(4, 191)
        .encode_hmaac(&sample_coordination())
        .unwrap();
    let n = frame.len();
    frame[n - 1] ^= 0xFF;
    let mut dec = Decoder::new();
    let results = decode_all(&mut dec, &frame);
    assert!(matches!(
        results[0],
        Err(FrameError::BadCrc { message_id: 61_001 })
    ));
    assert_eq!(dec.stats().bad_crc, 1);
}

/// Builds a v2 frame by hand with a correct CRC for `id` (using `extra_crc`).
fn hand_frame(id: u32, payload: &[u8], extra_crc: u8) -> Vec<u8> {
    let mut f = vec![0xFD, payload.len() as u8, 0, 0, 0, 7, 191];
    f.extend_from_slice(&id.to_le_bytes()[..3]);
    f.extend_from_slice(payload);
    let crc = calculate_crc(&f[1..], extra_crc);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

#[test]
fn payload_longer_than_the_definition_is_rejected() {
    // A correctly checksummed HMAAC_COORDINATION whose payload is one byte longer than its 75.
    let payload = vec![1u8; 76];
    let frame = hand_frame(61_001, &payload, MavMessage::extra_crc(61_001));
    let mut dec = Decoder::new();
    let results = decode_all(&mut dec, &frame);
    assert!(matches!(
        results[0],
        Err(FrameError::BadLength {
            message_id: 61_001,
            len: 76,
            max: 75
        })
    ));
    assert_eq!(dec.stats().bad_length, 1);
}

#[test]
fn truncated_payloads_are_zero_extended_as_mavlink2_says() {
    // MAVLink 2 drops trailing zero bytes; a short payload is a valid, zero-filled one.
    let mut enc = Encoder::new(1, 191);
    let msg = MavMessage::HMAAC_LINK_STATS(crate::dialect::hmaac::HMAAC_LINK_STATS_DATA::default());
    let bytes = enc.encode(&msg);
    assert_eq!(
        bytes.len(),
        12 + 1,
        "all-zero payload truncated to one byte"
    );
    let frames = decode_all(&mut Decoder::new(), &bytes);
    assert_eq!(frames[0].as_ref().unwrap().message, msg);
}

#[test]
fn unknown_ids_are_counted() {
    let frame = hand_frame(60_999, &[1, 2, 3], 0);
    let mut dec = Decoder::new();
    let results = decode_all(&mut dec, &frame);
    assert!(matches!(
        results[0],
        Err(FrameError::UnknownMessage { message_id: 60_999 })
    ));
    assert_eq!(dec.stats().unknown_message, 1);
}

#[test]
fn unsupported_incompat_flags_are_rejected() {
    let mut frame = Encoder::new(4, 191)
        .encode_hmaac(&sample_coordination())
        .unwrap();
    frame[2] = 0x02; // rust-mavlink's 32-bit system id flag, which pymavlink and PX4 reject too
    let mut dec = Decoder::new();
    assert!(matches!(
        decode_all(&mut dec, &frame)[0],
        Err(FrameError::UnsupportedFlags { flags: 0x02 })
    ));
}

#[test]
fn invalid_enum_values_are_parse_errors() {
    // HMAAC_EGO_GRID.frame = 9 is not an HMAAC_GRID_FRAME value.
    let mut payload = vec![0u8; 82];
    payload[15] = 9; // after step, time_boot_ms, two i16, three u8: the frame byte
    payload[16] = 7; // side
    payload[17] = 3; // channels
    let frame = hand_frame(61_004, &payload, MavMessage::extra_crc(61_004));
    let mut dec = Decoder::new();
    assert!(matches!(
        decode_all(&mut dec, &frame)[0],
        Err(FrameError::Parse {
            message_id: 61_004,
            ..
        })
    ));
    assert_eq!(dec.stats().parse_errors, 1);
}

#[test]
fn nan_and_infinity_are_content_errors() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1.5] {
        let mut data = HMAAC_COORDINATION_DATA {
            count: 2,
            target_system: 1,
            ..Default::default()
        };
        data.action[1] = bad;
        let bytes = Encoder::new(240, 190).encode(&MavMessage::HMAAC_COORDINATION(data));
        let out = Decoder::new().decode_hmaac(&bytes);
        assert!(
            matches!(
                out[0],
                Err(DecodeError::Content(MsgError::BadFloat { index: 1, .. }))
            ),
            "{bad}: {out:?}"
        );
    }
    let data = HMAAC_STEP_RESULT_DATA {
        reward: f32::NAN,
        ..Default::default()
    };
    let bytes = Encoder::new(1, 1).encode(&MavMessage::HMAAC_STEP_RESULT(data));
    assert!(matches!(
        Decoder::new().decode_hmaac(&bytes)[0],
        Err(DecodeError::Content(_))
    ));
}

#[test]
fn nan_is_refused_on_encode_too() {
    let HmaacMessage::Coordination(mut c) = sample_coordination() else {
        unreachable!()
    };
    c.action[0] = f32::NAN;
    assert!(
        Encoder::new(1, 1)
            .encode_hmaac(&HmaacMessage::Coordination(c))
            .is_err()
    );
}

#[test]
fn unused_array_entries_must_be_zero() {
    let mut data = HMAAC_COORDINATION_DATA {
        count: 2,
        ..Default::default()
    };
    data.action[5] = 0.5;
    let bytes = Encoder::new(240, 190).encode(&MavMessage::HMAAC_COORDINATION(data));
    assert!(matches!(
        Decoder::new().decode_hmaac(&bytes)[0],
        Err(DecodeError::Content(MsgError::TrailingData { from: 2, .. }))
    ));
}

#[test]
fn sequence_numbers_count_up_and_wrap() {
    let mut enc = Encoder::new(2, 191);
    let msg = sample_coordination().to_mav().unwrap();
    let mut bytes = Vec::new();
    for _ in 0..300 {
        enc.encode_into(&msg, &mut bytes);
    }
    let seqs: Vec<u8> = Decoder::new()
        .decode(&bytes)
        .map(|f| f.unwrap().header.sequence)
        .collect();
    assert_eq!(seqs.len(), 300);
    assert_eq!(seqs[0], 0);
    assert_eq!(seqs[255], 255);
    assert_eq!(seqs[256], 0);
}

#[test]
fn signing_rejects_unsigned_forged_and_replayed() {
    let msg = sample_coordination().to_mav().unwrap();
    let mut dec = Decoder::new().with_verifier(verifier());

    let unsigned = Encoder::new(3, 191).encode(&msg);
    assert!(matches!(
        decode_all(&mut dec, &unsigned)[0],
        Err(FrameError::Unsigned { .. })
    ));

    let other_key = Signer::new(
        SigningKey::from_passphrase("wrong"),
        0,
        Box::new(FixedSigningClock(NOW)),
    );
    let forged = Encoder::signed(3, 191, other_key).encode(&msg);
    assert!(matches!(
        decode_all(&mut dec, &forged)[0],
        Err(FrameError::Forged { .. })
    ));

    let good = Encoder::signed(3, 191, signer(0)).encode(&msg);
    assert!(decode_all(&mut dec, &good)[0].is_ok());
    assert!(matches!(
        decode_all(&mut dec, &good)[0],
        Err(FrameError::Replayed { .. })
    ));

    let stats = dec.stats();
    assert_eq!(
        (stats.unsigned, stats.forged, stats.replayed, stats.frames),
        (1, 1, 1, 1)
    );
    assert_eq!(stats.signing_rejected(), 3);
}

#[test]
fn a_new_stream_more_than_a_minute_old_is_a_replay() {
    let msg = sample_coordination().to_mav().unwrap();
    let old = SigningTimestamp(NOW.0 - 61 * 100_000);
    let stale = Signer::new(key(), 0, Box::new(FixedSigningClock(old)));
    let frame = Encoder::signed(3, 191, stale).encode(&msg);
    let mut dec = Decoder::new().with_verifier(verifier());
    assert!(matches!(
        decode_all(&mut dec, &frame)[0],
        Err(FrameError::Replayed { .. })
    ));
    // 59 s old is still fine for a stream never seen before.
    let recent = Signer::new(
        key(),
        0,
        Box::new(FixedSigningClock(SigningTimestamp(NOW.0 - 59 * 100_000))),
    );
    let frame = Encoder::signed(3, 191, recent).encode(&msg);
    assert!(decode_all(&mut dec, &frame)[0].is_ok());
}

#[test]
fn signer_timestamps_strictly_increase_on_a_stopped_clock() {
    let mut enc = Encoder::signed(3, 191, signer(2));
    let msg = sample_coordination().to_mav().unwrap();
    let mut bytes = Vec::new();
    for _ in 0..5 {
        enc.encode_into(&msg, &mut bytes);
    }
    let stamps: Vec<u64> = Decoder::new()
        .decode(&bytes)
        .map(|f| f.unwrap().signature.unwrap().timestamp)
        .collect();
    assert_eq!(stamps, (0..5).map(|i| NOW.0 + i).collect::<Vec<_>>());
}

#[test]
fn mavlink1_is_rejected_unless_enabled() {
    // HEARTBEAT in MAVLink 1: 0xFE len seq sys comp id payload crc
    let payload = [0u8, 0, 0, 0, 2, 12, 0, 3, 3];
    let mut f = vec![0xFE, payload.len() as u8, 0, 1, 1, 0];
    f.extend_from_slice(&payload);
    let crc = calculate_crc(&f[1..], MavMessage::extra_crc(0));
    f.extend_from_slice(&crc.to_le_bytes());
    let mut strict = Decoder::new();
    assert!(matches!(
        decode_all(&mut strict, &f)[0],
        Err(FrameError::Mavlink1Rejected { message_id: 0 })
    ));
    let mut lenient = Decoder::new().accept_mavlink1(true);
    let frame = decode_all(&mut lenient, &f).remove(0).unwrap();
    assert_eq!(frame.version, MavlinkVersion::V1);
    assert!(matches!(frame.message, MavMessage::HEARTBEAT(_)));
    let mut signed = Decoder::new()
        .accept_mavlink1(true)
        .with_verifier(verifier());
    assert!(matches!(
        decode_all(&mut signed, &f)[0],
        Err(FrameError::Unsigned { .. })
    ));
}

#[test]
fn several_frames_in_one_datagram() {
    let mut enc = Encoder::new(2, 191);
    let mut bytes = Vec::new();
    enc.encode_into(&sample_coordination().to_mav().unwrap(), &mut bytes);
    enc.encode_into(
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        &mut bytes,
    );
    enc.encode_into(&sample_coordination().to_mav().unwrap(), &mut bytes);
    let frames: Vec<_> = Decoder::new().decode(&bytes).collect();
    assert_eq!(frames.len(), 3);
    assert!(frames.iter().all(Result::is_ok));
}

#[test]
fn wire_sizes_of_the_main_messages() {
    // The figures quoted in docs/sitl.md: bytes on the wire per observation upload and coordination action.
    let obs = HmaacMessage::Observation(crate::onboard_to_ground::Observation {
        target: crate::ids::Target::cp(240),
        step: 1,
        episode: 0,
        vehicle: crate::ids::VehicleId::new(0).unwrap(),
        layout: 2,
        scalars: vec![0.5, 0.5, 1.0, 0.0],
        grid: {
            let mut g = crate::grid::PackedGrid::new(7, 3).unwrap();
            g.set(2, 6, 6, true); // last cell set: nothing truncated
            g
        },
    });
    let obs_len = Encoder::new(1, 191).encode_hmaac(&obs).unwrap().len();
    assert_eq!(obs_len, 12 + 40 + 7 + 19);
    let coord_len = Encoder::new(240, 190)
        .encode_hmaac(&sample_coordination())
        .unwrap()
        .len();
    assert_eq!(coord_len, 12 + 75);
    let signed_len = Encoder::signed(240, 190, signer(0))
        .encode_hmaac(&sample_coordination())
        .unwrap()
        .len();
    assert_eq!(signed_len, 12 + 75 + 13);
}

#[test]
fn stream_decoder_reassembles_frames_split_anywhere() {
    let mut enc = Encoder::new(2, 191);
    let mut bytes = b"noise".to_vec();
    for _ in 0..5 {
        enc.encode_into(&sample_coordination().to_mav().unwrap(), &mut bytes);
        bytes.extend_from_slice(&[0xFD, 0x01]); // a stray start marker and a byte
    }
    for chunk in [1usize, 2, 7, 13, 64, 1000] {
        let mut dec = StreamDecoder::new(Decoder::new());
        let mut ok = 0;
        for piece in bytes.chunks(chunk) {
            ok += dec.push(piece).iter().filter(|r| r.is_ok()).count();
        }
        assert_eq!(ok, 5, "chunks of {chunk}");
        assert_eq!(dec.stats().frames, 5);
        assert_eq!(dec.stats().truncated, 0, "waiting is not truncation");
    }
}

proptest! {
    #[test]
    fn stream_decoder_never_panics_and_stays_bounded(chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 0..20)) {
        let mut dec = StreamDecoder::new(Decoder::new().accept_mavlink1(true));
        for c in &chunks {
            let _ = dec.push(c);
            prop_assert!(dec.pending.len() <= MAX_FRAME_SIZE, "pending {}", dec.pending.len());
        }
    }
}

#[test]
fn replay_state_saved_and_restored_refuses_frames_captured_before_a_restart() {
    // issue 16, finding 3: signed frames captured ~10 s before a restart were accepted after it
    let msg = sample_coordination().to_mav().unwrap();
    let earlier = SigningTimestamp(NOW.0 - 10 * 100_000);
    let captured = Encoder::signed(
        3,
        191,
        Signer::new(key(), 0, Box::new(FixedSigningClock(earlier))),
    )
    .encode(&msg);
    let mut before = Decoder::new().with_verifier(verifier());
    assert!(decode_all(&mut before, &captured)[0].is_ok());
    let state = before.verifier().unwrap().replay_state();
    assert_eq!(state.len(), 1);
    let dir = std::env::temp_dir().join(format!("replay-state-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cp.replay");
    assert_eq!(
        crate::signing::ReplayState::load(&path).unwrap(),
        None,
        "a first start"
    );
    state.save(&path).unwrap();
    let loaded = crate::signing::ReplayState::load(&path).unwrap().unwrap();
    assert_eq!(loaded, state);
    // a restart without the state takes the captured frame (within the new-stream minute) ...
    let mut forgetful = Decoder::new().with_verifier(verifier());
    assert!(decode_all(&mut forgetful, &captured)[0].is_ok());
    // ... one with it refuses it, and still takes the peer's next frame
    let mut restored_verifier = verifier();
    restored_verifier.restore(&loaded);
    let mut restarted = Decoder::new().with_verifier(restored_verifier);
    assert!(matches!(
        decode_all(&mut restarted, &captured)[0],
        Err(FrameError::Replayed { .. })
    ));
    let next = Encoder::signed(3, 191, signer(0)).encode(&msg);
    assert!(decode_all(&mut restarted, &next)[0].is_ok());
    // corrupt and non-regular state files are errors naming the path
    std::fs::write(&path, "newest 5\nstream 1 2\n").unwrap();
    let err = crate::signing::ReplayState::load(&path).unwrap_err();
    assert!(
        err.to_string().contains("cp.replay") && err.to_string().contains("line 2"),
        "{err}"
    );
    assert!(
        crate::signing::ReplayState::load(&dir).is_err(),
        "a directory"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
