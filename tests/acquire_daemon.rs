//! The acquisition daemon end to end: real `truthcart acquire` processes on loopback, each
//! test with its own runtime directory, recording directory and UDP port, driven through the
//! control CLI (`truthcart start|stop|status --json`) and fed by a test sender or `truthcart
//! sim stream`. Nothing here asserts timing: every wait is a poll with a generous deadline.

use std::io::Write;
use std::net::UdpSocket;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hal::pcap::PcapFile;
use hal::record::frame_store::FrameStore;
use serde_json::Value;
use tempfile::TempDir;
use truthcart_tests::daemon::{free_port, send_all, synth_packets, Daemon, DEADLINE};
use truthcart_tests::{run, run_ok, truthcart_bin};

struct Cart {
    dir: TempDir,
    port: u16,
}

impl Cart {
    /// A config on a fresh port, with `extra` TOML appended after the `[lidar]` and
    /// `[recording]` tables (so `extra` adds other tables, e.g. `[camera]`).
    fn new(extra: &str) -> Cart {
        let dir = tempfile::tempdir().expect("tempdir");
        let port = free_port();
        let config = format!(
            "[lidar]\nbind_address = \"127.0.0.1\"\nport = {port}\n\
             receive_buffer_bytes = 16777216\n\
             [recording]\ndirectory = \"runs\"\nmin_free_bytes = 1048576\n{extra}"
        );
        std::fs::write(dir.path().join("cart.toml"), config).expect("config");
        Cart { dir, port }
    }

    fn runtime_dir(&self) -> PathBuf {
        self.dir.path().join("rt")
    }

    fn socket(&self) -> PathBuf {
        self.runtime_dir().join("control.sock")
    }

    fn runs(&self) -> PathBuf {
        self.dir.path().join("runs")
    }

