//! [`Critic`]: the action-value network `Q_i(o_i, a)` of one UAV.
//!
//! As in the paper, the state and the action each go through their own fully connected layer
//! (64 units by default), the two are concatenated, then a 256-unit layer and a scalar:
//!
//! ```text
//! s = relu(o W_s^T + b_s)                    [B x 64]      o [B x obs]
//! h = relu(a W_a^T + b_a)                    [B x 64]      a [B x action]
//! q = relu([s | h] W_0^T + b_0) W_2^T + b_2  [B x 1]
//! ```
//!
//! The action width is a parameter: HMAAC's local critic takes the UAV's own 3 actions, a
//! MAAC-style critic `Q_i(o_i, a_1..a_N)` takes `3 N`. Branch and trunk sizes come from config.
//!
//! PyTorch equivalent (tensor names `state.0.weight`, `action.0.weight`, `trunk.0.weight`,
//! `trunk.2.weight` and the matching biases):
//!
//! ```text
//! class Critic(nn.Module):
//!     def __init__(s, obs, act):
//!         super().__init__()
//!         s.state = nn.Sequential(nn.Linear(obs, 64), nn.ReLU())
//!         s.action = nn.Sequential(nn.Linear(act, 64), nn.ReLU())
//!         s.trunk = nn.Sequential(nn.Linear(128, 256), nn.ReLU(), nn.Linear(256, 1))
//!     def forward(s, o, a):
//!         return s.trunk(torch.cat([s.state(o), s.action(a)], -1))
//! ```
//!
//! Backward from `dL/dq` gives `dL/dtheta` (eq. 6), `dQ/da` (eq. 2: the actor's update) and
//! `dQ/do`.

use rand::Rng;

use crate::activation::Activation;
use crate::dense::Init;
use crate::mlp::{MlpTape, Stack};
use crate::network::{Gradients, Network, ParamLayout, check_grads};

/// Which input gradients [`Critic::backward`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CriticWrt {
    /// Parameters only.
    Params,
    /// Parameters (if a gradient buffer is given) and `dQ/da`.
    Action,
    /// Parameters (if given), `dQ/do` and `dQ/da`.
    ObsAndAction,
}

/// Input gradients from [`Critic::backward`]; a slice is empty when not requested.
#[derive(Debug, Clone, Copy)]
pub struct CriticInputGrads<'t> {
    /// `dL/do`, `[batch x obs_dim]`.
    pub obs: &'t [f32],
    /// `dL/da`, `[batch x action_dim]`.
    pub action: &'t [f32],
}

/// Forward record and scratch of a [`Critic`].
#[derive(Debug, Clone, Default)]
pub struct CriticTape {
    state: MlpTape,
    action: MlpTape,
    trunk: MlpTape,
    d_state: Vec<f32>,
    d_action: Vec<f32>,
    ones: Vec<f32>,
}

/// Layer sizes of a critic (each list non-empty).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct CriticSizes {
    /// State branch widths (paper: `[64]`).
    pub state: Vec<usize>,
    /// Action branch widths (paper: `[64]`).
    pub action: Vec<usize>,
    /// Trunk hidden widths after the concatenation (paper: `[256]`); a scalar layer follows.
    pub trunk: Vec<usize>,
}

/// The critic `Q(o, a)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Critic {
    state: Stack,
    action: Stack,
    trunk: Stack,
    layout: ParamLayout,
    params: Vec<f32>,
}

impl Critic {
    /// A critic for `obs_dim` observations and `action_dim` actions; branches and trunk hidden
    /// layers use [`Init::Torch`], the scalar output layer `final_init`.
    ///
    /// # Panics
    /// If a width is 0 or a size list is empty.
    pub fn new<R: Rng + ?Sized>(
        obs_dim: usize,
        action_dim: usize,
        sizes: &CriticSizes,
        final_init: Init,
        rng: &mut R,
    ) -> Self {
        assert!(
            !sizes.state.is_empty() && !sizes.action.is_empty() && !sizes.trunk.is_empty(),
            "critic size lists must be non-empty"
        );
        let mut layout = ParamLayout::new();
        let branch = |first: usize, hidden: &[usize]| -> Vec<usize> {
            std::iter::once(first)
                .chain(hidden.iter().copied())
                .collect()
        };
        let state = Stack::register(
            &mut layout,
            "state.",
            &branch(obs_dim, &sizes.state),
            Activation::Relu,
        );
        let action = Stack::register(
            &mut layout,
            "action.",
            &branch(action_dim, &sizes.action),
            Activation::Relu,
        );
        let trunk_sizes: Vec<usize> = branch(state.n_out() + action.n_out(), &sizes.trunk)
            .into_iter()
            .chain(std::iter::once(1))
            .collect();
        let trunk = Stack::register(&mut layout, "trunk.", &trunk_sizes, Activation::Identity);
        let mut params = vec![0.0; layout.len()];
        state.init(&mut params, Init::Torch, rng);
        action.init(&mut params, Init::Torch, rng);
        trunk.init(&mut params, final_init, rng);
        Self {
            state,
            action,
            trunk,
            layout,
            params,
        }
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.state.n_in()
    }

