//! Zero-copy publishing end to end: a real `truthcart acquire` on loopback, fed by a test UDP
//! sender and the simulator camera, and real `truthcart ipc listen` subscriber processes.
//! Each test has its own service prefix (so tests run in parallel), port and directories.
//! Nothing here asserts timing: every wait is a poll with a generous deadline.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::RwLock;
use std::time::{Duration, Instant};

use hal::pcap::PcapFile;
use serde_json::Value;
use tempfile::TempDir;
use truthcart_tests::daemon::{free_port, send_all, synth_packets, Daemon, DEADLINE};
use truthcart_tests::{run_ok, truthcart_bin};

/// Every iceoryx2 node that starts or ends cleans up all dead nodes on the machine (its
/// default): a test that counts what the daemon cleaned after a kill -9 runs that step
/// alone (write), the others hold this for their whole run (read).
static ISOLATION: RwLock<()> = RwLock::new(());

/// A service prefix no other test (or test run) uses.
fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("tc-test-{}-{nanos}/{test}", std::process::id())
}

/// One daemon's world: its directory (config, runtime dir, runs), port and service prefix.
struct Cart {
    dir: TempDir,
    port: u16,
}

impl Cart {
    /// A config on a fresh port and a fresh service prefix, small shared-memory limits (the
    /// frame size stays the mode's: the config requires it), the simulator camera, and
    /// `ipc_extra` keys appended to `[ipc]`.
    fn new(test: &str, ipc_extra: &str) -> Cart {
        Cart::with_prefix(&unique_prefix(test), ipc_extra)
    }

    /// Like [`Cart::new`], on the given service prefix.
    fn with_prefix(prefix: &str, ipc_extra: &str) -> Cart {
        let dir = tempfile::tempdir().expect("tempdir");
        let port = free_port();
        let config = format!(
            "[lidar]\nbind_address = \"127.0.0.1\"\nport = {port}\n\
             receive_buffer_bytes = 16777216\n\
             [recording]\ndirectory = \"runs\"\nmin_free_bytes = 1048576\n\
             [camera]\nbackend = \"simulator\"\nsim_width = 64\nsim_height = 48\n\
             [ipc]\nservice_prefix = \"{prefix}\"\nmax_subscribers = 2\n\
             camera_buffer_frames = 4\n{ipc_extra}"
        );
        std::fs::write(dir.path().join("cart.toml"), config).expect("config");
        Cart { dir, port }
    }

    fn config(&self) -> PathBuf {
        self.dir.path().join("cart.toml")
    }

    fn runtime_dir(&self) -> PathBuf {
        self.dir.path().join("rt")
    }

    /// Starts `truthcart acquire` and waits until it answers `status` with publishing on.
    fn spawn(&self) -> Daemon {
        let daemon = self.spawn_any();
        let status = daemon.wait_for("status", |_| true);
        assert_eq!(status["ipc"]["state"], "ok", "{status}");
        daemon
    }

