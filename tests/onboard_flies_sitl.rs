//! The onboard runtime flies the real `sitl` binary over UDP, as it would fly PX4: start-up
//! (heartbeat, position, MIS_TAKEOFF_ALT, arm, take-off, OFFBOARD), one decision per simulator
//! step with a scripted pilot, safe setpoints, and a landing commanded on shutdown.

mod common;

use std::net::UdpSocket;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use msg::MavMessage;
use msg::codec::Decoder;
use onboard::autopilot_link::AutopilotLink;
use onboard::autopilot_url::AutopilotUrl;
use onboard::runtime::run;

#[test]
fn onboard_takes_off_flies_its_pilot_and_lands_on_shutdown() {
    let (_sitl, offset) = common::start_sitl();
    // A ground station that only listens on the GCS link, to watch the landing.
    let gcs = UdpSocket::bind(("127.0.0.1", 14550 + offset)).unwrap();
    gcs.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();

    let seen = Arc::new(Mutex::new(Vec::new()));
    let params = common::params();
    let tlog_path = std::env::temp_dir().join(format!("hmaac-onboard-{}.tlog", std::process::id()));
    let tlog = onboard::tlog::TlogWriter::create(&tlog_path).unwrap();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (watched, recorder) = (seen.clone(), seen.clone());
    let summary = runtime
        .block_on(async move {
            // sitl may still be binding: udpout heartbeats until it answers
            let url = AutopilotUrl::UdpOut(([127, 0, 0, 1], 14580 + offset).into());
            let link = AutopilotLink::connect(&url, 1, Some(tlog)).await.unwrap();
            let done = async move {
                let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
                while !common::flown_east(&watched.lock().unwrap(), 8)
                    && tokio::time::Instant::now() < deadline
                {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            };
            run(link, None, params, Box::new(common::East(recorder)), done).await
        })
        .expect("the runtime ran");
    common::assert_flew_east(&summary, &seen.lock().unwrap());

    // After shutdown the vehicle lands: the GCS link shows AUTO.LAND.
    let mut decoder = Decoder::new();
    let mut buf = [0u8; 2048];
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut landing = false;
    while !landing && Instant::now() < deadline {
        if let Ok(n) = gcs.recv(&mut buf) {
            landing = decoder
                .decode(&buf[..n])
                .flatten()
                .any(|f| matches!(f.message, MavMessage::HEARTBEAT(h) if h.custom_mode == (4 << 16 | 6 << 24)));
        }
    }
    assert!(landing, "AUTO.LAND after shutdown");

    // The .tlog holds both directions: [u64 big-endian us][one frame] records.
    let bytes = std::fs::read(&tlog_path).unwrap();
    let (mut at, mut records, mut setpoints, mut heartbeats) = (0, 0, 0, 0);
    let mut decoder = Decoder::new().accept_mavlink1(true);
    while at + 8 < bytes.len() {
        let us = u64::from_be_bytes(bytes[at..at + 8].try_into().unwrap());
        assert!(us > 1_600_000_000_000_000, "a Unix time in microseconds");
        at += 8;
        let frame = decoder
            .decode(&bytes[at..])
            .next()
            .expect("a frame")
            .expect("a valid frame");
        assert_eq!(frame.offset, 0, "the frame follows its timestamp directly");
        at += frame.wire_len;
        records += 1;
        match frame.message {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(_) => setpoints += 1,
            MavMessage::HEARTBEAT(_) => heartbeats += 1,
            _ => {}
        }
    }
    assert_eq!(at, bytes.len());
    assert!(
        records > 100 && setpoints > 10 && heartbeats > 2,
        "{records} records"
    );
    std::fs::remove_file(&tlog_path).unwrap();
}

/// `[flight] setpoints = "trajectory"`: the request (2 m/s east) is flown as the lab world's
/// motion, streamed as position, velocity and acceleration at the autopilot's position rate;
/// once past the ramp the vehicle covers the commanded 2 m per decision period.
#[test]
fn onboard_flies_its_requests_as_trajectories_at_the_commanded_speed() {
    let (_sitl, offset) = common::start_sitl();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let params = onboard::runtime::RuntimeParams {
        trajectory: Some(
            settings::Validate::validate(onboard::tracking::RawTrajectoryConfig::default())
                .unwrap(),
        ),
        ..common::params()
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (watched, recorder) = (seen.clone(), seen.clone());
    let summary = runtime
        .block_on(async move {
            let url = AutopilotUrl::UdpOut(([127, 0, 0, 1], 14580 + offset).into());
            let link = AutopilotLink::connect(&url, 1, None).await.unwrap();
            let done = async move {
                let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
                while watched.lock().unwrap().len() < 12 && tokio::time::Instant::now() < deadline {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            };
            run(link, None, params, Box::new(common::East(recorder)), done).await
        })
        .expect("the runtime ran");
    let params = common::params();
    let seen = seen.lock().unwrap();
    common::assert_flew_east(&summary, &seen);
    // Decisions 3..=8 are past the 3 m/s^2 ramp (2/3 s) and short of the fence (the default
    // area's east edge, 100 m, plus the 15 m margin; the start is at 97.5 m east).
    let (a, b) = (seen[3], seen[8]);
    let per_decision = (b[1] - a[1]) / 5.0;
    assert!(
        (per_decision - 2.0).abs() < 0.3,
        "{per_decision} m east per decision: {seen:?}"
    );
    assert!((b[0] - a[0]).abs() < 0.5, "no drift north: {a:?} -> {b:?}");
    // The reference brakes before the fence, so the vehicle never crosses it.
    let east_fence = params.safety.fence[3];
    assert!(
        seen.iter().all(|p| p[1] < east_fence),
        "inside the fence at {east_fence} m: {seen:?}"
    );
    assert!(
        seen[seen.len() - 1][1] > east_fence - 3.0,
        "up to it: {seen:?}"
    );
    assert!(
        summary.setpoints > 5 * u64::from(summary.decisions),
        "streamed at the position rate: {summary:?}"
    );
}
