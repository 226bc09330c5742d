//! `cleave check-config`: read and validate a daemon configuration without starting it.

use std::path::PathBuf;

use std::time::Duration;

use clap::Args;
use cleave::printer::Host;
use cleave::printer::transport;
use cleave::printhost::Readiness;
use cleave::search::Method;
use cleave::settings::{Config, PrinterSettings};
use tokio::sync::mpsc;

/// Arguments of `cleave check-config`.
#[derive(Args)]
pub(crate) struct CheckConfigArgs {
    /// The configuration file (e.g. config/cleave.toml).
    file: PathBuf,
    /// Check the file alone, without asking the printers or the queue's database.
    #[arg(long)]
    no_printers: bool,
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
    let farm = config.farm();
    let printer = match farm.len() {
        0 => String::new(),
        1 => ", 1 printer".to_owned(),
        n => format!(", {n} printers"),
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
    let failed = if args.no_printers {
        0
    } else {
        check_printers(&farm)
    };
    if let Some(queue) = config.queue.as_ref().filter(|_| !args.no_printers) {
        check_queue(queue)?;
    }
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} printer{} failed the check",
            farm.len(),
            if farm.len() == 1 { "" } else { "s" }
        );
    }
    Ok(())
}

/// Asks the queue's database for its version and jobs, and checks that the outbox
/// takes files; one line, or the error.
fn check_queue(queue: &cleave::settings::QueueSettings) -> anyhow::Result<()> {
    let url = queue
        .connection_url()
        .map_err(|e| anyhow::anyhow!("cannot read queue.url_file: {e}"))?;
    let label = format!(
        "queue {} (outbox {})",
        without_password(&url),
        queue.outbox.display()
    );
    let writable = std::fs::create_dir_all(&queue.outbox)
        .and_then(|()| cleave::daemon::folders::takes_files(&queue.outbox));
    let asked = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?
        .block_on(async {
            let q = cleave::queue::Queue::connect(&url).await?;
            Ok::<_, cleave::queue::QueueError>((q.server_version().await?, q.overview().await?))
        });
    match (asked, writable) {
        (Ok((version, o)), Ok(())) => {
            println!(
                "{label}: PostgreSQL {version}; {} queued, {} running, {} done, {} failed",
                o.queued, o.running, o.done, o.failed
            );
            Ok(())
        }
        (Err(e), _) => {
            println!("{label}: error: {e}");
            anyhow::bail!("the queue's database failed the check")
        }
        (_, Err(e)) => {
            println!("{label}: error: the outbox does not take files: {e}");
            anyhow::bail!("the queue's outbox failed the check")
        }
    }
}

/// `url` with its password, if any, left out.
fn without_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    match rest.split_once('@') {
        Some((user, host)) if user.contains(':') => {
            let name = user.split(':').next().unwrap_or_default();
            format!("{scheme}://{name}:***@{host}")
        }
        _ => url.to_owned(),
    }
}

/// How long a serial printer has to name its firmware.
const PROBE_TIMEOUT: Duration = Duration::from_secs(15);

/// Asks every printer who it is, one line each; how many failed.
fn check_printers(farm: &[PrinterSettings]) -> usize {
    if farm.is_empty() {
        return 0;
    }
    let Ok(runtime) = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    else {
        println!("warning: cannot start the checks of the printers");
        return 0;
    };
    let mut failed = 0;
    for p in farm {
        let [x, y, z] = p.build_volume();
        let label = format!(
            "printer {} ({} {}, {x:.0} × {y:.0} × {z:.0} mm{})",
            p.name,
            p.kind.name(),
            p.address(),
            if p.auto_print { ", auto print" } else { "" }
        );
        match runtime.block_on(check_printer(p)) {
            Ok(what) => println!("{label}: {what}"),
            Err(why) => {
                failed += 1;
                println!("{label}: error: {why}");
            }
        }
    }
    failed
}

/// "Marlin 2.1.2, machine Prusa i3" from an M115 line of `KEY:value` fields, whose
/// values may hold spaces; the line itself when it has no such fields.
fn firmware_summary(m115: &str) -> String {
    const KEYS: [&str; 5] = [
        "FIRMWARE_NAME:",
        "SOURCE_CODE_URL:",
        "PROTOCOL_VERSION:",
        "MACHINE_TYPE:",
        "EXTRUDER_COUNT:",
    ];
    let field = |key: &str| -> Option<&str> {
        let start = m115.find(key)? + key.len();
        let rest = &m115[start..];
        let end = KEYS
            .iter()
            .filter_map(|k| rest.find(&format!(" {k}")))
            .min()
            .unwrap_or(rest.len());
        Some(rest[..end].trim()).filter(|v| !v.is_empty())
    };
    match (field("FIRMWARE_NAME:"), field("MACHINE_TYPE:")) {
        (Some(name), Some(machine)) => format!("{name}, machine {machine}"),
        (Some(name), None) => name.to_owned(),
        _ => m115.trim().to_owned(),
    }
}

/// One printer's firmware or host version and state, or why it cannot be reached.
async fn check_printer(p: &PrinterSettings) -> Result<String, String> {
    let Some(host) = p.print_host().map_err(|e| e.to_string())? else {
        let port = transport::open(&p.port, p.baud).map_err(|e| e.to_string())?;
        let (_tx, rx) = mpsc::unbounded_channel();
        let mut ignore = |_: &cleave::printer::Event| {};
        let probe = transport::run(port, Host::new(p.host_config()), None, rx, &mut ignore);
        let done = tokio::time::timeout(PROBE_TIMEOUT, probe)
            .await
            .map_err(|_| {
                format!(
                    "no answer from the firmware in {} s",
                    PROBE_TIMEOUT.as_secs()
                )
            })?
            .map_err(|e| e.to_string())?;
        return Ok(done.firmware.name.as_deref().map_or_else(
            || "answers (the firmware did not name itself)".to_owned(),
            firmware_summary,
        ));
    };
    let v = host.version().await.map_err(|e| e.to_string())?;
    let state = match v.readiness {
        Readiness::Ready => "ready".to_owned(),
        Readiness::Busy(Some(file)) => format!("printing {file}"),
        Readiness::Busy(None) => "busy".to_owned(),
        Readiness::NotReady(why) => format!("not ready: {why}"),
    };
    Ok(format!("{}, {state}", v.text))
}

#[cfg(test)]
mod tests {
    use super::{firmware_summary, without_password};

    #[test]
    fn the_firmware_line_is_shortened_to_its_name_and_machine() {
        assert_eq!(
            firmware_summary(
                "FIRMWARE_NAME:Marlin 2.1.2 (Sep 1 2023) SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin \
                 PROTOCOL_VERSION:1.0 MACHINE_TYPE:Original Prusa i3 EXTRUDER_COUNT:1"
            ),
            "Marlin 2.1.2 (Sep 1 2023), machine Original Prusa i3"
        );
        assert_eq!(
            firmware_summary("FIRMWARE_NAME:RepRapFirmware"),
            "RepRapFirmware"
        );
        assert_eq!(firmware_summary("Klipper"), "Klipper");
    }

    #[test]
    fn a_password_is_not_shown() {
        assert_eq!(
            without_password("postgres://cleave:s3cret@db.local/cleave"),
            "postgres://cleave:***@db.local/cleave"
        );
        assert_eq!(
            without_password("postgres://cleave@db.local/cleave"),
            "postgres://cleave@db.local/cleave"
        );
    }
}
