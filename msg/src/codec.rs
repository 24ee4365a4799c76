//! The one encode/decode boundary between bytes and MAVLink messages.
//!
//! * [`Encoder`] writes MAVLink 2 frames (signed when it holds a [`Signer`]) with its own sequence
//!   counter, so receivers can count loss.
//! * [`Decoder`] splits a datagram (or any complete byte buffer) into frames and judges each one:
//!   framing, CRC, known id, payload length, enum values, and, when it holds a [`Verifier`], the
//!   signature. Every rejected frame is an [`FrameError`] value *and* a count in [`RxStats`];
//!   nothing panics on any input, and bad bytes never hide the good frames around them.
//!
//! Typed HMAAC messages come on top: [`Decoder::decode`] gives `MavMessage`s, and
//! `HmaacMessage::try_from(&frame.message)` validates content (ranges, NaN).
//!
//! Frame layout (MAVLink 2): `0xFD len incompat compat seq sys comp id0 id1 id2 payload[len]
//! crc0 crc1 [link_id ts0..ts5 sig0..sig5]`; MAVLink 1: `0xFE len seq sys comp id payload crc0 crc1`.

use mavlink_core::consts::MAX_FRAME_SIZE;
use mavlink_core::consts::v2::{IFLAG_SIGNED, SIGNATURE_SIZE};
use mavlink_core::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, calculate_crc};

use crate::dialect::hmaac::MavMessage;
use crate::error::MsgError;
use crate::message::{HmaacMessage, hmaac_max_payload};
use crate::signing::{Signer, Verdict, Verifier};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V1_OVERHEAD: usize = 8;
const V2_HEADER: usize = 10;
const CRC_LEN: usize = 2;

/// Why one frame was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// A frame start whose declared length runs past the end of the buffer.
    #[error("truncated frame: needs {needed} bytes, {available} available")]
    Truncated {
        /// Bytes the header announces.
        needed: usize,
        /// Bytes left in the buffer.
        available: usize,
    },
    /// The checksum does not match.
    #[error("bad CRC on message id {message_id}")]
    BadCrc {
        /// Message id from the header.
        message_id: u32,
    },
    /// The id is not in the dialect (its checksum cannot be checked).
    #[error("unknown message id {message_id}")]
    UnknownMessage {
        /// Message id from the header.
        message_id: u32,
    },
    /// The payload is longer than the message definition allows.
    #[error("message id {message_id}: payload of {len} bytes exceeds its {max}")]
    BadLength {
        /// Message id.
        message_id: u32,
        /// Payload length on the wire.
        len: usize,
        /// Largest payload of this message.
        max: usize,
    },
    /// Incompatibility flags this decoder does not implement (e.g. rust-mavlink's 32-bit sysid).
    #[error("unsupported incompatibility flags {flags:#04x}")]
    UnsupportedFlags {
        /// The flags byte.
        flags: u8,
    },
    /// The payload does not parse (e.g. an enum value the dialect does not define). The frame's
    /// checksum held, so its sender and payload are kept: a vehicle still answers a COMMAND_LONG
    /// whose command id it does not know with COMMAND_ACK UNSUPPORTED.
    #[error("message id {message_id} does not parse: {reason}")]
    Parse {
        /// Message id.
        message_id: u32,
        /// The parser's explanation.
        reason: String,
        /// Sender system id.
        system_id: u8,
        /// Sender component id.
        component_id: u8,
        /// The raw payload (zero-extended bytes are not added).
        payload: Vec<u8>,
    },
    /// A MAVLink 1 frame where only MAVLink 2 is accepted.
    #[error("MAVLink 1 frame (message id {message_id}) rejected")]
    Mavlink1Rejected {
        /// Message id.
        message_id: u32,
    },
    /// Signing is required and the frame is not signed.
    #[error("unsigned frame (message id {message_id}) rejected")]
    Unsigned {
        /// Message id.
        message_id: u32,
    },
    /// The signature does not match the key.
    #[error("forged or corrupted signature on message id {message_id}")]
    Forged {
        /// Message id.
        message_id: u32,
    },
    /// A correctly signed frame with a stale timestamp.
    #[error("replayed frame (message id {message_id}, timestamp {timestamp})")]
    Replayed {
        /// Message id.
        message_id: u32,
        /// Its signing timestamp.
        timestamp: u64,
    },
}

