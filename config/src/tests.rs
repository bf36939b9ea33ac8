//! Tests of the whole crate through its public API.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::*;

fn parse(text: &str) -> Result<Config, ConfigErrors> {
    Config::from_toml_str(text, "cart.toml")
}

fn errors_of(text: &str) -> Vec<String> {
    match parse(text) {
        Ok(_) => panic!("expected errors for:\n{text}"),
        Err(e) => e.iter().map(|e| e.to_string()).collect(),
    }
}

fn one_error(text: &str) -> String {
    let errors = errors_of(text);
    assert_eq!(errors.len(), 1, "{errors:#?}");
    errors[0].clone()
}

// ---------------------------------------------------------------- defaults and round trips

#[test]
fn empty_file_is_the_default() {
    assert_eq!(parse("").unwrap(), Config::default());
    assert_eq!(
        parse("# nothing but a comment\n\n").unwrap(),
        Config::default()
    );
    assert_eq!(
        parse("[lidar]\n[camera]\n[camera.sensors.s3]\n").unwrap(),
        Config::default()
    );
}

#[test]
fn default_is_valid() {
    Config::default().validate().unwrap();
}

#[test]
fn default_toml_parses_back_to_default() {
    let text = Config::default_toml();
    assert_eq!(parse(&text).unwrap(), Config::default());
}

#[test]
fn default_toml_comments_every_key() {
    let text = Config::default_toml();
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        let is_key = !line.starts_with('#') && !line.starts_with('[') && line.contains(" = ");
        let is_optional = line.starts_with("# ") && is_key_line(&line[2..]);
        if is_key || is_optional {
            let above = lines[i - 1];
            assert!(
                above.starts_with("# ") && !is_key_line(&above[2..]),
                "key without a comment: {line}"
            );
        }
    }
}

fn is_key_line(s: &str) -> bool {
    s.split_once(" = ").is_some_and(|(k, _)| {
        !k.is_empty()
            && k.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
    })
}

/// Uncommenting the optional keys gives a valid config, and then the template lists exactly the
/// keys a fully populated config serializes: no key is missing from `truthcart config default`.
#[test]
fn default_toml_lists_every_key() {
    let text: String = Config::default_toml()
        .lines()
        .map(|l| match l.strip_prefix("# ") {
            Some(rest) if is_key_line(rest) => format!("{rest}\n"),
            _ => format!("{l}\n"),
        })
        .collect();
    let all = parse(&text).unwrap();
    assert!(all.lidar.calibration.is_some() && all.camera.guid.is_some());

    let mut full = all.clone();
    full.camera.backend = CameraBackend::Replay;
    let from_template = keys(&toml::from_str(&text).unwrap());
    let from_struct = keys(&toml::Table::try_from(&full).unwrap());
    assert_eq!(from_template, from_struct);
}

