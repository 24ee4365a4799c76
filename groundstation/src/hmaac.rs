//! The HMAAC high-level policy behind the CP: a [`policy::learner::CpLearner`] adapted to the
//! runtime's [`Coordinator`]. Everything that arrives from the network is checked here before it
//! reaches the learner (which treats wrong widths as programming errors).
//!
//! Rows: with the `set` policy, one row per UAV heard so far (any N); with the `flat` policy
//! (the paper's, fixed N), rows are the vehicles `0..N`, zeros for any not heard yet, and
//! vehicles beyond N get no action. An observation of the wrong length (another layout) counts
//! as not heard.
//!
//! Gradients: accumulate, then one step per decision step, the lab's rule. An uploaded
//! `dQ/da_c` that passes the checks (its step's row order still remembered, `k` wide, finite) is
//! only recorded in its UAV's row of its step ([`CpLearner::accumulate_gradient`], no backward
//! pass); each decision step applies everything accepted since the last one, one backward pass
//! per step with arrivals and one Adam step on the sum, then computes the new `a_c`
//! ([`CpLearner::decision_step`], what `lab train` calls each step). The step is therefore
//! never run per gradient: 200 UAVs cost one backward pass per decision step, not 200. When
//! every UAV of a step has uploaded its gradient, that step's backward pass and the next
//! decision step's Adam step run at once ([`CpLearner::flush_if_complete`],
//! [`CpLearner::step_ahead`]), in the idle time before the next step's observations; the next
//! decision step then takes no Adam step of its own (still one per decision step; gradients
//! accepted in between wait for the following one). A step still missing gradients is
//! back-propagated and stepped by the decision step as before. Gradients still pending when
//! the coordinator is dropped get a last Adam step before the final checkpoint, so every
//! accepted gradient is applied.
//!
//! Encoding ahead (the set policy): each observation the fleet takes as a UAV's latest is
//! written into that vehicle's slot of a [`SetRows`] ([`Coordinator::observed`]), and the slots
//! written since are encoded together whenever the socket has nothing more queued
//! ([`Coordinator::prepare`]): the shared encoder and the embedding half of the head's first
//! layer, most of the policy's work, run as observations arrive. The decision step encodes only
//! what is still pending (or stale: a slot is valid for the learner's parameter version it was
//! encoded under), pools, and runs the rest of the head ([`CpLearner::coordinate_slots`]):
//! the same actions as [`CpLearner::decision_step`] on the same observations (to the bit for
//! teams of up to 24; larger batches round in another order). Silent UAVs keep their slot, so
//! their stale observation is not encoded again until the parameters change.

use std::collections::VecDeque;

use msg::ids::VehicleId;
use msg::onboard_to_ground::Observation;
use policy::SetRows;
use policy::learner::CpLearner;
use task::team_context::CpTeamMap;

use crate::checkpoint::{CheckpointSink, Snapshot};
use crate::runtime::Coordinator;

/// Steps whose row order is remembered, so late gradients find their UAV's row.
const ORDER_WINDOW: usize = 64;

/// Which vehicle sat in each row of a step's forward pass.
type RowOrder = ((u64, u32), Vec<Option<VehicleId>>);

/// See the module doc.
#[derive(Debug)]
pub struct HmaacCoordinator {
    learner: CpLearner,
    obs_dim: usize,
    agents: usize,
    rows: Vec<Vec<f32>>,
    order: VecDeque<RowOrder>,
    /// Row orders not in the window yet (until it fills).
    spare_orders: Vec<Vec<Option<VehicleId>>>,
    rejected_observations: u64,
    rejected_gradients: u64,
    steps: u64,
    checkpoints: Option<(CheckpointSink, u64)>,
    /// The team map (`coord_context = "team_map"`: the tail of every `a_c`; `share_team_map`:
    /// broadcast after every decision step).
    team: Option<CpTeamMap>,
    /// The set policy's per-UAV encodings, slot = vehicle index (`None` for the flat policy).
    encoded: Option<Encoded>,
    /// A decision step's slots in row order (reused).
    slot_order: Vec<usize>,
}

/// What sits in each slot of the set policy's [`SetRows`] (slot = vehicle index).
#[derive(Debug)]
struct Encoded {
    rows: SetRows,
    /// The observation written in each slot (compared whole, so a slot is rewritten exactly
    /// when its vehicle's observation changed), or `Zeros` for one of another width.
    written: Vec<Slot>,
    /// The learner's version each slot was encoded under.
    version: Vec<Option<u64>>,
    /// Slots written and not yet encoded under the current version.
    pending: Vec<usize>,
}

