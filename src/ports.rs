//! Free-port probes for tests that start real processes on 127.0.0.1.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicU64, Ordering};

static CALLS: AtomicU64 = AtomicU64::new(0);

/// An offset under which every port of `base_ports` (+ offset) is free right now: probed by
/// binding, then released. Parallel tests in one process start their searches apart.
pub fn free_offset(base_ports: &[u16]) -> Option<u16> {
    let call = CALLS.fetch_add(1, Ordering::Relaxed);
    let seed = u64::from(std::process::id()) * 48_271 + call * 1_000_003;
    (0..500u64)
        .map(|attempt| 1000 + ((seed + attempt * 173) % 3900) as u16 * 10)
        .find(|offset| {
            base_ports
                .iter()
                .all(|&p| UdpSocket::bind(("0.0.0.0", p + offset)).is_ok())
        })
}

/// The workspace's build directory for `profile` (`debug`), honouring `CARGO_TARGET_DIR`.
pub fn target_dir(profile: &str) -> std::path::PathBuf {
    let base = std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target"));
    base.join(profile)
}
