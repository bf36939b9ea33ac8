//! `[lidar]`: the Velodyne and how truthcart receives it.

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::checks::{quoted, Checks};

/// Which Velodyne is on the cart (the packets do not say: see VELODYNE.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum LidarModel {
    /// HDL-64E S2: 64 lasers in an upper and a lower block (the thesis sensor).
    #[default]
    #[serde(rename = "hdl64e_s2")]
    Hdl64eS2,
    /// HDL-32E: 32 lasers.
    #[serde(rename = "hdl32e")]
    Hdl32e,
}

/// `[lidar]`: the Velodyne's model, network endpoint, calibration and scan geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Sensor model.
    pub model: LidarModel,
    /// Local address the data and position sockets bind to. Keep `0.0.0.0`: a socket bound to a
    /// unicast address misses the sensor's broadcast; restrict with `sensor_address` and
    /// `bind_device` instead.
    pub bind_address: IpAddr,
    /// UDP port of the data packets. (The HDL-64E S2 sends its GPS/PPS state inside the data
    /// packets' status bytes; position packets on a second port are an HDL-32E / VLP feature
    /// truthcart does not receive.)
    pub port: u16,
    /// Only accept packets from this source address; `None` = any source.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_address: Option<IpAddr>,
    /// Network interface to bind to (`SO_BINDTODEVICE`), e.g. `enp3s0`; `None` = any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bind_device: Option<String>,
    /// Per-laser calibration file (vendor db.xml or ROS YAML); `None` = use the calibration block
    /// the sensor streams in its status bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<PathBuf>,
    /// Motor speed the sensor is set to, revolutions per minute (600 RPM = 10 Hz scans).
    pub expected_rpm: u32,
    /// Requested socket receive buffer, bytes (the kernel caps it at 2 x `net.core.rmem_max`).
    pub receive_buffer_bytes: u64,
    /// Azimuth where one scan ends and the next begins, degrees, in the sensor's own azimuth (the
    /// packets' rotation field: clockwise seen from above, 0 = LIDAR +y = platform forward).
    pub cut_angle_deg: f64,
    /// Returns closer than this are dropped (the cart itself), metres.
    pub min_range_m: f64,
    /// Returns farther than this are dropped, metres.
    pub max_range_m: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            model: LidarModel::Hdl64eS2,
            bind_address: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            port: 2368,
            sensor_address: None,
            bind_device: None,
            calibration: None,
            expected_rpm: 600,
            receive_buffer_bytes: 8 * 1024 * 1024,
            cut_angle_deg: 0.0,
            min_range_m: 1.0,
            max_range_m: 120.0,
        }
    }
}

impl LidarConfig {
    /// Scan rate implied by `expected_rpm`, Hz.
    pub fn scan_rate_hz(&self) -> f64 {
        f64::from(self.expected_rpm) / 60.0
    }

    pub(crate) fn check(&self, c: &mut Checks) {
        c.range("lidar.port", self.port, 1, u16::MAX);
        c.range("lidar.expected_rpm", self.expected_rpm, 300, 1200);
        c.range(
            "lidar.receive_buffer_bytes",
            self.receive_buffer_bytes,
            64 * 1024,
            1024 * 1024 * 1024,
        );
        c.range_half_open("lidar.cut_angle_deg", self.cut_angle_deg, 0.0, 360.0);
        c.range("lidar.min_range_m", self.min_range_m, 0.0, 200.0);
        c.range("lidar.max_range_m", self.max_range_m, 0.1, 200.0);
        if self.min_range_m >= self.max_range_m {
            c.invalid(
                "lidar.min_range_m",
                self.min_range_m,
                format!("must be below lidar.max_range_m = {}", self.max_range_m),
                &["lidar.max_range_m"],
            );
        }
        if let Some(dev) = &self.bind_device {
            // IFNAMSIZ is 16 including the terminating NUL.
            let ok = !dev.is_empty()
                && dev.len() <= 15
                && !dev.contains(|ch: char| ch == '/' || ch.is_whitespace() || ch == '\0');
            if !ok {
                c.invalid(
                    "lidar.bind_device",
                    quoted(dev),
                    "not an interface name (1 to 15 characters, no '/' or spaces)",
                    &[],
                );
            }
        }
    }
}
