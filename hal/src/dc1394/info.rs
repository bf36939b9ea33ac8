//! What the driver reports about cameras, and the Ladybug-specific control registers with
//! their bit layouts. Plain data: compiled with or without libdc1394.
//!
//! Register offsets are from the IIDC command base (`dc1394_get_control_registers`). Bit
//! numbers in the vendor note (TAN2008014, "Control and Status Registers Unique to Ladybug2
//! and Ladybug3 Cameras") count IIDC-style from the most significant bit: bit 0 = `1 << 31`,
//! bit 31 = `1 << 0`.

use std::fmt;

use crate::ladybug::{Mode, PLANES, SENSORS};

use super::settings::JpegQuality;

/// Ladybug3 control register offsets.
pub mod reg {
    /// FRAME_INFO: what the camera embeds in the first quadlets of each image.
    pub const FRAME_INFO: u64 = 0x12F8;
    /// JPEG_CTRL: JPEG quality and its auto/manual control.
    pub const JPEG_CTRL: u64 = 0x1E80;
    /// JPEG_BUFFER_USAGE: share of the Format7 container the JPEG data may fill.
    pub const JPEG_BUFFER_USAGE: u64 = 0x1E84;
    /// IMAGE_SELECTION: one enable bit per sensor and Bayer channel.
    pub const IMAGE_SELECTION: u64 = 0x1E88;
    /// Serial number of the base unit.
    pub const SERIAL_BASE: u64 = 0x1F20;
    /// Serial number of the head.
    pub const SERIAL_HEAD: u64 = 0x1F80;

    /// Presence_Inq (bit 0) of the Ladybug registers.
    pub const PRESENCE: u32 = 1 << 31;
    /// JPEG_CTRL ON_OFF (bit 6): JPEG compression in Format7 modes 0-3; ignored in 6 and 7.
    pub const JPEG_ON_OFF: u32 = 1 << 25;
    /// JPEG_CTRL A_M_Mode (bit 7): 1 = automatic quality control.
    pub const JPEG_AUTO: u32 = 1 << 24;
    /// JPEG_CTRL value (bits 24-31): quality 1..100 percent (0 = 60 %).
    pub const JPEG_QUALITY: u32 = 0xFF;
    /// JPEG_BUFFER_USAGE value (bits 25-31): 0..0x7F = 0..100 % (0 = the camera's default).
    pub const BUFFER_USAGE: u32 = 0x7F;
    /// IMAGE_SELECTION Image_En (bits 8-31).
    pub const IMAGE_SELECTION_MASK: u32 = 0x00FF_FFFF;
    /// FRAME_INFO timestamp bit (IIDC bit 31, LADYBUG3.md's "bit 0"): embed the cycle-time
    /// stamp in the first quadlet.
    pub const FRAME_INFO_TIMESTAMP: u32 = 1 << 0;
}

/// The IMAGE_SELECTION bit of sensor `cam`, Bayer channel `k` (the note's numbering: bit 8 is
/// camera 0 channel 0, then channel-minor). Whether the note's "camera n" is libdc1394's
/// `cam` n is not documented; truthcart only uses all-on or all-off patterns per sensor.
///
/// # Panics
/// If `cam >= 6` or `k >= 4`.
pub const fn image_selection_bit(cam: usize, k: usize) -> u32 {
    assert!(cam < SENSORS && k < PLANES);
    1 << (23 - (cam * PLANES + k))
}

/// The JPEG_CTRL value to write for `quality`, keeping the bits this driver does not own.
pub const fn jpeg_ctrl_value(current: u32, quality: JpegQuality) -> u32 {
    let keep = current & !(reg::JPEG_AUTO | reg::JPEG_QUALITY | reg::PRESENCE);
    match quality {
        JpegQuality::Auto => keep | reg::JPEG_AUTO | (current & reg::JPEG_QUALITY),
        JpegQuality::Manual(q) => keep | q as u32,
    }
}

