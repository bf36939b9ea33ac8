//! Links libdc1394 (the Ladybug3's IEEE-1394 driver) when the `dc1394` feature is on, the
//! default. pkg-config finds Debian's `libdc1394-dev` (`libdc1394-2.pc`, `-ldc1394`); the
//! bindings themselves are hand-written in `src/dc1394/ffi.rs` against the 2.2 headers.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    #[cfg(feature = "dc1394")]
    link_dc1394();
}

#[cfg(feature = "dc1394")]
fn link_dc1394() {
    // 2.2.x is the ABI the frame struct in ffi.rs is checked against.
    if let Err(err) = pkg_config::Config::new()
        .atleast_version("2.2.0")
        .probe("libdc1394-2")
    {
        panic!(
            "\n\nhal: libdc1394 not found through pkg-config ({err}).\n\
             Install it (Debian/Ubuntu: `apt-get install libdc1394-dev`, or run scripts/setup),\n\
             or build without the live camera driver: `cargo build -p hal --no-default-features`.\n"
        );
    }
}
