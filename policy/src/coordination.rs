//! The UAV half of HMAAC's eq. 5: the coordination gradient `g_i` a UAV uploads to the CP.
//!
//! ```text
//! g_i = d Q_i(o_i, mu_i(o_i, a_c)) / d a_c = (d mu_i / d a_c)^T (d Q_i / d a)      [batch x k]
//! ```
//!
//! The CP ascends `sum_i Q_i` through `mu_h` by backpropagating `dL/da_c,i = -g_i` with
//! [`crate::HighLevelPolicy::backward`] on the tape it cached for that step.

use crate::actor::{Actor, ActorTape, ActorWrt};
use crate::critic::{Critic, CriticTape};

/// `g = dQ(o, mu(o, a_c))/da_c [batch x coord_dim]`, given the last passes on the tapes:
/// `a = actor.forward(o, a_c)` on `actor_tape`, then `critic.forward(o, a)` on `critic_tape`.
/// Changes no parameters or gradients; does not allocate after warm-up.
pub fn coord_gradient<'t>(
    actor: &Actor,
    critic: &Critic,
    actor_tape: &'t mut ActorTape,
    critic_tape: &mut CriticTape,
) -> &'t [f32] {
    let dq_da = critic.action_gradient(critic_tape);
    actor
        .backward(actor_tape, dq_da, None, ActorWrt::Coord)
        .coord
}
