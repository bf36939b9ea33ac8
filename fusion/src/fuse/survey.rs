//! The landmark survey: marker id and surveyed position in the environment frame, one per
//! line of a CSV `id,x,y[,z]` (a header line is allowed; `#` starts a comment).

use std::collections::BTreeMap;
use std::path::Path;

use crate::smoother::se2::Point2;

/// A surveyed marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyedMarker {
    /// The marker's dictionary ID.
    pub id: u32,
    /// x of the marker centre in the environment frame E, metres.
    pub x_m: f64,
    /// y of the marker centre in the environment frame E, metres.
    pub y_m: f64,
    /// Height of the marker centre, when surveyed.
    pub z_m: Option<f64>,
}

/// Why a survey could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The survey file.
        path: String,
        /// The read error.
        source: std::io::Error,
    },
    /// A line is not `id,x,y[,z]` (or repeats an id).
    #[error("{path}:{line}: {message}")]
    Line {
        /// The survey file (or whatever `origin` named the text).
        path: String,
        /// The line number, from 1.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
}

/// Reads a survey file.
pub fn read_survey(path: &Path) -> Result<Vec<SurveyedMarker>, SurveyError> {
    let text = std::fs::read_to_string(path).map_err(|source| SurveyError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_survey(&text, &path.display().to_string())
}

/// Parses survey text (`origin` names it in errors).
pub fn parse_survey(text: &str, origin: &str) -> Result<Vec<SurveyedMarker>, SurveyError> {
    let mut out: Vec<SurveyedMarker> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let err = |message: String| SurveyError::Line {
            path: origin.to_owned(),
            line: i + 1,
            message,
        };
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if out.is_empty() && fields.first().is_some_and(|f| f.parse::<u32>().is_err()) {
            // The header.
            continue;
        }
        if !(3..=4).contains(&fields.len()) {
            return Err(err(format!(
                "expected `id,x,y[,z]`, got {} fields",
                fields.len()
            )));
        }
        let id = fields[0]
            .parse::<u32>()
            .map_err(|e| err(format!("id `{}`: {e}", fields[0])))?;
        let num = |k: usize, name: &str| -> Result<f64, SurveyError> {
            let v = fields[k]
                .parse::<f64>()
                .map_err(|e| err(format!("{name} `{}`: {e}", fields[k])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!("{name} `{}` is not finite", fields[k])))
            }
        };
        let m = SurveyedMarker {
            id,
            x_m: num(1, "x")?,
            y_m: num(2, "y")?,
            z_m: if fields.len() == 4 {
                Some(num(3, "z")?)
            } else {
                None
            },
        };
        if out.iter().any(|o| o.id == id) {
            return Err(err(format!("marker {id} is surveyed twice")));
        }
        out.push(m);
    }
    Ok(out)
}

/// The survey as the graph wants it: id -> (x, y).
pub fn positions(survey: &[SurveyedMarker]) -> BTreeMap<u32, Point2> {
    survey
        .iter()
        .map(|m| (m.id, Point2::new(m.x_m, m.y_m)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_simulators_survey_and_names_bad_lines() {
        let s =
            parse_survey("id,x,y,z\n1,2.9973,0.1873,0.9360\n2,6.0,0.19\n", "s.csv").expect("parse");
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].z_m, None);
        let e = parse_survey("id,x,y\n1,2,3\n2,x,3\n", "s.csv").unwrap_err();
        assert_eq!(e.to_string(), "s.csv:3: x `x`: invalid float literal");
        let e = parse_survey("1,2,3\n1,2,3\n", "s.csv").unwrap_err();
        assert!(
            e.to_string()
                .contains("s.csv:2: marker 1 is surveyed twice"),
            "{e}"
        );
    }
}
