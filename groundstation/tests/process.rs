//! The `groundstation` binary as a real process: a UAV's observation gets a coordination action
//! from the fresh high-level policy, and SIGTERM stops it cleanly.

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use msg::HmaacMessage;
use msg::codec::{Decoder, Encoder};
use msg::grid::PackedGrid;
use msg::ids::{Target, VehicleId};
use msg::onboard_to_ground::Observation;

#[test]
fn answers_an_observation_and_stops_on_sigterm() {
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = std::env::temp_dir().join(format!("hmaac-gs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("gs.toml");
    std::fs::write(
        &config,
        format!("step_deadline_ms = 50\n[network]\nbind = \"127.0.0.1:{port}\"\n"),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_groundstation"))
        .args(["--config", config.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let uav = UdpSocket::bind("127.0.0.1:0").unwrap();
    uav.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut grid = PackedGrid::new(7, 3).unwrap();
    grid.set(0, 3, 4, true);
    let mut enc = Encoder::new(3, 191);
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 512];
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut answer = None;
    let mut step = 0;
    while answer.is_none() && Instant::now() < deadline {
        let obs = HmaacMessage::Observation(Observation {
            target: Target::cp(240),
            step,
            episode: 0,
            vehicle: VehicleId::new(2).unwrap(),
            layout: 2,
            scalars: vec![0.1, 0.9, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            grid,
        });
        step += 1;
        uav.send_to(&enc.encode_hmaac(&obs).unwrap(), ("127.0.0.1", port))
            .unwrap();
        if let Ok(n) = uav.recv(&mut buf) {
            answer = decoder
                .decode_hmaac(&buf[..n])
                .into_iter()
                .find_map(|r| match r {
                    Ok((_, HmaacMessage::Coordination(a))) => Some(a),
                    _ => None,
                });
        }
    }
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let answer = answer.expect("a coordination action");
    assert_eq!(answer.vehicle(), VehicleId::new(2));
    assert_eq!(answer.action.len(), 8);
    assert!(answer.action.iter().all(|v| (-1.0..=1.0).contains(v)));
    assert!(status.success(), "clean exit: {status}");
}
