//! [`Actor`]: the low-level policy `a_i = mu_i(o_i, a_c)` of one UAV.
//!
//! Input is the concatenation `[o_i | a_c]` (`obs_dim + coord_dim` wide; `coord_dim` may be 0
//! for a policy without coordination); by default three ReLU layers of 256 and a `tanh` output,
//! so `a_i` lies in `[-1, 1]^action_dim` (3 here: `v_north, v_east, yaw_rate`, scaled by the
//! task). For the discrete (Gumbel-softmax) variant the output is identity: logits.
//!
//! ```text
//! x = [o | a_c]                                  [B x (obs + k)]
//! a = tanh(relu(relu(relu(x W0^T + b0) W2^T + b2) W4^T + b4) W6^T + b6)   [B x 3]
//! ```
//!
//! PyTorch: `nn.Sequential(Linear(obs+k, 256), ReLU(), Linear(256, 256), ReLU(),
//! Linear(256, 256), ReLU(), Linear(256, 3), Tanh())`, tensors `0.weight` ... `6.bias`.
//! The final layer is drawn from `U(-3e-3, 3e-3)` by default (DDPG), the others PyTorch-style.
//!
//! Backward returns, on request, `dL/da_c` (`[B x k]`, the slice HMAAC's eq. 5 needs: chained
//! with the critic's `dQ/da` it is `dQ_i(o_i, mu_i(o_i, a_c))/da_c`) and `dL/do`.

use rand::Rng;

use crate::activation::Activation;
use crate::dense::Init;
use crate::frozen::FrozenActor;
use crate::mlp::{Mlp, MlpTape};
use crate::network::{Gradients, Network, ParamLayout};

/// Which input gradients [`Actor::backward`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ActorWrt {
    /// Parameters only.
    Params,
    /// Parameters (if a gradient buffer is given) and `dL/da_c`.
    Coord,
    /// Parameters (if given), `dL/do` and `dL/da_c`.
    ObsAndCoord,
}

/// Input gradients from [`Actor::backward`]; a slice is empty when not requested.
#[derive(Debug, Clone, Copy)]
pub struct ActorInputGrads<'t> {
    /// `dL/do`, `[batch x obs_dim]`.
    pub obs: &'t [f32],
    /// `dL/da_c`, `[batch x coord_dim]`.
    pub coord: &'t [f32],
}

/// Forward record and scratch of an [`Actor`]; reuse across calls.
#[derive(Debug, Clone, Default)]
pub struct ActorTape {
    mlp: MlpTape,
    d_obs: Vec<f32>,
    d_coord: Vec<f32>,
}

/// The sizes of an actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ActorDims {
    /// Observation width (`o_i`).
    pub obs: usize,
    /// Coordination width (`a_c`, `k`).
    pub coord: usize,
    /// Output width (3 continuous actions, or the number of discrete actions).
    pub action: usize,
}

/// The low-level policy network `mu_i(o_i, a_c)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Actor {
    mlp: Mlp,
    dims: ActorDims,
}

