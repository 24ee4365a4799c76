//! `lab swarm`: one search episode of the deployed stack.

use anyhow::Result;

use super::{Loaded, bin_dir, print_stdout};
use crate::swarm::SwarmRequest;

/// `lab swarm` flags: the flight's request and how to print its results.
#[derive(Debug, clap::Args)]
pub struct SwarmArgs {
    #[command(flatten)]
    request: SwarmRequest,
    /// Print exactly one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
}

impl SwarmArgs {
    /// Resolves the checkpoint (training one if needed), flies and prints the results.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let request = &self.request;
        let config_text = loaded.text()?;
        let bins = bin_dir()?;
        // fail before any training when a binary is missing
        crate::swarm::binaries(&bins)?;
        let checkpoint = crate::swarm::resolve_checkpoint(&loaded.config, request, |line| {
            eprintln!("lab swarm: {line}");
        })?;
        // from here on Ctrl-C/SIGTERM stop the children first
        let interrupted = crate::swarm::supervisor::watch_interrupts()?;
        let report = crate::swarm::run(
            &loaded.config,
            &config_text,
            request,
            &bins,
            &checkpoint,
            &interrupted,
        )?;
        if self.json {
            print_stdout(&format!("{}\n", report.json()))
        } else {
            print_stdout(&report.table())
        }
    }
}
