//! The live Ladybug3 driver over IEEE-1394, through libdc1394 2.2.
//!
//! - `ffi` (crate-private: nothing outside the driver touches libdc1394): hand-written `extern "C"` bindings and the `#[repr(C)]` frame struct, checked
//!   at compile time against the 2.2.6 layout (only with the `dc1394` cargo feature).
//! - [`camera`]: the safe RAII wrapper: [`Context`], [`Camera`], [`Capture`](camera::Capture),
//!   [`DmaFrame`](camera::DmaFrame).
//! - [`capture`]: [`Dc1394Source`], the camera as a [`CameraSource`](crate::source::CameraSource),
//!   and [`CaptureThread`], which runs any camera source on its own thread.
//! - [`error`]: every `dc1394error_t` as [`ErrorCode`], and the driver's [`Error`].
//! - [`info`], [`settings`]: what the driver reports and how it is set up (plain data).
//!
//! With the `dc1394` feature off (a machine without libdc1394-dev) the same names exist and
//! every constructor fails with [`Error::Unsupported`]: "built without libdc1394 support".
//! `unsafe` code lives in this module only (`ffi`, `camera`, `fd`), each block with its
//! SAFETY argument.

pub mod capture;
pub mod error;
pub mod fd;
pub mod info;
pub mod settings;

#[cfg(feature = "dc1394")]
pub mod camera;
#[cfg(feature = "dc1394")]
pub(crate) mod ffi;
#[cfg(not(feature = "dc1394"))]
mod stub;

#[cfg(feature = "dc1394")]
pub use camera::{Camera, Context};
#[cfg(feature = "dc1394")]
pub use capture::Dc1394Source;
pub use capture::{CaptureError, CaptureStats, CaptureThread, CaptureThreadConfig};
pub use error::{Error, ErrorCode};
pub use info::{
    CameraDescription, CameraId, CameraReport, Format7ModeInfo, Format7Setup, LadybugRegisters,
};
pub use settings::{CaptureSettings, JpegQuality};
#[cfg(not(feature = "dc1394"))]
pub use stub::{Camera, Context, Dc1394Source};

/// True if this build links libdc1394 (cargo feature `dc1394`).
pub const AVAILABLE: bool = cfg!(feature = "dc1394");

/// Why no IEEE-1394 camera may be reachable, from what `/dev` shows: no device nodes (no
/// controller, or `firewire-ohci` not loaded), nodes this user cannot open, or nodes that are
/// fine (then the camera itself is missing, unpowered or uncabled).
pub fn bus_diagnosis() -> String {
    let mut nodes: Vec<String> = std::fs::read_dir("/dev")
        .map(|dir| {
            dir.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| {
                    n == "raw1394"
                        || n.strip_prefix("fw")
                            .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
                })
                .collect()
        })
        .unwrap_or_default();
    nodes.sort();
    if nodes.is_empty() {
        return "no /dev/fw* device nodes: no FireWire controller, or its kernel driver (firewire-ohci) is not loaded"
            .to_owned();
    }
    let denied: Vec<&str> = nodes
        .iter()
        .filter(|n| {
            let path = format!("/dev/{n}");
            matches!(
                std::fs::OpenOptions::new().read(true).write(true).open(&path),
                Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied
            )
        })
        .map(String::as_str)
        .collect();
    let list = nodes
        .iter()
        .map(|n| format!("/dev/{n}"))
        .collect::<Vec<_>>()
        .join(", ");
    if denied.is_empty() {
        format!("device nodes {list} are present and accessible: is the camera powered and cabled?")
    } else {
        format!(
            "device nodes {list} are present but {} cannot be opened read-write by this user \
             (add the user to the group owning them, or install a udev rule)",
            denied
                .iter()
                .map(|n| format!("/dev/{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn bus_diagnosis_says_something_useful() {
        let d = super::bus_diagnosis();
        assert!(d.contains("/dev/fw") || d.contains("device nodes"), "{d}");
    }
}
