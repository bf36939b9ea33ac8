//! truthcart's hardware abstraction layer.
//!
//! Everything that touches a sensor's bytes lives here: the Velodyne wire format and
//! calibration, pcap capture files, the Ladybug3 frame layout and its libdc1394 driver, and
//! the small source traits ([`source`]) that the real drivers, the recording replays and the
//! simulator all implement, so that nothing above the HAL can tell them apart.

pub mod clock_model;
pub mod dc1394;
pub mod frames;
pub mod host_clock;
pub mod intrinsics;
pub mod ladybug;
pub mod pcap;
pub mod record;
pub mod source;
#[cfg(test)]
mod test_files;
pub mod velodyne;
