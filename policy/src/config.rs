//! The learners' network and optimisation settings: a `[policy]`-style table, read as
//! [`RawNetConfig`] and checked once by [`Validate`] into [`NetConfig`]. Missing keys take the
//! defaults below (the paper's where it gives them); an invalid value is an error naming the key.
//!
//! ```toml
//! actor_hidden = [256, 256, 256]        # actor hidden widths; 1..=8 layers of 1..=4096
//! critic_state_hidden = [64]            # critic state branch; 1..=4 layers of 1..=4096
//! critic_action_hidden = [64]           # critic action branch; 1..=4 layers of 1..=4096
//! critic_hidden = [256]                 # critic trunk after the concatenation; 1..=8 layers of 1..=4096
//! high_level = "flat"                   # "flat" (paper, fixed N) or "set" (any N)
//! high_level_hidden = [256, 256, 256]   # flat mu_h hidden widths; 1..=8 layers of 1..=4096
//! set_encoder_hidden = [256, 256]       # set mu_h encoder phi (last = embedding); 1..=8 layers of 1..=4096
//! set_head_hidden = [256]               # set mu_h head rho hidden widths; 0..=8 layers of 1..=4096
//! coord_dim = 8                         # k, coordination values per UAV; 1..=64
//! coord_context = "none"                # "none" (a_c is mu_h's, the paper) or "team_map" (the
//!                                       # last 8 of the k values are the CP's directions to the
//!                                       # team's unexplored cells, task::team_context; k > 8)
//! share_team_map = false                # HMAAC: the CP sends its team map (from the observations
//!                                       # that reach it) down with every a_c, and a UAV's explored
//!                                       # channel shows its own map merged with every team map it
//!                                       # received this episode (false: its own map, the paper)
//! actor_lr = 1e-3                       # paper; 1e-7..=1
//! critic_lr = 1e-3                      # the paper's 5e-3 diverged here (see below); 1e-7..=1
//! high_level_lr = 1e-3                  # 1e-7..=1
//! adam_beta1 = 0.9                      # 0..=0.999999
//! adam_beta2 = 0.999                    # 0..=0.999999
//! adam_eps = 1e-8                       # 1e-12..=1
//! max_grad_norm = 1.0                   # global gradient-norm clip of every Adam step; 1e-6..=1e6
//!                                       # (1e6 is practically off; the paper has none)
//! gamma = 0.95                          # discount; 0..=1
//! tau = 0.01                            # soft target update rate; 1e-6..=1
//! ou_theta = 0.15                       # OU mean reversion, 1/s; 0..=10, ou_theta * ou_dt <= 1
//! ou_sigma = 0.2                        # OU diffusion; 0..=10
//! ou_dt = 1.0                           # OU time step, s (the decision period); 1e-4..=10
//! replay_capacity = 100000              # transitions per UAV; 1..=10000000, >= batch_size
//! batch_size = 128                      # minibatch; 1..=65536
//! actor_head = "tanh"                   # "tanh" (continuous [-1,1]^3) or "gumbel" (discrete)
//! discrete_actions = 9                  # actions of the gumbel head; 2..=1024
//! discrete_hold = true                  # gumbel head: move 0 is hold (else every move flies)
//! entropy_bonus = 0.0                   # gumbel head: weight of the policy's entropy in the actor
//!                                       # loss (keeps the categorical policy from collapsing); 0..=10
//! discrete_sample = false               # gumbel head, frozen (eval, deployed): sample the move from
//!                                       # the policy's softmax (seeded) instead of its argmax
//! discrete_sample_temperature = 1.0     # ... from softmax(logits / T); 0.01..=100 (not hashed)
//! gumbel_temperature = 1.0              # 1e-3..=100
//! gumbel_hard = true                    # straight-through one-hot samples
//! discrete_actor_gradient = "straight_through"  # HMAAC training, gumbel head: the actor step's
//!                                       # gradient: "straight_through" (Q at one Gumbel-softmax
//!                                       # sample, the paper's) or "expected" (of sum_k pi_k Q(o, k)
//!                                       # over every move: no sampling noise)
//! actor_final_init = 3e-3               # U(-x, x) for the actor's and mu_h's last layer; 1e-6..=1
//! critic_final_init = 3e-3              # U(-x, x) for the critic's last layer; 1e-6..=1
//! actor_preact_l2 = 1e-3                # weight of mean(z^2) over the actor head's pre-activations
//!                                       # in the actor loss (MADDPG's regulariser; keeps tanh out of
//!                                       # saturation); 0..=10, 0 = off
//! reward_scale = 0.01                   # rewards are multiplied by this before they enter a replay
//!                                       # buffer or a return (so values are in units of one paper
//!                                       # collision, -100); 1e-6..=1e6
//! explore_epsilon = 0.0                 # DDPG learners: probability that an exploring step takes a
//!                                       # uniform random action instead of actor + OU; 0..=1
//! target_noise = 0.0                    # DDPG learners: std of the Gaussian added to the target
//!                                       # actor's action in the TD target (TD3's smoothing); 0..=1
//! target_noise_clip = 0.5               # that noise is clipped to +-this; 0..=1
//! policy_delay = 1                      # DDPG learners: actor and target updates every this many
//!                                       # critic updates (TD3's delay); 1..=16
//! share_uav_networks = false            # HMAAC and MAAC training: one actor, critic and replay
//!                                       # for all UAVs, fed by every UAV's transitions (each UAV
//!                                       # still flies its own copy); false = one learner per UAV
//!                                       # (paper)
//! n_step = 1                            # HMAAC training: steps per stored return (n-step TD
//!                                       # target with gamma^n; 1 = the paper's one-step); 1..=16
//! lr_decay_final = 1.0                  # HMAAC training: UAV learning rates fall linearly to this
//!                                       # fraction at the last episode (1 = constant); 0..=1
//! twin_critics = false                  # HMAAC and MAAC training: a second critic, the TD target
//!                                       # from the smaller target Q (TD3's clipped double Q)
//! shaping_unexplored = 0.0              # training: potential-based shaping toward the nearest
//!                                       # cell unexplored in the UAV's own map, reward units per
//!                                       # cell (task::shaping); 0..=100, 0 = off (paper)
//! shaping_map = "own"                   # training: the map that shaping's "unexplored" reads:
//!                                       # "own" (the UAV's own map) or "team" (the team's, which
//!                                       # the paper's reward pays for)
//! updates_per_step = 1.0                # HMAAC and MAAC training: learner updates per decision
//!                                       # step (per UAV when not shared, per team step when shared;
//!                                       # MAAC's own learners per step they store); fractions
//!                                       # accumulate (0.25 = one update every 4 steps); 0.01..=64
//! high_level_update_every = 1          # HMAAC training: the CP takes one Adam step on mu_h every
//!                                       # this many decision steps, on the gradients accepted
//!                                       # since the last (1 = every step, Algorithm 1); 1..=64
//! reinforce_log_std_init = -0.5         # REINFORCE: initial log std of the Gaussian policy; -5..=1
//! reinforce_value_lr = 1e-3             # REINFORCE: value baseline learning rate; 1e-7..=1
//! reinforce_epochs = 1                  # REINFORCE: gradient steps per finished episode; 1..=64
//! reinforce_policy_lr = 1e-3            # REINFORCE: the policy's learning rate (the shared Adam
//!                                       # keys otherwise); 1e-7..=1
//! reinforce_entropy_bonus = 0.0         # REINFORCE's categorical policy: weight of its mean
//!                                       # entropy in the loss (keeps it from collapsing); 0..=10
//! ```
//!
//! MAAC uses the same keys as HMAAC (its critic's action branch is `3 N` wide). REINFORCE uses
//! `actor_hidden` and `actor_lr` for the Gaussian mean and its log standard deviations, and
//! `critic_state_hidden` followed by `critic_hidden` (and `critic_final_init`) for its value
//! baseline `V(o)`; the keys `reinforce_*` are its own.

