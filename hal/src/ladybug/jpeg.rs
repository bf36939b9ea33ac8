//! Just enough of the JPEG (ITU T.81) marker syntax to check a Bayer plane and read its size
//! without decoding it: the start-of-image marker, then marker segments up to the first
//! start-of-frame (SOFn), whose header holds the sample precision, height, width and number
//! of components. Decoding itself happens in the fusion crate, off the acquisition path.

/// The start-of-image marker every JPEG begins with.
pub const SOI: [u8; 2] = [0xFF, 0xD8];

/// What a JPEG's frame header says about the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JpegInfo {
    /// Image width, pixels.
    pub width: u16,
    /// Image height, pixels.
    pub height: u16,
    /// Colour components (1 for the Ladybug's grayscale Bayer planes).
    pub components: u8,
    /// Bits per sample (8 on the Ladybug3).
    pub precision: u8,
}

/// Why bytes are not a JPEG whose frame header can be read, with the byte offset (relative to
/// the start of the JPEG) where reading stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum JpegError {
    /// The data does not begin with FF D8 FF.
    #[error("no JPEG start-of-image marker (FF D8 FF)")]
    NoStartOfImage,
    /// A marker segment runs past the end of the data.
    #[error("JPEG data ends inside the marker segment at byte {at}")]
    Truncated {
        /// Offset of the segment.
        at: usize,
    },
    /// A byte that should start a marker is not 0xFF.
    #[error("expected a JPEG marker at byte {at}, found {byte:#04x}")]
    NotAMarker {
        /// Offset of the byte.
        at: usize,
        /// The byte found.
        byte: u8,
    },
    /// A segment length shorter than its own length field.
    #[error("JPEG marker segment at byte {at} has impossible length {len}")]
    BadSegmentLength {
        /// Offset of the segment.
        at: usize,
        /// The length read.
        len: u16,
    },
    /// Scan data or the end of image came before any frame header.
    #[error("JPEG has no frame header (SOFn) before byte {at}")]
    NoFrameHeader {
        /// Offset where the search stopped.
        at: usize,
    },
    /// A frame header with a zero width or height or no components.
    #[error("JPEG frame header at byte {at} describes an empty image ({width}x{height}, {components} components)")]
    EmptyImage {
        /// Offset of the SOF segment.
        at: usize,
        /// Width read.
        width: u16,
        /// Height read.
        height: u16,
        /// Components read.
        components: u8,
    },
}

/// True if `data` begins like a JPEG (FF D8 FF): the cheap check done on every plane of every
/// frame on the capture path.
pub fn starts_like_jpeg(data: &[u8]) -> bool {
    data.len() >= 3 && data[0] == 0xFF && data[1] == 0xD8 && data[2] == 0xFF
}

