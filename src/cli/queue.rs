//! `cleave queue continue`: the operator's word that the printer's bed is clear.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use cleave::daemon::folders::{Folders, write_atomic};

/// Arguments of `cleave queue`.
#[derive(Args)]
pub(crate) struct QueueArgs {
    #[command(subcommand)]
    action: QueueAction,
}

#[derive(Subcommand)]
enum QueueAction {
    /// The bed is clear: let the daemon start the next print on that printer.
    Continue {
        /// The daemon's root folder.
        #[arg(long, value_name = "DIR")]
        root: PathBuf,
        /// The printer whose bed is clear (needed when the farm has several).
        #[arg(long, value_name = "NAME")]
        printer: Option<String>,
    },
}

pub(crate) fn run(args: QueueArgs) -> anyhow::Result<()> {
    match args.action {
        QueueAction::Continue { root, printer } => {
            if !root.join("inbox").is_dir() {
                anyhow::bail!(
                    "{} is not a cleave daemon root (no inbox/ in it)",
                    root.display()
                );
            }
            let folders = Folders::new(&root);
            let names = farm_printers(&folders);
            let file = match printer {
                Some(name) => {
                    if !names.is_empty() && !names.contains(&name) {
                        anyhow::bail!(
                            "the farm has no printer named {name:?} (it has {})",
                            names.join(", ")
                        );
                    }
                    if !cleave::settings::is_printer_name(&name) {
                        anyhow::bail!("{name:?} is not a printer's name");
                    }
                    folders.bed_cleared(&name)
                }
                None if names.len() > 1 => anyhow::bail!(
                    "the farm has {} printers ({}): say whose bed is clear with --printer NAME",
                    names.len(),
                    names.join(", ")
                ),
                None => folders.bed_cleared_any(),
            };
            write_atomic(&file, b"")?;
            println!("bed marked clear; the next print starts when the daemon sees it");
            Ok(())
        }
    }
}

/// The printers the running (or last) daemon listed in `status.json`; none when it
/// cannot be read.
fn farm_printers(folders: &Folders) -> Vec<String> {
    let Ok(text) = std::fs::read_to_string(folders.status_file()) else {
        return Vec::new();
    };
    let Ok(status) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Vec::new();
    };
    status["printers"]
        .as_array()
        .map(|ps| {
            ps.iter()
                .filter_map(|p| p["name"].as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default()
}
