//! `onboard --record-observations FILE`: every decision's inputs and outputs as JSON lines, for
//! checking the observation the onboard builds against the one the lab world builds
//! (`tests/parity_lab_sitl.rs`).
//!
//! [`RecordingPilot`] wraps any [`Pilot`]: it passes every call through unchanged and, per
//! decision, writes one line (flushed at once, so a killed process loses at most the line being
//! written):
//!
//! | key | meaning |
//! |---|---|
//! | `decision` | decision count of this run (timer-paced decisions before the simulator's first step result included) |
//! | `step`, `episode` | the simulator's step and episode of the HMAAC_STEP_RESULT this decision answers (`null`: none) |
//! | `ego_step` | the step of the HMAAC_EGO_GRID the observation was built with (`null`: none yet) |
//! | `position_ned_m`, `yaw_rad` | the autopilot's estimate the decision used (LOCAL_POSITION_NED, ATTITUDE) |
//! | `request` | the pilot's velocity request: north m/s, east m/s, yaw rate rad/s |
//! | `command` | what the safety layer makes of it and the runtime streams (the same three values; `null`: hold position) |
//! | `obs` | the observation vector the pilot built (`task` layout v1, `null` if it built none) |
//!
//! Recording never stops the flight: a write error is logged once and recording stops.

use std::io::Write;
use std::path::Path;

use msg::HmaacMessage;
use serde::Serialize;

use crate::runtime::{Decision, DecisionInput, Pilot};
use crate::safety::{Command, SafetyLimits};

/// One line of the recording (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Record {
    /// Decision count.
    pub decision: u32,
    /// Simulator step answered.
    pub step: Option<u32>,
    /// Simulator episode of that step.
    pub episode: Option<u32>,
    /// Step of the ego grid used.
    pub ego_step: Option<u32>,
    /// Position estimate, local NED, m.
    pub position_ned_m: [f64; 3],
    /// Heading estimate, rad.
    pub yaw_rad: f64,
    /// The pilot's request.
    pub request: [f64; 3],
    /// The streamed command (`None`: hold).
    pub command: Option<[f64; 3]>,
    /// The observation vector.
    pub obs: Option<Vec<f32>>,
}

/// A [`Pilot`] that records every decision of the pilot it wraps (see the module docs).
pub struct RecordingPilot {
    inner: Box<dyn Pilot>,
    safety: SafetyLimits,
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl std::fmt::Debug for RecordingPilot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingPilot")
            .field("recording", &self.out.is_some())
            .finish_non_exhaustive()
    }
}

impl RecordingPilot {
    /// Records `inner`'s decisions to a new file at `path`; `safety` is the runtime's, so the
    /// recorded command is the one streamed.
    pub fn create(
        inner: Box<dyn Pilot>,
        safety: SafetyLimits,
        path: &Path,
    ) -> std::io::Result<Self> {
        let file = std::fs::File::create(path)?;
        Ok(Self {
            inner,
            safety,
            out: Some(std::io::BufWriter::new(file)),
        })
    }

    fn write(&mut self, record: &Record) {
        let Some(out) = &mut self.out else { return };
        let written = serde_json::to_writer(&mut *out, record)
            .map_err(std::io::Error::other)
            .and_then(|()| out.write_all(b"\n"))
            .and_then(|()| out.flush());
        if let Err(err) = written {
            tracing::error!(%err, "recording observations failed: recording stops");
            self.out = None;
        }
    }
}

impl Pilot for RecordingPilot {
    fn decide(&mut self, input: &DecisionInput<'_>) -> Decision {
        let decision = self.inner.decide(input);
        let p = input.position_ned_m;
        let (command, _) = self.safety.apply([p[0], p[1]], decision.request);
        let obs = decision.upload.as_ref().map(|o| {
            let mut v = vec![0.0; o.vector_len()];
            o.write_vector(&mut v);
            v
        });
        let record = Record {
            decision: input.step,
            step: input.last_result.map(|r| r.step),
            episode: input.last_result.map(|r| r.episode),
            ego_step: input.ego_grid.map(|g| g.step),
            position_ned_m: p,
            yaw_rad: input.yaw_rad,
            request: decision.request,
            command: match command {
                Command::Velocity {
                    north_m_s,
                    east_m_s,
                    yaw_rate_rad_s,
                } => Some([north_m_s, east_m_s, yaw_rate_rad_s]),
                Command::Hold => None,
            },
            obs,
        };
        self.write(&record);
        decision
    }

    fn poll_uploads(&mut self, out: &mut Vec<HmaacMessage>) {
        self.inner.poll_uploads(out);
    }
}