/// The content of one slot.
#[derive(Debug, Clone, PartialEq)]
enum Slot {
    Empty,
    Zeros,
    Observed(Observation),
}

impl Encoded {
    fn new(rows: SetRows) -> Self {
        let slots = rows.slots();
        Self {
            rows,
            written: vec![Slot::Empty; slots],
            version: vec![None; slots],
            pending: Vec::new(),
        }
    }

    /// Writes `observation` into `slot` unless that same observation is there; `false`
    /// (nothing written) when it is not `obs_dim` wide.
    fn write(&mut self, slot: usize, observation: &Observation, obs_dim: usize) -> bool {
        if observation.vector_len() != obs_dim {
            return false;
        }
        match &mut self.written[slot] {
            Slot::Observed(there) if there == observation => return true,
            // the buffers of the one there are reused
            Slot::Observed(there) => there.clone_from(observation),
            other => *other = Slot::Observed(observation.clone()),
        }
        observation.write_vector(self.rows.observation_mut(slot));
        self.version[slot] = None;
        self.pending.push(slot);
        true
    }

    /// `slot` coordinates as zeros (an observation of another width).
    fn write_zeros(&mut self, slot: usize) {
        if self.written[slot] != Slot::Zeros {
            self.rows.observation_mut(slot).fill(0.0);
            self.written[slot] = Slot::Zeros;
            self.version[slot] = None;
            self.pending.push(slot);
        }
    }

    /// The slots written since the last call, encoded now with the current parameters (one
    /// batch). Slots made stale by a parameter change are not redone here: most are about to
    /// get a new observation; the decision step redoes the rest ([`Self::ready`]).
    fn refresh(&mut self, learner: &CpLearner) {
        let version = learner.version();
        self.pending.sort_unstable();
        self.pending.dedup();
        self.pending.retain(|&s| self.version[s] != Some(version));
        learner.encode_slots(&mut self.rows, &self.pending);
        for &s in &self.pending {
            self.version[s] = Some(version);
        }
        self.pending.clear();
    }

    /// Every slot of `order` encoded with the current parameters (those written since the
    /// last [`Self::refresh`] or encoded under an older version, in one batch).
    fn ready(&mut self, learner: &CpLearner, order: &[usize]) {
        let version = learner.version();
        self.pending
            .extend(order.iter().filter(|&&s| self.version[s] != Some(version)));
        self.refresh(learner);
    }
}

impl HmaacCoordinator {
    /// Wraps `learner`, built for observations of `obs_dim` values and (flat) `agents` UAVs.
    pub fn new(learner: CpLearner, obs_dim: usize, agents: usize) -> Self {
        let encoded = learner.set_rows(msg::ids::MAX_VEHICLES).map(Encoded::new);
        Self {
            encoded,
            slot_order: Vec::new(),
            learner,
            obs_dim,
            agents,
            rows: Vec::new(),
            order: VecDeque::with_capacity(ORDER_WINDOW),
            // every row order the window will hold, made now rather than in the first steps
            spare_orders: (0..ORDER_WINDOW)
                .map(|_| Vec::with_capacity(agents))
                .collect(),
            rejected_observations: 0,
            rejected_gradients: 0,
            steps: 0,
            checkpoints: None,
            team: None,
        }
    }

    /// Keeps the team map of `team` from the observations it coordinates on, completes every
    /// `a_c` with it and hands out its blocks ([`Coordinator::team_map_blocks`]), as `team` was
    /// built to (`[net] coord_context = "team_map"`, `share_team_map`).
    pub fn with_team_map(mut self, team: CpTeamMap) -> Self {
        self.team = Some(team);
        self
    }

    /// Hands a snapshot of `mu_h` and its Adam to `sink` every `interval_steps` decision steps
    /// (at least 1), and a last one when dropped.
    pub fn with_checkpoints(mut self, sink: CheckpointSink, interval_steps: u64) -> Self {
        self.checkpoints = Some((sink, interval_steps.max(1)));
        self
    }

    /// The learner (for checkpoints).
    pub fn learner(&self) -> &CpLearner {
        &self.learner
    }

