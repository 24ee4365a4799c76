//! [`CpLearner`]: the CP's half of HMAAC.

use std::collections::VecDeque;

use rand::Rng;

use crate::adam::Adam;
use crate::checkpoint::LoadEntry;
use crate::config::NetConfig;
use crate::high_level::{HighLevelPolicy, HighLevelTape};
use crate::network::{Gradients, Network};
use crate::set_rows::SetRows;
use crate::step_protocol::StepKey;

/// Steps whose forward tapes the CP keeps by default (`cache_window_steps`).
pub const DEFAULT_CACHE_WINDOW_STEPS: usize = 8;

#[derive(Debug, Clone, Default)]
struct Cached {
    key: StepKey,
    agents: usize,
    tape: HighLevelTape,
    /// `dL/da_c [agents x k]` of the gradients accepted for this step and not yet
    /// back-propagated: `-g` in the rows of the UAVs that sent one (summed), zeros elsewhere.
    d_coord: Vec<f32>,
    /// Gradients summed into `d_coord` since its last backward pass.
    pending: u64,
    /// Which rows got one of them, and how many did.
    row_in: Vec<bool>,
    rows_in: usize,
    /// The slots of a [`CpLearner::coordinate_slots`] step (for its `record_slots`).
    order: Vec<usize>,
}

/// The CP learner: `mu_h` (flat or set, from [`NetConfig::high_level`]), its Adam, and the
/// forward tapes of the last `window` steps.
///
/// **Gradient application: never waits for all UAVs; one backward pass per step.** A gradient
/// that arrives for a cached step is only recorded ([`Self::accumulate_gradient`]: its UAV's row
/// of that step's `dL/da_c` gets `-g_i`, summed if the UAV sends two). [`Self::step`] then runs
/// one backward pass per cached step that received any, with every arrived UAV's row in one
/// `dL/da_c` (zeros for the others), and takes one Adam step on the sum. Backward is linear in
/// `dL/da_c`, so this is the sum of the per-UAV backward passes (a test holds it to 1e-6) at the
/// cost of one: a pass costs the same whatever number of rows are non-zero. The rule of both
/// the lab and the deployed CP is [`Self::decision_step`]: one Adam step on whatever arrived
/// since the last decision step, then the next `a_c` (one step per CP decision step, however
/// many UAVs got through). [`Self::apply_gradient`] is accumulate + step, for one gradient on
/// its own. The CP never waits for UAVs that may never be heard from again. A tape holds the
/// activations of the forward pass of its step; backpropagation uses the current parameters,
/// so a gradient that arrives after other steps were applied is slightly stale (the usual
/// delayed-gradient approximation). A step that leaves the window with gradients still pending
/// is back-propagated as it leaves, so an accepted gradient is always in the next Adam step.
#[derive(Debug, Clone)]
pub struct CpLearner {
    policy: HighLevelPolicy,
    adam: Adam,
    grads: Gradients,
    /// Whether `grads` holds backward passes since the last Adam step (else it is stale).
    grads_live: bool,
    window: usize,
    cache: VecDeque<Cached>,
    spare: Vec<Cached>,
    obs_dim: usize,
    coord_dim: usize,
    /// The leading values of `a_c` that are `mu_h`'s (all but the `coord_context` tail, which
    /// the CP fills from its team map and which gets no gradient).
    learned_dim: usize,
    input: Vec<f32>,
    /// Decision steps per Adam step ([`NetConfig::high_level_update_every`]).
    update_every: u64,
    /// Decision steps taken ([`Self::decision_step`]).
    decisions: u64,
    applied: u64,
    dropped: u64,
    pending: u64,
    /// Changes whenever `mu_h`'s parameters may have ([`Self::version`]).
    version: u64,
    /// The next decision step's Adam step was taken early ([`Self::step_ahead`]).
    stepped_ahead: bool,
}

/// Back-propagates `entry`'s pending `dL/da_c` into `grads` (zeroing `grads` first when it holds
/// nothing since the last Adam step), then clears the pending rows.
fn flush(policy: &HighLevelPolicy, grads: &mut Gradients, live: &mut bool, entry: &mut Cached) {
    if entry.pending == 0 {
        return;
    }
    if !*live {
        grads.zero();
        *live = true;
    }
    policy.backward(&mut entry.tape, &entry.d_coord, grads);
    entry.d_coord.fill(0.0);
    entry.pending = 0;
    entry.row_in.fill(false);
    entry.rows_in = 0;
}

