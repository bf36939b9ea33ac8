//! The configured Ladybug3 head as the HAL's camera model, and any described camera's lens.

use config::camera::{BayerOrder, CameraConfig, SensorConfig, SensorId, VideoMode};
use config::camera_description::CameraDescription;
use hal::intrinsics::Intrinsics;
use hal::ladybug::{BayerPattern, HeadModel, Mode, SensorModel, SENSORS};

/// A sensor's calibrated lens (at the image size its intrinsics are for).
pub fn intrinsics_of(s: &SensorConfig) -> Intrinsics {
    Intrinsics {
        width: s.width,
        height: s.height,
        fx: s.fx,
        fy: s.fy,
        cx: s.cx,
        cy: s.cy,
        distortion: s.distortion(),
    }
}

/// A camera description's lens (a camera to localize or simulate: a phone, a GoPro).
pub fn description_intrinsics(c: &CameraDescription) -> Intrinsics {
    Intrinsics {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        distortion: c.distortion(),
    }
}

/// A lens as a camera description (to write as a camera file: a simulated camera's).
pub fn intrinsics_description(lens: &Intrinsics) -> CameraDescription {
    let [k1, k2, p1, p2, k3] = lens.distortion;
    CameraDescription {
        width: lens.width,
        height: lens.height,
        fx: lens.fx,
        fy: lens.fy,
        cx: lens.cx,
        cy: lens.cy,
        k1,
        k2,
        p1,
        p2,
        k3,
    }
}

/// The configured Format7 mode as the HAL's frame layout.
pub fn video_mode(mode: VideoMode) -> Mode {
    match mode {
        VideoMode::Format7_7 => Mode::Jpeg,
        VideoMode::Format7_3 => Mode::JpegHalfHeight,
        VideoMode::Format7_0 => Mode::Raw,
        VideoMode::Format7_2 => Mode::RawHalfHeight,
    }
}

/// The configured mosaic layout.
pub fn bayer_pattern(order: BayerOrder) -> BayerPattern {
    match order {
        BayerOrder::Rggb => BayerPattern::Rggb,
        BayerOrder::Grbg => BayerPattern::Grbg,
        BayerOrder::Gbrg => BayerPattern::Gbrg,
        BayerOrder::Bggr => BayerPattern::Bggr,
    }
}

/// The six sensors of `camera` imaged at `width` x `height` (each sensor's intrinsics scaled
/// from its own calibrated size), with the configured buffer order and Bayer layout.
pub fn head_model(camera: &CameraConfig, width: u32, height: u32) -> HeadModel {
    let sensors: [SensorModel; SENSORS] = SensorId::ALL.map(|id| {
        let s = camera.sensors.get(id);
        SensorModel {
            lens: intrinsics_of(s).scaled_to(width, height),
            r_p_s: s.r_p_s(),
            t_p_s: s.t_p_s(),
        }
    });
    HeadModel {
        sensors,
        buffer_index: camera.sensor_buffer_index,
        bayer: bayer_pattern(camera.bayer_order),
    }
}

/// Rescales every sensor's intrinsics in `camera` to images of `width` x `height` (what a
/// simulated run at a reduced resolution records in its run.toml, so that the recording
/// describes its own images).
pub fn scale_camera(camera: &mut CameraConfig, width: u32, height: u32) {
    for id in SensorId::ALL {
        let s = camera.sensors.get_mut(id);
        let lens = intrinsics_of(s).scaled_to(width, height);
        (s.width, s.height, s.fx, s.fy, s.cx, s.cy) =
            (lens.width, lens.height, lens.fx, lens.fy, lens.cx, lens.cy);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_head_follows_the_configuration() {
        let camera = CameraConfig {
            bayer_order: BayerOrder::Gbrg,
            sensor_buffer_index: [5, 4, 3, 2, 1, 0],
            ..CameraConfig::default()
        };
        let s1 = camera.sensors.get(SensorId::S1).clone();
        let head = head_model(&camera, s1.width / 2, s1.height / 2);
        assert_eq!(head.bayer, BayerPattern::Gbrg);
        assert_eq!(head.buffer_index, [5, 4, 3, 2, 1, 0]);
        let lens = head.sensors[1].lens;
        assert_eq!((lens.width, lens.height), (s1.width / 2, s1.height / 2));
        assert!((lens.fx - s1.fx / 2.0).abs() < 1e-9);
        assert_eq!(head.sensors[1].t_p_s, s1.t_p_s());
    }

    #[test]
    fn a_scaled_camera_describes_its_images() {
        let mut camera = CameraConfig::default();
        let before = camera.sensors.get(SensorId::S0).clone();
        scale_camera(&mut camera, 808, 616);
        let after = camera.sensors.get(SensorId::S0);
        assert_eq!((after.width, after.height), (808, 616));
        assert!((after.fx - before.fx * 808.0 / f64::from(before.width)).abs() < 1e-9);
        assert!(
            (after.cx - ((before.cx + 0.5) * 808.0 / f64::from(before.width) - 0.5)).abs() < 1e-9
        );
    }
}
