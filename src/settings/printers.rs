//! The farm's printers: `[printer]` (a farm of one) or `[[printers]]`, each a serial
//! port or a print host (OctoPrint, Moonraker) with its own build volume.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::schema::{Config, seconds};
use crate::printhost::{HostError, HostOptions, Moonraker, OctoPrint, PrintHost};

/// How cleave reaches a printer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrinterKind {
    /// Marlin-style firmware on a serial port; cleave streams every line itself.
    #[default]
    Serial,
    /// An OctoPrint server: the file is uploaded and OctoPrint streams it.
    Octoprint,
    /// Moonraker in front of Klipper: the file is uploaded and queued there.
    Moonraker,
}

impl PrinterKind {
    /// The name used in the configuration and the status.
    pub fn name(self) -> &'static str {
        match self {
            PrinterKind::Serial => "serial",
            PrinterKind::Octoprint => "octoprint",
            PrinterKind::Moonraker => "moonraker",
        }
    }
}

/// One printer of the farm (`[printer]` or an entry of `[[printers]]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PrinterSettings {
    /// Its name in the status, the logs and `cleave queue continue --printer`.
    pub name: String,
    /// How it is reached.
    pub kind: PrinterKind,
    /// Serial: its device.
    pub port: PathBuf,
    /// Serial: baud rate.
    pub baud: u32,
    /// Serial: commands in flight at once (1 waits for each ok).
    pub window: usize,
    /// Serial: the firmware's receive buffer (bytes): a window never has more in flight.
    pub rx_buffer: usize,
    /// Serial: seconds without an ok before the printer is probed again.
    pub ok_timeout_seconds: f64,
    /// Serial: sent after a cancelled job (heaters off, …).
    pub end_script: Vec<String>,
    /// Print host: its address (`http://octopi.local`, `http://voron.local:7125`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// Print host: a file holding the API key (OctoPrint needs one; Moonraker takes
    /// one when its clients are not trusted by address).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub api_key_file: Option<PathBuf>,
    /// Print host: a request taking longer counts as a failed connection (s).
    pub request_timeout_seconds: f64,
    /// What it can print (x, y, z in mm); `search.build_volume_mm` when not given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub build_volume_mm: Option<[f64; 3]>,
    /// After each print, wait until the operator says the bed is clear
    /// (`cleave queue continue`, the status page's button, or a file
    /// `bed-cleared.NAME` in the root).
    pub confirm_bed_clear: bool,
    /// Take the plates sliced from dropped models (needs `[slicer]`); dropped
    /// `.gcode` files go to any printer.
    pub auto_print: bool,
}

/// The name of the printer of `[printer]` unless it names itself.
pub const DEFAULT_PRINTER_NAME: &str = "printer";

impl Default for PrinterSettings {
    fn default() -> Self {
        let host = crate::printer::HostConfig::default();
        PrinterSettings {
            name: DEFAULT_PRINTER_NAME.into(),
            kind: PrinterKind::Serial,
            port: PathBuf::from("/dev/ttyUSB0"),
            baud: 115_200,
            window: host.window,
            rx_buffer: host.rx_buffer,
            ok_timeout_seconds: host.ok_timeout.as_secs_f64(),
            end_script: host.end_script,
            url: None,
            api_key_file: None,
            request_timeout_seconds: 10.0,
            build_volume_mm: None,
            confirm_bed_clear: true,
            auto_print: false,
        }
    }
}

impl PrinterSettings {
    /// The serial protocol settings these describe.
    pub fn host_config(&self) -> crate::printer::HostConfig {
        crate::printer::HostConfig {
            window: self.window,
            rx_buffer: self.rx_buffer,
            ok_timeout: seconds(self.ok_timeout_seconds),
            end_script: self.end_script.clone(),
            ..crate::printer::HostConfig::default()
        }
    }

    /// How long one request to a print host may take.
    pub fn request_timeout(&self) -> std::time::Duration {
        seconds(self.request_timeout_seconds)
    }

    /// A client for its print host, with the API key read from its file; `None` for
    /// a serial printer.
    pub fn print_host(&self) -> Result<Option<PrintHost>, HostError> {
        let api_key = match &self.api_key_file {
            Some(path) => Some(
                std::fs::read_to_string(path)
                    .map_err(|e| HostError::ApiKey {
                        path: path.clone(),
                        reason: e.to_string(),
                    })?
                    .trim()
                    .to_owned(),
            ),
            None => None,
        };
        let options = HostOptions {
            url: self.url.clone().unwrap_or_default(),
            api_key,
            timeout: self.request_timeout(),
        };
        Ok(Some(match self.kind {
            PrinterKind::Serial => return Ok(None),
            PrinterKind::Octoprint => PrintHost::OctoPrint(OctoPrint::new(&options)?),
            PrinterKind::Moonraker => PrintHost::Moonraker(Moonraker::new(&options)?),
        }))
    }

    /// What it can print (mm). [`Config::farm`] fills `build_volume_mm` in; a printer
    /// taken from elsewhere falls back to the daemon's default volume.
    pub fn build_volume(&self) -> [f64; 3] {
        self.build_volume_mm
            .unwrap_or(super::schema::DEFAULT_BUILD_VOLUME_MM)
    }

    /// Where it is: the port or the host's address.
    pub fn address(&self) -> String {
        match self.kind {
            PrinterKind::Serial => self.port.display().to_string(),
            _ => self.url.clone().unwrap_or_default(),
        }
    }
}

impl Config {
    /// Every printer of the farm, each with its build volume filled in: `[printer]`
    /// alone, or `[[printers]]` in the order written.
    pub fn farm(&self) -> Vec<PrinterSettings> {
        self.printer
            .iter()
            .chain(&self.printers)
            .map(|p| PrinterSettings {
                build_volume_mm: Some(p.build_volume_mm.unwrap_or(self.search.build_volume_mm)),
                ..p.clone()
            })
            .collect()
    }

    /// Whether any printer takes the plates sliced from dropped models.
    pub fn auto_print(&self) -> bool {
        self.printer
            .iter()
            .chain(&self.printers)
            .any(|p| p.auto_print)
    }
}

/// Whether `name` can name a printer: it becomes part of file names
/// (`bed-cleared.NAME`) and of URLs (`/api/printers/NAME/bed-cleared`).
pub fn is_printer_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
        && !name.starts_with('.')
}
