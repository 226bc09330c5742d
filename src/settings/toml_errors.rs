//! Where in a TOML file a mistake is: every error is one line naming the file, line,
//! column and key, so it can go straight into a log or onto a terminal.

use std::fmt;
use std::path::{Path, PathBuf};

use toml::de::{DeTable, DeValue};

use super::schema::Config;

/// A place in a configuration file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Location {
    /// The file.
    pub path: PathBuf,
    /// Line and column, both from 1 (columns count characters), when known.
    pub line_col: Option<(usize, usize)>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some((line, column)) = self.line_col {
            write!(f, ":{line}:{column}")?;
        }
        Ok(())
    }
}

/// Why a configuration cannot be used. Keys are dotted paths (`search.population`).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (the OS reason is in the message).
    #[error("{}: cannot read: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The text is not TOML, or is wrong in a way no other variant describes.
    #[error("{at}: {message}")]
    Toml {
        /// Where.
        at: Location,
        /// What the TOML parser said.
        message: String,
    },
    /// A key the configuration does not have: a typo, or a key of another version.
    #[error("{at}: unknown key {} (expected {expected})", described(key))]
    UnknownKey {
        /// Where the key is.
        at: Location,
        /// The key.
        key: String,
        /// The keys its table has, as a phrase ("one of 'a', 'b'").
        expected: String,
    },
    /// A value of the wrong TOML type.
    #[error(
        "{at}: invalid type for {}: expected {expected}, found {found}",
        described(key)
    )]
    InvalidType {
        /// Where the value is.
        at: Location,
        /// Its key.
        key: String,
        /// The type the key takes ("an integer").
        expected: &'static str,
        /// The type it has ("a string").
        found: &'static str,
    },
    /// A value of the right type that the key does not take (an unknown method name).
    #[error("{at}: invalid value for {}: {message}", described(key))]
    InvalidValue {
        /// Where the value is.
        at: Location,
        /// Its key.
        key: String,
        /// What is wrong with it.
        message: String,
    },
    /// A value outside its key's range.
    #[error("{}{} must be {expected}, found {found}", prefix(at), described(key))]
    OutOfRange {
        /// Where the value is; `None` for a configuration not read from a file.
        at: Option<Location>,
        /// Its key.
        key: String,
        /// The range, or what the key takes ("in (0, 1]", "a folder").
        expected: String,
        /// The value given.
        found: String,
    },
}

impl ConfigError {
    /// Adds the value's place in `text` to a validation error.
    pub(super) fn located(self, text: &str, path: &Path) -> ConfigError {
        match self {
            ConfigError::OutOfRange {
                at: None,
                key,
                expected,
                found,
            } => {
                let offset = DeTable::parse(text)
                    .ok()
                    .and_then(|doc| value_offset(doc.get_ref(), &key));
                ConfigError::OutOfRange {
                    at: Some(Location {
                        path: path.to_path_buf(),
                        line_col: offset.map(|o| line_col(text, o)),
                    }),
                    key,
                    expected,
                    found,
                }
            }
            other => other,
        }
    }
}

/// `'population' in [search]`, or `'workers'` at the top level.
fn described(key: &str) -> String {
    match key.rsplit_once('.') {
        Some((table, name)) => format!("'{name}' in [{table}]"),
        None => format!("'{key}'"),
    }
}

fn prefix(at: &Option<Location>) -> String {
    at.as_ref().map_or_else(String::new, |at| format!("{at}: "))
}

/// Turns a TOML or serde error into one naming the key, from the span the parser gave.
pub(super) fn from_toml(text: &str, path: &Path, e: &toml::de::Error) -> ConfigError {
    let span = e.span();
    let at = Location {
        path: path.to_path_buf(),
        line_col: span.as_ref().map(|s| line_col(text, s.start)),
    };
    let spanned = span.and_then(|s| text.get(s)).unwrap_or("");
    let message = match one_line(e.message()) {
        // The parser's span is the key; its message does not say which.
        m if m == "duplicate key" && !spanned.is_empty() => format!("duplicate key '{spanned}'"),
        m => m,
    };
    // A syntax error leaves no document to find the key in.
    let found = e.span().and_then(|s| {
        let doc = DeTable::parse(text).ok()?;
        let mut steps = Vec::new();
        let found = find(doc.get_ref(), s.start, &mut steps)?;
        Some((steps, found))
    });
    let Some((steps, found)) = found else {
        return ConfigError::Toml { at, message };
    };
    let key_of = |steps: &[Step]| {
        steps
            .iter()
            .filter_map(|s| match s {
                Step::Key(k) => Some(k.as_str()),
                Step::Index(_) => None,
            })
            .collect::<Vec<_>>()
            .join(".")
    };
    let expected = match expected_type(&steps) {
        Expected::Type(t) => t,
        // `[[search]]`: serde reads the array as a struct's fields in order and
        // complains about whatever comes first; the real mistake is the array.
        Expected::TableNotArray(depth) => {
            return ConfigError::InvalidType {
                at,
                key: key_of(&steps[..depth]),
                expected: "a table",
                found: "an array",
            };
        }
    };
    let key = key_of(&steps);
    if message.starts_with("unknown field ") {
        let expected = match message.split_once(", expected ") {
            Some((_, list)) => list.replace('`', "'"),
            None => "no keys here".to_string(),
        };
        ConfigError::UnknownKey { at, key, expected }
    } else if message.starts_with("invalid type: ") && expected != with_article(found) {
        ConfigError::InvalidType {
            at,
            key,
            expected,
            found: found_article(found),
        }
    } else if message.starts_with("invalid type: ") {
        // An integer beyond what the key's Rust type holds.
        ConfigError::InvalidValue {
            at,
            key,
            message: format!("{spanned} is out of range"),
        }
    } else {
        let message = message.strip_prefix("invalid value: ").unwrap_or(&message);
        // serde names the Rust type; the reader wrote TOML.
        let message = message
            .replace("expected usize", "expected a non-negative integer")
            .replace("expected u64", "expected a non-negative integer")
            .replace('`', "'");
        ConfigError::InvalidValue { at, key, message }
    }
}

