//! `cleave print` (stream a G-code file to a printer) and `cleave printer` (who is on
//! the other end of the cable).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use cleave::printer::transport::{self, Control, TransportError};
use cleave::printer::{Event, Host, HostConfig};
use serde_json::json;
use tokio::sync::mpsc;

use super::{flags, print_json};
use cleave::settings::{PrinterSettings, limits};

/// The serial connection, shared by both commands.
#[derive(Args, Clone)]
pub(crate) struct PortArgs {
    /// The printer's serial device (e.g. /dev/ttyUSB0, or a pseudo-terminal).
    #[arg(long, value_name = "PATH")]
    port: PathBuf,
    /// Baud rate.
    #[arg(long, allow_negative_numbers = true,
          default_value_t = PrinterSettings::default().baud,
          value_parser = flags::whole::<u32>(limits::BAUD))]
    baud: u32,
    /// Seconds without an ok before the host probes the printer again.
    #[arg(long, value_name = "S", allow_negative_numbers = true,
          default_value_t = PrinterSettings::default().ok_timeout_seconds,
          value_parser = flags::number(limits::OK_TIMEOUT_SECONDS))]
    ok_timeout: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Arguments of `cleave print`.
#[derive(Args)]
pub(crate) struct PrintFileArgs {
    /// The G-code file to print.
    file: PathBuf,
    #[command(flatten)]
    port: PortArgs,
    /// Commands in flight at once (1 = wait for each ok, the safe default).
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          default_value_t = PrinterSettings::default().window,
          value_parser = flags::whole::<usize>(limits::WINDOW))]
    window: usize,
    /// The firmware's receive buffer (bytes): a window never has more in flight.
    #[arg(long, value_name = "BYTES", allow_negative_numbers = true,
          default_value_t = PrinterSettings::default().rx_buffer,
          value_parser = flags::whole::<usize>(limits::RX_BUFFER))]
    rx_buffer: usize,
}

/// Arguments of `cleave printer`.
#[derive(Args)]
pub(crate) struct PrinterArgs {
    #[command(flatten)]
    port: PortArgs,
}

/// The host's settings from flags the parsers already held to the `[printer]` limits.
fn host_config(port: &PortArgs, window: usize, rx_buffer: usize) -> anyhow::Result<HostConfig> {
    Ok(HostConfig {
        window,
        rx_buffer,
        ok_timeout: Duration::from_secs_f64(port.ok_timeout),
        ..HostConfig::default()
    })
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the I/O runtime")
}

pub(crate) fn run_print(args: PrintFileArgs) -> anyhow::Result<()> {
    let text = std::fs::read(&args.file)
        .with_context(|| format!("cannot read {}", args.file.display()))?;
    // G-code is ASCII; a stray byte in a comment must not stop a print.
    let text = String::from_utf8_lossy(&text).into_owned();
    let config = host_config(&args.port, args.window, args.rx_buffer)?;
    let json = args.port.json;
    let name = args.file.display().to_string();
    runtime()?.block_on(async move {
        let port = transport::open(&args.port.port, args.port.baud)?;
        let (tx, rx) = mpsc::unbounded_channel();
        // Ctrl-C cancels cleanly (end script, M400); a second one stops at once (M112).
        tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            eprintln!("\ncancelling (press Ctrl-C again for an emergency stop)");
            let _ = tx.send(Control::Cancel);
            let _ = tokio::signal::ctrl_c().await;
            let _ = tx.send(Control::EmergencyStop);
        });
        let mut bar = Progress::new(!json && std::io::stderr().is_terminal());
        let result = transport::run(port, Host::new(config), Some(&text), rx, &mut |e| {
            bar.event(e)
        })
        .await;
        bar.clear();
        let done = result.map_err(|e| match e {
            TransportError::Cancelled => anyhow::anyhow!("{name}: cancelled; the end script ran"),
            other => anyhow::anyhow!("{name}: {other}"),
        })?;
        let secs = done.job_time.as_secs_f64();
        let rate = if secs > 0.0 {
            done.lines as f64 / secs
        } else {
            0.0
        };
        if json {
            print_json(&json!({
                "ok": true,
                "file": name,
                "lines": done.lines,
                "seconds": (secs * 1000.0).round() / 1000.0,
                "lines_per_s": rate.round(),
                "firmware": done.firmware.name,
            }))?;
        } else {
            println!(
                "printed {name}: {} lines acknowledged in {secs:.1} s ({rate:.0} lines/s)",
                done.lines
            );
        }
        Ok(())
    })
}

