//! The Coordination Point (CP): collects observations from every UAV over one lossy UDP socket,
//! runs the high-level policy, sends each UAV its coordination action and applies the gradients
//! the UAVs upload: accumulated as they arrive, one backward pass per step (run as the step's
//! last gradient arrives, in the idle time between decision steps, else at the next one) and one
//! Adam step at the start of each decision step, before its coordination actions (the rule `lab
//! train` uses, up to floating-point order; see [`hmaac`]).
//!
//! # Layout
//!
//! - [`checkpoint`]: `mu_h` from a `lab train` run checkpoint, periodic atomic checkpoints of
//!   the CP learner (weights + Adam) on a writer thread, and resuming from them.
//! - [`config`]: `config/groundstation.toml`, loaded and validated once into [`config::Config`].
//! - [`fleet`]: the per-UAV table (address, latest observation by the step protocol's rule,
//!   `policy::step_protocol`, and its age, counters; pure).
//! - [`hmaac`]: the HMAAC high-level policy (`policy::learner::CpLearner`) as the runtime's
//!   coordinator, with every network input checked first.
//! - [`outbox`]: a decision step's datagrams handed to the kernel in batches (`sendmmsg` on
//!   Linux), each with its own destination and result.
//! - [`recycle`]: vectors of short-lived borrows that keep their allocation from use to use.
//! - [`runtime`]: the event loop on one UDP socket: observations in (each vehicle's only from its
//!   latched address, [`fleet::Fleet::accepts_from`]), a decision step when all UAVs reported or
//!   the deadline passed, coordination actions out, gradients recorded by the
//!   [`runtime::Coordinator`] (the high-level policy) for its next decision step.
//! - [`step_gate`]: which observation keys may start and key a decision step (a bounded window
//!   past the last step, the team followed when most of it moved on, the key most vehicles
//!   report; pure).
//!
//! - [`app`]: the process put together (learner, where `mu_h` starts, team map, checkpoint
//!   writer, socket, runtime, stop reports). The binary (`main.rs`) parses the flags and calls
//!   [`app::serve`] or [`app::check_config`]: `--checkpoint DIR` starts `mu_h` from a run
//!   checkpoint, `[checkpoint] dir` is resumed from unless `--fresh`, `--stats-out FILE`
//!   exports the per-UAV statistics.

pub mod app;
pub mod checkpoint;
pub mod config;
pub mod fleet;
pub mod hmaac;
pub mod outbox;
pub mod recycle;
pub mod runtime;
pub mod step_gate;