use rand::Rng;
use serde::{Deserialize, Serialize};
use settings::{InvalidValue, Validate, check_range};

use crate::activation::Activation;
use crate::actor::{Actor, ActorDims};
use crate::adam::AdamConfig;
use crate::critic::{Critic, CriticSizes};
use crate::dense::Init;
use crate::gaussian::{LOG_STD_MAX, LOG_STD_MIN};
use crate::gumbel::GumbelSoftmax;
use crate::high_level::{FlatPolicy, HighLevelPolicy, HighLevelVariant, SetPolicy};
use crate::noise::OuConfig;

/// Widest layer allowed.
pub const MAX_WIDTH: usize = 4096;
/// Most layers in one list.
pub const MAX_LAYERS: usize = 8;
/// Most layers in a critic branch.
pub const MAX_BRANCH_LAYERS: usize = 4;
/// Largest `coord_dim`.
pub const MAX_COORD_DIM: usize = 64;
/// Largest `replay_capacity`.
pub const MAX_REPLAY_CAPACITY: usize = 10_000_000;
/// Largest `batch_size`.
pub const MAX_BATCH_SIZE: usize = 65_536;
/// Largest `reinforce_epochs`.
pub const MAX_REINFORCE_EPOCHS: usize = 64;

/// The actor's output head, as written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActorHeadKind {
    /// Continuous actions through `tanh`.
    #[default]
    Tanh,
    /// Discrete actions through Gumbel-softmax.
    Gumbel,
}

/// How the HMAAC actor step of a discrete head gets its gradient (`discrete_actor_gradient`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiscreteActorGradient {
    /// The critic at one straight-through Gumbel-softmax sample of the logits, the soft
    /// gradient back to them (the paper's Gumbel-softmax).
    #[default]
    StraightThrough,
    /// The exact gradient of `sum_k pi_k(o, a_c) Q(o, e_k)`, the critic's value of every move
    /// weighted by the policy's softmax: one critic pass over the `K` moves and no sampling
    /// noise (the expected policy gradient of discrete actor-critics).
    Expected,
}

/// Which explored map the shaping's nearest unexplored cell is looked up in (`shaping_map`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapingMap {
    /// The UAV's own map: a cell a teammate explored still pulls.
    #[default]
    Own,
    /// The team's map, the one the paper's +1 per cell is paid from: only cells nobody has
    /// explored pull.
    Team,
}

/// What the CP writes into the tail of each `a_c` besides `mu_h` (`coord_context`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CoordContext {
    /// Every value of `a_c` is `mu_h`'s (the paper).
    #[default]
    None,
    /// The last [`TEAM_MAP_CONTEXT_DIMS`] values are the CP's directions to the unexplored
    /// cells of the team map it keeps from the observations that reach it
    /// (`task::team_context`); `mu_h` gets no gradient for them.
    TeamMap,
}

/// Values of `a_c` that `coord_context = "team_map"` fills (`task::team_context::CONTEXT_DIMS`).
pub const TEAM_MAP_CONTEXT_DIMS: usize = 8;

impl CoordContext {
    /// The values of `a_c` the CP fills, at its end.
    pub fn dims(self) -> usize {
        match self {
            CoordContext::None => 0,
            CoordContext::TeamMap => TEAM_MAP_CONTEXT_DIMS,
        }
    }
}

/// The actor's output head, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActorHead {
    /// `a in [-1, 1]^action_dim` through `tanh`.
    Tanh,
    /// `actions` logits sampled through Gumbel-softmax.
    Gumbel {
        /// Number of discrete actions.
        actions: usize,
        /// Whether move 0 is hold ([`crate::discrete`]); without it every move flies.
        hold: bool,
        /// Frozen, the move is sampled from the categorical policy (else its argmax).
        sample: bool,
        /// Temperature and straight-through setting.
        softmax: GumbelSoftmax,
    },
}

impl ActorHead {
    /// Width of the actor's last layer for a continuous action of `continuous_dim`.
    pub fn output_dim(&self, continuous_dim: usize) -> usize {
        match self {
            Self::Tanh => continuous_dim,
            Self::Gumbel { actions, .. } => *actions,
        }
    }
}

