//! The client side of the control socket (what `truthcart start|stop|status` use).

use std::io::{self, BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

use super::Request;

/// Why a request got no reply.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The socket could not be reached; the message says what that usually means.
    #[error("cannot connect to {path}: {source} ({hint})")]
    Connect {
        /// The socket.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
        /// What to do about it.
        hint: &'static str,
    },
    /// Sending or receiving failed, or the daemon closed the connection without a reply.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The socket.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The reason.
        #[source]
        source: io::Error,
    },
    /// The reply was not JSON.
    #[error("{path}: the reply is not JSON ({source}): {line:?}")]
    BadReply {
        /// The socket.
        path: PathBuf,
        /// The line received.
        line: String,
        /// The parser's reason.
        #[source]
        source: serde_json::Error,
    },
}

/// Sends one request and returns the reply object (whatever its `"ok"`).
pub fn request(path: &Path, request: Request, timeout: Duration) -> Result<Value, ClientError> {
    let stream = UnixStream::connect(path).map_err(|source| ClientError::Connect {
        path: path.to_owned(),
        hint: match source.kind() {
            io::ErrorKind::NotFound => {
                "no daemon: is `truthcart acquire` running, with this --runtime-dir?"
            }
            io::ErrorKind::ConnectionRefused => {
                "a socket left by a daemon that is no longer running"
            }
            io::ErrorKind::PermissionDenied => {
                "the socket is mode 0660: run as the daemon's user or a member of its group"
            }
            _ => "see the reason",
        },
        source,
    })?;
    let io_err = |what| {
        move |source| ClientError::Io {
            path: path.to_owned(),
            what,
            source,
        }
    };
    stream
        .set_read_timeout(Some(timeout))
        .map_err(io_err("setting the timeout"))?;
    let mut line = serde_json::to_string(&request).unwrap_or_default();
    line.push('\n');
    (&stream)
        .write_all(line.as_bytes())
        .map_err(io_err("sending the request"))?;
    let mut reply = String::new();
    let n = BufReader::new(&stream)
        .read_line(&mut reply)
        .map_err(io_err("reading the reply"))?;
    if n == 0 {
        return Err(ClientError::Io {
            path: path.to_owned(),
            what: "reading the reply",
            source: io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the daemon closed the connection",
            ),
        });
    }
    serde_json::from_str(reply.trim_end()).map_err(|source| ClientError::BadReply {
        path: path.to_owned(),
        line: reply.trim_end().to_owned(),
        source,
    })
}
