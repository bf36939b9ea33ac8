//! What can go wrong with `fusion.sqlite`, naming the file, table and operation.

use std::path::PathBuf;

/// A failure opening, writing or reading the geo-tagged image database.
#[derive(Debug, thiserror::Error)]
pub enum DatabaseError {
    /// The file could not be opened or created as SQLite.
    #[error("cannot open the database {}: {source}", path.display())]
    Open {
        /// The database file.
        path: PathBuf,
        /// SQLite's reason.
        #[source]
        source: rusqlite::Error,
    },
    /// `create` refuses to overwrite a run's database.
    #[error(
        "the database {} already exists: a run's database is never overwritten",
        path.display()
    )]
    AlreadyExists {
        /// The existing database file.
        path: PathBuf,
    },
    /// The file was written by another layout version, or is not a truthcart database.
    #[error(
        "the database {} has {}, this truthcart reads schema version {expected}",
        path.display(),
        match found {
            Some(v) => format!("schema version {v}"),
            None => "no schema version (not a truthcart fusion.sqlite?)".to_string(),
        }
    )]
    SchemaVersion {
        /// The database file.
        path: PathBuf,
        /// The `schema_version` stored in its `run_meta`, verbatim; `None` when it has none
        /// (or its `run_meta` cannot be read, as in a file that is not a truthcart database).
        found: Option<String>,
        /// The schema version this build reads and writes.
        expected: u32,
    },
    /// A statement on one table failed (constraint, I/O, a busy file...).
    #[error("{operation} on table {table}: {source}")]
    Sql {
        /// The table the statement was on.
        table: &'static str,
        /// What the statement was doing (`insert`, `select`, `commit the final estimate`...).
        operation: &'static str,
        /// SQLite's reason.
        #[source]
        source: rusqlite::Error,
    },
    /// A value cannot be stored (out of SQLite's range) or a stored value makes no sense.
    #[error("table {table}, column {column}: {detail}")]
    Value {
        /// The table of the value.
        table: &'static str,
        /// The column of the value.
        column: &'static str,
        /// What is wrong with it (e.g. "-3 is negative").
        detail: String,
    },
}

impl DatabaseError {
    /// A closure turning a rusqlite error into [`DatabaseError::Sql`] for `map_err`.
    pub(crate) fn sql(
        table: &'static str,
        operation: &'static str,
    ) -> impl FnOnce(rusqlite::Error) -> DatabaseError {
        move |source| DatabaseError::Sql {
            table,
            operation,
            source,
        }
    }
}