/// The network and optimisation table as written (every key optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawNetConfig {
    /// Actor hidden widths, `1..=8` layers of `1..=4096`. Default `[256, 256, 256]` (paper).
    pub actor_hidden: Vec<usize>,
    /// Critic state-branch widths, `1..=4` layers. Default `[64]` (paper).
    pub critic_state_hidden: Vec<usize>,
    /// Critic action-branch widths, `1..=4` layers. Default `[64]` (paper).
    pub critic_action_hidden: Vec<usize>,
    /// Critic trunk widths after the concatenation, `1..=8` layers. Default `[256]` (paper).
    pub critic_hidden: Vec<usize>,
    /// `"flat"` or `"set"`. Default `"flat"` (paper).
    pub high_level: HighLevelVariant,
    /// Flat mu_h hidden widths, `1..=8` layers. Default `[256, 256, 256]` (paper).
    pub high_level_hidden: Vec<usize>,
    /// Set mu_h encoder widths (the last is the embedding), `1..=8` layers. Default `[256, 256]`.
    pub set_encoder_hidden: Vec<usize>,
    /// Set mu_h head hidden widths, `0..=8` layers. Default `[256]`.
    pub set_head_hidden: Vec<usize>,
    /// Coordination values per UAV, `1..=64`. Default `8`.
    pub coord_dim: usize,
    /// `"none"` or `"team_map"` (the last 8 values of `a_c` are the CP's team-map directions;
    /// `coord_dim` must then exceed 8). Default `"none"` (the paper).
    pub coord_context: CoordContext,
    /// HMAAC: the CP's team map goes down with every `a_c` and the UAVs' explored channel shows
    /// their own map merged with the team maps they received. Default `false` (the paper).
    pub share_team_map: bool,
    /// Actor learning rate, `1e-7..=1`. Default `1e-3` (paper).
    pub actor_lr: f64,
    /// Critic learning rate, `1e-7..=1`. Default `1e-3`. The paper's `5e-3` diverged in our
    /// runs: with it (and no clipping) the HMAAC critic loss grew 15x over 80 episodes of 3 UAVs
    /// and the collisions with it; `1e-3` with `max_grad_norm = 1` kept it flat (docs/learning.md,
    /// "Training and evaluation").
    pub critic_lr: f64,
    /// High-level policy learning rate, `1e-7..=1`. Default `1e-3` (the actor's).
    pub high_level_lr: f64,
    /// Adam first-moment decay, `0..=0.999999`. Default `0.9`.
    pub adam_beta1: f64,
    /// Adam second-moment decay, `0..=0.999999`. Default `0.999`.
    pub adam_beta2: f64,
    /// Adam epsilon, `1e-12..=1`. Default `1e-8`.
    pub adam_eps: f64,
    /// Global gradient-norm clip of every Adam step, `1e-6..=1e6`. Default `1.0` (the paper has
    /// none; `1e6` is practically off).
    pub max_grad_norm: Option<f64>,
    /// Discount, `0..=1`. Default `0.95`.
    pub gamma: f64,
    /// Soft target update rate, `1e-6..=1`. Default `0.01`.
    pub tau: f64,
    /// OU mean reversion (1/s), `0..=10`, with `ou_theta * ou_dt <= 1`. Default `0.15`.
    pub ou_theta: f64,
    /// OU diffusion, `0..=10`. Default `0.2`.
    pub ou_sigma: f64,
    /// OU time step (s), `1e-4..=10`. Default `1.0` (one decision period).
    pub ou_dt: f64,
    /// Replay rows per UAV, `1..=10_000_000`, at least `batch_size`. Default `100_000`.
    pub replay_capacity: usize,
    /// Minibatch rows, `1..=65_536`. Default `128`.
    pub batch_size: usize,
    /// `"tanh"` or `"gumbel"`. Default `"tanh"`.
    pub actor_head: ActorHeadKind,
    /// Discrete actions of the Gumbel head, `2..=1024`. Default `9`.
    pub discrete_actions: usize,
    /// The Gumbel head's move 0 is hold (`policy::discrete`); `false`: every move flies at full
    /// speed. Default `true`.
    pub discrete_hold: bool,
    /// A frozen Gumbel head (evaluation, deployed UAVs) samples its move from the policy's
    /// categorical distribution with a seeded RNG instead of taking the argmax. Default `false`.
    pub discrete_sample: bool,
    /// The temperature `T` of that sampling: the move is drawn from `softmax(logits / T)`,
    /// `0.01..=100`; below 1 the frozen policy takes its likelier moves more often. Only how a
    /// frozen policy acts, so checkpoints do not record it. Default `1`.
    pub discrete_sample_temperature: f64,
    /// Gumbel head: weight `alpha` of the entropy bonus `-alpha H(softmax(logits))` in the actor
    /// loss, `0..=10`. Default `0` (off).
    pub entropy_bonus: f64,
    /// Gumbel-softmax temperature, `1e-3..=100`. Default `1.0`.
    pub gumbel_temperature: f64,
    /// Straight-through (one-hot) Gumbel samples. Default `true`.
    pub gumbel_hard: bool,
    /// HMAAC training with the Gumbel head: `"straight_through"` (the critic at one Gumbel
    /// sample) or `"expected"` (the gradient of the policy-weighted value of every move; the
    /// CP's `dQ/da_c` likewise). MAAC always uses the straight-through gradient. Default
    /// `"straight_through"` (the paper).
    pub discrete_actor_gradient: DiscreteActorGradient,
    /// `U(-x, x)` for the last layer of the actor and of mu_h, `1e-6..=1`. Default `3e-3` (DDPG).
    pub actor_final_init: f64,
    /// `U(-x, x)` for the critic's last layer, `1e-6..=1`. Default `3e-3` (DDPG).
    pub critic_final_init: f64,
    /// Weight of `mean(z^2)` over the actor head's pre-activations `z` in the actor loss,
    /// `0..=10`. Default `1e-3` (MADDPG's): without it a tanh head saturates and its gradient
    /// vanishes, so a UAV pushing into a wall keeps pushing.
    pub actor_preact_l2: f64,
    /// Rewards are multiplied by this before they are stored, `1e-6..=1e6`. Default `0.01`: the
    /// critics learn values in units of one collision of the paper's reward (-100), which keeps
    /// their targets near 1 instead of in the thousands.
    pub reward_scale: f64,
    /// HMAAC and MAAC: probability, `0..=1`, that an exploring action is drawn uniformly from
    /// `[-1, 1]^3` instead of actor plus OU noise. Default `0`.
    pub explore_epsilon: f64,
    /// HMAAC and MAAC: standard deviation, `0..=1`, of the Gaussian noise added to the target
    /// actor's action in the TD target (TD3's target policy smoothing). Default `0` (off).
    pub target_noise: f64,
    /// The target noise is clipped to `±target_noise_clip`, `0..=1`. Default `0.5`.
    pub target_noise_clip: f64,
    /// HMAAC and MAAC: the actor and the targets are updated every `policy_delay`-th critic
    /// update, `1..=16` (TD3's delayed policy update). Default `1` (every update).
    pub policy_delay: usize,
    /// HMAAC and MAAC training: one actor, critic and replay shared by every UAV (fed by all
    /// UAVs' transitions; each UAV still flies its own copy, and HMAAC's fine-tunes it). MAAC's
    /// shared critic reads the team action with the storing UAV's block first
    /// ([`crate::learner::own_block_first`]). Default `false` (the paper: one learner per UAV).
    pub share_uav_networks: bool,
    /// HMAAC and MAAC training: learner updates per decision step, `0.01..=64` (per UAV when
    /// not shared, per team step when shared; a MAAC UAV's own learner per step it stores, so
    /// a step skipped for a missing team action has none, as the paper's isolated UAV); fractions
    /// accumulate. Default `1` (the paper's Algorithm 1).
    pub updates_per_step: f64,
    /// HMAAC training: the CP's Adam step on `mu_h` comes every this many decision steps, on
    /// the sum of the gradients accepted since the last one, `1..=64` (the backward passes still
    /// run as the gradients arrive; only the optimiser step is spaced out). Default `1` (every
    /// step, the paper's Algorithm 1). Not part of the checkpoint hash (it shapes how `mu_h`
    /// learns, not its shape): a groundstation follows its own `[net]` (`lab swarm` passes it
    /// the lab's).
    pub high_level_update_every: usize,
    /// HMAAC training: steps per stored return, `1..=16`: a transition carries
    /// `r_t + gamma r_{t+1} + .. + gamma^(n-1) r_{t+n-1}` and bootstraps from step `t + n` with
    /// `gamma^n` (the last `n - 1` steps of an episode, which have no `n`-step successor, are not
    /// stored). Default `1` (the paper's one-step TD target, eqs. 6-7).
    pub n_step: usize,
    /// HMAAC training: the UAV learners' actor and critic learning rates fall linearly over the
    /// run, from `actor_lr` / `critic_lr` at the first episode to this fraction of them at the
    /// last, `0..=1`. Default `1` (constant, the paper).
    pub lr_decay_final: f64,
    /// HMAAC and MAAC training: a second critic with its own target, trained on the same minibatches;
    /// the TD target bootstraps from the smaller of the two target critics' values (TD3's
    /// clipped double Q, against the overestimation that drives a lone critic's values up).
    /// The actor ascends the first critic. Default `false` (the paper's one critic).
    pub twin_critics: bool,
    /// Training: weight of the potential-based shaping toward the nearest cell unexplored in
    /// the UAV's own map (`task::shaping`), paper reward units per cell, `0..=100`. Default `0`
    /// (off, the paper's reward).
    pub shaping_unexplored: f64,
    /// Training: the map the shaping reads, `"own"` or `"team"`. Default `"own"`.
    pub shaping_map: ShapingMap,
    /// REINFORCE: initial log standard deviation of every action dimension, `-5..=1` (the range
    /// the learned values are clamped to). Default `-0.5` (`sigma = 0.61`).
    pub reinforce_log_std_init: f64,
    /// REINFORCE: learning rate of the value baseline `V(o)`, `1e-7..=1`. Default `1e-3`.
    pub reinforce_value_lr: f64,
    /// REINFORCE: gradient steps (policy and value) per finished episode, `1..=64`. Default `1`.
    pub reinforce_epochs: usize,
    /// REINFORCE: learning rate of the policy (the mean and log standard deviations, or the
    /// categorical logits), `1e-7..=1`; the other Adam keys are the actor's. Default `1e-3`
    /// (`actor_lr`'s default, what REINFORCE used before the key existed). Training-only.
    pub reinforce_policy_lr: f64,
    /// REINFORCE's categorical policy: weight `alpha` of `-alpha mean H(pi)` in its loss,
    /// `0..=10`. Default `0`. Training-only.
    pub reinforce_entropy_bonus: f64,
}

