//! Online learning on the companion computer: a [`UavLearner`] on its own `std::thread`, never
//! inside the async tasks.
//!
//! The pilot hands the thread one [`StepJob`] per decision step through a bounded channel
//! ([`LearnerLink::offer`] never blocks: when the queue is full the step is dropped and
//! counted). A job carries the finished transition `<o, a, a_c, r, o', a_c'>` and, when the
//! UAV holds a coordination action from the CP, a request for `g = dQ/da_c` at `(o', a_c')`.
//! The thread drains everything queued, stores the transitions, computes the gradient for the
//! *newest* request only (older ones are stale for the CP's bounded window and are counted as
//! superseded), hands it back (bounded, dropped when nobody collects it), then runs one update:
//! the critic alone (eqs. 6-7, [`UavLearner::update_critic`]) or, with actor learning on, critic
//! and actor (eq. 2, [`UavLearner::update`]), after which every `actor_sync_updates` updates a
//! fresh [`FrozenActor`] snapshot goes to the pilot. The gradient comes first because it is what
//! the CP is waiting for; an update may take longer than a decision period on a slow CPU.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use msg::ids::VehicleId;
use policy::FrozenActor;
use policy::learner::UavLearner;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Gradients held for the runtime to upload at most (older ones are dropped and counted).
const GRADIENT_QUEUE: usize = 4;

/// One finished transition, owned (its action as flown, before the safety layer).
pub use policy::replay::OwnedTransition;

/// A request for `dQ/da_c` at the current observation, for the CP step that produced `a_c`.
#[derive(Debug, Clone, PartialEq)]
pub struct GradientRequest {
    /// Episode of the CP step whose `a_c` is held.
    pub episode: u32,
    /// That CP step.
    pub step: u32,
    /// The current observation.
    pub obs: Vec<f32>,
    /// The held `a_c`.
    pub coord: Vec<f32>,
}

/// What the pilot hands the learner each decision step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepJob {
    /// The previous step's transition, now complete.
    pub transition: Option<OwnedTransition>,
    /// A gradient to compute for the CP.
    pub gradient: Option<GradientRequest>,
}

/// A computed `dQ/da_c`, ready for upload as HMAAC_COORDINATION_GRADIENT.
#[derive(Debug, Clone, PartialEq)]
pub struct GradientUpload {
    /// Episode of the CP step.
    pub episode: u32,
    /// The CP step.
    pub step: u32,
    /// `dQ/da_c`, `k` finite values.
    pub gradient: Vec<f32>,
}

/// Settings of the learner thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LearningParams {
    /// The vehicle (for logs and the seed).
    pub vehicle: VehicleId,
    /// Update the actor too (else the critic alone).
    pub actor: bool,
    /// Capacity of the job queue.
    pub queue_steps: usize,
    /// Actor updates between snapshots handed to the pilot.
    pub actor_sync_updates: u32,
    /// Seed of the minibatch draws.
    pub seed: u64,
}

/// Counters shared by the pilot side and the thread.
#[derive(Debug, Default)]
pub struct LearnerCounters {
    /// Jobs accepted into the queue.
    pub steps_queued: AtomicU64,
    /// Jobs dropped because the queue was full (the learner fell behind).
    pub steps_dropped: AtomicU64,
    /// Transitions stored in the replay.
    pub transitions: AtomicU64,
    /// Updates run.
    pub updates: AtomicU64,
    /// Gradients computed and handed to the runtime.
    pub gradients: AtomicU64,
    /// Gradient requests skipped because a newer one was queued behind them.
    pub gradients_superseded: AtomicU64,
    /// Gradients dropped (not finite, or the runtime did not collect them in time).
    pub gradients_dropped: AtomicU64,
    /// Actor snapshots handed to the pilot.
    pub actor_snapshots: AtomicU64,
}

