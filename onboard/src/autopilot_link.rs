//! The MAVLink connection to the autopilot over UDP: frames in and out through the `msg` codec,
//! optionally recorded to a `.tlog`.
//!
//! `udpout:IP:PORT` sends to that address from an ephemeral port (PX4 SITL latches the first
//! sender, so we speak first: a heartbeat); `udpin:IP:PORT` binds there and answers whoever spoke
//! last; `serial:DEVICE:BAUD` opens the port with tokio-serial (8N1, no flow control) and
//! reassembles frames split across reads with `msg::codec::StreamDecoder`. MAVLink 1 frames are
//! accepted inbound (PX4 may send them before it hears MAVLink 2).

use std::net::SocketAddr;
use std::time::{SystemTime, UNIX_EPOCH};

use msg::MavMessage;
use msg::codec::{Decoder, Encoder, StreamDecoder};
use msg::ids::ONBOARD_COMPONENT_ID;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio_serial::SerialPortBuilderExt;

use crate::autopilot_url::AutopilotUrl;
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
}

#[derive(Debug)]
enum Transport {
    Udp {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
        fixed_peer: bool,
        decoder: Decoder,
    },
    Serial {
        port: tokio_serial::SerialStream,
        decoder: StreamDecoder,
    },
}

/// An open autopilot link.
#[derive(Debug)]
pub struct AutopilotLink {
    url: String,
    transport: Transport,
    encoder: Encoder,
    tlog: Option<TlogWriter>,
    buf: Vec<u8>,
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
        let decoder = || Decoder::new().accept_mavlink1(true);
        let transport = match url {
            AutopilotUrl::UdpOut(addr) => {
                let local: SocketAddr = if addr.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    ([0u16; 8], 0).into()
                };
                Transport::Udp {
                    socket: UdpSocket::bind(local).await.map_err(io)?,
                    peer: Some(*addr),
                    fixed_peer: true,
                    decoder: decoder(),
                }
            }
            AutopilotUrl::UdpIn(addr) => Transport::Udp {
                socket: UdpSocket::bind(addr).await.map_err(io)?,
                peer: None,
                fixed_peer: false,
                decoder: decoder(),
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
            decoder: StreamDecoder::new(Decoder::new().accept_mavlink1(true)),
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
            tlog,
            buf: vec![0; 4096],
        }
    }

    /// Sends one message (dropped silently while a `udpin` link has heard nobody).
    pub async fn send(&mut self, message: &MavMessage) -> Result<(), LinkError> {
        let bytes = self.encoder.encode(message);
        let url = &self.url;
        let io = |error| LinkError::Io {
            url: url.clone(),
            error,
        };
        match &mut self.transport {
            Transport::Udp { socket, peer, .. } => {
                let Some(peer) = *peer else { return Ok(()) };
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
                fixed_peer,
                decoder,
            } => {
                let (n, from) = socket.recv_from(&mut self.buf).await.map_err(io)?;
                if !*fixed_peer {
                    *peer = Some(from);
                }
                for frame in decoder.decode(&self.buf[..n]).flatten() {
                    if self.tlog.is_some() {
                        record.push(self.buf[frame.offset..frame.offset + frame.wire_len].to_vec());
                    }
                    out.push(frame.message);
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
        Ok(out)
    }

    /// Decoder counters (rejected frames by reason).
    pub fn rx_stats(&self) -> &msg::codec::RxStats {
        match &self.transport {
            Transport::Udp { decoder, .. } => decoder.stats(),
            Transport::Serial { decoder, .. } => decoder.stats(),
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
