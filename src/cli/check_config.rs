//! `cleave check-config`: read and validate a daemon configuration without starting it.

use std::path::PathBuf;

use clap::Args;
use cleave::search::Method;
use cleave::settings::Config;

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
        Method::Hybrid => "hybrid",
        Method::Moga => "moga",
        Method::Cmaes => "cmaes",
    };
    let slicer = match &config.slicer {
        Some(s) => format!(", slicer {}", s.executable.display()),
        None => String::new(),
    };
    let printer = match &config.printer {
        Some(p) if p.auto_print => format!(", printer {} (auto print)", p.port.display()),
        Some(p) => format!(", printer {}", p.port.display()),
        None => String::new(),
    };
    println!(
        "{}: OK (root {}, {} worker{}, method {method}{slicer}{printer})",
        args.file.display(),
        config.root.display(),
        config.workers,
        if config.workers == 1 { "" } else { "s" },
    );
    if let Some(s) = &config.slicer {
        // A daemon whose slicer is missing still cuts, but every job reports
        // "sliced: failed": say so now rather than at the first job.
        if let Err(e) = s.slicer(config.search.build_volume_mm).version() {
            println!("warning: {e}");
        }
    }
    Ok(())
}
