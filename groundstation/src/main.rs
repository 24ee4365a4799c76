//! `groundstation`: the HMAAC Coordination Point (flags, logging and signals; the process
//! itself is [`groundstation::app`]).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(name = "groundstation", version, about = "HMAAC Coordination Point")]
struct Cli {
    /// Config file (default: the embedded config/groundstation.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Validate the config, print it and exit.
    #[arg(long)]
    check_config: bool,
    /// Start the high-level policy from this run checkpoint's `high_level` (a `lab train`
    /// output directory or its checkpoint.json; with its Adam state when saved). Ignored when
    /// the CP resumes from its own `[checkpoint] dir`, unless `--fresh`.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Do not resume from the checkpoint in `[checkpoint] dir` (it is overwritten by the next
    /// checkpoint).
    #[arg(long)]
    fresh: bool,
    /// On shutdown, write the per-UAV statistics here: CSV when the name ends in `.csv`, else
    /// JSON.
    #[arg(long)]
    stats_out: Option<PathBuf>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("groundstation: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let config = groundstation::config::Config::load(cli.config.as_deref())
        .context("loading the groundstation config")?;
    if cli.check_config {
        let source = cli.config.as_deref().map_or_else(
            || "the embedded groundstation config".to_owned(),
            |p| p.display().to_string(),
        );
        let text = groundstation::app::check_config(&config)
            .with_context(|| format!("{source} ([checkpoint] dir, [signing] key_file)"))?;
        // a closed pipe (`| head`) is not an error
        let _ = std::io::stdout().lock().write_all(text.as_bytes());
        return Ok(());
    }
    let start = groundstation::app::Start {
        checkpoint: cli.checkpoint,
        fresh: cli.fresh,
        stats_out: cli.stats_out,
    };
    Ok(groundstation::app::serve(
        &config,
        &start,
        shutdown_signal(),
    )?)
}

/// Completes on Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(err) => {
                tracing::error!(%err, "no SIGTERM handler");
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        () = term => {}
    }
}