    /// Starts `truthcart acquire` and waits until it answers `status`.
    fn spawn(&self) -> Daemon {
        // One log per start (a test may restart the daemon), kept in the tempdir.
        let starts = std::fs::read_dir(self.dir.path()).map_or(0, |d| d.count());
        let log = std::fs::File::create(self.dir.path().join(format!("daemon-{starts}.log")))
            .expect("log file");
        let child = Command::new(truthcart_bin())
            .arg("acquire")
            .arg("--config")
            .arg(self.dir.path().join("cart.toml"))
            .arg("--runtime-dir")
            .arg(self.runtime_dir())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start truthcart acquire");
        let mut daemon = Daemon {
            child,
            socket: self.socket(),
            runtime_dir: self.runtime_dir(),
            log: None,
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

    /// The one run directory under runs/.
    fn only_run(&self) -> PathBuf {
        let runs: Vec<PathBuf> = std::fs::read_dir(self.runs())
            .expect("runs/")
            .map(|e| e.expect("entry").path())
            .collect();
        assert_eq!(runs.len(), 1, "{runs:?}");
        runs[0].clone()
    }
}

/// The payloads and source ports of a recorded lidar.pcap; asserts it reads to its end.
fn recorded(run: &Path) -> Vec<(Vec<u8>, u16)> {
    let pcap = PcapFile::open(run.join("lidar.pcap")).expect("lidar.pcap");
    let mut reader = pcap.datagrams(None).expect("reader");
    let out = reader
        .by_ref()
        .map(|d| (d.payload.to_vec(), d.src.port()))
        .collect();
    assert!(reader.stats().read_to_end(), "{}", reader.stats());
    out
}

fn events(run: &Path) -> Vec<Value> {
    std::fs::read_to_string(run.join("events.jsonl"))
        .expect("events.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

#[test]
fn every_datagram_is_recorded_byte_for_byte_and_malformed_ones_counted() {
    let cart = Cart::new("");
    let daemon = cart.spawn();
    // No camera on this machine: the daemon runs with the LIDAR only, camera dead.
    let status = daemon.status();
    assert_eq!(status["version"], 1);
    assert_eq!(status["camera"]["backend"], "dc1394");
    assert_eq!(status["camera"]["state"], "dead", "{status}");
    let error = status["camera"]["error"].as_str().unwrap_or("");
    assert!(error.contains("camera.backend = \"dc1394\""), "{error}");
    assert_eq!(status["recording"]["state"], "idle");

    let (ok, reply) = daemon.ctl("start");
    assert!(ok, "{reply}");
    let run_dir = PathBuf::from(reply["run_dir"].as_str().expect("run_dir"));
    assert!(run_dir.join(".recording").exists());

    let (_, valid) = synth_packets(cart.dir.path(), 1);
    let mut plan: Vec<Vec<u8>> = Vec::new();
    for (i, p) in valid.iter().enumerate() {
        plan.push(p.clone());
        if i % 60 == 7 {
            plan.push(vec![0xab; 100 + i % 7]); // truncated
        }
        if i % 100 == 50 {
            plan.push(vec![0xcd; 1300]); // oversized
        }
    }
    let short = plan.iter().filter(|p| p.len() < 1206).count() as u64;
    let long = plan.iter().filter(|p| p.len() > 1206).count() as u64;
    let n = plan.len() as u64;
    let sender_port = send_all(cart.port, &plan);
    daemon.wait_for("every packet", |s| s["lidar"]["packets"] == n);

    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");
    assert_eq!(reply["lidar_packets"], n);
    let status = daemon.status();
    let lidar = &status["lidar"];
    assert_eq!(lidar["datagrams"], n);
    assert_eq!(lidar["malformed_total"], short + long, "{lidar}");
    assert_eq!(lidar["malformed"]["truncated"], short);
    assert_eq!(lidar["malformed"]["oversized"], long);
    assert_eq!(lidar["kernel_drops"], 0);
    assert_eq!(lidar["ring_drops"], 0);
    assert_eq!(status["recording"]["state"], "idle");
    assert_eq!(status["recording"]["lidar_packets"], n);
    assert_eq!(status["recording"]["run_dir"], reply["run_dir"]);
    assert!(status["recording"]["disk_free_bytes"].as_u64().unwrap_or(0) > 0);

    let got = recorded(&run_dir);
    assert_eq!(got.len(), plan.len());
    for (i, ((payload, port), sent)) in got.iter().zip(&plan).enumerate() {
        assert_eq!(payload, sent, "datagram {i}");
        assert_eq!(*port, sender_port);
    }
    assert!(!run_dir.join(".recording").exists());
    assert!(
        !run_dir.join("camera").exists(),
        "no camera, no frame store"
    );
    let snapshot = std::fs::read_to_string(run_dir.join("run.toml")).expect("run.toml");
    config::Config::from_toml_str(&snapshot, "run.toml").expect("run.toml loads");
    let ev = events(&run_dir);
    assert_eq!(ev.first().map(|e| e["event"].clone()), Some("start".into()));
    assert_eq!(ev.last().map(|e| e["event"].clone()), Some("stop".into()));
    assert_eq!(
        ev.last().map(|e| e["lidar_packets"].clone()),
        Some(n.into())
    );
}

#[test]
fn a_sim_stream_is_recorded_in_order() {
    let cart = Cart::new("");
    let daemon = cart.spawn();
    let (pcap, sent) = synth_packets(cart.dir.path(), 2);
    assert!(daemon.ctl("start").0);
    run_ok(
        Command::new(truthcart_bin())
            .args(["sim", "stream"])
            .arg(&pcap)
            .args(["--to", &format!("127.0.0.1:{}", cart.port), "--speed", "1"]),
    );
    let n = sent.len() as u64;
    daemon.wait_for("the stream", |s| s["lidar"]["packets"] == n);
    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");
    let got: Vec<Vec<u8>> = recorded(&cart.only_run())
        .into_iter()
        .map(|(p, _)| p)
        .collect();
    assert_eq!(got.len(), sent.len());
    assert!(got == sent, "recorded packets differ from those streamed");
    assert_eq!(daemon.status()["lidar"]["malformed_total"], 0);

    // run.toml says what the run was recorded with, the unit's own report included (read
    // back from the recording's status bytes at stop).
    let path = cart.only_run().join("run.toml");
    let snapshot = config::Config::load(&path).expect("run.toml loads as a config");
    let record = snapshot.run.expect("[run] in run.toml");
    assert_eq!(record.truthcart_version, env!("CARGO_PKG_VERSION"));
    assert!(!record.host.is_empty());
    assert!(record.started_utc.ends_with('Z'), "{}", record.started_utc);
    assert_eq!(record.lidar.calibration_source, "bundled");
    assert_eq!(
        record.lidar.firmware_version,
        Some(0x38),
        "{:?}",
        record.lidar
    );
    assert_eq!(record.lidar.temperature_c, Some(40));
    assert_eq!(record.camera.backend, "none", "the camera was dead");
}

#[test]
fn the_simulated_camera_records_consecutive_sequence_ids() {
    let cart = Cart::new("[camera]\nbackend = \"simulator\"\nsim_width = 64\nsim_height = 48\n");
    let daemon = cart.spawn();
    daemon.wait_for("camera frames", |s| {
        s["camera"]["state"] == "ok" && s["camera"]["frames"].as_u64().unwrap_or(0) > 0
    });
    assert!(daemon.ctl("start").0);
    daemon.wait_for("recorded frames", |s| {
        s["recording"]["camera_frames"].as_u64().unwrap_or(0) >= 12
    });
    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");
    let run_dir = cart.only_run();
    let record = config::Config::load(run_dir.join("run.toml"))
        .expect("run.toml")
        .run
        .expect("[run]");
    assert_eq!(record.camera.backend, "simulator");
    assert!(
        record.camera.identity.contains("64x48"),
        "{:?}",
        record.camera
    );
    let store = FrameStore::open(&run_dir.join("camera")).expect("frame store");
    assert_eq!(Some(store.len() as u64), reply["camera_frames"].as_u64());
    assert!(store.len() >= 12);
    store.verify().expect("every record's CRC");
    let sequences: Vec<u32> = (0..store.len())
        .map(|i| store.meta(i).and_then(|m| m.sequence).expect("sequence id"))
        .collect();
    for w in sequences.windows(2) {
        assert_eq!(w[1], w[0] + 1, "{sequences:?}");
    }
    let status = daemon.status();
    assert_eq!(status["camera"]["gaps"], 0);
    assert_eq!(status["camera"]["backend"], "simulator");
}

#[test]
fn kill_9_mid_run_then_restart_recovers_the_run() {
    let cart = Cart::new("[camera]\nbackend = \"simulator\"\nsim_width = 64\nsim_height = 48\n");
    let mut daemon = cart.spawn();
    assert!(daemon.ctl("start").0);
    let (_, packets) = synth_packets(cart.dir.path(), 1);
    let packets = &packets[..300];
    send_all(cart.port, packets);
    daemon.wait_for("packets", |s| s["lidar"]["packets"] == 300);
    let run_dir = cart.only_run();
    // Wait for the once-a-second flush to hand everything to the kernel: that is what a
    // kill -9 keeps.
    let whole = 24 + 300 * (16 + 42 + 1206);
    let deadline = Instant::now() + DEADLINE;
    while std::fs::metadata(run_dir.join("lidar.pcap")).map_or(0, |m| m.len()) < whole {
        assert!(
            Instant::now() < deadline,
            "lidar.pcap never reached {whole} bytes"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    daemon.wait_for("camera frames on disk", |s| {
        s["recording"]["camera_frames"].as_u64().unwrap_or(0) >= 3
    });
    std::thread::sleep(Duration::from_millis(1500));
    daemon.signal("KILL");
    assert!(!daemon.wait_exit().success());
    assert!(run_dir.join(".recording").exists());
    // The crash tore a record in half.
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(run_dir.join("lidar.pcap"))
        .expect("pcap");
    f.write_all(&[0x11; 700]).expect("torn tail");
    drop(f);
    drop(daemon);

    // Restart: the crashed run is recovered before anything else.
    let daemon = cart.spawn();
    assert!(!run_dir.join(".recording").exists());
    let got = recorded(&run_dir);
    assert_eq!(got.len(), 300);
    for (i, (payload, _)) in got.iter().enumerate() {
        assert_eq!(payload, &packets[i], "datagram {i}");
    }
    let store = FrameStore::open(&run_dir.join("camera")).expect("frame store");
    assert!(!store.is_empty());
    store.verify().expect("recovered store verifies");
    let recovered: Vec<Value> = events(&run_dir)
        .into_iter()
        .filter(|e| e["event"] == "recovered")
        .collect();
    assert_eq!(recovered.len(), 1);
    assert_eq!(recovered[0]["lidar"]["records"], 300);
    assert_eq!(recovered[0]["lidar"]["bytes_cut"], 700);

    // The next run reports (and logs) what was recovered.
    let (ok, reply) = daemon.ctl("start");
    assert!(ok, "{reply}");
    assert_eq!(
        reply["recovered"].as_array().map(Vec::len),
        Some(1),
        "{reply}"
    );
    let new_run = PathBuf::from(reply["run_dir"].as_str().expect("run_dir"));
    assert!(daemon.ctl("stop").0);
    assert!(events(&new_run)
        .iter()
        .any(|e| e["event"] == "recovered_previous"));

    // `truthcart recover` on a whole run cuts nothing.
    let out = run_ok(
        Command::new(truthcart_bin())
            .arg("recover")
            .arg(&run_dir)
            .arg("--json"),
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(report["lidar"]["bytes_cut"], 0);
    assert_eq!(report["was_unclean"], false);
}

#[test]
fn sigterm_closes_the_run_and_exits_0() {
    let cart = Cart::new("");
    let mut daemon = cart.spawn();
    assert!(daemon.ctl("start").0);
    let (_, packets) = synth_packets(cart.dir.path(), 1);
    send_all(cart.port, &packets[..100]);
    daemon.wait_for("packets", |s| s["lidar"]["packets"] == 100);
    daemon.signal("TERM");
    let status = daemon.wait_exit();
    assert!(status.success(), "{status}");
    assert!(!cart.socket().exists(), "the socket is removed on exit");
    let run_dir = cart.only_run();
    assert!(!run_dir.join(".recording").exists());
    assert_eq!(recorded(&run_dir).len(), 100);
    let ev = events(&run_dir);
    let last = ev.last().expect("events");
    assert_eq!(last["event"], "stop");
    assert_eq!(last["reason"], "signal");
}

#[test]
fn the_control_socket_is_0660_and_refuses_what_it_should() {
    let cart = Cart::new("");
    let daemon = cart.spawn();
    let mode = std::fs::metadata(cart.socket())
        .expect("socket")
        .permissions()
        .mode()
        & 0o777;
    assert_eq!(mode, 0o660);

    // A second daemon on the same socket refuses to start.
    let out = run(Command::new(truthcart_bin())
        .arg("acquire")
        .arg("--config")
        .arg(cart.dir.path().join("cart.toml"))
        .arg("--runtime-dir")
        .arg(cart.runtime_dir()));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("already serving"), "{stderr}");

    // Requests it cannot honour get {"ok":false,"error":...} and exit 1.
    let bad = daemon.raw(r#"{"cmd":"explode"}"#).expect("reply");
    assert_eq!(bad["ok"], false);
    let (ok, reply) = daemon.ctl("stop");
    assert!(!ok);
    assert_eq!(reply["error"], "not recording");
    assert!(daemon.ctl("start").0);
    let (ok, reply) = daemon.ctl("start");
    assert!(!ok);
    assert!(reply["error"]
        .as_str()
        .unwrap_or("")
        .starts_with("already recording"));
    assert!(daemon.ctl("stop").0);
    drop(daemon);

    // Something that is not a socket at the socket's path is not replaced.
    let other = Cart::new("");
    std::fs::create_dir_all(other.runtime_dir()).expect("rt");
    std::fs::write(other.socket(), "not a socket").expect("file");
    let out = run(Command::new(truthcart_bin())
        .arg("acquire")
        .arg("--config")
        .arg(other.dir.path().join("cart.toml"))
        .arg("--runtime-dir")
        .arg(other.runtime_dir()));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not a socket"));

    // No daemon: the CLI says so.
    std::fs::remove_file(other.socket()).expect("rm");
    let out = run(Command::new(truthcart_bin())
        .arg("status")
        .arg("--runtime-dir")
        .arg(other.runtime_dir()));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no daemon"));
}

/// `truthcart status` as another user: uid `uid`, primary gid `gid`, supplementary `groups`
/// (set in the child before exec; this test process is root).
fn status_as(daemon: &Daemon, uid: u32, gid: u32, groups: &[u32]) -> std::process::Output {
    use std::os::unix::process::CommandExt;
    let groups: Vec<nix::unistd::Gid> = groups
        .iter()
        .map(|&g| nix::unistd::Gid::from_raw(g))
        .collect();
    let mut cmd = Command::new(truthcart_bin());
    cmd.arg("status")
        .arg("--json")
        .arg("--runtime-dir")
        .arg(&daemon.runtime_dir);
    // SAFETY: between fork and exec only async-signal-safe calls (setgroups, setgid, setuid);
    // the group list is built before the fork.
    unsafe {
        cmd.pre_exec(move || {
            nix::unistd::setgroups(&groups)?;
            nix::unistd::setgid(nix::unistd::Gid::from_raw(gid))?;
            nix::unistd::setuid(nix::unistd::Uid::from_raw(uid))?;
            Ok(())
        });
    }
    run(&mut cmd)
}

#[test]
fn operators_in_the_daemons_group_may_control_it_and_strangers_may_not() {
    if !nix::unistd::geteuid().is_root() {
        // Acting as other users needs root (CI runs as root); the access rule itself is
        // unit-tested in acquire::control::peer.
        eprintln!("not root: cannot act as other users; skipping the process-level check");
        return;
    }
    let cart = Cart::new("");
    let daemon = cart.spawn();
    // Other users must be able to reach the socket's directory.
    for dir in [cart.dir.path(), &cart.runtime_dir()] {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    let daemon_gid = nix::unistd::getegid().as_raw();
    let (stranger, its_group) = (54_321, 54_321);

    // A member of the daemon's group (a supplementary group, as `usermod -aG` makes it).
    let out = status_as(&daemon, stranger, its_group, &[its_group, daemon_gid]);
    assert!(
        out.status.success(),
        "group member refused: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reply: Value = serde_json::from_slice(&out.stdout).expect("status JSON");
    assert_eq!(reply["ok"], true);

    // A stranger: the socket's mode (0660) stops it at connect.
    let out = status_as(&daemon, stranger, its_group, &[its_group]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("ermission denied"), "{stderr}");

    // With the mode loosened by hand, the daemon's own credentials check still refuses it.
    std::fs::set_permissions(cart.socket(), std::fs::Permissions::from_mode(0o666))
        .expect("chmod socket");
    let out = status_as(&daemon, stranger, its_group, &[its_group]);
    assert!(!out.status.success());
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("may not control this daemon"), "{text}");
    // And the daemon is unharmed.
    assert_eq!(daemon.status()["lidar"]["state"], "ok");
}

#[test]
fn recording_refuses_to_start_below_min_free_bytes() {
    let cart = Cart::new("");
    // Rewrite the threshold far above any disk.
    let path = cart.dir.path().join("cart.toml");
    let text = std::fs::read_to_string(&path).expect("config").replace(
        "min_free_bytes = 1048576",
        "min_free_bytes = 1000000000000000",
    );
    std::fs::write(&path, text).expect("config");
    let daemon = cart.spawn();
    let (ok, reply) = daemon.ctl("start");
    assert!(!ok);
    let error = reply["error"].as_str().unwrap_or("");
    assert!(error.contains("recording.min_free_bytes"), "{error}");
    assert_eq!(daemon.status()["recording"]["state"], "idle");
}

/// A tmpfs mounted for one test (root only), unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).ok()?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .output()
            .ok()?;
        out.status.success().then(|| Tmpfs(at.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_stops_the_run_cleanly_and_receiving_goes_on() {
    // min_free_bytes = 0: the disk really fills (ENOSPC), rather than the run stopping at
    // the threshold first.
    let cart = Cart::new("");
    let path = cart.dir.path().join("cart.toml");
    let text = std::fs::read_to_string(&path)
        .expect("config")
        .replace("min_free_bytes = 1048576", "min_free_bytes = 0");
    std::fs::write(&path, text).expect("config");
    let Some(_disk) = Tmpfs::mount(&cart.runs(), "1m") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let daemon = cart.spawn();
    let (ok, reply) = daemon.ctl("start");
    assert!(ok, "{reply}");
    let run_dir = PathBuf::from(reply["run_dir"].as_str().expect("run_dir"));
    let (_, packets) = synth_packets(cart.dir.path(), 5);
    let first = &packets[..1500];
    send_all(cart.port, first);
    let status = daemon.wait_for("the run to fail", |s| s["recording"]["state"] == "failed");
    let error = status["recording"]["error"].as_str().unwrap_or("");
    assert!(error.contains("disk full"), "{error}");
    // Receiving goes on after the run stopped.
    send_all(cart.port, &packets[1500..1600]);
    daemon.wait_for("more packets", |s| s["lidar"]["packets"] == 1600);

    // What was written is a whole capture, a prefix of what was sent.
    assert!(!run_dir.join(".recording").exists());
    let got = recorded(&run_dir);
    assert!(!got.is_empty() && got.len() < 1500, "{} records", got.len());
    for (i, (payload, _)) in got.iter().enumerate() {
        assert_eq!(payload, &first[i], "datagram {i}");
    }
    let ev = events(&run_dir);
    let kinds: Vec<&str> = ev.iter().filter_map(|e| e["event"].as_str()).collect();
    assert!(kinds.contains(&"disk_full"), "{kinds:?}");
    assert_eq!(kinds.last(), Some(&"stop"), "{kinds:?}");
    drop(daemon);
}

#[test]
fn systemd_hears_ready_watchdog_and_stopping() {
    use std::os::unix::net::UnixDatagram;
    let cart = Cart::new("");
    let notify_path = cart.dir.path().join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).expect("notify socket");
    notify.set_read_timeout(Some(DEADLINE)).expect("timeout");
    let mut child = Command::new(truthcart_bin())
        .arg("acquire")
        .arg("--config")
        .arg(cart.dir.path().join("cart.toml"))
        .arg("--runtime-dir")
        .arg(cart.runtime_dir())
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", "1000000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start truthcart acquire");
    let next = || {
        let mut buf = [0u8; 256];
        let n = notify.recv(&mut buf).expect("a notification");
        String::from_utf8_lossy(&buf[..n]).into_owned()
    };
    assert_eq!(next(), "READY=1");
    // READY comes after the control socket is up.
    assert!(cart.socket().exists());
    assert_eq!(next(), "WATCHDOG=1");
    assert_eq!(next(), "WATCHDOG=1");
    run_ok(
        Command::new("kill")
            .arg("-TERM")
            .arg(child.id().to_string()),
    );
    loop {
        let message = next();
        if message == "STOPPING=1" {
            break;
        }
        assert_eq!(message, "WATCHDOG=1");
    }
    let status = child.wait().expect("wait");
    assert!(status.success(), "{status}");
}

#[test]
fn datagrams_from_other_sources_are_counted_and_not_recorded() {
    let cart = Cart::new("");
    let path = cart.dir.path().join("cart.toml");
    let text = std::fs::read_to_string(&path)
        .expect("config")
        .replace("[lidar]\n", "[lidar]\nsensor_address = \"127.0.0.1\"\n");
    std::fs::write(&path, text).expect("config");
    let daemon = cart.spawn();
    assert!(daemon.ctl("start").0);
    let (_, packets) = synth_packets(cart.dir.path(), 1);
    let sensor = UdpSocket::bind("127.0.0.1:0").expect("sensor");
    let stranger = UdpSocket::bind("127.0.0.2:0").expect("127.0.0.2 (loopback /8)");
    for (i, p) in packets[..120].iter().enumerate() {
        let from = if i % 4 == 3 { &stranger } else { &sensor };
        from.send_to(p, ("127.0.0.1", cart.port)).expect("send");
        if i % 32 == 31 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let status = daemon.wait_for("every datagram", |s| s["lidar"]["datagrams"] == 120);
    assert_eq!(status["lidar"]["foreign_source_drops"], 30);
    daemon.wait_for("the sensor's", |s| s["lidar"]["packets"] == 90);
    assert!(daemon.ctl("stop").0);
    let want: Vec<&Vec<u8>> = packets[..120]
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 4 != 3)
        .map(|(_, p)| p)
        .collect();
    let got = recorded(&cart.only_run());
    assert_eq!(got.len(), want.len());
    assert!(got.iter().zip(&want).all(|((p, _), w)| p == *w));
}
