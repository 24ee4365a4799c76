//! The two MAVLink links of a vehicle, with PX4 SITL's ports, and who each link talks to.
//!
//! Ports of vehicle `i` (0-based) with `--port-offset K`, as `px4-rc.mavlink` sets them up:
//!
//! | link | binds | sends to until it hears someone |
//! |---|---|---|
//! | API / offboard | `14580 + i + K` | `14540 + i + K` (`14549 + K` for `i > 9`) |
//! | GCS | `18570 + i + K` | `14550 + K` |
//!
//! PX4 latches the first sender on a link forever; here a link answers every peer it has heard
//! within [`PEER_TIMEOUT_WALL`] of wall time (at most [`MAX_PEERS`]), like pymavlink's and
//! MAVSDK's `udpin`, so a restarted client is served again. A sender counts as heard once one of
//! its frames passed the checksum, so noise neither displaces a client nor silences the default
//! remote; while the table is full of peers heard within the timeout a new sender is not served
//! (a stranger rotating addresses cannot push out a client that keeps talking), and a peer that
//! falls silent is forgotten. While nobody is served, streams go to the default remote,
//! which is how MAVSDK and QGroundControl, which only listen, discover the vehicle (and get it
//! back after a stranger's one datagram).

use std::net::{Ipv4Addr, SocketAddr};
use std::time::Duration;

use msg::ids::VehicleId;

/// Most peers one link serves at once.
pub const MAX_PEERS: usize = 4;

/// A peer not heard for this long (wall time; the simulated span is this times the speed
/// factor) is forgotten.
pub const PEER_TIMEOUT_WALL: Duration = Duration::from_secs(10);

/// Which link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkKind {
    /// PX4's onboard/API link (MAVSDK, MAVROS, our `onboard`).
    Api,
    /// PX4's GCS link (QGroundControl).
    Gcs,
}

impl LinkKind {
    /// Both links.
    pub const ALL: [Self; 2] = [Self::Api, Self::Gcs];

    /// `(bind port, default remote port)` of vehicle `vehicle` with offset `offset`.
    pub fn ports(self, vehicle: VehicleId, offset: u16) -> (u16, u16) {
        let i = vehicle.index() as u16; // below 200
        match self {
            Self::Api => (14580 + i + offset, 14540 + i.min(9) + offset),
            Self::Gcs => (18570 + i + offset, 14550 + offset),
        }
    }

    /// Short name for logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Api => "api",
            Self::Gcs => "gcs",
        }
    }
}

/// The addresses a link sends to.
#[derive(Debug, Clone)]
pub struct Peers {
    default_remote: SocketAddr,
    heard: Vec<(SocketAddr, Duration)>,
    /// Simulated time after which a silent peer is forgotten.
    timeout: Duration,
}

impl Peers {
    /// Peers of a link whose default remote is `127.0.0.1:remote_port`, forgotten after
    /// `timeout` of simulated silence.
    pub fn new(remote_port: u16, timeout: Duration) -> Self {
        Self {
            default_remote: SocketAddr::from((Ipv4Addr::LOCALHOST, remote_port)),
            heard: Vec::new(),
            timeout,
        }
    }

    /// A datagram arrived from `addr` at `now` (simulated time); `false` when it is not served
    /// because [`MAX_PEERS`] peers heard within the timeout fill the table.
    pub fn heard(&mut self, addr: SocketAddr, now: Duration) -> bool {
        self.expire(now);
        if let Some(entry) = self.heard.iter_mut().find(|(a, _)| *a == addr) {
            entry.1 = now;
            return true;
        }
        if self.heard.len() == MAX_PEERS {
            return false;
        }
        self.heard.push((addr, now));
        true
    }

    /// Forgets the peers silent for longer than the timeout at `now`.
    pub fn expire(&mut self, now: Duration) {
        let timeout = self.timeout;
        self.heard
            .retain(|(_, t)| now.saturating_sub(*t) <= timeout);
    }

    /// Where telemetry goes: every peer heard, or the default remote while none has been.
    pub fn targets(&self) -> impl Iterator<Item = SocketAddr> + '_ {
        let fallback = self.heard.is_empty().then_some(self.default_remote);
        self.heard.iter().map(|(a, _)| *a).chain(fallback)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_sitl_ports() {
        let v = |i| VehicleId::new(i).unwrap();
        assert_eq!(LinkKind::Api.ports(v(0), 0), (14580, 14540));
        assert_eq!(LinkKind::Api.ports(v(9), 0), (14589, 14549));
        assert_eq!(LinkKind::Api.ports(v(12), 0), (14592, 14549));
        assert_eq!(LinkKind::Gcs.ports(v(3), 0), (18573, 14550));
        assert_eq!(LinkKind::Gcs.ports(v(3), 100), (18673, 14650));
    }

    #[test]
    fn default_remote_until_someone_is_heard_then_every_peer() {
        let mut peers = Peers::new(14540, Duration::from_secs(1000));
        assert_eq!(
            peers.targets().collect::<Vec<_>>(),
            vec!["127.0.0.1:14540".parse().unwrap()]
        );
        let a: SocketAddr = "127.0.0.1:50000".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:50001".parse().unwrap();
        peers.heard(a, Duration::from_secs(1));
        peers.heard(b, Duration::from_secs(2));
        peers.heard(a, Duration::from_secs(3));
        assert_eq!(peers.targets().collect::<Vec<_>>(), vec![a, b]);
        // a stranger rotating addresses fills the table but pushes nobody out
        let stranger = |port: u16| SocketAddr::from(([127, 0, 0, 1], port));
        let served: Vec<bool> = (60000..60006)
            .map(|port| peers.heard(stranger(port), Duration::from_secs(4)))
            .collect();
        assert_eq!(served, [true, true, false, false, false, false]);
        let now: Vec<_> = peers.targets().collect();
        assert_eq!(now.len(), MAX_PEERS);
        assert!(now.contains(&a) && now.contains(&b), "{now:?}");
    }

    #[test]
    fn a_silent_peer_is_forgotten_and_the_default_remote_served_again() {
        let timeout = Duration::from_secs(10);
        let mut peers = Peers::new(14550, timeout);
        let client: SocketAddr = "127.0.0.1:50000".parse().unwrap();
        let stranger: SocketAddr = "10.0.0.9:4000".parse().unwrap();
        // one datagram from a stranger takes the link from the listener on 14550 ...
        assert!(peers.heard(stranger, Duration::from_secs(1)));
        assert_eq!(peers.targets().collect::<Vec<_>>(), [stranger]);
        // ... until it has been silent for the timeout
        peers.expire(Duration::from_secs(11));
        assert_eq!(peers.targets().count(), 1);
        peers.expire(Duration::from_secs(12));
        assert_eq!(
            peers.targets().collect::<Vec<_>>(),
            ["127.0.0.1:14550".parse::<SocketAddr>().unwrap()]
        );
        // a client that keeps talking stays, and expired entries make room
        for s in 20..=40 {
            assert!(peers.heard(client, Duration::from_secs(s)));
        }
        for port in 1..=3 {
            assert!(peers.heard(
                SocketAddr::from(([10, 0, 0, 1], port)),
                Duration::from_secs(40)
            ));
        }
        assert!(
            !peers.heard(stranger, Duration::from_secs(45)),
            "full of live peers"
        );
        assert!(
            peers.heard(stranger, Duration::from_secs(51)),
            "the three went silent"
        );
        assert!(peers.targets().any(|p| p == stranger));
        assert!(
            !peers.targets().any(|p| p == client),
            "the client went silent at 40"
        );
    }
}
