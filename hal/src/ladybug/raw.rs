//! The raw Ladybug3 frames (Format7 modes 0 and 2): six 8-bit Bayer mosaics of 1616 pixels
//! per row stacked one after the other, sensor `n` at byte `n * 1616 * height` (LADYBUG3.md),
//! height 1232 in FORMAT7_0 and 616 in FORMAT7_2.
//!
//! Sensor order is the stacking order of the camera buffer. With the FRAME_INFO register's
//! timestamp bit set the camera overwrites the first quadlet of the buffer (the first four
//! pixels of the first sensor) with the cycle-time stamp, big-endian, as it does in the JPEG
//! modes; [`RawFrame::cycle_time`] reads it.

use super::frame::{FrameError, STAMP_MASK};
use super::{CycleTime, SENSORS, SENSOR_HEIGHT, SENSOR_WIDTH};

/// Which raw layout a buffer holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RawMode {
    /// FORMAT7_0: six 1616x1232 mosaics.
    Full,
    /// FORMAT7_2: six 1616x616 mosaics.
    HalfHeight,
}

impl RawMode {
    /// Rows of one sensor's mosaic.
    pub const fn height(self) -> usize {
        match self {
            RawMode::Full => SENSOR_HEIGHT,
            RawMode::HalfHeight => SENSOR_HEIGHT / 2,
        }
    }

    /// Bytes of one sensor's mosaic.
    pub const fn sensor_len(self) -> usize {
        SENSOR_WIDTH * self.height()
    }

    /// Bytes of the whole frame (six mosaics).
    pub const fn frame_len(self) -> usize {
        SENSORS * self.sensor_len()
    }
}

/// A zero-copy view of a raw frame: six stacked Bayer mosaics.
#[derive(Debug, Clone, Copy)]
pub struct RawFrame<T: AsRef<[u8]>> {
    buffer: T,
    mode: RawMode,
}

impl<T: AsRef<[u8]>> RawFrame<T> {
    /// Wraps a buffer without checking its length: accessors may panic until
    /// [`RawFrame::check_len`] has passed.
    pub const fn new_unchecked(buffer: T, mode: RawMode) -> RawFrame<T> {
        RawFrame { buffer, mode }
    }

    /// Wraps a buffer after [`RawFrame::check_len`].
    pub fn new_checked(buffer: T, mode: RawMode) -> Result<RawFrame<T>, FrameError> {
        let f = RawFrame::new_unchecked(buffer, mode);
        f.check_len()?;
        Ok(f)
    }

    /// Ensures that no accessor method will panic if called: the buffer holds six mosaics
    /// (it may be longer: container padding).
    pub fn check_len(&self) -> Result<(), FrameError> {
        let len = self.buffer.as_ref().len();
        let need = self.mode.frame_len();
        if len < need {
            return Err(FrameError::Truncated { len, need });
        }
        Ok(())
    }

    /// The layout.
    pub const fn mode(&self) -> RawMode {
        self.mode
    }

    /// Consumes the view, returning the buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Quadlet 0 as stored (big-endian).
    pub fn stamp_raw(&self) -> u32 {
        let b = self.buffer.as_ref();
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    }

    /// The embedded cycle-time stamp (quadlet 0 masked with 0xFFFFFFF0) if its fields are in
    /// range. Only meaningful when FRAME_INFO enables it: otherwise these are pixels.
    pub fn cycle_time(&self) -> Option<CycleTime> {
        CycleTime::new_checked(self.stamp_raw() & STAMP_MASK)
    }

    /// The mosaic of sensor `n` (0..6, stacking order), row-major, 1616 bytes per row.
    ///
    /// # Panics
    /// If `n >= 6` or [`RawFrame::check_len`] would fail.
    pub fn sensor(&self, n: usize) -> &[u8] {
        assert!(n < SENSORS);
        let len = self.mode.sensor_len();
        &self.buffer.as_ref()[n * len..(n + 1) * len]
    }

    /// The frame bytes without container padding.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buffer.as_ref()[..self.mode.frame_len()]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> RawFrame<T> {
    /// The mosaic of sensor `n`, mutable.
    ///
    /// # Panics
    /// If `n >= 6` or [`RawFrame::check_len`] would fail.
    pub fn sensor_mut(&mut self, n: usize) -> &mut [u8] {
        assert!(n < SENSORS);
        let len = self.mode.sensor_len();
        &mut self.buffer.as_mut()[n * len..(n + 1) * len]
    }

    /// Overwrites quadlet 0 with a stamp, as the camera does with FRAME_INFO set.
    pub fn set_stamp_raw(&mut self, value: u32) {
        self.buffer.as_mut()[..4].copy_from_slice(&value.to_be_bytes());
    }
}

/// Emits a raw frame into `out` (cleared first) from six mosaics of the mode's size, then
/// stamps quadlet 0 if `stamp_raw` is given.
///
/// # Panics
/// If a mosaic is not exactly `mode.sensor_len()` bytes (a programming error of the caller).
pub fn emit_raw(
    mode: RawMode,
    sensors: &[&[u8]; SENSORS],
    stamp_raw: Option<u32>,
    out: &mut Vec<u8>,
) {
    out.clear();
    for s in sensors {
        assert_eq!(s.len(), mode.sensor_len(), "raw mosaic size");
        out.extend_from_slice(s);
    }
    if let Some(stamp) = stamp_raw {
        RawFrame::new_unchecked(&mut out[..], mode).set_stamp_raw(stamp);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ladybug::ErrorKind;

    #[test]
    fn raw_layout_stacks_six_sensors() {
        for mode in [RawMode::Full, RawMode::HalfHeight] {
            let mosaics: Vec<Vec<u8>> = (0..SENSORS)
                .map(|n| vec![n as u8 * 40; mode.sensor_len()])
                .collect();
            let refs: [&[u8]; SENSORS] = std::array::from_fn(|n| mosaics[n].as_slice());
            let mut out = Vec::new();
            let stamp = CycleTime::from_parts(5, 6, 0x20).unwrap();
            emit_raw(mode, &refs, Some(stamp.raw()), &mut out);
            assert_eq!(out.len(), mode.frame_len());
            let f = RawFrame::new_checked(&out[..], mode).unwrap();
            assert_eq!(f.cycle_time(), Some(stamp));
            for n in 1..SENSORS {
                assert_eq!(f.sensor(n), mosaics[n].as_slice());
                // LADYBUG3.md: sensor n at byte n * 1616 * height.
                assert_eq!(out[n * SENSOR_WIDTH * mode.height()], n as u8 * 40);
            }
            // The stamp replaced the first four pixels of sensor 0 only.
            assert_eq!(&f.sensor(0)[4..8], &[0, 0, 0, 0]);
        }
        assert_eq!(RawMode::Full.frame_len(), 1616 * 7392);
    }

    #[test]
    fn short_raw_buffers_are_truncated_errors() {
        let buf = vec![0u8; RawMode::HalfHeight.frame_len()];
        let e = RawFrame::new_checked(&buf[..], RawMode::Full).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Truncated);
        assert!(RawFrame::new_checked(&buf[..], RawMode::HalfHeight).is_ok());
        assert!(RawFrame::new_checked(&buf[..3], RawMode::HalfHeight).is_err());
    }
}
