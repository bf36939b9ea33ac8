//! Ladybug3 frames to sensor images: the four grayscale JPEG Bayer planes of a sensor are
//! decoded (OpenCV imgcodecs), interleaved back into the 1616x1232 (or 1616x616) Bayer
//! mosaic, and demosaiced to BGR (`COLOR_Bayer*2BGR`). Raw-mode frames skip the JPEG step.
//!
//! This runs in fusion and tools, never on the acquisition hot path: a full six-sensor frame
//! costs tens of milliseconds (see BENCHMARKS.md), and markers need only the sensor that faces
//! them.
//!
//! Numbering, parameterised because the open sources disagree ([`DecodeParams`]):
//! - truthcart sensor `s` is at buffer position `buffer_index[s]`, the `cam` of libdc1394's
//!   `examples/ladybug.c` (table entry `0x340 + (5 - cam) * 32 + (3 - k) * 8`); default
//!   identity, i.e. libdc1394's example numbering. Raw frames use the same position as the
//!   index of the stacked mosaic (an assumption: nothing documents the two orders as equal).
//! - libdc1394 plane `k` fills mosaic cell `(k / 2, k % 2)` of every 2x2 block (row, column):
//!   k = 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right. This is how an open-source
//!   Ladybug3 reader reassembles the planes (it reads the table in storage order and puts its
//!   last entry, libdc1394's k = 0, top-left). It is fixed here; the colour layout of the
//!   resulting mosaic is [`DecodeParams::bayer`] (default RGGB, the ROS driver's reading).

use hal::ladybug::frame::Frame;
use hal::ladybug::raw::RawFrame;
pub use hal::ladybug::BayerPattern;
use hal::ladybug::{ErrorKind, FrameError, Mode, PLANES, SENSORS};
use opencv::core::{Mat, Scalar, CV_8UC1};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

/// The OpenCV conversion code from a mosaic of `pattern` to BGR (OpenCV 4's standard-named
/// aliases).
pub const fn bgr_conversion_code(pattern: BayerPattern) -> i32 {
    match pattern {
        BayerPattern::Rggb => imgproc::COLOR_BayerRGGB2BGR,
        BayerPattern::Grbg => imgproc::COLOR_BayerGRBG2BGR,
        BayerPattern::Gbrg => imgproc::COLOR_BayerGBRG2BGR,
        BayerPattern::Bggr => imgproc::COLOR_BayerBGGR2BGR,
    }
}

/// The `cvtColor` code that turns a mosaic with `pattern` into a grey image.
pub const fn gray_conversion_code(pattern: BayerPattern) -> i32 {
    match pattern {
        BayerPattern::Rggb => imgproc::COLOR_BayerRGGB2GRAY,
        BayerPattern::Grbg => imgproc::COLOR_BayerGRBG2GRAY,
        BayerPattern::Gbrg => imgproc::COLOR_BayerGBRG2GRAY,
        BayerPattern::Bggr => imgproc::COLOR_BayerBGGR2GRAY,
    }
}

/// The mosaic cell (row, column) within each 2x2 block that libdc1394 plane `k` fills.
pub const fn plane_cell(k: usize) -> (usize, usize) {
    (k / 2, k % 2)
}

/// The numbering and colour layout decoding needs (held in configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeParams {
    /// `buffer_index[s]` = buffer position (libdc1394 `cam`) of truthcart sensor `s`.
    pub buffer_index: [u8; SENSORS],
    /// Colour layout of the reassembled mosaic.
    pub bayer: BayerPattern,
    /// Size of every JPEG plane (width, height) when it is not the mode's (a simulated run
    /// rendered at a reduced resolution, `sim run --resolution`); `None` = the mode's size,
    /// which is all a real Ladybug3 sends.
    pub plane_size: Option<(usize, usize)>,
}

impl DecodeParams {
    /// How to decode the frames of a camera configured as `camera`: its buffer order and
    /// Bayer layout, and for a reduced-resolution simulated run (sensor images smaller than
    /// the Ladybug3's 1616x1232) the plane size its images have.
    pub fn configured(camera: &config::camera::CameraConfig) -> DecodeParams {
        let s0 = camera.sensors.get(config::camera::SensorId::S0);
        let (w, h) = (s0.width as usize, s0.height as usize);
        DecodeParams {
            buffer_index: camera.sensor_buffer_index,
            bayer: rig::bayer_pattern(camera.bayer_order),
            plane_size: ((w, h) != (hal::ladybug::SENSOR_WIDTH, hal::ladybug::SENSOR_HEIGHT))
                .then_some((w / 2, h / 2)),
        }
    }
}

