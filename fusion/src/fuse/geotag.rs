//! A platform pose as the six sensors' poses (DESIGN.md, "Geo-tagging"):
//! C = R_E_P * R_P_Sk, V = V_P + R_E_P * t_P_Sk, with the platform origin at its mounting
//! height above the floor of E. The composition is the head model's
//! ([`SensorModel::pose_in_e`]), the same the simulator renders through, from the same
//! configuration, so a simulated run round-trips the frame conventions exactly.

use hal::ladybug::SensorModel;
use hal::ladybug::SENSORS;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

use crate::smoother::se2::Pose2;

/// A sensor's pose in E.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPose {
    /// Rotation E-from-sensor (sensor x right, y down, z out of the lens).
    pub rotation: UnitQuaternion<f64>,
    /// Optical centre in E, metres.
    pub centre: [f64; 3],
}

/// The camera head on the platform.
#[derive(Debug, Clone)]
pub struct Rig {
    /// Sensors s0..s5 (lens at the recorded image size, extrinsics).
    pub sensors: [SensorModel; SENSORS],
    /// Height of the platform origin (the LIDAR centre) above E's floor, metres.
    pub platform_z_m: f64,
}

impl Rig {
    /// The pose of sensor `sensor` when the platform is at `pose`.
    pub fn sensor_pose(&self, sensor: usize, pose: &Pose2) -> Option<SensorPose> {
        let s = self.sensors.get(sensor)?;
        let (r, centre) = s.pose_in_e(pose.planar(), self.platform_z_m);
        let m = Matrix3::from_fn(|i, j| r[i][j]);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        Some(SensorPose { rotation, centre })
    }
}
