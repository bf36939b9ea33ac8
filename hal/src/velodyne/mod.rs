//! Velodyne HDL-64E S2 (and HDL-32E) sensors.
//!
//! - [`packet`]: the 1206-byte data packet (zero-copy [`Packet`] view, owned [`Repr`]), sent
//!   to UDP port [`DATA_PORT`].
//! - [`position`]: the 512-byte position packet (sensor clock, IMU, the GPS's NMEA sentence),
//!   sent to UDP port [`POSITION_PORT`].
//! - [`model`]: the supported models and their firing timing.
//! - [`calibration`]: per-laser calibration from db.xml, ROS YAML or the unit itself.
//! - [`status`]: the HDL-64E status-byte cycle and the calibration block it carries.
//! - [`unit_report`]: what a capture's status bytes say about the unit ([`UnitReport`]).
//! - [`decode`]: returns to points ([`PointDecoder`]).
//! - [`scan`]: points to scans cut by azimuth ([`ScanAssembler`]).
//!
//! Packet bytes in, scans out:
//!
//! ```no_run
//! use hal::velodyne::{Calibration, Model, ScanAssembler, ScanConfig};
//! # fn packets() -> Vec<Vec<u8>> { Vec::new() }
//! let calibration = Calibration::load("64e_s2.1-sztaki.yaml")?;
//! let mut scans = ScanAssembler::new(Model::Hdl64eS2, &calibration, ScanConfig::default())?;
//! for payload in packets() {
//!     if let Some(scan) = scans.push_bytes(&payload)? {
//!         println!("scan {}: {} points at {:.1} RPM", scan.index, scan.points.len(), scan.rpm().unwrap_or(0.0));
//!     }
//! }
//! while let Some(last) = scans.finish() { /* the partial tail */ let _ = last; }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod calibration;
pub mod decode;
pub mod model;
pub mod packet;
pub mod position;
pub mod scan;
pub mod status;
pub mod test_pattern;
pub mod unit_report;

pub use calibration::{
    Calibration, CalibrationDifference, CalibrationError, CalibrationSource, CalibrationTolerance,
    LaserCalibration,
};
pub use decode::{DecoderOptions, Point, PointDecoder};
pub use model::Model;
pub use packet::{
    Bank, Block, BlockRepr, MalformedCounts, MalformedKind, Packet, PacketError, Repr, ReturnRepr,
    BLOCKS_PER_PACKET, DATA_PORT, PAYLOAD_LEN, RETURNS_PER_BLOCK,
};
pub use position::POSITION_PORT;
pub use scan::{decode_scans, Gap, Scan, ScanAssembler, ScanConfig, SensorClockUnwrapper};
pub use status::{
    CalibrationBlock, CalibrationBlockMeta, StatusCycleAssembler, StatusCycleEncoder, StatusError,
    UnitStatus,
};
pub use unit_report::{UnitReport, UnitReportCounts};
