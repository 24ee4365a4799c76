//! The sitl process: binds every vehicle's links, runs the simulation paced against the wall clock
//! at the speed factor, and moves datagrams between the sockets and the [`Sim`].
//!
//! Threads: a network thread runs a single-threaded tokio runtime with one receive task per
//! socket (registered for read readiness only); each datagram goes through a bounded channel
//! (full: dropped and counted) to the simulation thread, which owns the [`Sim`]. The simulation
//! advances in chunks of [`CHUNK_TICKS`] physics ticks between looks at the network, routes what
//! the chunk emitted to its socket and destination and hands the batch to a sender thread
//! (bounded; full: dropped and counted), which sends with non-blocking clones of the same
//! sockets, so the simulation never waits on the network. Then it sleeps until the wall clock
//! catches up with simulated time divided by the speed factor; a [`LagMonitor`] follows how far
//! it runs behind, warns when it falls behind and every few seconds while it stays behind, and
//! its counters go into the exit summary and every episode's results.

use std::future::Future;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

use tokio::io::Interest;
use tokio::io::unix::AsyncFd;

use crate::config::Config;
use crate::endpoint::links::LinkKind;
use crate::pacing::{LagMonitor, LagReport, PacingResults};
use crate::sim::{Emit, Sim};
use msg::link::Direction;

/// Physics ticks between looks at the network (2 ms at 1 kHz).
pub const CHUNK_TICKS: u32 = 2;
/// Datagrams waiting for the simulation before new ones are dropped.
const INBOUND_CAPACITY: usize = 65_536;
/// Largest datagram read (a MAVLink frame is at most 280 bytes; several may share one).
const MAX_DATAGRAM: usize = 65_536;

/// Why sitl could not run.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// A link's port could not be bound.
    #[error("binding {addr} for vehicle {vehicle} ({link} link): {error}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Vehicle index.
        vehicle: usize,
        /// `api` or `gcs`.
        link: &'static str,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The simulation could not be built.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// Setting up sockets or the network thread failed.
    #[error("network setup: {0}")]
    Io(#[from] std::io::Error),
    /// The links' signing key could not be loaded.
    #[error(transparent)]
    Signing(#[from] msg::signing::SigningError),
}

/// What a run did, for the log line at exit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Simulated time reached.
    pub simulated: Duration,
    /// Datagrams received.
    pub received: u64,
    /// Datagrams dropped because the simulation fell behind.
    pub inbound_dropped: u64,
    /// Datagrams that could not be sent (socket buffer full, unreachable, a downlink to an
    /// onboard not heard from yet).
    pub send_failures: u64,
    /// Datagrams dropped because the sender thread fell behind the simulation.
    pub outbound_dropped: u64,
    /// Vehicle-vehicle contacts.
    pub contacts: u64,
    /// MAVLink frames accepted on the vehicles' links (every vehicle, both links).
    pub frames: u64,
    /// Frames the vehicles' links rejected (bad CRC, truncated, unknown id, too long, ...).
    pub rejected: u64,
    /// How the simulation kept up with the wall clock.
    pub pacing: PacingResults,
}

/// Which socket a datagram came in on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    /// A vehicle's MAVLink link.
    Link(LinkKind),
    /// The radio's relay port, from the vehicle's onboard.
    RadioUav,
    /// The radio's CP-side socket, from the CP.
    RadioCp,
}

struct Inbound {
    vehicle: usize,
    source: Source,
    from: SocketAddr,
    bytes: Vec<u8>,
}

/// Sending clones of every socket (the originals receive in the network thread).
struct Senders {
    /// `[api, gcs]` per vehicle.
    links: Vec<[UdpSocket; 2]>,
    /// `[uav side, cp side]` per vehicle, when the radio is on.
    radio: Vec<[UdpSocket; 2]>,
    /// The CP's address.
    cp_address: SocketAddr,
}

struct Sockets {
    send: Senders,
    recv: Vec<(usize, Source, UdpSocket)>,
}

