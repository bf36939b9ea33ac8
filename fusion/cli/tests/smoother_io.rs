//! Graph files on disk: every format read, errors naming file:line, and `truthcart solve`.

use std::path::Path;
use std::process::Command;

use fusion::smoother::io::{self, Format, GraphFileError};
use fusion::smoother::{levenberg_marquardt, Key, LmParams};

const TRUTHCART: &str = "\
# thesis-shaped start: prior on x0, one surveyed marker
VERTEX_SE2 0 0 1.2 0
PRIOR_SE2 0 0 1.2 0 1600 0 0 1600 0 3282.8
VERTEX_XY 1 3 0.2
PRIOR_XY 1 3 0.2 16 0 16
VERTEX_SE2 1 1.1 1.25 0.02
EDGE_SE2 0 1 1 0 0 44.4 0 0 44.4 0 13131
EDGE_BEARING_RANGE 1 1 -0.5 2.3 1000 0 1000
VERTEX_SE2 2 2.3 1.1 -0.03
EDGE_SE2 1 2 1 0 0 44.4 0 0 44.4 0 13131
EDGE_BEARING_RANGE 2 1 -1.46 1.4 1000 0 1000
";

const G2O: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1.1 0.1 0.05
VERTEX_SE2 2 2.0 -0.1 0.0
VERTEX_XY 10 1 1
EDGE_SE2 0 1 1 0 0 100 0 0 100 0 400
EDGE_SE2 1 2 1 0 0 100 0 0 100 0 400
EDGE_SE2_XY 0 10 1 1 50 0 50
EDGE_SE2_XY 2 10 -1 1 50 0 50
FIX 0
";

const GTSAM: &str = "\
ODOMETRY 0 1 1 0 0 0.01 0 0 0.01 0 0.0025
LANDMARK 1 5 2 1 0.4 0 0.4
ODOMETRY 1 2 1 0 0.1 0.01 0 0 0.01 0 0.0025
BR 2 5 0.7 1.5 0.05 0.1
EDGE2 2 3 1 0 0 0.01 0 0.01 0.0025 0 0
";

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write the graph file");
    p
}

#[test]
fn smoother_reads_every_format_from_disk_and_solves_it() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, format, poses, landmarks, factors) in [
        ("run.graph", TRUTHCART, Format::Truthcart, 3, 1, 6),
        ("small.g2o", G2O, Format::G2o, 3, 1, 4),
        ("park.txt", GTSAM, Format::Gtsam, 4, 1, 5),
    ] {
        let path = write(dir.path(), name, text);
        assert_eq!(io::detect(&path, text), format, "{name}");
        let mut g = io::read(&path, format).unwrap();
        assert_eq!(g.initial.num_poses(), poses, "{name}");
        assert_eq!(g.initial.num_landmarks(), landmarks, "{name}");
        assert_eq!(g.factors.len(), factors, "{name}");
        g.anchor_gauge();
        let r = levenberg_marquardt(&g, &g.initial, &LmParams::default()).unwrap();
        assert!(r.final_error <= r.initial_error, "{name}");
    }
}

#[test]
fn smoother_malformed_files_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = [
        (
            "a.graph",
            Format::Truthcart,
            "VERTEX_SE2 0 0 0 0\n\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
            3,
            "unknown id",
        ),
        (
            "b.graph",
            Format::Truthcart,
            "VERTEX_SE2 0 0 0\n",
            1,
            "expected 4 fields",
        ),
        (
            "c.g2o",
            Format::G2o,
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 -1\n",
            3,
            "not positive definite",
        ),
        (
            "d.txt",
            Format::Gtsam,
            "VERTEX2 0 0 0 0\nODOMETRY 0 1 1 0 zero 1 0 0 1 0 1\n",
            2,
            "not a finite number",
        ),
    ];
    for (name, format, text, line, needle) in bad {
        let path = write(dir.path(), name, text);
        match io::read(&path, format) {
            Err(GraphFileError::Line {
                line: l,
                ref message,
                ..
            }) => {
                assert_eq!(l, line, "{name}: {message}");
                assert!(message.contains(needle), "{name}: {message}");
                let shown = io::read(&path, format).unwrap_err().to_string();
                assert!(
                    shown.starts_with(&format!("{}:{line}: ", path.display())),
                    "{shown}"
                );
            }
            other => panic!("{name}: {other:?}"),
        }
    }
}

fn truthcart() -> Command {
    Command::new(env!("CARGO_BIN_EXE_truthcart"))
}

#[test]
fn smoother_solve_json_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "run.graph", TRUTHCART);
    let out_path = dir.path().join("solved.graph");
    for incremental in [false, true] {
        let mut cmd = truthcart();
        cmd.arg("solve")
            .arg(&path)
            .arg("--json")
            .arg("--out")
            .arg(&out_path);
        if incremental {
            cmd.arg("--incremental");
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let obj = v.as_object().unwrap();
        let mut keys: Vec<&str> = obj.keys().map(|k| k.as_str()).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "final_error",
                "initial_error",
                "iterations",
                "landmarks",
                "poses",
                "time_s"
            ]
        );
        assert_eq!(obj["poses"], 3);
        assert_eq!(obj["landmarks"], 1);
        let (i, f) = (
            obj["initial_error"].as_f64().unwrap(),
            obj["final_error"].as_f64().unwrap(),
        );
        assert!(f < i, "{f} !< {i}");
        // --out is truthcart's format with the solution: re-reading it starts at the optimum.
        let solved = io::read(&out_path, Format::Truthcart).unwrap();
        let again = levenberg_marquardt(&solved, &solved.initial, &LmParams::default()).unwrap();
        assert!(
            (again.initial_error - f).abs() <= 1e-6 * f.max(1e-9),
            "{} vs {f}",
            again.initial_error
        );
        assert!(solved.initial.contains(&Key::Landmark(1)));
    }
    // The text summary and the gtsam format through auto-detection.
    let p = write(dir.path(), "park.txt", GTSAM);
    let out = truthcart().arg("solve").arg(&p).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("final error") && text.contains("(gtsam)"),
        "{text}"
    );
}

#[test]
fn smoother_solve_rejects_a_malformed_file_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(
        dir.path(),
        "bad.graph",
        "VERTEX_SE2 0 0 0 0\nPRIOR_SE2 0 0 0 0 1 0 0 1 0 x\n",
    );
    let out = truthcart().arg("solve").arg(&path).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.graph:2:") && err.contains("I33"), "{err}");
}