/// Counters of everything a [`Decoder`] has seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RxStats {
    /// Frames accepted.
    pub frames: u64,
    /// Bytes skipped while looking for a frame start.
    pub garbage_bytes: u64,
    /// [`FrameError::Truncated`].
    pub truncated: u64,
    /// [`FrameError::BadCrc`].
    pub bad_crc: u64,
    /// [`FrameError::UnknownMessage`].
    pub unknown_message: u64,
    /// [`FrameError::BadLength`].
    pub bad_length: u64,
    /// [`FrameError::UnsupportedFlags`].
    pub unsupported_flags: u64,
    /// [`FrameError::Parse`].
    pub parse_errors: u64,
    /// [`FrameError::Mavlink1Rejected`].
    pub mavlink1_rejected: u64,
    /// [`FrameError::Unsigned`].
    pub unsigned: u64,
    /// [`FrameError::Forged`].
    pub forged: u64,
    /// [`FrameError::Replayed`].
    pub replayed: u64,
    /// Well-formed frames from a sender that is not the link's peer (an autopilot link's
    /// configured `udpout` address, or the autopilot a `udpin` link latched onto), dropped by the
    /// transport after decoding. Not counted in `frames`.
    pub foreign_sender: u64,
    /// Well-formed frames that reached a `udpin` link before any autopilot HEARTBEAT latched its
    /// peer, dropped (expected during start-up, so not in [`Self::rejected`]). Not counted in
    /// `frames`.
    pub before_peer: u64,
}

impl RxStats {
    /// Frames rejected for any reason (malformed, refused by the signing check, or from a foreign
    /// sender).
    pub fn rejected(&self) -> u64 {
        self.truncated
            + self.bad_crc
            + self.unknown_message
            + self.bad_length
            + self.unsupported_flags
            + self.parse_errors
            + self.mavlink1_rejected
            + self.unsigned
            + self.forged
            + self.replayed
            + self.foreign_sender
    }

    /// Frames rejected by the signing check (unsigned, forged, replayed).
    pub fn signing_rejected(&self) -> u64 {
        self.unsigned + self.forged + self.replayed
    }

    fn count(&mut self, err: &FrameError) {
        let slot = match err {
            FrameError::Truncated { .. } => &mut self.truncated,
            FrameError::BadCrc { .. } => &mut self.bad_crc,
            FrameError::UnknownMessage { .. } => &mut self.unknown_message,
            FrameError::BadLength { .. } => &mut self.bad_length,
            FrameError::UnsupportedFlags { .. } => &mut self.unsupported_flags,
            FrameError::Parse { .. } => &mut self.parse_errors,
            FrameError::Mavlink1Rejected { .. } => &mut self.mavlink1_rejected,
            FrameError::Unsigned { .. } => &mut self.unsigned,
            FrameError::Forged { .. } => &mut self.forged,
            FrameError::Replayed { .. } => &mut self.replayed,
        };
        *slot += 1;
    }
}

/// The signature block of a signed frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignatureInfo {
    /// Link id of the sender's channel.
    pub link_id: u8,
    /// Signing timestamp (10 us since 2015).
    pub timestamp: u64,
}

/// One accepted frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender ids and sequence.
    pub header: MavHeader,
    /// The decoded message.
    pub message: MavMessage,
    /// Wire version.
    pub version: MavlinkVersion,
    /// Present on signed MAVLink 2 frames.
    pub signature: Option<SignatureInfo>,
    /// Size of the frame on the wire, bytes.
    pub wire_len: usize,
    /// Where the frame starts in the buffer given to [`Decoder::decode`].
    pub offset: usize,
}

impl Frame {
    /// Sender system id.
    pub fn system_id(&self) -> u8 {
        // the decoder rejects 32-bit system ids, so this never truncates
        self.header.system_id as u8
    }
}

/// Writes MAVLink 2 frames from one system/component, optionally signed.
#[derive(Debug)]
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signer: Option<Signer>,
}

