//! Links libjpeg-turbo's TurboJPEG API (Debian `libturbojpeg0-dev`, `libturbojpeg.pc`) for the
//! camera simulator's JPEG encoding (`src/camera/jpeg.rs`). Only the simulator links it: the
//! on-cart HAL never encodes a JPEG.
//!
//! Also fingerprints the simulator's sources and data (`SIM_SOURCE_HASH`, `sim::SOURCE_HASH`):
//! what a simulated run looks like depends on them, not on the crate version, so a cache of
//! simulated runs (the demo's) keys on it.

use std::path::Path;

use sha2::{Digest, Sha256};

/// Every file under `dir`, sorted, into `hasher` (path and bytes).
fn hash_tree(dir: &Path, hasher: &mut Sha256) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            hash_tree(&path, hasher);
        } else if let Ok(bytes) = std::fs::read(&path) {
            hasher.update(path.to_string_lossy().as_bytes());
            hasher.update(&bytes);
        }
    }
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src");
    println!("cargo:rerun-if-changed=data");
    let mut hasher = Sha256::new();
    hash_tree(Path::new("src"), &mut hasher);
    hash_tree(Path::new("data"), &mut hasher);
    let digest = hasher.finalize();
    let hex: String = digest.iter().take(8).map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=SIM_SOURCE_HASH={hex}");
    if let Err(err) = pkg_config::Config::new()
        .atleast_version("2.0.0")
        .probe("libturbojpeg")
    {
        panic!(
            "\n\nsim: libturbojpeg not found through pkg-config ({err}).\n\
             Install it (Debian/Ubuntu: `apt-get install libturbojpeg0-dev`, or run scripts/setup).\n"
        );
    }
}