impl Default for DecodeParams {
    /// libdc1394's example numbering, RGGB.
    fn default() -> Self {
        DecodeParams {
            buffer_index: [0, 1, 2, 3, 4, 5],
            bayer: BayerPattern::Rggb,
            plane_size: None,
        }
    }
}

impl DecodeParams {
    /// Checks that `buffer_index` is a permutation of 0..6.
    pub fn validate(&self) -> Result<(), DecodeError> {
        let mut seen = [false; SENSORS];
        for &b in &self.buffer_index {
            let Some(slot) = seen.get_mut(b as usize) else {
                return Err(DecodeError::Params(format!(
                    "buffer index {b} is not 0..5: {:?}",
                    self.buffer_index
                )));
            };
            if *slot {
                return Err(DecodeError::Params(format!(
                    "buffer index {b} used twice: {:?}",
                    self.buffer_index
                )));
            }
            *slot = true;
        }
        Ok(())
    }

    /// The buffer position of sensor `sensor`.
    pub fn cam(&self, sensor: usize) -> Result<usize, DecodeError> {
        self.buffer_index
            .get(sensor)
            .map(|&c| c as usize)
            .ok_or(DecodeError::NoSuchSensor { sensor })
    }
}

/// Why a sensor image could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// The frame's byte layout is invalid.
    #[error("{0}")]
    Frame(#[from] FrameError),
    /// A plane of the sensor is absent (size 0: not selected for transmission).
    #[error(
        "sensor s{sensor} (buffer position {cam}): Bayer plane {plane} is absent from the frame"
    )]
    MissingPlane {
        /// truthcart sensor.
        sensor: usize,
        /// Buffer position.
        cam: usize,
        /// libdc1394 plane.
        plane: usize,
    },
    /// A plane the JPEG decoder rejects.
    #[error(
        "sensor s{sensor} (buffer position {cam}) Bayer plane {plane}: corrupt JPEG data: {reason}"
    )]
    CorruptJpeg {
        /// truthcart sensor.
        sensor: usize,
        /// Buffer position.
        cam: usize,
        /// libdc1394 plane.
        plane: usize,
        /// What the decoder said.
        reason: String,
    },
    /// A plane of the wrong size for the mode.
    #[error(
        "sensor s{sensor} Bayer plane {plane} decodes to {width}x{height} ({channels} channels), \
         expected {expected_width}x{expected_height} grayscale for {mode}"
    )]
    PlaneSize {
        /// truthcart sensor.
        sensor: usize,
        /// libdc1394 plane.
        plane: usize,
        /// Decoded width.
        width: i32,
        /// Decoded height.
        height: i32,
        /// Decoded channels.
        channels: i32,
        /// Expected width.
        expected_width: usize,
        /// Expected height.
        expected_height: usize,
        /// The mode.
        mode: Mode,
    },
    /// A sensor index beyond s5.
    #[error("no sensor s{sensor}: the Ladybug3 has s0..s5")]
    NoSuchSensor {
        /// The index asked for.
        sensor: usize,
    },
    /// Invalid [`DecodeParams`] or image arguments.
    #[error("invalid decode parameters: {0}")]
    Params(String),
    /// OpenCV failed.
    #[error("OpenCV {op}: {source}")]
    OpenCv {
        /// The operation.
        op: &'static str,
        /// OpenCV's error.
        source: opencv::Error,
    },
}

impl DecodeError {
    /// The kind of error, for counting alongside the HAL's frame errors.
    pub fn kind(&self) -> ErrorKind {
        match self {
            DecodeError::Frame(e) => e.kind(),
            DecodeError::MissingPlane { .. } => ErrorKind::MissingPlane,
            DecodeError::CorruptJpeg { .. } | DecodeError::PlaneSize { .. } => {
                ErrorKind::CorruptJpeg
            }
            DecodeError::NoSuchSensor { .. }
            | DecodeError::Params(_)
            | DecodeError::OpenCv { .. } => ErrorKind::Decode,
        }
    }
}

