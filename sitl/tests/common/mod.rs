//! Shared by the process tests: free PX4 SITL port offsets and a child guard.

use std::net::UdpSocket;
use std::process::Child;

/// Tests of one binary run in parallel threads: each call starts its search elsewhere.
static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// An offset under which `base_ports` (+ offset) are all free now (probed, then released).
pub fn free_offset(base_ports: &[u16]) -> u16 {
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let seed = u64::from(std::process::id()) * 7919 + call * 1_000_003;
    for attempt in 0..500u64 {
        let offset = 1000 + ((seed + attempt * 131) % 3900) as u16 * 10;
        if base_ports
            .iter()
            .all(|&p| UdpSocket::bind(("0.0.0.0", p + offset)).is_ok())
        {
            return offset;
        }
    }
    panic!("no free port offset");
}

/// Kills the child when the test ends, whatever happened.
pub struct Sitl(pub Child);

impl Drop for Sitl {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
