//! `truthcart sim` as a user runs it: the real binary writes a world file and a run directory,
//! and the LIDAR tools read the simulated capture like a real one.

use std::process::Command;

use hal::record::RunDir;
use sim::{SimRunConfig, World};
use truthcart_tests::{run, run_ok, truthcart_bin};

fn truthcart() -> Command {
    Command::new(truthcart_bin())
}

#[test]
fn sim_world_writes_the_default_world_and_bad_worlds_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("world.toml");
    run_ok(truthcart().args(["sim", "world", "--out"]).arg(&file));
    let world = World::load(&file).expect("the written world loads");
    assert_eq!(world, World::thesis_hallway());

    // A marker moved 5 cm off its wall: the run refuses the world and names the marker.
    let text = std::fs::read_to_string(&file).expect("read");
    let bad = text.replacen("x_m = 3.0\ny_m = 0.2\n", "x_m = 3.0\ny_m = 0.25\n", 1);
    assert_ne!(bad, text, "the first marker is at (3.0, 0.2)");
    let bad_file = dir.path().join("bad.toml");
    std::fs::write(&bad_file, bad).expect("write");
    let out = run(truthcart()
        .args(["sim", "run", "--lidar-only", "--seconds", "0.1", "--world"])
        .arg(&bad_file)
        .arg("--out")
        .arg(dir.path().join("run")));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("bad.toml")
            && stderr.contains("marker 1 ")
            && stderr.contains("not on a wall"),
        "{stderr}"
    );
}

#[test]
fn sim_run_writes_a_run_directory_the_lidar_tools_read() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("run");
    // 1.3 s holds the whole 4160-packet calibration cycle from its start.
    run_ok(
        truthcart()
            .args([
                "sim",
                "run",
                "--lidar-only",
                "--seconds",
                "1.3",
                "--seed",
                "7",
                "--out",
            ])
            .arg(&root),
    );
    let run_dir = RunDir::new(&root);
    let snapshot = std::fs::read_to_string(run_dir.run_toml()).expect("run.toml");
    let cart = config::Config::from_toml_str(&snapshot, "run.toml").expect("run.toml is a config");
    assert_eq!(cart.camera.backend, config::CameraBackend::Simulator);
    let sim = std::fs::read_to_string(run_dir.sim_toml()).expect("sim.toml");
    let sim = SimRunConfig::from_sim_toml(&sim, "sim.toml").expect("sim.toml parses");
    assert_eq!(
        (sim.seed, sim.seconds, sim.trajectory.loops),
        (7, Some(1.3), 3)
    );
    let tum = std::fs::read_to_string(run_dir.truth().platform_tum()).expect("platform.tum");
    assert_eq!(tum.lines().filter(|l| !l.starts_with('#')).count(), 131);
    let survey = std::fs::read_to_string(run_dir.truth().survey_csv()).expect("survey.csv");
    assert_eq!(survey.lines().count(), 25);

    let out = run_ok(
        truthcart()
            .args(["lidar", "info", "--json", "--pcap"])
            .arg(run_dir.lidar_pcap()),
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(info["model"], "HDL-64E S2", "{info}");
    assert_eq!(info["streamed_calibration"], true, "{info}");
    assert_eq!(info["data_packets"], 4513, "{info}");
    assert_eq!(info["malformed_packets"], 0, "{info}");
    assert_eq!(info["gaps"], 0, "{info}");
}

