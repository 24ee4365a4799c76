//! `lab`: in-process runs of the HMAAC stack (the subcommands are in [`lab::command`]).

use std::process::ExitCode;

use clap::Parser as _;

/// The system allocator, counting the allocations of the threads a bench tracks (the `cp`
/// bench's allocations per step; see `lab::bench::alloc_count`).
#[global_allocator]
static ALLOCATOR: lab::bench::alloc_count::Counting = lab::bench::alloc_count::Counting;

fn main() -> ExitCode {
    lab::bench::alloc_count::mark_installed();
    tracing_subscriber::fmt()
        .with_env_filter(
            // warnings show unless RUST_LOG says otherwise
            tracing_subscriber::EnvFilter::builder()
                .with_default_directive(tracing_subscriber::filter::LevelFilter::WARN.into())
                .from_env_lossy(),
        )
        .with_writer(std::io::stderr)
        .init();
    match lab::command::run(lab::command::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("lab: {err:#}");
            ExitCode::FAILURE
        }
    }
}
