//! The settings of cleave: one schema for the daemon's TOML file and the command line.
//!
//! Owns the settings' types and defaults ([`Config`] and its sections), the range of
//! every number ([`limits`], one constant per limit), the one validation both sources
//! go through ([`Config::validate`] and each section's `validate`), and where in a file
//! a mistake is ([`ConfigError`]). Knows nothing of folders, jobs or the command line's
//! flags: `cleave decompose` checks each flag against the same constant in [`limits`].
//!
//! Every key is optional: a missing key takes the value `cleave decompose` uses, so an
//! empty file is a valid configuration (`config/cleave.toml` documents every key).
//! Unknown keys are errors, because a misspelt key silently left at its default is the
//! mistake nobody notices. [`Config::load`] reads, parses and validates; each of its
//! errors is one line naming the file, line, column and key.

pub mod limits;
mod printers;
mod queue;
mod schema;
mod toml_errors;
mod validate;
mod web;

#[cfg(test)]
mod tests;

use std::path::Path;

pub use printers::{DEFAULT_PRINTER_NAME, is_printer_name};
pub use queue::QueueSettings;
pub use schema::{
    Config, DEFAULT_BUILD_VOLUME_MM, DEFAULT_ROOT, LogFormat, LogLevel, LogSettings, PrinterKind,
    PrinterSettings, SearchSettings, SeedPolicy, SlicerSettings,
};
pub use toml_errors::{ConfigError, Location};
pub use validate::validate_connectors;
pub use web::WebSettings;

impl Config {
    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Config::parse(&text, path)
    }

    /// Parses and validates configuration text; `path` only names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let config: Config =
            toml::from_str(text).map_err(|e| toml_errors::from_toml(text, path, &e))?;
        config.validate().map_err(|e| e.located(text, path))?;
        Ok(config)
    }
}
