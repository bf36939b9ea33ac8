//! A TOML document of the crate's formats (the cart config, a camera description) with spans:
//! turns parser and serde errors into [`ConfigError`]s that name key, table and line, and finds
//! the line of any dotted key.
//!
//! serde stops at the first error. To report them all, the deserializer is re-run on a copy of
//! the spanned tree with each offending key removed (so it takes its default), until it passes.

use std::ops::Range;

use serde::de::DeserializeOwned;
use serde::Serialize;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::checks::Violation;
use crate::error::{ConfigError, Location};
use crate::Config;

/// A parsed config document and its name.
pub(crate) struct Document<'a> {
    origin: &'a str,
    text: &'a str,
    root: Spanned<DeTable<'a>>,
}

/// Whether an error span points at a key or into its value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hit {
    Key,
    Value,
}

impl<'a> Document<'a> {
    /// Parses `text`; every syntax error is returned (the parser recovers where it can).
    pub fn parse(text: &'a str, origin: &'a str) -> Result<Self, Vec<ConfigError>> {
        let (root, errors) = DeTable::parse_recoverable(text);
        let doc = Document { origin, text, root };
        if errors.is_empty() {
            Ok(doc)
        } else {
            Err(errors
                .iter()
                .map(|e| ConfigError::Syntax {
                    at: doc.location(e.span().map(|s| s.start), true),
                    message: one_line(e.message()),
                })
                .collect())
        }
    }

    /// Deserializes the config, collecting every unknown key and wrong value. On errors the
    /// returned config has defaults in place of the offending keys.
    pub fn deserialize(&self) -> (Config, Vec<ConfigError>) {
        self.deserialize_as::<Config>()
    }

    /// Deserializes the document as any of the crate's TOML formats (the cart config, a camera
    /// description), collecting every unknown key and wrong value the same way: on errors the
    /// returned value has defaults in place of the offending keys.
    pub fn deserialize_as<T>(&self) -> (T, Vec<ConfigError>)
    where
        T: DeserializeOwned + Serialize + Default,
    {
        let mut tree = self.root.clone();
        let mut errors = Vec::new();
        // serde would accept an array for a struct (fields by position): refuse it up front.
        if let Ok(shape) = toml::Table::try_from(T::default()) {
            self.reject_non_tables(&shape, tree.get_mut(), &mut Vec::new(), &mut errors);
        }
        // Each round removes one key, so the number of keys bounds the rounds.
        let max_rounds = count_keys(self.root.get_ref()) + 1;
        for _ in 0..max_rounds {
            let de = toml::de::Deserializer::from(tree.clone());
            match T::deserialize(de) {
                Ok(config) => return (config, errors),
                Err(e) => {
                    let found = e
                        .span()
                        .and_then(|span| find_path(tree.get_ref(), &span, &mut Vec::new()));
                    errors.push(self.convert(&e, found.as_ref()));
                    let removed = found
                        .map(|(path, _)| remove_path(tree.get_mut(), &path))
                        .unwrap_or(false);
                    if !removed {
                        break;
                    }
                }
            }
        }
        (T::default(), errors)
    }

    /// Records and removes every value that is not a table where `shape` (the default config)
    /// has one.
    fn reject_non_tables(
        &self,
        shape: &toml::Table,
        doc: &mut DeTable<'_>,
        path: &mut Vec<String>,
        errors: &mut Vec<ConfigError>,
    ) {
        for (name, value) in shape {
            let toml::Value::Table(sub_shape) = value else {
                continue;
            };
            path.push(name.clone());
            let mut remove = false;
            if let Some(v) = doc.get_mut(name.as_str()) {
                let span = v.span();
                match v.get_mut() {
                    DeValue::Table(sub_doc) => {
                        self.reject_non_tables(sub_shape, sub_doc, path, errors)
                    }
                    other => {
                        errors.push(ConfigError::InvalidValue {
                            at: self.location(Some(span.start), true),
                            key: path.join("."),
                            message: format!(
                                "expected a table [{}], found {}",
                                path.join("."),
                                other.type_str()
                            ),
                        });
                        remove = true;
                    }
                }
            }
            if remove {
                doc.remove(name.as_str());
            }
            path.pop();
        }
    }

    /// Turns violations of range and consistency rules into located errors.
    pub fn locate_violations(&self, violations: Vec<Violation>) -> Vec<ConfigError> {
        violations
            .into_iter()
            .map(|v| {
                let (at, written) = self.locate_key_or_related(&v.key, &v.related);
                v.into_error(at, written)
            })
            .collect()
    }

    /// The line of `key` (or, when it is absent, of a related key or the nearest enclosing
    /// table), and the value as written when `key` itself is present.
    pub fn locate_key_or_related(
        &self,
        key: &str,
        related: &[String],
    ) -> (Location, Option<String>) {
        if let Some((key_span, value_span)) = self.find_key(key) {
            let written = one_line(self.text.get(value_span).unwrap_or_default().trim());
            return (self.location(Some(key_span.start), false), Some(written));
        }
        for other in related {
            if let Some((key_span, _)) = self.find_key(other) {
                return (self.location(Some(key_span.start), false), None);
            }
        }
        let mut parent = key;
        while let Some((p, _)) = parent.rsplit_once('.') {
            if let Some((key_span, _)) = self.find_key(p) {
                return (self.location(Some(key_span.start), false), None);
            }
            parent = p;
        }
        (self.location(None, false), None)
    }