    /// Action width.
    pub fn action_dim(&self) -> usize {
        self.action.n_in()
    }

    /// `q [batch]` for `obs [batch x obs_dim]` and `action [batch x action_dim]`.
    pub fn forward<'t>(
        &self,
        obs: &[f32],
        action: &[f32],
        batch: usize,
        tape: &'t mut CriticTape,
    ) -> &'t [f32] {
        let p = &self.params;
        let s = self.state.forward(p, obs, batch, &mut tape.state);
        let h = self.action.forward(p, action, batch, &mut tape.action);
        let (ns, nh) = (self.state.n_out(), self.action.n_out());
        let input = self.trunk.input(&mut tape.trunk, batch);
        for (r, row) in input.chunks_exact_mut(ns + nh).enumerate() {
            row[..ns].copy_from_slice(&s[r * ns..(r + 1) * ns]);
            row[ns..].copy_from_slice(&h[r * nh..(r + 1) * nh]);
        }
        self.trunk.run(p, &mut tape.trunk)
    }

    /// Backpropagates `d_q [batch]` (`dL/dq`; pass all ones for `dQ/d.`). Adds `dL/dtheta`
    /// into `grads` if given and returns the input gradients `wrt` asks for. Branches whose
    /// result is not needed are skipped.
    pub fn backward<'t>(
        &self,
        tape: &'t mut CriticTape,
        d_q: &[f32],
        grads: Option<&mut Gradients>,
        wrt: CriticWrt,
    ) -> CriticInputGrads<'t> {
        let p = &self.params;
        let CriticTape {
            state,
            action,
            trunk,
            d_state,
            d_action,
            ..
        } = tape;
        let batch = trunk.batch();
        let (ns, nh) = (self.state.n_out(), self.action.n_out());
        let mut g = grads.map(|g| {
            check_grads(&self.layout, g);
            g.as_mut_slice()
        });
        let dz = self
            .trunk
            .backward(p, trunk, d_q, g.as_deref_mut(), Some(0..ns + nh));
        d_state.resize(batch * ns, 0.0);
        d_action.resize(batch * nh, 0.0);
        for (r, row) in dz.chunks_exact(ns + nh).enumerate() {
            d_state[r * ns..(r + 1) * ns].copy_from_slice(&row[..ns]);
            d_action[r * nh..(r + 1) * nh].copy_from_slice(&row[ns..]);
        }
        let want_obs = wrt == CriticWrt::ObsAndAction;
        let want_action = wrt != CriticWrt::Params;
        let d_obs: &[f32] = if g.is_some() || want_obs {
            let cols = want_obs.then(|| 0..self.obs_dim());
            self.state
                .backward(p, state, d_state, g.as_deref_mut(), cols)
        } else {
            &[]
        };
        let d_act: &[f32] = if g.is_some() || want_action {
            let cols = want_action.then(|| 0..self.action_dim());
            self.action.backward(p, action, d_action, g, cols)
        } else {
            &[]
        };
        CriticInputGrads {
            obs: d_obs,
            action: d_act,
        }
    }
}

impl Critic {
    /// `dQ/da [batch x action_dim]` for the last forward pass on `tape`, each row the gradient
    /// of its own `q` (the actor's update, eq. 2, and the UAV half of eq. 5). No parameter
    /// gradients; does not allocate after warm-up.
    pub fn action_gradient<'t>(&self, tape: &'t mut CriticTape) -> &'t [f32] {
        let mut ones = std::mem::take(&mut tape.ones);
        ones.clear();
        ones.resize(tape.trunk.batch(), 1.0);
        self.backward(tape, &ones, None, CriticWrt::Action);
        tape.ones = ones;
        tape.action.input_grad()
    }
}

