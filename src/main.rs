//! The `cleave` command line. It only parses, runs and maps outcomes to exit codes:
//! 0 success, 1 the input could not be processed (one line saying why), 2 bad usage.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
