//! `lab`: the in-process laboratory. It runs the same world, task and learners as the deployed
//! stack: training, evaluation, the paper's experiments and benchmarks without sockets, and the
//! deployed stack itself as supervised processes (`lab swarm`, `lab demo`).
//!
//! # Layout
//!
//! - [`config`]: `config/lab.toml` (`seed`, `[task]`, `[world]`, `[link]`, `[net]`), validated
//!   once into [`config::Config`].
//! - [`radio`]: the in-process UAV <-> CP radio (one seeded link per UAV on the decision-step
//!   timeline), shared by training, evaluation and the baselines that talk.
//! - [`train`]: `lab train --algo hmaac|maac|reinforce`: one driver (world, observations,
//!   metrics, checkpoints, `--resume`) and one [`train::Learners`] per algorithm.
//! - [`eval`]: `lab eval`, a [`eval::TeamPolicy`] on the test layouts; [`trained`] flies
//!   checkpoints as team policies (HMAAC over the radio, as deployed).
//! - [`export`]: `lab export`, the deployment export of an HMAAC run (what `models/` ships).
//! - [`model`]: the shipped model `models/hmaac-n6` and when it fits a team and config.
//! - [`known`]: the UAVs' known explored maps of `[net] share_team_map` (own map merged with
//!   the CP's team maps received), shared by training and the frozen HMAAC team.
//! - [`baselines`]: classical team policies (random walk, boustrophedon, greedy frontier).
//! - [`experiment`]: `lab experiment fig4..fig8|scaling|all`, the paper's Section IV figures
//!   (train, freeze, test on unseen layouts, several seeds) plus a scaling study and a summary.
//! - [`swarm`]: `lab swarm`, the deployed stack (sitl, groundstation, N onboard) as supervised
//!   child processes flying one search episode, with its results table, JSON and figure.
//! - [`demo`]: `lab demo`, the main job: train, evaluate, fly in sitl, compare.
//! - [`episode`]: one episode of the kinematic world driven by a policy, recorded and turned
//!   into a figure; [`render`] paints it.
//! - [`command`]: the command line, one file per subcommand (its flags and its `run`);
//!   `src/main.rs` only sets up logging and calls [`command::run`].
//! - [`link_check`]: `lab link`, the link model run alone, measured against its config.
//! - [`bench`](mod@bench): `lab bench`, the hot paths next to their baselines (quad physics vs
//!   NumPy, the world, the policy vs NumPy, the CP loop over loopback UDP).
//! - [`plot`]: PNG line charts (with spread bands) in the vendored DejaVu Sans font;
//!   [`progress`]: progress bars for long work.

pub mod baselines;
pub mod bench;
pub mod command;
pub mod config;
pub mod demo;
pub mod episode;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod known;
pub mod link_check;
pub mod model;
pub mod plot;
pub mod progress;
pub mod radio;
pub mod render;
pub mod swarm;
pub mod train;
pub mod trained;
