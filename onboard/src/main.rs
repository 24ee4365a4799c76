//! `onboard`: the HMAAC companion-computer runtime of one UAV.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    name = "onboard",
    version,
    about = "HMAAC companion-computer runtime of one UAV"
)]
struct Cli {
    /// Config file (default: the embedded config/onboard.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// 0-based vehicle index (MAVLink system id = index + 1), 0..=199.
    #[arg(long, default_value_t = 0)]
    vehicle: usize,
    /// Validate the config, print it and exit.
    #[arg(long)]
    check_config: bool,
    /// Who flies: `hold` takes off, enters OFFBOARD and holds position (a bring-up check of the
    /// autopilot link and the failsafes). The HMAAC actor pilot needs a trained checkpoint, which
    /// the training issue provides.
    #[arg(long, value_enum)]
    pilot: Option<PilotKind>,
    /// Record the autopilot link to this `.tlog` (readable by pymavlink's mavlogdump.py).
    #[arg(long)]
    tlog: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PilotKind {
    /// Hold position once in OFFBOARD.
    Hold,
}

/// Asks for no motion: the safety layer turns it into a position hold.
struct HoldPilot;

impl onboard::runtime::Pilot for HoldPilot {
    fn decide(
        &mut self,
        _input: &onboard::runtime::DecisionInput<'_>,
    ) -> onboard::runtime::Decision {
        onboard::runtime::Decision {
            request: [0.0, 0.0, 0.0],
            upload: None,
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("onboard: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let vehicle = msg::ids::VehicleId::new(cli.vehicle)
        .with_context(|| format!("--vehicle {} is outside 0..=199", cli.vehicle))?;
    let config = onboard::config::Config::load(cli.config.as_deref())
        .context("loading the onboard config")?;
    if let Some(key) = config
        .signing
        .load_key()
        .context("loading the CP-link signing key")?
    {
        tracing::info!(?key, "CP link is signed");
    }
    if cli.check_config {
        let _ = writeln!(
            std::io::stdout().lock(),
            "vehicle {vehicle} (system id {}), autopilot {}",
            vehicle.system_id(),
            config.autopilot_for(vehicle)
        );
        // a closed pipe (`| head`) is not an error
        let _ = writeln!(std::io::stdout().lock(), "{config:#?}");
        return Ok(());
    }
    let Some(PilotKind::Hold) = cli.pilot else {
        bail!(
            "no pilot: the HMAAC actor pilot needs a trained checkpoint (not available yet); \
             use `--pilot hold` for a bring-up flight or `--check-config`"
        );
    };
    let tlog = cli
        .tlog
        .as_deref()
        .map(onboard::tlog::TlogWriter::create)
        .transpose()
        .context("opening the .tlog")?;
    let url = config.autopilot_for(vehicle);
    let params = onboard::runtime::RuntimeParams {
        vehicle,
        safety: config.safety,
        startup: onboard::startup::StartupParams {
            takeoff_alt_m: config.flight.takeoff_alt_m,
            ..onboard::startup::StartupParams::default()
        },
        decision_period: config.flight.decision_period,
        on_shutdown: config.flight.on_shutdown,
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = runtime.block_on(async {
        let link = onboard::autopilot_link::AutopilotLink::connect(&url, vehicle.system_id(), tlog)
            .await?;
        tracing::info!(vehicle = vehicle.index(), autopilot = %url, "connected");
        onboard::runtime::run(link, None, params, Box::new(HoldPilot), shutdown_signal())
            .await
            .map_err(anyhow::Error::from)
    })?;
    tracing::info!(
        decisions = summary.decisions,
        setpoints = summary.setpoints,
        reached_offboard = summary.reached_offboard,
        "onboard stopped"
    );
    Ok(())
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
    tracing::info!("stopping: commanding the shutdown action");
}
