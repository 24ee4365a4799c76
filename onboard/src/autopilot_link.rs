//! The MAVLink connection to the autopilot over UDP: frames in and out through the `msg` codec,
//! optionally recorded to a `.tlog`.
//!
//! `udpout:IP:PORT` sends to that address from an ephemeral port (PX4 SITL latches the first
//! sender, so we speak first: a heartbeat); `udpin:IP:PORT` binds there and latches onto the
//! first autopilot that sends it a HEARTBEAT (component 1, a real autopilot type), the way PX4
//! latches its partner; `serial:DEVICE:BAUD` opens the port with tokio-serial (8N1, no flow
//! control) and reassembles frames split across reads with `msg::codec::StreamDecoder`. MAVLink 1
//! frames are accepted inbound (PX4 may send them before it hears MAVLink 2).
//!
//! A UDP link has exactly one peer: the configured `udpout` address, or the latched `udpin`
//! autopilot. Datagrams from anyone else are still decoded (malformed frames count by reason in
//! [`RxStats`], as from the peer), but their well-formed frames are dropped and counted as
//! `foreign_sender`: another process on the host or the network cannot feed the vehicle view a
//! position, a mode or a step result. Until a `udpin` link has latched, well-formed frames other
//! than the latching heartbeat's datagram are dropped and counted as `before_peer`.
//!
//! Signed ([`AutopilotLink::sign`], `[autopilot.signing] key_file`; a PX4 or a sitl with signing
//! set up requires it): every frame out is signed with the key, and every frame in must be
//! signed with it (unsigned, forged and replayed frames are dropped and counted by the
//! decoder, MAVLink 1 frames among the unsigned); the verifier's replay state is kept on disk
//! ([`crate::replay_file`]) so frames captured before a restart stay replays after it.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use msg::MavMessage;
use msg::codec::{Decoder, Encoder, Frame, RxStats, StreamDecoder};
use msg::dialect::hmaac::MavAutopilot;
use msg::ids::{AUTOPILOT_COMPONENT_ID, ONBOARD_COMPONENT_ID};
use msg::signing::{Signer, SigningKey, SystemSigningClock, Verifier};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio_serial::SerialPortBuilderExt;

use crate::autopilot_url::AutopilotUrl;
use crate::replay_file::ReplayFile;
use crate::tlog::{TlogError, TlogWriter};

/// Why the autopilot link failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Binding or sending failed.
    #[error("autopilot link {url}: {error}")]
    Io {
        /// The URL.
        url: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The serial port could not be opened.
    #[error("autopilot link {url}: {error}")]
    Serial {
        /// The URL.
        url: String,
        /// The serial error.
        error: tokio_serial::Error,
    },
    /// The recording failed.
    #[error(transparent)]
    Tlog(#[from] TlogError),
    /// The signing replay state could not be read.
    #[error("autopilot link {url}: {error}")]
    ReplayState {
        /// The URL.
        url: String,
        /// What went wrong with the file.
        error: msg::signing::SigningError,
    },
}

/// Who a UDP link talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Peer {
    /// `udpout`: the configured address, from the start.
    Fixed(SocketAddr),
    /// `udpin`: the first sender of an autopilot HEARTBEAT, once one arrived.
    Latched(Option<SocketAddr>),
}

impl Peer {
    fn address(self) -> Option<SocketAddr> {
        match self {
            Self::Fixed(a) => Some(a),
            Self::Latched(a) => a,
        }
    }
}

/// The decoder of frames from the autopilot: MAVLink 1 accepted (PX4 may send it before it
/// hears MAVLink 2).
fn inbound_decoder() -> Decoder {
    Decoder::new().accept_mavlink1(true)
}

/// A HEARTBEAT of an autopilot (component 1, not `MAV_AUTOPILOT_INVALID`, which ground
/// stations and companion computers send): what a `udpin` link latches onto.
fn is_autopilot_heartbeat(frame: &Frame) -> bool {
    frame.header.component_id == AUTOPILOT_COMPONENT_ID
        && matches!(&frame.message, MavMessage::HEARTBEAT(h) if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID)
}

#[derive(Debug)]
enum Transport {
    Udp {
        socket: UdpSocket,
        peer: Peer,
        decoder: Decoder,
        /// Well-formed frames from other senders, dropped.
        foreign: u64,
        /// Well-formed frames before a `udpin` latch, dropped.
        before_peer: u64,
    },
    Serial {
        port: tokio_serial::SerialStream,
        decoder: StreamDecoder,
    },
}

