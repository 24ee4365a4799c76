//! The onboard flies the real `sitl` binary over a *serial* autopilot link, as on a companion
//! computer wired to a PX4 flight controller's TELEM port: a pseudo-terminal pair, the onboard
//! opening its slave end as `serial:/dev/pts/N:921600`, and a bridge on the master end that
//! forwards whole MAVLink frames to sitl's API UDP port and writes sitl's datagrams back,
//! paced at 921600 baud (10 bits per byte: 92 160 bytes/s, what the UART would carry).
//!
//! The second test makes the line hostile (issue #7): the bridge interleaves seeded garbage into
//! the byte stream toward the onboard (random bytes, frames with a broken CRC, truncated frames,
//! frames with unknown message ids, MAVLink 1 frames with a broken CRC, and now and then noise
//! inside one of sitl's frames), and the onboard must still fly the same flight and count the
//! drops: a mirror `StreamDecoder` fed the very same bytes says how many.

mod common;

use std::net::UdpSocket as StdUdpSocket;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use msg::codec::{Encoder, RxStats, StreamDecoder};
use msg::dialect::hmaac::{COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot};
use msg::{MavMessage, Message};
use onboard::autopilot_link::AutopilotLink;
use onboard::autopilot_url::AutopilotUrl;
use onboard::runtime::run;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::SerialPort;

const BAUD: u32 = 921_600;

/// One flight at a time: each runs a sitl on two shared cores.
static SERIAL: Mutex<()> = Mutex::new(());

/// One hostile chunk for the serial line (never an acceptable frame).
fn garbage(rng: &mut ChaCha8Rng, enc: &mut Encoder, i: u64) -> Vec<u8> {
    // a disarmed PX4 heartbeat and an ACK: harmful if a broken copy were believed
    let message = if i.is_multiple_of(2) {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            ..HEARTBEAT_DATA::default()
        })
    } else {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA::default())
    };
    match i % 5 {
        // random bytes, markers (0xFD, 0xFE) included
        0 => (0..rng.random_range(1..120))
            .map(|_| rng.random())
            .collect(),
        // a frame with a broken checksum
        1 => {
            let mut f = enc.encode(&message);
            let at = f.len() - 1 - (i as usize / 5 % 2);
            f[at] ^= rng.random_range(1..=255u8);
            f
        }
        // a frame cut short (its length field then reaches into what follows)
        2 => {
            let f = enc.encode(&message);
            f[..rng.random_range(1..f.len())].to_vec()
        }
        // an unknown message id, CRC over a made-up CRC_EXTRA
        3 => {
            let id = 0x0A_BC00 + (i as u32 % 50);
            let len = rng.random_range(0..40u8);
            let mut f = vec![0xFD, len, 0, 0, i as u8, 1, 1];
            f.extend_from_slice(&id.to_le_bytes()[..3]);
            f.extend((0..len).map(|_| rng.random_range(0..0xF0u8)));
            let crc = msg::calculate_crc(&f[1..], 0x42);
            f.extend_from_slice(&crc.to_le_bytes());
            f
        }
        // a MAVLink 1 heartbeat with a broken checksum
        _ => {
            let mut f = vec![0xFE, 9, i as u8, 1, 1, 0];
            f.extend((0..9).map(|_| rng.random_range(0..0xF0u8)));
            let crc = msg::calculate_crc(&f[1..], MavMessage::extra_crc(0)) ^ 0x0101;
            f.extend_from_slice(&crc.to_le_bytes());
            f
        }
    }
}

/// What one flight over the pty showed.
struct Flight {
    summary: onboard::runtime::RunSummary,
    seen: Vec<[f64; 3]>,
    up_bytes: u64,
    down_bytes: u64,
    /// Hostile chunks written toward the onboard.
    hostile_chunks: u64,
    /// Counters of a decoder fed every byte written toward the onboard.
    mirror: RxStats,
}

#[test]
fn onboard_flies_sitl_over_a_pty_serial_link_at_921600_baud() {
    let f = fly_over_serial(None);
    common::assert_flew_east(&f.summary, &f.seen);
    assert!(
        f.up_bytes > 1_000 && f.down_bytes > 10_000,
        "bytes over the serial link: up {}, down {}",
        f.up_bytes,
        f.down_bytes
    );
    assert_eq!(f.summary.autopilot_rx.rejected(), 0, "a clean line");
}

#[test]
fn onboard_keeps_flying_through_garbage_on_the_serial_line_and_counts_it() {
    let f = fly_over_serial(Some(0x5E41_0007));
    eprintln!(
        "{} hostile chunks; onboard {:?}; mirror {:?}",
        f.hostile_chunks, f.summary.autopilot_rx, f.mirror
    );
    common::assert_flew_east(&f.summary, &f.seen);
    assert!(f.hostile_chunks > 100, "{} chunks", f.hostile_chunks);
    let (got, all) = (f.summary.autopilot_rx, f.mirror);
    // every kind is seen and counted
    assert!(
        got.bad_crc > 0 && got.unknown_message > 0 && got.garbage_bytes > 0,
        "{got:?}"
    );
    // as many as the mirror counted, up to the bytes still unread when the onboard stopped
    assert!(got.rejected() <= all.rejected(), "{got:?} vs {all:?}");
    assert!(
        got.rejected() >= all.rejected() * 9 / 10,
        "{got:?} vs {all:?}"
    );
    assert!(got.frames <= all.frames && got.frames >= all.frames * 9 / 10);
    assert!(
        got.rejected() >= f.hostile_chunks / 2,
        "{got:?} for {} chunks",
        f.hostile_chunks
    );
}

