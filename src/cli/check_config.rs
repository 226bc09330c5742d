//! `cleave check-config`: read and validate a daemon configuration without starting it.

use std::path::PathBuf;

use clap::Args;
use cleave::daemon::config::Config;
use cleave::search::Method;

/// Arguments of `cleave check-config`.
#[derive(Args)]
pub(crate) struct CheckConfigArgs {
    /// The configuration file (e.g. config/cleave.toml).
    file: PathBuf,
}

pub(crate) fn run(args: CheckConfigArgs) -> anyhow::Result<()> {
    // The error already names the file, line and key: no context to add.
    let config = Config::load(&args.file)?;
    let method = match config.search.method {
        Method::Moga => "moga",
        Method::Cmaes => "cmaes",
    };
    println!(
        "{}: OK (root {}, {} worker{}, method {method})",
        args.file.display(),
        config.root.display(),
        config.workers,
        if config.workers == 1 { "" } else { "s" },
    );
    Ok(())
}
