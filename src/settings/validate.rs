//! One validation for every source of settings: each number is checked against its
//! constant in [`super::limits`], which the command line's flags are checked against too.

use std::fmt;

use super::limits::{self, Count, OutOfRange, Span};
use super::printers::is_printer_name;
use super::schema::{Config, PrinterKind, PrinterSettings, SearchSettings, SlicerSettings};
use super::toml_errors::ConfigError;
use crate::connectors::ConnectorOptions;

impl Config {
    /// Checks that every value is in its key's range.
    ///
    /// Errors carry no location; [`Config::parse`] adds the file's.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require(
            !self.root.as_os_str().is_empty(),
            "root",
            "a folder",
            "\"\"",
        )?;
        count("workers", &limits::WORKERS, self.workers)?;
        span(
            "settle_seconds",
            &limits::SETTLE_SECONDS,
            self.settle_seconds,
        )?;
        span(
            "rescan_seconds",
            &limits::RESCAN_SECONDS,
            self.rescan_seconds,
        )?;
        count("max_input_mb", &limits::MAX_INPUT_MB, self.max_input_mb)?;
        self.search.validate()?;
        validate_connectors(&self.connectors)?;
        self.validate_farm()?;
        if let Some(queue) = &self.queue {
            queue.validate()?;
        }
        if let Some(web) = &self.web {
            web.validate()?;
        }
        if let Some(sl) = &self.slicer {
            sl.validate()?;
        }
        Ok(())
    }
}

impl Config {
    /// Checks every printer, that names are unique, and that `auto_print` has a slicer.
    fn validate_farm(&self) -> Result<(), ConfigError> {
        require(
            self.printer.is_none() || self.printers.is_empty(),
            "printer",
            "absent when [[printers]] lists the farm (a farm of one can be either)",
            "both [printer] and [[printers]]",
        )?;
        let keyed = self
            .printer
            .iter()
            .map(|p| ("printer".to_owned(), p))
            .chain(
                self.printers
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (format!("printers[{i}]"), p)),
            );
        let mut names = std::collections::HashSet::new();
        for (key, p) in keyed {
            p.validate(&key)?;
            require(
                names.insert(p.name.as_str()),
                &format!("{key}.name"),
                "unique among the printers",
                format_args!("{:?}", p.name),
            )?;
            require(
                !p.auto_print || self.slicer.is_some(),
                &format!("{key}.auto_print"),
                "false without a [slicer] section (only sliced plates can be printed)",
                p.auto_print,
            )?;
        }
        Ok(())
    }
}

/// Checks `[connectors]` (keys as in the table).
pub fn validate_connectors(c: &ConnectorOptions) -> Result<(), ConfigError> {
    if let Some(d) = c.diameter_mm {
        span("connectors.diameter_mm", &limits::CONNECTOR_DIAMETER_MM, d)?;
    }
    span(
        "connectors.clearance_mm",
        &limits::CONNECTOR_CLEARANCE_MM,
        c.clearance_mm,
    )?;
    span(
        "connectors.depth_clearance_mm",
        &limits::CONNECTOR_DEPTH_CLEARANCE_MM,
        c.depth_clearance_mm,
    )?;
    span(
        "connectors.min_wall_mm",
        &limits::CONNECTOR_MIN_WALL_MM,
        c.min_wall_mm,
    )?;
    count(
        "connectors.max_per_joint",
        &limits::CONNECTOR_MAX_PER_JOINT,
        c.max_per_joint,
    )
}