/// Flies vehicle 0 east over a pty bridged to sitl; with `hostile = Some(seed)`, garbage from
/// that seed is interleaved into the bytes toward the onboard.
fn fly_over_serial(hostile: Option<u64>) -> Flight {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_sitl, offset) = common::start_sitl();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let (watched, recorder) = (seen.clone(), seen.clone());
    let to_sitl = Arc::new(AtomicU64::new(0));
    let to_onboard = Arc::new(AtomicU64::new(0));
    let (up, down) = (to_sitl.clone(), to_onboard.clone());
    let chunks = Arc::new(AtomicU64::new(0));
    let mirror = Arc::new(Mutex::new(RxStats::default()));
    let (chunks_in, mirror_in) = (chunks.clone(), mirror.clone());
    let summary = runtime.block_on(async move {
        let (master, slave) = tokio_serial::SerialStream::pair().expect("a pseudo-terminal pair");
        let device = slave.name().expect("the slave end has a path");
        let (mut from_onboard, mut to_serial) = tokio::io::split(master);
        let udp = StdUdpSocket::bind("127.0.0.1:0").unwrap();
        udp.connect(("127.0.0.1", 14580 + offset)).unwrap();
        udp.set_nonblocking(true).unwrap();
        let udp = Arc::new(tokio::net::UdpSocket::from_std(udp).unwrap());
        // onboard -> sitl: reassemble frames from the byte stream, one datagram per frame.
        let tx = udp.clone();
        tokio::spawn(async move {
            let mut frames = StreamDecoder::new(msg::codec::Decoder::new().accept_mavlink1(true));
            let mut buf = [0u8; 512];
            while let Ok(n) = from_onboard.read(&mut buf).await {
                if n == 0 {
                    break;
                }
                let mut whole = Vec::new();
                frames.push_with(&buf[..n], |r, raw| {
                    if r.is_ok() {
                        whole.push(raw.to_vec());
                    }
                });
                for f in whole {
                    up.fetch_add(f.len() as u64, Ordering::Relaxed);
                    let _ = tx.send(&f).await;
                }
            }
        });
        // sitl -> onboard: write each datagram at the UART's pace (with garbage between and,
        // now and then, inside them when the line is hostile).
        tokio::spawn(async move {
            let mut buf = [0u8; 2048];
            let byte_time = Duration::from_secs_f64(10.0 / f64::from(BAUD));
            let mut rng = ChaCha8Rng::seed_from_u64(hostile.unwrap_or(0));
            let mut enc = Encoder::new(1, 1);
            let mut seen = StreamDecoder::new(msg::codec::Decoder::new().accept_mavlink1(true));
            let mut datagrams = 0u64;
            loop {
                let n = match udp.recv(&mut buf).await {
                    Ok(n) => n,
                    // sitl not bound yet: the kernel's port-unreachable for an early datagram
                    Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                    Err(_) => break,
                };
                datagrams += 1;
                let mut line = buf[..n].to_vec();
                if hostile.is_some() && datagrams.is_multiple_of(8) {
                    let i = chunks_in.fetch_add(1, Ordering::Relaxed);
                    let noise = garbage(&mut rng, &mut enc, i);
                    if i % 10 == 9 {
                        // noise inside sitl's frame: that frame is lost too
                        let at = rng.random_range(1..n);
                        line.splice(at..at, noise);
                    } else {
                        line.extend(noise);
                    }
                }
                let _ = seen.push(&line);
                *mirror_in.lock().unwrap() = *seen.stats();
                if to_serial.write_all(&line).await.is_err() {
                    break;
                }
                down.fetch_add(line.len() as u64, Ordering::Relaxed);
                tokio::time::sleep(byte_time * line.len() as u32).await;
            }
        });
        let url = AutopilotUrl::Serial { device, baud: BAUD };
        let link = AutopilotLink::connect(&url, 1, None)
            .await
            .expect("serial link opens");
        let params = common::params();
        let done = async move {
            let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
            while !common::flown_east(&watched.lock().unwrap(), 8)
                && tokio::time::Instant::now() < deadline
            {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        };
        let summary = run(link, None, params, Box::new(common::East(recorder)), done).await;
        drop(slave);
        summary
    });
    let (up_bytes, down_bytes) = (
        to_sitl.load(Ordering::Relaxed),
        to_onboard.load(Ordering::Relaxed),
    );
    eprintln!("serial bridge: {up_bytes} bytes to sitl, {down_bytes} to the onboard");
    let seen = seen.lock().unwrap().clone();
    let mirror = *mirror.lock().unwrap();
    Flight {
        summary: summary.expect("the runtime ran"),
        seen,
        up_bytes,
        down_bytes,
        hostile_chunks: chunks.load(Ordering::Relaxed),
        mirror,
    }
}
