//! The sensor clock models and the daemon status service end to end: a real `truthcart
//! acquire` on loopback, fed by `truthcart sim stream` at real time and the simulator camera,
//! with a real `truthcart ipc listen` subscribed to `<prefix>/clock/models` and
//! `<prefix>/daemon/status`, and the run's events log read back. Nothing asserts timing:
//! every wait is a poll with a generous deadline.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use truthcart_tests::daemon::{free_port, synth_packets, Daemon, DEADLINE};
use truthcart_tests::{run_ok, truthcart_bin};

/// Revolutions streamed: 10 a second at the HDL-64E's default 600 RPM, so about 5 s.
const REVOLUTIONS: u32 = 50;

fn write_config(dir: &Path, port: u16) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let prefix = format!("tc-test-{}-{nanos}/clock", std::process::id());
    let config = format!(
        "[lidar]\nbind_address = \"127.0.0.1\"\nport = {port}\n\
         receive_buffer_bytes = 16777216\n\
         [recording]\ndirectory = \"runs\"\nmin_free_bytes = 1048576\n\
         [camera]\nbackend = \"simulator\"\nsim_width = 64\nsim_height = 48\n\
         [ipc]\nservice_prefix = \"{prefix}\"\nmax_subscribers = 2\ncamera_buffer_frames = 4\n"
    );
    let path = dir.join("cart.toml");
    std::fs::write(&path, config).expect("config");
    path
}

fn spawn_daemon(dir: &Path, config: &Path) -> Daemon {
    let runtime_dir = dir.join("rt");
    let log_path = dir.join("daemon.log");
    let log = std::fs::File::create(&log_path).expect("log file");
    let child = Command::new(truthcart_bin())
        .arg("acquire")
        .arg("--config")
        .arg(config)
        .arg("--runtime-dir")
        .arg(&runtime_dir)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("start truthcart acquire");
    let daemon = Daemon {
        child,
        socket: runtime_dir.join("control.sock"),
        runtime_dir,
        log: Some(log_path),
    };
    let status = daemon.wait_for("status", |_| true);
    assert_eq!(status["ipc"]["state"], "ok", "{status}");
    daemon
}

/// Asserts `model` is a valid clock model at rate 1 (within `rate_tol`) whose residuals
/// stay below `residual_s`.
fn assert_model(what: &str, model: &Value, rate_tol: f64, residual_s: f64) {
    assert_eq!(model["valid"], true, "{what}: {model}");
    let rate = model["rate"].as_f64().expect("rate");
    assert!(
        (rate - 1.0).abs() < rate_tol,
        "{what}: rate {rate}: {model}"
    );
    let rms = model["residual_rms_s"].as_f64().expect("residual_rms_s");
    let max = model["residual_max_s"].as_f64().expect("residual_max_s");
    assert!(rms < residual_s && max < residual_s, "{what}: {model}");
    assert!(model["pairs"].as_u64().unwrap_or(0) > 0, "{what}: {model}");
}

