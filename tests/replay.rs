//! `truthcart replay`: recorded runs streamed back through the real acquisition daemon.
//! A run recorded by the daemon is replayed and re-recorded (the same bytes, frames and
//! pacing at the new speed), a simulated run is replayed to a subscriber process, and the
//! refusals name what is wrong. Each test has its own ports, service prefixes and
//! directories; every wait is a poll with a generous deadline, and timing is checked only
//! against a loose tolerance.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use hal::pcap::PcapFile;
use hal::record::frame_store::FrameStore;
use serde_json::Value;
use tempfile::TempDir;
use truthcart_tests::daemon::{free_port, synth_packets, Daemon};
use truthcart_tests::{run, run_ok, truthcart_bin};

/// A service prefix no other test (or test run) uses.
fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("tc-test-{}-{nanos}/replay-{test}", std::process::id())
}

/// A cart configuration in `dir/NAME.toml`: LIDAR on a fresh loopback port, recordings in
/// `dir/runs-NAME`, its own service prefix and small shared-memory limits, and `extra` TOML
/// appended (e.g. a `[camera]` table).
fn cart(dir: &Path, name: &str, extra: &str) -> (PathBuf, u16) {
    let port = free_port();
    let prefix = unique_prefix(name);
    let runs = dir.join(format!("runs-{name}"));
    let config = format!(
        "[lidar]\nbind_address = \"127.0.0.1\"\nport = {port}\n\
         receive_buffer_bytes = 16777216\n\
         [recording]\ndirectory = \"{}\"\nmin_free_bytes = 1048576\n\
         [ipc]\nservice_prefix = \"{prefix}\"\nmax_subscribers = 2\n\
         camera_buffer_frames = 8\nlidar_buffer_packets = 16384\n{extra}",
        runs.display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, config).expect("config");
    (path, port)
}

/// A simulated run of `seconds` at 64x48 per sensor in `dir/sim`.
fn simulate(dir: &Path, seconds: &str) -> PathBuf {
    let out = dir.join("sim");
    run_ok(
        Command::new(truthcart_bin())
            .args(["sim", "run", "--loops", "1", "--seconds", seconds])
            .args(["--resolution", "64x48", "--seed", "3", "--out"])
            .arg(&out)
            .stdout(Stdio::null()),
    );
    out
}

/// The one run directory under `runs`.
fn only_run(runs: &Path) -> PathBuf {
    let runs: Vec<PathBuf> = std::fs::read_dir(runs)
        .expect("runs directory")
        .map(|e| e.expect("entry").path())
        .collect();
    assert_eq!(runs.len(), 1, "{runs:?}");
    runs[0].clone()
}

/// (capture time ns, payload) of every UDP datagram of `run`'s lidar.pcap, read to its end.
fn datagrams(run: &Path) -> Vec<(u64, Vec<u8>)> {
    let pcap = PcapFile::open(run.join("lidar.pcap")).expect("lidar.pcap");
    let mut reader = pcap.datagrams(None).expect("reader");
    let out = reader
        .by_ref()
        .map(|d| (d.t_ns, d.payload.to_vec()))
        .collect();
    assert!(reader.stats().read_to_end(), "{}", reader.stats());
    out
}

/// (sequence id, bytes) of every frame of `run`'s frame store, CRCs verified.
fn frames(run: &Path) -> Vec<(Option<u32>, Vec<u8>)> {
    let store = FrameStore::open(&run.join("camera")).expect("frame store");
    store.verify().expect("every record's CRC");
    (0..store.len())
        .map(|i| {
            let meta = store.meta(i).expect("meta");
            (meta.sequence, store.frame(i).expect("frame").to_vec())
        })
        .collect()
}

/// `truthcart replay ARGS...`, not asserted.
fn replay(args: &[&str], paths: &[&Path]) -> Output {
    let mut cmd = Command::new(truthcart_bin());
    cmd.arg("replay");
    for p in paths {
        cmd.arg(p);
    }
    cmd.args(args);
    run(&mut cmd)
}