    /// Observations and gradients refused for their shape.
    pub fn rejected(&self) -> (u64, u64) {
        (self.rejected_observations, self.rejected_gradients)
    }

    fn vector(&mut self, observation: &Observation, out: &mut Vec<f32>) -> bool {
        out.clear();
        out.resize(self.obs_dim, 0.0);
        if observation.vector_len() != self.obs_dim {
            self.rejected_observations += 1;
            out.iter_mut().for_each(|v| *v = 0.0);
            return false;
        }
        observation.write_vector(out);
        true
    }
    /// The last decision step's tape completed from the slots (the set policy's
    /// [`CpLearner::record_slots`]): done after its actions are sent ([`Coordinator::after_step`])
    /// and, should the runtime not say so, before anything else touches the slots or the tapes.
    fn settle(&mut self) {
        if let Some(encoded) = &self.encoded {
            self.learner.record_slots(&encoded.rows);
        }
    }

    /// The set policy's decision step: rows are the observations in order, each in its
    /// vehicle's slot, encoded as it arrived ([`Coordinator::observed`]); this step's Adam step
    /// (unless taken ahead), whatever it made stale re-encoded, then pool and head.
    fn coordinate_set(
        &mut self,
        key: (u64, u32),
        observations: &[(VehicleId, &Observation)],
        team: &mut Option<CpTeamMap>,
        slots: &mut Vec<Option<VehicleId>>,
        out: &mut Vec<Vec<f32>>,
    ) {
        let Self {
            learner,
            encoded,
            obs_dim,
            rejected_observations,
            slot_order: order,
            ..
        } = self;
        let encoded = encoded.as_mut().expect("the set policy has slots");
        order.clear();
        order.extend(observations.iter().map(|(v, _)| v.index()));
        for (&slot, (_, observation)) in order.iter().zip(observations) {
            if !encoded.write(slot, observation, *obs_dim) {
                // another layout: coordinates as zeros, as the flat policy's rows do
                *rejected_observations += 1;
                encoded.write_zeros(slot);
            } else if let Some(team) = team.as_mut() {
                team.context_mut()
                    .observe(slot, encoded.rows.observation(slot));
            }
        }
        learner.begin_decision();
        encoded.ready(learner, order);
        learner.coordinate_slots_into(key, &encoded.rows, order, out);
        slots.clear();
        slots.extend(observations.iter().map(|(v, _)| Some(*v)));
    }

    /// The flat policy's decision step: row `i` is vehicle `i` (zeros for one not heard); the
    /// gradients accepted since the last decision step, one Adam step, then `a_c`, each moved
    /// into `out` at its observation's place.
    fn coordinate_flat(
        &mut self,
        key: (u64, u32),
        observations: &[(VehicleId, &Observation)],
        team: &mut Option<CpTeamMap>,
        slots: &mut Vec<Option<VehicleId>>,
        out: &mut Vec<Vec<f32>>,
    ) {
        slots.clear();
        slots.extend((0..self.agents).map(VehicleId::new));
        // which observation fills each row (found through the vehicle's index, no search)
        let mut source: Vec<Option<usize>> = vec![None; slots.len()];
        for (at, (v, _)) in observations.iter().enumerate() {
            if let Some(row) = source.get_mut(v.index()) {
                row.get_or_insert(at);
            }
        }
        let mut rows = std::mem::take(&mut self.rows);
        rows.resize_with(slots.len(), Vec::new);
        for (row, at) in rows.iter_mut().zip(&source) {
            match at {
                Some(at) => {
                    let (vehicle, observation) = observations[*at];
                    if self.vector(observation, row)
                        && let Some(team) = team.as_mut()
                    {
                        team.context_mut().observe(vehicle.index(), row);
                    }
                }
                None => {
                    row.clear();
                    row.resize(self.obs_dim, 0.0);
                }
            }
        }
        let refs: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
        let actions = self.learner.decision_step(key, &refs);
        self.rows = rows;
        out.clear();
        out.resize_with(observations.len(), Vec::new);
        for (at, action) in source.iter().zip(actions) {
            if let Some(at) = at {
                out[*at] = action;
            }
        }
    }
}

impl Drop for HmaacCoordinator {
    fn drop(&mut self) {
        // gradients that arrived after the last decision step: applied, not lost
        self.settle();
        self.learner.step();
        if let Some((sink, _)) = &self.checkpoints {
            sink.offer(Snapshot::of(&self.learner, self.steps));
        }
    }
}

