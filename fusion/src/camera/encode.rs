//! The inverse of decoding: colour images to a Ladybug3 JPEG frame, the way the camera makes
//! one (sample a Bayer mosaic, split it into four planes, JPEG-encode each plane, lay the
//! planes out with the HAL's emitter). Tests use it to build frames from rendered scenes; it
//! is the camera model of [`decode`](super::decode) run backwards, with the same
//! [`DecodeParams`].

use hal::ladybug::frame::{self, ImageInfo, Repr};
use hal::ladybug::{Mode, PLANES, SENSORS, SLOTS};
use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;

use super::decode::{
    encode_jpeg, ensure_gray, plane_cell, BayerPattern, CvContext, DecodeError, DecodeParams,
};

/// The Bayer mosaic a sensor with colour filter `pattern` records of a BGR image: each pixel
/// keeps the one channel its filter passes.
pub fn mosaic_from_bgr(bgr: &Mat, pattern: BayerPattern) -> Result<Mat, DecodeError> {
    if bgr.typ() != CV_8UC3 || bgr.rows() % 2 != 0 || bgr.cols() % 2 != 0 {
        return Err(DecodeError::Params(format!(
            "mosaic_from_bgr needs an 8-bit BGR image of even size, got {}x{} type {}",
            bgr.cols(),
            bgr.rows(),
            bgr.typ()
        )));
    }
    // Pixel rows are walked as one slice: copy a non-continuous view (an ROI) first.
    let owned;
    let src: &Mat = if bgr.is_continuous() {
        bgr
    } else {
        owned = bgr.try_clone().cv("Mat::clone")?;
        &owned
    };
    let (w, h) = (src.cols() as usize, src.rows() as usize);
    let mut mosaic = Mat::default();
    ensure_gray(&mut mosaic, h, w)?;
    let s = src.data_bytes().cv("Mat::data_bytes")?;
    let d = mosaic.data_bytes_mut().cv("Mat::data_bytes_mut")?;
    for (r, (out_row, in_row)) in d.chunks_exact_mut(w).zip(s.chunks_exact(3 * w)).enumerate() {
        for (c, (o, px)) in out_row.iter_mut().zip(in_row.chunks_exact(3)).enumerate() {
            *o = px[pattern.channel_at(r, c)];
        }
    }
    Ok(mosaic)
}

/// Splits a mosaic into its four Bayer planes, libdc1394 plane order (see
/// [`plane_cell`]).
pub fn planes_from_mosaic(mosaic: &Mat) -> Result<[Mat; PLANES], DecodeError> {
    let (w, h) = (mosaic.cols() as usize, mosaic.rows() as usize);
    if mosaic.typ() != opencv::core::CV_8UC1 || w % 2 != 0 || h % 2 != 0 || !mosaic.is_continuous()
    {
        return Err(DecodeError::Params(
            "planes_from_mosaic needs a continuous 8-bit mosaic of even size".into(),
        ));
    }
    let (pw, ph) = (w / 2, h / 2);
    let src = mosaic.data_bytes().cv("Mat::data_bytes")?;
    let mut planes: [Mat; PLANES] = Default::default();
    for (k, plane) in planes.iter_mut().enumerate() {
        let (r, c) = plane_cell(k);
        ensure_gray(plane, ph, pw)?;
        let d = plane.data_bytes_mut().cv("Mat::data_bytes_mut")?;
        for (i, row) in d.chunks_exact_mut(pw).enumerate() {
            let src_row = &src[(2 * i + r) * w..(2 * i + r + 1) * w];
            for (j, o) in row.iter_mut().enumerate() {
                *o = src_row[2 * j + c];
            }
        }
    }
    Ok(planes)
}

/// The four JPEG planes (libdc1394 order) of one sensor's BGR image.
pub fn encode_sensor(
    bgr: &Mat,
    pattern: BayerPattern,
    quality: u8,
) -> Result<[Vec<u8>; PLANES], DecodeError> {
    let planes = planes_from_mosaic(&mosaic_from_bgr(bgr, pattern)?)?;
    let mut out: [Vec<u8>; PLANES] = Default::default();
    for (o, p) in out.iter_mut().zip(&planes) {
        *o = encode_jpeg(p, quality)?;
    }
    Ok(out)
}

/// A complete JPEG-mode frame from per-sensor BGR images (`images[s]` for truthcart sensor
/// `s`; `None` = the sensor's planes absent), numbered and coloured as `params` say, written
/// into `out` through the HAL emitter. Every image must be 1616 wide and `mode`'s image
/// height high.
pub fn encode_frame(
    images: &[Option<&Mat>; SENSORS],
    params: &DecodeParams,
    mode: Mode,
    quality: u8,
    stamp_raw: u32,
    info: &ImageInfo,
    out: &mut Vec<u8>,
) -> Result<Repr, DecodeError> {
    params.validate()?;
    if !mode.is_jpeg() {
        return Err(DecodeError::Params(format!("{mode} is not a JPEG mode")));
    }
    let mut jpegs: Vec<Vec<u8>> = vec![Vec::new(); SLOTS];
    for (sensor, image) in images.iter().enumerate() {
        let Some(image) = image else { continue };
        let want = (
            hal::ladybug::SENSOR_WIDTH as i32,
            mode.image_height() as i32,
        );
        if (image.cols(), image.rows()) != want {
            return Err(DecodeError::Params(format!(
                "sensor s{sensor} image is {}x{}, {mode} needs {}x{}",
                image.cols(),
                image.rows(),
                want.0,
                want.1
            )));
        }
        let cam = params.cam(sensor)?;
        for (k, jpeg) in encode_sensor(image, params.bayer, quality)?
            .into_iter()
            .enumerate()
        {
            jpegs[frame::slot(cam, k)] = jpeg;
        }
    }
    let planes: [&[u8]; SLOTS] = std::array::from_fn(|s| jpegs[s].as_slice());
    Ok(frame::emit_frame(stamp_raw, info, &planes, out)?)
}