impl CpLearner {
    /// A CP learner for `agents` UAVs (fixes N for the flat variant) with `obs_dim`
    /// observations, caching the tapes of `window` steps (at least 1).
    pub fn new<R: Rng + ?Sized>(
        config: &NetConfig,
        obs_dim: usize,
        agents: usize,
        window: usize,
        rng: &mut R,
    ) -> Self {
        let policy = config.build_high_level(obs_dim, agents, rng);
        Self {
            adam: Adam::for_network(config.high_level_adam, &policy),
            grads: policy.zero_gradients(),
            grads_live: false,
            policy,
            window: window.max(1),
            cache: VecDeque::new(),
            spare: Vec::new(),
            obs_dim,
            coord_dim: config.coord_dim,
            learned_dim: config.coord_dim - config.coord_context.dims(),
            input: Vec::new(),
            update_every: config.high_level_update_every.max(1) as u64,
            decisions: 0,
            applied: 0,
            dropped: 0,
            pending: 0,
            version: 0,
            stepped_ahead: false,
        }
    }

    /// Routes the set policy's products through `route` ([`crate::Route::Rows`]: no gemm, so
    /// a decision step, its backward and the slots' encoding allocate nothing); the flat policy
    /// keeps its route. Changes no parameter.
    pub fn set_route(&mut self, route: crate::Route) {
        if let HighLevelPolicy::Set(p) = &mut self.policy {
            p.set_route(route);
        }
    }

    /// A number that changes whenever `mu_h`'s parameters may have changed (an Adam step, a
    /// mutable borrow of the policy, a checkpoint entry): encodings made under another version
    /// are stale.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// `mu_h`.
    pub fn policy(&self) -> &HighLevelPolicy {
        &self.policy
    }
    /// `mu_h`, mutable (checkpoint loading).
    pub fn policy_mut(&mut self) -> &mut HighLevelPolicy {
        self.version += 1;
        &mut self.policy
    }
    /// Its optimiser.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }
    /// A checkpoint entry that loads `mu_h` (and, with `optimizer`, its Adam state) from the
    /// network called `name`.
    pub fn load_entry<'a>(&'a mut self, name: &'a str, optimizer: bool) -> LoadEntry<'a> {
        self.version += 1;
        LoadEntry {
            name,
            network: &mut self.policy,
            optimizer: optimizer.then_some(&mut self.adam),
        }
    }
    /// Coordination width `k`.
    pub fn coord_dim(&self) -> usize {
        self.coord_dim
    }
    /// Gradients accepted so far (each in the Adam step that follows its acceptance).
    pub fn applied(&self) -> u64 {
        self.applied
    }
    /// Gradients refused because their step had left the window (or was never coordinated).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Gradients accepted since the last Adam step (waiting for [`Self::step`]).
    pub fn pending(&self) -> u64 {
        self.pending
    }

    /// The CP's decision step, the one rule of the lab and the deployed CP: [`Self::step`] (one
    /// Adam step on the gradients accepted since the last one, if any) at every
    /// `high_level_update_every`-th decision step (every step by default), then
    /// [`Self::coordinate`] for `key`. Between Adam steps accepted gradients wait in their
    /// steps' rows (or, for steps that left the window, already back-propagated), so none is
    /// lost and each enters exactly one Adam step.
    ///
    /// # Panics
    /// As [`Self::coordinate`].
    pub fn decision_step(&mut self, key: StepKey, observations: &[&[f32]]) -> Vec<Vec<f32>> {
        self.begin_decision();
        self.coordinate(key, observations)
    }

    /// The first half of [`Self::decision_step`]: its Adam step (at every
    /// `high_level_update_every`-th decision step), unless [`Self::step_ahead`] already took it.
    /// An owner that encodes observations ahead ([`Self::coordinate_slots`]) calls this, then
    /// re-encodes what the step made stale, then coordinates.
    pub fn begin_decision(&mut self) {
        self.decisions += 1;
        if self.decisions.is_multiple_of(self.update_every)
            && !std::mem::take(&mut self.stepped_ahead)
        {
            self.step();
        }
    }

    /// Takes the next decision step's Adam step now, on the gradients accepted so far, when
    /// that decision step would take one and it was not taken already; `true` if a step was
    /// taken (the parameters changed). The deployed CP calls it when a step's last gradient
    /// is in ([`Self::flush_if_complete`]), so the parameters are final before the next
    /// step's observations arrive and can be encoded as they come. Still one Adam step per
    /// decision step: the next [`Self::begin_decision`] skips its own; gradients accepted in
    /// between wait for the following one (as any that arrive after a decision step do).
    pub fn step_ahead(&mut self) -> bool {
        if self.stepped_ahead || !(self.decisions + 1).is_multiple_of(self.update_every) {
            return false;
        }
        self.stepped_ahead = self.step();
        self.stepped_ahead
    }

    /// Empty per-UAV encodings for `slots` UAVs, for [`Self::coordinate_slots`]; `None` for the
    /// flat policy (which has no per-UAV half).
    pub fn set_rows(&self, slots: usize) -> Option<SetRows> {
        match &self.policy {
            HighLevelPolicy::Set(p) => Some(SetRows::new(p, slots)),
            HighLevelPolicy::Flat(_) => None,
        }
    }

