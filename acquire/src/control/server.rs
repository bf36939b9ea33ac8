//! The daemon side of the control socket: accept, check the peer, read requests, hand them
//! to the daemon's loop, write its replies.
//!
//! Requests are not served on the connection threads: each is sent, with a reply channel,
//! to the daemon's supervisor loop, which owns all recording state. A connection thread only
//! parses and waits.

use std::fs;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::Sender;
use serde_json::{json, Value};

use super::peer::{Access, Peer};
use contract::control::Request;

/// Mode of the socket file: the daemon's user and its group (the operators).
pub const SOCKET_MODE: u32 = 0o660;
/// Longest line a client may send, bytes.
const MAX_REQUEST_BYTES: u64 = 64 * 1024;
/// How long a connection may sit without sending a request.
const IDLE_TIMEOUT: Duration = Duration::from_secs(60);
/// How long a connection waits for the daemon's reply.
const REPLY_TIMEOUT: Duration = Duration::from_secs(60);

/// One request handed to the daemon, with where its reply goes.
#[derive(Debug)]
pub struct Envelope {
    /// The request.
    pub request: Request,
    /// The reply object.
    pub reply: Sender<Value>,
}

/// Why the control socket could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Another daemon answers on the socket.
    #[error("{0}: another truthcart acquire is already serving this socket")]
    InUse(PathBuf),
    /// Something other than a socket is at the path.
    #[error("{0} exists and is not a socket: refusing to replace it")]
    NotASocket(PathBuf),
    /// A system call failed.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The socket path.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
}