fn keys(table: &toml::Table) -> BTreeSet<String> {
    fn walk(t: &toml::Table, prefix: &str, out: &mut BTreeSet<String>) {
        for (k, v) in t {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(sub) => walk(sub, &path, out),
                _ => {
                    out.insert(path);
                }
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(table, "", &mut out);
    out
}

#[test]
fn to_toml_round_trips_a_non_default_config() {
    let mut c = Config::default();
    c.lidar.model = LidarModel::Hdl32e;
    c.lidar.calibration = Some(PathBuf::from("/etc/truthcart/32e.yaml"));
    c.lidar.sensor_address = Some("192.168.1.201".parse().unwrap());
    c.camera.guid = Some(CameraGuid(0xffff_ffff_ffff_fff0));
    c.camera.sensors.s2.fx = 812.25;
    c.markers.facing_sensors = vec![SensorId::S1, SensorId::S3];
    c.noise.robust_kernel = RobustKernel::Cauchy;
    c.ipc.service_prefix = "cart2/truthcart".to_owned();
    let text = c.to_toml().unwrap();
    assert_eq!(parse(&text).unwrap(), c, "{text}");
    assert!(text.contains("guid = \"0xfffffffffffffff0\""), "{text}");
}

// ---------------------------------------------------------------- errors

#[test]
fn unknown_key_names_key_table_and_line() {
    let e = one_error("[lidar]\nport = 2368\n\nexpected_rmp = 600\n");
    assert!(
        e.starts_with("cart.toml:4:1: unknown key `expected_rmp` in [lidar] (expected one of: model, bind_address,"),
        "{e}"
    );
    assert!(e.contains("expected_rpm"), "{e}");

    let e = one_error("[camera.sensors.s1]\nfx = 800.0\nfocal = 3\n");
    assert!(
        e.starts_with("cart.toml:3:1: unknown key `focal` in [camera.sensors.s1]"),
        "{e}"
    );

    let e = one_error("[camera.sensors.s6]\n");
    assert!(
        e.starts_with("cart.toml:1:17: unknown key `s6` in [camera.sensors]"),
        "{e}"
    );

    let e = one_error("\n[lidarr]\n");
    assert!(
        e.starts_with("cart.toml:2:2: unknown key `lidarr` at the top level"),
        "{e}"
    );

    let e = one_error("markers.range_model.p3 = 1.0\n");
    assert!(
        e.starts_with("cart.toml:1:21: unknown key `p3` in [markers.range_model]"),
        "{e}"
    );
}

#[test]
fn unknown_key_error_is_structured() {
    let errors = parse("[noise]\nhuber = 1\n").unwrap_err();
    match &errors.errors()[0] {
        ConfigError::UnknownKey {
            at,
            key,
            table,
            expected,
        } => {
            assert_eq!((at.line, at.column), (Some(2), Some(1)));
            assert_eq!((key.as_str(), table.as_str()), ("huber", "noise"));
            assert!(expected.iter().any(|k| k == "robust_kernel"));
        }
        other => panic!("{other}"),
    }
    assert_eq!(errors.errors()[0].key().as_deref(), Some("noise.huber"));
}

#[test]
fn out_of_range_names_key_value_range_and_line() {
    let e = one_error("[lidar]\n\n\n\n\n\nexpected_rpm = 2000\n");
    assert_eq!(
        e,
        "cart.toml:7: lidar.expected_rpm = 2000 is out of range 300..=1200"
    );

    let e = one_error("[lidar]\ncut_angle_deg = 360.0\n");
    assert_eq!(
        e,
        "cart.toml:2: lidar.cut_angle_deg = 360.0 is out of range 0..360"
    );

    let e = one_error("[camera.sensors.s4]\nyaw_deg = -270\n");
    assert_eq!(
        e,
        "cart.toml:2: camera.sensors.s4.yaw_deg = -270 is out of range -180..=180"
    );

    let e = one_error("[markers]\nrange_model = { sigma_m = 0.0 }\n");
    assert_eq!(
        e,
        "cart.toml:2: markers.range_model.sigma_m = 0.0 is out of range 0.0001..=10"
    );

    let e = one_error("noise.bearing_sigma_deg = nan\n");
    assert!(
        e.starts_with("cart.toml:1: noise.bearing_sigma_deg = nan is out of range"),
        "{e}"
    );
}

#[test]
fn wrong_type_names_key_and_line() {
    let e = one_error("[lidar]\nport = \"2368\"\n");
    assert_eq!(
        e,
        "cart.toml:2:8: lidar.port: invalid type: string \"2368\", expected an integer 0..=65535"
    );

    let e = one_error("[lidar]\nport = 70000\n");
    assert!(
        e.starts_with("cart.toml:2:8: lidar.port: invalid value: integer `70000`"),
        "{e}"
    );

    let e = one_error("[camera]\nmode = \"format7_9\"\n");
    assert!(
        e.starts_with("cart.toml:2:8: camera.mode: unknown variant `format7_9`, expected one of"),
        "{e}"
    );

    let e = one_error("[recording]\nfsync_interval_ms = 1.5\n");
    assert!(
        e.starts_with("cart.toml:2:21: recording.fsync_interval_ms: invalid type"),
        "{e}"
    );

    let e = one_error("lidar = 5\n");
    assert_eq!(
        e,
        "cart.toml:1:9: lidar: expected a table [lidar], found integer"
    );

    // An array of tables would otherwise fill s0, s1, ... by position.
    let e = one_error("[[camera.sensors]]\nfx = 1\n");
    assert!(
        e.starts_with("cart.toml:1:") && e.contains("camera.sensors: expected a table"),
        "{e}"
    );

    let e = one_error("lidar.model = 5\n");
    assert!(
        e.starts_with("cart.toml:1:15: lidar.model: expected a string"),
        "{e}"
    );

    let e = one_error("[lidar]\nbind_address = \"localhost\"\n");
    assert!(e.starts_with("cart.toml:2:16: lidar.bind_address: "), "{e}");

    let e = one_error("[markers]\nfacing_sensors = [\"s1\", \"left\"]\n");
    assert!(
        e.starts_with("cart.toml:2:25: markers.facing_sensors: unknown variant `left`"),
        "{e}"
    );
}

#[test]
fn all_errors_are_reported_in_line_order() {
    let text = "\
[lidar]
foo = 1
expected_rpm = 2000
port = \"x\"

[camera]
jpeg_quality = 0
bar = true

[camera.sensors.s1]
fx = \"wide\"

[noise]
bearing_sigma_deg = -1.0
";
    let errors = errors_of(text);
    let lines: Vec<&str> = errors
        .iter()
        .map(|e| e.split(": ").next().unwrap_or_default())
        .collect();
    assert_eq!(
        lines,
        [
            "cart.toml:2:1",
            "cart.toml:3",
            "cart.toml:4:8",
            "cart.toml:7",
            "cart.toml:8:1",
            "cart.toml:11:6",
            "cart.toml:14"
        ],
        "{errors:#?}"
    );
    let display = parse(text).unwrap_err().to_string();
    assert_eq!(display.lines().count(), 7, "{display}");
}

#[test]
fn syntax_errors_have_line_and_column() {
    let errors = errors_of("[lidar]\nport = = 1\n");
    assert!(
        errors[0].starts_with("cart.toml:2:8: TOML syntax error:"),
        "{errors:#?}"
    );
    let errors = errors_of("[lidar]\nport = 1\nport = 2\n");
    assert!(errors[0].starts_with("cart.toml:3:"), "{errors:#?}");
}

#[test]
fn rules_across_keys_point_at_the_key_that_is_in_the_file() {
    let e = one_error("[camera]\nbackend = \"dc1394\"\nmode = \"format7_0\"\n");
    assert_eq!(
        e,
        "cart.toml:3: camera.frame_rate_hz = 10 (default): above 6.5 Hz, the fastest rate of \
         camera.mode = \"format7_0\""
    );
    let e = one_error("[camera]\nframe_rate_hz = 20\n");
    assert!(
        e.starts_with("cart.toml:2: camera.frame_rate_hz = 20: above 15 Hz"),
        "{e}"
    );

    let e = one_error("[lidar]\nmin_range_m = 30.0\nmax_range_m = 20.0\n");
    assert!(
        e.starts_with("cart.toml:2: lidar.min_range_m = 30.0: must be below"),
        "{e}"
    );

    // Keys that were removed because nothing read them are unknown keys now, by name.
    let e = one_error("[lidar]\nposition_port = 8308\n");
    assert!(e.contains("position_port"), "{e}");

    let e = one_error("[camera]\nsensor_buffer_index = [0, 1, 2, 3, 4, 4]\n");
    assert!(
        e.starts_with("cart.toml:2: camera.sensor_buffer_index = [0, 1, 2, 3, 4, 4]"),
        "{e}"
    );

    let e = one_error("[markers]\nfacing_sensors = [\"s1\", \"s1\"]\n");
    assert!(e.contains("sensor s1 is listed twice"), "{e}");

    let e = one_error("[ipc]\nservice_prefix = \"/truthcart\"\n");
    assert!(
        e.starts_with("cart.toml:2: ipc.service_prefix = \"/truthcart\": must be"),
        "{e}"
    );

    let e = one_error(
        "[camera]\nmode = \"format7_0\"\nframe_rate_hz = 5\n[ipc]\nmax_frame_bytes = 2000000\n",
    );
    assert!(
        e.starts_with("cart.toml:5: ipc.max_frame_bytes = 2000000: a frame of"),
        "{e}"
    );
}

#[test]
fn validate_checks_a_config_built_in_code() {
    let mut c = Config::default();
    c.lidar.expected_rpm = 100;
    c.markers.side_length_m = 0.0;
    let e = c.validate().unwrap_err();
    assert_eq!(e.len(), 2);
    assert_eq!(
        e.to_string(),
        "lidar.expected_rpm = 100 (default) is out of range 300..=1200\n\
         markers.side_length_m = 0 (default) is out of range 0.005..=2"
    );
}

// ---------------------------------------------------------------- files and paths

#[test]
fn missing_files_are_named_with_key_path_and_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("survey.csv"), "id,x,y\n").unwrap();
    let cfg = dir.path().join("cart.toml");
    std::fs::write(
        &cfg,
        "[lidar]\ncalibration = \"calib/db.xml\"\n[markers]\nlandmarks = \"survey.csv\"\n",
    )
    .unwrap();
    let errors = Config::load(&cfg).unwrap_err();
    assert_eq!(errors.len(), 1, "{errors}");
    let e = errors.to_string();
    let expected_path = std::path::absolute(dir.path())
        .unwrap()
        .join("calib/db.xml");
    assert_eq!(
        e,
        format!(
            "{}:2: lidar.calibration = \"calib/db.xml\": file not found (looked for {})",
            cfg.display(),
            expected_path.display()
        )
    );

    let c = parse("[lidar]\ncalibration = \"calib/db.xml\"\n").unwrap();
    let e = c.check_files(dir.path()).unwrap_err().to_string();
    assert!(
        e.starts_with("lidar.calibration = \"calib/db.xml\": file not found"),
        "{e}"
    );
    let c = parse("markers.landmarks = \"survey.csv\"\n").unwrap();
    c.check_files(dir.path()).unwrap();
    let e = c
        .check_files(Path::new("/nonexistent"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("markers.landmarks") && e.contains("/nonexistent/survey.csv"),
        "{e}"
    );
}

#[test]
fn replay_inputs_are_checked_only_for_their_backend() {
    let c = parse("[camera]\nreplay_path = \"/nope\"\n").unwrap();
    c.check_files(Path::new("/")).unwrap();
    let c = parse("[camera]\nbackend = \"replay\"\nreplay_path = \"/nope\"\n").unwrap();
    assert!(c.check_files(Path::new("/")).is_err());
    let dir = tempfile::tempdir().unwrap();
    let c = parse(&format!(
        "[camera]\nbackend = \"replay\"\nreplay_path = \"{}\"\n",
        dir.path().display()
    ))
    .unwrap();
    c.check_files(Path::new("/")).unwrap();
}

#[test]
fn load_resolves_relative_paths_against_the_config_directory() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("db.xml"), "<xml/>").unwrap();
    let cfg = dir.path().join("cart.toml");
    std::fs::write(
        &cfg,
        "lidar.calibration = \"db.xml\"\nrecording.directory = \"runs\"\n",
    )
    .unwrap();
    let c = Config::load(&cfg).unwrap();
    let base = std::path::absolute(dir.path()).unwrap();
    assert_eq!(c.lidar.calibration, Some(base.join("db.xml")));
    assert_eq!(c.recording.directory, base.join("runs"));
}

