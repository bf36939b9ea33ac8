//! The cart configuration as the camera simulator's head model, and the simulated camera the
//! daemon runs for `camera.backend = "simulator"`.
//!
//! `head_model` and `bayer_cells` duplicate `fusion::simulation::{head_model, bayer_cells}`
//! (about 40 lines): acquire cannot depend on fusion (the dependency arrows point the other
//! way), and hal knows nothing of the config crate. Both copies map the same config onto the
//! same hal types; if they ever diverge, the fusion one should move here and fusion use it.

use std::time::Instant;

use config::camera::{BayerOrder, CameraConfig, SensorConfig, SensorId};
use hal::ladybug::SENSORS;
use hal::sim::camera::{
    BayerCells, CameraSimConfig, CameraSimError, CameraSimulator, HeadModel, Lens, SensorModel,
};
use hal::sim::{PacedCamera, SimRunConfig, StreamClock, Trajectory, World};

/// A sensor's calibrated lens (at the image size its intrinsics are for).
pub fn lens_of(s: &SensorConfig) -> Lens {
    Lens {
        width: s.width,
        height: s.height,
        fx: s.fx,
        fy: s.fy,
        cx: s.cx,
        cy: s.cy,
        distortion: s.distortion(),
    }
}

/// The six sensors of `camera` imaged at `width` x `height` (each sensor's intrinsics scaled
/// from its own calibrated size), with the configured buffer order and Bayer layout.
pub fn head_model(camera: &CameraConfig, width: u32, height: u32) -> HeadModel {
    let sensors: [SensorModel; SENSORS] = SensorId::ALL.map(|id| {
        let s = camera.sensors.get(id);
        let calibrated = lens_of(s);
        SensorModel {
            lens: calibrated.scaled_to(width, height),
            r_p_s: s.r_p_s(),
            t_p_s: s.t_p_s(),
        }
    });
    HeadModel {
        sensors,
        buffer_index: camera.sensor_buffer_index,
        bayer: bayer_cells(camera.bayer_order),
    }
}

/// The colour (0 red, 1 green, 2 blue) at each cell of a 2x2 block of the mosaic.
pub fn bayer_cells(order: BayerOrder) -> BayerCells {
    match order {
        BayerOrder::Rggb => [[0, 1], [1, 2]],
        BayerOrder::Grbg => [[1, 0], [2, 1]],
        BayerOrder::Gbrg => [[1, 2], [0, 1]],
        BayerOrder::Bggr => [[2, 1], [1, 0]],
    }
}

/// Why the simulated camera could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimCameraError {
    /// The default trajectory could not be built.
    #[error("camera simulator: trajectory: {0}")]
    Trajectory(#[from] hal::sim::TrajectoryError),
    /// The simulator refused the head.
    #[error("camera simulator: {0}")]
    Simulator(#[from] CameraSimError),
}

/// The simulated Ladybug3 over the default world (the thesis hallway) and trajectory (seed
/// 1), rendered at `camera.sim_width` x `camera.sim_height` at `camera.frame_rate_hz`, paced
/// in real time from now (frames arrive when the simulated camera would deliver them, and are
/// stamped on arrival like a live driver's).
pub fn paced_simulator(
    camera: &CameraConfig,
) -> Result<PacedCamera<CameraSimulator>, SimCameraError> {
    let world = World::thesis_hallway();
    let mut sim = SimRunConfig::with_seed(1);
    sim.camera.clock.frame_rate_hz = camera.frame_rate_hz;
    sim.camera.jpeg_quality = camera.jpeg_quality;
    let trajectory = Trajectory::new(&world.path, &sim.trajectory)?;
    let head = head_model(camera, camera.sim_width, camera.sim_height);
    let simulator = CameraSimulator::new(
        &world,
        trajectory,
        head,
        CameraSimConfig { ..sim.camera },
        sim.host,
        sim.lidar.sensor_height_m,
        None,
    )?;
    let clock = StreamClock {
        origin_ns: sim.host.host_ns(0.0),
        start: Instant::now(),
        speed: 1.0,
    };
    Ok(PacedCamera::new(simulator, clock))
}
