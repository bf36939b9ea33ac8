//! The commented default config (`truthcart config default`). Values come from
//! `Config::default()`, so the text cannot drift from the code; a test parses it back.

use serde::Serialize;

use crate::camera::SensorId;
use crate::Config;

/// Builder of a commented TOML document.
struct Template {
    out: String,
}

impl Template {
    fn comment(&mut self, text: &str) {
        for line in text.lines() {
            if line.is_empty() {
                self.out.push_str("#\n");
            } else {
                self.out.push_str("# ");
                self.out.push_str(line);
                self.out.push('\n');
            }
        }
    }

    fn table(&mut self, name: &str, comment: &str) {
        self.out.push('\n');
        self.comment(comment);
        self.out.push_str(&format!("[{name}]\n"));
    }

    fn key<T: Serialize + ?Sized>(&mut self, key: &str, value: &T, comment: &str) {
        self.comment(comment);
        self.out.push_str(&format!("{key} = {}\n", literal(value)));
    }

    /// An optional key with no default: written commented out, with an example value.
    fn optional(&mut self, key: &str, example: &str, comment: &str) {
        self.comment(comment);
        self.out.push_str(&format!("# {key} = {example}\n"));
    }
}

/// `value` as a TOML literal. Serializing the plain values of this crate cannot fail; if it
/// ever did, the placeholder makes the default-config round-trip test fail loudly.
fn literal<T: Serialize + ?Sized>(value: &T) -> String {
    match toml::Value::try_from(value) {
        Ok(v) => v.to_string(),
        Err(e) => format!("\"<unserializable: {e}>\""),
    }
}

