//! Velodyne HDL-64E S2 (and HDL-32E) sensors.