fn bind(addr: SocketAddr, vehicle: usize, link: &'static str) -> Result<UdpSocket, SitlError> {
    let socket = UdpSocket::bind(addr).map_err(|error| SitlError::Bind {
        addr,
        vehicle,
        link,
        error,
    })?;
    socket.set_nonblocking(true)?;
    Ok(socket)
}

fn bind_all(config: &Config, sim: &Sim) -> Result<Sockets, SitlError> {
    let n = sim.vehicles().len();
    let mut links = Vec::with_capacity(n);
    let mut radio = Vec::with_capacity(n);
    let mut recv = Vec::with_capacity(n * 4);
    let mut relays = Vec::with_capacity(n);
    for (index, vehicle) in sim.vehicles().iter().enumerate() {
        let mut pair = Vec::with_capacity(2);
        for kind in LinkKind::ALL {
            let (bind_port, remote_port) = kind.ports(vehicle.id, config.port_offset);
            let socket = bind(
                SocketAddr::new(config.bind_address, bind_port),
                index,
                kind.name(),
            )?;
            pair.push(socket.try_clone()?);
            recv.push((index, Source::Link(kind), socket));
            tracing::info!(
                vehicle = index,
                link = kind.name(),
                bind = bind_port,
                remote = remote_port,
                "link up"
            );
        }
        let [api, gcs]: [UdpSocket; 2] = pair
            .try_into()
            .map_err(|_| std::io::Error::other("two links per vehicle"))?;
        links.push([api, gcs]);
        if config.radio.enabled {
            // vehicle indices are below 200 and the offset below 40000: no overflow
            let relay_port = config.radio.relay_port + config.port_offset + index as u16;
            let uav_side = bind(
                SocketAddr::new(config.bind_address, relay_port),
                index,
                "radio",
            )?;
            relays.push((relay_port, uav_side));
        }
    }
    // The CP-side sockets take ephemeral ports, so only once every fixed port is bound: bound
    // in between, one could take a later vehicle's link port (seen: vehicle 2's CP side on
    // vehicle 3's API port).
    for (index, (relay_port, uav_side)) in relays.into_iter().enumerate() {
        let cp_side = bind(
            SocketAddr::new(config.bind_address, 0),
            index,
            "radio to CP",
        )?;
        let cp_side_port = cp_side.local_addr()?.port();
        radio.push([uav_side.try_clone()?, cp_side.try_clone()?]);
        recv.push((index, Source::RadioUav, uav_side));
        recv.push((index, Source::RadioCp, cp_side));
        tracing::info!(vehicle = index, relay = relay_port, cp_side = cp_side_port, cp = %config.radio.cp_address, "radio up");
    }
    let send = Senders {
        links,
        radio,
        cp_address: config.radio.cp_address,
    };
    Ok(Sockets { send, recv })
}

/// Registers `socket` with the current tokio reactor for read readiness only.
///
/// The simulation thread sends on clones of the receive sockets; with write interest as well
/// (as `tokio::net::UdpSocket` registers), every datagram sent, once its buffer is freed, wakes
/// this thread's epoll (at 200 vehicles about a third of a core spent waking for nothing).
#[allow(unsafe_code)]
fn read_only(socket: UdpSocket) -> std::io::Result<AsyncFd<UdpSocket>> {
    // SAFETY: `UdpSocket` owns its file descriptor: it stays open and the same for as long as
    // the `AsyncFd` owns the socket, and `as_raw_fd` always returns it.
    unsafe { AsyncFd::register_with_interest(socket, Interest::READABLE) }.map_err(Into::into)
}

