//! `truthcart sim run` with the camera: the run directory's frame store holds real Ladybug3
//! JPEG frames on the camera's clock, with per-frame sensor truth, reproducibly.

use std::path::Path;
use std::process::Command;

use hal::ladybug::frame::{Frame, Repr};
use hal::ladybug::Mode;
use hal::record::frame_store::FrameStore;
use hal::record::RunDir;
use truthcart_tests::{run_ok, truthcart_bin};

fn sim_run(out: &Path, seed: &str) {
    run_ok(
        Command::new(truthcart_bin())
            .args([
                "sim",
                "run",
                "--seconds",
                "1.05",
                "--resolution",
                "320x240",
                "--seed",
                seed,
            ])
            .arg("--out")
            .arg(out),
    );
}

#[test]
fn sim_run_records_camera_frames_with_truth_reproducibly() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    sim_run(&a, "3");
    sim_run(&b, "3");
    sim_run(&c, "4");
    let (ra, rb, rc) = (RunDir::new(&a), RunDir::new(&b), RunDir::new(&c));

    // The frame store: 10 fps on a camera clock that starts 44 ms in, so 10 or 11 frames.
    let store = FrameStore::open(&ra.camera_dir()).expect("frame store opens");
    store.verify().expect("every record's checksum holds");
    assert!((10..=11).contains(&store.len()), "{} frames", store.len());
    let mut last: Option<(u64, u32)> = None;
    for i in 0..store.len() {
        let meta = store.meta(i).expect("meta");
        let bytes = store.frame(i).expect("frame");
        assert_eq!(meta.mode, Mode::Jpeg);
        let frame = Frame::new_checked(bytes).expect("a Ladybug3 JPEG frame");
        frame.validate().expect("valid layout");
        frame
            .probe_planes(Some((160, 120)))
            .expect("24 grayscale JPEG planes of 160x120");
        let repr = Repr::parse(&frame).expect("parses");
        assert_eq!(Some(repr.info.sequence_id), meta.sequence);
        assert_eq!(repr.cycle_time(), meta.cycle_time);
        if let Some((t, seq)) = last {
            assert!(meta.t_host_ns > t, "arrival times increase");
            assert_eq!(repr.info.sequence_id, seq + 1, "no frame is missing");
            // The camera clock runs fast: frames slightly less than 100 ms apart.
            let dt = meta.t_host_ns - t;
            assert!(
                (99_000_000..100_500_000).contains(&dt),
                "{dt} ns between frames"
            );
        }
        last = Some((meta.t_host_ns, repr.info.sequence_id));
    }

    // Truth: six sensor poses per frame, unit quaternions, exposure before arrival.
    let truth = std::fs::read_to_string(ra.truth().camera_frames_csv()).expect("camera_frames.csv");
    let rows: Vec<Vec<f64>> = truth
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 2)
                .map(|(_, v)| v.parse::<f64>().expect("number"))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 6 * store.len());
    for r in &rows {
        let q = (r[7] * r[7] + r[8] * r[8] + r[9] * r[9] + r[10] * r[10]).sqrt();
        assert!((q - 1.0).abs() < 1e-6, "{r:?}");
        assert!(r[2] < r[3], "exposure {} before arrival {}", r[2], r[3]);
    }

    // run.toml records the scaled intrinsics of the simulated images.
    let cart = config::Config::load(ra.run_toml()).expect("run.toml loads");
    let s1 = cart.camera.sensors.get(config::camera::SensorId::S1);
    assert_eq!((s1.width, s1.height), (320, 240));
    assert!((s1.fx - 800.0 * 320.0 / 1616.0).abs() < 1e-9);

    // Same seed, same bytes; another seed, other bytes.
    for (x, y) in [
        (
            ra.camera_dir().join("frames.tcf"),
            rb.camera_dir().join("frames.tcf"),
        ),
        (
            ra.camera_dir().join("frames.idx"),
            rb.camera_dir().join("frames.idx"),
        ),
        (
            ra.truth().camera_frames_csv(),
            rb.truth().camera_frames_csv(),
        ),
        (ra.lidar_pcap(), rb.lidar_pcap()),
    ] {
        assert_eq!(
            std::fs::read(&x).expect("a"),
            std::fs::read(&y).expect("b"),
            "{}",
            x.display()
        );
    }
    assert_ne!(
        std::fs::read(ra.camera_dir().join("frames.tcf")).expect("a"),
        std::fs::read(rc.camera_dir().join("frames.tcf")).expect("c")
    );
}
