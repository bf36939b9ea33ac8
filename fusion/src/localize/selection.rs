//! Which database images are indexed: chosen by pose, so that the index grows with the
//! building rather than with the run.
//!
//! The cart passes every place on every loop, at ten frames a second, and stands still at
//! the start and at the correlation moves; consecutive frames of one sensor overlap almost
//! entirely. A sensor's frame is indexed only when no frame of the same sensor indexed
//! before it is within [`SelectionOptions::min_translation_m`] *and*
//! [`SelectionOptions::min_rotation_deg`] of it. Sensors looking far from the horizon (the
//! Ladybug3's upward s5) see the ceiling, which the LIDAR never reaches and a hand-held camera
//! rarely shows: they are left out by the direction of their optical axis, not by name.

use nalgebra::Vector3;

use crate::database::TaggedFrame;
use crate::odometry::voxel::{VoxelHashMap, VoxelKey};

/// The selection rule's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectionOptions {
    /// A frame nearer than this to an indexed one of its sensor (and turned less than
    /// `min_rotation_deg`) adds nothing, metres.
    pub min_translation_m: f64,
    /// See `min_translation_m`, degrees.
    pub min_rotation_deg: f64,
    /// Sensors whose optical axis is more than this above or below the horizon are not
    /// indexed, degrees.
    pub max_axis_elevation_deg: f64,
}

impl Default for SelectionOptions {
    fn default() -> Self {
        SelectionOptions {
            min_translation_m: 0.3,
            min_rotation_deg: 10.0,
            max_axis_elevation_deg: 45.0,
        }
    }
}

/// Indexed frames of one sensor, (optical centre, optical axis) in E, bucketed by position.
type Kept = VoxelHashMap<Vec<(Vector3<f64>, Vector3<f64>)>>;

/// The indices into `frames` of the frames to index, in their order (`frames` in time order).
pub fn select_frames(frames: &[TaggedFrame], options: &SelectionOptions) -> Vec<usize> {
    let cell = options.min_translation_m.max(1e-3);
    let inv = 1.0 / cell;
    let cos_min = options.min_rotation_deg.to_radians().cos();
    let max_sin_elevation = options.max_axis_elevation_deg.to_radians().sin();
    // Per sensor: indexed frames (centre, optical axis) bucketed by position.
    let mut kept: [Kept; 8] = Default::default();
    let mut out = Vec::new();
    for (i, t) in frames.iter().enumerate() {
        let pose = &t.pose.environment_from_sensor;
        let axis = pose.rotation * Vector3::z();
        if axis.z.abs() > max_sin_elevation {
            continue;
        }
        let Some(sensor_kept) = kept.get_mut(usize::from(t.frame.sensor)) else {
            continue;
        };
        let centre = pose.translation.vector;
        let key = VoxelKey::of(&centre.into(), inv);
        let near = (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    sensor_kept.get(&key.offset(dx, dy, dz)).is_some_and(|v| {
                        v.iter().any(|(c, a)| {
                            (c - centre).norm() < options.min_translation_m
                                && a.dot(&axis) > cos_min
                        })
                    })
                })
            })
        });
        if !near {
            sensor_kept.entry(key).or_default().push((centre, axis));
            out.push(i);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::database::{FramePoseRow, FrameRow};
    use crate::smoother::se2::Pose2;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn frame(id: u64, sensor: u8, x: f64, yaw: f64, pitch: f64) -> TaggedFrame {
        // Optical axis along E's x rotated by yaw about z, pitched about the camera's x.
        let base = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * base
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch);
        TaggedFrame {
            frame: FrameRow {
                frame_id: id,
                sensor,
                t_host_ns: id,
                t_camera_ns: None,
                sequence: None,
                store_record: id,
            },
            pose: FramePoseRow {
                frame_id: id,
                sensor,
                environment_from_sensor: Isometry3::from_parts(Translation3::new(x, 0.0, 1.0), r),
                platform: Pose2::new(x, 0.0, yaw),
                covariance: None,
            },
        }
    }

    #[test]
    fn frames_are_kept_by_motion_and_turn_per_sensor_and_upward_sensors_are_left_out() {
        let frames = vec![
            frame(0, 0, 0.0, 0.0, 0.0),
            frame(1, 0, 0.1, 0.0, 0.0),  // too close, same heading
            frame(2, 1, 0.1, 0.0, 0.0),  // another sensor
            frame(3, 0, 0.1, 0.5, 0.0),  // close but turned 29 deg
            frame(4, 0, 0.5, 0.0, 0.0),  // moved
            frame(5, 5, 2.0, 0.0, -1.5), // looking up
            frame(6, 0, 0.05, 0.0, 0.0), // back at the first place: nothing new
        ];
        assert_eq!(
            select_frames(&frames, &SelectionOptions::default()),
            vec![0, 2, 3, 4]
        );
    }
}