/// The network thread: one receive task per socket feeding `tx`, until `stop` is set; when
/// `shutdown` completes first, it sets `stop`.
fn spawn_network(
    recv: Vec<(usize, Source, UdpSocket)>,
    tx: SyncSender<Inbound>,
    stop: Arc<AtomicBool>,
    dropped: Arc<AtomicU64>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, SitlError> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()?;
    let handle = std::thread::Builder::new()
        .name("sitl-net".into())
        .spawn(move || {
            runtime.block_on(async move {
                for (vehicle, source, socket) in recv {
                    // Read interest only: the simulation thread sends on clones of these
                    // sockets, and a socket registered for write readiness (as
                    // `tokio::net::UdpSocket` is) wakes this thread on every datagram sent.
                    let socket = match read_only(socket) {
                        Ok(socket) => socket,
                        Err(error) => {
                            tracing::error!(vehicle, ?source, %error, "socket cannot join the runtime");
                            continue;
                        }
                    };
                    let (tx, dropped) = (tx.clone(), dropped.clone());
                    tokio::spawn(async move {
                        let mut buf = vec![0u8; MAX_DATAGRAM];
                        loop {
                            let Ok(mut ready) = socket.readable().await else {
                                return;
                            };
                            let (n, from) = match ready.try_io(|s| s.get_ref().recv_from(&mut buf)) {
                                Ok(Ok(got)) => got,
                                // ICMP errors surface here on some systems; the socket stays usable
                                Ok(Err(_)) => continue,
                                // not readable after all: readiness cleared, wait again
                                Err(_would_block) => continue,
                            };
                            let packet = Inbound {
                                vehicle,
                                source,
                                from,
                                bytes: buf[..n].to_vec(),
                            };
                            match tx.try_send(packet) {
                                Ok(()) => {}
                                Err(TrySendError::Full(_)) => {
                                    dropped.fetch_add(1, Ordering::Relaxed);
                                }
                                Err(TrySendError::Disconnected(_)) => return,
                            }
                        }
                    });
                }
                let stopped = async {
                    while !stop.load(Ordering::Relaxed) {
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                };
                tokio::select! {
                    () = shutdown => {
                        tracing::info!("stopping");
                        stop.store(true, Ordering::Relaxed);
                    }
                    () = stopped => {}
                }
            });
        })?;
    Ok(handle)
}

/// Runs the vehicles of `config` until `shutdown` completes (it is polled on the network
/// thread's async runtime, so a signal future such as `tokio::signal::ctrl_c()` works).
pub fn run(
    config: &Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<RunSummary, SitlError> {
    let stop = Arc::new(AtomicBool::new(false));
    let mut sim = Sim::new(config)?;
    if let Some(key) = config.signing.load_key()? {
        sim.sign_links(&key, config.signing.link_id);
        tracing::info!(
            link_id = config.signing.link_id,
            "every vehicle's links are signed"
        );
    }
    let sockets = bind_all(config, &sim)?;
    let (tx, rx) = sync_channel(INBOUND_CAPACITY);
    let dropped = Arc::new(AtomicU64::new(0));
    let net = spawn_network(sockets.recv, tx, stop.clone(), dropped.clone(), shutdown)?;
    tracing::info!(
        vehicles = config.vehicles,
        speed = config.speed_factor,
        "sitl running"
    );
    let summary = simulate(
        &mut sim,
        config.speed_factor,
        config.results.as_deref(),
        sockets.send,
        &rx,
        &stop,
        &dropped,
    );
    stop.store(true, Ordering::Relaxed);
    if net.join().is_err() {
        tracing::error!("network thread panicked");
    }
    summary
}

/// Batches of datagrams waiting for the sender thread (one batch per chunk: 500 chunks are one
/// simulated second) before a batch is dropped and counted. Deep enough that the sender being
/// descheduled for a while on a loaded machine loses nothing; only a sender slower than the
/// simulation for a whole second drops.
const OUTBOUND_BATCHES: usize = 500;

/// Which socket a datagram leaves from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outlet {
    /// A vehicle's link (`[api, gcs]` index).
    Link(usize, usize),
    /// The radio's UAV side of a vehicle (down to its onboard).
    RadioUav(usize),
    /// The radio's CP side of a vehicle (up to the CP).
    RadioCp(usize),
}

/// One datagram routed to its socket and destination.
struct Outbound {
    from: Outlet,
    to: SocketAddr,
    bytes: Vec<u8>,
}

/// Where `emit` goes; `None` for a downlink to an onboard not heard from yet.
fn route(emit: Emit, onboard_addr: &[Option<SocketAddr>], cp: SocketAddr) -> Option<Outbound> {
    match emit {
        Emit::Link { vehicle, datagram } => {
            let index = match datagram.link {
                LinkKind::Api => 0,
                LinkKind::Gcs => 1,
            };
            Some(Outbound {
                from: Outlet::Link(vehicle, index),
                to: datagram.to,
                bytes: datagram.bytes,
            })
        }
        Emit::Radio(r) => match r.direction {
            Direction::Up => Some(Outbound {
                from: Outlet::RadioCp(r.vehicle),
                to: cp,
                bytes: r.bytes,
            }),
            Direction::Down => onboard_addr
                .get(r.vehicle)
                .copied()
                .flatten()
                .map(|to| Outbound {
                    from: Outlet::RadioUav(r.vehicle),
                    to,
                    bytes: r.bytes,
                }),
        },
    }
}

/// The sender thread: sends every batch from `rx` in order, counting the datagrams that could
/// not go, and hands the emptied batches back through `recycle`; ends when the simulation
/// drops its end of `rx`. At 200 vehicles the sends (about 90 000 datagrams a second) are most
/// of sitl's work, so they get their own core.
fn spawn_sender(
    send: Senders,
    rx: Receiver<Vec<Outbound>>,
    recycle: SyncSender<Vec<Outbound>>,
    failures: Arc<AtomicU64>,
) -> Result<std::thread::JoinHandle<()>, SitlError> {
    let handle = std::thread::Builder::new()
        .name("sitl-send".into())
        .spawn(move || {
            while let Ok(mut batch) = rx.recv() {
                let mut failed = 0;
                for out in batch.drain(..) {
                    let socket = match out.from {
                        Outlet::Link(vehicle, index) => &send.links[vehicle][index],
                        Outlet::RadioUav(vehicle) => &send.radio[vehicle][0],
                        Outlet::RadioCp(vehicle) => &send.radio[vehicle][1],
                    };
                    if socket.send_to(&out.bytes, out.to).is_err() {
                        failed += 1;
                    }
                }
                if failed > 0 {
                    failures.fetch_add(failed, Ordering::Relaxed);
                }
                // the simulation may have stopped taking them back: then the batch just goes
                let _ = recycle.try_send(batch);
            }
        })?;
    Ok(handle)
}

#[allow(clippy::too_many_arguments)]
fn simulate(
    sim: &mut Sim,
    speed: f64,
    results: Option<&std::path::Path>,
    send: Senders,
    rx: &Receiver<Inbound>,
    stop: &AtomicBool,
    dropped: &AtomicU64,
) -> Result<RunSummary, SitlError> {
    let start = Instant::now();
    let cp_address = send.cp_address;
    let n_radio = send.radio.len();
    let failures = Arc::new(AtomicU64::new(0));
    let (batch_tx, batch_rx) = sync_channel::<Vec<Outbound>>(OUTBOUND_BATCHES);
    let (recycle_tx, recycle_rx) = sync_channel::<Vec<Outbound>>(OUTBOUND_BATCHES + 1);
    let sender = spawn_sender(send, batch_rx, recycle_tx, failures.clone())?;
    let mut out: Vec<Emit> = Vec::new();
    let mut received = 0u64;
    let mut unrouted = 0u64;
    let mut outbound_dropped = 0u64;
    let mut lag = LagMonitor::new();
    // where each vehicle's onboard talks to the radio from: its downlink goes back there
    let mut onboard_addr: Vec<Option<SocketAddr>> = vec![None; n_radio];
    while !stop.load(Ordering::Relaxed) {
        let work = Instant::now();
        while let Ok(packet) = rx.try_recv() {
            received += 1;
            match packet.source {
                Source::Link(kind) => {
                    sim.receive(packet.vehicle, kind, packet.from, &packet.bytes, &mut out)
                }
                Source::RadioUav => {
                    // noise relays like anything else, but only a sender of real frames is the
                    // onboard the downlink goes back to
                    if let Some(slot) = onboard_addr.get_mut(packet.vehicle)
                        && carries_a_frame(&packet.bytes)
                    {
                        *slot = Some(packet.from);
                    }
                    sim.radio_in(packet.vehicle, Direction::Up, packet.bytes);
                }
                Source::RadioCp => sim.radio_in(packet.vehicle, Direction::Down, packet.bytes),
            }
        }
        for _ in 0..CHUNK_TICKS {
            sim.step(&mut out);
        }
        if !out.is_empty() {
            let mut batch = recycle_rx.try_recv().unwrap_or_default();
            for emit in out.drain(..) {
                match route(emit, &onboard_addr, cp_address) {
                    Some(o) => batch.push(o),
                    None => unrouted += 1,
                }
            }
            let size = batch.len() as u64;
            match batch_tx.try_send(batch) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => outbound_dropped += size,
                Err(TrySendError::Disconnected(_)) => {
                    tracing::error!("the sender thread ended");
                    break;
                }
            }
        }
        if let (Some(path), Some(mut episode)) = (results, sim.take_results()) {
            episode.pacing = Some(lag.results(sim.now(), speed));
            match crate::results::write_atomic(path, &episode) {
                Ok(()) => tracing::info!(
                    file = %path.display(),
                    episode = episode.episode,
                    explored = episode.explored_cells,
                    victims = episode.victims_found,
                    collisions_uav = episode.collisions_uav,
                    collisions_obstacle = episode.collisions_obstacle,
                    "episode results written"
                ),
                Err(err) => {
                    tracing::error!(file = %path.display(), %err, "episode results not written")
                }
            }
        }
        let due = start + sim.now().div_f64(speed);
        let wall = Instant::now();
        let report = lag.observe(
            wall - start,
            wall.saturating_duration_since(due),
            wall - work,
        );
        log_lag(report, sim.now());
        if due > wall {
            std::thread::sleep(due - wall);
        }
    }
    drop(batch_tx);
    if sender.join().is_err() {
        tracing::error!("sender thread panicked");
    }
    let pacing = lag.results(sim.now(), speed);
    Ok(RunSummary {
        simulated: sim.now(),
        received,
        inbound_dropped: dropped.load(Ordering::Relaxed),
        send_failures: failures.load(Ordering::Relaxed) + unrouted,
        outbound_dropped,
        contacts: sim.contacts(),
        frames: sim.endpoints().iter().map(|e| e.stats().frames).sum(),
        rejected: sim.endpoints().iter().map(|e| e.stats().rejected).sum(),
        pacing,
    })
}