    /// Encodes `slots` of `rows` with the current parameters ([`SetPolicy::encode_slots`]).
    ///
    /// # Panics
    /// For the flat policy, or as [`SetPolicy::encode_slots`].
    ///
    /// [`SetPolicy::encode_slots`]: crate::SetPolicy::encode_slots
    pub fn encode_slots(&self, rows: &mut SetRows, slots: &[usize]) {
        match &self.policy {
            HighLevelPolicy::Set(p) => p.encode_slots(rows, slots),
            HighLevelPolicy::Flat(_) => panic!("the flat high-level policy has no per-UAV slots"),
        }
    }

    /// [`Self::coordinate`] for the set policy from encoded slots: UAV `i` is slot `order[i]`
    /// of `rows`, every one encoded with the current parameters (after [`Self::begin_decision`]);
    /// the same actions as [`Self::coordinate`] on those observations. The step's tape is
    /// complete, and its gradients can be applied, once [`Self::record_slots`] has run (on the
    /// same `rows`, before they change): the owner calls it after sending the actions.
    ///
    /// # Panics
    /// For the flat policy, if `order` is empty, or as [`SetPolicy::forward_slots`].
    ///
    /// [`SetPolicy::forward_slots`]: crate::SetPolicy::forward_slots
    pub fn coordinate_slots(
        &mut self,
        key: StepKey,
        rows: &SetRows,
        order: &[usize],
    ) -> Vec<Vec<f32>> {
        let mut out = Vec::new();
        self.coordinate_slots_into(key, rows, order, &mut out);
        out
    }

    /// [`Self::coordinate_slots`] into `out`, one row per UAV, reusing its vectors (no
    /// allocation once they are there).
    ///
    /// # Panics
    /// As [`Self::coordinate_slots`].
    pub fn coordinate_slots_into(
        &mut self,
        key: StepKey,
        rows: &SetRows,
        order: &[usize],
        out: &mut Vec<Vec<f32>>,
    ) {
        assert!(
            matches!(self.policy, HighLevelPolicy::Set(_)),
            "the flat high-level policy has no per-UAV slots"
        );
        let mut entry = self.fresh_entry(key);
        let HighLevelPolicy::Set(policy) = &self.policy else {
            unreachable!("checked above");
        };
        let actions = policy.forward_slots(rows, order, &mut entry.tape.set);
        out.resize_with(order.len(), Vec::new);
        for (row, action) in out.iter_mut().zip(actions.chunks_exact(self.coord_dim)) {
            row.clear();
            row.extend_from_slice(action);
        }
        entry.order.clear();
        entry.order.extend_from_slice(order);
        self.cache_entry(entry, key, order.len());
    }

    /// Completes the tape of the last [`Self::coordinate_slots`] from `rows` (unchanged since):
    /// the slots' encoder rows copied in ([`SetPolicy::record_slots`]); nothing when that tape
    /// is complete already.
    ///
    /// [`SetPolicy::record_slots`]: crate::SetPolicy::record_slots
    pub fn record_slots(&mut self, rows: &SetRows) {
        let (HighLevelPolicy::Set(policy), Some(entry)) = (&self.policy, self.cache.back_mut())
        else {
            return;
        };
        if entry.tape.set.unrecorded {
            policy.record_slots(rows, &entry.order, &mut entry.tape.set);
        }
    }

    /// A cleared entry for step `key`: an earlier entry of the same key and those beyond the
    /// window are retired first.
    fn fresh_entry(&mut self, key: StepKey) -> Cached {
        if let Some(at) = self.cache.iter().position(|c| c.key == key) {
            let old = self.cache.remove(at).expect("position is in range");
            self.retire(old);
        }
        while self.cache.len() >= self.window {
            let old = self.cache.pop_front().expect("window is at least 1");
            self.retire(old);
        }
        self.spare.pop().unwrap_or_default()
    }

    /// Caches `entry` (its tape just recorded) as step `key` of `agents` UAVs.
    fn cache_entry(&mut self, mut entry: Cached, key: StepKey, agents: usize) {
        entry.key = key;
        entry.agents = agents;
        entry.d_coord.clear();
        entry.d_coord.resize(agents * self.coord_dim, 0.0);
        entry.pending = 0;
        entry.row_in.clear();
        entry.row_in.resize(agents, false);
        entry.rows_in = 0;
        self.cache.push_back(entry);
    }

