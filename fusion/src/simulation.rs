//! The cart configuration, as the simulator's sensor models: the glue between the config
//! crate's camera section and `hal::sim::camera`, which knows nothing of configuration.

use config::camera::{CameraConfig, SensorId};

/// The head models come from the acquisition crate, whose simulator camera backend renders
/// through the same glue.
pub use acquire::camera::sim_head::{bayer_cells, head_model, lens_of};

/// Rescales every sensor's intrinsics in `camera` to images of `width` x `height` (what a
/// simulated run at a reduced resolution records in its run.toml, so that the recording
/// describes its own images).
pub fn scale_camera(camera: &mut CameraConfig, width: u32, height: u32) {
    for id in SensorId::ALL {
        let s = camera.sensors.get_mut(id);
        let lens = lens_of(s).scaled_to(width, height);
        (s.width, s.height, s.fx, s.fy, s.cx, s.cy) =
            (lens.width, lens.height, lens.fx, lens.fy, lens.cx, lens.cy);
    }
}

/// Thesis experiment 1 in simulation: one marker centred in front of a sensor at a known
/// distance, on a plain wall, imaged head-on.
pub mod marker_range {
    use anyhow::Context;
    use config::camera::{CameraConfig, SensorId};
    use hal::sim::camera::appearance::Appearance;
    use hal::sim::camera::render::ViewScratch;
    use hal::sim::camera::{Exposure, Scene, SensorView};
    use hal::sim::world::PathSpec;
    use hal::sim::{Marker, Pose2, RayCaster, Texture, TextureKind, Wall, World};
    use opencv::core::{Mat, CV_8UC1};
    use opencv::imgproc;
    use opencv::prelude::*;

    use super::head_model;
    use crate::camera::decode::interleave_planes;
    use crate::camera::BayerPattern;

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
        bayer: hal::sim::camera::BayerCells,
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
            let pose = Pose2 {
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
                self.bayer,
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
            imgproc::cvt_color(
                &mosaic,
                &mut bgr,
                bayer_pattern(self.bayer).to_bgr_code(),
                0,
            )
            .context("demosaic")?;
            Ok(bgr)
        }
    }

    fn bayer_pattern(cells: hal::sim::camera::BayerCells) -> BayerPattern {
        BayerPattern::ALL
            .into_iter()
            .find(|p| {
                // BayerPattern counts channels as BGR (0 blue), the simulator as RGB (0 red).
                (0..2).all(|r| (0..2).all(|c| p.channel_at(r, c) == 2 - cells[r][c]))
            })
            .unwrap_or_default()
    }
}