    /// Starts `truthcart acquire` and waits until it answers `status`.
    fn spawn_any(&self) -> Daemon {
        let starts = std::fs::read_dir(self.dir.path()).map_or(0, |d| d.count());
        let log_path = self.dir.path().join(format!("daemon-{starts}.log"));
        let log = std::fs::File::create(&log_path).expect("log file");
        let child = Command::new(truthcart_bin())
            .arg("acquire")
            .arg("--config")
            .arg(self.config())
            .arg("--runtime-dir")
            .arg(self.runtime_dir())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start truthcart acquire");
        let mut daemon = Daemon {
            child,
            socket: self.runtime_dir().join("control.sock"),
            runtime_dir: self.runtime_dir(),
            log: Some(log_path),
        };
        let deadline = Instant::now() + DEADLINE;
        loop {
            if let Some(status) = daemon.child.try_wait().expect("try_wait") {
                panic!("the daemon exited at start with {status}");
            }
            if daemon.raw(r#"{"cmd":"status"}"#).is_some() {
                return daemon;
            }
            assert!(
                Instant::now() < deadline,
                "the daemon never answered status"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Starts `truthcart ipc listen --json` on this cart's services.
    fn listen(&self, extra: &[&str]) -> Listener {
        let child = Command::new(truthcart_bin())
            .args(["ipc", "listen", "--json", "--config"])
            .arg(self.config())
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start truthcart ipc listen");
        Listener { child }
    }

    /// The one run directory under runs/.
    fn only_run(&self) -> PathBuf {
        let runs: Vec<PathBuf> = std::fs::read_dir(self.dir.path().join("runs"))
            .expect("runs/")
            .map(|e| e.expect("entry").path())
            .collect();
        assert_eq!(runs.len(), 1, "{runs:?}");
        runs[0].clone()
    }
}

/// A running `truthcart ipc listen`, killed on drop.
struct Listener {
    child: Child,
}

impl Listener {
    /// SIGTERM, then the JSON summary it prints on the way out.
    fn stop(mut self) -> Value {
        run_ok(
            Command::new("kill")
                .arg("-TERM")
                .arg(self.child.id().to_string()),
        );
        self.summary()
    }

    /// Waits for it to exit by itself and reads its summary.
    fn summary(&mut self) -> Value {
        let deadline = Instant::now() + DEADLINE;
        let status = loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                break status;
            }
            assert!(Instant::now() < deadline, "ipc listen did not exit");
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut text = String::new();
        self.child
            .stdout
            .take()
            .expect("piped stdout")
            .read_to_string(&mut text)
            .expect("listener output");
        assert!(status.success(), "ipc listen failed ({status}): {text}");
        serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
    }
}

impl Listener {
    /// SIGKILL: it leaves its iceoryx2 resources behind.
    fn kill_9(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The datagrams `--lidar-out` wrote: (u32 LE length, bytes) each.
fn read_lidar_out(path: &Path) -> Vec<Vec<u8>> {
    let bytes = std::fs::read(path).expect("--lidar-out file");
    let mut out = Vec::new();
    let mut rest = &bytes[..];
    while !rest.is_empty() {
        let len = u32::from_le_bytes(rest[..4].try_into().expect("length")) as usize;
        out.push(rest[4..4 + len].to_vec());
        rest = &rest[4 + len..];
    }
    out
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

#[test]
fn every_datagram_and_frame_reaches_a_subscriber_in_order_byte_for_byte() {
    let _shared = ISOLATION.read().unwrap_or_else(|p| p.into_inner());
    let cart = Cart::new("all", "lidar_buffer_packets = 1024\n");
    let daemon = cart.spawn();
    let out = cart.dir.path().join("lidar.bin");
    let listener = cart.listen(&["--lidar-out", out.to_str().expect("utf-8 path")]);
    let status = daemon.wait_for("the subscriber", |s| {
        s["ipc"]["lidar_subscribers"] == 1 && s["ipc"]["camera_subscribers"] == 1
    });
    let frames_before = u(&status["ipc"]["camera_frames_published"]);

    let mut plan = synth_packets(cart.dir.path(), 1).1;
    // Malformed datagrams are published too, flagged, in their place.
    plan.insert(10, vec![0xab; 100]);
    plan.insert(200, vec![0xcd; 1300]);
    let n = plan.len() as u64;
    send_all(cart.port, &plan);
    daemon.wait_for("every packet published and 10 more frames", |s| {
        u(&s["ipc"]["lidar_packets_published"]) == n
            && u(&s["ipc"]["camera_frames_published"]) >= frames_before + 10
    });
    let report = listener.stop();
    let status = daemon.wait_for("status", |_| true);

    let lidar = &report["lidar"];
    assert_eq!(lidar["packets"], n, "{report}");
    assert_eq!(lidar["dropped_packets"], 0, "{report}");
    assert_eq!(lidar["dropped_samples"], 0, "{report}");
    assert_eq!(lidar["packets_before_first"], 0, "{report}");
    assert_eq!(lidar["sequence_breaks"], 0, "{report}");
    assert_eq!(lidar["out_of_order"], 0, "{report}");
    assert_eq!(lidar["malformed_samples"], 0, "{report}");
    assert_eq!(lidar["batches"], status["ipc"]["lidar_batches_published"]);
    assert_eq!(read_lidar_out(&out), plan, "the bytes that arrived");
    assert_eq!(lidar["latency"]["count"], n);

    let camera = &report["camera"];
    assert!(u(&camera["frames"]) >= 10, "{report}");
    assert_eq!(camera["dropped_frames"], 0, "{report}");
    assert_eq!(camera["out_of_order"], 0, "{report}");
    assert_eq!(camera["publisher_restarts"], 0, "{report}");
    assert_eq!(status["ipc"]["publish_failures"], 0, "{status}");
}

#[test]
fn a_slow_subscriber_loses_samples_counted_exactly_while_the_recording_keeps_all() {
    // One datagram per batch, and room for only 16 unread ones.
    let _shared = ISOLATION.read().unwrap_or_else(|p| p.into_inner());
    let cart = Cart::new(
        "slow",
        "lidar_buffer_packets = 16\nlidar_batch_packets = 1\n",
    );
    let daemon = cart.spawn();
    let listener = cart.listen(&["--slow-ms", "20"]);
    daemon.wait_for("the subscriber", |s| s["ipc"]["lidar_subscribers"] == 1);
    assert!(daemon.ctl("start").0);

    let plan = synth_packets(cart.dir.path(), 1).1;
    let n = plan.len() as u64;
    send_all(cart.port, &plan);
    daemon.wait_for("every packet published", |s| {
        u(&s["ipc"]["lidar_packets_published"]) == n && s["lidar"]["packets"] == n
    });
    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");
    let report = listener.stop();
    let lidar = &report["lidar"];
    let received = u(&lidar["packets"]);
    // Subscribed before the first datagram: what was sent before its first read was lost
    // to it as well.
    let dropped = u(&lidar["dropped_packets"]) + u(&lidar["packets_before_first"]);
    assert!(dropped > 0, "a 20 ms/sample subscriber kept up? {report}");
    assert_eq!(received + dropped, n, "{report}");
    assert_eq!(
        u(&lidar["dropped_samples"]) + u(&lidar["packets_before_first"]),
        dropped,
        "one datagram per batch"
    );
    assert_eq!(lidar["out_of_order"], 0, "{report}");

    // Acquisition lost nothing.
    let pcap = PcapFile::open(cart.only_run().join("lidar.pcap")).expect("lidar.pcap");
    let recorded: Vec<Vec<u8>> = pcap
        .datagrams(None)
        .expect("reader")
        .map(|d| d.payload.to_vec())
        .collect();
    assert_eq!(recorded, plan);
    let status = daemon.wait_for("status", |_| true);
    assert_eq!(status["lidar"]["ring_drops"], 0);
    assert_eq!(status["lidar"]["kernel_drops"], 0);
    assert_eq!(status["ipc"]["publish_failures"], 0, "{status}");
}

#[test]
fn after_kill_9_the_stale_resources_are_cleaned_and_a_new_subscriber_works() {
    let cart = Cart::new("kill", "lidar_buffer_packets = 1024\n");
    let plan = synth_packets(cart.dir.path(), 1).1;
    {
        let _shared = ISOLATION.read().unwrap_or_else(|p| p.into_inner());
        let mut daemon = cart.spawn();
        let mut listener = cart.listen(&[]);
        daemon.wait_for("the subscriber", |s| s["ipc"]["lidar_subscribers"] == 1);
        send_all(cart.port, &plan[..100]);
        daemon.wait_for("published", |s| s["ipc"]["lidar_packets_published"] == 100);
        assert!(!daemon.kill_9().success());
        // The subscriber notices its publisher died, and reports what it got.
        let report = listener.summary();
        assert_eq!(report["ended"], "publisher_gone", "{report}");
        assert_eq!(report["lidar"]["packets"], 100, "{report}");
    }

    // Daemon and subscriber both killed (a power cut): the next daemon cleans up after both.
    let alone = ISOLATION.write().unwrap_or_else(|p| p.into_inner());
    let mut daemon = cart.spawn();
    let listener = cart.listen(&[]);
    daemon.wait_for("the subscriber", |s| s["ipc"]["lidar_subscribers"] == 1);
    assert!(!daemon.kill_9().success());
    listener.kill_9();
    drop(daemon);
    let daemon = cart.spawn();
    drop(alone);
    let status = daemon.wait_for("status", |_| true);
    let stale = &status["ipc"]["stale"];
    assert!(
        u(&stale["cleaned"]) >= 2,
        "the daemon's and the subscriber's: {status}"
    );
    assert_eq!(stale["failed"], 0, "{status}");
    let log = daemon
        .log
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .unwrap_or_default();
    assert!(
        log.contains("removed the stale resources of dead node"),
        "{log}"
    );

    // The killed subscriber's place is free again, and a new one gets everything.
    let listener = cart.listen(&[]);
    daemon.wait_for("the new subscriber alone", |s| {
        s["ipc"]["lidar_subscribers"] == 1
    });
    send_all(cart.port, &plan);
    let n = plan.len() as u64;
    daemon.wait_for("published", |s| s["ipc"]["lidar_packets_published"] == n);
    let report = listener.stop();
    assert_eq!(report["lidar"]["packets"], n, "{report}");
    assert_eq!(report["lidar"]["dropped_packets"], 0, "{report}");
}

#[test]
fn a_second_daemon_on_the_same_prefix_records_without_publishing() {
    let _shared = ISOLATION.read().unwrap_or_else(|p| p.into_inner());
    let prefix = unique_prefix("twice");
    let first = Cart::with_prefix(&prefix, "lidar_buffer_packets = 1024\n");
    let second = Cart::with_prefix(&prefix, "lidar_buffer_packets = 1024\n");
    let _publishing = first.spawn();
    let daemon = second.spawn_any();
    let status = daemon.wait_for("status", |_| true);
    assert_eq!(status["ipc"]["state"], "off", "{status}");
    let error = status["ipc"]["error"].as_str().unwrap_or("");
    assert!(
        error.contains(&prefix),
        "the error names the service: {error}"
    );

    // It records all the same.
    assert!(daemon.ctl("start").0);
    let plan = synth_packets(second.dir.path(), 1).1;
    let n = plan.len() as u64;
    send_all(second.port, &plan);
    daemon.wait_for("every packet", |s| s["lidar"]["packets"] == n);
    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");
    assert_eq!(reply["lidar_packets"], n);
}