/// The FRAME_INFO value that embeds (or stops embedding) the cycle-time stamp.
pub const fn frame_info_value(current: u32, embed_stamp: bool) -> u32 {
    let keep = current & !reg::PRESENCE;
    if embed_stamp {
        keep | reg::FRAME_INFO_TIMESTAMP
    } else {
        keep & !reg::FRAME_INFO_TIMESTAMP
    }
}

/// One camera found on the bus by enumeration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraId {
    /// 64-bit IEEE-1394 GUID.
    pub guid: u64,
    /// IIDC unit number within the node.
    pub unit: u16,
}

/// What libdc1394 knows about an opened camera (`dc1394camera_t`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraDescription {
    /// 64-bit IEEE-1394 GUID.
    pub guid: u64,
    /// IIDC unit number.
    pub unit: i32,
    /// Vendor name from the config ROM.
    pub vendor: String,
    /// Model name ("Ladybug3 LD3-20S4C").
    pub model: String,
    /// Vendor id.
    pub vendor_id: u32,
    /// Model id.
    pub model_id: u32,
    /// Whether the camera speaks IEEE-1394b (needed for S800).
    pub bmode_capable: bool,
}

impl CameraDescription {
    /// True for a Ladybug3 head ("Ladybug3 ..." model strings).
    pub fn is_ladybug3(&self) -> bool {
        self.model.starts_with("Ladybug3")
    }
}

/// A Format7 mode as the camera describes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Format7ModeInfo {
    /// Format7 mode number 0..7.
    pub index: u8,
    /// Largest image (container) width.
    pub max_width: u32,
    /// Largest image (container) height.
    pub max_height: u32,
    /// The colour coding (`dc1394color_coding_t`).
    pub color_coding: u32,
    /// Packet size granularity, bytes.
    pub packet_unit_bytes: u32,
    /// Largest packet, bytes.
    pub packet_max_bytes: u32,
}

/// How a capture was set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Format7Setup {
    /// The mode.
    pub mode: Mode,
    /// Container width.
    pub width: u32,
    /// Container height (in the JPEG modes only a cap on the compressed bytes).
    pub height: u32,
    /// Isochronous packet size, bytes.
    pub packet_size: u32,
    /// Bytes per frame buffer (`frame->total_bytes`): the largest frame the camera sends.
    pub total_bytes: u64,
    /// Whether the camera embeds the cycle-time stamp (FRAME_INFO present and set).
    pub stamp_embedded: bool,
}

/// The Ladybug-specific registers, as read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LadybugRegisters {
    /// JPEG_CTRL (0x1E80).
    pub jpeg_ctrl: u32,
    /// JPEG_BUFFER_USAGE (0x1E84).
    pub jpeg_buffer_usage: u32,
    /// IMAGE_SELECTION (0x1E88).
    pub image_selection: u32,
    /// FRAME_INFO (0x12F8).
    pub frame_info: u32,
    /// Base unit serial (0x1F20).
    pub serial_base: u32,
    /// Head serial (0x1F80).
    pub serial_head: u32,
}

impl LadybugRegisters {
    /// JPEG quality, percent (0 means the camera uses 60 %).
    pub const fn jpeg_quality(&self) -> u8 {
        (self.jpeg_ctrl & reg::JPEG_QUALITY) as u8
    }

    /// True if the camera controls the JPEG quality itself.
    pub const fn jpeg_auto(&self) -> bool {
        self.jpeg_ctrl & reg::JPEG_AUTO != 0
    }

    /// JPEG buffer usage, percent of the container (0 = the camera's default).
    pub const fn jpeg_buffer_usage_percent(&self) -> u32 {
        (self.jpeg_buffer_usage & reg::BUFFER_USAGE) * 100 / reg::BUFFER_USAGE
    }

    /// Whether sensor `cam`, Bayer channel `k` is transmitted.
    pub const fn is_selected(&self, cam: usize, k: usize) -> bool {
        self.image_selection & image_selection_bit(cam, k) != 0
    }

    /// Whether frames carry the cycle-time stamp.
    pub const fn stamp_embedded(&self) -> bool {
        self.frame_info & reg::PRESENCE != 0 && self.frame_info & reg::FRAME_INFO_TIMESTAMP != 0
    }
}

