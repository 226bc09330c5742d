//! `cleave watch`: the daemon on a folder (see `cleave::daemon`).

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;
use cleave::settings::{Config, LogFormat, LogLevel, limits};
use tracing_subscriber::EnvFilter;

use super::flags;

/// Arguments of `cleave watch`.
#[derive(Args)]
pub(crate) struct WatchArgs {
    /// The configuration file (TOML; see config/cleave.toml). Every key is optional.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The daemon's root folder (inbox/, work/, outbox/, done/, failed/); overrides
    /// `root` in the configuration.
    #[arg(long, value_name = "DIR")]
    root: Option<PathBuf>,
    /// Jobs run at once; overrides `workers` in the configuration.
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          value_parser = flags::whole::<usize>(limits::WORKERS))]
    workers: Option<usize>,
}

pub(crate) fn run(args: WatchArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => Config::load(path)?,
        None if args.root.is_some() => Config::default(),
        None => anyhow::bail!("give --config FILE or --root DIR"),
    };
    if let Some(root) = args.root {
        config.root = root;
    }
    if let Some(workers) = args.workers {
        config.workers = workers;
    }
    config.validate()?;
    init_logging(config.log.level, config.log.format)?;
    // Its errors name the folder or file at fault; a prefix would only lengthen them.
    cleave::daemon::service::run(config)?;
    Ok(())
}

/// Human-readable lines with colour on a terminal; plain lines otherwise, stamped with
/// the time unless journald collects them (it stamps each line itself).
fn init_logging(level: LogLevel, format: LogFormat) -> anyhow::Result<()> {
    // CLEAVE_LOG (a tracing filter such as `debug`) overrides the configured level.
    let level: tracing::Level = level.into();
    let filter =
        EnvFilter::try_from_env("CLEAVE_LOG").unwrap_or_else(|_| EnvFilter::new(level.as_str()));
    let human = match format {
        LogFormat::Human => true,
        LogFormat::Plain => false,
        LogFormat::Auto => std::io::stderr().is_terminal(),
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false);
    // systemd sets JOURNAL_STREAM for a service whose output goes to the journal.
    let journald = std::env::var_os("JOURNAL_STREAM").is_some();
    let result = if human {
        builder.try_init()
    } else if journald {
        builder.with_ansi(false).without_time().try_init()
    } else {
        builder.with_ansi(false).try_init()
    };
    result.map_err(|e| anyhow::anyhow!("cannot start logging: {e}"))
}
