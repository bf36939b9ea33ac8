//! Errors of loading and validating a config: each names the file, the line, the key and what
//! was expected, so a person can fix the file without reading the code.

use std::fmt;
use std::path::PathBuf;

/// Where in a config document something is: the document's name and, when known, a 1-based line
/// and column.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Location {
    /// Name of the document, usually its path as given (`config.toml`); `None` for a config built
    /// in code.
    pub origin: Option<String>,
    /// 1-based line, when the item was found in the document.
    pub line: Option<usize>,
    /// 1-based column (in characters), when it is meaningful.
    pub column: Option<usize>,
}

impl Location {
    /// The error prefix: `config.toml:12:1: `, `config.toml:7: `, `config.toml: ` or nothing.
    fn prefix(&self) -> String {
        let mut s = String::new();
        if let Some(origin) = &self.origin {
            s.push_str(origin);
        }
        if let Some(line) = self.line {
            if !s.is_empty() {
                s.push(':');
            }
            s.push_str(&line.to_string());
            if let Some(column) = self.column {
                s.push(':');
                s.push_str(&column.to_string());
            }
        }
        if !s.is_empty() {
            s.push_str(": ");
        }
        s
    }
}

/// One problem with a config. `Display` is a single line that starts with `file:line[:column]:`.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file (or camera description) could not be read.
    #[error("cannot read {what} {}: {source}", path.display())]
    Io {
        /// What the file is (`config`, `camera description`).
        what: &'static str,
        /// The file that was to be read.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// The document is not valid TOML.
    #[error("{}TOML syntax error: {message}", at.prefix())]
    Syntax {
        /// Where the parser stopped.
        at: Location,
        /// The parser's description.
        message: String,
    },

    /// A key that truthcart does not know (usually a typo): rejected, never ignored.
    #[error("{}unknown key `{key}` {} (expected one of: {})",
        at.prefix(), table_name(table), expected.join(", "))]
    UnknownKey {
        /// Where the key is.
        at: Location,
        /// The unknown key as written.
        key: String,
        /// Dotted path of the table holding it (`lidar`, `camera.sensors.s1`); empty = top level.
        table: String,
        /// The keys that table accepts.
        expected: Vec<String>,
    },

    /// A value of the wrong type or spelling (`port = "x"`, `model = "hdl99"`).
    #[error("{}{key}: {message}", at.prefix())]
    InvalidValue {
        /// Where the value is.
        at: Location,
        /// Dotted key (`lidar.port`).
        key: String,
        /// What was found and what was expected.
        message: String,
    },

    /// A key the format requires is not in the document.
    #[error("{}missing key `{key}` ({meaning})", at.prefix())]
    MissingKey {
        /// The document (no line: the key is nowhere in it).
        at: Location,
        /// Dotted key (`fx`, `camera_matrix`).
        key: String,
        /// What the key holds, so the person knows what to add.
        meaning: String,
    },

    /// A number outside its allowed range.
    #[error("{}{key} = {value} is out of range {range}", at.prefix())]
    OutOfRange {
        /// Where the key is.
        at: Location,
        /// Dotted key (`lidar.expected_rpm`).
        key: String,
        /// The value as written in the file (or formatted, for a default).
        value: String,
        /// The allowed range, `300..=1200` (inclusive) or `0..360` (end excluded).
        range: String,
    },

    /// A value that is well-formed but not acceptable here (a rule across keys, a bad name).
    #[error("{}{key} = {value}: {reason}", at.prefix())]
    Invalid {
        /// Where the key (or the key it depends on) is.
        at: Location,
        /// Dotted key.
        key: String,
        /// The value as written (or formatted, for a default).
        value: String,
        /// Why it is refused.
        reason: String,
    },

    /// A file the config refers to (calibration, landmark survey, replay input) does not exist.
    #[error("{}{key} = {value}: file not found (looked for {})", at.prefix(), resolved.display())]
    MissingFile {
        /// Where the key is.
        at: Location,
        /// Dotted key (`lidar.calibration`).
        key: String,
        /// The path as written in the config.
        value: String,
        /// The path that was checked (relative paths resolved against the config's directory).
        resolved: PathBuf,
    },

    /// The config could not be written as TOML (not expected for any value this crate accepts).
    #[error("cannot serialize config to TOML: {message}")]
    Serialize {
        /// The serializer's description.
        message: String,
    },
}

fn table_name(table: &str) -> String {
    if table.is_empty() {
        "at the top level".to_owned()
    } else {
        format!("in [{table}]")
    }
}

impl ConfigError {
    /// The location of the problem, when it has one.
    pub fn location(&self) -> Option<&Location> {
        match self {
            ConfigError::Io { .. } | ConfigError::Serialize { .. } => None,
            ConfigError::Syntax { at, .. }
            | ConfigError::UnknownKey { at, .. }
            | ConfigError::InvalidValue { at, .. }
            | ConfigError::MissingKey { at, .. }
            | ConfigError::OutOfRange { at, .. }
            | ConfigError::Invalid { at, .. }
            | ConfigError::MissingFile { at, .. } => Some(at),
        }
    }

    /// The dotted key the problem is about (`lidar.expected_rpm`), when there is one.
    pub fn key(&self) -> Option<String> {
        match self {
            ConfigError::UnknownKey { key, table, .. } if table.is_empty() => Some(key.clone()),
            ConfigError::UnknownKey { key, table, .. } => Some(format!("{table}.{key}")),
            ConfigError::InvalidValue { key, .. }
            | ConfigError::MissingKey { key, .. }
            | ConfigError::OutOfRange { key, .. }
            | ConfigError::Invalid { key, .. }
            | ConfigError::MissingFile { key, .. } => Some(key.clone()),
            _ => None,
        }
    }
}

/// Every problem found in one config, in document order. `Display` prints one error per line,
/// ready for `truthcart config check`.
#[derive(Debug, Default)]
pub struct ConfigErrors(Vec<ConfigError>);

impl ConfigErrors {
    /// Wraps a list of errors, ordering them by line (errors without a line come first).
    pub fn new(mut errors: Vec<ConfigError>) -> Self {
        errors.sort_by_key(|e| {
            let at = e.location();
            (
                at.and_then(|l| l.line).unwrap_or(0),
                at.and_then(|l| l.column).unwrap_or(0),
            )
        });
        ConfigErrors(errors)
    }

    /// The errors, in document order.
    pub fn errors(&self) -> &[ConfigError] {
        &self.0
    }

    /// Iterates over the errors, in document order.
    pub fn iter(&self) -> std::slice::Iter<'_, ConfigError> {
        self.0.iter()
    }

    /// How many errors there are.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True when there is none (never the case for an `Err` returned by this crate).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The errors, by value.
    pub fn into_vec(self) -> Vec<ConfigError> {
        self.0
    }

    /// `Ok(())` for an empty list, `Err(self)` otherwise.
    pub(crate) fn into_result(self) -> Result<(), ConfigErrors> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(self)
        }
    }
}

impl From<ConfigError> for ConfigErrors {
    fn from(e: ConfigError) -> Self {
        ConfigErrors(vec![e])
    }
}

impl IntoIterator for ConfigErrors {
    type Item = ConfigError;
    type IntoIter = std::vec::IntoIter<ConfigError>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

impl<'a> IntoIterator for &'a ConfigErrors {
    type Item = &'a ConfigError;
    type IntoIter = std::slice::Iter<'a, ConfigError>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigErrors {}
