//! `lab`: the in-process laboratory. It runs the same world, task and learners as the deployed
//! stack with no sockets: training, evaluation, the paper's experiments and benchmarks.
//!
//! # Layout
//!
//! - [`config`]: `config/lab.toml`, validated once into [`config::Config`].
//! - [`link_check`]: `lab link`, the link model run alone over a message stream, with a report
//!   of measured against configured loss, loss-run lengths, latency, duplicates and reordering.
//! - [`bench`]: `lab bench`, throughput benchmarks (the quadrotor physics + PX4 cascade against
//!   a NumPy baseline of the same model), as a table or one JSON object.
//! - [`plot`]: PNG line charts (with spread bands) in the vendored DejaVu Sans font.
//! - [`render`]: a PNG of one episode (area, buildings, shadow zones, CP, trajectories, victims).
//!
//! Training, evaluation, experiments and the swarm launcher arrive with their issues.

pub mod bench;
pub mod config;
pub mod link_check;
pub mod plot;
pub mod render;