/// The `--json` summary: the last line of stdout.
fn summary(out: &Output) -> Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    serde_json::from_str(line).unwrap_or_else(|e| {
        panic!(
            "not a JSON summary ({e}): {text}\n--- stderr\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Records `sim` with a real daemon (camera replay backend, `sim stream` at 2x): the run a
/// cart would have written.
fn record_with_the_daemon(dir: &Path, sim: &Path) -> PathBuf {
    let camera = format!(
        "[camera]\nbackend = \"replay\"\nreplay_path = \"{}\"\nreplay_anchor = \"lidar\"\n\
         replay_speed = 2.0\n",
        sim.display()
    );
    let (config, port) = cart(dir, "cart", &camera);
    let runtime_dir = dir.join("rt-cart");
    let child = Command::new(truthcart_bin())
        .arg("acquire")
        .arg("--config")
        .arg(&config)
        .arg("--runtime-dir")
        .arg(&runtime_dir)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("cart.log")).expect("log"))
        .spawn()
        .expect("start truthcart acquire");
    let mut daemon = Daemon {
        child,
        socket: runtime_dir.join("control.sock"),
        runtime_dir,
        log: Some(dir.join("cart.log")),
    };
    daemon.wait_for("the daemon", |s| s["camera"]["state"] == "ok");
    let (ok, reply) = daemon.ctl("start");
    assert!(ok, "{reply}");
    run_ok(
        Command::new(truthcart_bin())
            .args(["sim", "stream"])
            .arg(sim)
            .args(["--to", &format!("127.0.0.1:{port}"), "--speed", "2"])
            .stdout(Stdio::null()),
    );
    let sent = datagrams(sim).len() as u64;
    daemon.wait_for("every packet and the camera's end", |s| {
        s["lidar"]["packets"] == sent && s["camera"]["state"] == "ended"
    });
    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");
    daemon.signal("TERM");
    assert!(daemon.wait_exit().success());
    only_run(&dir.join("runs-cart"))
}

#[test]
fn a_recorded_run_is_rerecorded_byte_for_byte_at_the_new_pace() {
    let dir = TempDir::new().expect("tempdir");
    let sim = simulate(dir.path(), "3");
    let original = record_with_the_daemon(dir.path(), &sim);
    let packets = datagrams(&original);
    let frames_before = frames(&original);
    // The daemon recorded the simulated run whole; that run is what gets replayed.
    assert_eq!(packets.len(), datagrams(&sim).len());
    assert_eq!(frames_before.len(), frames(&sim).len());
    assert!(frames_before.len() >= 25, "{}", frames_before.len());

    let (config, _) = cart(dir.path(), "replay", "");
    let out = replay(
        &["--record", "--speed", "2", "--json"],
        &[
            &original,
            Path::new("--config"),
            &config,
            Path::new("--runtime-dir"),
            &dir.path().join("rt-replay"),
        ],
    );
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&out);
    let n = packets.len() as u64;
    assert_eq!(s["lidar"]["packets_recorded"], n, "{s}");
    assert_eq!(s["lidar"]["packets_sent"], n, "{s}");
    assert_eq!(s["lidar"]["packets_received"], n, "{s}");
    assert_eq!(s["camera"]["frames_replayed"], frames_before.len(), "{s}");
    assert_eq!(s["camera"]["state"], "ended", "{s}");
    assert_eq!(s["recording"]["lidar_packets"], n, "{s}");
    assert_eq!(s["recording"]["failed"], false, "{s}");
    assert_eq!(s["complete"], true, "{s}");

    let rerecorded = only_run(&dir.path().join("runs-replay"));
    assert_eq!(
        s["recording"]["run_dir"].as_str(),
        rerecorded.to_str(),
        "{s}"
    );
    let again = datagrams(&rerecorded);
    assert_eq!(again.len(), packets.len());
    assert!(
        again.iter().map(|p| &p.1).eq(packets.iter().map(|p| &p.1)),
        "the re-recorded payloads differ from the original's"
    );
    let frames_after = frames(&rerecorded);
    let sequences = |f: &[(Option<u32>, Vec<u8>)]| f.iter().map(|f| f.0).collect::<Vec<_>>();
    assert_eq!(sequences(&frames_after), sequences(&frames_before));
    assert!(
        frames_after == frames_before,
        "the re-recorded frames differ"
    );

    // Pacing: at 2x, every packet arrives after half the original time since the first,
    // within 20 % of the whole run's duration.
    let span = |p: &[(u64, Vec<u8>)], i: usize| (p[i].0 - p[0].0) as f64 * 1e-9;
    let original_s = span(&packets, packets.len() - 1);
    let replayed_s = span(&again, again.len() - 1);
    assert!(
        (replayed_s - original_s / 2.0).abs() < 0.2 * original_s / 2.0,
        "replayed over {replayed_s:.3} s, original {original_s:.3} s at 2x"
    );
    for q in [0.25, 0.5, 0.75] {
        let i = (q * (packets.len() - 1) as f64) as usize;
        let (want, got) = (span(&packets, i) / 2.0, span(&again, i));
        assert!(
            (got - want).abs() < 0.2 * original_s / 2.0,
            "packet {i}: {got:.3} s after the first, expected {want:.3} s"
        );
    }
}