    /// True when the document has the dotted key (whatever its value).
    pub fn has_key(&self, dotted: &str) -> bool {
        self.find_key(dotted).is_some()
    }

    /// The document's name, with no line (for what is nowhere in it).
    pub fn whole(&self) -> Location {
        self.location(None, false)
    }

    /// Key span and value span of a dotted key, when the document has it.
    fn find_key(&self, dotted: &str) -> Option<(Range<usize>, Range<usize>)> {
        let mut table = self.root.get_ref();
        let mut parts = dotted.split('.').peekable();
        while let Some(part) = parts.next() {
            let (k, v) = table.get_key_value(part)?;
            if parts.peek().is_none() {
                return Some((k.span(), v.span()));
            }
            table = v.get_ref().as_table()?;
        }
        None
    }

    fn location(&self, offset: Option<usize>, with_column: bool) -> Location {
        let mut at = Location {
            origin: Some(self.origin.to_owned()),
            line: None,
            column: None,
        };
        if let Some(offset) = offset {
            let offset = offset.min(self.text.len());
            let before = self.text.get(..offset).unwrap_or_default();
            let line_start = before.rfind('\n').map_or(0, |i| i + 1);
            at.line = Some(before.matches('\n').count() + 1);
            if with_column {
                let col = self.text.get(line_start..offset).unwrap_or_default();
                at.column = Some(col.chars().count() + 1);
            }
        }
        at
    }

    fn convert(&self, e: &toml::de::Error, found: Option<&(Vec<String>, Hit)>) -> ConfigError {
        let at = self.location(e.span().map(|s| s.start), true);
        let message = plain_expectation(one_line(e.message()));
        match found {
            Some((path, Hit::Key)) if message.starts_with("unknown field `") => {
                let (table, key) = match path.split_last() {
                    Some((key, table)) => (table.join("."), key.clone()),
                    None => (String::new(), String::new()),
                };
                ConfigError::UnknownKey {
                    at,
                    key,
                    table,
                    expected: expected_fields(&message),
                }
            }
            Some((path, _)) => ConfigError::InvalidValue {
                at,
                key: path.join("."),
                message,
            },
            None => ConfigError::InvalidValue {
                at,
                key: "(document)".to_owned(),
                message,
            },
        }
    }
}

/// The field names of serde's "unknown field `x`, expected one of `a`, `b`" (or "expected `a`",
/// "expected `a` or `b`", "there are no fields").
fn expected_fields(message: &str) -> Vec<String> {
    let Some((_, list)) = message.split_once(", expected ") else {
        return Vec::new();
    };
    list.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_owned)
        .collect()
}

/// serde names Rust types in "expected ..."; say what to write in TOML instead.
fn plain_expectation(mut message: String) -> String {
    if message == "wanted string or table" {
        return "expected a string (one of the names in the default config)".to_owned();
    }
    if let Some(i) = message.find("expected struct ") {
        message.truncate(i);
        message.push_str("expected a table");
        return message;
    }
    for (rust, toml) in [
        ("expected u8", "expected an integer 0..=255"),
        ("expected u16", "expected an integer 0..=65535"),
        ("expected u32", "expected an integer 0..=4294967295"),
        ("expected u64", "expected a non-negative integer"),
        ("expected f64", "expected a number"),
    ] {
        if let Some(head) = message.strip_suffix(rust) {
            return format!("{head}{toml}");
        }
    }
    message
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn contains(span: &Range<usize>, pos: usize) -> bool {
    span.start <= pos && pos < span.end || (span.is_empty() && span.start == pos)
}

/// The dotted path of the key (deepest first match) whose key or value the span points into.
fn find_path(
    table: &DeTable<'_>,
    span: &Range<usize>,
    path: &mut Vec<String>,
) -> Option<(Vec<String>, Hit)> {
    for (k, v) in table.iter() {
        path.push(k.get_ref().to_string());
        if contains(&k.span(), span.start) {
            return Some((path.clone(), Hit::Key));
        }
        // Tables are searched whatever their own span covers: a `[header]` table's span need
        // not enclose its body.
        if let DeValue::Table(t) = v.get_ref() {
            if let Some(found) = find_path(t, span, path) {
                return Some(found);
            }
        }
        if contains(&v.span(), span.start) {
            return Some((path.clone(), Hit::Value));
        }
        path.pop();
    }
    None
}

fn remove_path(table: &mut DeTable<'_>, path: &[String]) -> bool {
    match path {
        [] => false,
        [key] => table.remove(key.as_str()).is_some(),
        [first, rest @ ..] => match table.get_mut(first.as_str()).map(|v| v.get_mut()) {
            Some(DeValue::Table(t)) => remove_path(t, rest),
            _ => false,
        },
    }
}

fn count_keys(table: &DeTable<'_>) -> usize {
    table
        .values()
        .map(|v| match v.get_ref() {
            DeValue::Table(t) => 1 + count_keys(t),
            _ => 1,
        })
        .sum()
}
