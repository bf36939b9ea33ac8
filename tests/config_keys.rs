//! Nothing in the configuration is silently ignored: every key the commented default config
//! (`truthcart config default`) documents must be read by the code it configures.
//!
//! The check reads the sources: a key counts as read when some library source outside the
//! `config` crate (the HAL, the simulator, the rig glue, the daemon, its contract, fusion, the
//! binary; not tests, not examples) accesses a field of that name (`.key`). Keys the config
//! crate itself turns into a derived value (a sensor's roll, pitch and yaw become its
//! rotation) count as read when that derived value is. A key whose name is generic (`port`)
//! can pass by coincidence; a key that nothing reads at all, which is what this test is for,
//! cannot: it fails, naming the key.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use truthcart_tests::repo_root;

/// Library sources outside the config crate.
const READER_DIRS: &[&str] = &[
    "hal/src",
    "hal/sim/src",
    "config/rig/src",
    "acquire/src",
    "acquire/contract/src",
    "fusion/src",
    "fusion/cli/src",
];

/// Keys the config crate reads for the code through one of its own methods: (key, method).
const DERIVED: &[(&str, &str)] = &[
    ("roll_deg", "r_p_s"),
    ("pitch_deg", "r_p_s"),
    ("yaw_deg", "r_p_s"),
    ("x_m", "t_p_s"),
    ("y_m", "t_p_s"),
    ("z_m", "t_p_s"),
    ("k1", "distortion"),
    ("k2", "distortion"),
    ("p1", "distortion"),
    ("p2", "distortion"),
    ("k3", "distortion"),
    ("q1", "range_m"),
    ("q2", "range_m"),
    ("service_prefix", "service"),
];

/// The leaf keys of the default config, as `table.key` paths, optional (commented-out) keys
/// included.
fn template_keys() -> BTreeSet<String> {
    let mut keys = BTreeSet::new();
    let mut table = String::new();
    for line in config::Config::default_toml().lines() {
        let line = line.trim();
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = name.to_owned();
            continue;
        }
        let body = line.strip_prefix("# ").unwrap_or(line);
        let Some((key, _)) = body.split_once(" = ") else {
            continue;
        };
        let key = key.trim();
        // Keys are snake_case; a comment's formula (`R_P_S = ...`) is not a key.
        let is_key = key
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
        if !key.is_empty() && is_key {
            keys.insert(format!("{table}.{key}"));
        }
    }
    keys
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of the library sources: comment lines and `#[cfg(test)]` modules left out.
fn library_code() -> String {
    let root = repo_root();
    let mut files = Vec::new();
    for dir in READER_DIRS {
        rust_files(&root.join(dir), &mut files);
    }
    assert!(files.len() > 50, "found only {} sources", files.len());
    let mut code = String::new();
    for file in files {
        let text = fs::read_to_string(&file).expect("source");
        // Unit tests sit at the end of a file, after `#[cfg(test)]`.
        let text = text.split("#[cfg(test)]").next().unwrap_or("");
        for line in text.lines() {
            let trimmed = line.trim_start();
            if !trimmed.starts_with("//") {
                code.push_str(line);
                code.push('\n');
            }
        }
    }
    code
}

/// Whether `code` accesses a field or method called `name` (`.name` not followed by an
/// identifier character).
fn accesses(code: &str, name: &str) -> bool {
    let needle = format!(".{name}");
    code.match_indices(&needle).any(|(i, _)| {
        code[i + needle.len()..]
            .chars()
            .next()
            .is_none_or(|c| !(c.is_ascii_alphanumeric() || c == '_'))
    })
}

#[test]
fn every_key_of_the_default_config_has_a_reader() {
    let keys = template_keys();
    assert!(keys.len() > 80, "parsed only {} keys", keys.len());
    assert!(keys.contains("fusion.odometry_convergence"), "{keys:?}");
    assert!(
        keys.contains("lidar.calibration"),
        "optional keys: {keys:?}"
    );
    let code = library_code();
    let unread: Vec<&String> = keys
        .iter()
        .filter(|path| {
            let leaf = path.rsplit('.').next().unwrap_or(path);
            let derived = DERIVED
                .iter()
                .any(|(key, method)| *key == leaf && accesses(&code, method));
            !accesses(&code, leaf) && !derived
        })
        .collect();
    assert!(
        unread.is_empty(),
        "keys the default config documents but no code reads (wire each to the code it \
         names, or remove it): {unread:?}"
    );
}

#[test]
fn the_check_sees_an_unread_key() {
    // The check itself can fail: a key name no source uses is reported.
    let code = library_code();
    assert!(!accesses(&code, "database_directory_nobody_reads"));
    assert!(accesses(&code, "odometry_local_map_radius_m"));
    assert!(accesses("a.b_c(1)", "b_c") && !accesses("a.b_cd", "b_c"));
}