impl Encoder {
    /// An unsigned encoder for `(system_id, component_id)`.
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            signer: None,
        }
    }

    /// An encoder that signs every frame.
    pub fn signed(system_id: u8, component_id: u8, signer: Signer) -> Self {
        Self {
            signer: Some(signer),
            ..Self::new(system_id, component_id)
        }
    }

    /// Whether frames are signed.
    pub fn is_signing(&self) -> bool {
        self.signer.is_some()
    }

    /// Sequence number the next frame will carry.
    pub fn next_sequence(&self) -> u8 {
        self.sequence
    }

    /// Appends one frame carrying `message` to `out`; returns its length.
    pub fn encode_into(&mut self, message: &MavMessage, out: &mut Vec<u8>) -> usize {
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &mut self.signer {
            Some(signer) => {
                raw.serialize_message_for_signing(header, message);
                signer.sign(&mut raw);
            }
            None => raw.serialize_message(header, message),
        }
        let bytes = raw.raw_bytes();
        out.extend_from_slice(bytes);
        bytes.len()
    }

    /// One frame carrying `message`.
    pub fn encode(&mut self, message: &MavMessage) -> Vec<u8> {
        let mut out = Vec::with_capacity(64);
        self.encode_into(message, &mut out);
        out
    }

    /// One frame carrying a typed HMAAC message, after the receiver's checks.
    pub fn encode_hmaac(&mut self, message: &HmaacMessage) -> Result<Vec<u8>, MsgError> {
        Ok(self.encode(&message.to_mav()?))
    }

    /// [`Self::encode_hmaac`] appended to `out` (no buffer of its own); the frame's length.
    /// Nothing is appended (and no sequence number used) when the message fails the checks.
    pub fn encode_hmaac_into(
        &mut self,
        message: &HmaacMessage,
        out: &mut Vec<u8>,
    ) -> Result<usize, MsgError> {
        Ok(self.encode_into(&message.to_mav()?, out))
    }
}

/// Splits byte buffers into judged frames; see the module doc.
#[derive(Debug, Default)]
pub struct Decoder {
    verifier: Option<Verifier>,
    accept_v1: bool,
    stats: RxStats,
}

impl Decoder {
    /// A decoder that accepts unsigned MAVLink 2 only (the CP link without a key).
    pub fn new() -> Self {
        Self::default()
    }

    /// Requires every frame to carry a valid, fresh signature.
    #[must_use]
    pub fn with_verifier(mut self, verifier: Verifier) -> Self {
        self.verifier = Some(verifier);
        self
    }

    /// Also accepts MAVLink 1 frames (autopilot links: pymavlink and PX4 may send them). Ignored
    /// when signing is required, since MAVLink 1 cannot be signed.
    #[must_use]
    pub fn accept_mavlink1(mut self, accept: bool) -> Self {
        self.accept_v1 = accept;
        self
    }

    /// What has been seen so far.
    pub fn stats(&self) -> &RxStats {
        &self.stats
    }

    /// The signature verifier, when frames must be signed.
    pub fn verifier(&self) -> Option<&Verifier> {
        self.verifier.as_ref()
    }

    /// Iterates over the frames in `bytes` (a complete datagram or buffer): each item is an accepted
    /// [`Frame`] or the reason one candidate was rejected. Statistics update as it goes.
    pub fn decode<'a>(&'a mut self, bytes: &'a [u8]) -> Frames<'a> {
        Frames {
            decoder: self,
            bytes,
            pos: 0,
        }
    }

    /// Decodes `bytes` and keeps only the HMAAC messages that pass validation, with their frames;
    /// every other outcome is counted, and content errors are returned beside.
    pub fn decode_hmaac(
        &mut self,
        bytes: &[u8],
    ) -> Vec<Result<(Frame, HmaacMessage), DecodeError>> {
        self.decode(bytes)
            .map(|item| {
                let frame = item.map_err(DecodeError::Frame)?;
                let typed = HmaacMessage::try_from(&frame.message).map_err(DecodeError::Content)?;
                Ok((frame, typed))
            })
            .collect()
    }

    /// Judges the candidate at `bytes[0]` (a start marker). On success or failure returns how many
    /// bytes to advance: the whole frame for frames whose checksum held, one byte otherwise (so a
    /// marker inside noise cannot swallow a real frame behind it).
    fn judge(&mut self, bytes: &[u8]) -> (usize, Result<Frame, FrameError>) {
        match bytes[0] {
            STX_V2 => self.judge_v2(bytes),
            _ => self.judge_v1(bytes),
        }
    }