/// A snapshot of [`LearnerCounters`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LearnerReport {
    /// See [`LearnerCounters::steps_queued`].
    pub steps_queued: u64,
    /// See [`LearnerCounters::steps_dropped`].
    pub steps_dropped: u64,
    /// See [`LearnerCounters::transitions`].
    pub transitions: u64,
    /// See [`LearnerCounters::updates`].
    pub updates: u64,
    /// See [`LearnerCounters::gradients`].
    pub gradients: u64,
    /// See [`LearnerCounters::gradients_superseded`].
    pub gradients_superseded: u64,
    /// See [`LearnerCounters::gradients_dropped`].
    pub gradients_dropped: u64,
    /// See [`LearnerCounters::actor_snapshots`].
    pub actor_snapshots: u64,
}

impl LearnerCounters {
    /// The current values.
    pub fn report(&self) -> LearnerReport {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        LearnerReport {
            steps_queued: get(&self.steps_queued),
            steps_dropped: get(&self.steps_dropped),
            transitions: get(&self.transitions),
            updates: get(&self.updates),
            gradients: get(&self.gradients),
            gradients_superseded: get(&self.gradients_superseded),
            gradients_dropped: get(&self.gradients_dropped),
            actor_snapshots: get(&self.actor_snapshots),
        }
    }
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// The pilot's end of the learner: non-blocking in every direction.
#[derive(Debug)]
pub struct LearnerLink {
    jobs: SyncSender<StepJob>,
    gradients: Receiver<GradientUpload>,
    actors: Receiver<FrozenActor>,
    counters: Arc<LearnerCounters>,
}

impl LearnerLink {
    /// Queues `job`; `false` (and counted) when the learner is behind and the queue is full, or
    /// the thread has stopped.
    pub fn offer(&self, job: StepJob) -> bool {
        match self.jobs.try_send(job) {
            Ok(()) => {
                bump(&self.counters.steps_queued);
                true
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                bump(&self.counters.steps_dropped);
                false
            }
        }
    }

    /// The next computed gradient, if any.
    pub fn take_gradient(&self) -> Option<GradientUpload> {
        self.gradients.try_recv().ok()
    }

    /// The newest actor snapshot, if one arrived since the last call.
    pub fn take_actor(&self) -> Option<FrozenActor> {
        self.actors.try_iter().last()
    }

    /// The counters.
    pub fn counters(&self) -> &Arc<LearnerCounters> {
        &self.counters
    }
}

/// The thread; [`LearnerThread::join`] after the pilot (and with it the [`LearnerLink`]) is
/// dropped.
#[derive(Debug)]
pub struct LearnerThread {
    handle: JoinHandle<()>,
    counters: Arc<LearnerCounters>,
}

impl LearnerThread {
    /// Waits for the thread (it ends when its link is dropped) and returns the counters.
    pub fn join(self) -> LearnerReport {
        if self.handle.join().is_err() {
            tracing::error!("the learner thread panicked");
        }
        self.counters.report()
    }