#[test]
fn a_subscriber_sees_every_packet_and_frame_of_a_replayed_simulated_run() {
    let dir = TempDir::new().expect("tempdir");
    let sim = simulate(dir.path(), "2");
    let (config, _) = cart(dir.path(), "listen", "");
    let lidar_out = dir.path().join("lidar.bin");
    let listener = Command::new(truthcart_bin())
        .args([
            "ipc",
            "listen",
            "--json",
            "--open-timeout",
            "60",
            "--config",
        ])
        .arg(&config)
        .arg("--lidar-out")
        .arg(&lidar_out)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start truthcart ipc listen");
    let out = replay(
        &["--speed", "4", "--wait-subscribers", "1", "--json"],
        &[
            &sim,
            Path::new("--config"),
            &config,
            Path::new("--runtime-dir"),
            &dir.path().join("rt-listen"),
        ],
    );
    // The daemon has gone: the listener sees its publisher go and prints its summary.
    let listened = listener.wait_with_output().expect("ipc listen");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&out);
    assert!(listened.status.success(), "{listened:?}");
    let report: Value =
        serde_json::from_str(String::from_utf8_lossy(&listened.stdout).trim()).expect("JSON");

    let sent = datagrams(&sim);
    let frames = frames(&sim).len() as u64;
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["camera"]["frames_replayed"], frames, "{s}");
    assert!(s["recording"].is_null(), "{s}");
    let lidar = &report["lidar"];
    assert_eq!(lidar["packets"], sent.len(), "{report}");
    assert_eq!(lidar["dropped_packets"], 0, "{report}");
    assert_eq!(lidar["packets_before_first"], 0, "{report}");
    assert_eq!(lidar["out_of_order"], 0, "{report}");
    let camera = &report["camera"];
    assert_eq!(camera["frames"], frames, "{report}");
    assert_eq!(camera["dropped_frames"], 0, "{report}");
    assert_eq!(camera["out_of_order"], 0, "{report}");
    // The bytes that reached the subscriber, in order.
    let bytes = std::fs::read(&lidar_out).expect("--lidar-out file");
    let mut rest = &bytes[..];
    let mut got = Vec::new();
    while rest.len() >= 4 {
        let len = u32::from_le_bytes(rest[..4].try_into().expect("length")) as usize;
        got.push(&rest[4..4 + len]);
        rest = &rest[4 + len..];
    }
    assert!(
        got.iter().copied().eq(sent.iter().map(|p| &p.1[..])),
        "the subscriber's datagrams differ from the run's"
    );
    // No run was recorded without --record.
    let runs = std::fs::read_dir(dir.path().join("runs-listen")).map_or(0, |d| d.count());
    assert_eq!(runs, 0);
}

#[test]
fn refusals_name_the_problem_and_fail() {
    let dir = TempDir::new().expect("tempdir");
    let (config, _) = cart(dir.path(), "refuse", "");
    let rt = dir.path().join("rt-refuse");
    let expect_refusal = |run_dir: &Path, extra: &[&str], words: &[&str]| {
        let mut args = vec!["--runtime-dir", rt.to_str().expect("utf-8")];
        args.extend_from_slice(extra);
        let out = replay(&args, &[run_dir, Path::new("--config"), &config]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{}: {stderr}", run_dir.display());
        for w in words {
            assert!(stderr.contains(w), "{w:?} not in: {stderr}");
        }
        assert!(!rt.join("control.sock").exists(), "a daemon was started");
    };
    expect_refusal(
        &dir.path().join("missing"),
        &[],
        &["missing", "no such run directory"],
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).expect("mkdir");
    expect_refusal(&empty, &[], &["empty", "no lidar.pcap"]);

    // A run with a capture but a damaged frame store.
    let run = dir.path().join("run");
    std::fs::create_dir(&run).expect("mkdir");
    let (pcap, _) = synth_packets(dir.path(), 1);
    std::fs::copy(&pcap, run.join("lidar.pcap")).expect("copy");
    for speed in ["0", "-1", "nan"] {
        expect_refusal(&run, &["--speed", speed], &["speed"]);
    }
    std::fs::create_dir(run.join("camera")).expect("mkdir");
    std::fs::write(run.join("camera/frames.tcf"), b"not a frame store").expect("write");
    expect_refusal(&run, &[], &["camera", "unreadable camera frame store"]);
    std::fs::remove_dir_all(run.join("camera")).expect("rm");

    // A run a crash left with its marker: recover it first.
    std::fs::write(run.join(".recording"), "pid 4294967295\n").expect("marker");
    expect_refusal(&run, &[], &["unclean", "truthcart recover"]);
    assert!(run.join(".recording").exists(), "the run was changed");
}
