//! `.tlog` recording: the format of MAVProxy and QGroundControl telemetry logs, which pymavlink's
//! `mavutil.mavlink_connection("x.tlog")` and `mavlogdump.py` read. Each record is a big-endian
//! `u64` of microseconds since the Unix epoch followed by one raw MAVLink frame.
//!
//! The writer is buffered and takes the timestamp from the caller (the process's clock), so a
//! recording is reproducible in tests.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
#[error("tlog {path}: {error}")]
pub struct TlogError {
    /// The log file.
    pub path: String,
    /// The I/O error.
    pub error: std::io::Error,
}

/// A `.tlog` being written.
#[derive(Debug)]
pub struct TlogWriter {
    path: PathBuf,
    out: BufWriter<File>,
    records: u64,
}

impl TlogWriter {
    /// Creates (or truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, TlogError> {
        let file = File::create(path).map_err(|error| TlogError {
            path: path.display().to_string(),
            error,
        })?;
        Ok(Self {
            path: path.to_owned(),
            out: BufWriter::new(file),
            records: 0,
        })
    }

    /// Appends one frame seen at `unix_us` (microseconds since 1970-01-01 UTC).
    pub fn record(&mut self, unix_us: u64, frame: &[u8]) -> Result<(), TlogError> {
        self.out
            .write_all(&unix_us.to_be_bytes())
            .and_then(|()| self.out.write_all(frame))
            .map_err(|error| self.error(error))?;
        self.records += 1;
        Ok(())
    }

    /// Records written.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Flushes to the file.
    pub fn flush(&mut self) -> Result<(), TlogError> {
        self.out.flush().map_err(|error| self.error(error))
    }

    fn error(&self, error: std::io::Error) -> TlogError {
        TlogError {
            path: self.path.display().to_string(),
            error,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::MavMessage;
    use msg::codec::{Decoder, Encoder};
    use msg::dialect::hmaac::HEARTBEAT_DATA;

    #[test]
    fn records_are_timestamp_then_frame() {
        let path = std::env::temp_dir().join(format!("hmaac-tlog-{}.tlog", std::process::id()));
        let mut log = TlogWriter::create(&path).unwrap();
        let mut enc = Encoder::new(1, 191);
        let frames: Vec<Vec<u8>> = (0..3)
            .map(|_| enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())))
            .collect();
        for (i, f) in frames.iter().enumerate() {
            log.record(1_700_000_000_000_000 + i as u64 * 1000, f)
                .unwrap();
        }
        log.flush().unwrap();
        assert_eq!(log.records(), 3);
        let bytes = std::fs::read(&path).unwrap();
        let mut at = 0;
        let mut decoder = Decoder::new();
        for (i, f) in frames.iter().enumerate() {
            let ts = u64::from_be_bytes(bytes[at..at + 8].try_into().unwrap());
            assert_eq!(ts, 1_700_000_000_000_000 + i as u64 * 1000);
            at += 8;
            assert_eq!(&bytes[at..at + f.len()], f.as_slice());
            assert!(decoder.decode(&bytes[at..at + f.len()]).all(|r| r.is_ok()));
            at += f.len();
        }
        assert_eq!(at, bytes.len());
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn unwritable_path_is_an_error_naming_it() {
        let err = TlogWriter::create(Path::new("/nonexistent-dir/x.tlog")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent-dir/x.tlog"));
    }
}
