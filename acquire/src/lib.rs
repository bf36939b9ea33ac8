//! The on-cart acquisition runtime: receive, timestamp, record and publish sensor data.
//!
//! So far the LIDAR receive path ([`lidar`]): the Velodyne's UDP data packets received on a
//! dedicated thread with kernel receive stamps and kernel drop counts, put into a lock-free
//! ring of preallocated slots, validated and counted by the consumer. Every stamp is on one
//! host timeline, CLOCK_MONOTONIC nanoseconds ([`clock`]).

pub mod clock;
pub mod lidar;
