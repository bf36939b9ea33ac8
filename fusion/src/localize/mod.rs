//! Localizing a new camera against the run's geo-tagged database (thesis experiment 4), as a
//! chain of stages in the hloc manner, each a function with its inputs and outputs:
//!
//! 1. **index** (`truthcart index RUN_DIR`, [`build::build_index`]): the database images that
//!    matter, chosen by pose ([`selection`]); their SIFT features ([`features`]); a metric 3D
//!    point in E for every keypoint the LIDAR map gives reliable depth to ([`lidar_map`],
//!    [`points`]) and, for the others, one triangulated from tracks across neighbouring
//!    database images ([`tracks`]); a VLAD global descriptor per image over a vocabulary trained on the run's
//!    own features ([`vocabulary`]); the ArUco markers' corners in E ([`marker_corners`]);
//!    all stored in `RUN_DIR/localize/` ([`index`], whose doc is the format).
//! 2. **retrieval** ([`retrieval`]): the database images whose global descriptors are nearest
//!    the query's.
//! 3. **matching** ([`matching`]): the query's features against each candidate's, with the
//!    ratio test, a mutual check and an essential-matrix RANSAC, into 2D-3D correspondences
//!    (the LIDAR point of the matched database keypoint, or a point triangulated from the
//!    database images the keypoint was matched in: [`triangulation`]), plus the corners of
//!    the markers the query shows.
//! 4. **absolute pose** ([`absolute_pose`]): PnP in RANSAC on the correspondences, refined on
//!    its inliers (`refine`), with its covariance, or the reason it is not sure.
//! 5. **the query** ([`query`]): the chain for one image file, with its verdict.

pub mod absolute_pose;
pub mod build;
pub mod features;
pub mod images;
pub mod index;
pub mod lidar_map;
pub mod marker_corners;
pub mod matching;
pub mod nearest;
pub mod points;
pub mod query;
mod refine;
pub mod retrieval;
pub mod selection;
pub mod tracks;
pub mod triangulation;
pub mod vocabulary;

use std::path::PathBuf;

pub use absolute_pose::{
    estimate_absolute_pose, AbsolutePose, Correspondence, CorrespondenceOrigin, PoseOptions,
    PoseRejection,
};
pub use build::{build_index, IndexOptions, IndexProgress, IndexSummary};
pub use features::{FeatureExtractor, Features, Keypoint, SiftOptions};
pub use index::LocalizationIndex;
pub use lidar_map::{LidarMap, MapOptions, PlatformTrajectory};
pub use matching::{CandidateMatch, MatchOptions, QueryMatcher, QueryMatches};
pub use query::{localize_image, QueryOutcome, Verdict};

/// A failure building or reading the localization index, or matching a query against it.
#[derive(Debug, thiserror::Error)]
pub enum LocalizeError {
    /// The run's database could not be read.
    #[error(transparent)]
    Database(#[from] crate::database::DatabaseError),
    /// The run has no final geo-tags (the end-of-run batch pass did not run or did not
    /// finish), which the index is built from.
    #[error(
        "{}: the run has no final geo-tags (run `truthcart fuse --run` to the end, with \
         fusion.batch_after_run = true)",
        path.display()
    )]
    NoFinalTags {
        /// The database.
        path: PathBuf,
    },
    /// The run has no localization index.
    #[error("{}: no localization index (build it with `truthcart index RUN_DIR`)", path.display())]
    NoIndex {
        /// The index directory looked for.
        path: PathBuf,
    },
    /// The index on disk is not one this version reads (format, version, sizes).
    #[error("{}: {detail}", path.display())]
    BadIndex {
        /// The file at fault.
        path: PathBuf,
        /// What is wrong with it.
        detail: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The run's configuration (stored in its database) does not load.
    #[error("the run's configuration: {0}")]
    Config(String),
    /// The run's LIDAR map could not be built.
    #[error(transparent)]
    Map(#[from] lidar_map::MapError),
    /// An image could not be used (empty, wrong type, undecodable).
    #[error("{0}")]
    Image(String),
    /// An OpenCV call failed.
    #[error("OpenCV {op}: {source}")]
    OpenCv {
        /// The operation.
        op: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

impl LocalizeError {
    /// An I/O error on `path`.
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LocalizeError + '_ {
        move |source| LocalizeError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