/// Reads the frame header of the JPEG in `data`, walking marker segments from the start.
/// Never panics; every length is checked against `data`.
pub fn probe(data: &[u8]) -> Result<JpegInfo, JpegError> {
    if !starts_like_jpeg(data) {
        return Err(JpegError::NoStartOfImage);
    }
    let mut at = 2;
    loop {
        let byte = *data.get(at).ok_or(JpegError::NoFrameHeader { at })?;
        if byte != 0xFF {
            return Err(JpegError::NotAMarker { at, byte });
        }
        // Any number of 0xFF fill bytes may precede a marker code.
        let mut code_at = at + 1;
        while data.get(code_at) == Some(&0xFF) {
            code_at += 1;
        }
        let code = *data.get(code_at).ok_or(JpegError::Truncated { at })?;
        match code {
            // Standalone markers: TEM and RSTn carry no length.
            0x01 | 0xD0..=0xD7 => {
                at = code_at + 1;
                continue;
            }
            // Start of scan or end of image before any frame header.
            0xDA | 0xD9 => return Err(JpegError::NoFrameHeader { at }),
            _ => {}
        }
        let len_bytes = data
            .get(code_at + 1..code_at + 3)
            .ok_or(JpegError::Truncated { at })?;
        let len = u16::from_be_bytes([len_bytes[0], len_bytes[1]]);
        if len < 2 {
            return Err(JpegError::BadSegmentLength { at, len });
        }
        let body_start = code_at + 3;
        let body_end = code_at + 1 + len as usize;
        let body = data
            .get(body_start..body_end)
            .ok_or(JpegError::Truncated { at })?;
        // SOF0..SOF15, except DHT (C4), JPG (C8) and DAC (CC), which share the range.
        if (0xC0..=0xCF).contains(&code) && !matches!(code, 0xC4 | 0xC8 | 0xCC) {
            if body.len() < 6 {
                return Err(JpegError::BadSegmentLength { at, len });
            }
            let info = JpegInfo {
                precision: body[0],
                height: u16::from_be_bytes([body[1], body[2]]),
                width: u16::from_be_bytes([body[3], body[4]]),
                components: body[5],
            };
            if info.width == 0 || info.height == 0 || info.components == 0 {
                return Err(JpegError::EmptyImage {
                    at,
                    width: info.width,
                    height: info.height,
                    components: info.components,
                });
            }
            return Ok(info);
        }
        at = body_end;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A syntactically valid baseline grayscale JPEG header (SOI, APP0 JFIF, SOF0, SOS
    /// marker) of the given size followed by `payload` "entropy-coded" bytes and EOI. Not
    /// decodable: the tables are missing; enough for layout tests.
    pub(crate) fn fake_jpeg(width: u16, height: u16, payload: usize) -> Vec<u8> {
        let mut j = vec![0xFF, 0xD8];
        j.extend_from_slice(&[0xFF, 0xE0, 0x00, 0x10]);
        j.extend_from_slice(b"JFIF\0");
        j.extend_from_slice(&[1, 1, 0, 0, 1, 0, 1, 0, 0]);
        j.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x0B, 8]);
        j.extend_from_slice(&height.to_be_bytes());
        j.extend_from_slice(&width.to_be_bytes());
        j.extend_from_slice(&[1, 1, 0x11, 0]);
        j.extend_from_slice(&[0xFF, 0xDA, 0x00, 0x08, 1, 1, 0, 0, 0x3F, 0]);
        j.extend((0..payload).map(|i| (i % 251) as u8 & 0x7F));
        j.extend_from_slice(&[0xFF, 0xD9]);
        j
    }

    #[test]
    fn probe_reads_the_frame_header() {
        let j = fake_jpeg(808, 616, 100);
        assert_eq!(
            probe(&j),
            Ok(JpegInfo {
                width: 808,
                height: 616,
                components: 1,
                precision: 8
            })
        );
    }

    #[test]
    fn probe_rejects_damage_without_panicking() {
        assert_eq!(probe(&[]), Err(JpegError::NoStartOfImage));
        assert_eq!(probe(&[0xFF, 0xD8, 0x00]), Err(JpegError::NoStartOfImage));
        let j = fake_jpeg(808, 616, 10);
        // Every truncation is an error, never a panic.
        // The frame header ends at byte 33: every cut before it is an error, never a panic.
        for cut in 0..33 {
            assert!(probe(&j[..cut]).is_err(), "cut {cut}");
        }
        // A segment length of 1.
        let mut bad = j.clone();
        bad[5] = 1;
        bad[4] = 0;
        assert!(matches!(
            probe(&bad),
            Err(JpegError::BadSegmentLength { .. })
        ));
        // No SOF before SOS.
        let mut no_sof = j[..20].to_vec();
        no_sof.extend_from_slice(&[0xFF, 0xDA, 0x00, 0x02]);
        assert!(matches!(
            probe(&no_sof),
            Err(JpegError::NoFrameHeader { .. })
        ));
        // A zero-size image.
        let z = fake_jpeg(0, 616, 1);
        assert!(matches!(probe(&z), Err(JpegError::EmptyImage { .. })));
        // Garbage after the SOI.
        let mut g = vec![0xFF, 0xD8, 0xFF, 0x12];
        g.extend_from_slice(&[0x42; 64]);
        assert!(probe(&g).is_err());
    }
}
