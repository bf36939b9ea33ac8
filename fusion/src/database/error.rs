//! What can go wrong with `fusion.sqlite`, naming the file, table and operation.

use std::path::PathBuf;

/// A failure opening, writing or reading the geo-tagged image database.
#[derive(Debug, thiserror::Error)]
pub enum DatabaseError {
    /// The file could not be opened or created as SQLite.
    #[error("cannot open the database {}: {source}", path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
    /// `create` refuses to overwrite a run's database.
    #[error(
        "the database {} already exists: a run's database is never overwritten",
        path.display()
    )]
    AlreadyExists { path: PathBuf },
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
        path: PathBuf,
        found: Option<String>,
        expected: u32,
    },
    /// A statement on one table failed (constraint, I/O, a busy file...).
    #[error("{operation} on table {table}: {source}")]
    Sql {
        table: &'static str,
        operation: &'static str,
        #[source]
        source: rusqlite::Error,
    },
    /// A value cannot be stored (out of SQLite's range) or a stored value makes no sense.
    #[error("table {table}, column {column}: {detail}")]
    Value {
        table: &'static str,
        column: &'static str,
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
