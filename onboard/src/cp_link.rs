//! The UAV side of the link to the Coordination Point: uploads observations (and, for HMAAC
//! learning, coordination gradients), and keeps the newest coordination action it received
//! (the step protocol's [`Newest`]), which the UAV acts on whenever the CP is silent. MAVLink 2 over UDP, signed when a key is
//! configured; unsigned, forged and replayed frames are rejected and counted by the decoder.
//!
//! In simulation the CP address is the sitl radio's relay port for this vehicle, which loses,
//! delays and duplicates datagrams per the link model; nothing here changes.
//!
//! With a key and a replay-state file (`[signing] replay_state_file`, by default the key file's
//! path with `.vehicle{I}.replay`) the verifier's replay state is restored at connect and saved
//! off the event loop (a blocking-pool task) at most once a second while frames are accepted
//! ([`msg::signing::ReplaySaveSchedule`]) and at [`CpLink::close`]: frames captured before a
//! restart are replays after it, as the MAVLink 2 signing spec asks.

use std::net::SocketAddr;

use crate::replay_file::ReplayFile;
use msg::HmaacMessage;
use msg::codec::{DecodeError, Decoder, Encoder, RxStats};
use msg::ground_to_onboard::CoordinationAction;
use msg::ids::{ONBOARD_COMPONENT_ID, VehicleId};
use msg::signing::{Signer, SigningKey, SystemSigningClock, Verifier};
use msg::team_map::TeamMapBlock;
use policy::step_protocol::Newest;
use task::{ExploredMap, GridSpec};
use tokio::net::UdpSocket;

