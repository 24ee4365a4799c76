//! `lab experiment`: the paper's figures and the scaling study.

use anyhow::{Context, Result};

use super::{Loaded, print_stdout};
use crate::experiment::ExperimentRequest;

/// Runs the experiments of `request` and prints what was done; with `--emit-jobs` writes the
/// plan's trainings as commands instead, with `--job K` runs one of them.
pub fn run(request: &ExperimentRequest, loaded: &Loaded) -> Result<()> {
    if let Some(file) = &request.emit_jobs {
        let exe = std::env::current_exe().context("the path of this lab binary")?;
        let lines =
            crate::experiment::job_lines(&loaded.config, request, &exe, loaded.path.as_deref())?;
        let mut text = lines.join("\n");
        text.push('\n');
        std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
        return print_stdout(&format!(
            "experiment: {} trainings written to {} (one command a line, e.g. `parallel -j N < \
             {}`); then run this command again without --emit-jobs to evaluate and draw\n",
            lines.len(),
            file.display(),
            file.display()
        ));
    }
    if let Some(k) = request.job {
        let (dir, trained) = crate::experiment::run_job(&loaded.config, request, k)?;
        return print_stdout(&format!(
            "experiment job {k}: {} {}\n",
            if trained {
                "trained"
            } else {
                "found in the cache"
            },
            dir.display()
        ));
    }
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
