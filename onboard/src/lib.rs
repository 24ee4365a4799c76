//! The companion-computer runtime of one UAV: reads the autopilot over MAVLink, builds its
//! observation, acts with its frozen actor on the last coordination action it received, sends
//! offboard setpoints, fine-tunes its local critic, and talks to the Coordination Point.
//!
//! # Layout
//!
//! - [`cp_link`]: the UDP link to the Coordination Point (observations and gradients up, the
//!   newest coordination action held by the step protocol's rule, `policy::step_protocol`;
//!   signed when a key is configured).
//! - [`config`]: `config/onboard.toml`, validated once into [`config::Config`].
//! - [`autopilot_link`]: the MAVLink link to the autopilot over UDP or serial (codec, `.tlog`
//!   recording; signed when `[autopilot.signing]` has a key).
//! - [`replay_file`]: a signed link's replay state on disk (the CP link's and the autopilot
//!   link's), restored at connect and saved off the event loop.
//! - [`autopilot_url`]: the autopilot connection URL (`udpout:`, `udpin:`, `serial:`).
//! - [`checkpoint`]: this vehicle's actor (and critic, targets, Adam) from a `lab train` run
//!   checkpoint, every mismatch a clear error before any weights are read.
//! - [`learning`]: the learner thread (critic fine-tuning, optional actor, `dQ/da_c` for the
//!   CP) behind bounded, never-blocking channels.
//! - [`pilot`]: the frozen HMAAC actor as a [`runtime::Pilot`] (task observation builder, the
//!   newest coordination action of its episode, task action scaling; transitions and gradient requests to the
//!   learner, gradients out through [`runtime::Pilot::poll_uploads`]).
//! - [`record`]: `--record-observations FILE`, every decision's inputs, command and
//!   observation as JSON lines (the lab/sitl parity test reads them).
//! - [`runtime`]: the event loop: start-up, a [`runtime::Pilot`] per decision step, safe
//!   setpoints, failsafes, land on shutdown; one method per event over [`pacing`], the pure
//!   clock rules (decisions due, heartbeats, link lost and back, pilot stalled).
//! - [`safety`]: velocity and yaw-rate clamps and the geofence applied to every setpoint.
//! - [`tracking`]: the reference trajectory (the lab world's motion from each velocity
//!   request) sent as position, velocity and acceleration setpoints (pure).
//! - [`tlog`]: `.tlog` recording of the autopilot link (pymavlink / MAVProxy format).
//! - [`vehicle_view`]: the autopilot's state as its MAVLink stream shows it (pure).
//! - [`startup`]: heartbeat, position, setpoint stream, arm, take-off, OFFBOARD (pure state machine).
//!
//! - [`app`]: the process put together (pilot, learner thread, links, runtime, stop reports);
//!   the binary (`main.rs`) parses the flags and calls [`app::fly`] or [`app::check_config`]:
//!   `--pilot actor --checkpoint DIR` flies vehicle I's actor `agents.{I}.actor` and learns
//!   online; `--pilot hold` is the bring-up flight.

pub mod app;
pub mod autopilot_link;
pub mod autopilot_url;
pub mod checkpoint;
pub mod config;
pub mod cp_link;
pub mod learning;
pub mod pacing;
pub mod pilot;
pub mod record;
pub mod replay_file;
pub mod runtime;
pub mod safety;
pub mod startup;
pub mod tlog;
pub mod tracking;
pub mod vehicle_view;
