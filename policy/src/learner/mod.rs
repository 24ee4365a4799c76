//! The HMAAC learners (section III-B, Algorithm 1), transport-agnostic: they consume and
//! produce plain vectors, so the in-process lab, the onboard process and the groundstation can
//! all drive them over whatever link they have. Pure: every random draw comes from an RNG the
//! caller passes in.
//!
//! - [`UavLearner`]: one UAV's actor `mu_i(o_i, a_c)`, critic `Q_i(o_i, a_i)`, their targets,
//!   Adams, OU noise and local replay `D_i`. [`UavLearner::update`] is the critic step of
//!   eqs. 6-7 and the actor step of eq. 2 (with `a_c` from the buffer), then the soft target
//!   updates; [`UavLearner::coord_gradient`] is the UAV half of eq. 5, the `dQ_i/da_c` a
//!   connected UAV uploads.
//! - [`CpLearner`]: the CP's high-level policy `mu_h` with its Adam and a bounded window of
//!   forward tapes keyed by [`StepKey`]; [`CpLearner::apply_gradient`] is the CP half of eq. 5
//!   (gradient ascent on `Q_i` through `mu_h`) for a step still cached, and refuses (counts as
//!   dropped) a late one.

mod cp;
mod uav;

pub use cp::{CpLearner, DEFAULT_CACHE_WINDOW_STEPS, StepKey};
pub use uav::{UavLearner, UpdateStats};

#[cfg(test)]
mod tests;
