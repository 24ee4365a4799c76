//! The Coordination Point (CP): collects observations from every UAV over one lossy UDP socket,
//! runs the high-level policy, sends each UAV its coordination action and applies the gradients
//! the UAVs upload.
//!
//! # Layout
//!
//! - [`config`]: `config/groundstation.toml`, loaded and validated once into [`config::Config`].
//!
//! The runtime (UDP socket, per-UAV table, policy step, checkpoints) arrives with the
//! onboard/groundstation issue; until then the binary validates configs (`--check-config`).

pub mod config;
