//! [`CpLearner`]: the CP's half of HMAAC.

use std::collections::VecDeque;

use rand::Rng;

use crate::adam::Adam;
use crate::checkpoint::LoadEntry;
use crate::config::NetConfig;
use crate::high_level::{HighLevelPolicy, HighLevelTape};
use crate::network::{Gradients, Network};

/// Identifies one CP decision step: `(episode, step)`.
pub type StepKey = (u64, u32);

/// Steps whose forward tapes the CP keeps by default (`cache_window_steps`).
pub const DEFAULT_CACHE_WINDOW_STEPS: usize = 8;

#[derive(Debug, Clone)]
struct Cached {
    key: StepKey,
    agents: usize,
    tape: HighLevelTape,
}

/// The CP learner: `mu_h` (flat or set, from [`NetConfig::high_level`]), its Adam, and the
/// forward tapes of the last `window` steps.
///
/// **Gradient application: never waits for all UAVs.** Each gradient that arrives for a cached
/// step is back-propagated alone (its UAV's rows of `dL/da_c` are `-g_i`, the others zero):
/// [`Self::apply_gradient`] steps Adam at once; [`Self::accumulate_gradient`] + [`Self::step`]
/// sum whatever arrived in one delivery round and take one Adam step on the sum (what
/// `lab train` does: one step per CP decision step, however many UAVs got through). The CP
/// never waits for UAVs that may never be heard from again. A tape
/// holds the activations of the forward pass of its step; backpropagation uses the current
/// parameters, so a gradient that arrives after other steps were applied is slightly stale
/// (the usual delayed-gradient approximation).
#[derive(Debug, Clone)]
pub struct CpLearner {
    policy: HighLevelPolicy,
    adam: Adam,
    grads: Gradients,
    window: usize,
    cache: VecDeque<Cached>,
    spare: Vec<HighLevelTape>,
    obs_dim: usize,
    coord_dim: usize,
    input: Vec<f32>,
    d_coord: Vec<f32>,
    applied: u64,
    dropped: u64,
    pending: u64,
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
            policy,
            window: window.max(1),
            cache: VecDeque::new(),
            spare: Vec::new(),
            obs_dim,
            coord_dim: config.coord_dim,
            input: Vec::new(),
            d_coord: Vec::new(),
            applied: 0,
            dropped: 0,
            pending: 0,
        }
    }

    /// `mu_h`.
    pub fn policy(&self) -> &HighLevelPolicy {
        &self.policy
    }
    /// `mu_h`, mutable (checkpoint loading).
    pub fn policy_mut(&mut self) -> &mut HighLevelPolicy {
        &mut self.policy
    }
    /// Its optimiser.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }
    /// A checkpoint entry that loads `mu_h` (and, with `optimizer`, its Adam state) from the
    /// network called `name`.
    pub fn load_entry<'a>(&'a mut self, name: &'a str, optimizer: bool) -> LoadEntry<'a> {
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
    /// Gradients applied so far.
    pub fn applied(&self) -> u64 {
        self.applied
    }
    /// Gradients refused because their step had left the window (or was never coordinated).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// `a_c,i` for every UAV from `observations` (one per UAV, the CP's latest, stale for
    /// silent UAVs), and caches the forward tape under `key` (evicting the oldest beyond the
    /// window; a repeated key replaces its entry).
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
        if let Some(at) = self.cache.iter().position(|c| c.key == key) {
            let old = self.cache.remove(at).expect("position is in range");
            self.spare.push(old.tape);
        }
        while self.cache.len() >= self.window {
            let old = self.cache.pop_front().expect("window is at least 1");
            self.spare.push(old.tape);
        }
        let mut tape = self.spare.pop().unwrap_or_default();
        let out = self.policy.forward(&self.input, 1, agents, &mut tape);
        let result = out
            .chunks_exact(self.coord_dim)
            .map(<[f32]>::to_vec)
            .collect();
        self.cache.push_back(Cached { key, agents, tape });
        result
    }

    /// Whether the tape of `key` is still cached.
    pub fn is_cached(&self, key: StepKey) -> bool {
        self.cache.iter().any(|c| c.key == key)
    }

    /// Eq. 5 on the CP: back-propagates `-dQ/da_c` (ascent on `Q_i`) through the tape of
    /// `key` for UAV `uav`'s output rows and takes one Adam step. `false` (and counted as
    /// dropped) when `key` is no longer cached or `uav` was not part of that step.
    ///
    /// # Panics
    /// If `dq_dac` is not `k` wide.
    pub fn apply_gradient(&mut self, key: StepKey, uav: usize, dq_dac: &[f32]) -> bool {
        let ok = self.accumulate_gradient(key, uav, dq_dac);
        self.step();
        ok
    }

    /// [`Self::apply_gradient`] without the Adam step: adds this UAV's `dL/dtheta_h` to the
    /// pending sum, for a caller that steps once per batch of arrivals ([`Self::step`]).
    /// Same refusal rules.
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
        self.d_coord.clear();
        self.d_coord.resize(entry.agents * k, 0.0);
        for (d, g) in self.d_coord[uav * k..(uav + 1) * k].iter_mut().zip(dq_dac) {
            *d = -g;
        }
        if self.pending == 0 {
            self.grads.zero();
        }
        self.policy
            .backward(&mut entry.tape, &self.d_coord, &mut self.grads);
        self.pending += 1;
        self.applied += 1;
        true
    }

    /// One Adam step on the sum of the gradients accumulated since the last step; `false` (no
    /// step) when nothing was accumulated.
    pub fn step(&mut self) -> bool {
        if self.pending == 0 {
            return false;
        }
        self.adam.step_network(&mut self.policy, &self.grads);
        self.pending = 0;
        true
    }
}
