//! The geo-tagged image database: one SQLite file, `fusion.sqlite`, in the run directory.
//!
//! The fusion process writes it while the run is driven: the run's metadata, the sensors and
//! their calibrations once, then every second or so a batch of frames with their online
//! geo-tags (each batch one transaction), the smoother's platform trajectory and landmark
//! estimates, marker keyframes and gaps. After the run, the batch pass's result is written by
//! [`Database::write_final`] in a single transaction: a crash part-way leaves the file exactly
//! as it was, online tags intact. The file is in WAL mode, so `truthcart export` or any SQLite
//! client can read it while it is being written.
//!
//! Images are not copied in: each `frames` row points at its record in the run's frame store
//! (`camera/frames.tcf`). The tables, columns, units and frames are documented in [`schema`].
//!
//! Order of writes (the foreign keys enforce it): intrinsics, then sensors, then frames, then
//! their poses; landmarks before their estimates and keyframes.

mod error;
mod reader;
pub mod rows;
pub mod schema;
mod writer;

use std::path::{Path, PathBuf};

use rusqlite::Connection;

pub use error::DatabaseError;
pub use rows::{
    FinalEstimate, FramePoseRow, FrameRow, GapKind, GapRow, IntrinsicsRow, KeyframeRow,
    LandmarkEstimateRow, LandmarkRow, PlatformPoseRow, RunInfo, SensorRow, Source, TaggedFrame,
};
pub use schema::SCHEMA_VERSION;

/// An open `fusion.sqlite`: written by the fusion ([`Database::create`]), read by the exporters
/// ([`Database::open`]).
pub struct Database {
    conn: Connection,
    path: PathBuf,
}

impl std::fmt::Debug for Database {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Database")
            .field("path", &self.path)
            .finish()
    }
}

impl Database {
    /// The file this database lives in.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
