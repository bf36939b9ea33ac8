//! How the live camera is to be set up for capture.

use std::time::Duration;

use super::Error;
use crate::ladybug::Mode;

/// JPEG quality control (JPEG_CTRL).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JpegQuality {
    /// The camera adapts the quality so that frames fit the buffer.
    Auto,
    /// A fixed quality, 1..=100 percent.
    Manual(u8),
}

/// Capture settings for [`Dc1394Source`](super::Dc1394Source) and `Camera::configure`
/// (see `camera.rs`). Limits are configuration (the config crate's `[camera]` table holds
/// them); the defaults match its defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureSettings {
    /// Which camera; `None` = the only Ladybug3 on the bus.
    pub guid: Option<u64>,
    /// Format7 video mode.
    pub mode: Mode,
    /// Frame rate to request through the FRAME_RATE feature, Hz; `None` leaves the camera's.
    pub frame_rate_hz: Option<f32>,
    /// JPEG quality in the JPEG modes.
    pub jpeg_quality: JpegQuality,
    /// JPEG_BUFFER_USAGE value 0..=127 (0..100 % of the container); `None` leaves it.
    pub jpeg_buffer_usage: Option<u8>,
    /// IMAGE_SELECTION enable bits (24-bit mask, see `info::image_selection_bit`); `None`
    /// leaves them.
    pub image_selection: Option<u32>,
    /// libdc1394 DMA ring size, frames.
    pub dma_buffers: u32,
    /// Isochronous packet size, bytes; `None` = the camera's recommendation.
    pub packet_size: Option<u32>,
    /// Format7 container height in the JPEG modes (caps the compressed bytes per frame, and
    /// so the frame rate); `None` = the mode's maximum.
    pub container_height: Option<u32>,
    /// Ask the camera to embed the cycle-time stamp (FRAME_INFO); without it host times come
    /// from libdc1394's own, coarser, frame timestamp.
    pub embed_cycle_time: bool,
    /// Longest wait for one frame before `next_frame` returns a timeout error.
    pub frame_timeout: Duration,
}

impl Default for CaptureSettings {
    fn default() -> Self {
        CaptureSettings {
            guid: None,
            mode: Mode::Jpeg,
            frame_rate_hz: Some(10.0),
            jpeg_quality: JpegQuality::Manual(80),
            jpeg_buffer_usage: None,
            image_selection: None,
            dma_buffers: 8,
            packet_size: None,
            container_height: None,
            embed_cycle_time: true,
            frame_timeout: Duration::from_secs(1),
        }
    }
}

impl CaptureSettings {
    /// Checks every value against its range before anything touches the camera.
    pub fn validate(&self) -> Result<(), Error> {
        let invalid = |name: &'static str, value: String, reason: &str| Error::InvalidSetting {
            name,
            value,
            reason: reason.to_owned(),
        };
        if let Some(hz) = self.frame_rate_hz {
            if !(hz > 0.0 && hz <= 30.0) {
                return Err(invalid(
                    "frame_rate_hz",
                    hz.to_string(),
                    "must be in (0, 30] Hz",
                ));
            }
        }
        if let JpegQuality::Manual(q) = self.jpeg_quality {
            if !(1..=100).contains(&q) {
                return Err(invalid(
                    "jpeg_quality",
                    q.to_string(),
                    "must be 1..=100 percent",
                ));
            }
        }
        if let Some(u) = self.jpeg_buffer_usage {
            if u > 0x7F {
                return Err(invalid(
                    "jpeg_buffer_usage",
                    u.to_string(),
                    "must be 0..=127",
                ));
            }
        }
        if let Some(sel) = self.image_selection {
            if sel & !super::info::reg::IMAGE_SELECTION_MASK != 0 {
                return Err(invalid(
                    "image_selection",
                    format!("{sel:#x}"),
                    "only the low 24 bits exist",
                ));
            }
        }
        if !(1..=64).contains(&self.dma_buffers) {
            return Err(invalid(
                "dma_buffers",
                self.dma_buffers.to_string(),
                "must be 1..=64",
            ));
        }
        if self.frame_timeout.is_zero() || self.frame_timeout > Duration::from_secs(3600) {
            return Err(invalid(
                "frame_timeout",
                format!("{:?}", self.frame_timeout),
                "must be more than 0 and at most an hour",
            ));
        }
        if self.packet_size == Some(0) {
            return Err(invalid(
                "packet_size",
                "0".into(),
                "must be positive (or unset for the recommendation)",
            ));
        }
        if self.container_height == Some(0) {
            return Err(invalid(
                "container_height",
                "0".into(),
                "must be positive (or unset for the maximum)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_ranges_are_enforced() {
        CaptureSettings::default().validate().unwrap();
        let bad = [
            CaptureSettings {
                frame_rate_hz: Some(0.0),
                ..Default::default()
            },
            CaptureSettings {
                frame_rate_hz: Some(f32::NAN),
                ..Default::default()
            },
            CaptureSettings {
                jpeg_quality: JpegQuality::Manual(0),
                ..Default::default()
            },
            CaptureSettings {
                jpeg_quality: JpegQuality::Manual(101),
                ..Default::default()
            },
            CaptureSettings {
                jpeg_buffer_usage: Some(128),
                ..Default::default()
            },
            CaptureSettings {
                image_selection: Some(1 << 24),
                ..Default::default()
            },
            CaptureSettings {
                dma_buffers: 0,
                ..Default::default()
            },
            CaptureSettings {
                frame_timeout: Duration::ZERO,
                ..Default::default()
            },
            CaptureSettings {
                packet_size: Some(0),
                ..Default::default()
            },
        ];
        for s in bad {
            let e = s.validate().unwrap_err();
            assert!(matches!(e, Error::InvalidSetting { .. }), "{e}");
        }
    }
}