impl SearchSettings {
    /// Checks that every value is in its key's range (keys as in `[search]`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        count("search.seed", &limits::SEED, self.seed)?;
        count("search.population", &limits::POPULATION, self.population)?;
        count("search.generations", &limits::GENERATIONS, self.generations)?;
        count("search.max_cuts", &limits::MAX_CUTS, self.max_cuts)?;
        count(
            "search.search_triangles",
            &limits::SEARCH_TRIANGLES,
            self.search_triangles,
        )?;
        if let Some(ratio) = self.simplify {
            span("search.simplify", &limits::SIMPLIFY, ratio)?;
        }
        span(
            "search.critical_angle_deg",
            &limits::CRITICAL_ANGLE_DEG,
            self.critical_angle_deg,
        )?;
        span(
            "search.bed_tolerance_mm",
            &limits::BED_TOLERANCE_MM,
            self.bed_tolerance_mm,
        )?;
        span(
            "search.min_piece_fraction",
            &limits::MIN_PIECE_FRACTION,
            self.min_piece_fraction,
        )?;
        limits::check_build_volume(self.build_volume_mm).map_err(|e| {
            out_of_range(
                "search.build_volume_mm",
                e,
                format_args!("{:?}", self.build_volume_mm),
            )
        })?;
        span(
            "search.overhang_tolerance",
            &limits::OVERHANG_TOLERANCE,
            self.overhang_tolerance,
        )?;
        Ok(())
    }
}

impl PrinterSettings {
    /// Checks one printer; `key` is where it is (`printer`, `printers[1]`).
    pub fn validate(&self, key: &str) -> Result<(), ConfigError> {
        let at = |field: &str| format!("{key}.{field}");
        require(
            is_printer_name(&self.name),
            &at("name"),
            "a name of letters, digits, '-', '_' and '.' (at most 64, not starting with '.')",
            format_args!("{:?}", self.name),
        )?;
        if let Some(volume) = self.build_volume_mm {
            limits::check_build_volume(volume)
                .map_err(|e| out_of_range(&at("build_volume_mm"), e, format_args!("{volume:?}")))?;
        }
        match self.kind {
            PrinterKind::Serial => {
                require(
                    !self.port.as_os_str().is_empty(),
                    &at("port"),
                    "a device path",
                    "\"\"",
                )?;
                require(
                    self.url.is_none(),
                    &at("url"),
                    "absent for a serial printer (a print host needs kind = \"octoprint\" or \"moonraker\")",
                    self.url.as_deref().unwrap_or_default(),
                )?;
                count(&at("baud"), &limits::BAUD, self.baud)?;
                count(&at("window"), &limits::WINDOW, self.window)?;
                count(&at("rx_buffer"), &limits::RX_BUFFER, self.rx_buffer)?;
                span(
                    &at("ok_timeout_seconds"),
                    &limits::OK_TIMEOUT_SECONDS,
                    self.ok_timeout_seconds,
                )?;
            }
            PrinterKind::Octoprint | PrinterKind::Moonraker => {
                let url = self.url.as_deref().unwrap_or_default();
                require(
                    url.starts_with("http://") || url.starts_with("https://"),
                    &at("url"),
                    "the host's address, starting with http:// or https://",
                    format_args!("{url:?}"),
                )?;
                require(
                    self.kind != PrinterKind::Octoprint || self.api_key_file.is_some(),
                    &at("api_key_file"),
                    "a file holding the API key (OctoPrint: Settings > Application Keys)",
                    "nothing",
                )?;
            }
        }
        span(
            &at("request_timeout_seconds"),
            &limits::REQUEST_TIMEOUT_SECONDS,
            self.request_timeout_seconds,
        )
    }
}