pub(crate) fn default_toml() -> String {
    let d = Config::default();
    let mut t = Template { out: String::new() };
    t.comment(
        "truthcart cart configuration: every key with its default.\n\
         An empty file is valid and means exactly this; keep only what you change.\n\
         Unknown keys are errors. Units are in key names where they are not SI base units.\n\
         Relative paths are relative to this file's directory.\n\
         \n\
         Frames: platform P = origin at the LIDAR centre, x forward, y left, z up;\n\
         camera sensor S = x right, y down, z out of the lens (OpenCV);\n\
         environment E = surveyed, x West, y South, z up.",
    );

    let l = &d.lidar;
    t.table(
        "lidar",
        "The Velodyne LIDAR and how its packets are received.",
    );
    t.key(
        "model",
        &l.model,
        "Sensor model: \"hdl64e_s2\" | \"hdl32e\".",
    );
    t.key(
        "bind_address",
        &l.bind_address,
        "Local address to bind; keep 0.0.0.0 (a unicast bind misses broadcast packets).",
    );
    t.key("port", &l.port, "UDP port of the data packets, 1..=65535.");
    t.optional(
        "sensor_address",
        "\"192.168.3.43\"",
        "Accept packets only from this source IP (absent = any source).",
    );
    t.optional(
        "bind_device",
        "\"enp3s0\"",
        "Bind to this network interface (absent = any interface).",
    );
    t.optional(
        "calibration",
        "\"hdl64e_s2.db.xml\"",
        "Per-laser calibration, vendor db.xml or ROS YAML (absent = the block the sensor streams).",
    );
    t.key(
        "expected_rpm",
        &l.expected_rpm,
        "Motor speed the sensor is set to, RPM, 300..=1200 (600 = 10 Hz scans).",
    );
    t.key(
        "receive_buffer_bytes",
        &l.receive_buffer_bytes,
        "Socket receive buffer, bytes, 65536..=1073741824 (kernel caps at 2 x rmem_max).",
    );
    t.key(
        "cut_angle_deg",
        &l.cut_angle_deg,
        "Scan boundary in the sensor's azimuth (clockwise from forward), degrees, 0..360.",
    );
    t.key(
        "min_range_m",
        &l.min_range_m,
        "Drop returns closer than this (the cart itself), metres, 0..=200.",
    );
    t.key(
        "max_range_m",
        &l.max_range_m,
        "Drop returns farther than this, metres, 0.1..=200, above min_range_m.",
    );

    let c = &d.camera;
    t.table("camera", "The Ladybug3 spherical camera.");
    t.key(
        "backend",
        &c.backend,
        "Frame source: \"dc1394\" (IEEE-1394 camera) | \"simulator\" | \"replay\" (replay_path).",
    );
    t.optional(
        "replay_path",
        "\"runs/2024-05-01T10-00-00\"",
        "Frame store or vendor .pgr stream to replay when backend = \"replay\" (required then).",
    );
    t.key(
        "replay_speed",
        &c.replay_speed,
        "Replay speed factor, 0.01..=1000 (1 = as recorded).",
    );
    t.key(
        "replay_anchor",
        &c.replay_anchor,
        "Replay pacing starts at the daemon's start (\"start\") or the first LIDAR datagram (\"lidar\").",
    );
    t.optional(
        "guid",
        "\"0x00b09d0100a1b2c3\"",
        "Camera GUID, hex string or integer (absent = the only Ladybug3 on the bus).",
    );
    t.key(
        "mode",
        &c.mode,
        "Format7 mode: \"format7_7\" JPEG 15 fps | \"format7_3\" JPEG half height 30 fps |\n\
         \"format7_0\" raw 6.5 fps | \"format7_2\" raw half height 13 fps.",
    );
    t.key(
        "frame_rate_hz",
        &c.frame_rate_hz,
        "Frame rate, Hz, 1..=30 and at most the mode's rate.",
    );
    t.key(
        "jpeg_quality",
        &c.jpeg_quality,
        "JPEG quality in the JPEG modes, percent, 1..=100.",
    );
    t.key(
        "dma_buffers",
        &c.dma_buffers,
        "libdc1394 DMA ring size, frames, 2..=64.",
    );
    t.key(
        "bayer_order",
        &c.bayer_order,
        "Bayer mosaic layout: \"rggb\" | \"grbg\" | \"gbrg\" | \"bggr\".",
    );
    t.key(
        "sensor_buffer_index",
        &c.sensor_buffer_index,
        "Entry k = position of sensor sk's images in the camera frame buffer (a permutation of 0..5).",
    );
    t.key(
        "sim_width",
        &c.sim_width,
        "Sensor image width rendered when backend = \"simulator\", pixels, even, 2..=8192.",
    );
    t.key(
        "sim_height",
        &c.sim_height,
        "Sensor image height rendered when backend = \"simulator\", pixels, even, 2..=8192.",
    );

    t.out.push('\n');
    t.comment(
        "Per-sensor intrinsics (full 1616x1232 image; half-height modes halve fy and cy) and pose\n\
         on the cart. THE INTRINSICS BELOW ARE PLACEHOLDERS (fx = fy = 800 px, centred principal\n\
         point, no distortion) and the translations are nominal (40 mm out from the head centre,\n\
         head at the platform origin): calibrate the real head and measure its mount.\n\
         \n\
         Extrinsic convention (platform from sensor; the simulator and the fusion share it):\n\
         R_P_S = Rz(yaw) * Ry(pitch) * Rx(roll) * R_P_N, v_P = R_P_S * v_S + t_P_S, where\n\
         R_P_N = [[0,0,1],[-1,0,0],[0,-1,0]] is a camera looking forward (+x) with image right\n\
         = platform -y and image down = platform -z, and Rz/Ry/Rx rotate about the platform's\n\
         z (up), y (left), x (forward) axes by the right-hand rule. So yaw = heading of the\n\
         optical axis, counter-clockwise seen from above (0 forward, +90 left, -90 right);\n\
         pitch > 0 tilts the view down (-90 = straight up); roll > 0 turns the camera clockwise\n\
         as seen from behind it. The yaws are the measured offsets from DESIGN.md.",
    );
    for id in SensorId::ALL {
        let s = c.sensors.get(id);
        let what = if id == SensorId::S5 {
            "the up-looking sensor".to_owned()
        } else {
            format!("horizon sensor {}", id.index())
        };
        t.table(
            &format!("camera.sensors.{id}"),
            &format!("Sensor {id}: {what}."),
        );
        t.key("width", &s.width, "Image width, pixels, 1..=8192.");
        t.key("height", &s.height, "Image height, pixels, 1..=8192.");
        t.key("fx", &s.fx, "Focal length x, pixels, 1..=100000.");
        t.key("fy", &s.fy, "Focal length y, pixels, 1..=100000.");
        t.key("cx", &s.cx, "Principal point x, pixels, 0..=width.");
        t.key("cy", &s.cy, "Principal point y, pixels, 0..=height.");
        t.key("k1", &s.k1, "Radial distortion k1 (OpenCV), -100..=100.");
        t.key("k2", &s.k2, "Radial distortion k2, -100..=100.");
        t.key("p1", &s.p1, "Tangential distortion p1, -100..=100.");
        t.key("p2", &s.p2, "Tangential distortion p2, -100..=100.");
        t.key("k3", &s.k3, "Radial distortion k3, -100..=100.");
        t.key(
            "x_m",
            &s.x_m,
            "Optical centre in the platform frame, x (forward), metres, -10..=10.",
        );
        t.key("y_m", &s.y_m, "Optical centre, y (left), metres, -10..=10.");
        t.key("z_m", &s.z_m, "Optical centre, z (up), metres, -10..=10.");
        t.key(
            "roll_deg",
            &s.roll_deg,
            "Rotation about the optical axis, degrees, -180..=180 (+ = clockwise seen from behind).",
        );
        t.key(
            "pitch_deg",
            &s.pitch_deg,
            "Tilt of the optical axis, degrees, -90..=90 (+ = down, -90 = straight up).",
        );
        t.key(
            "yaw_deg",
            &s.yaw_deg,
            "Heading of the optical axis, degrees, -180..=180 (0 = forward, + = counter-clockwise).",
        );
    }

    let m = &d.markers;
    t.table("markers", "The ArUco markers on the walls.");
    t.key(
        "dictionary",
        &m.dictionary,
        "ArUco dictionary: \"4x4_50\" .. \"7x7_1000\" (NxN bits, count IDs) | \"aruco_original\".",
    );
    t.key(
        "side_length_m",
        &m.side_length_m,
        "Printed side of the black square, metres, 0.005..=2.",
    );
    t.key(
        "height_m",
        &m.height_m,
        "Height of the marker centres above the floor, metres, 0..=10.",
    );
    t.optional(
        "landmarks",
        "\"survey.csv\"",
        "Landmark survey CSV: marker ID and position in the environment frame (absent = none).",
    );
    t.key(
        "unknown_ids",
        &m.unknown_ids,
        "Markers not in the survey: \"ignore\" | \"add_unprimed\" (landmark without a prior).",
    );
    t.key(
        "range_method",
        &m.range_method,
        "Range from \"area_rat12\" (pixel area through range_model) | \"pnp\" (corner pose).",
    );
    t.key(
        "keyframe_threshold_px",
        &m.keyframe_threshold_px,
        "Keyframe candidates: marker centre within this of the image centre, pixels, 1..=2000.",
    );
    t.key(
        "facing_sensors",
        &m.facing_sensors,
        "Sensors searched for markers, \"s0\"..\"s5\" (empty = no marker measurements).",
    );
    let r = &m.range_model;
    t.table(
        "markers.range_model",
        "Range d (m) from marker pixel area a (px^2): d = (p1*a + p2) / (a^2 + q1*a + q2).\n\
         Defaults: the thesis fit for 82 mm markers. For its 55 mm markers the fit was\n\
         p1 3289.13, p2 1258047.9, q1 5262.79, q2 208447.7, mu_m 0.0014, sigma_m 0.0229.\n\
         Both are valid for the thesis camera only: fit your own.",
    );
    t.key("p1", &r.p1, "Numerator coefficient of a, -1e12..=1e12.");
    t.key("p2", &r.p2, "Numerator constant, -1e12..=1e12.");
    t.key("q1", &r.q1, "Denominator coefficient of a, -1e12..=1e12.");
    t.key("q2", &r.q2, "Denominator constant, -1e12..=1e12.");
    t.key("mu_m", &r.mu_m, "Mean range residual, metres, -1..=1.");
    t.key(
        "sigma_m",
        &r.sigma_m,
        "Standard deviation of the range residual, metres, 0.0001..=10.",
    );

    let n = &d.noise;
    t.table(
        "noise",
        "Factor-graph noise models; defaults are the thesis values. Sigmas are one standard deviation.",
    );
    t.key(
        "start_x_m",
        &n.start_x_m,
        "Start pose prior, x in E, metres.",
    );
    t.key(
        "start_y_m",
        &n.start_y_m,
        "Start pose prior, y in E, metres.",
    );
    t.key(
        "start_yaw_deg",
        &n.start_yaw_deg,
        "Start pose prior, heading in E (counter-clockwise from +x), degrees, -180..=180.",
    );
    t.key(
        "start_sigma_x_m",
        &n.start_sigma_x_m,
        "Start prior sigma x, metres, 0.0001..=100.",
    );
    t.key(
        "start_sigma_y_m",
        &n.start_sigma_y_m,
        "Start prior sigma y, metres, 0.0001..=100.",
    );
    t.key(
        "start_sigma_yaw_deg",
        &n.start_sigma_yaw_deg,
        "Start prior sigma heading, degrees, 0.001..=180.",
    );
    t.key(
        "odometry_sigma_x_m",
        &n.odometry_sigma_x_m,
        "Scan-to-scan sigma x when registration gives no covariance, metres, 0.0001..=100.",
    );
    t.key(
        "odometry_sigma_y_m",
        &n.odometry_sigma_y_m,
        "Scan-to-scan fallback sigma y, metres, 0.0001..=100.",
    );
    t.key(
        "odometry_sigma_yaw_deg",
        &n.odometry_sigma_yaw_deg,
        "Scan-to-scan fallback sigma heading, degrees, 0.001..=180.",
    );
    t.key(
        "landmark_prior_sigma_m",
        &n.landmark_prior_sigma_m,
        "Prior on each surveyed landmark position, metres, 0.0001..=100.",
    );
    t.key(
        "bearing_sigma_deg",
        &n.bearing_sigma_deg,
        "Marker bearing sigma, degrees, 0.001..=180.",
    );
    t.key(
        "pnp_range_sigma_m",
        &n.pnp_range_sigma_m,
        "Marker range sigma with range_method = \"pnp\", metres, 0.0001..=100.",
    );
    t.key(
        "robust_kernel",
        &n.robust_kernel,
        "Robust loss on measurement factors: \"none\" | \"huber\" | \"cauchy\".",
    );
    t.key(
        "robust_kernel_parameter",
        &n.robust_kernel_parameter,
        "Kernel threshold in sigmas, 0.001..=100 (Huber 1.345, Cauchy 2.385).",
    );

    let f = &d.fusion;
    t.table(
        "fusion",
        "LIDAR odometry (scan-to-local-map registration) and smoother tuning.",
    );
    t.key(
        "odometry_deskew",
        &f.odometry_deskew,
        "Remove the motion distortion within each scan: true | false.",
    );
    t.key(
        "odometry_voxel_size_m",
        &f.odometry_voxel_size_m,
        "Voxel edge for scan downsampling and the local map, metres, 0.01..=5.",
    );
    t.key(
        "odometry_max_points_per_voxel",
        &f.odometry_max_points_per_voxel,
        "Points kept per local-map voxel, 1..=1000.",
    );
    t.key(
        "odometry_local_map_radius_m",
        &f.odometry_local_map_radius_m,
        "Map voxels farther than this from the cart are dropped from the local map, metres, 1..=500.",
    );
    t.key(
        "odometry_initial_threshold_m",
        &f.odometry_initial_threshold_m,
        "Correspondence threshold before any motion is seen, metres, 0.01..=20.",
    );
    t.key(
        "odometry_min_motion_m",
        &f.odometry_min_motion_m,
        "Motion below which the adaptive threshold is not updated, metres, 0..=10.",
    );
    t.key(
        "odometry_max_iterations",
        &f.odometry_max_iterations,
        "Iteration cap of one registration, 1..=10000.",
    );
    t.key(
        "odometry_convergence",
        &f.odometry_convergence,
        "Registration stops below this update norm, 1e-12..=1.",
    );
    t.key(
        "smoother_relinearize_threshold",
        &f.smoother_relinearize_threshold,
        "Relinearize variables whose update exceeds this, 0..=10.",
    );
    t.key(
        "smoother_relinearize_skip",
        &f.smoother_relinearize_skip,
        "Check relinearization every this many updates, 1..=1000.",
    );
    t.key(
        "batch_after_run",
        &f.batch_after_run,
        "Batch-optimize the whole graph after the run: true | false.",
    );
    t.key(
        "platform_height_m",
        &f.platform_height_m,
        "Height of the LIDAR centre above the floor (the z of every geo-tag), metres, 0..=10.",
    );
    t.key(
        "camera_delay_s",
        &f.camera_delay_s,
        "Camera exposure-to-host-arrival delay beyond the bus transfer, seconds, -1..=1: the \
         prior frames are stamped with until the run measures it.",
    );
    t.key(
        "self_calibrate",
        &f.self_calibrate,
        "At the end of the run, measure the camera delay and the head's planar mount and \
         re-tag with them: true | false.",
    );
    t.key(
        "ceiling_sensor",
        &f.ceiling_sensor,
        "The sensor looking at the ceiling (its image rotation is the cart's yaw): s0..s5.",
    );

    let rec = &d.recording;
    t.table("recording", "Raw recording of every packet and frame.");
    t.key(
        "directory",
        &rec.directory,
        "Directory receiving one subdirectory per run.",
    );
    t.key(
        "fsync_interval_ms",
        &rec.fsync_interval_ms,
        "fsync recorded files at least this often, milliseconds, 1..=600000.",
    );
    t.key(
        "min_free_bytes",
        &rec.min_free_bytes,
        "Refuse to start, and stop cleanly, below this much free space, bytes.",
    );
    t.key(
        "write_buffer_bytes",
        &rec.write_buffer_bytes,
        "Write buffer per recorded stream, bytes, 4096..=268435456.",
    );

    let i = &d.ipc;
    t.table(
        "ipc",
        "Shared-memory services between acquisition and fusion, and the control socket.",
    );
    t.key(
        "service_prefix",
        &i.service_prefix,
        "First component of every service name (\"truthcart/lidar/packets\").",
    );
    t.key(
        "max_subscribers",
        &i.max_subscribers,
        "Subscribers allowed per service, 1..=64.",
    );
    t.key(
        "lidar_buffer_packets",
        &i.lidar_buffer_packets,
        "LIDAR packets a subscriber may lag before the oldest drop, 16..=1000000.",
    );
    t.key(
        "lidar_batch_packets",
        &i.lidar_batch_packets,
        "Most LIDAR datagrams per published batch (sent per drain burst), 1..=256.",
    );
    t.key(
        "camera_buffer_frames",
        &i.camera_buffer_frames,
        "Camera frames a subscriber may lag before the oldest drop, 1..=256.",
    );
    t.key(
        "max_frame_bytes",
        &i.max_frame_bytes,
        "Largest camera frame sample, bytes, 1048576..=268435456 (raw modes need 6x1616x1232).",
    );
    t.key(
        "wait_deadline_ms",
        &i.wait_deadline_ms,
        "Longest wait for data before checking the publisher is alive, milliseconds, 1..=60000.",
    );
    t.key(
        "control_socket",
        &i.control_socket,
        "Unix socket of the control CLI.",
    );
    t.out
}