/// One step from a table into its values.
enum Step {
    Key(String),
    Index(usize),
}

/// Finds the key or value at byte `offset`; pushes the path to it and returns the
/// TOML type of the value found there.
fn find(table: &DeTable<'_>, offset: usize, steps: &mut Vec<Step>) -> Option<&'static str> {
    let within = |span: std::ops::Range<usize>| {
        // An empty span (at the end of the file) still marks its start.
        span.start <= offset && offset < span.end.max(span.start + 1)
    };
    for (key, value) in table.iter() {
        steps.push(Step::Key(key.get_ref().to_string()));
        if within(key.span()) {
            return Some(value.get_ref().type_str());
        }
        match value.get_ref() {
            // A `[table]`'s own span need not cover its body: always look inside.
            DeValue::Table(inner) => {
                if let Some(found) = find(inner, offset, steps) {
                    return Some(found);
                }
            }
            DeValue::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    steps.push(Step::Index(i));
                    if let DeValue::Table(inner) = item.get_ref()
                        && let Some(found) = find(inner, offset, steps)
                    {
                        return Some(found);
                    }
                    if within(item.span()) {
                        return Some(item.get_ref().type_str());
                    }
                    steps.pop();
                }
            }
            _ => {}
        }
        if within(value.span()) {
            return Some(value.get_ref().type_str());
        }
        steps.pop();
    }
    None
}

/// Byte offset of the value of dotted `key`, if the document sets it.
fn value_offset(table: &DeTable<'_>, key: &str) -> Option<usize> {
    let (head, rest) = match key.split_once('.') {
        Some((head, rest)) => (head, Some(rest)),
        None => (key, None),
    };
    // `printers[1]`: an entry of an array of tables.
    let (head, index) = match head.split_once('[') {
        Some((name, i)) => (
            name,
            i.strip_suffix(']').and_then(|i| i.parse::<usize>().ok()),
        ),
        None => (head, None),
    };
    let mut value = table.get(head)?;
    if let Some(i) = index {
        match value.get_ref() {
            DeValue::Array(items) => value = items.get(i)?,
            _ => return None,
        }
    }
    match (rest, value.get_ref()) {
        (None, _) => Some(value.span().start),
        (Some(rest), DeValue::Table(inner)) => value_offset(inner, rest),
        (Some(_), _) => None,
    }
}

/// What the default configuration has where a value was found.
enum Expected {
    /// A value of this type ("an integer").
    Type(&'static str),
    /// A table, where the document has an array: the first this many steps lead to it.
    TableNotArray(usize),
}

/// The TOML type the default configuration has at `steps`.
fn expected_type(steps: &[Step]) -> Expected {
    let Ok(mut value) = toml::Value::try_from(Config::default()) else {
        return Expected::Type("another type");
    };
    for (depth, step) in steps.iter().enumerate() {
        let next = match step {
            Step::Index(_) if value.is_table() => return Expected::TableNotArray(depth),
            Step::Key(k) => value.get(k.as_str()),
            Step::Index(i) => value.get(*i),
        };
        match next {
            Some(v) => value = v.clone(),
            None => return Expected::Type("another type"),
        }
    }
    Expected::Type(with_article(value.type_str()))
}

/// How a TOML type is named where a key expects it.
fn with_article(toml_type: &str) -> &'static str {
    match toml_type {
        // An integer is taken wherever a float is.
        "float" => "a number",
        other => found_article(other),
    }
}

/// How a TOML type is named where a value has it.
fn found_article(toml_type: &str) -> &'static str {
    match toml_type {
        "string" => "a string",
        "integer" => "an integer",
        "float" => "a float",
        "boolean" => "a boolean",
        "datetime" => "a date-time",
        "array" => "an array",
        "table" => "a table",
        _ => "another type",
    }
}

/// Line and column (from 1, columns in characters) of byte `offset` in `text`.
pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
    let column = text
        .get(line_start..offset)
        .map_or(offset - line_start, |s| s.chars().count());
    (line, column + 1)
}

/// Joins a multi-line parser message into one line.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}
