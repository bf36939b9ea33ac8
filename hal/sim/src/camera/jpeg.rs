//! Grayscale JPEG encoding of Bayer planes through libjpeg-turbo's TurboJPEG API.
//!
//! **Why a hand-written binding.** The simulator encodes 24 planes per frame (240 per
//! simulated second) and the issue asks for libjpeg-turbo's speed. The `turbojpeg` crate
//! needs libjpeg-turbo 3, Debian 12 ships 2.1.5, and building 3.x from source would add
//! cmake and nasm to every machine; the pure-Rust `jpeg-encoder` measured 2.2-2.4x slower
//! here (BENCHMARKS.md). The TurboJPEG 2 calls needed are five, with a stable C ABI, so they
//! are declared here. The output is a baseline JFIF (FF D8 FF E0 .. 'JFIF'), like the
//! Ladybug3's planes.

use std::ffi::{c_char, c_int, c_uchar, c_ulong, c_void, CStr};

/// `TJPF_GRAY`: one byte per pixel.
const TJPF_GRAY: c_int = 6;
/// `TJSAMP_GRAY`: no chrominance.
const TJSAMP_GRAY: c_int = 3;
/// `TJFLAG_NOREALLOC`: write into the caller's buffer (sized with `tjBufSize`), never
/// allocate.
const TJFLAG_NOREALLOC: c_int = 1024;

#[link(name = "turbojpeg")]
extern "C" {
    fn tjInitCompress() -> *mut c_void;
    fn tjDestroy(handle: *mut c_void) -> c_int;
    fn tjBufSize(width: c_int, height: c_int, subsamp: c_int) -> c_ulong;
    fn tjGetErrorStr2(handle: *mut c_void) -> *mut c_char;
    #[allow(clippy::too_many_arguments)]
    fn tjCompress2(
        handle: *mut c_void,
        src: *const c_uchar,
        width: c_int,
        pitch: c_int,
        height: c_int,
        pixel_format: c_int,
        jpeg: *mut *mut c_uchar,
        jpeg_size: *mut c_ulong,
        subsamp: c_int,
        quality: c_int,
        flags: c_int,
    ) -> c_int;
}

/// Why a plane could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JpegError {
    /// `tjInitCompress` failed (out of memory).
    #[error("libturbojpeg: cannot create a compressor")]
    Init,
    /// The plane's size does not match its pixels, or is too large.
    #[error("a {width}x{height} plane needs {needed} bytes, got {got}")]
    Size {
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// libturbojpeg reported an error.
    #[error("libturbojpeg: {0}")]
    Encode(String),
}

/// One TurboJPEG compressor (not shareable between threads at once: each worker owns one).
pub struct GrayJpegEncoder {
    handle: *mut c_void,
}

// SAFETY: a TurboJPEG handle may move between threads; it is only used through `&mut self`.
unsafe impl Send for GrayJpegEncoder {}

impl GrayJpegEncoder {
    /// A new compressor.
    pub fn new() -> Result<GrayJpegEncoder, JpegError> {
        // SAFETY: no arguments; a null return is handled.
        let handle = unsafe { tjInitCompress() };
        if handle.is_null() {
            return Err(JpegError::Init);
        }
        Ok(GrayJpegEncoder { handle })
    }

    /// Encodes `pixels` (`width * height` bytes, row-major) at `quality` (1..=100) into `out`
    /// (cleared first; its capacity is kept for the next plane).
    pub fn encode(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
        quality: u8,
        out: &mut Vec<u8>,
    ) -> Result<(), JpegError> {
        let size_err = || JpegError::Size {
            width,
            height,
            needed: width.saturating_mul(height),
            got: pixels.len(),
        };
        if width == 0 || height == 0 || width.checked_mul(height) != Some(pixels.len()) {
            return Err(size_err());
        }
        let (w, h) = (
            c_int::try_from(width).map_err(|_| size_err())?,
            c_int::try_from(height).map_err(|_| size_err())?,
        );
        // SAFETY: a pure function of its arguments.
        let bound = unsafe { tjBufSize(w, h, TJSAMP_GRAY) } as usize;
        out.clear();
        out.resize(bound, 0);
        let mut dst = out.as_mut_ptr();
        let mut len: c_ulong = bound as c_ulong;
        // SAFETY: `pixels` holds width * height bytes (checked), `out` holds tjBufSize bytes
        // and NOREALLOC forbids the library from replacing the pointer, so it writes at most
        // that many.
        let rc = unsafe {
            tjCompress2(
                self.handle,
                pixels.as_ptr(),
                w,
                w,
                h,
                TJPF_GRAY,
                &mut dst,
                &mut len,
                TJSAMP_GRAY,
                c_int::from(quality.clamp(1, 100)),
                TJFLAG_NOREALLOC,
            )
        };
        if rc != 0 {
            // SAFETY: the handle is valid; the string is owned by the library.
            let msg = unsafe { CStr::from_ptr(tjGetErrorStr2(self.handle)) };
            out.clear();
            return Err(JpegError::Encode(msg.to_string_lossy().into_owned()));
        }
        out.truncate(len as usize);
        Ok(())
    }
}

impl Drop for GrayJpegEncoder {
    fn drop(&mut self) {
        // SAFETY: created by tjInitCompress, destroyed once.
        unsafe { tjDestroy(self.handle) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::ladybug::jpeg;

    #[test]
    fn planes_come_out_as_grayscale_jfif_of_their_size() {
        let (w, h) = (404, 308);
        let px: Vec<u8> = (0..w * h).map(|i| ((i % w) ^ (i / w)) as u8).collect();
        let mut enc = GrayJpegEncoder::new().expect("compressor");
        let mut out = Vec::new();
        enc.encode(&px, w, h, 85, &mut out).expect("encodes");
        assert_eq!(&out[..4], &[0xFF, 0xD8, 0xFF, 0xE0]);
        assert_eq!(&out[6..10], b"JFIF");
        let info = jpeg::probe(&out).expect("a JPEG");
        assert_eq!(
            (info.width as usize, info.height as usize, info.components),
            (w, h, 1)
        );
        assert!(enc.encode(&px[1..], w, h, 85, &mut out).is_err());
    }
}
