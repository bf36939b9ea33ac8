//! Thesis experiment 1 in simulation (`truthcart sim marker-range`): one marker centred in
//! front of a sensor at a known distance, on a plain wall, imaged head-on through the
//! configured head and demosaiced as fusion decodes it. It needs both the simulator and
//! fusion's decoder, so it lives in the binary, the one crate that sees both.

use anyhow::Context;
use config::camera::{CameraConfig, SensorId};
use hal::frames::PlanarPose;
use hal::ladybug::BayerPattern;
use opencv::core::{Mat, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;
use sim::camera::appearance::Appearance;
use sim::camera::render::ViewScratch;
use sim::camera::{Exposure, Scene, SensorView};
use sim::world::PathSpec;
use sim::{Marker, RayCaster, Texture, TextureKind, Wall, World};

use fusion::camera::decode::{bgr_conversion_code, interleave_planes};
use rig::head_model;

/// Height of the platform origin above the floor (the LIDAR centre), metres.
const PLATFORM_HEIGHT_M: f64 = 0.934;

/// The stand: a 20 m plain wall along x at y = 0 facing +y, marker `id` of side `side_m`
/// centred at x = 0 at the sensor's height.
pub fn stand(id: u32, side_m: f64, centre_height_m: f64) -> World {
    World {
        name: "marker range stand".to_owned(),
        floor_z_m: 0.0,
        ceiling_z_m: 3.0,
        floor_texture: 0,
        ceiling_texture: 0,
        path: PathSpec {
            start_x_m: 0.0,
            start_y_m: 1.0,
            start_yaw_deg: 0.0,
            waypoints: vec![[1.0, 1.0], [1.0, 2.0], [0.0, 2.0]],
        },
        textures: vec![Texture {
            id: 0,
            name: "painted wall".to_owned(),
            kind: TextureKind::Noise,
            scale_m: 1.5,
            reflectivity: 0.6,
            tint: [1.05, 1.0, 0.9],
            baseboard_m: 0.0,
        }],
        walls: vec![Wall {
            name: "stand".to_owned(),
            points: vec![[-10.0, 0.0], [10.0, 0.0]],
            closed: false,
            height_m: None,
            texture: 0,
        }],
        markers: vec![Marker {
            id,
            x_m: 0.0,
            y_m: 0.0,
            height_m: centre_height_m,
            normal: [0.0, 1.0],
            side_m,
        }],
        posters: Vec::new(),
    }
}

/// One sensor set up for the experiment: its per-pixel rays are computed once and serve
/// every distance and marker size.
pub struct RangeCamera {
    view: SensorView,
    bayer: BayerPattern,
}

impl RangeCamera {
    /// Sensor `sensor` of `camera` imaged at `width` x `height`.
    pub fn new(camera: &CameraConfig, sensor: SensorId, width: u32, height: u32) -> Self {
        let head = head_model(camera, width, height);
        RangeCamera {
            view: SensorView::new(head.sensors[sensor.index()]),
            bayer: head.bayer,
        }
    }

    /// The colour image (BGR) the camera delivers with its optical centre `distance_m`
    /// in front of marker `id` (side `side_m`) and its axis on the marker's centre (the
    /// Bayer mosaic demosaiced as the fusion decoder does).
    pub fn render(
        &self,
        id: u32,
        side_m: f64,
        distance_m: f64,
        noise_seed: u64,
    ) -> anyhow::Result<Mat> {
        let model = self.view.model();
        let axis = [model.r_p_s[0][2], model.r_p_s[1][2]];
        // Platform yaw that turns the sensor's axis to -y (towards the wall).
        let yaw = -std::f64::consts::FRAC_PI_2 - axis[1].atan2(axis[0]);
        let (s, c) = yaw.sin_cos();
        let t = model.t_p_s;
        let pose = PlanarPose {
            x_m: -(c * t[0] - s * t[1]),
            y_m: distance_m - (s * t[0] + c * t[1]),
            yaw_rad: yaw,
        };
        let world = stand(id, side_m, PLATFORM_HEIGHT_M + t[2]);
        let caster = RayCaster::new(&world);
        let appearance = Appearance::new(&world, &caster);
        let scene = Scene {
            caster,
            appearance,
            floor_z_m: world.floor_z_m,
            ceiling_z_m: world.ceiling_z_m,
        };
        let mut planes: [Vec<u8>; 4] = Default::default();
        self.view.render(
            &scene,
            pose,
            PLATFORM_HEIGHT_M,
            self.bayer.cells(),
            &Exposure::default(),
            noise_seed,
            &mut ViewScratch::default(),
            &mut planes,
        );
        let (pw, ph) = self.view.plane_size();
        let mats: Vec<Mat> = planes
            .iter()
            .map(|p| {
                let m = Mat::from_slice(p)?.reshape(1, ph as i32)?.try_clone()?;
                debug_assert_eq!(m.typ(), CV_8UC1);
                debug_assert_eq!(m.cols() as usize, pw);
                Ok(m)
            })
            .collect::<opencv::Result<_>>()
            .context("plane to Mat")?;
        let planes: [Mat; 4] = mats
            .try_into()
            .map_err(|_| anyhow::anyhow!("four planes expected"))?;
        let mut mosaic = Mat::default();
        interleave_planes(&planes, &mut mosaic)?;
        let mut bgr = Mat::default();
        imgproc::cvt_color(&mosaic, &mut bgr, bgr_conversion_code(self.bayer), 0)
            .context("demosaic")?;
        Ok(bgr)
    }
}