pub(crate) fn run_printer(args: PrinterArgs) -> anyhow::Result<()> {
    let config = host_config(&args.port, 1, 127)?;
    let json = args.port.json;
    runtime()?.block_on(async move {
        let port = transport::open(&args.port.port, args.port.baud)?;
        let (_tx, rx) = mpsc::unbounded_channel();
        let done = transport::run(port, Host::new(config), None, rx, &mut |_| {})
            .await
            .with_context(|| args.port.port.display().to_string())?;
        let fw = done.firmware;
        if json {
            print_json(&json!({
                "port": args.port.port.display().to_string(),
                "firmware": fw.name,
                "capabilities": fw.capabilities.iter().map(|(c, on)| json!({"name": c, "on": on})).collect::<Vec<_>>(),
            }))?;
        } else {
            println!("{}", fw.name.as_deref().unwrap_or("(the firmware did not name itself)"));
            for (cap, on) in &fw.capabilities {
                println!("  {cap}: {}", if *on { "yes" } else { "no" });
            }
        }
        Ok(())
    })
}

/// The progress line on a terminal: lines, percent, elapsed, ETA, temperatures.
struct Progress {
    enabled: bool,
    start: Instant,
    last_draw: Option<Instant>,
    acked: usize,
    total: usize,
    temps: String,
}

impl Progress {
    fn new(enabled: bool) -> Progress {
        Progress {
            enabled,
            start: Instant::now(),
            last_draw: None,
            acked: 0,
            total: 0,
            temps: String::new(),
        }
    }

    fn event(&mut self, e: &Event) {
        match e {
            Event::Progress { acked, total } => {
                if self.acked == 0 {
                    self.start = Instant::now();
                }
                (self.acked, self.total) = (*acked, *total);
            }
            Event::Temperatures(t) => {
                let fmt = |x: Option<(f64, f64)>, tag: &str| {
                    x.map(|(c, target)| format!(" {tag} {c:.0}/{target:.0}°C"))
                        .unwrap_or_default()
                };
                self.temps = fmt(t.tool, "T") + &fmt(t.bed, "B");
            }
            Event::Log(line) if self.enabled => {
                self.clear();
                eprintln!("printer: {line}");
            }
            _ => {}
        }
        self.draw();
    }

    fn draw(&mut self) {
        if !self.enabled || self.total == 0 {
            return;
        }
        // Four redraws a second are plenty and cost nothing next to the serial line.
        if self
            .last_draw
            .is_some_and(|t| t.elapsed() < Duration::from_millis(250))
        {
            return;
        }
        self.last_draw = Some(Instant::now());
        let fraction = self.acked as f64 / self.total as f64;
        let elapsed = self.start.elapsed().as_secs_f64();
        let eta = if fraction > 0.0 {
            elapsed / fraction - elapsed
        } else {
            0.0
        };
        let filled = (fraction * 30.0).round() as usize;
        eprint!(
            "\r[{}{}] {:5.1}% {}/{} lines  {} elapsed  ETA {}{}  ",
            "#".repeat(filled),
            " ".repeat(30 - filled.min(30)),
            fraction * 100.0,
            self.acked,
            self.total,
            clock(elapsed),
            clock(eta),
            self.temps
        );
        let _ = std::io::stderr().flush();
    }

    fn clear(&self) {
        if self.enabled && self.last_draw.is_some() {
            eprint!("\r\x1b[2K");
        }
    }
}

/// `m:ss` or `h:mm:ss`.
fn clock(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
    } else {
        format!("{}:{:02}", s / 60, s % 60)
    }
}
