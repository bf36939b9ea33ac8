//! How the simulated cart differs from what its configuration says: `sim run --truth-offsets
//! FILE`. The run's `run.toml` keeps the configured values the cart believes; the LIDAR is
//! ray-cast and the camera rendered and timed with the truth; `truth/offsets.toml` records
//! what was applied, so the calibration commands can be scored against it.
//!
//! ```toml
//! [camera]
//! delay_s = 0.023          # true exposure-to-host-arrival delay, added to the simulator's own
//! [head]                   # the whole Ladybug head on the cart, true minus configured
//! dx_m = 0.010
//! dyaw_deg = 0.8
//! [sensors.s1]             # one sensor inside the head (s0..s5), true minus configured
//! dyaw_deg = 0.1
//! dfx = 3.0                # intrinsics, pixels of the run's images
//! dcx = -2.0
//! [lidar]                  # the LIDAR's mount on the platform, true minus configured
//! dyaw_deg = 0.3
//! ```
//!
//! Every key is optional (0). The rigid parts follow [`RigidCorrection`]'s convention: the
//! head about its centre (the mean of the six optical centres), a sensor about its optical
//! centre, the LIDAR about its origin; roll, then pitch, then yaw, then the translation, all
//! in platform axes.

use std::collections::BTreeMap;

use hal::ladybug::{HeadModel, RigidCorrection, SENSORS};
use serde::{Deserialize, Serialize};

/// Why a truth-offsets file was refused.
#[derive(Debug, thiserror::Error)]
#[error("{origin}: {message}")]
pub struct TruthOffsetsError {
    /// The file.
    pub origin: String,
    /// What is wrong, with the key (and the line, when the TOML parser knows it).
    pub message: String,
}

/// The camera's timing truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraTruth {
    /// Added to the simulator's fixed exposure-to-host-arrival delay, seconds.
    pub delay_s: f64,
}

/// One sensor's truth inside the head: its mount and its lens, true minus configured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorTruth {
    /// Along platform x, metres.
    pub dx_m: f64,
    /// Along platform y, metres.
    pub dy_m: f64,
    /// Along platform z, metres.
    pub dz_m: f64,
    /// About platform x, degrees.
    pub droll_deg: f64,
    /// About platform y, degrees.
    pub dpitch_deg: f64,
    /// About platform z, degrees.
    pub dyaw_deg: f64,
    /// Focal length x, pixels.
    pub dfx: f64,
    /// Focal length y, pixels.
    pub dfy: f64,
    /// Principal point x, pixels.
    pub dcx: f64,
    /// Principal point y, pixels.
    pub dcy: f64,
    /// First radial distortion coefficient.
    pub dk1: f64,
}

impl SensorTruth {
    /// The mount part.
    pub fn mount(&self) -> RigidCorrection {
        RigidCorrection {
            dx_m: self.dx_m,
            dy_m: self.dy_m,
            dz_m: self.dz_m,
            droll_deg: self.droll_deg,
            dpitch_deg: self.dpitch_deg,
            dyaw_deg: self.dyaw_deg,
        }
    }
}

/// The whole offsets file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TruthOffsets {
    /// Camera timing.
    #[serde(skip_serializing_if = "is_default")]
    pub camera: CameraTruth,
    /// The whole head.
    #[serde(skip_serializing_if = "RigidCorrection::is_zero")]
    pub head: RigidCorrection,
    /// Single sensors, by name (`s0`..`s5`).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub sensors: BTreeMap<String, SensorTruth>,
    /// The LIDAR's mount.
    #[serde(skip_serializing_if = "RigidCorrection::is_zero")]
    pub lidar: RigidCorrection,
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

impl TruthOffsets {
    /// Parses an offsets file (`origin` names it in errors).
    pub fn from_toml(text: &str, origin: &str) -> Result<TruthOffsets, TruthOffsetsError> {
        let err = |message: String| TruthOffsetsError {
            origin: origin.to_owned(),
            message,
        };
        let offsets: TruthOffsets = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        for name in offsets.sensors.keys() {
            if sensor_index(name).is_none() {
                return Err(err(format!(
                    "[sensors.{name}]: no such sensor (the head has s0..s5)"
                )));
            }
        }
        let bad = |key: &str, v: f64| (!v.is_finite()).then(|| err(format!("{key} = {v}")));
        if let Some(e) = bad("camera.delay_s", offsets.camera.delay_s) {
            return Err(e);
        }
        Ok(offsets)
    }

