//! MAVLink 2 message signing for the CP link: keys, signing on send, and a verifier that tells
//! unsigned, forged and replayed frames apart (so each can be counted).
//!
//! The signature is the MAVLink 2 one: the first 6 bytes of
//! `SHA-256(key || frame header || payload || crc || link_id || timestamp)`, computed by
//! mavlink-core's `calculate_signature`, so it interoperates with pymavlink and PX4. Timestamps are
//! 48-bit counts of 10 us since 2015-01-01 00:00 UTC taken from an injected [`SigningClock`];
//! a signer never repeats one.
//!
//! Replay protection follows the MAVLink rules: per stream `(link_id, system, component)` a
//! timestamp must grow; a stream the verifier has not seen is refused when its first timestamp is
//! more than one minute older than the newest time the verifier knows (its clock or any frame).
//! The spec asks a receiver to keep that state across restarts: [`ReplayState`] is it, saved
//! atomically to a small text file and restored into a new [`Verifier`], so frames captured
//! before a restart are still refused after it.
//!
//! Keys come from a file named in config (never from a committed config): either exactly 32 raw
//! bytes, or 64 hexadecimal characters (surrounding whitespace ignored). MAVProxy's convention of
//! `SHA-256(passphrase)` is available as [`SigningKey::from_passphrase`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use mavlink_core::MAVLinkV2MessageRaw;
use mavlink_core::consts::v2::SIGNATURE_VALUE_SIZE;
use sha2::{Digest, Sha256};

/// Seconds from the Unix epoch to 2015-01-01 00:00:00 UTC, the MAVLink signing epoch.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A new stream may start at most this far (one minute, in 10 us units) behind the newest time known.
const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Timestamps are 48 bits wide on the wire.
const TIMESTAMP_MASK: u64 = (1 << 48) - 1;

/// The `[signing]` table of the CP-link configs (onboard and groundstation).
#[derive(Debug, Clone, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSigningConfig {
    /// Path of the MAVLink 2 signing key (32 raw bytes or 64 hex digits), relative to the working
    /// directory. Empty (the default): the link is not signed. Never commit a key.
    pub key_file: String,
    /// Link id written into outgoing signatures, 0..=255 (default 0).
    pub link_id: u8,
    /// Where the verifier's replay state (the last timestamp of every peer's signing stream) is
    /// kept across restarts ([`ReplayState`]). Empty (the default): the key file's path with
    /// `.replay` appended (an onboard: `.vehicle{I}.replay`, [`SigningConfig::replay_state_file_of`]).
    /// Ignored when the link is not signed.
    pub replay_state_file: String,
}

/// Validated `[signing]` table.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SigningConfig {
    /// The key file, if the link is signed.
    pub key_file: Option<PathBuf>,
    /// Link id of outgoing signatures.
    pub link_id: u8,
    /// The replay-state file, when the link is signed.
    pub replay_state_file: Option<PathBuf>,
}

impl settings::Validate for RawSigningConfig {
    type Valid = SigningConfig;

    fn validate(self) -> Result<SigningConfig, settings::InvalidValue> {
        let key_file = match self.key_file.trim() {
            "" => None,
            path => Some(PathBuf::from(path)),
        };
        let replay_state_file = key_file
            .as_ref()
            .map(|key| match self.replay_state_file.trim() {
                "" => with_suffix(key, ".replay"),
                path => PathBuf::from(path),
            });
        Ok(SigningConfig {
            key_file,
            link_id: self.link_id,
            replay_state_file,
        })
    }
}

/// `path` with `suffix` appended to its last component.
fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(suffix);
    PathBuf::from(p)
}

impl SigningConfig {
    /// The replay-state file of one of several processes that share the key (the onboards of
    /// a team, tagged `vehicle{I}`), when the link is signed: the configured file, or instead of
    /// the default the key file's path with `.{tag}.replay` appended, so that no two of them
    /// write one file.
    pub fn replay_state_file_of(&self, tag: &str) -> Option<PathBuf> {
        let key = self.key_file.as_deref()?;
        match &self.replay_state_file {
            Some(p) if *p != with_suffix(key, ".replay") => Some(p.clone()),
            _ => Some(with_suffix(key, &format!(".{tag}.replay"))),
        }
    }