impl Coordinator for HmaacCoordinator {
    fn observed(&mut self, vehicle: VehicleId, observation: &Observation) {
        self.settle();
        if let Some(encoded) = &mut self.encoded {
            // written now, encoded with the others that arrived with it (`prepare`)
            encoded.write(vehicle.index(), observation, self.obs_dim);
        }
    }

    fn prepare(&mut self) {
        self.settle();
        if let Some(encoded) = &mut self.encoded {
            encoded.refresh(&self.learner);
        }
    }

    fn after_step(&mut self) {
        self.settle();
    }

    fn coordinate(
        &mut self,
        episode: u32,
        step: u32,
        observations: &[(VehicleId, &Observation)],
    ) -> Vec<Vec<f32>> {
        let mut actions = Vec::new();
        self.coordinate_into(episode, step, observations, &mut actions);
        actions
    }

    fn coordinate_into(
        &mut self,
        episode: u32,
        step: u32,
        observations: &[(VehicleId, &Observation)],
        out: &mut Vec<Vec<f32>>,
    ) {
        self.settle();
        let key = (u64::from(episode), step);
        let mut team = self.team.take();
        if let Some(team) = &mut team {
            team.context_mut().begin_episode(key.0);
        }
        // the window's oldest row order is recycled for this step's
        let mut slots = if self.order.len() == ORDER_WINDOW {
            self.order.pop_front().map(|(_, s)| s).unwrap_or_default()
        } else {
            self.spare_orders.pop().unwrap_or_default()
        };
        if self.encoded.is_some() {
            self.coordinate_set(key, observations, &mut team, &mut slots, out);
        } else {
            self.coordinate_flat(key, observations, &mut team, &mut slots, out);
        }
        self.steps += 1;
        if let Some((sink, every)) = &self.checkpoints
            && self.steps.is_multiple_of(*every)
        {
            sink.offer(Snapshot::of(&self.learner, self.steps));
        }
        self.order.push_back((key, slots));
        let k = self.learner.coord_dim();
        for action in out.iter_mut().filter(|a| a.is_empty()) {
            action.resize(k, 0.0);
        }
        if let Some(team) = &team {
            for (action, (vehicle, _)) in out.iter_mut().zip(observations) {
                team.complete(vehicle.index(), action);
            }
        }
        self.team = team;
    }

    fn team_map_blocks(&self, episode: u32, step: u32, out: &mut Vec<msg::team_map::TeamMapBlock>) {
        match &self.team {
            Some(team) => {
                team.shared_blocks_into((step, episode), out);
            }
            None => out.clear(),
        }
    }

