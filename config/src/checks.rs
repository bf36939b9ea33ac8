//! Range and consistency checks over a deserialized config. Each section's `check` records
//! violations by dotted key; the document layer then finds the key's line and the value as
//! written, so the rules here stay free of any knowledge of spans.

use std::fmt::Display;

use crate::error::{ConfigError, Location};

/// One broken rule.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Violation {
    /// Dotted key the rule is about (`lidar.expected_rpm`).
    pub key: String,
    /// The value formatted from the config (used when the key is not in the document).
    pub value: String,
    /// What is wrong.
    pub kind: ViolationKind,
    /// Other keys to point at when `key` is absent from the document (it kept its default and a
    /// related key made it invalid).
    pub related: Vec<String>,
}

impl Violation {
    /// The error for this violation at `at`; `written` is the value as the document spells it
    /// (`None` when the key kept its default).
    pub fn into_error(self, at: Location, written: Option<String>) -> ConfigError {
        let value = written.unwrap_or_else(|| format!("{} (default)", self.value));
        match self.kind {
            ViolationKind::OutOfRange { range } => ConfigError::OutOfRange {
                at,
                key: self.key,
                value,
                range,
            },
            ViolationKind::Invalid { reason } => ConfigError::Invalid {
                at,
                key: self.key,
                value,
                reason,
            },
        }
    }
}

/// What kind of rule was broken.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum ViolationKind {
    /// A number outside `range` (already formatted: `300..=1200`, `0..360`).
    OutOfRange { range: String },
    /// Anything else.
    Invalid { reason: String },
}

/// Collector of violations.
#[derive(Debug, Default)]
pub(crate) struct Checks {
    pub violations: Vec<Violation>,
}

impl Checks {
    /// `lo <= value <= hi`; also rejects NaN for floats.
    pub fn range<T: PartialOrd + Display>(&mut self, key: &str, value: T, lo: T, hi: T) {
        if !(lo <= value && value <= hi) {
            self.violations.push(Violation {
                key: key.to_owned(),
                value: value.to_string(),
                kind: ViolationKind::OutOfRange {
                    range: format!("{lo}..={hi}"),
                },
                related: Vec::new(),
            });
        }
    }

    /// `lo <= value < hi` (angles that wrap: `0..360`).
    pub fn range_half_open(&mut self, key: &str, value: f64, lo: f64, hi: f64) {
        if !(lo <= value && value < hi) {
            self.violations.push(Violation {
                key: key.to_owned(),
                value: value.to_string(),
                kind: ViolationKind::OutOfRange {
                    range: format!("{lo}..{hi}"),
                },
                related: Vec::new(),
            });
        }
    }

    /// Records a broken rule with a reason; `related` keys locate it when `key` kept its default.
    pub fn invalid(
        &mut self,
        key: &str,
        value: impl Display,
        reason: impl Into<String>,
        related: &[&str],
    ) {
        self.violations.push(Violation {
            key: key.to_owned(),
            value: value.to_string(),
            kind: ViolationKind::Invalid {
                reason: reason.into(),
            },
            related: related.iter().map(|k| (*k).to_owned()).collect(),
        });
    }
}

/// Formats an optional path for a message.
pub(crate) fn quoted(s: impl Display) -> String {
    format!("\"{s}\"")
}