impl Default for RawNetConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![256, 256, 256],
            critic_state_hidden: vec![64],
            critic_action_hidden: vec![64],
            critic_hidden: vec![256],
            high_level: HighLevelVariant::Flat,
            high_level_hidden: vec![256, 256, 256],
            set_encoder_hidden: vec![256, 256],
            set_head_hidden: vec![256],
            coord_dim: 8,
            coord_context: CoordContext::None,
            share_team_map: false,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            high_level_lr: 1e-3,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            max_grad_norm: Some(1.0),
            gamma: 0.95,
            tau: 0.01,
            ou_theta: 0.15,
            ou_sigma: 0.2,
            ou_dt: 1.0,
            replay_capacity: 100_000,
            batch_size: 128,
            actor_head: ActorHeadKind::Tanh,
            discrete_actions: 9,
            discrete_hold: true,
            discrete_sample: false,
            discrete_sample_temperature: 1.0,
            entropy_bonus: 0.0,
            gumbel_temperature: 1.0,
            gumbel_hard: true,
            discrete_actor_gradient: DiscreteActorGradient::StraightThrough,
            actor_final_init: 3e-3,
            critic_final_init: 3e-3,
            actor_preact_l2: 1e-3,
            reward_scale: 0.01,
            explore_epsilon: 0.0,
            target_noise: 0.0,
            target_noise_clip: 0.5,
            policy_delay: 1,
            share_uav_networks: false,
            updates_per_step: 1.0,
            high_level_update_every: 1,
            n_step: 1,
            lr_decay_final: 1.0,
            twin_critics: false,
            shaping_unexplored: 0.0,
            shaping_map: ShapingMap::Own,
            reinforce_log_std_init: -0.5,
            reinforce_value_lr: 1e-3,
            reinforce_epochs: 1,
            reinforce_policy_lr: 1e-3,
            reinforce_entropy_bonus: 0.0,
        }
    }
}

