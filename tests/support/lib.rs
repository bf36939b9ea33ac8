//! Helpers for the end-to-end tests: where the real `truthcart` binary, the peers' Python and
//! the bundled sensor data are, and running a command with a readable failure.

pub mod daemon;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root (this crate sits in `tests/`).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A file of the real sensor data bundled in the repository (`hal/data/`, with its sources
/// and licences in `hal/data/velodyne/README.md`), e.g. `velodyne/hdl32e_real_capture.pcap`.
pub fn bundled_data(relative: &str) -> PathBuf {
    let path = repo_root().join("hal/data").join(relative);
    assert!(
        path.is_file(),
        "bundled data file {} is missing from the checkout",
        path.display()
    );
    path
}

/// The `truthcart` binary of the same build profile as this test (scripts/test builds it
/// before running the tests: `cargo test` alone does not build other packages' binaries).
pub fn truthcart_bin() -> PathBuf {
    // The test executable lives in target/<profile>/deps/; the binary in target/<profile>/.
    let exe = std::env::current_exe().expect("current test executable");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test executable sits in target/<profile>/deps");
    let bin = profile_dir.join("truthcart");
    assert!(
        bin.exists(),
        "{} not built: run scripts/test, or `cargo build --release --bin truthcart` first",
        bin.display()
    );
    bin
}

/// The Python interpreter of the test venv that holds the peers (velodyne-decoder, ...).
pub fn peer_python() -> PathBuf {
    let python = std::env::var_os("TRUTHCART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "peer Python {} not found: run scripts/test (it creates .venv via scripts/setup --test)",
        python.display()
    );
    python
}

/// A script under `scripts/`.
pub fn script(relative: &str) -> PathBuf {
    repo_root().join("scripts").join(relative)
}

/// Runs `cmd`, asserting success; returns its output. On failure the panic shows the
/// command line, exit status, stdout and stderr.
pub fn run_ok(cmd: &mut Command) -> Output {
    let output = run(cmd);
    assert!(
        output.status.success(),
        "{:?} failed with {}\n--- stdout\n{}\n--- stderr\n{}",
        cmd,
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// Runs `cmd` to completion and returns its output, whatever the exit status.
pub fn run(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("could not start {cmd:?}: {e}"))
}

/// One point as the peer decoder reports it (`scripts/peer/velodyne_decoder_points.py`):
/// `[packet_index, ring, time_s after the packet stamp, x, y, z, intensity, device_stamp_s]`,
/// in velodyne-decoder's frame (x forward, y left, z up).
pub type PeerPoint = [f64; 8];

/// Decodes `pcap` with velodyne-decoder 3.1.0 (the peer, in the test venv), one packet at a
/// time. `calibration`: a ROS YAML path, `"stream"` (recovered from the status bytes by the
/// peer's own extractor), or `None` for a model with fixed angles.
pub fn peer_velodyne_points(pcap: &Path, model: &str, calibration: Option<&str>) -> Vec<PeerPoint> {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("points.f64");
    let mut cmd = Command::new(peer_python());
    cmd.arg(script("peer/velodyne_decoder_points.py"))
        .arg("--pcap")
        .arg(pcap)
        .args(["--model", model])
        .arg("--out")
        .arg(&out);
    if let Some(calibration) = calibration {
        cmd.args(["--calibration", calibration]);
    }
    run_ok(&mut cmd);
    let bytes = std::fs::read(&out).expect("peer output");
    bytes
        .chunks_exact(8 * 8)
        .map(|row| {
            std::array::from_fn(|i| {
                f64::from_le_bytes(row[8 * i..8 * i + 8].try_into().expect("8 bytes"))
            })
        })
        .collect()
}
