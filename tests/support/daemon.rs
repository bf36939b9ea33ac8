//! A running `truthcart acquire` for the process tests: its control socket (straight JSON
//! and through the `truthcart start|stop|status` CLI), signals, and a test UDP sender.

use std::io::{BufRead, BufReader, Write};
use std::net::UdpSocket;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use hal::pcap::PcapFile;
use serde_json::Value;

use crate::{run, run_ok, truthcart_bin};

/// Generous: a loaded 2-core CI machine builds and runs other tests alongside.
pub const DEADLINE: Duration = Duration::from_secs(30);

/// A UDP port nobody uses right now (bound and released: the daemon binds it next).
pub fn free_port() -> u16 {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind an ephemeral port");
    s.local_addr().expect("local address").port()
}

/// A daemon process, killed on drop if it still runs.
pub struct Daemon {
    /// The `truthcart acquire` process (its pid is what the signal tests send to).
    pub child: Child,
    /// Its control socket.
    pub socket: PathBuf,
    /// The directory `--runtime-dir` named.
    pub runtime_dir: PathBuf,
    /// Where its stderr (the log) goes, when a file.
    pub log: Option<PathBuf>,
}

impl Daemon {
    /// One request straight over the socket; `None` if nobody answers.
    pub fn raw(&self, line: &str) -> Option<Value> {
        let stream = UnixStream::connect(&self.socket).ok()?;
        stream.set_read_timeout(Some(DEADLINE)).ok()?;
        (&stream).write_all(format!("{line}\n").as_bytes()).ok()?;
        let mut reply = String::new();
        BufReader::new(&stream).read_line(&mut reply).ok()?;
        serde_json::from_str(&reply).ok()
    }

    /// `truthcart CMD --json --runtime-dir DIR`: (exit success, reply).
    pub fn ctl(&self, cmd: &str) -> (bool, Value) {
        let out = run(Command::new(truthcart_bin())
            .arg(cmd)
            .arg("--json")
            .arg("--runtime-dir")
            .arg(&self.runtime_dir));
        let text = String::from_utf8_lossy(&out.stdout);
        let reply = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
            panic!(
                "truthcart {cmd}: not JSON ({e}): {text}\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
        (out.status.success(), reply)
    }

    /// `truthcart status`, asserted to succeed: the STATUS object.
    pub fn status(&self) -> Value {
        let (ok, reply) = self.ctl("status");
        assert!(ok, "{reply}");
        reply["status"].clone()
    }

    /// Polls status until `done` holds; returns that status.
    pub fn wait_for(&self, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + DEADLINE;
        loop {
            if let Some(reply) = self.raw(r#"{"cmd":"status"}"#) {
                if done(&reply["status"]) {
                    return reply["status"].clone();
                }
                assert!(
                    Instant::now() < deadline,
                    "timed out waiting for {what}: {}",
                    reply["status"]
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// `kill -NAME PID`.
    pub fn signal(&self, name: &str) {
        run_ok(
            Command::new("kill")
                .arg(format!("-{name}"))
                .arg(self.child.id().to_string()),
        );
    }

    /// Waits for the process to exit on its own.
    pub fn wait_exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + DEADLINE;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status;
            }
            assert!(Instant::now() < deadline, "the daemon did not exit");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGKILL, and its exit status.
    pub fn kill_9(&mut self) -> ExitStatus {
        let _ = self.child.kill();
        self.child.wait().expect("wait for the killed daemon")
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Valid HDL-64E S2 data packets from `truthcart lidar synth`, and the capture's path.
pub fn synth_packets(dir: &Path, revolutions: u32) -> (PathBuf, Vec<Vec<u8>>) {
    let path = dir.join("synth.pcap");
    run_ok(
        Command::new(truthcart_bin())
            .args([
                "lidar",
                "synth",
                "--revolutions",
                &revolutions.to_string(),
                "--out",
            ])
            .arg(&path),
    );
    let pcap = PcapFile::open(&path).expect("synth pcap");
    let packets = pcap
        .datagrams(None)
        .expect("reader")
        .map(|d| d.payload.to_vec())
        .collect();
    (path, packets)
}

/// Sends `datagrams` to the daemon, a short pause every 64 so loopback never overflows;
/// returns the sender's port.
pub fn send_all(port: u16, datagrams: &[Vec<u8>]) -> u16 {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("sender");
    for (i, d) in datagrams.iter().enumerate() {
        socket.send_to(d, ("127.0.0.1", port)).expect("send");
        if i % 64 == 63 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    socket.local_addr().expect("sender address").port()
}
