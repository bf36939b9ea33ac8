//! `truthcart sim query-poses` and `truthcart sim photos` on a short simulated run: query
//! photos of the run's building through the phone preset, where a marker in front of the
//! camera is detected where the pinhole projection of its true corners says, with the poses as
//! rendered in `truth.tum` and the camera in `camera.toml`; and bad inputs refused with one
//! clear line each.

use std::path::Path;
use std::process::Command;

use config::CameraDescription;
use hal::record::RunDir;
use sim::photos::{hand_held_rotation, phone_lens, PhotoCamera};
use sim::truth::{read_camera_poses_tum, write_camera_poses_tum, CameraPose};
use sim::World;
use truthcart_tests::{run, run_ok, truthcart_bin};

fn truthcart() -> Command {
    Command::new(truthcart_bin())
}

/// The failure's stderr: the command must fail, with one `error:` line and no panic.
fn fails(cmd: &mut Command) -> String {
    let out = run(cmd);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{cmd:?} succeeded: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    stderr
}

/// The marker's corners in E in OpenCV's order as a viewer facing it sees them: top-left,
/// top-right, bottom-right, bottom-left.
fn marker_corners(world: &World, id: u32) -> [[f64; 3]; 4] {
    let m = world.marker(id).expect("marker in the world");
    let c = world.marker_centre_m(m);
    let h = m.side_m / 2.0;
    let right = [-m.normal[1], m.normal[0]];
    let at = |sr: f64, su: f64| {
        [
            c[0] + sr * h * right[0],
            c[1] + sr * h * right[1],
            c[2] + su * h,
        ]
    };
    [at(-1.0, 1.0), at(1.0, 1.0), at(1.0, -1.0), at(-1.0, -1.0)]
}

/// A hand-held pose about a metre in front of marker `id`, a little off its axis, aimed at it.
fn facing_marker(world: &World, id: u32, t_s: f64) -> CameraPose {
    let m = world.marker(id).expect("marker in the world");
    let c = world.marker_centre_m(m);
    let n = m.normal;
    let centre = [
        c[0] + 1.1 * n[0] + 0.2 * n[1],
        c[1] + 1.1 * n[1] - 0.2 * n[0],
        c[2] + 0.35,
    ];
    let d = [c[0] - centre[0], c[1] - centre[1], c[2] - centre[2]];
    let heading = d[1].atan2(d[0]);
    let pitch = d[2].atan2(d[0].hypot(d[1]));
    CameraPose {
        t_s,
        centre,
        r_e_c: hand_held_rotation(heading + 0.08, pitch, 0.04),
    }
}

fn write_poses(path: &Path, poses: &[CameraPose]) {
    let mut text = Vec::new();
    write_camera_poses_tum(&mut text, poses).expect("format");
    std::fs::write(path, text).expect("write poses");
}