#[test]
fn load_reports_an_unreadable_file() {
    let e = Config::load("/nonexistent/cart.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("cannot read config /nonexistent/cart.toml: "),
        "{e}"
    );
}

// ---------------------------------------------------------------- extrinsic convention

fn mat_vec(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|j| r[i][j] * v[j]).sum())
}

fn assert_close(a: [f64; 3], b: [f64; 3], tol: f64) {
    for i in 0..3 {
        assert!((a[i] - b[i]).abs() < tol, "{a:?} != {b:?}");
    }
}

fn sensor(roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> SensorConfig {
    SensorConfig {
        roll_deg,
        pitch_deg,
        yaw_deg,
        ..SensorConfig::default_for(SensorId::S0)
    }
}

#[test]
fn neutral_camera_looks_forward_with_image_right_to_the_cart_right() {
    let r = sensor(0.0, 0.0, 0.0).r_p_s();
    assert_close(mat_vec(&r, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0], 1e-12); // optical axis: forward
    assert_close(mat_vec(&r, [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], 1e-12); // image right: right
    assert_close(mat_vec(&r, [0.0, 1.0, 0.0]), [0.0, 0.0, -1.0], 1e-12); // image down: down
}

#[test]
fn positive_yaw_is_counter_clockwise_seen_from_above() {
    assert_close(
        sensor(0.0, 0.0, 90.0).optical_axis_p(),
        [0.0, 1.0, 0.0],
        1e-12,
    );
    assert_close(
        sensor(0.0, 0.0, -90.0).optical_axis_p(),
        [0.0, -1.0, 0.0],
        1e-12,
    );
    assert_close(
        sensor(0.0, 0.0, 180.0).optical_axis_p(),
        [-1.0, 0.0, 0.0],
        1e-12,
    );
}

#[test]
fn pitch_and_roll_signs() {
    // Positive pitch looks down; -90 looks straight up.
    assert!(sensor(0.0, 10.0, 0.0).optical_axis_p()[2] < 0.0);
    assert_close(
        sensor(0.0, -90.0, 0.0).optical_axis_p(),
        [0.0, 0.0, 1.0],
        1e-12,
    );
    // Positive roll: clockwise seen from behind, the image's right edge goes down.
    let r = sensor(10.0, 0.0, 0.0).r_p_s();
    let right = mat_vec(&r, [1.0, 0.0, 0.0]);
    assert!(right[2] < 0.0 && right[1] < 0.0, "{right:?}");
    assert_close(mat_vec(&r, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0], 1e-12);
}

#[test]
fn default_s1_looks_at_the_cart_right_side() {
    let c = Config::default();
    let axis = c.camera.sensors.s1.optical_axis_p();
    assert!(axis[1] < -0.99, "{axis:?}");
    assert!(axis[0].abs() < 0.1 && axis[2].abs() < 1e-12, "{axis:?}");
    assert_eq!(c.markers.facing_sensors, vec![SensorId::S1]);
}

#[test]
fn default_sensor_poses_follow_the_design_yaws() {
    let c = Config::default();
    let yaws = [-16.93, -86.0279, -162.978, 121.8812, 56.4392];
    for (id, s) in c.camera.sensors.iter() {
        let r = s.r_p_s();
        // Orthonormal with determinant +1.
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-12, "{id}: {r:?}");
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        assert!((det - 1.0).abs() < 1e-12, "{id}");
        let axis = s.optical_axis_p();
        let t = s.t_p_s();
        if id == SensorId::S5 {
            assert_close(axis, [0.0, 0.0, 1.0], 1e-12);
            assert_close(t, [0.0, 0.0, 0.05], 1e-12);
        } else {
            let yaw = yaws[id.index()];
            assert_eq!(s.yaw_deg, yaw);
            let want = [yaw.to_radians().cos(), yaw.to_radians().sin(), 0.0];
            assert_close(axis, want, 1e-12);
            // Translation is 40 mm out along the axis, to the millimetre.
            assert_close(t, want.map(|v| 0.04 * v), 0.0011);
        }
        assert_eq!(s.camera_matrix()[0], [800.0, 0.0, 807.5]);
        assert_eq!(s.distortion(), [0.0; 5]);
    }
}

#[test]
fn a_sensor_table_overrides_only_its_keys_and_keeps_that_sensors_defaults() {
    let c = parse("[camera.sensors.s1]\nfx = 812.5\nz_m = 0.3\n").unwrap();
    let s1 = &c.camera.sensors.s1;
    assert_eq!((s1.fx, s1.z_m), (812.5, 0.3));
    assert_eq!(s1.yaw_deg, -86.0279);
    assert_eq!(s1.fy, 800.0);
    assert_eq!(c.camera.sensors.s0, SensorConfig::default_for(SensorId::S0));
}

// ---------------------------------------------------------------- each section, non-default

#[test]
fn lidar_section() {
    let c = parse(
        r#"
[lidar]
model = "hdl32e"
bind_address = "0.0.0.0"
port = 2369
sensor_address = "192.168.3.43"
bind_device = "enp3s0"
calibration = "hdl32e.yaml"
expected_rpm = 1200
receive_buffer_bytes = 33554432
cut_angle_deg = 180.5
min_range_m = 0.5
max_range_m = 70
"#,
    )
    .unwrap();
    let l = &c.lidar;
    assert_eq!(l.model, LidarModel::Hdl32e);
    assert_eq!(l.port, 2369);
    assert_eq!(l.sensor_address, Some("192.168.3.43".parse().unwrap()));
    assert_eq!(l.bind_device.as_deref(), Some("enp3s0"));
    assert_eq!(l.calibration, Some(PathBuf::from("hdl32e.yaml")));
    assert_eq!(l.expected_rpm, 1200);
    assert_eq!(l.scan_rate_hz(), 20.0);
    assert_eq!(l.receive_buffer_bytes, 32 << 20);
    assert_eq!(
        (l.cut_angle_deg, l.min_range_m, l.max_range_m),
        (180.5, 0.5, 70.0)
    );

    let e = one_error("lidar.bind_device = \"a/b\"\n");
    assert!(e.contains("not an interface name"), "{e}");
}

#[test]
fn camera_section() {
    let c = parse(
        r#"
[camera]
backend = "simulator"
guid = "00b09d0100a1b2c3"
mode = "format7_3"
frame_rate_hz = 30
jpeg_quality = 95
dma_buffers = 16
bayer_order = "gbrg"
sensor_buffer_index = [5, 4, 3, 2, 1, 0]

[camera.sensors.s0]
width = 1616
height = 1232
fx = 801.5
fy = 799.5
cx = 810.25
cy = 612.0
k1 = -0.31
k2 = 0.12
p1 = 0.001
p2 = -0.002
k3 = -0.02
x_m = 0.05
y_m = -0.01
z_m = 0.45
roll_deg = 90
pitch_deg = 5
yaw_deg = -17
"#,
    )
    .unwrap();
    let cam = &c.camera;
    assert_eq!(cam.backend, CameraBackend::Simulator);
    assert_eq!(cam.guid, Some(CameraGuid(0x00b0_9d01_00a1_b2c3)));
    assert_eq!(cam.mode, VideoMode::Format7_3);
    assert!(cam.mode.is_jpeg() && cam.mode.is_half_height());
    assert_eq!(
        (cam.frame_rate_hz, cam.jpeg_quality, cam.dma_buffers),
        (30.0, 95, 16)
    );
    assert_eq!(cam.bayer_order, BayerOrder::Gbrg);
    assert_eq!(cam.sensor_at_buffer_index(0), Some(SensorId::S5));
    let s0 = &cam.sensors.s0;
    assert_eq!(
        s0.camera_matrix(),
        [[801.5, 0.0, 810.25], [0.0, 799.5, 612.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(s0.distortion(), [-0.31, 0.12, 0.001, -0.002, -0.02]);
    assert_eq!(s0.t_p_s(), [0.05, -0.01, 0.45]);
    assert_eq!((s0.roll_deg, s0.pitch_deg, s0.yaw_deg), (90.0, 5.0, -17.0));

    assert_eq!(
        parse("camera.guid = 12345\n").unwrap().camera.guid,
        Some(CameraGuid(12345))
    );
    let e = one_error("camera.guid = \"0xnothex\"\n");
    assert!(
        e.starts_with("cart.toml:1:15: camera.guid: `0xnothex` is not a GUID"),
        "{e}"
    );
    let e = one_error("camera.guid = -1\n");
    assert!(e.contains("negative"), "{e}");
}

#[test]
fn markers_section() {
    let c = parse(
        r#"
[markers]
dictionary = "4x4_50"
side_length_m = 0.055
height_m = 1.1
landmarks = "survey.csv"
unknown_ids = "ignore"
range_method = "pnp"
keyframe_threshold_px = 80
facing_sensors = ["s1", "s4"]

[markers.range_model]
p1 = 3289.13
p2 = 1258047.9
q1 = 5262.79
q2 = 208447.7
mu_m = 0.0014
sigma_m = 0.0229
"#,
    )
    .unwrap();
    let m = &c.markers;
    assert_eq!(m.dictionary, ArucoDictionary::D4x4_50);
    assert_eq!((m.side_length_m, m.height_m), (0.055, 1.1));
    assert_eq!(m.landmarks, Some(PathBuf::from("survey.csv")));
    assert_eq!(m.unknown_ids, UnknownIds::Ignore);
    assert_eq!(m.range_method, RangeMethod::Pnp);
    assert_eq!(m.keyframe_threshold_px, 80.0);
    assert_eq!(m.facing_sensors, vec![SensorId::S1, SensorId::S4]);
    assert_eq!(m.range_model, RangeModel::MARKER_55MM);
}

#[test]
fn aruco_dictionaries_have_one_name_in_toml_display_and_fromstr() {
    let d = |s: &str| {
        parse(&format!("markers.dictionary = \"{s}\"\n"))
            .unwrap()
            .markers
            .dictionary
    };
    for dict in ArucoDictionary::ALL {
        // The TOML name (serde) is the Display name is what FromStr reads back.
        assert_eq!(d(dict.as_str()), dict);
        assert_eq!(dict.to_string(), dict.as_str());
        assert_eq!(dict.as_str().parse::<ArucoDictionary>(), Ok(dict));
        // OpenCV's spelling of the same name (DICT_6X6_250) reads too.
        let opencv = format!("DICT_{}", dict.as_str().to_ascii_uppercase());
        assert_eq!(opencv.parse::<ArucoDictionary>(), Ok(dict));
        if dict != ArucoDictionary::ArucoOriginal {
            let (bits, count) = dict.as_str().split_once('_').unwrap();
            assert_eq!(bits, format!("{0}x{0}", dict.bits()));
            assert_eq!(count, dict.id_count().to_string());
        }
    }
    // OpenCV's order: the position in ALL is OpenCV's PredefinedDictionaryType.
    let index = |dict| ArucoDictionary::ALL.iter().position(|&a| a == dict);
    assert_eq!(index(ArucoDictionary::D6x6_250), Some(10));
    assert_eq!(index(ArucoDictionary::ArucoOriginal), Some(16));
    assert_eq!((d("6x6_250").id_count(), d("6x6_250").bits()), (250, 6));
    assert_eq!((d("4x4_100").id_count(), d("4x4_100").bits()), (100, 4));
    assert_eq!(
        (d("aruco_original").id_count(), d("aruco_original").bits()),
        (1024, 5)
    );
    assert_eq!(ArucoDictionary::default(), ArucoDictionary::D6x6_250);
    assert_eq!(
        " 4X4_50 ".parse::<ArucoDictionary>(),
        Ok(ArucoDictionary::D4x4_50)
    );
}

#[test]
fn an_unknown_aruco_dictionary_lists_the_valid_ones() {
    let err = "6x6_251".parse::<ArucoDictionary>().unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("unknown ArUco dictionary \"6x6_251\""),
        "{text}"
    );
    for d in ArucoDictionary::ALL {
        assert!(text.contains(d.as_str()), "{text}");
    }
    assert!("".parse::<ArucoDictionary>().is_err());
    assert!("dict_".parse::<ArucoDictionary>().is_err());
    // The configuration refuses the same name, naming the key.
    let e = parse("markers.dictionary = \"6x6_251\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("markers.dictionary"), "{e}");
}

#[test]
fn range_model_reproduces_the_thesis_curve() {
    let m = RangeModel::MARKER_82MM;
    // Monotonically decreasing over plausible areas, metres-scale at a few thousand px^2.
    let near = m.range_m(20_000.0);
    let far = m.range_m(500.0);
    assert!(near < far, "{near} {far}");
    assert!(
        (0.1..3.0).contains(&near) && (1.0..10.0).contains(&far),
        "{near} {far}"
    );
}

#[test]
fn noise_section() {
    let c = parse(
        r#"
[noise]
start_x_m = 3.5
start_y_m = -2.0
start_yaw_deg = 90
start_sigma_x_m = 0.05
start_sigma_y_m = 0.06
start_sigma_yaw_deg = 2
odometry_sigma_x_m = 0.1
odometry_sigma_y_m = 0.12
odometry_sigma_yaw_deg = 0.25
landmark_prior_sigma_m = 0.1
bearing_sigma_deg = 0.5
pnp_range_sigma_m = 0.02
robust_kernel = "cauchy"
robust_kernel_parameter = 2.385
"#,
    )
    .unwrap();
    let n = &c.noise;
    assert_eq!(
        (n.start_x_m, n.start_y_m, n.start_yaw_deg),
        (3.5, -2.0, 90.0)
    );
    assert_eq!(
        (n.start_sigma_x_m, n.start_sigma_y_m, n.start_sigma_yaw_deg),
        (0.05, 0.06, 2.0)
    );
    assert_eq!(
        (
            n.odometry_sigma_x_m,
            n.odometry_sigma_y_m,
            n.odometry_sigma_yaw_deg
        ),
        (0.1, 0.12, 0.25)
    );
    assert_eq!(
        (
            n.landmark_prior_sigma_m,
            n.bearing_sigma_deg,
            n.pnp_range_sigma_m
        ),
        (0.1, 0.5, 0.02)
    );
    assert_eq!(
        (n.robust_kernel, n.robust_kernel_parameter),
        (RobustKernel::Cauchy, 2.385)
    );
    assert_eq!(
        parse("noise.robust_kernel = \"none\"")
            .unwrap()
            .noise
            .robust_kernel,
        RobustKernel::None
    );

    let d = NoiseConfig::default();
    assert_eq!((d.start_x_m, d.start_y_m, d.start_yaw_deg), (0.0, 1.2, 0.0));
    assert_eq!(
        (d.odometry_sigma_x_m, d.odometry_sigma_yaw_deg),
        (0.15, 0.5)
    );
}

#[test]
fn fusion_section() {
    let c = parse(
        r#"
[fusion]
odometry_deskew = false
odometry_voxel_size_m = 0.5
odometry_max_points_per_voxel = 10
odometry_local_map_radius_m = 30
odometry_initial_threshold_m = 1.0
odometry_min_motion_m = 0.05
odometry_max_iterations = 100
odometry_convergence = 1e-6
smoother_relinearize_threshold = 0.01
smoother_relinearize_skip = 10
batch_after_run = false
"#,
    )
    .unwrap();
    let f = &c.fusion;
    assert!(!f.odometry_deskew && !f.batch_after_run);
    assert_eq!(
        (f.odometry_voxel_size_m, f.odometry_max_points_per_voxel),
        (0.5, 10)
    );
    assert_eq!(
        (
            f.odometry_local_map_radius_m,
            f.odometry_initial_threshold_m
        ),
        (30.0, 1.0)
    );
    assert_eq!(
        (f.odometry_min_motion_m, f.odometry_max_iterations),
        (0.05, 100)
    );
    assert_eq!(f.odometry_convergence, 1e-6);
    assert_eq!(
        (
            f.smoother_relinearize_threshold,
            f.smoother_relinearize_skip
        ),
        (0.01, 10)
    );
}

#[test]
fn recording_and_ipc_sections() {
    let c = parse(
        r#"
[recording]
directory = "/data/runs"
fsync_interval_ms = 250
min_free_bytes = 0
write_buffer_bytes = 4194304

[ipc]
service_prefix = "cart7"
max_subscribers = 2
lidar_buffer_packets = 8192
camera_buffer_frames = 4
max_frame_bytes = 33554432
wait_deadline_ms = 200
control_socket = "/run/cart7/control.sock"
"#,
    )
    .unwrap();
    let r = &c.recording;
    assert_eq!(r.directory, PathBuf::from("/data/runs"));
    assert_eq!(
        (r.fsync_interval_ms, r.min_free_bytes, r.write_buffer_bytes),
        (250, 0, 4 << 20)
    );
    let i = &c.ipc;
    assert_eq!(i.service("lidar/packets"), "cart7/lidar/packets");
    assert_eq!(
        (
            i.max_subscribers,
            i.lidar_buffer_packets,
            i.camera_buffer_frames
        ),
        (2, 8192, 4)
    );
    assert_eq!((i.max_frame_bytes, i.wait_deadline_ms), (32 << 20, 200));
    assert_eq!(i.control_socket, PathBuf::from("/run/cart7/control.sock"));
    assert_eq!(
        Config::default().recording.directory,
        PathBuf::from("/var/lib/truthcart/runs")
    );
    assert_eq!(Config::default().recording.fsync_interval_ms, 1000);
    assert_eq!(Config::default().ipc.service_prefix, "truthcart");
}

#[test]
fn camera_sim_resolution() {
    let c = parse("[camera]\nbackend = \"simulator\"\nsim_width = 64\nsim_height = 48\n").unwrap();
    assert_eq!((c.camera.sim_width, c.camera.sim_height), (64, 48));
    let d = Config::default();
    assert_eq!((d.camera.sim_width, d.camera.sim_height), (1616, 1232));
    let e = one_error("[camera]\nsim_width = 63\n");
    assert!(e.contains("camera.sim_width = 63: must be even"), "{e}");
    let e = one_error("[camera]\nsim_height = 0\n");
    assert!(e.contains("camera.sim_height = 0"), "{e}");
}

#[test]
fn a_sensor_pose_set_from_its_matrices_reads_back() {
    use crate::camera::{SensorConfig, SensorId};
    for id in SensorId::ALL {
        let mut s = SensorConfig::default_for(id);
        s.roll_deg = 1.5;
        s.pitch_deg -= 2.0;
        s.yaw_deg += 0.7;
        let (r, t) = (s.r_p_s(), s.t_p_s());
        let mut back = SensorConfig::default_for(SensorId::S0);
        back.set_pose(&r, t);
        let r2 = back.r_p_s();
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (r[i][j] - r2[i][j]).abs() < 1e-12,
                    "{id:?}: {r:?} vs {r2:?}"
                );
            }
        }
        assert_eq!(back.t_p_s(), t);
    }
}
