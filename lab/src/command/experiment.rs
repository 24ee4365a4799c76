//! `lab experiment`: the paper's figures and the scaling study.

use anyhow::Result;

use super::{Loaded, print_stdout};
use crate::experiment::ExperimentRequest;

/// Runs the experiments of `request` and prints what was done.
pub fn run(request: &ExperimentRequest, loaded: &Loaded) -> Result<()> {
    let done = crate::experiment::run(&loaded.config, request)?;
    print_stdout(&format!(
        "experiment: {} trainings run, {} reused, {} evaluations in {:.1} s; wrote {} in {}\n",
        done.trainings_run,
        done.trainings_cached,
        done.evaluations,
        done.elapsed.as_secs_f64(),
        done.files.join(", "),
        request.out.display()
    ))
}