    /// Loads the key, if one is configured.
    pub fn load_key(&self) -> Result<Option<SigningKey>, SigningError> {
        self.key_file.as_deref().map(SigningKey::load).transpose()
    }
}

/// Problems with a signing key file.
#[derive(Debug, thiserror::Error)]
pub enum SigningError {
    /// The key file could not be read.
    #[error("reading signing key {path}: {error}")]
    Read {
        /// The key file.
        path: String,
        /// The I/O error (shown in the message, so not chained as a source).
        error: std::io::Error,
    },
    /// The key file holds neither 32 raw bytes nor 64 hex digits.
    #[error("signing key {path}: expected 32 raw bytes or 64 hex digits, found {found}")]
    BadKey {
        /// The key file.
        path: String,
        /// What was found instead.
        found: String,
    },
    /// The replay-state file could not be read, parsed or written.
    #[error("signing replay state {path}: {reason}")]
    State {
        /// The state file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

/// A [`Verifier`]'s replay state: the newest time it knew and the last timestamp of every
/// stream `(link_id, system, component)`. As text: a line `newest T`, then one line
/// `stream LINK SYSTEM COMPONENT T` per stream (T in the signing clock's 10 us units).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ReplayState {
    newest: u64,
    streams: Vec<((u8, u32, u8), u64)>,
}

/// Largest replay-state file read (a stream line is under 40 bytes; 255 links x 256 systems x
/// 256 components would not fit, a real team does).
const MAX_STATE_BYTES: u64 = 4 << 20;

impl ReplayState {
    /// Streams recorded.
    pub fn len(&self) -> usize {
        self.streams.len()
    }
    /// Whether no stream is recorded.
    pub fn is_empty(&self) -> bool {
        self.streams.is_empty()
    }

    /// The text form (see the type's doc).
    pub fn to_text(&self) -> String {
        let mut out = format!("newest {}\n", self.newest);
        for ((link, system, component), ts) in &self.streams {
            out.push_str(&format!("stream {link} {system} {component} {ts}\n"));
        }
        out
    }

    /// Parses [`Self::to_text`]'s form; the error says which line is wrong.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut state = Self::default();
        for (k, line) in text.lines().enumerate() {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let bad = || {
                format!(
                    "line {}: {line:?} is not `newest T` or `stream L S C T`",
                    k + 1
                )
            };
            let number = |s: &str| s.parse::<u64>().map_err(|_| bad());
            match fields.as_slice() {
                [] => {}
                ["newest", t] => state.newest = number(t)? & TIMESTAMP_MASK,
                ["stream", link, system, component, t] => {
                    let link = u8::try_from(number(link)?).map_err(|_| bad())?;
                    let system = u32::try_from(number(system)?).map_err(|_| bad())?;
                    let component = u8::try_from(number(component)?).map_err(|_| bad())?;
                    state
                        .streams
                        .push(((link, system, component), number(t)? & TIMESTAMP_MASK));
                }
                _ => return Err(bad()),
            }
        }
        Ok(state)
    }

