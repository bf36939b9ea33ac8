//! The LIDAR simulator alone (no pcap, no truth files): simulated seconds per CPU second for
//! the first SECONDS of the default run. `cargo run --release -p sim --example bench_sim_lidar
//! [-- SECONDS]`
use hal::velodyne::Calibration;
use sim::{HostTimeline, LidarSimConfig, LidarSimulator, Trajectory, TrajectoryConfig, World};

fn main() {
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let world = World::thesis_hallway();
    let trajectory = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("path");
    let cal = Calibration::builtin_hdl64e_s2();
    let mut sim = LidarSimulator::new(
        &world,
        trajectory,
        &cal,
        LidarSimConfig::default(),
        HostTimeline::default(),
        0.0,
        Some(seconds),
    )
    .expect("simulator");
    let mut buf = [0u8; hal::velodyne::packet::PAYLOAD_LEN];
    let started = std::time::Instant::now();
    let mut packets = 0u64;
    while sim.next_packet_bytes(&mut buf).is_some() {
        packets += 1;
    }
    let wall = started.elapsed().as_secs_f64();
    println!(
        "RESULT {packets} packets, {seconds:.0} s simulated in {wall:.2} s: {:.2}x real time",
        seconds / wall
    );
}
