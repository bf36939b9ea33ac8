//! `truthcart lidar` and `truthcart config` as a user runs them: the real binary on files.

use std::path::Path;
use std::process::Command;

use hal::pcap::{PcapWriter, PcapWriterOptions};
use hal::velodyne::test_pattern::{TestPattern, TestPatternConfig};
use hal::velodyne::{Calibration, Model};
use truthcart_tests::{bundled_data, run, run_ok, truthcart_bin};

fn truthcart() -> Command {
    Command::new(truthcart_bin())
}

fn info_json(pcap: &Path, extra: &[&str]) -> serde_json::Value {
    let out = run_ok(
        truthcart()
            .args(["lidar", "info", "--json", "--pcap"])
            .arg(pcap)
            .args(extra),
    );
    serde_json::from_slice(&out.stdout).expect("info --json prints JSON")
}

fn synth(dir: &Path, revolutions: &str) -> std::path::PathBuf {
    let pcap = dir.join("synth.pcap");
    run_ok(
        truthcart()
            .args(["lidar", "synth", "--revolutions", revolutions, "--out"])
            .arg(&pcap),
    );
    pcap
}

#[test]
fn info_on_a_synthetic_capture_uses_the_streamed_calibration() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = synth(dir.path(), "14");
    let info = info_json(&pcap, &[]);
    assert_eq!(info["model"], "HDL-64E S2");
    assert_eq!(info["model_detected"], true);
    assert_eq!(info["streamed_calibration"], true);
    assert!(
        info["calibration_source"]
            .as_str()
            .is_some_and(|s| s.contains("status")),
        "{info}"
    );
    // 14 revolutions at 600 RPM = 1.4 s = 4862 packets of 288 us.
    assert_eq!(info["data_packets"], 4862);
    assert_eq!(info["malformed_packets"], 0);
    let rpm = info["rpm_mean"].as_f64().expect("rpm");
    assert!((rpm - 600.0).abs() < 1.0, "rpm {rpm}");
    // The stream starts and ends mid-revolution: 13 complete scans between two partial ones.
    assert_eq!(info["complete_scans"], 13, "{info}");
    assert_eq!(info["partial_scans"], 2, "{info}");
    assert_eq!(info["gaps"], 0);
    let duration = info["duration_s"].as_f64().expect("duration");
    assert!((duration - 1.4).abs() < 0.01, "duration {duration}");
}

#[test]
fn info_reports_differences_between_file_and_stream() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = synth(dir.path(), "14");
    // The stream carries the sztaki unit; the utexas file is another unit entirely.
    let info = info_json(
        &pcap,
        &[
            "--calibration",
            bundled_data("velodyne/64e_utexas.yaml")
                .to_str()
                .expect("utf-8"),
        ],
    );
    assert!(
        info["calibration_differences"].as_u64().expect("count") > 64,
        "{info}"
    );
    let same = info_json(
        &pcap,
        &[
            "--calibration",
            bundled_data("velodyne/64e_s2.1-sztaki.yaml")
                .to_str()
                .expect("utf-8"),
        ],
    );
    assert_eq!(same["calibration_differences"], 0, "{same}");
}

/// A capture too short to hold the unit's calibration cycle follows the same rule as every
/// other capture: no file and no whole streamed block mean the bundled default.
#[test]
fn info_falls_back_to_the_bundled_calibration_by_the_one_rule() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = synth(dir.path(), "1");
    let info = info_json(&pcap, &[]);
    assert_eq!(info["streamed_calibration"], false, "{info}");
    assert_eq!(info["calibration_choice"], "bundled", "{info}");
    assert_eq!(info["calibration_lasers"], 64, "{info}");
    assert!(info["points"].as_u64().is_some_and(|n| n > 0), "{info}");
    let file = bundled_data("velodyne/64e_s2.1-sztaki.yaml");
    let given = info_json(&pcap, &["--calibration", file.to_str().expect("utf-8")]);
    assert_eq!(given["calibration_choice"], "file", "{given}");
    // The bundled default is that very file: the same points.
    assert_eq!(given["points"], info["points"], "{given}");
    let long_dir = tempfile::tempdir().expect("tempdir");
    let long = synth(long_dir.path(), "14");
    assert_eq!(info_json(&long, &[])["calibration_choice"], "streamed");
}