    /// The state saved at `path`: `None` when there is no file yet (a first start); an error
    /// naming the path when it is not a regular file, too large, or does not parse.
    pub fn load(path: &Path) -> Result<Option<Self>, SigningError> {
        let err = |reason: String| SigningError::State {
            path: path.display().to_string(),
            reason,
        };
        let meta = match std::fs::metadata(path) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(err(e.to_string())),
        };
        if !meta.is_file() {
            return Err(err("not a regular file".to_owned()));
        }
        if meta.len() > MAX_STATE_BYTES {
            return Err(err(format!(
                "{} bytes, more than {MAX_STATE_BYTES}",
                meta.len()
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        Self::parse(&text).map(Some).map_err(err)
    }

    /// Writes the state to `path` atomically (a temporary file beside it, then a rename).
    pub fn save(&self, path: &Path) -> Result<(), SigningError> {
        let err = |e: std::io::Error| SigningError::State {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        std::fs::write(&tmp, self.to_text()).map_err(err)?;
        std::fs::rename(&tmp, path).map_err(err)
    }
}

/// When a process saves its [`Verifier`]'s replay state: at most once per `interval` while
/// frames are accepted, never while a save is in flight, and at shutdown (`force`), only when
/// frames were accepted since the last save. Sans-IO: the caller passes the time and does the
/// writing (off its event loop), as the groundstation and the onboard do.
#[derive(Debug, Clone)]
pub struct ReplaySaveSchedule {
    interval: std::time::Duration,
    /// Accepted-frame count of the last state handed to a save.
    saved: u64,
    at: std::time::Instant,
}

impl ReplaySaveSchedule {
    /// A schedule saving at most once per `interval`, counted from `now`.
    pub fn new(interval: std::time::Duration, now: std::time::Instant) -> Self {
        Self {
            interval,
            saved: 0,
            at: now,
        }
    }

    /// Whether to save now, a verifier having accepted `accepted` frames in all (`busy`: the
    /// previous save still runs; `force`: shutdown, save whatever is new). A `true` counts as
    /// the save being started.
    pub fn due(&mut self, accepted: u64, now: std::time::Instant, busy: bool, force: bool) -> bool {
        if accepted == self.saved
            || (!force && (busy || now.duration_since(self.at) < self.interval))
        {
            return false;
        }
        self.saved = accepted;
        self.at = now;
        true
    }
}

/// A 32-byte MAVLink 2 secret key. `Debug` never prints it.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(<redacted>)")
    }
}

impl SigningKey {
    /// A key from its 32 bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// `SHA-256(passphrase)`, the convention of MAVProxy's `signing setup`.
    pub fn from_passphrase(passphrase: &str) -> Self {
        Self(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// Loads a key file: 32 raw bytes, or 64 hex digits with optional surrounding whitespace.
    pub fn load(path: &Path) -> Result<Self, SigningError> {
        let shown = path.display().to_string();
        let data = std::fs::read(path).map_err(|error| SigningError::Read {
            path: shown.clone(),
            error,
        })?;
        Self::parse(&data).ok_or_else(|| SigningError::BadKey {
            path: shown,
            found: format!("{} bytes", data.len()),
        })
    }

    fn parse(data: &[u8]) -> Option<Self> {
        if let Ok(raw) = <[u8; 32]>::try_from(data) {
            return Some(Self(raw));
        }
        let text = std::str::from_utf8(data).ok()?.trim();
        if text.len() != 64 || !text.is_ascii() {
            return None;
        }
        let mut key = [0u8; 32];
        for (slot, pair) in key.iter_mut().zip(text.as_bytes().chunks(2)) {
            let digits = std::str::from_utf8(pair).ok()?;
            *slot = u8::from_str_radix(digits, 16).ok()?;
        }
        Some(Self(key))
    }

    /// The key as 64 lowercase hex digits (for writing a key file).
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

/// A signing timestamp: 10 us units since 2015-01-01 00:00 UTC (48 bits on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SigningTimestamp(pub u64);

impl SigningTimestamp {
    /// The timestamp of a Unix time (zero before 2015).
    pub fn from_unix(since_epoch: Duration) -> Self {
        let since_2015 = since_epoch.saturating_sub(Duration::from_secs(SIGNING_EPOCH_UNIX_S));
        Self((since_2015.as_micros() / 10) as u64 & TIMESTAMP_MASK)
    }
}

/// Where signing timestamps come from. Production code uses [`SystemSigningClock`] (MAVLink
/// signing is defined on wall time); tests pass a fixed or stepped clock.
pub trait SigningClock: Send + Sync + std::fmt::Debug {
    /// The current time.
    fn now(&self) -> SigningTimestamp;
}

/// Wall-clock signing time.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemSigningClock;

impl SigningClock for SystemSigningClock {
    fn now(&self) -> SigningTimestamp {
        SigningTimestamp::from_unix(
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap_or_default(),
        )
    }
}

/// A clock that always reads the same time (for tests and replays).
#[derive(Debug, Clone, Copy)]
pub struct FixedSigningClock(pub SigningTimestamp);

impl SigningClock for FixedSigningClock {
    fn now(&self) -> SigningTimestamp {
        self.0
    }
}

/// Signs outgoing frames.
#[derive(Debug)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last: Option<u64>,
    clock: Box<dyn SigningClock>,
}

impl Signer {
    /// A signer for link `link_id` using `clock` for timestamps.
    pub fn new(key: SigningKey, link_id: u8, clock: Box<dyn SigningClock>) -> Self {
        Self {
            key,
            link_id,
            last: None,
            clock,
        }
    }

    /// Fills in link id, timestamp and signature of a frame serialized with the SIGNED flag.
    pub(crate) fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw) {
        let now = self.clock.now().0;
        let ts = match self.last {
            Some(last) => now.max(last + 1),
            None => now,
        } & TIMESTAMP_MASK;
        self.last = Some(ts);
        *raw.signature_link_id_mut() = self.link_id;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut sig = [0u8; SIGNATURE_VALUE_SIZE];
        raw.calculate_signature(self.key.bytes(), &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }
}

/// What the verifier concluded about one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with our key, fresh.
    Valid,
    /// No signature.
    Unsigned,
    /// A signature that does not match our key (forged, corrupted, or another key).
    Forged,
    /// Correct signature, but the timestamp is not newer than the stream's last, or a new stream
    /// starts more than a minute in the past.
    Replayed,
}

/// Checks signatures and replay state of incoming frames; one verifier serves every peer.
#[derive(Debug)]
pub struct Verifier {
    key: SigningKey,
    streams: HashMap<(u8, u32, u8), u64>,
    newest: u64,
    accepted: u64,
    clock: Box<dyn SigningClock>,
}

impl Verifier {
    /// A verifier for `key`, using `clock` as its idea of now.
    pub fn new(key: SigningKey, clock: Box<dyn SigningClock>) -> Self {
        Self {
            key,
            streams: HashMap::new(),
            newest: 0,
            accepted: 0,
            clock,
        }
    }

    /// The replay state now (to persist; [`Self::restore`] takes it back).
    pub fn replay_state(&self) -> ReplayState {
        let mut streams: Vec<((u8, u32, u8), u64)> =
            self.streams.iter().map(|(k, t)| (*k, *t)).collect();
        streams.sort_unstable();
        ReplayState {
            newest: self.newest,
            streams,
        }
    }

    /// Takes back a saved replay state: every stream's last timestamp (the later of the saved
    /// and any seen since) and the newest time, so frames older than the save stay refused.
    pub fn restore(&mut self, state: &ReplayState) {
        self.newest = self.newest.max(state.newest);
        for (stream, ts) in &state.streams {
            let last = self.streams.entry(*stream).or_insert(*ts);
            *last = (*last).max(*ts);
        }
    }

    /// Valid frames judged so far (their count changes the replay state; for saving only when
    /// something changed).
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Judges one MAVLink 2 frame; the replay state advances only for valid frames.
    pub(crate) fn check(&mut self, raw: &MAVLinkV2MessageRaw, signed: bool) -> Verdict {
        if !signed {
            return Verdict::Unsigned;
        }
        let mut expected = [0u8; SIGNATURE_VALUE_SIZE];
        raw.calculate_signature(self.key.bytes(), &mut expected);
        if expected != raw.signature_value() {
            return Verdict::Forged;
        }
        let ts = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        self.newest = self.newest.max(self.clock.now().0);
        let fresh = match self.streams.get(&stream) {
            Some(&last) => ts > last,
            None => ts + NEW_STREAM_WINDOW >= self.newest,
        };
        if !fresh {
            return Verdict::Replayed;
        }
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        self.accepted += 1;
        Verdict::Valid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn processes_sharing_a_key_keep_their_own_replay_state_unless_one_is_configured() {
        use settings::Validate;
        let raw = |state: &str| RawSigningConfig {
            key_file: "keys/team.key".into(),
            link_id: 0,
            replay_state_file: state.into(),
        };
        let default = raw("").validate().unwrap();
        assert_eq!(
            default.replay_state_file,
            Some(PathBuf::from("keys/team.key.replay"))
        );
        assert_eq!(
            default.replay_state_file_of("vehicle3"),
            Some(PathBuf::from("keys/team.key.vehicle3.replay"))
        );
        let chosen = raw("/var/lib/uav.replay").validate().unwrap();
        assert_eq!(
            chosen.replay_state_file_of("vehicle3"),
            Some(PathBuf::from("/var/lib/uav.replay"))
        );
        assert_eq!(
            SigningConfig::default().replay_state_file_of("vehicle3"),
            None
        );
    }

    #[test]
    fn replay_state_saves_are_spaced_skipped_while_busy_and_forced_at_shutdown() {
        let (t0, sec) = (std::time::Instant::now(), std::time::Duration::from_secs(1));
        let mut s = ReplaySaveSchedule::new(sec, t0);
        assert!(
            !s.due(0, t0 + 5 * sec, false, true),
            "nothing accepted: nothing to save"
        );
        assert!(!s.due(3, t0 + sec / 2, false, false), "within the interval");
        assert!(s.due(3, t0 + sec, false, false));
        assert!(!s.due(3, t0 + 3 * sec, false, false), "nothing new since");
        assert!(!s.due(4, t0 + 3 * sec, true, false), "a save in flight");
        assert!(
            s.due(4, t0 + 3 * sec + sec / 10, false, true),
            "shutdown saves at once"
        );
    }

    #[test]
    fn key_files_raw_and_hex() {
        let dir = std::env::temp_dir().join(format!("hmaac-key-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let key = SigningKey::from_passphrase("swarm");
        let hex_path = dir.join("key.hex");
        std::fs::write(&hex_path, format!("{}\n", key.to_hex())).unwrap();
        assert_eq!(SigningKey::load(&hex_path).unwrap(), key);
        let raw_path = dir.join("key.bin");
        std::fs::write(&raw_path, key.bytes()).unwrap();
        assert_eq!(SigningKey::load(&raw_path).unwrap(), key);
        let bad = dir.join("bad.key");
        std::fs::write(&bad, b"not a key").unwrap();
        let err = SigningKey::load(&bad).unwrap_err();
        assert!(err.to_string().contains("bad.key"), "{err}");
        std::fs::write(&bad, "zz".repeat(32)).unwrap();
        assert!(matches!(
            SigningKey::load(&bad),
            Err(SigningError::BadKey { .. })
        ));
        assert!(matches!(
            SigningKey::load(&dir.join("missing.key")),
            Err(SigningError::Read { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn debug_hides_the_key() {
        let key = SigningKey::from_bytes([7; 32]);
        assert!(!format!("{key:?}").contains('7'));
    }

    #[test]
    fn passphrase_matches_mavproxy_convention() {
        // sha256("") is well known.
        assert!(
            SigningKey::from_passphrase("")
                .to_hex()
                .starts_with("e3b0c44298fc1c149afbf4c8996fb924")
        );
    }

    #[test]
    fn timestamps_count_10us_since_2015() {
        let t = SigningTimestamp::from_unix(Duration::from_secs(SIGNING_EPOCH_UNIX_S + 1));
        assert_eq!(t.0, 100_000);
        assert_eq!(SigningTimestamp::from_unix(Duration::from_secs(5)).0, 0);
    }
}
