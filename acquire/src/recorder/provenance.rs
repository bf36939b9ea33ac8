//! What a run was recorded with: the `[run]` table of its `run.toml` (config::run), and the
//! copy of the LIDAR calibration file it used.
//!
//! At start the snapshot is written with what is known then: the program, host, start time,
//! the camera's identity, and the calibration file, copied into `calibration/` with its
//! SHA-256 (the snapshot's `lidar.calibration` then names the copy, relative to the run, so
//! `Config::load(run.toml)` uses exactly the file the run was recorded with). The Velodyne
//! says who it is only through the status bytes of its data packets (firmware `V`, GPS `G`,
//! temperature `T`, and over 4,160 packets its stored calibration block), so at stop the
//! head of the run's own `lidar.pcap` is read back ([`UnitReport::from_capture`]) and the
//! snapshot is rewritten atomically.
//! Reading the recording, rather than decoding on the writer thread, keeps the hot path as
//! it is and describes what was actually recorded.

use std::fs;
use std::io::{self, Write};
use std::path::Path;

use config::{CameraRecord, Config, LidarRecord, RunRecord};
use hal::pcap::PcapFile;
use hal::record::run_dir::CALIBRATION_DIR;
use hal::record::RunDir;
use hal::velodyne::calibration::Calibration;
use hal::velodyne::status::PACKETS_PER_BLOCK;
use hal::velodyne::UnitReport;
use sha2::{Digest, Sha256};

/// Data packets read at stop looking for the status cycle: a whole calibration block takes
/// 4,160 (260 cycles of 16); twice that tolerates a start mid-cycle and a few losses.
const STATUS_PACKETS_READ: usize = 2 * PACKETS_PER_BLOCK;

/// The config snapshot of a run and its provenance, before it is written.
#[derive(Debug, Clone)]
pub struct RunSnapshot {
    /// The config as recorded: `lidar.calibration` names the run's own copy, `run` is set.
    pub config: Config,
    /// The per-laser calibration the run decodes with (the file's, or the bundled one), to
    /// compare with the one the unit streams.
    pub used_calibration: Calibration,
}

impl RunSnapshot {
    /// Copies the calibration into `dir/calibration/` and builds the snapshot of `config`
    /// for a run started at `started_utc`, with the camera described as `camera`.
    pub fn prepare(
        config: &Config,
        dir: &Path,
        started_utc: String,
        camera: CameraRecord,
    ) -> io::Result<RunSnapshot> {
        let mut snapshot = config.clone();
        let mut lidar = LidarRecord {
            calibration_source: "bundled".to_owned(),
            ..LidarRecord::default()
        };
        // The calibration live fusion decodes this run with (the rule is rig's: the file, else
        // the model's bundled default; the unit's streamed block is only known once recorded,
        // and is compared with this one at stop).
        let model = rig::velodyne_model(config.lidar.model);
        let (used_calibration, _) =
            rig::calibration(model, config.lidar.calibration.as_deref(), None)
                .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
        if let Some(source) = &config.lidar.calibration {
            let bytes = fs::read(source).map_err(|e| annotate(source, "reading", e))?;
            let name = source
                .file_name()
                .map_or_else(|| "calibration".into(), |n| n.to_owned());
            let relative = Path::new(CALIBRATION_DIR).join(name);
            fs::create_dir_all(RunDir::new(dir).calibration_dir())?;
            write_synced(&dir.join(&relative), &bytes)?;
            lidar.calibration_source = source.display().to_string();
            lidar.calibration_sha256 = hex(&Sha256::digest(&bytes));
            snapshot.lidar.calibration = Some(relative);
        }
        snapshot.run = Some(RunRecord {
            truthcart_version: env!("CARGO_PKG_VERSION").to_owned(),
            host: nix::unistd::gethostname()
                .ok()
                .and_then(|h| h.into_string().ok())
                .unwrap_or_default(),
            started_utc,
            lidar,
            camera,
        });
        Ok(RunSnapshot {
            config: snapshot,
            used_calibration,
        })
    }