impl super::QueueSettings {
    /// Checks `[queue]`: one way to the database, a lease, attempts and an outbox.
    pub fn validate(&self) -> Result<(), ConfigError> {
        require(
            self.url.is_some() != self.url_file.is_some(),
            "queue.url",
            "either url (\"postgres://user@host/db\") or url_file, not both",
            if self.url.is_some() {
                "both"
            } else {
                "neither"
            },
        )?;
        if let Some(url) = &self.url {
            require(
                url.starts_with("postgres://") || url.starts_with("postgresql://"),
                "queue.url",
                "a PostgreSQL URL (\"postgres://user@host/db\")",
                format_args!("{url:?}"),
            )?;
        }
        span(
            "queue.lease_seconds",
            &limits::LEASE_SECONDS,
            self.lease_seconds,
        )?;
        count(
            "queue.max_attempts",
            &limits::MAX_ATTEMPTS,
            self.max_attempts,
        )?;
        if let Some(worker) = &self.worker {
            require(
                !worker.trim().is_empty()
                    && worker.len() <= 100
                    && !worker.chars().any(char::is_control),
                "queue.worker",
                "a name of up to 100 characters, on one line",
                format_args!("{worker:?}"),
            )?;
        }
        require(
            !self.outbox.as_os_str().is_empty(),
            "queue.outbox",
            "the shared folder results are published into",
            "nothing",
        )
    }
}

impl super::WebSettings {
    /// Checks `[web]`: an address, and a token for anything but loopback.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let address = self.address();
        require(
            address.is_some(),
            "web.listen",
            "an address and port, such as \"127.0.0.1:8765\"",
            format_args!("{:?}", self.listen),
        )?;
        require(
            address.is_none_or(|a| a.ip().is_loopback()) || self.token_file.is_some(),
            "web.token_file",
            "a file holding the token when web.listen is not a loopback address \
             (anyone on the network could upload and clear beds)",
            "nothing",
        )?;
        count(
            "web.max_upload_mb",
            &limits::MAX_UPLOAD_MB,
            self.max_upload_mb,
        )
    }
}

impl SlicerSettings {
    /// Checks the program, its arguments, the profile and every range (keys as in
    /// `[slicer]`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        require(
            !self.executable.as_os_str().is_empty(),
            "slicer.executable",
            "a program",
            "\"\"",
        )?;
        if let Err(e) = crate::slicer::check_arguments(&self.arguments, self.profile.is_some()) {
            return Err(ConfigError::OutOfRange {
                at: None,
                key: "slicer.arguments".into(),
                expected: "whole arguments, with {input} and {output} (and {config} with a \
                           profile)"
                    .into(),
                found: e.to_string(),
            });
        }
        span(
            "slicer.timeout_seconds",
            &limits::SLICER_TIMEOUT_SECONDS,
            self.timeout_seconds,
        )?;
        span(
            "slicer.plate_gap_mm",
            &limits::PLATE_GAP_MM,
            self.plate_gap_mm,
        )?;
        if let Some(profile) = &self.profile {
            require(
                profile.is_file(),
                "slicer.profile",
                "an existing PrusaSlicer .ini file",
                profile.display(),
            )?;
        }
        Ok(())
    }
}

/// A whole number against its limit; `value` is any unsigned integer type.
fn count<T>(key: &str, limit: &Count, value: T) -> Result<(), ConfigError>
where
    T: Copy + fmt::Display + TryInto<u64>,
{
    // Too large for u64 is above every limit's maximum.
    let checked = value
        .try_into()
        .map_err(|_| OutOfRange::of(limit))
        .and_then(|v| limit.check(v));
    checked.map(drop).map_err(|e| out_of_range(key, e, value))
}

fn span(key: &str, limit: &Span, value: f64) -> Result<(), ConfigError> {
    limit
        .check(value)
        .map(drop)
        .map_err(|e| out_of_range(key, e, value))
}

fn out_of_range(key: &str, e: OutOfRange, found: impl fmt::Display) -> ConfigError {
    ConfigError::OutOfRange {
        at: None,
        key: key.to_owned(),
        expected: e.expected,
        found: found.to_string(),
    }
}

/// A condition that is no numeric range ("a folder", "an existing file").
fn require(
    ok: bool,
    key: &str,
    expected: &'static str,
    found: impl fmt::Display,
) -> Result<(), ConfigError> {
    if ok {
        return Ok(());
    }
    Err(ConfigError::OutOfRange {
        at: None,
        key: key.to_owned(),
        expected: expected.into(),
        found: found.to_string(),
    })
}
