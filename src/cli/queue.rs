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
    /// The bed is clear: let the daemon start the next print.
    Continue {
        /// The daemon's root folder.
        #[arg(long, value_name = "DIR")]
        root: PathBuf,
    },
}

pub(crate) fn run(args: QueueArgs) -> anyhow::Result<()> {
    match args.action {
        QueueAction::Continue { root } => {
            if !root.join("inbox").is_dir() {
                anyhow::bail!(
                    "{} is not a cleave daemon root (no inbox/ in it)",
                    root.display()
                );
            }
            let folders = Folders::new(&root);
            write_atomic(&folders.bed_cleared(), b"")?;
            println!("bed marked clear; the next print starts when the daemon sees it");
            Ok(())
        }
    }
}
