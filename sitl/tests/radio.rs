//! The sitl radio as a real process: datagrams from an "onboard" socket reach a "CP" socket
//! through the link model (loss close to the configured p), the CP's replies come back to the
//! onboard, and link statistics reach the vehicle's API link.

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use msg::MavMessage;
use msg::codec::Decoder;

mod common;
use common::{Sitl, free_offset};

#[test]
fn relays_with_the_configured_loss_and_publishes_link_stats() {
    let offset = free_offset(&[14580, 18570, 14540, 14550, 14700]);
    let cp = UdpSocket::bind("127.0.0.1:0").unwrap();
    cp.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let dir = std::env::temp_dir().join(format!("hmaac-radio-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sitl.toml");
    std::fs::write(
        &config,
        format!(
            "[radio]\nenabled = true\ncp_address = \"{}\"\nseed = 3\n[radio.link.uplink]\nloss_probability = 0.3\n\
             [radio.link.downlink]\nloss_probability = 0.0\n",
            cp.local_addr().unwrap()
        ),
    )
    .unwrap();
    let _sitl = Sitl(
        Command::new(env!("CARGO_BIN_EXE_sitl"))
            .args([
                "--config",
                config.to_str().unwrap(),
                "--speed",
                "2",
                "--port-offset",
                &offset.to_string(),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("sitl starts"),
    );

    let onboard = UdpSocket::bind("127.0.0.1:0").unwrap();
    onboard
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let relay = ("127.0.0.1", 14700 + offset);
    // Wait for the radio to come up: send until the CP hears anything. The radio takes as the
    // onboard only a sender of well-formed MAVLink (noise must not redirect the downlink), so
    // the greeting is a real frame; the payloads after it are opaque bytes, relayed as they are.
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut buf = [0u8; 2048];
    let mut cp_peer = None;
    let hello = msg::codec::Encoder::new(1, 191).encode(&MavMessage::HEARTBEAT(Default::default()));
    while cp_peer.is_none() && Instant::now() < deadline {
        onboard.send_to(&hello, relay).unwrap();
        if let Ok((_, from)) = cp.recv_from(&mut buf) {
            cp_peer = Some(from);
        }
    }
    let cp_peer = cp_peer.expect("the CP hears the relay");
    while cp.recv_from(&mut buf).is_ok() {}

    // 400 numbered datagrams up; count what arrives.
    let sent = 400u32;
    for i in 0..sent {
        onboard.send_to(&i.to_le_bytes(), relay).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut got = std::collections::HashSet::new();
    let quiet_until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < quiet_until {
        if let Ok((n, from)) = cp.recv_from(&mut buf) {
            assert_eq!(from, cp_peer, "one CP-side address per vehicle");
            if n == 4 {
                got.insert(u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]));
            }
        }
    }
    let delivered = got.len() as f64 / f64::from(sent);
    assert!(
        (delivered - 0.7).abs() < 0.08,
        "delivery {delivered} with p = 0.3"
    );

    // The CP answers to the address it heard; the lossless downlink brings it back to the onboard.
    cp.send_to(b"coordination", cp_peer).unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut down = false;
    while !down && Instant::now() < deadline {
        if let Ok((n, _)) = onboard.recv_from(&mut buf) {
            down = &buf[..n] == b"coordination";
        }
    }
    assert!(down, "downlink delivered to the onboard");

    // HMAAC_LINK_STATS arrive on the vehicle's API link.
    let api = UdpSocket::bind("127.0.0.1:0").unwrap();
    api.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut decoder = Decoder::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut stats = None;
    while stats.is_none() && Instant::now() < deadline {
        api.send_to(
            &msg::codec::Encoder::new(245, 190).encode(&MavMessage::HEARTBEAT(Default::default())),
            ("127.0.0.1", 14580 + offset),
        )
        .unwrap();
        if let Ok(n) = api.recv(&mut buf) {
            for frame in decoder.decode(&buf[..n]).flatten() {
                if let MavMessage::HMAAC_LINK_STATS(s) = frame.message {
                    stats = Some(s);
                }
            }
        }
    }
    let stats = stats.expect("link statistics published");
    assert!(stats.up_sent >= sent, "{stats:?}");
    assert!(stats.up_dropped > 0 && stats.down_dropped == 0, "{stats:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