    /// Writes `run.toml` at `path`: to a temporary file, synced, renamed over the old one and
    /// the directory synced, so a crash leaves the old snapshot or the new, never half.
    pub fn write(&self, path: &Path) -> io::Result<()> {
        let text = self
            .config
            .to_toml()
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e.to_string()))?;
        let tmp = path.with_extension("toml.tmp");
        write_synced(&tmp, text.as_bytes())?;
        fs::rename(&tmp, path)?;
        match path.parent() {
            Some(dir) => super::sync_dir(dir),
            None => Ok(()),
        }
    }

    /// Fills in what the Velodyne reported about itself in the first packets of `pcap`.
    /// A pcap that cannot be read (a run stopped before any packet) leaves the fields unset.
    pub fn add_lidar_unit(&mut self, pcap: &Path, data_port: u16) {
        let Some(run) = self.config.run.as_mut() else {
            return;
        };
        let report = PcapFile::open(pcap)
            .and_then(|file| UnitReport::from_capture(&file, data_port, Some(STATUS_PACKETS_READ)));
        match report {
            Ok(report) => fill_unit(&mut run.lidar, report, &self.used_calibration),
            Err(e) => log::warn!("{}: no unit status read: {e}", pcap.display()),
        }
    }
}

/// What the status bytes said, into the `[run.lidar]` record; the unit's calibration block is
/// compared with `used`, the calibration the run decodes with.
fn fill_unit(lidar: &mut LidarRecord, report: UnitReport, used: &Calibration) {
    lidar.firmware_version = report.unit.map(|u| u.firmware_version);
    lidar.gps_status = report.unit.map(|u| u.gps_status);
    lidar.temperature_c = report.unit.map(|u| u.temperature_c);
    lidar.unit_calibration_block = report.block.is_some();
    if let Some(block) = report.block {
        lidar.unit_calibration_differences = block
            .to_calibration()
            .ok()
            .map(|unit| used.compare(&unit).len() as u32);
        let meta = block.meta();
        lidar.unit_motor_rpm = Some(meta.motor_rpm);
        lidar.unit_calibration_date = meta.calibration_date.map(|d| {
            format!(
                "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}",
                2000 + u32::from(d.year_since_2000),
                d.month,
                d.day,
                d.hour,
                d.minute,
                d.second
            )
        });
    }
}