#[test]
fn dump_csv_has_the_documented_columns_and_every_point() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = synth(dir.path(), "1");
    let csv = dir.path().join("points.csv");
    let calibration = bundled_data("velodyne/64e_s2.1-sztaki.yaml");
    run_ok(
        truthcart()
            .args(["lidar", "dump", "--format", "csv", "--pcap"])
            .arg(&pcap)
            .arg("--calibration")
            .arg(&calibration)
            .arg("--out")
            .arg(&csv),
    );
    let text = std::fs::read_to_string(&csv).expect("csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("scan,laser,ring,azimuth_deg,distance_m,x,y,z,intensity,t_s")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().expect("numeric field"))
                .collect()
        })
        .collect();
    let info = info_json(
        &pcap,
        &["--calibration", calibration.to_str().expect("utf-8")],
    );
    assert_eq!(rows.len() as u64, info["points"].as_u64().expect("points"));
    for row in &rows {
        assert_eq!(row.len(), 10);
        let (laser, ring, azimuth, distance) = (row[1], row[2], row[3], row[4]);
        assert!((0.0..64.0).contains(&laser) && (0.0..64.0).contains(&ring));
        assert!((0.0..360.0).contains(&azimuth));
        // The pattern's room is 12 m x 30 m with the floor 1.9 m below the sensor.
        assert!(distance > 0.5 && distance < 40.0, "distance {distance}");
        let t_s = row[9];
        assert!((0.0..0.2).contains(&t_s), "t_s {t_s}");
    }
    for format in ["pcd", "ply"] {
        let out = run_ok(
            truthcart()
                .args(["lidar", "dump", "--format", format, "--pcap"])
                .arg(&pcap)
                .arg("--calibration")
                .arg(&calibration),
        );
        let text = String::from_utf8(out.stdout).expect("utf-8");
        let header_points = text
            .lines()
            .find_map(|l| {
                l.strip_prefix("POINTS ")
                    .or_else(|| l.strip_prefix("element vertex "))
            })
            .expect("point count in header");
        assert_eq!(header_points, rows.len().to_string(), "{format} header");
    }
}

/// A capture with every kind of bad packet, then cut mid-record: each bad packet counted by
/// kind, every good packet before the cut decoded, no crash.
#[test]
fn malformed_packets_are_counted_and_a_truncated_file_keeps_what_came_before() {
    let dir = tempfile::tempdir().expect("tempdir");
    let pcap = dir.path().join("bad.pcap");
    let calibration = Calibration::hdl32e();
    let mut pattern = TestPattern::new(
        TestPatternConfig {
            model: Model::Hdl32e,
            packets: Some(400),
            ..TestPatternConfig::default()
        },
        &calibration,
    )
    .expect("pattern");
    let mut writer = PcapWriter::create(&pcap, PcapWriterOptions::default()).expect("writer");
    let mut i = 0u64;
    while let Some(mut bytes) = pattern.next_bytes() {
        let t_ns = 1_000_000_000 + i * 552_960;
        match i {
            10 => writer.write_payload(t_ns, &bytes[..1000]).expect("write"),
            20 => {
                let mut long = bytes.to_vec();
                long.extend_from_slice(&[0; 6]);
                writer.write_payload(t_ns, &long).expect("write");
            }
            30 => {
                bytes[100] = 0x12; // block 1's id
                writer.write_payload(t_ns, &bytes).expect("write");
            }
            40 => {
                bytes[2..4].copy_from_slice(&40_000u16.to_le_bytes());
                writer.write_payload(t_ns, &bytes).expect("write");
            }
            _ => writer.write_payload(t_ns, &bytes).expect("write"),
        }
        i += 1;
    }
    writer.flush().expect("flush");
    drop(writer);
    let info = info_json(&pcap, &[]);
    assert_eq!(info["model"], "HDL-32E");
    assert_eq!(info["data_packets"], 400);
    assert_eq!(info["malformed_packets"], 4, "{info}");
    let kinds = info["malformed_by_kind"].as_object().expect("kinds");
    assert_eq!(kinds.len(), 4, "four different kinds: {info}");

    // Cut the file in the middle of its last record.
    let len = std::fs::metadata(&pcap).expect("metadata").len();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&pcap)
        .expect("open");
    file.set_len(len - 700).expect("truncate");
    let info = info_json(&pcap, &[]);
    assert_eq!(info["data_packets"], 399, "{info}");
    assert!(info["pcap_truncated_at"].as_u64().is_some(), "{info}");
}

