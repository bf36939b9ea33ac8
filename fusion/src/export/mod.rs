//! `truthcart export`: a run's geo-tagged image database in the formats other tools read:
//! the platform trajectory for evo ([`tum`]), a COLMAP text model of every sensor image
//! ([`colmap`], with the JPEGs out of the frame store by [`images`], and the localization
//! index's 2D-3D tracks when the run has one) and a CSV of every geo-tag ([`csv`]); and the
//! run's LIDAR map as a point cloud ([`ply`]).

pub mod colmap;
pub mod csv;
pub mod images;
pub mod ply;
pub mod tum;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::database::{Database, DatabaseError, Source};

/// A failure exporting a run.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Reading the run's database failed.
    #[error(transparent)]
    Database(#[from] DatabaseError),
    /// An output file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The output file.
        path: PathBuf,
        /// The I/O error creating or writing it.
        #[source]
        source: std::io::Error,
    },
    /// The database lacks something the format needs.
    #[error("the database {}: {detail}", path.display())]
    Incomplete {
        /// The database file (or the run's frame store directory, when that cannot be opened).
        path: PathBuf,
        /// What is missing or unreadable.
        detail: String,
    },
    /// A sensor image could not be cut out of the frame store.
    #[error("image of frame {frame_id} sensor s{sensor}: {detail}")]
    Image {
        /// The run's camera frame number.
        frame_id: u64,
        /// The sensor, 0..5.
        sensor: u8,
        /// What failed: the record lookup, its CRC, the decode or the JPEG encode.
        detail: String,
    },
}

/// The estimate to export: the one asked for, else the final estimate where the end-of-run
/// pass wrote one, else the online one.
pub fn choose_source(db: &Database, requested: Option<Source>) -> Result<Source, ExportError> {
    Ok(match requested {
        Some(s) => s,
        None if db.has_final()? => Source::Final,
        None => Source::Online,
    })
}

/// Creates `path` and runs `body` on a buffered writer, naming the file in any error.
pub(crate) fn write_file(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), ExportError> {
    let err = |source| ExportError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut w = BufWriter::new(File::create(path).map_err(err)?);
    body(&mut w).map_err(err)?;
    w.flush().map_err(err)
}
