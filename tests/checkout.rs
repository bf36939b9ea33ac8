//! The checkout stands alone: a user who clones the repository has nothing beside it, so no
//! test, benchmark, script or demo may name a file outside it. This test reads every source,
//! script and manifest of the repository and fails on a path that climbs out of it to the
//! team's `shared/` folder (the only outside folder the project ever used).

use std::fs;
use std::path::{Path, PathBuf};

use truthcart_tests::repo_root;

/// Folders that are built or installed, not written by the project.
const SKIPPED_DIRS: &[&str] = &["target", ".git", ".venv", "corpus", "artifacts", "coverage"];

/// The team's folder beside the checkout (spelled here without its `../` so that this file
/// does not match its own search).
const TEAM_FOLDER: &str = "shared";

/// Paths into the team's folder beside the checkout.
fn outside() -> [String; 4] {
    [
        format!("../{TEAM_FOLDER}"),
        format!("{TEAM_FOLDER}/data/"),
        format!("{TEAM_FOLDER}/DESIGN"),
        format!("{TEAM_FOLDER}/VELODYNE"),
    ]
}

fn is_checked(path: &Path) -> bool {
    let in_scripts = path.components().any(|c| c.as_os_str() == "scripts");
    match path.extension().and_then(|e| e.to_str()) {
        Some("rs" | "toml" | "py" | "sh" | "txt" | "service" | "yaml" | "yml") => true,
        // README.md is the user's instructions; the other notes may tell the project's history.
        Some("md") => path.file_name().is_some_and(|n| n == "README.md"),
        // Scripts (scripts/test, scripts/demo, .ci/run) have no extension.
        None => in_scripts || path.components().any(|c| c.as_os_str() == ".ci"),
        _ => false,
    }
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        if path.is_dir() {
            if !SKIPPED_DIRS.iter().any(|s| name == *s)
                && !name.to_string_lossy().starts_with(".venv")
            {
                walk(&path, out);
            }
        } else if is_checked(&path) {
            out.push(path);
        }
    }
}

#[test]
fn no_file_of_the_project_names_a_path_outside_the_checkout() {
    let root = repo_root();
    let mut files = Vec::new();
    walk(&root, &mut files);
    assert!(
        files.len() > 100,
        "found only {} files under {}",
        files.len(),
        root.display()
    );
    let outside = outside();
    let mut hits = Vec::new();
    for file in &files {
        let Ok(text) = fs::read_to_string(file) else {
            continue;
        };
        for (n, line) in text.lines().enumerate() {
            if outside.iter().any(|p| line.contains(p.as_str())) {
                hits.push(format!("{}:{}: {}", file.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(
        hits.is_empty(),
        "files name paths outside the checkout (bundle the data in the repository instead):\n{}",
        hits.join("\n")
    );
}

#[test]
fn the_bundled_data_is_in_the_checkout() {
    for name in [
        "64e_s2.1-sztaki.xml",
        "64e_s2.1-sztaki.yaml",
        "64e_utexas.yaml",
        "hdl32e_real_capture.pcap",
        "README.md",
    ] {
        let path = repo_root().join("hal/data/velodyne").join(name);
        assert!(path.is_file(), "{} is missing", path.display());
    }
}
