//! Argument parsing and the subcommands.

mod batch;
mod bench;
mod check_config;
mod connector_args;
mod cut;
mod decompose;
mod flags;
mod inspect;
mod jobs;
mod orient;
mod print;
mod progress;
mod queue;
mod verify;
mod watch;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use cleave::mesh::Mesh;
use cleave::printability::{OverhangOptions, PoseMode, PoseOptions};
use cleave::settings::{SearchSettings, limits};

/// Cut hard-to-print models into pieces that print without support material.
#[derive(Parser)]
#[command(name = "cleave", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Report a model's size, topology, overhang as stored and its best print pose.
    Inspect(inspect::InspectArgs),
    /// Write the model rotated into its best print pose, resting on z = 0.
    Orient(orient::OrientArgs),
    /// Cut the model with one plane and write every resulting piece.
    Cut(cut::CutArgs),
    /// Find the cuts that leave the least overhang and write print-ready pieces.
    Decompose(decompose::DecomposeArgs),
    /// Cut a model by a given genome (or a stored solution) and write its pieces.
    Apply(decompose::ApplyArgs),
    /// Measure the speed of the geometry core on one or more models.
    Bench(bench::BenchArgs),
    /// Read and validate a daemon configuration file (see config/cleave.toml).
    CheckConfig(check_config::CheckConfigArgs),
    /// Stream a G-code file to a printer on a serial port.
    Print(print::PrintFileArgs),
    /// Connect to a printer and show its firmware and capabilities.
    Printer(print::PrinterArgs),
    /// Tell the daemon's print queue that the printer's bed is clear.
    Queue(queue::QueueArgs),
    /// Submit model files to the shared queue (`[queue]`), from any machine.
    Submit(jobs::SubmitArgs),
    /// List the shared queue's jobs.
    Jobs(jobs::JobsArgs),
    /// Slice a result into G-code and measure the support material the cut saves.
    Verify(verify::VerifyArgs),
    /// Run the daemon: every STL dropped into ROOT/inbox comes out in ROOT/outbox.
    Watch(watch::WatchArgs),
}

/// Settings of the overhang rule and pose search shared by several subcommands.
#[derive(Args, Clone, Debug)]
pub(crate) struct PrintArgs {
    /// Faces steeper than this many degrees from vertical, facing down, overhang.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().critical_angle_deg,
          value_parser = flags::number(limits::CRITICAL_ANGLE_DEG))]
    critical_angle: f64,
    /// Faces within this height of the lowest point rest on the bed (mm).
    #[arg(long, value_name = "MM", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().bed_tolerance_mm,
          value_parser = flags::number(limits::BED_TOLERANCE_MM))]
    bed_tolerance: f64,
    /// Allow any build direction, even one the part cannot stand in (comparison only).
    #[arg(long)]
    unconstrained: bool,
}

impl PrintArgs {
    fn pose_mode(&self) -> PoseMode {
        if self.unconstrained {
            PoseMode::Unconstrained
        } else {
            PoseMode::Stable
        }
    }

    /// The pose options of `inspect` and `orient` (no build volume).
    fn pose_options(&self) -> PoseOptions {
        let overhang = OverhangOptions::default()
            .with_critical_angle_deg(self.critical_angle)
            .with_bed_tolerance_mm(self.bed_tolerance);
        PoseOptions::default()
            .with_overhang(overhang)
            .with_mode(self.pose_mode())
    }
}

/// Runs the command line and returns the process exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // clap prints help and version to stdout with success, usage errors to stderr.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let done = |r: anyhow::Result<()>| r.map(|()| ExitCode::SUCCESS);
    let result = match cli.command {
        Command::Inspect(a) => done(inspect::run(a)),
        Command::Orient(a) => done(orient::run(a)),
        Command::Cut(a) => done(cut::run(a)),
        // A batch reports each model itself and exits 1 when any failed.
        Command::Decompose(a) => decompose::run_decompose(a),
        Command::Apply(a) => done(decompose::run_apply(a)),
        Command::Bench(a) => done(bench::run(a)),
        Command::CheckConfig(a) => done(check_config::run(a)),
        Command::Print(a) => done(print::run_print(a)),
        Command::Printer(a) => done(print::run_printer(a)),
        Command::Queue(a) => done(queue::run(a)),
        Command::Submit(a) => done(jobs::run_submit(a)),
        Command::Jobs(a) => done(jobs::run_jobs(a)),
        Command::Verify(a) => done(verify::run(a)),
        Command::Watch(a) => done(watch::run(a)),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // A closed pipe (`cleave inspect x | head`) is not a failure.
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            eprintln!("cleave: {}", one_line(&e));
            ExitCode::from(1)
        }
    }
}

/// The error and its causes in one line, each said once: many messages already hold
/// their cause's text (`cannot write X: {source}`), which is then not repeated.
pub(crate) fn one_line(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if c.is_empty() || text.contains(&c) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&c);
    }
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A closed, outward-wound model ready for cutting and orienting.
pub(crate) struct Model {
    pub path: PathBuf,
    pub mesh: Mesh,
}

/// The surface in the model file at `path`, in any format cleave reads, unrepaired.
pub(crate) fn read_surface_file(path: &Path) -> anyhow::Result<cleave::input::Surface> {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    cleave::input::read_bytes(path, cleave::input::DEFAULT_MAX_INPUT_BYTES)
        .and_then(|bytes| cleave::input::read_surface(&bytes, &name))
        .with_context(|| path.display().to_string())
}

/// Loads a model that must be a closed solid (inside-out files are turned right).
pub(crate) fn load_solid(path: &Path) -> anyhow::Result<Model> {
    // These commands show a model as it comes: they do not repair it.
    let file = read_surface_file(path)?;
    let mesh =
        cleave::mesh::into_solid(file.mesh).with_context(|| format!("{}", path.display()))?;
    Ok(Model {
        path: path.to_path_buf(),
        mesh,
    })
}

/// Parses `X,Y,Z` into three finite numbers.
pub(crate) fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, z] = parts[..] else {
        return Err(format!("expected three numbers X,Y,Z, got {s:?}"));
    };
    let num = |t: &str| {
        t.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{t:?} is not a finite number"))
    };
    Ok([num(x)?, num(y)?, num(z)?])
}

/// Prints a JSON value on stdout followed by a newline.
pub(crate) fn print_json(value: &serde_json::Value) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, value)?;
    writeln!(out)?;
    Ok(())
}

/// Rounds for human-facing JSON: keeps numbers readable without losing meaning.
pub(crate) fn round(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (x * k).round() / k
}

/// With `CLEAVE_LOG` set (a tracing filter such as `cleave=debug`), a command that is
/// not the daemon writes the library's log to stderr: how the search spent its budget.
pub(crate) fn trace_if_asked() {
    if let Ok(filter) = tracing_subscriber::EnvFilter::try_from_env("CLEAVE_LOG") {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .try_init();
    }
}