/// The peer, velodyne-decoder 3.1.0, reads the simulated capture with the calibration it
/// recovers from the status bytes, and its points, put into E with the true pose, lie on the
/// world's surfaces: an independent decoder recovers the simulated geometry.
#[test]
fn velodyne_decoder_recovers_the_simulated_geometry() {
    use sim::{RayCaster, Trajectory};
    use truthcart_tests::peer_velodyne_points;

    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("run");
    run_ok(
        truthcart()
            .args(["sim", "run", "--lidar-only", "--seconds", "1.3", "--out"])
            .arg(&root),
    );
    let run_dir = RunDir::new(&root);
    let points = peer_velodyne_points(&run_dir.lidar_pcap(), "HDL64E_S2", Some("stream"));
    let sim = std::fs::read_to_string(run_dir.sim_toml()).expect("sim.toml");
    let sim = SimRunConfig::from_sim_toml(&sim, "sim.toml").expect("sim.toml parses");
    let world = World::load(run_dir.truth().world_toml()).expect("world.toml");
    let trajectory = Trajectory::new(&world.path, &sim.trajectory).expect("trajectory");
    let caster = RayCaster::new(&world);
    let mut dists = Vec::new();
    for &[packet, _ring, t_s, x, y, z, _intensity, _stamp] in points.iter().step_by(7) {
        // Packet k of a run simulated from time 0 starts at k * 288 us; the peer's frame is
        // the platform's (x forward, y left, z up).
        let t = packet * 288e-6 + t_s;
        let pose = trajectory.pose_at(t);
        let (s, c) = pose.yaw_rad.sin_cos();
        let e = [
            pose.x_m + c * x - s * y,
            pose.y_m + s * x + c * y,
            world.floor_z_m + sim.lidar.sensor_height_m + z,
        ];
        dists.push(caster.distance_to_surface_m(e));
    }
    assert!(dists.len() > 50_000, "{} points", dists.len());
    dists.sort_by(f64::total_cmp);
    let median = dists[dists.len() / 2];
    assert!(
        median <= 0.02,
        "median point-to-surface distance {median} m"
    );
}

/// `sim stream` puts a simulated run on the wire: a loopback receiver gets every data packet
/// of the run's pcap, byte for byte and in order, paced (at 2x) like the recording.
#[test]
fn sim_stream_sends_every_packet_of_the_run_in_order() {
    use hal::pcap::PcapFile;
    use hal::velodyne::DATA_PORT;
    use std::net::UdpSocket;
    use std::time::Duration;

    let dir = tempfile::tempdir().expect("tempdir");
    let run_dir = dir.path().join("run");
    run_ok(
        truthcart()
            .args(["sim", "run", "--lidar-only", "--seconds", "0.4", "--out"])
            .arg(&run_dir),
    );
    let pcap = PcapFile::open(RunDir::new(&run_dir).lidar_pcap()).expect("pcap");
    let expected: Vec<Vec<u8>> = pcap
        .datagrams(Some(DATA_PORT))
        .expect("datagrams")
        .map(|d| d.payload.to_vec())
        .collect();
    assert!(expected.len() > 1000, "0.4 s is ~1389 packets");

    // A receive buffer for the whole run, as the acquisition daemon requests one: a sender
    // that was descheduled sends its late packets in a burst, and the default ~200 kB
    // buffer drops some of them when the test machine is busy.
    let socket = socket2::Socket::new(
        socket2::Domain::IPV4,
        socket2::Type::DGRAM,
        Some(socket2::Protocol::UDP),
    )
    .expect("socket");
    socket.set_recv_buffer_size(8 << 20).expect("SO_RCVBUF");
    let granted = socket.recv_buffer_size().expect("SO_RCVBUF");
    let addr: std::net::SocketAddr = "127.0.0.1:0".parse().expect("address");
    socket.bind(&addr.into()).expect("bind");
    let receiver: UdpSocket = socket.into();
    receiver
        .set_read_timeout(Some(Duration::from_secs(3)))
        .expect("timeout");
    let port = receiver.local_addr().expect("addr").port();
    let count = expected.len();
    let collector = std::thread::spawn(move || {
        let mut got = Vec::with_capacity(count);
        let mut buf = [0u8; 2048];
        while got.len() < count {
            match receiver.recv(&mut buf) {
                Ok(n) => got.push(buf[..n].to_vec()),
                Err(_) => break,
            }
        }
        got
    });
    let started = std::time::Instant::now();
    let out = run_ok(
        truthcart()
            .arg("sim")
            .arg("stream")
            .arg(&run_dir)
            .args(["--speed", "2", "--to"])
            .arg(format!("127.0.0.1:{port}")),
    );
    let elapsed = started.elapsed().as_secs_f64();
    let got = collector.join().expect("collector");
    assert_eq!(
        got.len(),
        expected.len(),
        "{} (receive buffer {granted} bytes)",
        String::from_utf8_lossy(&out.stdout)
    );
    for (i, (a, b)) in got.iter().zip(&expected).enumerate() {
        assert_eq!(a, b, "packet {i} differs");
    }
    // 0.4 s of recording at 2x takes at least 0.2 s on the wire.
    assert!(elapsed >= 0.19, "paced stream took only {elapsed} s");
}