/// `unix_ns` as `YYYY-MM-DDTHH:MM:SSZ` (UTC).
pub fn utc_iso(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let (y, m, d) = super::civil_from_days((secs / 86_400) as i64);
    let rem = secs % 86_400;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn write_synced(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut file = fs::File::create(path).map_err(|e| annotate(path, "creating", e))?;
    file.write_all(bytes)?;
    file.sync_all()
}

fn annotate(path: &Path, what: &str, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{what} {}: {e}", path.display()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::pcap::{PcapWriter, PcapWriterOptions};
    use hal::velodyne::test_pattern::{TestPattern, TestPatternConfig};
    use hal::velodyne::DATA_PORT;

    #[test]
    fn start_times_read_as_utc() {
        assert_eq!(utc_iso(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso(1_797_220_800_000_000_000), "2026-12-14T04:00:00Z");
    }

    #[test]
    fn the_snapshot_names_its_own_calibration_copy_and_loads() {
        let dir = tempfile::tempdir().expect("tempdir");
        let source = dir.path().join("64e_s2.1.yaml");
        let original = fs::read(BUNDLED_YAML).expect("the bundled calibration");
        fs::write(&source, &original).expect("calibration");
        let mut config = Config::default();
        config.lidar.calibration = Some(source.clone());
        let run = dir.path().join("run");
        fs::create_dir_all(&run).expect("run dir");
        let layout = RunDir::new(&run);
        let snapshot = RunSnapshot::prepare(
            &config,
            &run,
            "2026-12-14T04:00:00Z".to_owned(),
            CameraRecord {
                backend: "simulator".to_owned(),
                identity: "test".to_owned(),
            },
        )
        .expect("prepare");
        snapshot.write(&layout.run_toml()).expect("write");
        // Editing the original afterwards does not touch the run.
        fs::write(&source, b"<edited/>").expect("edit");
        let text = fs::read_to_string(layout.run_toml()).expect("read");
        let loaded = Config::from_toml_str(&text, "run.toml").expect("loads");
        let copy = run.join(loaded.lidar.calibration.as_ref().expect("copy named"));
        assert_eq!(fs::read(copy).expect("copy"), original);
        let record = loaded.run.expect("[run]");
        assert_eq!(
            record.lidar.calibration_source,
            source.display().to_string()
        );
        assert_eq!(
            record.lidar.calibration_sha256,
            hex(&Sha256::digest(&original))
        );
        assert_eq!(record.lidar.calibration_sha256.len(), 64);
        assert_eq!(record.camera.backend, "simulator");
        assert_eq!(record.started_utc, "2026-12-14T04:00:00Z");
        assert!(!layout.run_toml().with_extension("toml.tmp").exists());

        // A calibration that does not parse stops the start with the file named.
        fs::write(&source, b"not a calibration").expect("corrupt");
        let e = RunSnapshot::prepare(&config, &run, String::new(), CameraRecord::default())
            .expect_err("bad calibration");
        assert!(e.to_string().contains("64e_s2.1.yaml"), "{e}");
    }

    const BUNDLED_YAML: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../hal/data/velodyne/64e_s2.1-sztaki.yaml"
    );

    /// A synthetic HDL-64E S2 capture of `packets` packets with the bundled calibration in
    /// its status bytes.
    fn write_capture(path: &Path, packets: u64) {
        let config = TestPatternConfig {
            packets: Some(packets),
            ..TestPatternConfig::default()
        };
        let mut pattern =
            TestPattern::new(config, &Calibration::builtin_hdl64e_s2()).expect("pattern");
        let mut writer = PcapWriter::create(path, PcapWriterOptions::default()).expect("pcap");
        let mut t_ns = 1_700_000_000_000_000_000u64;
        while let Some(bytes) = pattern.next_bytes() {
            writer.write_payload(t_ns, &bytes).expect("write");
            t_ns += 288_000;
        }
        writer.sync().expect("sync");
    }

    #[test]
    fn the_unit_reports_itself_through_the_status_bytes_of_the_recording() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pcap = RunDir::new(dir.path()).lidar_pcap();
        // One whole calibration cycle is 4,160 packets; start anywhere in it.
        write_capture(&pcap, 6_000);
        let mut snapshot = RunSnapshot::prepare(
            &Config::default(),
            dir.path(),
            String::new(),
            CameraRecord::default(),
        )
        .expect("prepare");
        snapshot.add_lidar_unit(&pcap, DATA_PORT);
        let lidar = snapshot.config.run.expect("[run]").lidar;
        assert_eq!(lidar.calibration_source, "bundled");
        assert_eq!(lidar.firmware_version, Some(0x38));
        assert_eq!(lidar.temperature_c, Some(40));
        assert!(lidar.unit_calibration_block);
        assert_eq!(lidar.unit_motor_rpm, Some(600));
        assert_eq!(lidar.unit_calibration_differences, Some(0));

        // A calibration file that is not the unit's: the differences are counted.
        let mut other = Calibration::builtin_hdl64e_s2();
        other.lasers[5].vert_correction_rad += 0.01;
        let mut snapshot = RunSnapshot::prepare(
            &Config::default(),
            dir.path(),
            String::new(),
            CameraRecord::default(),
        )
        .expect("prepare");
        snapshot.used_calibration = other;
        snapshot.add_lidar_unit(&pcap, DATA_PORT);
        let lidar = snapshot.config.run.expect("[run]").lidar;
        assert!(lidar.unit_calibration_differences.unwrap_or(0) >= 1);

        // No recording: nothing is invented.
        let mut empty = RunSnapshot::prepare(
            &Config::default(),
            dir.path(),
            String::new(),
            CameraRecord::default(),
        )
        .expect("prepare");
        empty.add_lidar_unit(&dir.path().join("missing.pcap"), DATA_PORT);
        let lidar = empty.config.run.expect("[run]").lidar;
        assert_eq!(lidar.firmware_version, None);
        assert!(!lidar.unit_calibration_block);
    }
}