    /// The counters, while it runs.
    pub fn counters(&self) -> &Arc<LearnerCounters> {
        &self.counters
    }
}

/// Starts the learner thread for `learner`.
pub fn spawn(
    learner: UavLearner,
    params: LearningParams,
) -> std::io::Result<(LearnerLink, LearnerThread)> {
    let (job_tx, job_rx) = mpsc::sync_channel(params.queue_steps.max(1));
    let (grad_tx, grad_rx) = mpsc::sync_channel(GRADIENT_QUEUE);
    let (actor_tx, actor_rx) = mpsc::sync_channel(1);
    let counters = Arc::new(LearnerCounters::default());
    let shared = counters.clone();
    let handle = std::thread::Builder::new()
        .name(format!("learner-{}", params.vehicle.index()))
        .spawn(move || run(learner, params, &job_rx, &grad_tx, &actor_tx, &shared))?;
    Ok((
        LearnerLink {
            jobs: job_tx,
            gradients: grad_rx,
            actors: actor_rx,
            counters: counters.clone(),
        },
        LearnerThread { handle, counters },
    ))
}

fn run(
    mut learner: UavLearner,
    params: LearningParams,
    jobs: &Receiver<StepJob>,
    gradients: &SyncSender<GradientUpload>,
    actors: &SyncSender<FrozenActor>,
    counters: &LearnerCounters,
) {
    let vehicle = params.vehicle.index();
    let _span = tracing::info_span!("learner", vehicle).entered();
    let mut rng = ChaCha8Rng::seed_from_u64(
        params.seed ^ (vehicle as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
    );
    let mut actor_updates = 0u32;
    tracing::debug!(actor = params.actor, "learner thread up");
    while let Ok(first) = jobs.recv() {
        let mut newest: Option<GradientRequest> = None;
        for job in std::iter::once(first).chain(std::iter::from_fn(|| jobs.try_recv().ok())) {
            if let Some(t) = job.transition {
                learner.store(&t.as_transition());
                bump(&counters.transitions);
            }
            if let Some(g) = job.gradient
                && newest.replace(g).is_some()
            {
                bump(&counters.gradients_superseded);
            }
        }
        if let Some(request) = newest {
            let gradient = learner.coord_gradient(&request.obs, &request.coord);
            let upload = GradientUpload {
                episode: request.episode,
                step: request.step,
                gradient,
            };
            if upload.gradient.iter().all(|g| g.is_finite()) && gradients.try_send(upload).is_ok() {
                bump(&counters.gradients);
            } else {
                bump(&counters.gradients_dropped);
            }
        }
        let stats = if params.actor {
            learner.update(&mut rng)
        } else {
            learner.update_critic(&mut rng)
        };
        if let Some(stats) = stats {
            let updates = counters.updates.fetch_add(1, Ordering::Relaxed) + 1;
            tracing::debug!(
                updates,
                critic_loss = stats.critic_loss,
                actor_q = stats.actor_q,
                "update"
            );
            if params.actor {
                actor_updates += 1;
                if actor_updates >= params.actor_sync_updates {
                    actor_updates = 0;
                    if actors.try_send(learner.actor().freeze()).is_ok() {
                        bump(&counters.actor_snapshots);
                    }
                }
            }
        }
    }
    tracing::debug!("learner thread stopped");
}

#[cfg(test)]
mod tests {
    use super::*;
    use settings::Validate;

    fn learner() -> UavLearner {
        let raw: policy::RawNetConfig = toml::from_str(
            "actor_hidden = [8]\ncritic_state_hidden = [4]\ncritic_action_hidden = [4]\n\
             critic_hidden = [8]\nbatch_size = 2\nreplay_capacity = 16\ncoord_dim = 2\n",
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        UavLearner::new(&raw.validate().unwrap(), 4, 3, &mut rng)
    }

    fn job(step: u32) -> StepJob {
        StepJob {
            transition: Some(OwnedTransition {
                obs: vec![0.1; 4],
                action: vec![0.2; 3],
                coord: vec![0.0; 2],
                reward: 1.0,
                next_obs: vec![0.3; 4],
                next_coord: vec![0.5; 2],
            }),
            gradient: Some(GradientRequest {
                episode: 0,
                step,
                obs: vec![0.3; 4],
                coord: vec![0.5; 2],
            }),
        }
    }

    #[test]
    fn learns_returns_gradients_and_drops_rather_than_blocks() {
        let params = LearningParams {
            vehicle: VehicleId::new(3).unwrap(),
            actor: true,
            queue_steps: 2,
            actor_sync_updates: 1,
            seed: 1,
        };
        let (link, thread) = spawn(learner(), params).unwrap();
        let mut gradients = Vec::new();
        for step in 0..200 {
            link.offer(job(step));
            while let Some(g) = link.take_gradient() {
                gradients.push(g);
            }
        }
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while link.counters().report().steps_queued > link.counters().report().transitions
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        while let Some(g) = link.take_gradient() {
            gradients.push(g);
        }
        assert!(
            link.take_actor().is_some(),
            "actor snapshots reach the pilot"
        );
        drop(link);
        let report = thread.join();
        assert_eq!(report.steps_queued + report.steps_dropped, 200);
        assert_eq!(report.transitions, report.steps_queued);
        assert!(report.updates > 0 && report.gradients > 0, "{report:?}");
        assert!(!gradients.is_empty());
        assert!(gradients.iter().all(|g| g.gradient.len() == 2));
        assert!(
            gradients.windows(2).all(|w| w[0].step < w[1].step),
            "in step order"
        );
    }
}
