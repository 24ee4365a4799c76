//! The onboard's autopilot link talks to one peer (issue #7): while the onboard flies the real
//! `sitl` binary, a second socket on 127.0.0.1 sends it well-formed, correctly checksummed
//! frames that claim to be the vehicle's autopilot (system 1, component 1): a disarmed HEARTBEAT
//! in another mode, a LOCAL_POSITION_NED 300 m away and an ATTITUDE facing south. The onboard
//! must ignore every one of them and keep flying its pilot, and count them as `foreign_sender`.
//!
//! - `udpout`: the peer is the configured address from the start.
//! - `udpin`: the link listens on sitl's default remote port and latches onto sitl's first
//!   HEARTBEAT; the stranger starts 300 ms before sitl, with ground-station heartbeats (255/190)
//!   and positions, which must not latch; once the onboard flies it sends autopilot heartbeats
//!   too.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use msg::MavMessage;
use msg::codec::Encoder;
use msg::dialect::hmaac::{
    ATTITUDE_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavModeFlag, MavType,
};
use onboard::autopilot_link::AutopilotLink;
use onboard::autopilot_url::AutopilotUrl;
use onboard::runtime::{RunSummary, run};

/// One at a time: both tests fly a sitl on two shared cores.
static SERIAL: Mutex<()> = Mutex::new(());

/// Where the stranger says the vehicle is (north, east), m: far outside the search area.
const FAKE_NE_M: [f32; 2] = [300.0, -300.0];

/// The stranger's lies, encoded as system 1 component 1 (the vehicle's autopilot) unless
/// `as_gcs`, in which case its heartbeat is a ground station's (255/190, no autopilot).
fn lies(enc_ap: &mut Encoder, enc_gcs: &mut Encoder, as_gcs: bool) -> Vec<Vec<u8>> {
    let heartbeat = if as_gcs {
        enc_gcs.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..HEARTBEAT_DATA::default()
        }))
    } else {
        // disarmed, in POSCTL: the start-up would restart, the decisions would stop
        enc_ap.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 3 << 16,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ..HEARTBEAT_DATA::default()
        }))
    };
    let position = enc_ap.encode(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: u32::MAX / 2,
        x: FAKE_NE_M[0],
        y: FAKE_NE_M[1],
        z: -50.0,
        ..Default::default()
    }));
    let attitude = enc_ap.encode(&MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: u32::MAX / 2,
        yaw: std::f32::consts::PI,
        ..Default::default()
    }));
    vec![heartbeat, position, attitude]
}

/// Sends lies to `to` every 20 ms until `stop`; counts the frames sent. Autopilot heartbeats go
/// out only once `flying` (for `udpin`, whose latch is the first autopilot heartbeat).
fn stranger(
    to: SocketAddr,
    latch_safe: bool,
    flying: Arc<Mutex<Vec<[f64; 3]>>>,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut ap, mut gcs) = (Encoder::new(1, 1), Encoder::new(255, 190));
        while !stop.load(Ordering::Relaxed) {
            let as_gcs = latch_safe && flying.lock().unwrap().is_empty();
            for frame in lies(&mut ap, &mut gcs, as_gcs) {
                if socket.send_to(&frame, to).is_ok() {
                    sent.fetch_add(1, Ordering::Relaxed);
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    })
}