    /// The file as `truth/offsets.toml` records it.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Whether it changes nothing.
    pub fn is_zero(&self) -> bool {
        *self == TruthOffsets::default()
    }

    /// The offsets of sensor `index`, if the file has any.
    pub fn sensor(&self, index: usize) -> Option<&SensorTruth> {
        self.sensors
            .iter()
            .find(|(name, _)| sensor_index(name) == Some(index))
            .map(|(_, s)| s)
    }

    /// The true head: `configured` moved by `[head]`, then each sensor by its own section
    /// (mount about its optical centre, lens in pixels).
    pub fn true_head(&self, configured: &HeadModel) -> HeadModel {
        let mut head = configured.corrected(&self.head);
        for (i, s) in head.sensors.iter_mut().enumerate().take(SENSORS) {
            let Some(t) = self.sensor(i) else { continue };
            *s = s.corrected(&t.mount());
            s.lens.fx += t.dfx;
            s.lens.fy += t.dfy;
            s.lens.cx += t.dcx;
            s.lens.cy += t.dcy;
            s.lens.distortion[0] += t.dk1;
        }
        head
    }
}

/// `s0`..`s5` -> 0..5.
fn sensor_index(name: &str) -> Option<usize> {
    let i: usize = name.strip_prefix('s')?.parse().ok()?;
    (i < SENSORS).then_some(i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::ladybug::SensorModel;

    const EXAMPLE: &str = "[camera]\ndelay_s = 0.023\n[head]\ndx_m = 0.010\ndy_m = -0.015\n\
        dyaw_deg = 0.8\n[sensors.s1]\ndyaw_deg = 0.1\ndfx = 3.0\ndcx = -2.0\n[lidar]\ndyaw_deg = 0.3\n";

    fn head() -> HeadModel {
        let lens = hal::intrinsics::Intrinsics {
            width: 100,
            height: 80,
            fx: 90.0,
            fy: 90.0,
            cx: 50.0,
            cy: 40.0,
            distortion: [0.0; 5],
        };
        HeadModel::new(std::array::from_fn(|i| {
            let a = i as f64;
            SensorModel {
                lens,
                r_p_s: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                t_p_s: [0.04 * a.cos(), 0.04 * a.sin(), 0.1],
            }
        }))
    }

    #[test]
    fn the_issue_example_parses_and_round_trips() {
        let o = TruthOffsets::from_toml(EXAMPLE, "offsets.toml").expect("parses");
        assert_eq!(o.camera.delay_s, 0.023);
        assert_eq!(o.head.dyaw_deg, 0.8);
        assert_eq!(o.sensor(1).map(|s| s.dfx), Some(3.0));
        assert_eq!(o.lidar.dyaw_deg, 0.3);
        let back = TruthOffsets::from_toml(&o.to_toml(), "back").expect("round trip");
        assert_eq!(back, o);
    }

    #[test]
    fn a_bad_key_is_named_with_its_line() {
        let e = TruthOffsets::from_toml("[head]\ndx_m = 0.01\ndyaw = 1\n", "f.toml")
            .expect_err("unknown key");
        let msg = e.to_string();
        assert!(
            msg.contains("f.toml") && msg.contains("dyaw") && msg.contains("line 3"),
            "{msg}"
        );
        let e = TruthOffsets::from_toml("[sensors.s6]\ndfx = 1\n", "f.toml").expect_err("s6");
        assert!(e.to_string().contains("sensors.s6"), "{e}");
    }

    #[test]
    fn the_head_moves_about_its_centre_and_a_sensor_about_its_own() {
        let configured = head();
        let o = TruthOffsets::from_toml(EXAMPLE, "x").expect("parses");
        let truth = o.true_head(&configured);
        // The head's centre moves by the head's translation only (it turns about itself).
        let (c0, c1) = (configured.centre(), truth.centre());
        let s1_extra =
            truth.sensors[1].t_p_s[0] - configured.corrected(&o.head).sensors[1].t_p_s[0];
        assert!(
            s1_extra.abs() < 1e-12,
            "s1's own yaw turns it about its centre"
        );
        assert!((c1[0] - c0[0] - 0.010).abs() < 1e-12, "{c0:?} {c1:?}");
        assert!((c1[1] - c0[1] + 0.015).abs() < 1e-12);
        assert_eq!(truth.sensors[1].lens.fx, 93.0);
        assert_eq!(truth.sensors[0].lens.fx, 90.0);
    }
}