impl fmt::Display for LadybugRegisters {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "JPEG_CTRL         0x1E80 = {:#010x}  (quality {} %, {})",
            self.jpeg_ctrl,
            self.jpeg_quality(),
            if self.jpeg_auto() { "auto" } else { "manual" }
        )?;
        writeln!(
            f,
            "JPEG_BUFFER_USAGE 0x1E84 = {:#010x}  ({} %)",
            self.jpeg_buffer_usage,
            self.jpeg_buffer_usage_percent()
        )?;
        let selected = (0..SENSORS * PLANES)
            .filter(|i| self.image_selection & (1 << (23 - i)) != 0)
            .count();
        writeln!(
            f,
            "IMAGE_SELECTION   0x1E88 = {:#010x}  ({selected} of 24 planes)",
            self.image_selection
        )?;
        writeln!(
            f,
            "FRAME_INFO        0x12F8 = {:#010x}  (cycle-time stamp {})",
            self.frame_info,
            if self.stamp_embedded() {
                "embedded"
            } else {
                "off"
            }
        )?;
        writeln!(f, "serial (base)     0x1F20 = {}", self.serial_base)?;
        write!(f, "serial (head)     0x1F80 = {}", self.serial_head)
    }
}

/// Everything `truthcart camera info` shows. Items that could not be read are errors in
/// place, so that one unreadable register does not hide the rest.
#[derive(Debug)]
pub struct CameraReport {
    /// Identity.
    pub description: CameraDescription,
    /// Every video mode the camera lists (`dc1394video_mode_t` values).
    pub video_modes: Result<Vec<u32>, super::Error>,
    /// Each Format7 mode it lists.
    pub format7: Vec<Result<Format7ModeInfo, super::Error>>,
    /// The Ladybug registers.
    pub registers: Result<LadybugRegisters, super::Error>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn register_bits_follow_the_vendor_note() {
        // Camera 0 channel 0 is IIDC bit 8, camera 5 channel 3 is bit 31 (the LSB).
        assert_eq!(image_selection_bit(0, 0), 1 << 23);
        assert_eq!(image_selection_bit(5, 3), 1);
        let all: u32 = (0..6)
            .flat_map(|c| (0..4).map(move |k| image_selection_bit(c, k)))
            .fold(0, |a, b| a | b);
        assert_eq!(all, reg::IMAGE_SELECTION_MASK);

        let current = reg::PRESENCE | reg::JPEG_AUTO | 0x3C; // auto, 60 %
        let manual = jpeg_ctrl_value(current, JpegQuality::Manual(85));
        assert_eq!(manual, 85);
        let regs = LadybugRegisters {
            jpeg_ctrl: manual | reg::PRESENCE,
            ..Default::default()
        };
        assert_eq!((regs.jpeg_quality(), regs.jpeg_auto()), (85, false));
        let auto = jpeg_ctrl_value(manual, JpegQuality::Auto);
        assert_eq!(auto, reg::JPEG_AUTO | 85);

        assert_eq!(frame_info_value(reg::PRESENCE | 0x40, true), 0x41);
        assert_eq!(frame_info_value(reg::PRESENCE | 0x41, false), 0x40);
        let fi = LadybugRegisters {
            frame_info: reg::PRESENCE | 1,
            ..Default::default()
        };
        assert!(fi.stamp_embedded());
        assert!(!LadybugRegisters {
            frame_info: 1,
            ..Default::default()
        }
        .stamp_embedded());

        let usage = LadybugRegisters {
            jpeg_buffer_usage: reg::PRESENCE | 0x7F,
            ..Default::default()
        };
        assert_eq!(usage.jpeg_buffer_usage_percent(), 100);
        let shown = LadybugRegisters {
            image_selection: reg::PRESENCE | reg::IMAGE_SELECTION_MASK,
            ..regs
        }
        .to_string();
        assert!(shown.contains("24 of 24 planes"), "{shown}");
    }
}
