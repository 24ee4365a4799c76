//! A signed link's replay state on disk (the MAVLink 2 signing spec asks that the last
//! timestamp of every signing stream survive a restart): restored into the link's verifier at
//! connect, saved on the blocking pool at most once per [`SAVE_INTERVAL`] while signed frames
//! are accepted (never while a save runs, so receiving never waits on the disk), and forced at
//! close. The CP link ([`crate::cp_link`]) and a signed autopilot link
//! ([`crate::autopilot_link`]) each keep one.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use msg::signing::{ReplaySaveSchedule, ReplayState, SigningError, Verifier};

/// Wall time between two saves of the replay state while signed frames arrive.
pub const SAVE_INTERVAL: Duration = Duration::from_secs(1);

/// The verifier's replay state on disk and the save in flight.
#[derive(Debug)]
pub struct ReplayFile {
    path: PathBuf,
    schedule: ReplaySaveSchedule,
    in_flight: Option<tokio::task::JoinHandle<()>>,
}

impl ReplayFile {
    /// Restores what `path` holds into `verifier` (nothing saved yet: a fresh start; an
    /// unreadable or corrupt file is an error naming it) and keeps saving there; `link` names
    /// the link in the log.
    pub fn open(path: PathBuf, verifier: &mut Verifier, link: &str) -> Result<Self, SigningError> {
        if let Some(state) = ReplayState::load(&path)? {
            tracing::info!(link, path = %path.display(), streams = state.len(), "signing replay state restored");
            verifier.restore(&state);
        }
        Ok(Self {
            path,
            schedule: ReplaySaveSchedule::new(SAVE_INTERVAL, Instant::now()),
            in_flight: None,
        })
    }

    /// Hands `verifier`'s state to a blocking-pool save when one is due; `force` saves
    /// whatever is due, waiting for the save in flight first. Without `force` it never waits,
    /// so a caller's receive stays cancel-safe.
    pub async fn save(&mut self, verifier: &Verifier, force: bool) {
        let busy = self.in_flight.as_ref().is_some_and(|h| !h.is_finished());
        if !self
            .schedule
            .due(verifier.accepted(), Instant::now(), busy, force)
        {
            return;
        }
        if let Some(previous) = self.in_flight.take() {
            let _ = previous.await;
        }
        let (state, path) = (verifier.replay_state(), self.path.clone());
        self.in_flight = Some(tokio::task::spawn_blocking(move || {
            if let Err(err) = state.save(&path) {
                tracing::warn!(%err, "replay state not saved");
            }
        }));
    }

    /// Saves the state (if frames were accepted since the last save) and waits for it: call
    /// before the process exits.
    pub async fn close(&mut self, verifier: &Verifier) {
        self.save(verifier, true).await;
        if let Some(last) = self.in_flight.take() {
            let _ = last.await;
        }
    }
}