/// The listening control socket and its accept thread. Dropping it stops the thread and
/// removes the socket file.
#[derive(Debug)]
pub struct ControlServer {
    path: PathBuf,
    shutdown: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl ControlServer {
    /// Binds `path` (mode 0660), replacing a stale socket left by a dead daemon, and starts
    /// accepting; requests go to `requests`.
    pub fn bind(path: &Path, requests: Sender<Envelope>) -> Result<ControlServer, ControlError> {
        let io_err = |what| {
            move |source| ControlError::Io {
                path: path.to_owned(),
                what,
                source,
            }
        };
        if let Some(dir) = path.parent() {
            fs::create_dir_all(dir).map_err(io_err("creating the runtime directory"))?;
        }
        match fs::symlink_metadata(path) {
            Ok(meta) if !meta.file_type().is_socket() => {
                return Err(ControlError::NotASocket(path.to_owned()))
            }
            Ok(_) => {
                if UnixStream::connect(path).is_ok() {
                    return Err(ControlError::InUse(path.to_owned()));
                }
                log::info!("{}: removing a stale control socket", path.display());
                fs::remove_file(path).map_err(io_err("removing the stale socket"))?;
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err("looking at the socket path")(e)),
        }
        let listener = UnixListener::bind(path).map_err(io_err("binding"))?;
        // chmod after bind: the file briefly has the umask's mode, but nobody can have
        // connected to a path nobody knows is ready (READY=1 comes later).
        fs::set_permissions(path, fs::Permissions::from_mode(SOCKET_MODE))
            .map_err(io_err("setting the socket's mode"))?;
        listener
            .set_nonblocking(true)
            .map_err(io_err("setting the listener non-blocking"))?;
        let shutdown = Arc::new(AtomicBool::new(false));
        let stop = shutdown.clone();
        let access = Access::of_this_process();
        let handle = std::thread::Builder::new()
            .name("control".to_owned())
            .spawn(move || accept_loop(listener, requests, stop, access))
            .map_err(io_err("starting the control thread"))?;
        Ok(ControlServer {
            path: path.to_owned(),
            shutdown,
            handle: Some(handle),
        })
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        let _ = fs::remove_file(&self.path);
    }
}

fn accept_loop(
    listener: UnixListener,
    requests: Sender<Envelope>,
    shutdown: Arc<AtomicBool>,
    access: Access,
) {
    while !shutdown.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                let requests = requests.clone();
                let spawned = std::thread::Builder::new()
                    .name("control-conn".to_owned())
                    .spawn(move || serve(stream, requests, access));
                if let Err(e) = spawned {
                    log::error!("control: cannot start a connection thread: {e}");
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => {
                log::warn!("control: accept: {e}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

fn write_reply(stream: &mut UnixStream, reply: &Value) -> io::Result<()> {
    let mut line = reply.to_string();
    line.push('\n');
    stream.write_all(line.as_bytes())
}

/// An error reply.
pub fn error_reply(message: impl std::fmt::Display) -> Value {
    json!({"ok": false, "error": message.to_string()})
}

fn serve(mut stream: UnixStream, requests: Sender<Envelope>, access: Access) {
    // Accepted sockets inherit nothing from the non-blocking listener on Linux, but say so.
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_read_timeout(Some(IDLE_TIMEOUT));
    match Peer::of(&stream) {
        Ok(peer) if access.allows(&peer) => {}
        Ok(peer) => {
            let refusal = access.refusal(&peer);
            log::warn!("control: refused pid {}: {refusal}", peer.pid);
            let _ = write_reply(&mut stream, &error_reply(refusal));
            return;
        }
        Err(e) => {
            log::warn!("control: cannot read the client's credentials ({e}): refused");
            let _ = write_reply(&mut stream, &error_reply("cannot verify your credentials"));
            return;
        }
    }
    let reader = match stream.try_clone() {
        Ok(s) => s,
        Err(e) => {
            log::warn!("control: {e}");
            return;
        }
    };
    let mut lines = BufReader::new(reader);
    loop {
        let mut line = String::new();
        let read = (&mut lines).take(MAX_REQUEST_BYTES).read_line(&mut line);
        match read {
            Ok(0) => return,
            Ok(_) => {}
            Err(_) => return,
        }
        if !line.ends_with('\n') && line.len() as u64 >= MAX_REQUEST_BYTES {
            let _ = write_reply(&mut stream, &error_reply("request line too long"));
            return;
        }
        let text = line.trim();
        if text.is_empty() {
            continue;
        }
        let reply = match serde_json::from_str::<Request>(text) {
            Ok(request) => {
                let (tx, rx) = crossbeam_channel::bounded(1);
                if requests.send(Envelope { request, reply: tx }).is_err() {
                    error_reply("the daemon is shutting down")
                } else {
                    rx.recv_timeout(REPLY_TIMEOUT)
                        .unwrap_or_else(|_| error_reply("the daemon did not answer in time"))
                }
            }
            Err(e) => error_reply(format!(
                "bad request {text:?}: {e} (expected {{\"cmd\":\"start\"|\"stop\"|\"status\"}})"
            )),
        };
        if write_reply(&mut stream, &reply).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_and_a_bad_one_gets_an_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("control.sock");
        let (tx, rx) = crossbeam_channel::unbounded::<Envelope>();
        let server = ControlServer::bind(&path, tx).expect("bind");
        let mode = fs::metadata(&path).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, SOCKET_MODE);
        // A second server on the same path is refused while the first answers.
        let (tx2, _rx2) = crossbeam_channel::unbounded::<Envelope>();
        assert!(matches!(
            ControlServer::bind(&path, tx2),
            Err(ControlError::InUse(_))
        ));
        let answer = std::thread::spawn(move || {
            let e = rx.recv_timeout(Duration::from_secs(10)).expect("request");
            assert_eq!(e.request, Request::Status);
            e.reply
                .send(json!({"ok": true, "status": 1}))
                .expect("reply");
        });
        let reply =
            contract::control::client::request(&path, Request::Status, Duration::from_secs(10))
                .expect("reply");
        assert_eq!(reply["status"], 1);
        answer.join().expect("answer");

        let mut s = UnixStream::connect(&path).expect("connect");
        s.write_all(b"{\"cmd\":\"explode\"}\n").expect("send");
        let mut line = String::new();
        BufReader::new(&s).read_line(&mut line).expect("reply");
        let v: Value = serde_json::from_str(&line).expect("json");
        assert_eq!(v["ok"], false);
        assert!(
            v["error"].as_str().unwrap_or("").contains("bad request"),
            "{v}"
        );
        drop(server);
        assert!(!path.exists());
    }

    #[test]
    fn something_else_at_the_path_is_not_replaced() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("control.sock");
        fs::write(&path, b"not a socket").expect("write");
        let (tx, _rx) = crossbeam_channel::unbounded::<Envelope>();
        assert!(matches!(
            ControlServer::bind(&path, tx),
            Err(ControlError::NotASocket(_))
        ));
        // A stale socket (nobody listening) is replaced.
        fs::remove_file(&path).expect("rm");
        drop(UnixListener::bind(&path).expect("stale"));
        let (tx, _rx) = crossbeam_channel::unbounded::<Envelope>();
        assert!(ControlServer::bind(&path, tx).is_ok());
    }
}