/// The checked network and optimisation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct NetConfig {
    /// Actor hidden widths.
    pub actor_hidden: Vec<usize>,
    /// Critic state-branch widths.
    pub critic_state_hidden: Vec<usize>,
    /// Critic action-branch widths.
    pub critic_action_hidden: Vec<usize>,
    /// Critic trunk widths.
    pub critic_hidden: Vec<usize>,
    /// Flat or set mu_h.
    pub high_level: HighLevelVariant,
    /// Flat mu_h hidden widths.
    pub high_level_hidden: Vec<usize>,
    /// Set mu_h encoder widths.
    pub set_encoder_hidden: Vec<usize>,
    /// Set mu_h head hidden widths.
    pub set_head_hidden: Vec<usize>,
    /// `k`.
    pub coord_dim: usize,
    /// The tail of `a_c` the CP fills itself.
    pub coord_context: CoordContext,
    /// The CP's team map goes down with `a_c`, into the UAVs' explored channel.
    pub share_team_map: bool,
    /// Actor optimiser.
    pub actor_adam: AdamConfig,
    /// Critic optimiser.
    pub critic_adam: AdamConfig,
    /// High-level optimiser.
    pub high_level_adam: AdamConfig,
    /// Discount.
    pub gamma: f32,
    /// Soft target update rate.
    pub tau: f32,
    /// Exploration noise.
    pub ou: OuConfig,
    /// Replay rows per UAV.
    pub replay_capacity: usize,
    /// Minibatch rows.
    pub batch_size: usize,
    /// The actor's output head.
    pub actor_head: ActorHead,
    /// The temperature a sampling frozen Gumbel head draws its moves at (`discrete_sample`).
    pub discrete_sample_temperature: f32,
    /// Last-layer init of the actor and mu_h.
    pub actor_final_init: Init,
    /// Last-layer init of the critic.
    pub critic_final_init: Init,
    /// Weight of `mean(z^2)` over the actor head's pre-activations in the actor loss.
    pub actor_preact_l2: f32,
    /// Factor applied to rewards before they are stored in a replay buffer.
    pub reward_scale: f32,
    /// Probability of a uniform random exploring action (DDPG learners).
    pub explore_epsilon: f32,
    /// TD3 target policy smoothing (DDPG learners).
    pub target_smoothing: TargetSmoothing,
    /// Critic updates per actor and target update (DDPG learners).
    pub policy_delay: usize,
    /// One learner for all UAVs in training (HMAAC).
    pub share_uav_networks: bool,
    /// Learner updates per decision step (HMAAC training).
    pub updates_per_step: f32,
    /// Decision steps per Adam step of the CP's `mu_h` (HMAAC training).
    pub high_level_update_every: usize,
    /// Steps per stored return (HMAAC training).
    pub n_step: usize,
    /// Final fraction of the UAV learners' learning rates (HMAAC training).
    pub lr_decay_final: f32,
    /// A second critic and clipped double-Q targets (HMAAC and MAAC training).
    pub twin_critics: bool,
    /// The discrete actor step's gradient (HMAAC training).
    pub discrete_actor_gradient: DiscreteActorGradient,
    /// Weight of the shaping toward the unexplored area (training).
    pub shaping_unexplored: f32,
    /// The map the shaping reads (training).
    pub shaping_map: ShapingMap,
    /// Entropy bonus of the Gumbel head's actor loss.
    pub entropy_bonus: f32,
    /// REINFORCE: the policy's learning rate (its Adam is the actor's with this rate). Kept
    /// before the last field, so that the hash's text of a config without it is unchanged.
    pub reinforce_policy_lr: f32,
    /// REINFORCE's categorical policy: entropy bonus weight.
    pub reinforce_entropy_bonus: f32,
    /// REINFORCE: initial log standard deviation of the Gaussian policy.
    pub reinforce_log_std_init: f32,
    /// REINFORCE: the value baseline's optimiser (`reinforce_value_lr`, the shared Adam keys).
    pub reinforce_value_adam: AdamConfig,
    /// REINFORCE: gradient steps per finished episode.
    pub reinforce_epochs: usize,
}

/// TD3's target policy smoothing: `a' = clamp(mu'(o') + clamp(N(0, std^2), -clip, clip), -1, 1)`
/// in the TD target. `std = 0` is off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetSmoothing {
    /// Standard deviation of the noise.
    pub std: f32,
    /// Bound of the noise.
    pub clip: f32,
}

impl TargetSmoothing {
    /// Whether any noise is added.
    pub fn is_on(&self) -> bool {
        self.std > 0.0 && self.clip > 0.0
    }

    /// Fills `out` with one clipped draw per value (two `next_u64` each, see
    /// [`crate::random::standard_normal`]) when on; empties it (no draw) when off, which
    /// [`Self::apply`] then treats as no noise.
    pub fn sample_into<R: Rng + ?Sized>(&self, rng: &mut R, len: usize, out: &mut Vec<f32>) {
        out.clear();
        if !self.is_on() {
            return;
        }
        out.extend((0..len).map(|_| {
            (crate::random::standard_normal(rng) as f32 * self.std).clamp(-self.clip, self.clip)
        }));
    }

    /// Adds `noise` to the target actions in place, keeping them in `[-1, 1]`.
    pub fn apply(noise: &[f32], actions: &mut [f32]) {
        for (a, z) in actions.iter_mut().zip(noise) {
            *a = (*a + z).clamp(-1.0, 1.0);
        }
    }
}

impl Default for NetConfig {
    fn default() -> Self {
        RawNetConfig::default()
            .validate()
            .expect("the default network config is valid")
    }
}

impl NetConfig {
    /// The keys that only steer how a run trains, not the networks it writes; [`Self::deployed`]
    /// resets them and the checkpoint hash leaves them out
    /// ([`crate::checkpoint::run::config_hash`]). A new training-only key goes here.
    pub const TRAINING_ONLY: [&'static str; 12] = [
        "share_uav_networks",
        "discrete_actor_gradient",
        "updates_per_step",
        "high_level_update_every",
        "n_step",
        "lr_decay_final",
        "twin_critics",
        "shaping_unexplored",
        "shaping_map",
        "entropy_bonus",
        "reinforce_policy_lr",
        "reinforce_entropy_bonus",
    ];