#[test]
fn clock_models_and_status_are_published_and_recorded() {
    let dir = tempfile::tempdir().expect("tempdir");
    let port = free_port();
    let config = write_config(dir.path(), port);
    let daemon = spawn_daemon(dir.path(), &config);
    let (pcap, sent) = synth_packets(dir.path(), REVOLUTIONS);
    assert!(daemon.ctl("start").0);

    // The subscriber outlives the stream by a few seconds, then prints its summary.
    let listener = Command::new(truthcart_bin())
        .args(["ipc", "listen", "--json", "--duration", "12", "--config"])
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start truthcart ipc listen");
    let mut listener = Listener(listener);
    run_ok(
        Command::new(truthcart_bin())
            .args(["sim", "stream"])
            .arg(&pcap)
            .args(["--to", &format!("127.0.0.1:{port}"), "--speed", "1"]),
    );
    let n = sent.len() as u64;
    let status = daemon.wait_for("the stream", |s| s["lidar"]["packets"] == n);
    // Both models in the status: rate 1 within 1e-3, residuals a few ms at most (loopback
    // on a loaded machine; the sender paces with sleeps).
    assert_model("status lidar.clock", &status["lidar"]["clock"], 1e-3, 5e-3);
    let camera = daemon.wait_for("a valid camera clock", |s| {
        s["camera"]["clock"]["valid"] == true
    });
    // The simulator's frames are stamped on delivery by a paced thread: looser.
    assert_model(
        "status camera.clock",
        &camera["camera"]["clock"],
        1e-2,
        20e-3,
    );

    let summary = listener.summary();
    let (ok, reply) = daemon.ctl("stop");
    assert!(ok, "{reply}");

    // The subscriber: models with sequence numbers, the latest valid; status documents that
    // parse, with the LIDAR packet count growing between the first and the latest.
    let clock = &summary["clock"];
    eprintln!(
        "published models: lidar {} camera {}",
        clock["lidar"], clock["camera"]
    );
    assert!(clock["samples"].as_u64().unwrap_or(0) >= 3, "{summary}");
    assert!(
        clock["latest_sequence"].as_u64().unwrap_or(0) >= 2,
        "{summary}"
    );
    assert_model("published lidar", &clock["lidar"], 1e-3, 5e-3);
    assert!(clock["error"].is_null(), "{summary}");
    let status = &summary["status"];
    assert!(status["samples"].as_u64().unwrap_or(0) >= 3, "{summary}");
    assert_eq!(status["malformed_samples"], 0, "{summary}");
    let first = status["first_lidar_packets"]
        .as_u64()
        .expect("first status");
    let latest = status["latest_lidar_packets"]
        .as_u64()
        .expect("latest status");
    assert!(latest > first, "lidar.packets did not grow: {summary}");
    assert_eq!(latest, n, "{summary}");

    // The run's events: clock_model events for both sensors, and the final models in stop.
    let run_dir = only_run(&dir.path().join("runs"));
    let events: Vec<Value> = std::fs::read_to_string(run_dir.join("events.jsonl"))
        .expect("events.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).expect("an event line"))
        .collect();
    let clock_events: Vec<&Value> = events
        .iter()
        .filter(|e| e["event"] == "clock_model")
        .collect();
    for sensor in ["lidar", "camera"] {
        assert!(
            clock_events.iter().any(|e| e["sensor"] == sensor),
            "no {sensor} clock_model event: {clock_events:?}"
        );
    }
    assert!(
        clock_events
            .iter()
            .any(|e| e["sensor"] == "lidar" && e["model"]["valid"] == true),
        "{clock_events:?}"
    );
    let stop = events.last().expect("events");
    assert_eq!(stop["event"], "stop", "{stop}");
    assert_model("stop clock.lidar", &stop["clock"]["lidar"], 1e-3, 5e-3);
    assert_eq!(stop["clock"]["camera"]["valid"], true, "{stop}");
}

fn only_run(runs: &Path) -> PathBuf {
    let runs: Vec<PathBuf> = std::fs::read_dir(runs)
        .expect("runs/")
        .map(|e| e.expect("entry").path())
        .collect();
    assert_eq!(runs.len(), 1, "{runs:?}");
    runs[0].clone()
}

/// A listener process killed on drop if it still runs.
struct Listener(std::process::Child);

impl Listener {
    /// Waits for it to exit by itself and reads its JSON summary.
    fn summary(&mut self) -> Value {
        let deadline = Instant::now() + DEADLINE;
        let status = loop {
            if let Some(status) = self.0.try_wait().expect("try_wait") {
                break status;
            }
            assert!(Instant::now() < deadline, "ipc listen did not exit");
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut text = String::new();
        self.0
            .stdout
            .take()
            .expect("piped stdout")
            .read_to_string(&mut text)
            .expect("listener output");
        assert!(status.success(), "ipc listen failed ({status}): {text}");
        serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}
