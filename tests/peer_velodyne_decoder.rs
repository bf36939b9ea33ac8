//! truthcart's Velodyne decoder against the peer, velodyne-decoder 3.1.0, point by point.
//!
//! HDL-64E S2: a synthetic capture of several revolutions written by the real binary
//! (`truthcart lidar synth`: test-pattern returns, the real status-byte calibration cycle),
//! decoded by both with the sztaki S2.1 calibration, and again with the calibration each side
//! recovers from the status bytes. HDL-32E: the real capture in `hal/data/velodyne`.
//! Every point must agree within 1 mm and every intensity exactly; both sides must keep the
//! same returns.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use hal::pcap::PcapFile;
use hal::velodyne::decode::PointDecoder;
use hal::velodyne::status::StatusCycleAssembler;
use hal::velodyne::{Calibration, Model, Packet, DATA_PORT};
use truthcart_tests::{bundled_data, peer_velodyne_points, run_ok, truthcart_bin};

/// (packet index, ring, firing time after the packet stamp in 10 ns steps): unique per return.
type Key = (u32, u8, i64);

/// One point in truthcart's sensor frame (x right, y forward, z up) and its intensity.
#[derive(Debug, Clone, Copy)]
struct PeerPoint {
    xyz: [f64; 3],
    intensity: f64,
}

fn key(packet: usize, ring: u8, t_us: f64) -> Key {
    (packet as u32, ring, (t_us * 100.0).round() as i64)
}

fn ours(pcap: &Path, model: Model, calibration: &Calibration) -> HashMap<Key, PeerPoint> {
    let decoder = PointDecoder::new(model, calibration).expect("decoder");
    let file = PcapFile::open(pcap).expect("pcap opens");
    let mut points = Vec::new();
    let mut out = HashMap::new();
    for (index, datagram) in file
        .datagrams(Some(DATA_PORT))
        .expect("datagrams")
        .enumerate()
    {
        points.clear();
        decoder
            .decode_bytes(datagram.payload, &mut points)
            .expect("valid packet");
        for p in &points {
            let previous = out.insert(
                key(index, p.ring, f64::from(p.t_us)),
                PeerPoint {
                    xyz: [f64::from(p.x), f64::from(p.y), f64::from(p.z)],
                    intensity: f64::from(p.intensity),
                },
            );
            assert!(previous.is_none(), "two returns share a key: {p:?}");
        }
    }
    out
}

fn peer(pcap: &Path, model: &str, calibration: Option<&str>) -> HashMap<Key, PeerPoint> {
    let mut points = HashMap::new();
    for [packet, ring, t_s, x, y, z, intensity, _stamp] in
        peer_velodyne_points(pcap, model, calibration)
    {
        // velodyne-decoder's frame is ROS's (x forward, y left): ours is (-y, x, z).
        let previous = points.insert(
            key(packet as usize, ring as u8, t_s * 1e6),
            PeerPoint {
                xyz: [-y, x, z],
                intensity,
            },
        );
        assert!(previous.is_none(), "peer: two returns share a key");
    }
    points
}

/// Asserts both decoders kept the same returns, within 1 mm and with equal intensities.
fn assert_agree(ours: &HashMap<Key, PeerPoint>, peer: &HashMap<Key, PeerPoint>, what: &str) {
    assert!(!ours.is_empty(), "{what}: no points decoded");
    let only_ours = ours.keys().filter(|k| !peer.contains_key(k)).count();
    let only_peer = peer.keys().filter(|k| !ours.contains_key(k)).count();
    assert_eq!(
        (only_ours, only_peer),
        (0, 0),
        "{what}: returns kept by one decoder only (ours {}, peer {})",
        ours.len(),
        peer.len()
    );
    let mut worst = 0.0f64;
    for (k, a) in ours {
        let b = &peer[k];
        let d = ((a.xyz[0] - b.xyz[0]).powi(2)
            + (a.xyz[1] - b.xyz[1]).powi(2)
            + (a.xyz[2] - b.xyz[2]).powi(2))
        .sqrt();
        worst = worst.max(d);
        assert!(
            d <= 1e-3,
            "{what}: point {k:?} differs by {d} m: {a:?} vs {b:?}"
        );
        assert_eq!(a.intensity, b.intensity, "{what}: intensity of {k:?}");
    }
    eprintln!("{what}: {} points agree, worst {:.2e} m", ours.len(), worst);
}

fn synth_hdl64e(dir: &Path) -> std::path::PathBuf {
    let pcap = dir.join("hdl64e.pcap");
    run_ok(
        Command::new(truthcart_bin())
            .args(["lidar", "synth", "--revolutions", "13", "--out"])
            .arg(&pcap)
            .arg("--calibration")
            .arg(bundled_data("velodyne/64e_s2.1-sztaki.yaml")),
    );
    pcap
}

#[test]
fn hdl64e_s2_synthetic_capture_matches_velodyne_decoder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = synth_hdl64e(dir.path());
    let yaml = bundled_data("velodyne/64e_s2.1-sztaki.yaml");
    let calibration = Calibration::load(&yaml).expect("calibration");
    let ours = ours(&pcap, Model::Hdl64eS2, &calibration);
    let peer = peer(&pcap, "HDL64E_S2", Some(yaml.to_str().expect("utf-8 path")));
    assert_agree(&ours, &peer, "HDL-64E S2, sztaki YAML");
}

#[test]
fn hdl64e_s2_streamed_calibration_reads_the_same_for_both() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = synth_hdl64e(dir.path());
    // Our assembler recovers the block from the status bytes ...
    let file = PcapFile::open(&pcap).expect("pcap");
    let mut assembler = StatusCycleAssembler::new();
    let block = file
        .datagrams(Some(DATA_PORT))
        .expect("datagrams")
        .filter_map(|d| {
            let p = Packet::new_checked(d.payload).ok()?;
            assembler.push(p.status_type(), p.status_value())
        })
        .next()
        .expect("a calibration block in 13 revolutions");
    let streamed = block.to_calibration().expect("block decodes");
    // ... and velodyne-decoder's own extractor must read the same unit from the same bytes.
    let ours = ours(&pcap, Model::Hdl64eS2, &streamed);
    let peer = peer(&pcap, "HDL64E_S2", Some("stream"));
    assert_agree(
        &ours,
        &peer,
        "HDL-64E S2, calibration from the status bytes",
    );
}

#[test]
fn hdl32e_real_capture_matches_velodyne_decoder() {
    let pcap = bundled_data("velodyne/hdl32e_real_capture.pcap");
    let ours = ours(&pcap, Model::Hdl32e, &Calibration::hdl32e());
    let peer = peer(&pcap, "HDL32E", None);
    assert_agree(&ours, &peer, "HDL-32E real capture");
}
