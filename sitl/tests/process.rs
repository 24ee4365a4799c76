//! The `sitl` binary as a real process on 127.0.0.1: it answers on its PX4 SITL ports (shifted by
//! a free `--port-offset`), arms on command, and exits cleanly on SIGTERM.

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use msg::MavMessage;
use msg::codec::{Decoder, Encoder};
use msg::dialect::hmaac::{COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavResult};

/// An offset whose API, GCS and remote ports for one vehicle are free now (probed, then released).
fn free_offset() -> u16 {
    let seed = u64::from(std::process::id()) * 7919;
    for attempt in 0..500u64 {
        let offset = 1000 + ((seed + attempt * 131) % 3900) as u16 * 10;
        let ports = [14580, 18570, 14540, 14550].map(|p| p + offset);
        if ports
            .iter()
            .all(|&p| UdpSocket::bind(("0.0.0.0", p)).is_ok())
        {
            return offset;
        }
    }
    panic!("no free port offset");
}

struct Sitl(Child);

impl Drop for Sitl {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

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
    let offset = free_offset();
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