    fn accumulate_gradient(
        &mut self,
        vehicle: VehicleId,
        episode: u32,
        step: u32,
        gradient: &[f32],
    ) -> bool {
        self.settle();
        let key = (u64::from(episode), step);
        if gradient.len() != self.learner.coord_dim() || gradient.iter().any(|g| !g.is_finite()) {
            self.rejected_gradients += 1;
            return false;
        }
        let Some(row) = self
            .order
            .iter()
            .find(|(k, _)| *k == key)
            .and_then(|(_, slots)| slots.iter().position(|s| *s == Some(vehicle)))
        else {
            return false;
        };
        let accepted = self.learner.accumulate_gradient(key, row, gradient);
        // the step's last gradient in: its backward and the next decision step's Adam step
        // now, between decision steps; the encodings made stale are redone by `prepare`
        if accepted && self.learner.flush_if_complete(key) {
            self.learner.step_ahead();
        }
        accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg::grid::PackedGrid;
    use msg::ids::Target;
    use rand::SeedableRng;
    use settings::Validate;

    fn obs(vehicle: usize, step: u32) -> Observation {
        let mut grid = PackedGrid::new(7, 3).unwrap();
        grid.set(0, 1, 2, true);
        Observation {
            target: Target::cp(240),
            step,
            episode: 0,
            vehicle: VehicleId::new(vehicle).unwrap(),
            layout: 2,
            scalars: vec![0.1 * vehicle as f32, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            grid,
        }
    }

    fn coordinator(variant: &str, agents: usize) -> HmaacCoordinator {
        let text = format!(
            "high_level = \"{variant}\"\nhigh_level_hidden = [32, 32]\nset_encoder_hidden = [32]\nset_head_hidden = [32]"
        );
        let raw: policy::RawNetConfig = toml::from_str(&text).unwrap();
        let net = raw.validate().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let obs_dim = obs(0, 0).vector_len();
        HmaacCoordinator::new(
            CpLearner::new(&net, obs_dim, agents, 8, &mut rng),
            obs_dim,
            agents,
        )
    }

    #[test]
    fn the_team_map_comes_from_the_observations_and_goes_out_as_blocks_and_in_the_tail() {
        let raw: policy::RawNetConfig = toml::from_str(
            "high_level = \"set\"\nset_encoder_hidden = [16]\nset_head_hidden = [16]\ncoord_dim = 12\ncoord_context = \"team_map\"\nshare_team_map = true",
        )
        .unwrap();
        let net = raw.validate().unwrap();
        let task: task::TaskConfig = task::RawTaskConfig::default().validate().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let obs_dim = obs(0, 0).vector_len();
        let team = CpTeamMap::new(&task, 4, true, true).unwrap().unwrap();
        let mut c =
            HmaacCoordinator::new(CpLearner::new(&net, obs_dim, 4, 8, &mut rng), obs_dim, 4)
                .with_team_map(team);
        // vehicle 1 at the centre of cell (10, 10), its own cell explored (channel 2, (3, 3))
        let mut o = obs(1, 0);
        o.scalars = vec![0.05, 0.05, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        o.grid.set(2, 3, 3, true);
        let actions = c.coordinate(4, 0, &[(o.vehicle, &o)]);
        assert_eq!(actions[0].len(), 12);
        // the tail: directions from (10, 10); every cone holds unexplored cells
        let mut tail = [0.0f32; 8];
        let mut expected = task::team_context::TeamContext::new(&task, 4).unwrap();
        expected.observe(1, &{
            let mut v = vec![0.0; obs_dim];
            o.write_vector(&mut v);
            v
        });
        expected.write(1, &mut tail);
        assert_eq!(&actions[0][4..], &tail);
        // stale blocks in the buffer are replaced
        let mut blocks =
            vec![c.team.as_ref().unwrap().shared_blocks((9, 9)).unwrap()[0].clone(); 3];
        c.team_map_blocks(4, 0, &mut blocks);
        assert_eq!(blocks.len(), 1, "20 x 20 cells fit one block");
        assert!(blocks[0].get(10, 10) && !blocks[0].get(10, 11));
        assert_eq!(
            (blocks[0].episode, blocks[0].target),
            (4, Target::BROADCAST)
        );
        // a new episode forgets the map
        let quiet = obs(1, 0);
        c.coordinate(5, 0, &[(quiet.vehicle, &quiet)]);
        c.team_map_blocks(5, 0, &mut blocks);
        assert!(!blocks[0].get(10, 10));
    }

    #[test]
    fn actions_for_every_uav_and_gradients_only_for_cached_steps() {
        for variant in ["set", "flat"] {
            let mut c = coordinator(variant, 3);
            let (a, b) = (obs(0, 0), obs(2, 0));
            let views = [(a.vehicle, &a), (b.vehicle, &b)];
            let actions = c.coordinate(0, 0, &views);
            assert_eq!(actions.len(), 2, "{variant}");
            assert!(
                actions
                    .iter()
                    .all(|x| x.len() == 8 && x.iter().all(|v| (-1.0..=1.0).contains(v)))
            );
            assert!(
                c.accumulate_gradient(VehicleId::new(2).unwrap(), 0, 0, &[0.5; 8]),
                "{variant}"
            );
            assert!(
                !c.accumulate_gradient(VehicleId::new(1).unwrap(), 0, 0, &[0.5; 8])
                    || variant == "flat"
            );
            assert!(
                !c.accumulate_gradient(VehicleId::new(2).unwrap(), 0, 0, &[0.5; 3]),
                "wrong width refused"
            );
            assert!(
                !c.accumulate_gradient(VehicleId::new(2).unwrap(), 0, 0, &[f32::NAN; 8]),
                "NaN refused"
            );
            for step in 1..=10 {
                c.coordinate(0, step, &views);
            }
            assert!(
                !c.accumulate_gradient(VehicleId::new(2).unwrap(), 0, 0, &[0.5; 8]),
                "step 0 left the cache"
            );
            assert_eq!(c.rejected().1, 2);
        }
    }

    #[test]
    fn gradients_wait_for_the_next_decision_step_and_take_one_adam_step() {
        for variant in ["set", "flat"] {
            let mut c = coordinator(variant, 3);
            let (a, b) = (obs(0, 0), obs(2, 0));
            let views = [(a.vehicle, &a), (b.vehicle, &b)];
            c.coordinate(0, 0, &views);
            let before = c.learner().policy().clone();
            // vehicle 2 twice, vehicle 0 not yet: the step is not complete
            for (vehicle, g) in [(2, -0.25), (2, 0.1)] {
                assert!(
                    c.accumulate_gradient(VehicleId::new(vehicle).unwrap(), 0, 0, &[g; 8]),
                    "{variant}"
                );
            }
            assert!(!c.accumulate_gradient(VehicleId::new(0).unwrap(), 0, 5, &[0.5; 8]));
            assert_eq!(c.learner().pending(), 2, "{variant}");
            assert_eq!(
                c.learner().policy(),
                &before,
                "{variant}: nothing applied between decision steps"
            );
            assert_eq!(c.learner().adam().step_count(), 0);
            c.coordinate(0, 1, &views);
            assert_eq!(
                c.learner().adam().step_count(),
                1,
                "{variant}: one Adam step for the two"
            );
            assert_eq!(c.learner().pending(), 0);
            assert_ne!(c.learner().policy(), &before);
            c.coordinate(0, 2, &views);
            assert_eq!(c.learner().adam().step_count(), 1, "no arrivals, no step");
            // every UAV of step 2 in (the set policy's two rows; the flat one's row 1 is never
            // heard from): the set CP takes the next decision step's Adam step at once, and
            // that decision step takes none of its own
            for vehicle in [0, 2] {
                assert!(c.accumulate_gradient(VehicleId::new(vehicle).unwrap(), 0, 2, &[0.5; 8]));
            }
            let ahead = variant == "set";
            assert_eq!(
                c.learner().adam().step_count(),
                1 + u64::from(ahead),
                "{variant}"
            );
            c.coordinate(0, 3, &views);
            assert_eq!(
                c.learner().adam().step_count(),
                2,
                "{variant}: one per decision step"
            );
            assert_eq!((c.learner().applied(), c.learner().dropped()), (4, 0));
        }
    }

    /// Observations encoded as they arrive give the actions of encoding them all in the
    /// decision step, and a silent UAV's stale one is reused, then re-encoded after an
    /// Adam step.
    #[test]
    fn observations_encoded_on_arrival_give_the_decision_steps_actions() {
        let mut ahead = coordinator("set", 3);
        let mut plain = coordinator("set", 3);
        let team = [obs(0, 0), obs(1, 0), obs(2, 0)];
        let views: Vec<(VehicleId, &Observation)> = team.iter().map(|o| (o.vehicle, o)).collect();
        for o in &team[..2] {
            ahead.observed(o.vehicle, o);
        }
        ahead.prepare();
        ahead.observed(team[2].vehicle, &team[2]);
        assert_eq!(
            ahead.coordinate(0, 0, &views),
            plain.coordinate(0, 0, &views)
        );
        // step 1: vehicle 1 silent (its step-0 observation stands); gradients for step 0
        // complete, so the parameters move before the new observations arrive
        let step1 = [obs(0, 1), obs(2, 1)];
        for c in [&mut ahead, &mut plain] {
            for v in 0..3 {
                assert!(c.accumulate_gradient(VehicleId::new(v).unwrap(), 0, 0, &[0.3; 8]));
            }
        }
        for o in &step1 {
            ahead.observed(o.vehicle, o);
        }
        ahead.prepare();
        let views = [
            (step1[0].vehicle, &step1[0]),
            (team[1].vehicle, &team[1]),
            (step1[1].vehicle, &step1[1]),
        ];
        assert_eq!(
            ahead.coordinate(0, 1, &views),
            plain.coordinate(0, 1, &views)
        );
        assert_eq!(
            ahead.learner().policy(),
            plain.learner().policy(),
            "the same Adam step"
        );
    }

    #[test]
    fn an_observation_of_another_layout_counts_as_unheard() {
        let mut c = coordinator("set", 2);
        let mut odd = obs(0, 0);
        odd.scalars.push(0.5);
        let actions = c.coordinate(0, 0, &[(odd.vehicle, &odd)]);
        assert_eq!(actions.len(), 1);
        assert_eq!(c.rejected().0, 1);
    }
}