impl Transport {
    fn verifier(&self) -> Option<&Verifier> {
        match self {
            Transport::Udp { decoder, .. } => decoder.verifier(),
            Transport::Serial { decoder, .. } => decoder.verifier(),
        }
    }
}

/// An open autopilot link.
#[derive(Debug)]
pub struct AutopilotLink {
    url: String,
    transport: Transport,
    encoder: Encoder,
    system_id: u8,
    tlog: Option<TlogWriter>,
    buf: Vec<u8>,
    replay: Option<ReplayFile>,
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

impl AutopilotLink {
    /// Opens the link of system `system_id` (the vehicle's own id, component 191).
    pub async fn connect(
        url: &AutopilotUrl,
        system_id: u8,
        tlog: Option<TlogWriter>,
    ) -> Result<Self, LinkError> {
        let shown = url.to_string();
        let io = |error| LinkError::Io {
            url: shown.clone(),
            error,
        };
        let decoder = inbound_decoder;
        let transport = match url {
            AutopilotUrl::UdpOut(addr) => {
                let local: SocketAddr = if addr.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    ([0u16; 8], 0).into()
                };
                Transport::Udp {
                    socket: UdpSocket::bind(local).await.map_err(io)?,
                    peer: Peer::Fixed(*addr),
                    decoder: decoder(),
                    foreign: 0,
                    before_peer: 0,
                }
            }
            AutopilotUrl::UdpIn(addr) => Transport::Udp {
                socket: UdpSocket::bind(addr).await.map_err(io)?,
                peer: Peer::Latched(None),
                decoder: decoder(),
                foreign: 0,
                before_peer: 0,
            },
            AutopilotUrl::Serial { device, baud } => Transport::Serial {
                port: tokio_serial::new(device, *baud)
                    .open_native_async()
                    .map_err(|error| LinkError::Serial {
                        url: shown.clone(),
                        error,
                    })?,
                decoder: StreamDecoder::new(decoder()),
            },
        };
        Ok(Self::with_transport(shown, transport, system_id, tlog))
    }

    /// A link over an already open serial port (a pseudo-terminal in tests).
    pub fn over_serial(
        port: tokio_serial::SerialStream,
        system_id: u8,
        tlog: Option<TlogWriter>,
    ) -> Self {
        let transport = Transport::Serial {
            port,
            decoder: StreamDecoder::new(inbound_decoder()),
        };
        Self::with_transport("serial".to_owned(), transport, system_id, tlog)
    }

    fn with_transport(
        url: String,
        transport: Transport,
        system_id: u8,
        tlog: Option<TlogWriter>,
    ) -> Self {
        Self {
            url,
            transport,
            encoder: Encoder::new(system_id, ONBOARD_COMPONENT_ID),
            system_id,
            tlog,
            buf: vec![0; 4096],
            replay: None,
        }
    }

    /// Signs the link with `key` (see the module doc): frames out carry signatures with link
    /// id `link_id`, frames in must be signed; the replay state is restored from and saved to
    /// `replay_state_file` when given (a missing file is a fresh start, an unreadable one an
    /// error naming it). Call before the first send.
    pub fn sign(
        &mut self,
        key: SigningKey,
        link_id: u8,
        replay_state_file: Option<PathBuf>,
    ) -> Result<(), LinkError> {
        let mut verifier = Verifier::new(key.clone(), Box::new(SystemSigningClock));
        if let Some(path) = replay_state_file {
            self.replay = Some(ReplayFile::open(path, &mut verifier, "autopilot").map_err(
                |error| LinkError::ReplayState {
                    url: self.url.clone(),
                    error,
                },
            )?);
        }
        self.encoder = Encoder::signed(
            self.system_id,
            ONBOARD_COMPONENT_ID,
            Signer::new(key, link_id, Box::new(SystemSigningClock)),
        );
        let decoder = inbound_decoder().with_verifier(verifier);
        match &mut self.transport {
            Transport::Udp { decoder: d, .. } => *d = decoder,
            Transport::Serial { decoder: d, .. } => *d = StreamDecoder::new(decoder),
        }
        Ok(())
    }

    /// Whether the link is signed.
    pub fn is_signed(&self) -> bool {
        self.encoder.is_signing()
    }

    /// Saves the replay state when due (never waiting, see [`ReplayFile::save`]).
    async fn save_replay(&mut self, force: bool) {
        if let (Some(file), Some(verifier)) = (self.replay.as_mut(), self.transport.verifier()) {
            file.save(verifier, force).await;
        }
    }

    /// Saves the replay state of a signed link and waits for it: call before the process
    /// exits.
    pub async fn close(&mut self) {
        if let (Some(file), Some(verifier)) = (self.replay.as_mut(), self.transport.verifier()) {
            file.close(verifier).await;
        }
    }