    fn judge_v2(&mut self, bytes: &[u8]) -> (usize, Result<Frame, FrameError>) {
        if bytes.len() < V2_HEADER {
            return (
                1,
                Err(FrameError::Truncated {
                    needed: V2_HEADER,
                    available: bytes.len(),
                }),
            );
        }
        let len = usize::from(bytes[1]);
        let flags = bytes[2];
        if flags & !IFLAG_SIGNED != 0 {
            return (1, Err(FrameError::UnsupportedFlags { flags }));
        }
        let signed = flags & IFLAG_SIGNED != 0;
        let total = V2_HEADER + len + CRC_LEN + if signed { SIGNATURE_SIZE } else { 0 };
        if bytes.len() < total {
            return (
                1,
                Err(FrameError::Truncated {
                    needed: total,
                    available: bytes.len(),
                }),
            );
        }
        let message_id = u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]);
        if MavMessage::default_message_from_id(message_id).is_none() {
            return (1, Err(FrameError::UnknownMessage { message_id }));
        }
        let mut buf = [0u8; MAX_FRAME_SIZE];
        buf[..total].copy_from_slice(&bytes[..total]);
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(buf);
        if !raw.has_valid_crc::<MavMessage>() {
            return (1, Err(FrameError::BadCrc { message_id }));
        }
        // From here on the frame is certainly a frame: skip all of it whatever the verdict.
        if let Some(max) = hmaac_max_payload(message_id).filter(|&max| len > max) {
            return (
                total,
                Err(FrameError::BadLength {
                    message_id,
                    len,
                    max,
                }),
            );
        }
        let signature = signed.then(|| SignatureInfo {
            link_id: raw.signature_link_id(),
            timestamp: raw.signature_timestamp(),
        });
        if let Some(verifier) = &mut self.verifier {
            match verifier.check(&raw, signed) {
                Verdict::Valid => {}
                Verdict::Unsigned => return (total, Err(FrameError::Unsigned { message_id })),
                Verdict::Forged => return (total, Err(FrameError::Forged { message_id })),
                Verdict::Replayed => {
                    let timestamp = raw.signature_timestamp();
                    return (
                        total,
                        Err(FrameError::Replayed {
                            message_id,
                            timestamp,
                        }),
                    );
                }
            }
        }
        let parsed = MavMessage::parse(MavlinkVersion::V2, message_id, raw.payload());
        let message = match parsed {
            Ok(m) => m,
            Err(e) => {
                let err = FrameError::Parse {
                    message_id,
                    reason: e.to_string(),
                    system_id: bytes[5],
                    component_id: bytes[6],
                    payload: raw.payload().to_vec(),
                };
                return (total, Err(err));
            }
        };
        let header = MavHeader {
            system_id: bytes[5].into(),
            component_id: bytes[6],
            sequence: bytes[4],
        };
        (
            total,
            Ok(Frame {
                header,
                message,
                version: MavlinkVersion::V2,
                signature,
                wire_len: total,
                offset: 0,
            }),
        )
    }

    fn judge_v1(&mut self, bytes: &[u8]) -> (usize, Result<Frame, FrameError>) {
        if bytes.len() < 6 {
            return (
                1,
                Err(FrameError::Truncated {
                    needed: 6,
                    available: bytes.len(),
                }),
            );
        }
        let len = usize::from(bytes[1]);
        let total = V1_OVERHEAD + len;
        if bytes.len() < total {
            return (
                1,
                Err(FrameError::Truncated {
                    needed: total,
                    available: bytes.len(),
                }),
            );
        }
        let message_id = u32::from(bytes[5]);
        if MavMessage::default_message_from_id(message_id).is_none() {
            return (1, Err(FrameError::UnknownMessage { message_id }));
        }
        let crc = u16::from_le_bytes([bytes[6 + len], bytes[7 + len]]);
        if crc != calculate_crc(&bytes[1..6 + len], MavMessage::extra_crc(message_id)) {
            return (1, Err(FrameError::BadCrc { message_id }));
        }
        if !self.accept_v1 || self.verifier.is_some() {
            let err = if self.verifier.is_some() {
                FrameError::Unsigned { message_id }
            } else {
                FrameError::Mavlink1Rejected { message_id }
            };
            return (total, Err(err));
        }
        let message = match MavMessage::parse(MavlinkVersion::V1, message_id, &bytes[6..6 + len]) {
            Ok(m) => m,
            Err(e) => {
                let err = FrameError::Parse {
                    message_id,
                    reason: e.to_string(),
                    system_id: bytes[3],
                    component_id: bytes[4],
                    payload: bytes[6..6 + len].to_vec(),
                };
                return (total, Err(err));
            }
        };
        let header = MavHeader {
            system_id: bytes[3].into(),
            component_id: bytes[4],
            sequence: bytes[2],
        };
        (
            total,
            Ok(Frame {
                header,
                message,
                version: MavlinkVersion::V1,
                signature: None,
                wire_len: total,
                offset: 0,
            }),
        )
    }
}

