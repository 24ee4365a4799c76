//! The onboard flies the real `sitl` binary over a *serial* autopilot link, as on a companion
//! computer wired to a PX4 flight controller's TELEM port: a pseudo-terminal pair, the onboard
//! opening its slave end as `serial:/dev/pts/N:921600`, and a bridge on the master end that
//! forwards whole MAVLink frames to sitl's API UDP port and writes sitl's datagrams back,
//! paced at 921600 baud (10 bits per byte: 92 160 bytes/s, what the UART would carry).

mod common;

use std::net::UdpSocket as StdUdpSocket;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use msg::codec::StreamDecoder;
use onboard::autopilot_link::AutopilotLink;
use onboard::autopilot_url::AutopilotUrl;
use onboard::runtime::run;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::SerialPort;

const BAUD: u32 = 921_600;

#[test]
fn onboard_flies_sitl_over_a_pty_serial_link_at_921600_baud() {
    let sitl = hmaac::ports::target_dir("debug").join("sitl");
    assert!(
        sitl.exists(),
        "{} missing: build the binaries first (`cargo build --bins`; scripts/test does)",
        sitl.display()
    );
    let offset = hmaac::ports::free_offset(&[14580, 18570, 14540, 14550]).expect("free ports");
    let _sitl = common::Guard(
        Command::new(&sitl)
            .args(["--speed", "4", "--port-offset", &offset.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("sitl starts"),
    );
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let (watched, recorder) = (seen.clone(), seen.clone());
    let to_sitl = Arc::new(AtomicU64::new(0));
    let to_onboard = Arc::new(AtomicU64::new(0));
    let (up, down) = (to_sitl.clone(), to_onboard.clone());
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
        // sitl -> onboard: write each datagram at the UART's pace.
        tokio::spawn(async move {
            let mut buf = [0u8; 2048];
            let byte_time = Duration::from_secs_f64(10.0 / f64::from(BAUD));
            loop {
                let n = match udp.recv(&mut buf).await {
                    Ok(n) => n,
                    // sitl not bound yet: the kernel's port-unreachable for an early datagram
                    Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                    Err(_) => break,
                };
                if to_serial.write_all(&buf[..n]).await.is_err() {
                    break;
                }
                down.fetch_add(n as u64, Ordering::Relaxed);
                tokio::time::sleep(byte_time * n as u32).await;
            }
        });
        let url = AutopilotUrl::Serial { device, baud: BAUD };
        let link = AutopilotLink::connect(&url, 1, None)
            .await
            .expect("serial link opens");
        let params = common::params();
        let done = async move {
            let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
            while watched.lock().unwrap().len() < 8 && tokio::time::Instant::now() < deadline {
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
    let summary = summary.expect("the runtime ran");
    common::assert_flew_east(&summary, &seen.lock().unwrap());
    let (up, down) = (
        to_sitl.load(Ordering::Relaxed),
        to_onboard.load(Ordering::Relaxed),
    );
    assert!(
        up > 1_000 && down > 10_000,
        "bytes over the serial link: up {up}, down {down}"
    );
}