#[test]
fn hdl32e_real_capture_info() {
    let info = info_json(&bundled_data("velodyne/hdl32e_real_capture.pcap"), &[]);
    assert_eq!(info["model"], "HDL-32E");
    assert_eq!(info["data_packets"], 84);
    assert_eq!(info["malformed_packets"], 0);
    assert!(info["points"].as_u64().expect("points") > 15_000, "{info}");
    // Its 16 position packets on port 8308: stamps inside the data packets' time span, and
    // an empty NMEA field (no GPS was attached to this unit).
    let position = &info["position"];
    assert_eq!(position["packets"], 16, "{info}");
    assert_eq!(position["malformed"], 0);
    assert_eq!(position["nmea_sentences"], 0);
    let first = position["timestamp_first_us"].as_f64().expect("stamp") * 1e-6;
    let last = position["timestamp_last_us"].as_f64().expect("stamp") * 1e-6;
    let data_first = info["sensor_time_first_s"].as_f64().expect("time");
    let data_last = info["sensor_time_last_s"].as_f64().expect("time");
    assert!(
        data_first <= first && first < last && last <= data_last,
        "{info}"
    );
}

#[test]
fn not_a_capture_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bogus = dir.path().join("notes.pcap");
    std::fs::write(&bogus, b"hello world, not a capture at all").expect("write");
    let out = run(truthcart().args(["lidar", "info", "--pcap"]).arg(&bogus));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("notes.pcap"), "{stderr}");
}

#[test]
fn config_check_names_key_and_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let good = dir.path().join("default.toml");
    let text = run_ok(truthcart().args(["config", "default"])).stdout;
    std::fs::write(&good, &text).expect("write");
    run_ok(truthcart().args(["config", "check"]).arg(&good));

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[lidar]\nport = 2368\nexpected_rmp = 600\n").expect("write");
    let out = run(truthcart().args(["config", "check"]).arg(&bad));
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.toml:3"), "{stderr}");
    assert!(stderr.contains("expected_rmp"), "{stderr}");
}

/// Every command reads its configuration the way `config check` does: a bad file is every
/// problem on its own line, each naming the file and the line.
#[test]
fn a_command_given_a_bad_config_names_each_problem_on_its_own_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[lidar]\nport = 2368\nexpected_rmp = 600\nexpected_rpm = 5\n",
    )
    .expect("write");
    let out = run(truthcart().args(["fuse", "--config"]).arg(&bad));
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let file = bad.display().to_string();
    let lines: Vec<&str> = stderr.lines().filter(|l| l.contains(&file)).collect();
    assert_eq!(lines.len(), 2, "{stderr}");
    assert!(
        lines[0].starts_with(&format!("error: {file}:3")) && lines[0].contains("expected_rmp"),
        "{stderr}"
    );
    assert!(
        lines[1].starts_with(&format!("{file}:4")) && lines[1].contains("expected_rpm"),
        "{stderr}"
    );
}