    /// Sends one message (dropped silently while a `udpin` link has not latched an autopilot).
    pub async fn send(&mut self, message: &MavMessage) -> Result<(), LinkError> {
        let bytes = self.encoder.encode(message);
        let url = &self.url;
        let io = |error| LinkError::Io {
            url: url.clone(),
            error,
        };
        match &mut self.transport {
            Transport::Udp { socket, peer, .. } => {
                let Some(peer) = peer.address() else {
                    return Ok(());
                };
                socket.send_to(&bytes, peer).await.map_err(io)?;
            }
            Transport::Serial { port, .. } => port.write_all(&bytes).await.map_err(io)?,
        }
        if let Some(log) = &mut self.tlog {
            log.record(unix_us(), &bytes)?;
        }
        Ok(())
    }

    /// Waits for the next datagram (or serial read) and returns the complete messages in it (bad
    /// frames are counted by the decoder and skipped).
    pub async fn recv(&mut self) -> Result<Vec<MavMessage>, LinkError> {
        let url = &self.url;
        let io = |error| LinkError::Io {
            url: url.clone(),
            error,
        };
        let mut out = Vec::new();
        let now = unix_us();
        let mut record: Vec<Vec<u8>> = Vec::new();
        match &mut self.transport {
            Transport::Udp {
                socket,
                peer,
                decoder,
                foreign,
                before_peer,
            } => {
                let (n, from) = socket.recv_from(&mut self.buf).await.map_err(io)?;
                // decode first: malformed frames count by reason whoever sent them
                let frames: Vec<Frame> = decoder.decode(&self.buf[..n]).flatten().collect();
                let accepted = match *peer {
                    Peer::Fixed(a) | Peer::Latched(Some(a)) => {
                        if from != a {
                            *foreign += frames.len() as u64;
                        }
                        from == a
                    }
                    Peer::Latched(None) => {
                        let latch = frames.iter().any(is_autopilot_heartbeat);
                        if latch {
                            *peer = Peer::Latched(Some(from));
                            tracing::info!(url = %url, autopilot = %from, "autopilot link latched");
                        } else {
                            *before_peer += frames.len() as u64;
                        }
                        latch
                    }
                };
                if accepted {
                    for frame in frames {
                        if self.tlog.is_some() {
                            record.push(
                                self.buf[frame.offset..frame.offset + frame.wire_len].to_vec(),
                            );
                        }
                        out.push(frame.message);
                    }
                }
            }
            Transport::Serial { port, decoder } => {
                let n = port.read(&mut self.buf).await.map_err(io)?;
                if n == 0 {
                    return Err(io(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "serial port closed",
                    )));
                }
                let logging = self.tlog.is_some();
                decoder.push_with(&self.buf[..n], |result, raw| {
                    if let Ok(frame) = result {
                        if logging {
                            record.push(raw.to_vec());
                        }
                        out.push(frame.message);
                    }
                });
            }
        }
        if let Some(log) = &mut self.tlog {
            for frame in &record {
                log.record(now, frame)?;
            }
        }
        self.save_replay(false).await;
        Ok(out)
    }

    /// Receive counters: rejected frames by reason, and (UDP) frames dropped for their sender.
    pub fn rx_stats(&self) -> RxStats {
        match &self.transport {
            Transport::Udp {
                decoder,
                foreign,
                before_peer,
                ..
            } => {
                let d = decoder.stats();
                RxStats {
                    frames: d.frames.saturating_sub(foreign + before_peer),
                    foreign_sender: *foreign,
                    before_peer: *before_peer,
                    ..*d
                }
            }
            Transport::Serial { decoder, .. } => *decoder.stats(),
        }
    }

    /// The peer a UDP link talks to: the `udpout` address, or the autopilot a `udpin` link
    /// latched onto (None before that, and for serial).
    pub fn peer(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Udp { peer, .. } => peer.address(),
            Transport::Serial { .. } => None,
        }
    }

    /// The local address of a UDP link (None for serial).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Udp { socket, .. } => socket.local_addr().ok(),
            Transport::Serial { .. } => None,
        }
    }

    /// Flushes the recording.
    pub fn flush(&mut self) -> Result<(), LinkError> {
        if let Some(log) = &mut self.tlog {
            log.flush()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::dialect::hmaac::HEARTBEAT_DATA;

    #[tokio::test(flavor = "current_thread")]
    async fn serial_frames_arrive_whole_even_when_written_byte_by_byte() {
        let (ours, mut theirs) =
            tokio_serial::SerialStream::pair().expect("a pseudo-terminal pair");
        let mut link = AutopilotLink::over_serial(ours, 1, None);
        // the autopilot side writes two heartbeats one byte at a time
        let mut enc = Encoder::new(1, 1);
        let mut bytes = enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        bytes.extend(enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        let writer = tokio::spawn(async move {
            for b in bytes {
                theirs.write_all(&[b]).await.unwrap();
                theirs.flush().await.unwrap();
            }
            theirs
        });
        let mut got = 0;
        while got < 2 {
            let messages = tokio::time::timeout(std::time::Duration::from_secs(5), link.recv())
                .await
                .unwrap()
                .unwrap();
            got += messages
                .iter()
                .filter(|m| matches!(m, MavMessage::HEARTBEAT(_)))
                .count();
        }
        let mut theirs = writer.await.unwrap();
        // and what we send arrives on the other side
        link.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
            .await
            .unwrap();
        let mut buf = [0u8; 64];
        let n = tokio::time::timeout(std::time::Duration::from_secs(5), theirs.read(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert!(n > 0 && buf[0] == 0xFD);
        assert_eq!(link.rx_stats().frames, 2);
    }

    fn autopilot_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            ..HEARTBEAT_DATA::default()
        })
    }

    fn position(x: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(msg::dialect::hmaac::LOCAL_POSITION_NED_DATA {
            x,
            ..Default::default()
        })
    }

    async fn next(link: &mut AutopilotLink) -> Vec<MavMessage> {
        tokio::time::timeout(std::time::Duration::from_secs(5), link.recv())
            .await
            .expect("a datagram")
            .expect("no I/O error")
    }

    /// Issue 16: signing on the autopilot link. Frames out are signed with the key; unsigned
    /// and forged frames in are dropped and counted; a frame captured before a restart is a
    /// replay after it, because the replay state was saved at close and restored at sign.
    #[tokio::test(flavor = "current_thread")]
    async fn a_signed_link_signs_refuses_unsigned_and_keeps_its_replay_state_across_restarts() {
        let dir = std::env::temp_dir().join(format!("onboard-ap-replay-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let state = dir.join("ap.replay");
        let key = SigningKey::from_passphrase("autopilot");
        let autopilot = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let url = AutopilotUrl::UdpOut(autopilot.local_addr().unwrap());
        let mut px4 = Encoder::signed(
            1,
            1,
            Signer::new(key.clone(), 0, Box::new(SystemSigningClock)),
        );
        let captured = px4.encode(&position(2.0));
        let open = || async {
            let mut link = AutopilotLink::connect(&url, 1, None).await.unwrap();
            link.sign(key.clone(), 3, Some(state.clone())).unwrap();
            let port = link.local_addr().unwrap().port();
            (link, SocketAddr::from(([127, 0, 0, 1], port)))
        };
        let (mut first, ours) = open().await;
        assert!(first.is_signed());
        first.send(&autopilot_heartbeat()).await.unwrap();
        let mut buf = [0u8; 512];
        let (n, _) = autopilot.recv_from(&mut buf).await.unwrap();
        let mut checked =
            Decoder::new().with_verifier(Verifier::new(key.clone(), Box::new(SystemSigningClock)));
        assert_eq!(
            checked.decode(&buf[..n]).flatten().count(),
            1,
            "signed with the key"
        );
        assert_eq!(checked.stats().signing_rejected(), 0);

        let mut plain = Encoder::new(1, 1);
        autopilot
            .send_to(&plain.encode(&position(9.0)), ours)
            .await
            .unwrap();
        assert!(next(&mut first).await.is_empty());
        let other = SigningKey::from_passphrase("not the key");
        let mut forger = Encoder::signed(1, 1, Signer::new(other, 0, Box::new(SystemSigningClock)));
        autopilot
            .send_to(&forger.encode(&position(8.0)), ours)
            .await
            .unwrap();
        assert!(next(&mut first).await.is_empty());
        autopilot.send_to(&captured, ours).await.unwrap();
        assert_eq!(next(&mut first).await, vec![position(2.0)]);
        let stats = first.rx_stats();
        assert_eq!(
            (stats.frames, stats.unsigned, stats.forged),
            (1, 1, 1),
            "{stats:?}"
        );
        first.close().await;
        drop(first);

        let (mut second, ours) = open().await;
        autopilot.send_to(&captured, ours).await.unwrap();
        assert!(
            next(&mut second).await.is_empty(),
            "the captured frame is a replay"
        );
        assert_eq!(second.rx_stats().replayed, 1);
        autopilot
            .send_to(&px4.encode(&position(3.0)), ours)
            .await
            .unwrap();
        assert_eq!(next(&mut second).await, vec![position(3.0)]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "current_thread")]
    async fn udpout_accepts_only_its_autopilot_and_counts_the_others() {
        let autopilot = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let url = AutopilotUrl::UdpOut(autopilot.local_addr().unwrap());
        let mut link = AutopilotLink::connect(&url, 1, None).await.unwrap();
        let ours = link.local_addr().unwrap();
        let ours: SocketAddr = ([127, 0, 0, 1], ours.port()).into();
        let (mut real, mut fake) = (Encoder::new(1, 1), Encoder::new(1, 1));
        // the stranger speaks for the same system: two frames in one datagram, then garbage
        let mut both = fake.encode(&autopilot_heartbeat());
        both.extend(fake.encode(&position(500.0)));
        stranger.send_to(&both, ours).await.unwrap();
        assert!(next(&mut link).await.is_empty());
        let mut bad = fake.encode(&position(500.0));
        let last = bad.len() - 1;
        bad[last] ^= 0x55;
        stranger.send_to(&bad, ours).await.unwrap();
        assert!(next(&mut link).await.is_empty());
        autopilot
            .send_to(&real.encode(&position(1.0)), ours)
            .await
            .unwrap();
        assert_eq!(next(&mut link).await, vec![position(1.0)]);
        let stats = link.rx_stats();
        assert_eq!(
            (stats.frames, stats.foreign_sender, stats.bad_crc),
            (1, 2, 1)
        );
        assert_eq!(stats.rejected(), 3, "foreign frames count as rejected");
        assert_eq!(link.peer(), Some(autopilot.local_addr().unwrap()));
    }

    #[tokio::test(flavor = "current_thread")]
    async fn udpin_latches_the_first_autopilot_heartbeat_and_ignores_everyone_else() {
        let url = AutopilotUrl::UdpIn(([127, 0, 0, 1], 0).into());
        let mut link = AutopilotLink::connect(&url, 1, None).await.unwrap();
        let ours = link.local_addr().unwrap();
        let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let autopilot = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let impostor = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        // nothing to send to yet
        link.send(&autopilot_heartbeat()).await.unwrap();
        assert_eq!(link.peer(), None);
        // a ground station's heartbeat (component 190, no autopilot) and a position: no latch
        let mut qgc = Encoder::new(255, 190);
        gcs.send_to(
            &qgc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
            ours,
        )
        .await
        .unwrap();
        assert!(next(&mut link).await.is_empty());
        gcs.send_to(&qgc.encode(&position(500.0)), ours)
            .await
            .unwrap();
        assert!(next(&mut link).await.is_empty());
        assert_eq!(link.peer(), None);
        // the autopilot's heartbeat latches it, and its datagram is accepted whole
        let mut px4 = Encoder::new(1, 1);
        let mut first = px4.encode(&autopilot_heartbeat());
        first.extend(px4.encode(&position(1.0)));
        autopilot.send_to(&first, ours).await.unwrap();
        assert_eq!(
            next(&mut link).await,
            vec![autopilot_heartbeat(), position(1.0)]
        );
        assert_eq!(link.peer(), Some(autopilot.local_addr().unwrap()));
        // a second autopilot later changes nothing
        let mut other = Encoder::new(1, 1);
        impostor
            .send_to(&other.encode(&autopilot_heartbeat()), ours)
            .await
            .unwrap();
        assert!(next(&mut link).await.is_empty());
        assert_eq!(link.peer(), Some(autopilot.local_addr().unwrap()));
        // replies go to the latched autopilot only
        link.send(&position(2.0)).await.unwrap();
        let mut buf = [0u8; 512];
        let (n, from) = tokio::time::timeout(
            std::time::Duration::from_secs(5),
            autopilot.recv_from(&mut buf),
        )
        .await
        .unwrap()
        .unwrap();
        assert_eq!(from.port(), ours.port());
        let got: Vec<MavMessage> = Decoder::new()
            .decode(&buf[..n])
            .flatten()
            .map(|f| f.message)
            .collect();
        assert_eq!(got, vec![position(2.0)]);
        let stats = link.rx_stats();
        assert_eq!(
            (stats.frames, stats.before_peer, stats.foreign_sender),
            (2, 2, 1)
        );
    }

    #[test]
    fn a_missing_serial_device_is_a_clear_error() {
        let url: AutopilotUrl = "serial:/dev/does-not-exist:57600".parse().unwrap();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let err = rt
            .block_on(AutopilotLink::connect(&url, 1, None))
            .unwrap_err();
        assert!(err.to_string().contains("/dev/does-not-exist"), "{err}");
    }
}
