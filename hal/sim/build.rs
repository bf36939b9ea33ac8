//! Links libjpeg-turbo's TurboJPEG API (Debian `libturbojpeg0-dev`, `libturbojpeg.pc`) for the
//! camera simulator's JPEG encoding (`src/camera/jpeg.rs`). Only the simulator links it: the
//! on-cart HAL never encodes a JPEG.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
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
