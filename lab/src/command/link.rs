//! `lab link`: the link model run alone, measured against its config.

use anyhow::Result;

use super::{Loaded, PROBABILITY, in_range, print_stdout};

/// `lab link` flags.
#[derive(Debug, clap::Args)]
pub struct LinkArgs {
    /// Override the loss probability of both directions (0..=1).
    #[arg(long, value_parser = in_range(PROBABILITY))]
    loss: Option<f64>,
    /// Messages per vehicle and direction.
    #[arg(long, default_value_t = 100_000)]
    messages: u64,
    /// Number of vehicles (each has its own seeded link).
    #[arg(long, default_value_t = 6)]
    vehicles: u32,
    /// Override the config's seed.
    #[arg(long)]
    seed: Option<u64>,
}

impl LinkArgs {
    /// Runs the link model and prints its table.
    pub fn run(self, loaded: &Loaded) -> Result<()> {
        let config = &loaded.config;
        let mut link = config.link;
        if let Some(p) = self.loss {
            link.uplink.loss_probability = p;
            link.downlink.loss_probability = p;
        }
        let reports = crate::link_check::run(
            &link,
            self.seed.unwrap_or(config.seed),
            self.vehicles,
            self.messages,
            config.task.episode.decision_period,
        );
        print_stdout(&crate::link_check::table(&reports))
    }
}
