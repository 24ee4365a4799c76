//! The MAVLink connection to the autopilot over UDP: frames in and out through the `msg` codec,
//! optionally recorded to a `.tlog`.
//!
//! `udpout:IP:PORT` sends to that address from an ephemeral port (PX4 SITL latches the first
//! sender, so we speak first: a heartbeat); `udpin:IP:PORT` binds there and answers whoever spoke
//! last. MAVLink 1 frames are accepted inbound (PX4 may send them before it hears MAVLink 2).
//! Serial links are not built yet: [`AutopilotLink::connect`] says so instead of pretending.

use std::net::SocketAddr;
use std::time::{SystemTime, UNIX_EPOCH};

use msg::MavMessage;
use msg::codec::{Decoder, Encoder};
use msg::ids::ONBOARD_COMPONENT_ID;
use tokio::net::UdpSocket;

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
    /// The URL names a transport this build does not have.
    #[error("autopilot link {0}: serial links are not supported yet; use udpout: or udpin:")]
    Unsupported(String),
    /// The recording failed.
    #[error(transparent)]
    Tlog(#[from] TlogError),
}

/// An open autopilot link.
#[derive(Debug)]
pub struct AutopilotLink {
    url: String,
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    fixed_peer: bool,
    encoder: Encoder,
    decoder: Decoder,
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
        let (socket, peer, fixed_peer) = match url {
            AutopilotUrl::UdpOut(addr) => {
                let local: SocketAddr = if addr.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    ([0u16; 8], 0).into()
                };
                (UdpSocket::bind(local).await.map_err(io)?, Some(*addr), true)
            }
            AutopilotUrl::UdpIn(addr) => (UdpSocket::bind(addr).await.map_err(io)?, None, false),
            AutopilotUrl::Serial { .. } => return Err(LinkError::Unsupported(shown)),
        };
        Ok(Self {
            url: shown,
            socket,
            peer,
            fixed_peer,
            encoder: Encoder::new(system_id, ONBOARD_COMPONENT_ID),
            decoder: Decoder::new().accept_mavlink1(true),
            tlog,
            buf: vec![0; 4096],
        })
    }

    /// Sends one message (dropped silently while a `udpin` link has heard nobody).
    pub async fn send(&mut self, message: &MavMessage) -> Result<(), LinkError> {
        let Some(peer) = self.peer else { return Ok(()) };
        let bytes = self.encoder.encode(message);
        if let Some(log) = &mut self.tlog {
            log.record(unix_us(), &bytes)?;
        }
        self.socket
            .send_to(&bytes, peer)
            .await
            .map_err(|error| LinkError::Io {
                url: self.url.clone(),
                error,
            })?;
        Ok(())
    }

    /// Waits for the next datagram and returns the messages it holds (bad frames are counted
    /// by the decoder and skipped).
    pub async fn recv(&mut self) -> Result<Vec<MavMessage>, LinkError> {
        let (n, from) = self
            .socket
            .recv_from(&mut self.buf)
            .await
            .map_err(|error| LinkError::Io {
                url: self.url.clone(),
                error,
            })?;
        if !self.fixed_peer {
            self.peer = Some(from);
        }
        let mut out = Vec::new();
        let now = unix_us();
        for frame in self.decoder.decode(&self.buf[..n]).flatten() {
            if let Some(log) = &mut self.tlog {
                log.record(now, &self.buf[frame.offset..frame.offset + frame.wire_len])?;
            }
            out.push(frame.message);
        }
        Ok(out)
    }

    /// Decoder counters (rejected frames by reason).
    pub fn rx_stats(&self) -> &msg::codec::RxStats {
        self.decoder.stats()
    }

    /// Flushes the recording.
    pub fn flush(&mut self) -> Result<(), LinkError> {
        if let Some(log) = &mut self.tlog {
            log.flush()?;
        }
        Ok(())
    }
}
