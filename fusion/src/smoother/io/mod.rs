//! Graph files: g2o 2D, GTSAM's 2D dataset format (as `gtsam.load2D` reads it), and
//! truthcart's own format, which the fusion process writes for every run.
//!
//! Every reader returns a [`FactorGraph`] whose factors are in file order (for truthcart's
//! format that is time order, which [`FactorGraph::incremental_steps`] replays) and whose
//! initial values are in first-appearance order. A malformed line is an error naming the file,
//! the line and what is wrong.

pub mod g2o;
pub mod gtsam;
pub mod truthcart;

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;

use super::factor::Values;
use super::graph::FactorGraph;
use super::noise::NoiseModel;

/// A graph file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// g2o's 2D format (`VERTEX_SE2`, `VERTEX_XY`, `EDGE_SE2`, `EDGE_SE2_XY`; see [`g2o`]).
    G2o,
    /// GTSAM's 2D dataset format, as `gtsam.load2D` reads it (see [`gtsam`]).
    Gtsam,
    /// truthcart's own format, which the fusion process writes for every run (see
    /// [`truthcart`]).
    Truthcart,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::G2o => "g2o",
            Format::Gtsam => "gtsam",
            Format::Truthcart => "truthcart",
        })
    }
}

/// A graph file cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum GraphFileError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The graph file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A line is malformed (unknown variable, wrong field count, a bad number...).
    #[error("{}:{line}: {message}", path.display())]
    Line {
        /// The graph file (or whatever the parsed text was named).
        path: PathBuf,
        /// The line number, from 1.
        line: usize,
        /// The line's tag and what is wrong with it.
        message: String,
    },
}

/// Reads a graph file in the given format.
pub fn read(path: &Path, format: Format) -> Result<FactorGraph, GraphFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| GraphFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, format, path)
}

/// Parses graph text; `path` only names the source in errors.
pub fn parse(text: &str, format: Format, path: &Path) -> Result<FactorGraph, GraphFileError> {
    let r = match format {
        Format::G2o => g2o::parse(text),
        Format::Gtsam => gtsam::parse(text),
        Format::Truthcart => truthcart::parse(text),
    };
    r.map_err(|(line, message)| GraphFileError::Line {
        path: path.to_path_buf(),
        line,
        message,
    })
}

/// Guesses the format: a `.g2o` extension means g2o; otherwise the first tag only one format
/// has decides (`VERTEX2`, `EDGE2`, `ODOMETRY`, `LANDMARK`, `BR`: GTSAM; `PRIOR_SE2`,
/// `PRIOR_XY`, `EDGE_BEARING_RANGE`: truthcart; `EDGE_SE2_XY`: g2o). A file of only
/// `VERTEX_SE2`/`VERTEX_XY`/`EDGE_SE2` lines reads the same in g2o and truthcart's format.
pub fn detect(path: &Path, text: &str) -> Format {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("g2o"))
    {
        return Format::G2o;
    }
    for line in text.lines() {
        match line.split_whitespace().next() {
            Some("VERTEX2" | "EDGE2" | "ODOMETRY" | "LANDMARK" | "BR" | "VERTEX" | "EDGE") => {
                return Format::Gtsam
            }
            Some("PRIOR_SE2" | "PRIOR_XY" | "EDGE_BEARING_RANGE") => return Format::Truthcart,
            Some("EDGE_SE2_XY") => return Format::G2o,
            _ => {}
        }
    }
    Format::Truthcart
}

/// A line-level parse error: (1-based line number, message).
pub(crate) type LineError = (usize, String);

/// The whitespace-separated fields of one line after its tag.
pub(crate) struct Fields<'a> {
    pub line: usize,
    pub tag: &'a str,
    fields: Vec<&'a str>,
}

impl<'a> Fields<'a> {
    /// Splits a line; `None` for blank lines and `#` comments.
    pub fn split(line_no: usize, line: &'a str) -> Option<Self> {
        let line = line.split('#').next().unwrap_or("");
        let mut it = line.split_whitespace();
        let tag = it.next()?;
        Some(Self {
            line: line_no,
            tag,
            fields: it.collect(),
        })
    }

    pub fn err(&self, msg: impl Into<String>) -> LineError {
        (self.line, format!("{}: {}", self.tag, msg.into()))
    }

    /// Requires exactly `n` fields (`exact`) or at least `n`.
    pub fn expect(&self, n: usize, exact: bool, names: &str) -> Result<(), LineError> {
        let k = self.fields.len();
        if k < n || (exact && k != n) {
            Err(self.err(format!("expected {n} fields ({names}), found {k}")))
        } else {
            Ok(())
        }
    }

    pub fn id(&self, i: usize, name: &str) -> Result<u64, LineError> {
        self.fields[i].parse::<u64>().map_err(|_| {
            self.err(format!(
                "{name} {:?} is not a non-negative integer",
                self.fields[i]
            ))
        })
    }

    pub fn num(&self, i: usize, name: &str) -> Result<f64, LineError> {
        match self.fields[i].parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(format!(
                "{name} {:?} is not a finite number",
                self.fields[i]
            ))),
        }
    }

    pub fn nums<const N: usize>(
        &self,
        start: usize,
        names: [&str; N],
    ) -> Result<[f64; N], LineError> {
        let mut out = [0.0; N];
        for (k, name) in names.iter().enumerate() {
            out[k] = self.num(start + k, name)?;
        }
        Ok(out)
    }
}

/// A symmetric matrix from its upper triangle, row-major (`I11 I12 I13 I22 I23 I33`).
pub(crate) fn upper_triangle(n: usize, upper: &[f64]) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(n, n);
    let mut k = 0;
    for r in 0..n {
        for c in r..n {
            m[(r, c)] = upper[k];
            m[(c, r)] = upper[k];
            k += 1;
        }
    }
    m
}

/// A Gaussian noise model from an upper-triangle information matrix, or a line error.
pub(crate) fn information(
    f: &Fields<'_>,
    n: usize,
    upper: &[f64],
) -> Result<NoiseModel, LineError> {
    NoiseModel::from_information(upper_triangle(n, upper))
        .map_err(|e| f.err(format!("information {e}")))
}

/// Inserts an initial value, rejecting a second definition of the same variable.
pub(crate) fn insert_new(
    values: &mut Values,
    f: &Fields<'_>,
    key: super::factor::Key,
    v: super::factor::Value,
) -> Result<(), LineError> {
    if values.contains(&key) {
        return Err(f.err(format!("{key} is defined twice")));
    }
    values.insert(key, v);
    Ok(())
}
