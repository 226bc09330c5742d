//! The `cleave` command line. It only parses, runs and maps outcomes to exit codes:
//! 0 success, 1 the input could not be processed (one line saying why), 2 bad usage.

mod cli;

use std::process::ExitCode;

// A search allocates a few meshes per evaluation on every core; glibc's malloc locks
// its arenas between the threads, mimalloc keeps a heap per thread.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main()
}