/// Logs what the lag monitor reported, with the simulated time.
fn log_lag(report: Option<LagReport>, simulated: Duration) {
    let sim_s = simulated.as_secs_f64();
    match report {
        None => {}
        Some(LagReport::FellBehind { lag, events }) => tracing::warn!(
            sim_s,
            behind_ms = lag.as_millis() as u64,
            events,
            "simulation behind the wall clock (speed factor too high for this machine, or it is loaded)"
        ),
        Some(LagReport::StillBehind {
            lag,
            for_,
            events,
            total,
        }) => tracing::warn!(
            sim_s,
            behind_ms = lag.as_millis() as u64,
            for_s = for_.as_secs_f64(),
            events,
            total_behind_s = total.as_secs_f64(),
            "simulation still behind the wall clock"
        ),
        Some(LagReport::CaughtUp { after }) => tracing::info!(
            sim_s,
            after_s = after.as_secs_f64(),
            "simulation caught up with the wall clock"
        ),
    }
}

/// Whether `bytes` hold at least one MAVLink frame whose checksum holds (signatures unchecked:
/// the radio has no key).
fn carries_a_frame(bytes: &[u8]) -> bool {
    msg::codec::Decoder::new()
        .decode(bytes)
        .any(|f| matches!(f, Ok(_) | Err(msg::codec::FrameError::Parse { .. })))
}
