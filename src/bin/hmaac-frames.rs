//! `hmaac-frames`: encode sample HMAAC frames, decode frame files, make signing keys.
//!
//! Built for the interop tests (pymavlink on the other side) and handy for people: `decode` shows
//! what a capture of the CP link holds and why frames were rejected.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use msg::codec::{DecodeError, Decoder, Encoder};
use msg::signing::{Signer, SigningKey, SystemSigningClock, Verifier};

#[derive(Debug, Parser)]
#[command(
    name = "hmaac-frames",
    version,
    about = "Encode and decode HMAAC MAVLink frames"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Write COUNT random valid HMAAC messages as MAVLink 2 frames to OUT; print each message as a JSON line.
    Encode {
        /// Number of messages.
        #[arg(long, default_value_t = 70)]
        count: usize,
        /// Seed of the message generator.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Sign with the key in this file (32 raw bytes or 64 hex digits).
        #[arg(long)]
        key_file: Option<PathBuf>,
        /// Signing link id.
        #[arg(long, default_value_t = 0)]
        link_id: u8,
        /// Sender system id.
        #[arg(long, default_value_t = 1)]
        system: u8,
        /// Sender component id.
        #[arg(long, default_value_t = 191)]
        component: u8,
        /// Output file of concatenated frames.
        #[arg(long)]
        out: PathBuf,
    },
    /// Decode a file of concatenated frames; print one JSON line per frame or rejection, then the counters.
    Decode {
        /// Require signatures made with the key in this file.
        #[arg(long)]
        key_file: Option<PathBuf>,
        /// Accept MAVLink 1 frames.
        #[arg(long)]
        mavlink1: bool,
        /// The frame file.
        file: PathBuf,
    },
    /// Write a new random 32-byte signing key (64 hex digits) to OUT, readable by the owner only.
    Keygen {
        /// Where to write the key.
        #[arg(long)]
        out: PathBuf,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Encode {
            count,
            seed,
            key_file,
            link_id,
            system,
            component,
            out,
        } => encode(count, seed, key_file, link_id, system, component, &out),
        Command::Decode {
            key_file,
            mavlink1,
            file,
        } => decode(key_file, mavlink1, &file),
        Command::Keygen { out } => keygen(&out),
    }
}

fn load_key(path: &std::path::Path) -> Result<SigningKey> {
    SigningKey::load(path).with_context(|| format!("loading signing key {}", path.display()))
}

fn encode(
    count: usize,
    seed: u64,
    key_file: Option<PathBuf>,
    link_id: u8,
    system: u8,
    component: u8,
    out: &std::path::Path,
) -> Result<()> {
    let mut encoder = match key_file {
        Some(path) => Encoder::signed(
            system,
            component,
            Signer::new(load_key(&path)?, link_id, Box::new(SystemSigningClock)),
        ),
        None => Encoder::new(system, component),
    };
    let mut bytes = Vec::new();
    let stdout = std::io::stdout();
    let mut lines = stdout.lock();
    for message in hmaac::sample::messages(seed, count) {
        let wire = message
            .to_mav()
            .context("a sampled message failed validation")?;
        encoder.encode_into(&wire, &mut bytes);
        let view = hmaac::wire_json::message(&wire).context("sampled message is not HMAAC")?;
        writeln!(lines, "{view}")?;
    }
    std::fs::write(out, &bytes).with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

fn decode(key_file: Option<PathBuf>, mavlink1: bool, file: &std::path::Path) -> Result<()> {
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let mut decoder = Decoder::new().accept_mavlink1(mavlink1);
    if let Some(path) = key_file {
        decoder = decoder.with_verifier(Verifier::new(
            load_key(&path)?,
            Box::new(SystemSigningClock),
        ));
    }
    let stdout = std::io::stdout();
    let mut lines = stdout.lock();
    for item in decoder.decode_hmaac(&bytes) {
        let line = match item {
            Ok((frame, _typed)) => hmaac::wire_json::frame(&frame),
            Err(DecodeError::Frame(e)) => {
                serde_json::json!({ "rejected": "frame", "error": e.to_string() })
            }
            Err(DecodeError::Content(e)) => {
                serde_json::json!({ "rejected": "content", "error": e.to_string() })
            }
        };
        writeln!(lines, "{line}")?;
    }
    writeln!(
        lines,
        "{}",
        serde_json::json!({ "stats": hmaac::wire_json::stats(decoder.stats()) })
    )?;
    Ok(())
}

fn keygen(out: &std::path::Path) -> Result<()> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    if out.exists() {
        bail!("{} exists; refusing to overwrite a key", out.display());
    }
    let mut raw = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut raw))
        .context("reading /dev/urandom")?;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(out)
        .with_context(|| format!("creating {}", out.display()))?;
    writeln!(file, "{}", SigningKey::from_bytes(raw).to_hex())?;
    Ok(())
}