#[test]
fn query_photos_show_the_building_where_the_truth_says() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run_dir = tmp.path().join("run");
    run_ok(
        truthcart()
            .args([
                "sim",
                "run",
                "--seconds",
                "8",
                "--resolution",
                "404x308",
                "--out",
            ])
            .arg(&run_dir),
    );
    let truth = RunDir::new(&run_dir).truth();
    let world = World::load(truth.world_toml()).expect("the run's world");

    // Query poses drawn along the run's path.
    let drawn = tmp.path().join("drawn.tum");
    run_ok(
        truthcart()
            .args(["sim", "query-poses", "--count", "2", "--seed", "4", "--run"])
            .arg(&run_dir)
            .arg("--out")
            .arg(&drawn),
    );
    let mut poses = read_camera_poses_tum(&drawn).expect("query poses");
    assert_eq!(poses.len(), 2);
    // Then one in front of marker 1, and one of marker 2 from the other side of its axis.
    poses.insert(0, facing_marker(&world, 1, 0.0));
    poses.push(facing_marker(&world, 2, 3.0));
    let poses_file = tmp.path().join("poses.tum");
    write_poses(&poses_file, &poses);

    let photos = tmp.path().join("photos");
    run_ok(
        truthcart()
            .args(["sim", "photos", "--camera", "phone", "--seed", "3", "--run"])
            .arg(&run_dir)
            .arg("--poses")
            .arg(&poses_file)
            .arg("--out")
            .arg(&photos),
    );

    // The camera file describes the phone, and loads like any camera description.
    let camera = CameraDescription::load(photos.join("camera.toml")).expect("camera.toml");
    assert_eq!(camera, rig::intrinsics_description(&phone_lens()));
    assert!((camera.horizontal_fov_deg() - 65.0).abs() < 0.5);

    // One 8-bit RGB PNG per pose, of the camera's size.
    for i in 0..poses.len() {
        let file = std::fs::File::open(photos.join(format!("{i:04}.png"))).expect("photo");
        let decoder = png::Decoder::new(std::io::BufReader::new(file));
        let mut reader = decoder.read_info().expect("a PNG");
        let info = reader.info().clone();
        assert_eq!((info.width, info.height), (1920, 1080));
        assert_eq!(
            (info.color_type, info.bit_depth),
            (png::ColorType::Rgb, png::BitDepth::Eight)
        );
        let mut pixels = vec![0; reader.output_buffer_size().expect("size")];
        reader.next_frame(&mut pixels).expect("pixels");
        let mean = pixels.iter().map(|&v| f64::from(v)).sum::<f64>() / pixels.len() as f64;
        assert!((40.0..230.0).contains(&mean), "photo {i}: mean {mean}");
    }
    assert!(!photos.join(format!("{:04}.png", poses.len())).exists());

    // truth.tum holds the poses as rendered.
    let rendered = read_camera_poses_tum(&photos.join("truth.tum")).expect("truth.tum");
    assert_eq!(rendered.len(), poses.len());
    for (a, b) in rendered.iter().zip(&poses) {
        assert_eq!(a.t_s, b.t_s);
        for k in 0..3 {
            assert!((a.centre[k] - b.centre[k]).abs() < 1e-8);
            for j in 0..3 {
                assert!((a.r_e_c[k][j] - b.r_e_c[k][j]).abs() < 1e-9);
            }
        }
    }

    // The markers in front of the first and last poses are detected where the pinhole
    // projection (with the lens distortion) of their true corners says.
    for (photo, pose, id) in [
        (0, poses[0], 1),
        (poses.len() - 1, poses[poses.len() - 1], 2),
    ] {
        let image = photos.join(format!("{photo:04}.png"));
        let out = run_ok(
            truthcart()
                .args(["markers", "detect", "--json"])
                .arg(&image),
        );
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        let found = report["markers"]
            .as_array()
            .expect("markers")
            .iter()
            .find(|m| m["id"] == id)
            .unwrap_or_else(|| panic!("marker {id} not detected in {}: {report}", image.display()));
        let cam = PhotoCamera {
            lens: phone_lens(),
            pose,
        };
        for (k, corner) in marker_corners(&world, id).iter().enumerate() {
            let want = cam.project(*corner).expect("in front");
            assert!(cam.in_image(want));
            let got = [
                found["corners"][k][0].as_f64().expect("x"),
                found["corners"][k][1].as_f64().expect("y"),
            ];
            let err = (got[0] - want[0]).hypot(got[1] - want[1]);
            eprintln!("marker {id} corner {k}: {err:.3} px from its true projection");
            assert!(
                err < 1.0,
                "marker {id} corner {k}: detected {got:?}, projected {want:?} ({err:.2} px)"
            );
        }
    }

    // The same seed writes the same bytes; another seed another exposure and noise.
    let again = tmp.path().join("again");
    let first = tmp.path().join("first.tum");
    write_poses(&first, &poses[..1]);
    for (dir, seed) in [(&again, "3"), (&tmp.path().join("other"), "4")] {
        run_ok(
            truthcart()
                .args([
                    "sim", "photos", "--camera", "phone", "--seed", seed, "--run",
                ])
                .arg(&run_dir)
                .arg("--poses")
                .arg(&first)
                .arg("--out")
                .arg(dir),
        );
    }
    let bytes = |p: &Path| std::fs::read(p.join("0000.png")).expect("photo");
    assert_eq!(bytes(&photos), bytes(&again));
    assert_ne!(bytes(&photos), bytes(&tmp.path().join("other")));

    // Bad inputs: one clear line each, naming the file (and line, or key).
    let photos_with = |camera: &str, poses: &Path, run: &Path| {
        let mut cmd = truthcart();
        cmd.args(["sim", "photos", "--camera", camera, "--run"])
            .arg(run)
            .arg("--poses")
            .arg(poses)
            .arg("--out")
            .arg(tmp.path().join("bad"));
        cmd
    };
    let no_fy = tmp.path().join("cam.toml");
    std::fs::write(
        &no_fy,
        "width = 640\nheight = 480\nfx = 500.0\ncx = 320.0\ncy = 240.0\n",
    )
    .expect("write");
    let e = fails(&mut photos_with(
        no_fy.to_str().expect("utf-8"),
        &first,
        &run_dir,
    ));
    assert!(
        e.contains("cam.toml: missing key `fy`") && e.lines().count() == 1,
        "{e}"
    );
    let malformed = tmp.path().join("malformed.tum");
    std::fs::write(&malformed, "# t x y z qx qy qz qw\n0 1.0 2.0 1.5 0 0 0\n").expect("write");
    let e = fails(&mut photos_with("phone", &malformed, &run_dir));
    assert!(
        e.contains("malformed.tum:2: expected 8 numbers") && e.lines().count() == 1,
        "{e}"
    );
    let empty = tmp.path().join("empty.tum");
    std::fs::write(&empty, "").expect("write");
    let e = fails(&mut photos_with("phone", &empty, &run_dir));
    assert!(e.contains("empty.tum") && e.contains("no pose"), "{e}");
    let e = fails(&mut photos_with("phone", &first, tmp.path()));
    assert!(e.contains("not a simulated run"), "{e}");
    let e = fails(
        truthcart()
            .args(["sim", "query-poses", "--count", "0", "--run"])
            .arg(&run_dir)
            .arg("--out")
            .arg(tmp.path().join("none.tum")),
    );
    assert!(e.contains("--count 0"), "{e}");
}
