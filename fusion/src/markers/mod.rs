//! ArUco markers in camera images: which predefined dictionary the walls carry, and the
//! OpenCV detector that finds them with sub-pixel corners. The corners are what the marker
//! measurements start from (DESIGN.md): the centre gives the bearing, the polygon area the
//! thesis range model, all four a PnP pose.

pub mod detect;
pub mod keyframe;
pub mod measure;

use std::fmt;
use std::str::FromStr;

use opencv::aruco::PREDEFINED_DICTIONARY_NAME;

pub use detect::{DetectedMarker, DetectorConfig, MarkerDetector, MarkerError};
pub use keyframe::{Keyframe, KeyframeSelector};
pub use measure::{measure, MarkerMeasurement, MeasureConfig};

/// An OpenCV predefined ArUco dictionary: `NxN_M` is M markers of N x N code cells (plus a
/// one-cell black border). The cart's markers are 6x6_250 (DESIGN.md); the thesis also tested
/// a 4x4 dictionary for its 55 mm markers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Dictionary {
    /// 4x4 cells, 50 markers.
    Dict4x4_50,
    /// 4x4 cells, 100 markers.
    Dict4x4_100,
    /// 4x4 cells, 250 markers.
    Dict4x4_250,
    /// 4x4 cells, 1000 markers.
    Dict4x4_1000,
    /// 5x5 cells, 50 markers.
    Dict5x5_50,
    /// 5x5 cells, 100 markers.
    Dict5x5_100,
    /// 5x5 cells, 250 markers.
    Dict5x5_250,
    /// 5x5 cells, 1000 markers.
    Dict5x5_1000,
    /// 6x6 cells, 50 markers.
    Dict6x6_50,
    /// 6x6 cells, 100 markers.
    Dict6x6_100,
    /// 6x6 cells, 250 markers: the cart's markers.
    #[default]
    Dict6x6_250,
    /// 6x6 cells, 1000 markers.
    Dict6x6_1000,
    /// 7x7 cells, 50 markers.
    Dict7x7_50,
    /// 7x7 cells, 100 markers.
    Dict7x7_100,
    /// 7x7 cells, 250 markers.
    Dict7x7_250,
    /// 7x7 cells, 1000 markers.
    Dict7x7_1000,
}

impl Dictionary {
    /// Every supported dictionary, smallest codes first.
    pub const ALL: [Dictionary; 16] = [
        Dictionary::Dict4x4_50,
        Dictionary::Dict4x4_100,
        Dictionary::Dict4x4_250,
        Dictionary::Dict4x4_1000,
        Dictionary::Dict5x5_50,
        Dictionary::Dict5x5_100,
        Dictionary::Dict5x5_250,
        Dictionary::Dict5x5_1000,
        Dictionary::Dict6x6_50,
        Dictionary::Dict6x6_100,
        Dictionary::Dict6x6_250,
        Dictionary::Dict6x6_1000,
        Dictionary::Dict7x7_50,
        Dictionary::Dict7x7_100,
        Dictionary::Dict7x7_250,
        Dictionary::Dict7x7_1000,
    ];