    /// This config with the training-only keys ([`Self::TRAINING_ONLY`]) at their defaults: what
    /// a deployed process (onboard, groundstation) needs to match a checkpoint, since those keys
    /// shape how a run learned, not the networks it wrote.
    pub fn deployed(&self) -> NetConfig {
        let defaults = NetConfig::default();
        NetConfig {
            share_uav_networks: defaults.share_uav_networks,
            updates_per_step: defaults.updates_per_step,
            high_level_update_every: defaults.high_level_update_every,
            n_step: defaults.n_step,
            lr_decay_final: defaults.lr_decay_final,
            twin_critics: defaults.twin_critics,
            discrete_actor_gradient: defaults.discrete_actor_gradient,
            shaping_unexplored: defaults.shaping_unexplored,
            shaping_map: defaults.shaping_map,
            entropy_bonus: defaults.entropy_bonus,
            reinforce_policy_lr: defaults.reinforce_policy_lr,
            reinforce_entropy_bonus: defaults.reinforce_entropy_bonus,
            ..self.clone()
        }
    }

    /// An actor for `obs_dim` observations, `coord_dim` coordination inputs (the config's
    /// `coord_dim` for HMAAC, 0 without coordination) and a continuous action of
    /// `action_dim` (the Gumbel head replaces it with `discrete_actions` logits).
    pub fn build_actor<R: Rng + ?Sized>(
        &self,
        obs_dim: usize,
        coord_dim: usize,
        action_dim: usize,
        rng: &mut R,
    ) -> Actor {
        let output = match self.actor_head {
            ActorHead::Tanh => Activation::Tanh,
            ActorHead::Gumbel { .. } => Activation::Identity,
        };
        let dims = ActorDims {
            obs: obs_dim,
            coord: coord_dim,
            action: self.actor_head.output_dim(action_dim),
        };
        Actor::new(dims, &self.actor_hidden, output, self.actor_final_init, rng)
    }

    /// The critic's layer sizes.
    pub fn critic_sizes(&self) -> CriticSizes {
        CriticSizes {
            state: self.critic_state_hidden.clone(),
            action: self.critic_action_hidden.clone(),
            trunk: self.critic_hidden.clone(),
        }
    }

    /// A critic `Q(o, a)` with `action_dim` action inputs (3, or `3 N` for MAAC).
    pub fn build_critic<R: Rng + ?Sized>(
        &self,
        obs_dim: usize,
        action_dim: usize,
        rng: &mut R,
    ) -> Critic {
        Critic::new(
            obs_dim,
            action_dim,
            &self.critic_sizes(),
            self.critic_final_init,
            rng,
        )
    }

    /// The configured high-level policy (`agents` fixes N for the flat variant).
    pub fn build_high_level<R: Rng + ?Sized>(
        &self,
        obs_dim: usize,
        agents: usize,
        rng: &mut R,
    ) -> HighLevelPolicy {
        match self.high_level {
            HighLevelVariant::Flat => HighLevelPolicy::Flat(FlatPolicy::new(
                agents,
                obs_dim,
                self.coord_dim,
                &self.high_level_hidden,
                self.actor_final_init,
                rng,
            )),
            HighLevelVariant::Set => HighLevelPolicy::Set(SetPolicy::new(
                obs_dim,
                self.coord_dim,
                &self.set_encoder_hidden,
                &self.set_head_hidden,
                self.actor_final_init,
                rng,
            )),
        }
    }
}

fn layers(key: &str, sizes: &[usize], min: usize, max: usize) -> Result<Vec<usize>, InvalidValue> {
    if !(min..=max).contains(&sizes.len()) {
        return Err(InvalidValue::new(
            key,
            format!("{sizes:?}"),
            format!("{min} ..= {max} layers of 1 ..= {MAX_WIDTH} units"),
        ));
    }
    sizes
        .iter()
        .enumerate()
        .map(|(i, &s)| check_range(&format!("{key}[{i}]"), s, 1..=MAX_WIDTH))
        .collect()
}

fn rate(key: &str, value: f64, range: std::ops::RangeInclusive<f64>) -> Result<f32, InvalidValue> {
    check_range(key, value, range).map(|v| v as f32)
}

impl Validate for RawNetConfig {
    type Valid = NetConfig;