/// Attaches an operation name to OpenCV errors.
pub(crate) trait CvContext<T> {
    fn cv(self, op: &'static str) -> Result<T, DecodeError>;
}

impl<T> CvContext<T> for opencv::Result<T> {
    fn cv(self, op: &'static str) -> Result<T, DecodeError> {
        self.map_err(|source| DecodeError::OpenCv { op, source })
    }
}

/// Makes `m` a `rows` x `cols` single-channel 8-bit image, reusing its memory when it already
/// is one.
pub(crate) fn ensure_gray(m: &mut Mat, rows: usize, cols: usize) -> Result<(), DecodeError> {
    if m.rows() as usize != rows
        || m.cols() as usize != cols
        || m.typ() != CV_8UC1
        || !m.is_continuous()
    {
        *m = Mat::new_rows_cols_with_default(rows as i32, cols as i32, CV_8UC1, Scalar::all(0.0))
            .cv("Mat::new")?;
    }
    Ok(())
}

/// Interleaves four planes (libdc1394 order) into a mosaic twice their width and height.
pub fn interleave_planes(planes: &[Mat; PLANES], mosaic: &mut Mat) -> Result<(), DecodeError> {
    let (pw, ph) = (planes[0].cols() as usize, planes[0].rows() as usize);
    for (k, p) in planes.iter().enumerate() {
        if p.cols() as usize != pw
            || p.rows() as usize != ph
            || p.typ() != CV_8UC1
            || !p.is_continuous()
        {
            return Err(DecodeError::Params(format!(
                "plane {k} differs from plane 0 ({pw}x{ph} 8-bit)"
            )));
        }
    }
    let (w, h) = (2 * pw, 2 * ph);
    ensure_gray(mosaic, h, w)?;
    // cell_plane[r][c] = the plane filling cell (r, c).
    let mut cell_plane = [[0usize; 2]; 2];
    for k in 0..PLANES {
        let (r, c) = plane_cell(k);
        cell_plane[r][c] = k;
    }
    let data: Vec<&[u8]> = planes
        .iter()
        .map(|p| p.data_bytes())
        .collect::<Result<_, _>>()
        .cv("Mat::data_bytes")?;
    let out = mosaic.data_bytes_mut().cv("Mat::data_bytes_mut")?;
    for (i, rows) in out.chunks_exact_mut(2 * w).enumerate() {
        let (top, bottom) = rows.split_at_mut(w);
        for (r, row) in [top, bottom].into_iter().enumerate() {
            let left = &data[cell_plane[r][0]][i * pw..(i + 1) * pw];
            let right = &data[cell_plane[r][1]][i * pw..(i + 1) * pw];
            for ((px, &a), &b) in row.chunks_exact_mut(2).zip(left).zip(right) {
                px[0] = a;
                px[1] = b;
            }
        }
    }
    Ok(())
}

/// Decodes frames sensor by sensor, reusing its plane and mosaic buffers between calls.
pub struct Decoder {
    params: DecodeParams,
    planes: [Mat; PLANES],
    mosaic: Mat,
}

impl Decoder {
    /// A decoder with the given numbering and colour layout.
    pub fn new(params: DecodeParams) -> Result<Decoder, DecodeError> {
        params.validate()?;
        Ok(Decoder {
            params,
            planes: Default::default(),
            mosaic: Mat::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &DecodeParams {
        &self.params
    }

    /// Decodes sensor `sensor`'s four JPEG planes of a validated frame into the decoder's
    /// plane buffers, checking each plane's size against `mode`.
    fn decode_planes(
        &mut self,
        frame: &Frame<&[u8]>,
        mode: Mode,
        sensor: usize,
    ) -> Result<(), DecodeError> {
        let cam = self.params.cam(sensor)?;
        let (ew, eh) = self.params.plane_size.unwrap_or(mode.plane_size());
        for (k, dst) in self.planes.iter_mut().enumerate() {
            let jpeg = frame.plane(cam, k).ok_or(DecodeError::MissingPlane {
                sensor,
                cam,
                plane: k,
            })?;
            let buf = Mat::from_slice(jpeg).cv("Mat::from_slice")?;
            let corrupt = |reason: String| DecodeError::CorruptJpeg {
                sensor,
                cam,
                plane: k,
                reason,
            };
            // A fresh Mat per plane: imdecode leaves a reused destination untouched when it
            // fails, which would pass the previous frame's plane off as this one.
            match imgcodecs::imdecode(&buf, imgcodecs::IMREAD_GRAYSCALE) {
                Ok(m) if m.empty() => {
                    return Err(corrupt("the JPEG decoder produced no image".into()))
                }
                Ok(m) => *dst = m,
                Err(e) => return Err(corrupt(e.to_string())),
            }
            if dst.cols() as usize != ew || dst.rows() as usize != eh || dst.typ() != CV_8UC1 {
                return Err(DecodeError::PlaneSize {
                    sensor,
                    plane: k,
                    width: dst.cols(),
                    height: dst.rows(),
                    channels: dst.channels(),
                    expected_width: ew,
                    expected_height: eh,
                    mode,
                });
            }
        }
        Ok(())
    }

    /// Sensor `sensor`'s Bayer mosaic (1616 wide, `mode.image_height()` high, 8-bit) from a
    /// camera buffer in `mode`. The frame is validated first.
    pub fn mosaic(&mut self, bytes: &[u8], mode: Mode, sensor: usize) -> Result<&Mat, DecodeError> {
        let cam = self.params.cam(sensor)?;
        match mode.raw() {
            None => {
                let frame = Frame::new_checked(bytes)?;
                self.decode_planes(&frame, mode, sensor)?;
                interleave_planes(&self.planes, &mut self.mosaic)?;
            }
            Some(raw) => {
                let frame = RawFrame::new_checked(bytes, raw)?;
                ensure_gray(&mut self.mosaic, raw.height(), hal::ladybug::SENSOR_WIDTH)?;
                self.mosaic
                    .data_bytes_mut()
                    .cv("Mat::data_bytes_mut")?
                    .copy_from_slice(frame.sensor(cam));
            }
        }
        Ok(&self.mosaic)
    }

    /// Sensor `sensor`'s colour image (BGR, 8-bit, 3 channels) from a camera buffer in `mode`.
    pub fn bgr(
        &mut self,
        bytes: &[u8],
        mode: Mode,
        sensor: usize,
        out: &mut Mat,
    ) -> Result<(), DecodeError> {
        let code = bgr_conversion_code(self.params.bayer);
        let mosaic = self.mosaic(bytes, mode, sensor)?;
        imgproc::cvt_color(mosaic, out, code, 0).cv("cvtColor(Bayer -> BGR)")
    }
}

/// Encodes an image as JPEG (`imencode(".jpg")`) at `quality` percent.
pub fn encode_jpeg(image: &Mat, quality: u8) -> Result<Vec<u8>, DecodeError> {
    let mut buf = opencv::core::Vector::<u8>::new();
    let params = opencv::core::Vector::<i32>::from_slice(&[
        imgcodecs::IMWRITE_JPEG_QUALITY,
        quality.clamp(1, 100) as i32,
    ]);
    let ok = imgcodecs::imencode(".jpg", image, &mut buf, &params).cv("imencode(.jpg)")?;
    if !ok {
        return Err(DecodeError::Params("imencode refused the image".into()));
    }
    Ok(buf.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_name_their_channels() {
        assert_eq!(BayerPattern::Rggb.channel_at(0, 0), 2);
        assert_eq!(BayerPattern::Rggb.channel_at(1, 1), 0);
        assert_eq!(BayerPattern::Bggr.channel_at(0, 0), 0);
        assert_eq!(BayerPattern::Grbg.channel_at(0, 1), 2);
        assert_eq!(BayerPattern::Gbrg.channel_at(1, 0), 2);
        for p in BayerPattern::ALL {
            assert_eq!(p.as_str().parse::<BayerPattern>(), Ok(p));
            // Two greens per cell.
            let greens = (0..2)
                .flat_map(|r| (0..2).map(move |c| (r, c)))
                .filter(|&(r, c)| p.channel_at(r, c) == 1);
            assert_eq!(greens.count(), 2);
        }
        assert!("rgb".parse::<BayerPattern>().is_err());
    }

    #[test]
    fn params_must_be_a_permutation() {
        DecodeParams::default().validate().unwrap();
        let dup = DecodeParams {
            buffer_index: [0, 0, 2, 3, 4, 5],
            ..Default::default()
        };
        assert!(dup.validate().is_err());
        let big = DecodeParams {
            buffer_index: [0, 1, 2, 3, 4, 6],
            ..Default::default()
        };
        assert!(big.validate().is_err());
        assert!(DecodeParams::default().cam(6).is_err());
    }

    #[test]
    fn interleave_puts_plane_k_in_cell_k() {
        let planes: [Mat; 4] = std::array::from_fn(|k| {
            Mat::new_rows_cols_with_default(3, 4, CV_8UC1, Scalar::all(10.0 * (k + 1) as f64))
                .unwrap()
        });
        let mut mosaic = Mat::default();
        interleave_planes(&planes, &mut mosaic).unwrap();
        assert_eq!((mosaic.rows(), mosaic.cols()), (6, 8));
        let d = mosaic.data_bytes().unwrap();
        assert_eq!(&d[0..4], &[10, 20, 10, 20]);
        assert_eq!(&d[8..12], &[30, 40, 30, 40]);
        assert_eq!(&d[40..44], &[30, 40, 30, 40]);
    }
}