    /// `a_c,i` for every UAV from `observations` (one per UAV, the CP's latest, stale for
    /// silent UAVs), and caches the forward tape under `key` (evicting the oldest beyond the
    /// window; a repeated key replaces its entry; gradients still pending for an entry that
    /// goes are back-propagated first, for the next [`Self::step`]).
    ///
    /// # Panics
    /// If an observation is not `obs_dim` wide, or (flat) the count differs from N.
    pub fn coordinate(&mut self, key: StepKey, observations: &[&[f32]]) -> Vec<Vec<f32>> {
        let agents = observations.len();
        self.input.clear();
        for o in observations {
            assert_eq!(
                o.len(),
                self.obs_dim,
                "CP observation must be {} wide",
                self.obs_dim
            );
            self.input.extend_from_slice(o);
        }
        let mut entry = self.fresh_entry(key);
        let out = self.policy.forward(&self.input, 1, agents, &mut entry.tape);
        let result = out
            .chunks_exact(self.coord_dim)
            .map(<[f32]>::to_vec)
            .collect();
        self.cache_entry(entry, key, agents);
        result
    }

    /// An entry leaving the cache: its pending gradients into `grads`, its buffers to `spare`.
    fn retire(&mut self, mut entry: Cached) {
        flush(
            &self.policy,
            &mut self.grads,
            &mut self.grads_live,
            &mut entry,
        );
        self.spare.push(entry);
    }

    /// Whether the tape of `key` is still cached.
    pub fn is_cached(&self, key: StepKey) -> bool {
        self.cache.iter().any(|c| c.key == key)
    }

    /// Eq. 5 on the CP for one gradient on its own: [`Self::accumulate_gradient`] then
    /// [`Self::step`] (with any other pending gradients, one Adam step). `false` (and counted
    /// as dropped) when `key` is no longer cached or `uav` was not part of that step.
    ///
    /// # Panics
    /// If `dq_dac` is not `k` wide.
    pub fn apply_gradient(&mut self, key: StepKey, uav: usize, dq_dac: &[f32]) -> bool {
        let ok = self.accumulate_gradient(key, uav, dq_dac);
        self.step();
        ok
    }

    /// Records UAV `uav`'s `dQ/da_c` for step `key`: its row of that step's `dL/da_c` gets
    /// `-dq_dac` (ascent on `Q_i`; summed with an earlier one of the same UAV and step), but
    /// for the `coord_context` tail, which the CP fills itself (no gradient to `mu_h` there). No
    /// backward pass here: [`Self::step`] runs one per step with pending rows. `false` (and
    /// counted as dropped) when `key` is no longer cached or `uav` was not part of that step.
    ///
    /// # Panics
    /// If `dq_dac` is not `k` wide.
    pub fn accumulate_gradient(&mut self, key: StepKey, uav: usize, dq_dac: &[f32]) -> bool {
        assert_eq!(
            dq_dac.len(),
            self.coord_dim,
            "dQ/da_c must be {} wide",
            self.coord_dim
        );
        let Some(entry) = self.cache.iter_mut().find(|c| c.key == key) else {
            self.dropped += 1;
            return false;
        };
        if uav >= entry.agents {
            self.dropped += 1;
            return false;
        }
        let k = self.coord_dim;
        // the context tail is not mu_h's output: its gradient stops here
        let learned = &dq_dac[..self.learned_dim];
        for (d, g) in entry.d_coord[uav * k..uav * k + self.learned_dim]
            .iter_mut()
            .zip(learned)
        {
            *d -= g;
        }
        entry.pending += 1;
        if !std::mem::replace(&mut entry.row_in[uav], true) {
            entry.rows_in += 1;
        }
        self.pending += 1;
        self.applied += 1;
        true
    }

    /// The backward pass of step `key` now, if every UAV (row) of that step has a gradient pending
    /// (the deployed CP calls it as gradients arrive, so the pass runs in the idle time between
    /// decision steps instead of inside the next one); the Adam step stays with [`Self::step`].
    /// The sum that Adam step sees is the same up to floating-point order (backward is linear in
    /// the rows it is given). `false` when the step is not cached or not complete.
    pub fn flush_if_complete(&mut self, key: StepKey) -> bool {
        let Some(entry) = self.cache.iter_mut().find(|c| c.key == key) else {
            return false;
        };
        if entry.pending == 0 || entry.rows_in < entry.agents {
            return false;
        }
        flush(&self.policy, &mut self.grads, &mut self.grads_live, entry);
        true
    }

    /// One backward pass per cached step with pending gradients (all its UAVs' rows at once),
    /// then one Adam step on the sum; `false` (no step) when nothing was accepted since the last
    /// step.
    pub fn step(&mut self) -> bool {
        if self.pending == 0 {
            return false;
        }
        for entry in &mut self.cache {
            flush(&self.policy, &mut self.grads, &mut self.grads_live, entry);
        }
        if self.grads_live {
            self.adam.step_network(&mut self.policy, &self.grads);
            self.version += 1;
        }
        self.grads_live = false;
        self.pending = 0;
        true
    }
}