/// A frame error or a content error, from [`Decoder::decode_hmaac`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The frame was rejected.
    #[error(transparent)]
    Frame(FrameError),
    /// The frame was fine but its content is not a valid HMAAC message.
    #[error(transparent)]
    Content(MsgError),
}

/// A [`Decoder`] for byte streams (serial, TCP): bytes arrive in arbitrary chunks, a frame may
/// span several, and a frame whose end has not arrived yet waits for the next chunk instead of
/// counting as truncated. Everything else (judging, counting) is the datagram decoder's.
#[derive(Debug, Default)]
pub struct StreamDecoder {
    decoder: Decoder,
    pending: Vec<u8>,
}

impl StreamDecoder {
    /// A stream decoder judging frames like `decoder`.
    pub fn new(decoder: Decoder) -> Self {
        Self {
            decoder,
            pending: Vec::with_capacity(2 * MAX_FRAME_SIZE),
        }
    }

    /// What has been seen so far.
    pub fn stats(&self) -> &RxStats {
        self.decoder.stats()
    }

    /// The signature verifier, if frames must be signed.
    pub fn verifier(&self) -> Option<&Verifier> {
        self.decoder.verifier()
    }

    /// Appends `bytes` and returns every frame (or rejection) that is complete now.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
        let mut out = Vec::new();
        self.push_with(bytes, |result, _| out.push(result));
        out
    }

    /// Like [`Self::push`], handing each outcome to `each` together with the frame's raw bytes
    /// (empty for a rejection), e.g. for a `.tlog`.
    pub fn push_with(
        &mut self,
        bytes: &[u8],
        mut each: impl FnMut(Result<Frame, FrameError>, &[u8]),
    ) {
        self.pending.extend_from_slice(bytes);
        let mut pos = 0;
        loop {
            let rest = &self.pending[pos..];
            let Some(skip) = rest.iter().position(|&b| b == STX_V2 || b == STX_V1) else {
                self.decoder.stats.garbage_bytes += rest.len() as u64;
                pos = self.pending.len();
                break;
            };
            self.decoder.stats.garbage_bytes += skip as u64;
            let start = pos + skip;
            let (advance, mut result) = self.decoder.judge(&self.pending[start..]);
            if matches!(result, Err(FrameError::Truncated { .. })) {
                // the frame's end is still on its way
                pos = start;
                break;
            }
            let raw: &[u8] = match &mut result {
                Ok(frame) => {
                    frame.offset = start;
                    self.decoder.stats.frames += 1;
                    &self.pending[start..start + frame.wire_len]
                }
                Err(e) => {
                    self.decoder.stats.count(e);
                    &[]
                }
            };
            each(result, raw);
            pos = start + advance;
        }
        self.pending.drain(..pos);
    }
}

/// Iterator returned by [`Decoder::decode`].
#[derive(Debug)]
pub struct Frames<'a> {
    decoder: &'a mut Decoder,
    bytes: &'a [u8],
    pos: usize,
}

impl Iterator for Frames<'_> {
    type Item = Result<Frame, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        let rest = &self.bytes[self.pos..];
        let skip = rest.iter().position(|&b| b == STX_V2 || b == STX_V1);
        let start = match skip {
            Some(s) => s,
            None => {
                self.decoder.stats.garbage_bytes += rest.len() as u64;
                self.pos = self.bytes.len();
                return None;
            }
        };
        self.decoder.stats.garbage_bytes += start as u64;
        self.pos += start;
        let start = self.pos;
        let (advance, mut result) = self.decoder.judge(&self.bytes[start..]);
        if let Ok(frame) = &mut result {
            frame.offset = start;
        }
        self.pos += advance;
        match &result {
            Ok(_) => self.decoder.stats.frames += 1,
            Err(e) => self.decoder.stats.count(e),
        }
        Some(result)
    }
}

#[cfg(test)]
#[path = "codec_tests.rs"]
mod tests;
