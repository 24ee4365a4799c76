//! `lab export`: the deployment export of an HMAAC run.

use std::path::PathBuf;

use anyhow::Result;
use policy::checkpoint::run::ExportedUavs;

use super::{Loaded, print_stdout};

/// `lab export` flags.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A `lab train --algo hmaac` output directory (or its checkpoint.json).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output directory (its checkpoint.json is replaced).
    #[arg(long)]
    out: PathBuf,
}

impl ExportArgs {
    /// Writes the export and prints what it holds.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let report = crate::export::export(&loaded.config, &self.checkpoint, &self.out)?;
        print_stdout(&format!(
            "{}: {} UAVs ({}), {:.2} MB\n",
            report.manifest.display(),
            report.agents,
            match report.uavs {
                ExportedUavs::Shared => "one set of UAV networks for all",
                ExportedUavs::PerUav => "each UAV's own networks",
            },
            report.bytes as f64 / 1e6
        ))
    }
}