/// Flies sitl (vehicle 0) east with a stranger attached; returns the summary, the positions the
/// pilot saw, and the frames the stranger sent.
fn fly_with_a_stranger(udpin: bool) -> (RunSummary, Vec<[f64; 3]>, u64) {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let offset = hmaac::ports::free_offset(&[14580, 18570, 14540, 14550]).expect("free ports");
    let sitl = move || {
        common::Guard(
            Command::new(common::binary("sitl"))
                .args(["--speed", "4", "--port-offset", &offset.to_string()])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("sitl starts"),
        )
    };
    let url = if udpin {
        // where sitl's API link of vehicle 0 streams before anyone talks to it
        AutopilotUrl::UdpIn(([127, 0, 0, 1], 14540 + offset).into())
    } else {
        AutopilotUrl::UdpOut(([127, 0, 0, 1], 14580 + offset).into())
    };
    let seen = Arc::new(Mutex::new(Vec::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (watched, recorder) = (seen.clone(), seen.clone());
    let (stop_in, sent_in, flying) = (stop.clone(), sent.clone(), seen.clone());
    let (summary, thread, _sitl) = runtime.block_on(async move {
        let link = AutopilotLink::connect(&url, 1, None).await.unwrap();
        let local = link.local_addr().unwrap();
        let to: SocketAddr = ([127, 0, 0, 1], local.port()).into();
        let thread = stranger(to, udpin, flying, stop_in.clone(), sent_in);
        if udpin {
            // the stranger's ground-station heartbeats arrive first and must not latch
            tokio::time::sleep(Duration::from_millis(300)).await;
        }
        let sitl = sitl();
        let done = async move {
            let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
            while !common::flown_east(&watched.lock().unwrap(), 10)
                && tokio::time::Instant::now() < deadline
            {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            stop_in.store(true, Ordering::Relaxed);
            // the stranger's last datagrams still arrive while the runtime runs
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        let summary = run(
            link,
            None,
            common::params(),
            Box::new(common::East(recorder)),
            done,
        )
        .await;
        (summary, thread, sitl)
    });
    thread.join().unwrap();
    let summary = summary.expect("the runtime ran");
    let seen = seen.lock().unwrap().clone();
    (summary, seen, sent.load(Ordering::Relaxed))
}

#[test]
fn udpout_ignores_well_formed_frames_from_another_sender_and_counts_them() {
    let (summary, seen, sent) = fly_with_a_stranger(false);
    eprintln!("{summary:?}\nstranger sent {sent} frames");
    common::assert_flew_east(&summary, &seen);
    assert!(
        seen.iter().all(|p| p[0] < f64::from(FAKE_NE_M[0]) - 50.0 && p[1] > f64::from(FAKE_NE_M[1]) + 50.0),
        "no position from the stranger reached the pilot: {seen:?}"
    );
    assert!(sent > 100, "the stranger sent {sent}");
    let rx = summary.autopilot_rx;
    // every frame the stranger sent while the link was open, up to what the kernel dropped
    assert!(
        rx.foreign_sender >= sent * 95 / 100 && rx.foreign_sender <= sent,
        "{} of {sent} counted as foreign",
        rx.foreign_sender
    );
    assert_eq!(
        rx.before_peer, 0,
        "a udpout link has its peer from the start"
    );
    assert!(rx.rejected() >= rx.foreign_sender);
    assert!(rx.frames > 100, "sitl's frames are accepted: {rx:?}");
}

#[test]
fn udpin_latches_onto_the_autopilot_not_a_ground_station_and_ignores_the_rest() {
    let (summary, seen, sent) = fly_with_a_stranger(true);
    eprintln!("{summary:?}\nstranger sent {sent} frames");
    common::assert_flew_east(&summary, &seen);
    assert!(
        seen.iter().all(|p| p[0] < f64::from(FAKE_NE_M[0]) - 50.0 && p[1] > f64::from(FAKE_NE_M[1]) + 50.0),
        "no position from the stranger reached the pilot: {seen:?}"
    );
    let rx = summary.autopilot_rx;
    assert!(
        rx.before_peer >= 30,
        "the stranger's frames before sitl spoke were dropped: {rx:?}"
    );
    // the stranger's frames before the latch are dropped as `before_peer` (with sitl's own
    // frames before its first heartbeat), the ones after as foreign
    assert!(
        rx.foreign_sender > 100,
        "autopilot heartbeats after the latch are foreign: {rx:?}"
    );
    assert!(
        rx.foreign_sender + rx.before_peer >= sent * 95 / 100,
        "{rx:?}, stranger sent {sent}"
    );
    assert!(rx.foreign_sender <= sent, "{rx:?}, stranger sent {sent}");
}