    /// The name used in configuration and on the command line (`"6x6_250"`).
    pub const fn as_str(self) -> &'static str {
        match self {
            Dictionary::Dict4x4_50 => "4x4_50",
            Dictionary::Dict4x4_100 => "4x4_100",
            Dictionary::Dict4x4_250 => "4x4_250",
            Dictionary::Dict4x4_1000 => "4x4_1000",
            Dictionary::Dict5x5_50 => "5x5_50",
            Dictionary::Dict5x5_100 => "5x5_100",
            Dictionary::Dict5x5_250 => "5x5_250",
            Dictionary::Dict5x5_1000 => "5x5_1000",
            Dictionary::Dict6x6_50 => "6x6_50",
            Dictionary::Dict6x6_100 => "6x6_100",
            Dictionary::Dict6x6_250 => "6x6_250",
            Dictionary::Dict6x6_1000 => "6x6_1000",
            Dictionary::Dict7x7_50 => "7x7_50",
            Dictionary::Dict7x7_100 => "7x7_100",
            Dictionary::Dict7x7_250 => "7x7_250",
            Dictionary::Dict7x7_1000 => "7x7_1000",
        }
    }

    /// Code cells per side of a marker (4 for 4x4_50), border excluded.
    pub const fn marker_bits(self) -> u32 {
        (self as u32) / 4 + 4
    }

    /// Number of markers: valid ids are `0..markers()`.
    pub const fn markers(self) -> u32 {
        match (self as u32) % 4 {
            0 => 50,
            1 => 100,
            2 => 250,
            _ => 1000,
        }
    }

    /// OpenCV's name for it.
    pub const fn to_opencv(self) -> PREDEFINED_DICTIONARY_NAME {
        use PREDEFINED_DICTIONARY_NAME as P;
        match self {
            Dictionary::Dict4x4_50 => P::DICT_4X4_50,
            Dictionary::Dict4x4_100 => P::DICT_4X4_100,
            Dictionary::Dict4x4_250 => P::DICT_4X4_250,
            Dictionary::Dict4x4_1000 => P::DICT_4X4_1000,
            Dictionary::Dict5x5_50 => P::DICT_5X5_50,
            Dictionary::Dict5x5_100 => P::DICT_5X5_100,
            Dictionary::Dict5x5_250 => P::DICT_5X5_250,
            Dictionary::Dict5x5_1000 => P::DICT_5X5_1000,
            Dictionary::Dict6x6_50 => P::DICT_6X6_50,
            Dictionary::Dict6x6_100 => P::DICT_6X6_100,
            Dictionary::Dict6x6_250 => P::DICT_6X6_250,
            Dictionary::Dict6x6_1000 => P::DICT_6X6_1000,
            Dictionary::Dict7x7_50 => P::DICT_7X7_50,
            Dictionary::Dict7x7_100 => P::DICT_7X7_100,
            Dictionary::Dict7x7_250 => P::DICT_7X7_250,
            Dictionary::Dict7x7_1000 => P::DICT_7X7_1000,
        }
    }
}

impl fmt::Display for Dictionary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A dictionary name that is none of [`Dictionary::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown ArUco dictionary {name:?} (valid: {})", valid_names())]
pub struct UnknownDictionary {
    /// The name as given.
    pub name: String,
}

fn valid_names() -> String {
    Dictionary::ALL.map(Dictionary::as_str).join(", ")
}

impl FromStr for Dictionary {
    type Err = UnknownDictionary;

    /// `"6x6_250"`; case does not matter, and OpenCV's own spelling (`DICT_6X6_250`) is
    /// accepted too, since that is what people copy from OpenCV's documentation.
    fn from_str(s: &str) -> Result<Dictionary, UnknownDictionary> {
        let trimmed = s.trim();
        let lower = trimmed.to_ascii_lowercase();
        let bare = lower.strip_prefix("dict_").unwrap_or(&lower);
        Dictionary::ALL
            .into_iter()
            .find(|d| d.as_str() == bare)
            .ok_or_else(|| UnknownDictionary {
                name: trimmed.to_string(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_match_opencvs() {
        for d in Dictionary::ALL {
            assert_eq!(d.as_str().parse::<Dictionary>(), Ok(d));
            assert_eq!(d.to_string(), d.as_str());
            // OpenCV's enum name is the same name, upper case, with DICT_ in front.
            let cv = format!("{:?}", d.to_opencv());
            assert_eq!(cv, format!("DICT_{}", d.as_str().to_ascii_uppercase()));
            assert_eq!(cv.parse::<Dictionary>(), Ok(d));
            let (bits, markers) = d.as_str().split_once('_').unwrap();
            assert_eq!(bits, format!("{0}x{0}", d.marker_bits()));
            assert_eq!(markers, d.markers().to_string());
        }
        assert_eq!(Dictionary::default(), Dictionary::Dict6x6_250);
        assert_eq!(" 4X4_50 ".parse::<Dictionary>(), Ok(Dictionary::Dict4x4_50));
    }

    #[test]
    fn an_unknown_name_lists_the_valid_ones() {
        let err = "6x6_251".parse::<Dictionary>().unwrap_err();
        let text = err.to_string();
        assert!(
            text.starts_with("unknown ArUco dictionary \"6x6_251\""),
            "{text}"
        );
        for d in Dictionary::ALL {
            assert!(text.contains(d.as_str()), "{text}");
        }
        assert!("".parse::<Dictionary>().is_err());
        assert!("dict_".parse::<Dictionary>().is_err());
    }
}