    fn validate(self) -> Result<NetConfig, InvalidValue> {
        let max_grad_norm = match self.max_grad_norm {
            Some(v) => Some(rate("max_grad_norm", v, 1e-6..=1e6)?),
            None => None,
        };
        let beta1 = rate("adam_beta1", self.adam_beta1, 0.0..=0.999_999)?;
        let beta2 = rate("adam_beta2", self.adam_beta2, 0.0..=0.999_999)?;
        let eps = rate("adam_eps", self.adam_eps, 1e-12..=1.0)?;
        let adam = |key: &str, lr: f64| -> Result<AdamConfig, InvalidValue> {
            Ok(AdamConfig {
                lr: rate(key, lr, 1e-7..=1.0)?,
                beta1,
                beta2,
                eps,
                max_grad_norm,
            })
        };
        let ou = OuConfig {
            theta: rate("ou_theta", self.ou_theta, 0.0..=10.0)?,
            sigma: rate("ou_sigma", self.ou_sigma, 0.0..=10.0)?,
            dt: rate("ou_dt", self.ou_dt, 1e-4..=10.0)?,
            mu: 0.0,
        };
        if self.ou_theta * self.ou_dt > 1.0 {
            return Err(InvalidValue::new(
                "ou_theta",
                self.ou_theta,
                format!("ou_theta * ou_dt <= 1 (ou_dt = {})", self.ou_dt),
            ));
        }
        let replay_capacity = check_range(
            "replay_capacity",
            self.replay_capacity,
            1..=MAX_REPLAY_CAPACITY,
        )?;
        let batch_size = check_range("batch_size", self.batch_size, 1..=MAX_BATCH_SIZE)?;
        if batch_size > replay_capacity {
            return Err(InvalidValue::new(
                "batch_size",
                batch_size,
                format!("at most replay_capacity ({replay_capacity})"),
            ));
        }
        let actor_head = match self.actor_head {
            ActorHeadKind::Tanh => ActorHead::Tanh,
            ActorHeadKind::Gumbel => ActorHead::Gumbel {
                actions: check_range("discrete_actions", self.discrete_actions, 2..=1024)?,
                hold: self.discrete_hold,
                sample: self.discrete_sample,
                softmax: GumbelSoftmax {
                    temperature: rate("gumbel_temperature", self.gumbel_temperature, 1e-3..=100.0)?,
                    hard: self.gumbel_hard,
                },
            },
        };
        let coord_dim = check_range("coord_dim", self.coord_dim, 1..=MAX_COORD_DIM)?;
        if coord_dim <= self.coord_context.dims() {
            return Err(InvalidValue::new(
                "coord_context",
                format!("{:?} with coord_dim = {coord_dim}", self.coord_context),
                format!(
                    "\"none\", or \"team_map\" with coord_dim > {} (it fills the last {} values)",
                    TEAM_MAP_CONTEXT_DIMS, TEAM_MAP_CONTEXT_DIMS
                ),
            ));
        }
        Ok(NetConfig {
            actor_hidden: layers("actor_hidden", &self.actor_hidden, 1, MAX_LAYERS)?,
            critic_state_hidden: layers(
                "critic_state_hidden",
                &self.critic_state_hidden,
                1,
                MAX_BRANCH_LAYERS,
            )?,
            critic_action_hidden: layers(
                "critic_action_hidden",
                &self.critic_action_hidden,
                1,
                MAX_BRANCH_LAYERS,
            )?,
            critic_hidden: layers("critic_hidden", &self.critic_hidden, 1, MAX_LAYERS)?,
            high_level: self.high_level,
            high_level_hidden: layers("high_level_hidden", &self.high_level_hidden, 1, MAX_LAYERS)?,
            set_encoder_hidden: layers(
                "set_encoder_hidden",
                &self.set_encoder_hidden,
                1,
                MAX_LAYERS,
            )?,
            set_head_hidden: layers("set_head_hidden", &self.set_head_hidden, 0, MAX_LAYERS)?,
            coord_dim,
            coord_context: self.coord_context,
            share_team_map: self.share_team_map,
            actor_adam: adam("actor_lr", self.actor_lr)?,
            critic_adam: adam("critic_lr", self.critic_lr)?,
            high_level_adam: adam("high_level_lr", self.high_level_lr)?,
            gamma: rate("gamma", self.gamma, 0.0..=1.0)?,
            tau: rate("tau", self.tau, 1e-6..=1.0)?,
            ou,
            replay_capacity,
            batch_size,
            actor_head,
            discrete_sample_temperature: rate(
                "discrete_sample_temperature",
                self.discrete_sample_temperature,
                0.01..=100.0,
            )?,
            actor_final_init: Init::Uniform(rate(
                "actor_final_init",
                self.actor_final_init,
                1e-6..=1.0,
            )?),
            critic_final_init: Init::Uniform(rate(
                "critic_final_init",
                self.critic_final_init,
                1e-6..=1.0,
            )?),
            actor_preact_l2: rate("actor_preact_l2", self.actor_preact_l2, 0.0..=10.0)?,
            reward_scale: rate("reward_scale", self.reward_scale, 1e-6..=1e6)?,
            explore_epsilon: rate("explore_epsilon", self.explore_epsilon, 0.0..=1.0)?,
            target_smoothing: TargetSmoothing {
                std: rate("target_noise", self.target_noise, 0.0..=1.0)?,
                clip: rate("target_noise_clip", self.target_noise_clip, 0.0..=1.0)?,
            },
            policy_delay: check_range("policy_delay", self.policy_delay, 1..=16)?,
            share_uav_networks: self.share_uav_networks,
            updates_per_step: rate("updates_per_step", self.updates_per_step, 0.01..=64.0)?,
            high_level_update_every: check_range(
                "high_level_update_every",
                self.high_level_update_every,
                1..=64,
            )?,
            n_step: check_range("n_step", self.n_step, 1..=16)?,
            lr_decay_final: rate("lr_decay_final", self.lr_decay_final, 0.0..=1.0)?,
            twin_critics: self.twin_critics,
            discrete_actor_gradient: self.discrete_actor_gradient,
            shaping_unexplored: rate("shaping_unexplored", self.shaping_unexplored, 0.0..=100.0)?,
            shaping_map: self.shaping_map,
            entropy_bonus: rate("entropy_bonus", self.entropy_bonus, 0.0..=10.0)?,
            reinforce_log_std_init: rate(
                "reinforce_log_std_init",
                self.reinforce_log_std_init,
                f64::from(LOG_STD_MIN)..=f64::from(LOG_STD_MAX),
            )?,
            reinforce_value_adam: adam("reinforce_value_lr", self.reinforce_value_lr)?,
            reinforce_epochs: check_range(
                "reinforce_epochs",
                self.reinforce_epochs,
                1..=MAX_REINFORCE_EPOCHS,
            )?,
            reinforce_policy_lr: adam("reinforce_policy_lr", self.reinforce_policy_lr)?.lr,
            reinforce_entropy_bonus: rate(
                "reinforce_entropy_bonus",
                self.reinforce_entropy_bonus,
                0.0..=10.0,
            )?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use settings::{ConfigError, load_str};

    fn load(text: &str) -> Result<NetConfig, ConfigError> {
        load_str::<RawNetConfig>(text, "policy.toml")
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = load("").unwrap();
        assert_eq!(c, NetConfig::default());
        assert_eq!(c.actor_hidden, vec![256, 256, 256]);
        assert_eq!(
            (
                c.critic_state_hidden[0],
                c.critic_action_hidden[0],
                c.critic_hidden[0]
            ),
            (64, 64, 256)
        );
        assert_eq!((c.actor_adam.lr, c.critic_adam.lr), (1e-3, 1e-3));
        assert_eq!(
            (c.gamma, c.tau, c.batch_size, c.coord_dim),
            (0.95, 0.01, 128, 8)
        );
        assert_eq!((c.ou.theta, c.ou.sigma), (0.15, 0.2));
        assert_eq!(c.high_level, HighLevelVariant::Flat);
        assert_eq!(c.actor_head, ActorHead::Tanh);
        assert_eq!(c.actor_adam.max_grad_norm, Some(1.0));
        assert_eq!(c.critic_adam.max_grad_norm, Some(1.0));
        assert_eq!(c.explore_epsilon, 0.0);
        assert!(!c.target_smoothing.is_on());
        assert_eq!(c.policy_delay, 1);
        assert_eq!(
            (
                c.reinforce_log_std_init,
                c.reinforce_value_adam.lr,
                c.reinforce_epochs
            ),
            (-0.5, 1e-3, 1)
        );
    }

    #[test]
    fn keys_parse_into_typed_values() {
        let c = load(
            "high_level = \"set\"\nactor_head = \"gumbel\"\ndiscrete_actions = 5\nmax_grad_norm = 10.0\n\
             critic_hidden = [128, 64]\nset_head_hidden = []",
        )
        .unwrap();
        assert_eq!(c.high_level, HighLevelVariant::Set);
        assert_eq!(c.actor_head.output_dim(3), 5);
        assert_eq!(c.critic_adam.max_grad_norm, Some(10.0));
        assert_eq!(c.critic_hidden, vec![128, 64]);
        assert!(c.set_head_hidden.is_empty());
        let r =
            load("reinforce_log_std_init = -1.0\nreinforce_value_lr = 2e-3\nreinforce_epochs = 4")
                .unwrap();
        assert_eq!(
            (
                r.reinforce_log_std_init,
                r.reinforce_value_adam.lr,
                r.reinforce_epochs
            ),
            (-1.0, 2e-3, 4)
        );
        assert_eq!(r.reinforce_value_adam.beta2, r.actor_adam.beta2);
    }

    #[test]
    fn invalid_values_name_their_key() {
        for (text, key) in [
            ("actor_lr = 0.0", "actor_lr"),
            ("gamma = 1.5", "gamma"),
            ("tau = nan", "tau"),
            ("actor_hidden = []", "actor_hidden"),
            ("actor_hidden = [256, 0]", "actor_hidden[1]"),
            (
                "critic_state_hidden = [1, 1, 1, 1, 1]",
                "critic_state_hidden",
            ),
            ("coord_dim = 0", "coord_dim"),
            ("coord_context = \"team_map\"", "coord_context"),
            (
                "coord_context = \"team_map\"\ncoord_dim = 8",
                "coord_context",
            ),
            ("batch_size = 256\nreplay_capacity = 100", "batch_size"),
            ("ou_theta = 2.0", "ou_theta"),
            ("max_grad_norm = -1.0", "max_grad_norm"),
            (
                "actor_head = \"gumbel\"\ndiscrete_actions = 1",
                "discrete_actions",
            ),
            ("reinforce_log_std_init = 1.5", "reinforce_log_std_init"),
            ("reinforce_log_std_init = -6.0", "reinforce_log_std_init"),
            ("reinforce_value_lr = 0.0", "reinforce_value_lr"),
            ("reinforce_value_lr = nan", "reinforce_value_lr"),
            ("reinforce_epochs = 0", "reinforce_epochs"),
            ("reinforce_epochs = 65", "reinforce_epochs"),
            ("explore_epsilon = 1.5", "explore_epsilon"),
            ("explore_epsilon = nan", "explore_epsilon"),
            ("target_noise = -0.1", "target_noise"),
            ("target_noise_clip = 2.0", "target_noise_clip"),
            ("policy_delay = 0", "policy_delay"),
            ("policy_delay = 17", "policy_delay"),
            ("updates_per_step = 0.0", "updates_per_step"),
            ("updates_per_step = 65.0", "updates_per_step"),
            ("high_level_update_every = 0", "high_level_update_every"),
            ("high_level_update_every = 65", "high_level_update_every"),
            ("n_step = 0", "n_step"),
            ("n_step = 17", "n_step"),
            ("lr_decay_final = 1.5", "lr_decay_final"),
            ("shaping_unexplored = -1.0", "shaping_unexplored"),
            ("entropy_bonus = 11.0", "entropy_bonus"),
        ] {
            match load(text) {
                Err(ConfigError::Invalid { invalid, .. }) => assert_eq!(invalid.key, key, "{text}"),
                other => panic!("{text}: expected an invalid-value error, got {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_keys_and_variants_are_parse_errors() {
        for text in [
            "actor_lrr = 0.1",
            "high_level = \"sett\"",
            "actor_head = \"softmax\"",
            "reinforce_log_std = 0.0",
        ] {
            assert!(
                matches!(load(text), Err(ConfigError::Parse { .. })),
                "{text}"
            );
        }
    }

    #[test]
    fn builders_follow_the_config() {
        use crate::network::Network;
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let c = NetConfig::default();
        let actor = c.build_actor(151, c.coord_dim, 3, &mut rng);
        assert_eq!(actor.mlp().sizes(), vec![159, 256, 256, 256, 3]);
        let critic = c.build_critic(151, 3, &mut rng);
        assert_eq!(critic.action_dim(), 3);
        let flat = c.build_high_level(151, 6, &mut rng);
        assert_eq!(flat.layout().tensors()[0].shape, vec![256, 906]);
        // Same seed, same bits (every draw comes from the passed-in RNG).
        let again = c.build_actor(
            151,
            c.coord_dim,
            3,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
        );
        let bits = |n: &Actor| n.params().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&actor), bits(&again));
        let set = load("high_level = \"set\"\nactor_head = \"gumbel\"").unwrap();
        assert_eq!(
            set.build_high_level(151, 6, &mut rng).variant(),
            HighLevelVariant::Set
        );
        assert_eq!(set.build_actor(151, 8, 3, &mut rng).dims().action, 9);
    }

    #[test]
    fn error_names_the_nested_table() {
        let err = RawNetConfig {
            gamma: 2.0,
            ..RawNetConfig::default()
        }
        .validate()
        .unwrap_err()
        .within("policy");
        assert_eq!(err.key, "policy.gamma");
    }
}