/// Why the CP link failed.
#[derive(Debug, thiserror::Error)]
pub enum CpLinkError {
    /// Socket trouble.
    #[error("CP link to {cp}: {error}")]
    Io {
        /// The CP's address.
        cp: SocketAddr,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A message we built did not pass the dialect's checks (a bug upstream, reported).
    #[error("CP link: {0}")]
    Invalid(#[from] msg::MsgError),
    /// The saved replay state could not be read.
    #[error("CP link: {0}")]
    ReplayState(#[from] msg::signing::SigningError),
}

/// Counters of the CP link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CpLinkStats {
    /// Datagrams sent.
    pub sent: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Datagrams the socket refused to send (counted as lost; see [`CpLink::send`]).
    pub send_failures: u64,
    /// Coordination actions accepted.
    pub coordination_received: u64,
    /// Coordination actions for another vehicle, older than the one held or a copy of it.
    pub coordination_ignored: u64,
    /// HMAAC messages whose content failed validation.
    pub invalid: u64,
    /// Team-map blocks merged (`share_team_map`).
    pub team_map_blocks: u64,
    /// Team-map blocks for another vehicle or an older episode.
    pub team_map_ignored: u64,
}

/// The link; see the module doc.
#[derive(Debug)]
pub struct CpLink {
    cp: SocketAddr,
    vehicle: VehicleId,
    socket: UdpSocket,
    encoder: Encoder,
    decoder: Decoder,
    held: Newest<CoordinationAction>,
    /// The team map of the newest episode a block arrived for: the union of its blocks.
    team_map: Option<(u32, ExploredMap, GridSpec)>,
    stats: CpLinkStats,
    buf: Vec<u8>,
    replay: Option<ReplayFile>,
}

impl CpLink {
    /// Opens the link of `vehicle` to the CP at `cp`; with a key, every frame is signed and every
    /// incoming frame must be, and the replay state lives in `replay_state_file` if given (see
    /// the module docs; an unreadable file is an error, a missing one a fresh start).
    pub async fn connect(
        cp: SocketAddr,
        vehicle: VehicleId,
        key: Option<SigningKey>,
        link_id: u8,
        replay_state_file: Option<std::path::PathBuf>,
    ) -> Result<Self, CpLinkError> {
        let local: SocketAddr = if cp.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        let socket = UdpSocket::bind(local)
            .await
            .map_err(|error| CpLinkError::Io { cp, error })?;
        let system = vehicle.system_id();
        let mut replay = None;
        let (encoder, decoder) = match key {
            Some(key) => {
                let mut verifier = Verifier::new(key.clone(), Box::new(SystemSigningClock));
                if let Some(path) = replay_state_file {
                    replay = Some(ReplayFile::open(path, &mut verifier, "cp")?);
                }
                (
                    Encoder::signed(
                        system,
                        ONBOARD_COMPONENT_ID,
                        Signer::new(key, link_id, Box::new(SystemSigningClock)),
                    ),
                    Decoder::new().with_verifier(verifier),
                )
            }
            None => (Encoder::new(system, ONBOARD_COMPONENT_ID), Decoder::new()),
        };
        Ok(Self {
            cp,
            vehicle,
            socket,
            encoder,
            decoder,
            held: Newest::new(),
            team_map: None,
            stats: CpLinkStats::default(),
            buf: vec![0; 2048],
            replay,
        })
    }

    /// Hands the replay state to a save when one is due ([`ReplayFile::save`]).
    async fn save_replay(&mut self, force: bool) {
        if let (Some(file), Some(verifier)) = (self.replay.as_mut(), self.decoder.verifier()) {
            file.save(verifier, force).await;
        }
    }

    /// Saves the replay state (if any frames were accepted since the last save) and waits for
    /// it: call before the process exits.
    pub async fn close(&mut self) {
        if let (Some(file), Some(verifier)) = (self.replay.as_mut(), self.decoder.verifier()) {
            file.close(verifier).await;
        }
    }

    /// Sends one HMAAC message to the CP.
    pub async fn send(&mut self, message: &HmaacMessage) -> Result<(), CpLinkError> {
        let bytes = self.encoder.encode_hmaac(message)?;
        // Over a radio a datagram the socket refuses (a firewall's EPERM, ENOBUFS, the network
        // unreachable while the link is down) is one more lost datagram: counted, logged the
        // first time and at every power of two, never the end of the onboard.
        if let Err(error) = self.socket.send_to(&bytes, self.cp).await {
            self.stats.send_failures += 1;
            if self.stats.send_failures.is_power_of_two() {
                tracing::warn!(cp = %self.cp, %error, failures = self.stats.send_failures, "datagram to the CP not sent (counted as lost)");
            }
            return Ok(());
        }
        self.stats.sent += 1;
        self.stats.bytes_sent += bytes.len() as u64;
        Ok(())
    }

    /// Waits for the next datagram from the CP and keeps any newer coordination action in it;
    /// returns the other valid HMAAC messages (peer actions for MAAC).
    pub async fn recv(&mut self) -> Result<Vec<HmaacMessage>, CpLinkError> {
        let (n, _from) = self
            .socket
            .recv_from(&mut self.buf)
            .await
            .map_err(|error| CpLinkError::Io { cp: self.cp, error })?;
        let mut others = Vec::new();
        for item in self.decoder.decode_hmaac(&self.buf[..n]) {
            match item {
                Ok((_, HmaacMessage::Coordination(action))) => self.offer(action),
                Ok((_, HmaacMessage::TeamMap(block))) => self.offer_map(&block),
                Ok((_, other)) => others.push(other),
                Err(DecodeError::Content(_)) => self.stats.invalid += 1,
                Err(DecodeError::Frame(_)) => {}
            }
        }
        self.save_replay(false).await;
        Ok(others)
    }

    /// Keeps `action` if it is for this vehicle and the newest ([`Newest::offer`]).
    fn offer(&mut self, action: CoordinationAction) {
        let key = (u64::from(action.episode), action.step);
        if action.vehicle() == Some(self.vehicle) && self.held.offer(key, action).taken() {
            self.stats.coordination_received += 1;
        } else {
            self.stats.coordination_ignored += 1;
        }
    }

    /// Merges a team-map block for this vehicle (or every vehicle) into the map of its episode;
    /// a block of a newer episode starts a new map, one of an older episode is ignored.
    fn offer_map(&mut self, block: &TeamMapBlock) {
        let ours = block.target.system == 0
            || VehicleId::from_system_id(block.target.system) == Some(self.vehicle);
        let older = self
            .team_map
            .as_ref()
            .is_some_and(|(e, _, _)| block.episode < *e);
        if !ours || older {
            self.stats.team_map_ignored += 1;
            return;
        }
        let renew = self.team_map.as_ref().is_none_or(|(e, _, spec)| {
            *e != block.episode
                || (spec.rows(), spec.cols()) != (block.area_rows(), block.area_cols())
        });
        if renew {
            // the block's shape was checked on receipt: 1..=1000 rows and columns
            let Some(spec) = GridSpec::new(block.area_rows(), block.area_cols(), 1.0) else {
                self.stats.team_map_ignored += 1;
                return;
            };
            self.team_map = Some((block.episode, ExploredMap::new(&spec), spec));
        }
        if let Some((_, map, spec)) = &mut self.team_map
            && task::team_context::merge_block(map, spec, block).is_ok()
        {
            self.stats.team_map_blocks += 1;
        }
    }

    /// The team map received for the newest episode: `(episode, map)` (cells outside the
    /// receiver's area cannot be in it: a pilot merges only a map of its own area).
    pub fn team_map(&self) -> Option<(u32, &ExploredMap)> {
        self.team_map.as_ref().map(|(e, m, _)| (*e, m))
    }

    /// The newest coordination action received (None before the first); the pilot acts on it
    /// within its episode.
    pub fn coordination(&self) -> Option<&CoordinationAction> {
        self.held.get().map(|(_, action)| action)
    }

    /// The local address the link sends from and receives on.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    /// Link counters.
    pub fn stats(&self) -> CpLinkStats {
        self.stats
    }

    /// Frame-level counters (CRC, unsigned, forged, replayed, ...).
    pub fn rx_stats(&self) -> &RxStats {
        self.decoder.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::ids::Target;

    fn action(vehicle: VehicleId, step: u32) -> HmaacMessage {
        HmaacMessage::Coordination(CoordinationAction {
            target: Target::onboard(vehicle),
            step,
            episode: 0,
            action: vec![0.5; 8],
        })
    }

    /// Issue 16, the netem hosts: a datagram the socket refuses (there a firewall's EPERM;
    /// here a broadcast address without SO_BROADCAST, EACCES) is lost, not the end of the link.
    #[tokio::test(flavor = "current_thread")]
    async fn a_refused_send_is_a_lost_datagram_not_an_error() {
        let me = VehicleId::new(0).unwrap();
        let mut link = CpLink::connect(([255, 255, 255, 255], 9).into(), me, None, 1, None)
            .await
            .unwrap();
        for step in 0..3 {
            link.send(&action(me, step)).await.unwrap();
        }
        assert_eq!(link.stats().send_failures, 3);
        assert_eq!(link.stats().sent, 0);
    }

    #[tokio::test(flavor = "current_thread")]
    async fn keeps_the_newest_action_for_this_vehicle_and_rejects_unsigned_frames_when_signed() {
        let cp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let me = VehicleId::new(2).unwrap();
        let key = SigningKey::from_passphrase("cp");
        let mut link = CpLink::connect(cp.local_addr().unwrap(), me, Some(key.clone()), 1, None)
            .await
            .unwrap();
        link.send(&action(me, 0)).await.unwrap();
        let mut buf = [0u8; 512];
        let (n, uav) = cp.recv_from(&mut buf).unwrap();
        assert!(n > 12 + 13, "signed frame");

        let mut cp_enc =
            Encoder::signed(240, 190, Signer::new(key, 0, Box::new(SystemSigningClock)));
        for step in [3, 1, 4, 4] {
            cp.send_to(&cp_enc.encode_hmaac(&action(me, step)).unwrap(), uav)
                .unwrap();
            link.recv().await.unwrap();
        }
        assert_eq!(
            link.coordination().map(|a| a.step),
            Some(4),
            "older step 1 ignored"
        );
        let other = VehicleId::new(5).unwrap();
        cp.send_to(&cp_enc.encode_hmaac(&action(other, 9)).unwrap(), uav)
            .unwrap();
        link.recv().await.unwrap();
        assert_eq!(
            link.coordination().map(|a| a.step),
            Some(4),
            "another vehicle's action ignored"
        );

        let mut unsigned = Encoder::new(240, 190);
        cp.send_to(&unsigned.encode_hmaac(&action(me, 10)).unwrap(), uav)
            .unwrap();
        link.recv().await.unwrap();
        assert_eq!(link.coordination().map(|a| a.step), Some(4));
        assert_eq!(link.rx_stats().unsigned, 1);
        assert_eq!(link.stats().coordination_received, 2);
        assert_eq!(
            link.stats().coordination_ignored,
            3,
            "step 1, the copy of 4 and vehicle 5's"
        );
        // steps that go back several times in a row (a restarted count) are followed
        for step in [0, 1, 2] {
            cp.send_to(&cp_enc.encode_hmaac(&action(me, step)).unwrap(), uav)
                .unwrap();
            link.recv().await.unwrap();
        }
        assert_eq!(link.coordination().map(|a| a.step), Some(2));
    }

    /// Issue 16, finding 3 (onboard side): a CP frame captured before a restart is a replay
    /// after it, because the link keeps its verifier's replay state in a file.
    #[tokio::test(flavor = "current_thread")]
    async fn a_restarted_link_refuses_the_cp_frames_captured_before_the_restart() {
        let dir = std::env::temp_dir().join(format!("onboard-replay-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let state = dir.join("uav.replay");
        let cp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let me = VehicleId::new(0).unwrap();
        let key = SigningKey::from_passphrase("cp");
        let mut cp_enc = Encoder::signed(
            240,
            190,
            Signer::new(key.clone(), 0, Box::new(SystemSigningClock)),
        );
        let captured = cp_enc.encode_hmaac(&action(me, 7)).unwrap().to_vec();
        let open = || {
            CpLink::connect(
                cp.local_addr().unwrap(),
                me,
                Some(key.clone()),
                1,
                Some(state.clone()),
            )
        };
        let mut buf = [0u8; 512];
        let mut first = open().await.unwrap();
        first.send(&action(me, 0)).await.unwrap();
        let (_, uav) = cp.recv_from(&mut buf).unwrap();
        cp.send_to(&captured, uav).unwrap();
        first.recv().await.unwrap();
        assert_eq!(first.coordination().map(|a| a.step), Some(7));
        first.close().await;
        drop(first);
        assert!(state.exists(), "the state was saved at close");

        let mut second = open().await.unwrap();
        second.send(&action(me, 0)).await.unwrap();
        let (_, uav) = cp.recv_from(&mut buf).unwrap();
        cp.send_to(&captured, uav).unwrap();
        second.recv().await.unwrap();
        assert_eq!(
            second.rx_stats().replayed,
            1,
            "the captured frame is a replay"
        );
        assert!(second.coordination().is_none());
        cp.send_to(&cp_enc.encode_hmaac(&action(me, 8)).unwrap(), uav)
            .unwrap();
        second.recv().await.unwrap();
        assert_eq!(
            second.coordination().map(|a| a.step),
            Some(8),
            "a new frame is served"
        );
        // a corrupt state file is an error naming it, not a fresh start
        std::fs::write(&state, "newest x\n").unwrap();
        let err = open().await.unwrap_err().to_string();
        assert!(err.contains("uav.replay"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[tokio::test(flavor = "current_thread")]
    async fn merges_the_team_map_blocks_of_the_newest_episode() {
        let cp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let me = VehicleId::new(1).unwrap();
        let mut link = CpLink::connect(cp.local_addr().unwrap(), me, None, 0, None)
            .await
            .unwrap();
        link.send(&action(me, 0)).await.unwrap();
        let mut buf = [0u8; 512];
        let (_, uav) = cp.recv_from(&mut buf).unwrap();
        let mut enc = Encoder::new(240, 190);
        let mut send = |target: Target, episode: u32, row: u16| {
            // a 20 x 20 area in two blocks of 10 rows: this one holds `row`
            let start = row / 10 * 10;
            let mut b = TeamMapBlock::new(target, (0, episode), (20, 20), start, 10).unwrap();
            assert!(b.set(row, 3));
            cp.send_to(&enc.encode_hmaac(&HmaacMessage::TeamMap(b)).unwrap(), uav)
                .unwrap();
        };
        assert!(link.team_map().is_none());
        send(Target::BROADCAST, 2, 4);
        link.recv().await.unwrap();
        send(Target::onboard(me), 2, 15);
        link.recv().await.unwrap();
        let (episode, map) = link.team_map().unwrap();
        assert_eq!((episode, map.count()), (2, 2));
        assert!(map.is_explored(task::Cell::new(15, 3)));
        // another vehicle's block and an older episode's are ignored
        send(Target::onboard(VehicleId::new(7).unwrap()), 2, 5);
        link.recv().await.unwrap();
        send(Target::BROADCAST, 1, 6);
        link.recv().await.unwrap();
        assert_eq!(link.team_map().map(|(e, m)| (e, m.count())), Some((2, 2)));
        // a newer episode starts over
        send(Target::BROADCAST, 3, 0);
        link.recv().await.unwrap();
        assert_eq!(link.team_map().map(|(e, m)| (e, m.count())), Some((3, 1)));
        assert_eq!(
            (link.stats().team_map_blocks, link.stats().team_map_ignored),
            (3, 2)
        );
    }
}