impl Actor {
    /// An actor with `hidden` ReLU layers and `output` after the last layer (`Tanh` for
    /// continuous actions, `Identity` for Gumbel logits); the last layer is drawn with
    /// `final_init`.
    ///
    /// # Panics
    /// If `obs`, `action` or a hidden size is 0.
    pub fn new<R: Rng + ?Sized>(
        dims: ActorDims,
        hidden: &[usize],
        output: Activation,
        final_init: Init,
        rng: &mut R,
    ) -> Self {
        assert!(
            dims.obs > 0 && dims.action > 0,
            "actor needs observations and actions"
        );
        let sizes: Vec<usize> = std::iter::once(dims.obs + dims.coord)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(dims.action))
            .collect();
        Self {
            mlp: Mlp::new(&sizes, output, final_init, rng),
            dims,
        }
    }

    /// The sizes.
    pub fn dims(&self) -> ActorDims {
        self.dims
    }

    /// The underlying MLP (sizes `[obs + k, hidden..., action]`).
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// `a [batch x action]` for `obs [batch x obs]` and `coord [batch x k]`.
    ///
    /// # Panics
    /// If a buffer length does not match `batch`.
    pub fn forward<'t>(
        &self,
        obs: &[f32],
        coord: &[f32],
        batch: usize,
        tape: &'t mut ActorTape,
    ) -> &'t [f32] {
        let ActorDims {
            obs: no, coord: nc, ..
        } = self.dims;
        assert_eq!(obs.len(), batch * no, "actor obs must be [batch x {no}]");
        assert_eq!(
            coord.len(),
            batch * nc,
            "actor coord must be [batch x {nc}]"
        );
        let stack = self.mlp.stack();
        let input = stack.input(&mut tape.mlp, batch);
        for (r, row) in input.chunks_exact_mut(no + nc).enumerate() {
            row[..no].copy_from_slice(&obs[r * no..(r + 1) * no]);
            row[no..].copy_from_slice(&coord[r * nc..(r + 1) * nc]);
        }
        stack.run(self.mlp.params(), &mut tape.mlp)
    }

    /// Backpropagates `d_action [batch x action]` through the pass on `tape`. Adds `dL/dtheta`
    /// into `grads` if given; returns the input gradients `wrt` asks for.
    ///
    /// For HMAAC eq. 5 pass `dQ/da` from [`crate::Critic::backward`] with `grads: None` and
    /// [`ActorWrt::Coord`]: the result is `dQ/da_c`.
    pub fn backward<'t>(
        &self,
        tape: &'t mut ActorTape,
        d_action: &[f32],
        grads: Option<&mut Gradients>,
        wrt: ActorWrt,
    ) -> ActorInputGrads<'t> {
        let ActorDims {
            obs: no, coord: nc, ..
        } = self.dims;
        let ActorTape {
            mlp,
            d_obs,
            d_coord,
        } = tape;
        let batch = mlp.batch();
        let grads = grads.map(|g| {
            crate::network::check_grads(self.mlp.layout(), g);
            g.as_mut_slice()
        });
        let stack = self.mlp.stack();
        match wrt {
            ActorWrt::Params => {
                stack.backward(self.mlp.params(), mlp, d_action, grads, None);
                ActorInputGrads {
                    obs: &[],
                    coord: &[],
                }
            }
            ActorWrt::Coord => {
                let dx = stack.backward(self.mlp.params(), mlp, d_action, grads, Some(no..no + nc));
                ActorInputGrads {
                    obs: &[],
                    coord: dx,
                }
            }
            ActorWrt::ObsAndCoord => {
                let dx = stack.backward(self.mlp.params(), mlp, d_action, grads, Some(0..no + nc));
                d_obs.resize(batch * no, 0.0);
                d_coord.resize(batch * nc, 0.0);
                for (r, row) in dx.chunks_exact(no + nc).enumerate() {
                    d_obs[r * no..(r + 1) * no].copy_from_slice(&row[..no]);
                    d_coord[r * nc..(r + 1) * nc].copy_from_slice(&row[no..]);
                }
                ActorInputGrads {
                    obs: d_obs,
                    coord: d_coord,
                }
            }
        }
    }

    /// Backpropagates `d_action` plus the output regulariser `preact_l2 * mean(z^2)` over the
    /// pre-activations `z` of the action layer into `grads` (parameters only): the actor step of
    /// a DDPG learner, which would otherwise drive a tanh head into saturation, where `dQ/da`
    /// no longer reaches the weights and the action sticks at +-1.
    pub fn backward_regularized(
        &self,
        tape: &mut ActorTape,
        d_action: &[f32],
        grads: &mut Gradients,
        preact_l2: f32,
    ) {
        crate::network::check_grads(self.mlp.layout(), grads);
        self.mlp.stack().backward_with(
            self.mlp.params(),
            &mut tape.mlp,
            d_action,
            Some(grads.as_mut_slice()),
            None,
            preact_l2,
        );
    }

    /// An inference-only copy with transposed weights for the fastest batch-1 forward.
    pub fn freeze(&self) -> FrozenActor {
        FrozenActor::new(self)
    }
}

impl Network for Actor {
    fn layout(&self) -> &ParamLayout {
        self.mlp.layout()
    }
    fn params(&self) -> &[f32] {
        self.mlp.params()
    }
    fn params_mut(&mut self) -> &mut [f32] {
        self.mlp.params_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{amplify, check_input_grad, check_param_grad, dot, random_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn small(rng: &mut ChaCha8Rng) -> Actor {
        let dims = ActorDims {
            obs: 5,
            coord: 3,
            action: 3,
        };
        Actor::new(dims, &[7, 6], Activation::Tanh, Init::Torch, rng)
    }

    #[test]
    fn output_is_bounded_and_final_layer_small_by_default() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let dims = ActorDims {
            obs: 151,
            coord: 8,
            action: 3,
        };
        let actor = Actor::new(
            dims,
            &[256, 256, 256],
            Activation::Tanh,
            Init::Uniform(3e-3),
            &mut rng,
        );
        assert!(
            actor
                .tensor("6.weight")
                .unwrap()
                .iter()
                .all(|w| w.abs() <= 3e-3)
        );
        let obs = random_vec(&mut rng, 2 * 151, 5.0);
        let coord = random_vec(&mut rng, 2 * 8, 1.0);
        let a = actor
            .forward(&obs, &coord, 2, &mut ActorTape::default())
            .to_vec();
        assert_eq!(a.len(), 6);
        assert!(a.iter().all(|v| v.abs() < 0.1), "{a:?}");
    }

    /// Actor parameter, observation and coordination gradients against central differences.
    #[test]
    fn actor_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut actor = small(&mut rng);
        amplify(&mut actor, 2.0);
        let batch = 3;
        let obs = random_vec(&mut rng, batch * 5, 1.0);
        let coord = random_vec(&mut rng, batch * 3, 1.0);
        let c = random_vec(&mut rng, batch * 3, 1.0);
        let loss = |a: &Actor, o: &[f32], k: &[f32]| {
            dot(&c, a.forward(o, k, batch, &mut ActorTape::default()))
        };
        let mut tape = ActorTape::default();
        actor.forward(&obs, &coord, batch, &mut tape);
        let mut g = actor.zero_gradients();
        let grads = actor.backward(&mut tape, &c, Some(&mut g), ActorWrt::ObsAndCoord);
        let (d_obs, d_coord) = (grads.obs.to_vec(), grads.coord.to_vec());
        let only_coord = actor
            .backward(&mut tape, &c, None, ActorWrt::Coord)
            .coord
            .to_vec();
        assert_eq!(only_coord, d_coord);
        check_input_grad(&d_obs, &obs, |o| loss(&actor, o, &coord), "actor d_obs");
        check_input_grad(&d_coord, &coord, |k| loss(&actor, &obs, k), "actor d_coord");
        check_param_grad(
            g.as_slice(),
            &mut actor,
            |a| loss(a, &obs, &coord),
            "actor params",
        );
    }
}
