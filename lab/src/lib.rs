//! `lab`: the in-process laboratory. It runs the same world, task and learners as the deployed
//! stack with no sockets: training, evaluation, the paper's experiments and benchmarks.
//!
//! # Layout
//!
//! - [`config`]: `config/lab.toml` (`seed`, `[task]`, `[world]`, `[link]`), validated once into
//!   [`config::Config`].
//! - [`baselines`]: classical policies; [`baselines::RandomWalk`] for now.
//! - [`episode`]: one episode of the kinematic world driven by a policy, recorded (trajectories,
//!   episode metrics) and turned into a figure; `lab render`.
//! - [`link_check`]: `lab link`, the link model run alone over a message stream, with a report
//!   of measured against configured loss, loss-run lengths, latency, duplicates and reordering.
//! - [`bench`](mod@bench): `lab bench`, throughput benchmarks (the quadrotor physics + PX4 cascade against
//!   a NumPy baseline of the same model; the kinematic world with every observation), as a
//!   table or one JSON object.
//! - [`radio`]: the in-process UAV <-> CP radio (one seeded link per UAV on the decision-step
//!   timeline), shared by training and evaluation.
//! - [`plot`]: PNG line charts (with spread bands) in the vendored DejaVu Sans font.
//! - [`render`]: a PNG of one episode (area, buildings, shadow zones, CP, trajectories, victims).
//! - [`train`]: `lab train --algo hmaac`, HMAAC trained in-process over the lossy link
//!   (Algorithm 1), with `metrics.csv`, `training.png` and a checkpoint.
//!
//! - [`experiment`]: `lab experiment fig4..fig8|scaling|all`, the paper's Section IV figures
//!   (train, freeze, test on unseen layouts, several seeds) plus a scaling study and a summary.
//!
//! The swarm launcher arrives with its issue.

pub mod baselines;
pub mod bench;
pub mod config;
pub mod episode;
pub mod eval;
pub mod experiment;
pub mod link_check;
pub mod plot;
pub mod progress;
pub mod radio;
pub mod render;
pub mod train;
pub mod trained;