impl Network for Critic {
    fn layout(&self) -> &ParamLayout {
        &self.layout
    }
    fn params(&self) -> &[f32] {
        &self.params
    }
    fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actor::{Actor, ActorDims, ActorTape};
    use crate::gradcheck::{amplify, check_input_grad, check_param_grad, dot, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn sizes() -> CriticSizes {
        CriticSizes {
            state: vec![6],
            action: vec![5],
            trunk: vec![7],
        }
    }

    #[test]
    fn names_and_shapes_follow_the_paper_layout() {
        let paper = CriticSizes {
            state: vec![64],
            action: vec![64],
            trunk: vec![256],
        };
        let c = Critic::new(
            151,
            3,
            &paper,
            Init::Uniform(3e-3),
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        let t: Vec<_> = c
            .layout()
            .tensors()
            .iter()
            .map(|t| (t.name.as_str(), t.shape.clone()))
            .collect();
        assert_eq!(t[0], ("state.0.weight", vec![64, 151]));
        assert_eq!(t[2], ("action.0.weight", vec![64, 3]));
        assert_eq!(t[4], ("trunk.0.weight", vec![256, 128]));
        assert_eq!(t[6], ("trunk.2.weight", vec![1, 256]));
        // A MAAC critic over 6 UAVs' actions only widens the action branch.
        let maac = Critic::new(
            151,
            18,
            &paper,
            Init::Torch,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        assert_eq!(maac.tensor("action.0.weight").unwrap().len(), 64 * 18);
    }

    /// Critic parameter, observation and action gradients against central differences, at a
    /// small batch (loops) and a larger one (gemm route).
    #[test]
    fn critic_gradients_match_finite_differences() {
        for batch in [2, 9] {
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let mut critic = Critic::new(7, 6, &sizes(), Init::Torch, &mut rng);
            let obs = random_vec(&mut rng, batch * 7, 1.0);
            let act = random_vec(&mut rng, batch * 6, 1.0);
            let c = random_vec(&mut rng, batch, 1.0);
            let loss = |cr: &Critic, o: &[f32], a: &[f32]| {
                dot(&c, cr.forward(o, a, batch, &mut CriticTape::default()))
            };
            let mut tape = CriticTape::default();
            critic.forward(&obs, &act, batch, &mut tape);
            let mut g = critic.zero_gradients();
            let gi = critic.backward(&mut tape, &c, Some(&mut g), CriticWrt::ObsAndAction);
            let (d_obs, d_act) = (gi.obs.to_vec(), gi.action.to_vec());
            let only = critic.backward(&mut tape, &c, None, CriticWrt::Action);
            assert!(only.obs.is_empty());
            assert_eq!(only.action, &d_act[..]);
            check_input_grad(&d_obs, &obs, |o| loss(&critic, o, &act), "critic d_obs");
            check_input_grad(&d_act, &act, |a| loss(&critic, &obs, a), "critic d_action");
            check_param_grad(
                g.as_slice(),
                &mut critic,
                |cr| loss(cr, &obs, &act),
                "critic params",
            );
        }
    }

    /// HMAAC eq. 5 on the UAV side: `d/da_c Q(o, mu(o, a_c))` through the actor's coordination
    /// input, against central differences in `a_c`.
    #[test]
    fn q_of_actor_gradient_wrt_coord_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let dims = ActorDims {
            obs: 7,
            coord: 4,
            action: 3,
        };
        let mut actor = Actor::new(dims, &[8, 8], Activation::Tanh, Init::Torch, &mut rng);
        let mut critic = Critic::new(7, 3, &sizes(), Init::Torch, &mut rng);
        amplify(&mut actor, 2.0);
        amplify(&mut critic, 2.0);
        let batch = 3;
        let obs = random_vec(&mut rng, batch * 7, 1.0);
        let coord = random_vec(&mut rng, batch * 4, 1.0);
        let q_sum = |k: &[f32]| {
            let a = actor
                .forward(&obs, k, batch, &mut ActorTape::default())
                .to_vec();
            critic
                .forward(&obs, &a, batch, &mut CriticTape::default())
                .iter()
                .map(|&q| f64::from(q))
                .sum::<f64>()
        };
        let (mut at, mut ct) = (ActorTape::default(), CriticTape::default());
        let a = actor.forward(&obs, &coord, batch, &mut at).to_vec();
        critic.forward(&obs, &a, batch, &mut ct);
        let ones = vec![1.0; batch];
        let dq_da = critic
            .backward(&mut ct, &ones, None, CriticWrt::Action)
            .action
            .to_vec();
        assert_eq!(critic.action_gradient(&mut ct), &dq_da[..]);
        let dq_dc = crate::coordination::coord_gradient(&actor, &critic, &mut at, &mut ct).to_vec();
        check_input_grad(&dq_dc, &coord, q_sum, "dQ/da_c");
    }
}
