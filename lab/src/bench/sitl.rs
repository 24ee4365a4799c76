//! The `sitl` bench: the real sitl runtime (`sitl::runtime::run`, the embedded default config)
//! with [`VEHICLES`] (200) vehicles at speed factor 1, in-process, bound to 127.0.0.1 at the
//! first port offset whose ports are free. Nobody connects: each vehicle streams its default
//! telemetry on both links to PX4's default remote ports and the radio sends its uplinks to the
//! CP address, as `sitl --vehicles 200 --speed 1` alone does.
//!
//! # Figures
//!
//! - `sitl_realtime_factor`: simulated time over wall time (1: real time), from the runtime's
//!   own [`sitl::pacing::PacingResults`] at exit, with `sitl_behind_events`, `sitl_behind_s`,
//!   `sitl_max_behind_ms`, and `sitl_load`, the simulation thread's working share of the wall
//!   time (its margin is `1 - load`).
//! - `sitl_cpu_percent` (`_min`, `_max`): every sitl thread's CPU time over a window, in
//!   percent of one core, the median over [`WINDOWS`] consecutive windows after a warm-up; the
//!   same per thread: `sitl_sim_cpu_percent` (physics, MAVLink, the radio), `sitl_send_cpu_percent`
//!   (the sender thread's syscalls), `sitl_net_cpu_percent` (the receive side).
//! - `sitl_outbound_dropped`, `sitl_send_failures`: datagrams the sender thread could not keep
//!   up with, and sends that failed.

use std::time::Duration;

use anyhow::{Context, Result, bail};

use super::threads::{named, thread_cpu};

/// Vehicles flown.
pub const VEHICLES: usize = 200;
/// Measured windows (the CPU figures are their median and spread).
pub const WINDOWS: usize = 3;
/// Port offsets tried in turn until one binds every port.
const OFFSETS: [u16; 6] = [21_000, 23_000, 25_000, 27_000, 29_000, 31_000];

/// What the bench measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// The runtime's summary at exit.
    pub summary: sitl::runtime::RunSummary,
    /// Per window: every sitl thread's CPU, percent of one core.
    pub cpu: Vec<f64>,
    /// Per window, per thread name (`sitl-sim`, `sitl-send`, `sitl-net`).
    pub per_thread: Vec<(String, Vec<f64>)>,
    /// The port offset used.
    pub port_offset: u16,
    /// Vehicles flown.
    pub vehicles: usize,
}

/// Runs sitl for a warm-up of a quarter of `seconds` and then [`WINDOWS`] windows of
/// `seconds / WINDOWS`.
pub fn measure(seconds: f64) -> Result<Measured> {
    let window = Duration::from_secs_f64((seconds / WINDOWS as f64).max(0.5));
    let warmup = Duration::from_secs_f64((seconds / 4.0).max(0.5));
    let mut last_err = None;
    for offset in OFFSETS {
        match measure_at(offset, warmup, window) {
            Ok(m) => return Ok(m),
            Err(Attempt::Busy(e)) => last_err = Some(e),
            Err(Attempt::Failed(e)) => return Err(e),
        }
    }
    Err(last_err.unwrap_or_else(|| anyhow::anyhow!("no port offset tried")))
        .context("every port offset tried was taken")
}

enum Attempt {
    /// A port was taken: try another offset.
    Busy(anyhow::Error),
    Failed(anyhow::Error),
}

fn measure_at(offset: u16, warmup: Duration, window: Duration) -> Result<Measured, Attempt> {
    let mut config = sitl::config::Config::embedded()
        .context("the embedded sitl config")
        .map_err(Attempt::Failed)?;
    config.vehicles = VEHICLES;
    config.speed_factor = 1.0;
    config.port_offset = offset;
    config.results = None;
    config
        .check_ports()
        .map_err(|e| Attempt::Failed(anyhow::anyhow!("{e}")))?;
    let total = warmup + window * WINDOWS as u32 + Duration::from_millis(200);
    let sim = std::thread::Builder::new()
        .name("sitl-sim".into())
        .spawn(move || sitl::runtime::run(&config, async move { tokio::time::sleep(total).await }))
        .context("spawning the simulation thread")
        .map_err(Attempt::Failed)?;
    std::thread::sleep(warmup);
    if sim.is_finished() {
        return match sim.join() {
            Ok(Err(e @ sitl::runtime::SitlError::Bind { .. })) => Err(Attempt::Busy(e.into())),
            Ok(Err(e)) => Err(Attempt::Failed(e.into())),
            Ok(Ok(_)) => Err(Attempt::Failed(anyhow::anyhow!(
                "sitl stopped during the warm-up"
            ))),
            Err(_) => Err(Attempt::Failed(anyhow::anyhow!("the sitl thread panicked"))),
        };
    }
    let threads = named("sitl-");
    let snapshot = || -> Vec<f64> {
        threads
            .iter()
            .map(|(tid, _)| thread_cpu(*tid).map_or(f64::NAN, |d| d.as_secs_f64()))
            .collect()
    };
    let mut before = snapshot();
    let mut windows: Vec<Vec<f64>> = Vec::with_capacity(WINDOWS);
    for _ in 0..WINDOWS {
        std::thread::sleep(window);
        let after = snapshot();
        windows.push(
            after
                .iter()
                .zip(&before)
                .map(|(a, b)| 100.0 * (a - b) / window.as_secs_f64())
                .collect(),
        );
        before = after;
    }
    let summary = match sim.join() {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => return Err(Attempt::Failed(e.into())),
        Err(_) => return Err(Attempt::Failed(anyhow::anyhow!("the sitl thread panicked"))),
    };
    let per_thread = threads
        .iter()
        .enumerate()
        .map(|(k, (_, name))| (name.clone(), windows.iter().map(|w| w[k]).collect()))
        .collect();
    let cpu = windows.iter().map(|w| w.iter().sum()).collect();
    Ok(Measured {
        summary,
        cpu,
        per_thread,
        port_offset: offset,
        vehicles: VEHICLES,
    })
}

/// Median, min and max of `v` (NaN when empty).
pub fn spread(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    (s[s.len() / 2], s[0], s[s.len() - 1])
}

/// Fails unless the runtime's threads were all seen (the figures would be partial).
pub fn check_threads(m: &Measured) -> Result<()> {
    for want in ["sitl-sim", "sitl-send", "sitl-net"] {
        if !m.per_thread.iter().any(|(n, _)| n == want) {
            bail!("thread {want} not found in /proc/self/task");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_median_min_max() {
        assert_eq!(spread(&[3.0, 1.0, 2.0]), (2.0, 1.0, 3.0));
        assert!(spread(&[]).0.is_nan());
    }
}
