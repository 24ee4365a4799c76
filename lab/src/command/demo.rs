//! `lab demo`: the main job.

use anyhow::Result;

use super::{Loaded, bin_dir, print_stdout};
use crate::demo::DemoRequest;

/// `lab demo` flags: the demo's request and how to print its comparison.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    #[command(flatten)]
    request: DemoRequest,
    /// Print exactly one JSON object on stdout instead of the table.
    #[arg(long)]
    json: bool,
}

impl DemoArgs {
    /// Runs the demo and prints its comparison.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let config_text = loaded.text()?;
        let bins = bin_dir()?;
        let interrupted = crate::swarm::supervisor::watch_interrupts()?;
        let report = crate::demo::run(
            &loaded.config,
            &config_text,
            &self.request,
            &bins,
            &interrupted,
            |line| eprintln!("lab demo: {line}"),
        )?;
        if self.json {
            print_stdout(&format!("{}\n", report.json()))
        } else {
            print_stdout(&report.table())
        }
    }
}
