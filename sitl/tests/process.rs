//! The `sitl` binary as a real process on 127.0.0.1: it answers on its PX4 SITL ports (shifted by
//! a free `--port-offset`), arms on command, and exits cleanly on SIGTERM.

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use msg::MavMessage;
use msg::codec::{Decoder, Encoder};
use msg::dialect::hmaac::{COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavResult};

/// An offset whose API, GCS and remote ports for one vehicle are free now (probed, then released).
mod common;
use common::{Sitl, free_offset};

fn recv_until(
    socket: &UdpSocket,
    deadline: Instant,
    mut want: impl FnMut(&MavMessage) -> bool,
) -> Option<MavMessage> {
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 2048];
    while Instant::now() < deadline {
        let Ok(n) = socket.recv(&mut buf) else {
            continue;
        };
        for frame in decoder.decode(&buf[..n]).flatten() {
            if want(&frame.message) {
                return Some(frame.message);
            }
        }
    }
    None
}

#[test]
fn answers_arms_and_stops_cleanly_on_sigterm() {
    let offset = free_offset(&[14580, 14581, 18570, 18571, 14540, 14541, 14550]);
    let child = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["--speed", "4", "--port-offset", &offset.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("sitl starts");
    let mut sitl = Sitl(child);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    socket.connect(("127.0.0.1", 14580 + offset)).unwrap();
    let mut gcs = Encoder::new(245, 190);

    // Heartbeat until the vehicle answers (the process may still be binding).
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut heard = None;
    while heard.is_none() && Instant::now() < deadline {
        let _ = socket.send(&gcs.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        heard = recv_until(&socket, Instant::now() + Duration::from_millis(300), |m| {
            matches!(m, MavMessage::HEARTBEAT(_))
        });
    }
    let Some(MavMessage::HEARTBEAT(hb)) = heard else {
        panic!("no heartbeat")
    };
    assert_eq!(hb.custom_mode, 50_593_792, "boots in AUTO.LOITER");

    // Arm once the simulated GPS has its fix (1 s simulated).
    let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut accepted = false;
    while !accepted && Instant::now() < deadline {
        socket.send(&gcs.encode(&arm)).unwrap();
        accepted = recv_until(&socket, Instant::now() + Duration::from_millis(500), |m| {
            matches!(m, MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
        })
        .is_some_and(|m| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED));
    }
    assert!(accepted, "arming accepted");

    let pid = sitl.0.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(status) = sitl.0.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "sitl did not stop on SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "clean exit: {status}");
}

#[test]
fn publishes_the_worlds_ego_grid_and_step_result_every_decision_period() {
    let offset = free_offset(&[14580, 14581, 18570, 18571, 14540, 14541, 14550]);
    let child = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args([
            "--speed",
            "5",
            "--vehicles",
            "2",
            "--port-offset",
            &offset.to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("sitl starts");
    let _sitl = Sitl(child);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    socket.connect(("127.0.0.1", 14581 + offset)).unwrap(); // vehicle 1 (system id 2)
    let mut gcs = Encoder::new(245, 190);
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 4096];
    let (mut grids, mut results) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(20);
    while (grids.len() < 3 || results.len() < 3) && Instant::now() < deadline {
        let _ = socket.send(&gcs.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        let Ok(n) = socket.recv(&mut buf) else {
            continue;
        };
        for frame in decoder.decode(&buf[..n]).flatten() {
            match msg::HmaacMessage::try_from(&frame.message) {
                Ok(msg::HmaacMessage::EgoGrid(g)) => grids.push(g),
                Ok(msg::HmaacMessage::StepResult(r)) => results.push(r),
                _ => {}
            }
        }
    }
    assert!(
        grids.len() >= 3 && results.len() >= 3,
        "{} grids, {} results",
        grids.len(),
        results.len()
    );
    for (k, r) in results.iter().enumerate().skip(1) {
        assert_eq!(
            r.step,
            results[k - 1].step + 1,
            "one result per decision step"
        );
        assert_eq!(r.vehicle.index(), 1);
        assert!(!r.done);
    }
    let g = &grids[0];
    assert_eq!(g.vehicle.index(), 1);
    assert_eq!(g.grid.channels(), 2, "obstacles and other vehicles");
    // the other vehicle starts in the next cell: it is sensed
    let side = usize::from(g.grid.side());
    let sensed = (0..side * side).any(|n| g.grid.get(1, n / side, n % side) == Some(true));
    assert!(sensed, "vehicle 0 appears in vehicle 1's grid");
    assert!(results[0].cells_new <= 1, "the cell below at most");
}
