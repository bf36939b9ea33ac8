//! The simulated camera the daemon runs for `camera.backend = "simulator"`: the camera
//! simulator over the default world (the thesis hallway) and trajectory, imaged through the
//! configured head ([`rig::head_model`]), paced in real time. Built only with the acquire
//! crate's `simulator` feature.

use std::time::Instant;

use config::camera::CameraConfig;
use hal::source::{PacedCamera, StreamClock};
use sim::camera::{CameraSimConfig, CameraSimError, CameraSimulator};
use sim::{SimRunConfig, Trajectory, World};

/// Why the simulated camera could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimCameraError {
    /// The default trajectory could not be built.
    #[error("camera simulator: trajectory: {0}")]
    Trajectory(#[from] sim::TrajectoryError),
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
    let head = rig::head_model(camera, camera.sim_width, camera.sim_height);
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
