//! Stand-ins for the libdc1394 driver in a build without it (cargo feature `dc1394` off): the
//! same names, every constructor failing with [`Error::Unsupported`] ("built without
//! libdc1394 support"), so callers compile unchanged and say so at run time.

use std::convert::Infallible;

use super::info::{CameraDescription, CameraId, CameraReport, Format7Setup};
use super::settings::CaptureSettings;
use super::{CaptureStats, Error};
use crate::source::camera::{CameraFrameMeta, CameraSource};

/// The libdc1394 context; cannot be created in this build.
pub struct Context {
    never: Infallible,
}

impl Context {
    /// Always [`Error::Unsupported`] in this build.
    pub fn new() -> Result<Context, Error> {
        Err(Error::Unsupported)
    }

    /// Unreachable: no context exists in this build.
    pub fn enumerate(&self) -> Result<Vec<CameraId>, Error> {
        match self.never {}
    }

    /// Unreachable: no context exists in this build.
    pub fn open(&self, _guid: u64) -> Result<Camera, Error> {
        match self.never {}
    }

    /// Unreachable: no context exists in this build.
    pub fn open_ladybug(&self, _guid: Option<u64>) -> Result<Camera, Error> {
        match self.never {}
    }
}

/// An opened camera; cannot exist in this build.
pub struct Camera {
    never: Infallible,
}

impl Camera {
    /// Unreachable: no camera exists in this build.
    pub fn guid(&self) -> u64 {
        match self.never {}
    }

    /// Unreachable: no camera exists in this build.
    pub fn description(&self) -> CameraDescription {
        match self.never {}
    }

    /// Unreachable: no camera exists in this build.
    pub fn report(&self) -> CameraReport {
        match self.never {}
    }
}

/// The live camera source; cannot be opened in this build.
pub struct Dc1394Source {
    never: Infallible,
}

impl Dc1394Source {
    /// Always [`Error::Unsupported`] in this build.
    pub fn open(_settings: &CaptureSettings) -> Result<Dc1394Source, Error> {
        Err(Error::Unsupported)
    }

    /// Unreachable: no source exists in this build.
    pub fn description(&self) -> CameraDescription {
        match self.never {}
    }

    /// Unreachable: no source exists in this build.
    pub fn setup(&self) -> Format7Setup {
        match self.never {}
    }

    /// Unreachable: no source exists in this build.
    pub fn stats(&self) -> CaptureStats {
        match self.never {}
    }
}

impl CameraSource for Dc1394Source {
    type Error = Error;

    fn max_frame_len(&self) -> usize {
        match self.never {}
    }

    fn next_frame(&mut self, _buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, Error> {
        match self.never {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn everything_says_built_without_libdc1394() {
        let e = Context::new().err().unwrap();
        assert!(
            e.to_string().contains("built without libdc1394 support"),
            "{e}"
        );
        assert!(Dc1394Source::open(&CaptureSettings::default()).is_err());
    }
}
