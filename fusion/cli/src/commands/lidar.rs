//! `truthcart lidar`: inspect, decode and synthesise Velodyne captures.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};
use hal::pcap::{PcapFile, PcapStats, PcapWriter, PcapWriterOptions};
use hal::velodyne::calibration::CalibrationDifference;
use hal::velodyne::packet::{MalformedCounts, Packet};
use hal::velodyne::position::{FixStatus, PositionPacket};
use hal::velodyne::scan::{Scan, ScanAssembler, ScanConfig};
use hal::velodyne::test_pattern::{TestPattern, TestPatternConfig};
use hal::velodyne::unit_report::UnitReport;
use hal::velodyne::{Bank, Calibration, Model, DATA_PORT, POSITION_PORT};
use rig::CalibrationChoice;
use serde::Serialize;

use super::args::CaptureArgs;

/// `truthcart lidar ...`
#[derive(Debug, Subcommand)]
pub enum LidarCommand {
    /// Summarise a Velodyne pcap: packets, scans, RPM, gaps, time span, calibration source.
    ///
    /// The calibration line says which calibration decodes the capture and where it came
    /// from (--calibration, the unit's stream, or the bundled default), and, when a file is
    /// given and the stream carries a block too, how many fields of the two differ.
    Info {
        #[command(flatten)]
        input: CaptureArgs,
        #[command(flatten)]
        decode: DecodeArgs,
        /// Print one JSON object instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// Decode a Velodyne pcap to points (sensor frame: x right, y forward, z up, metres).
    Dump {
        #[command(flatten)]
        input: CaptureArgs,
        #[command(flatten)]
        decode: DecodeArgs,
        /// Output format.
        #[arg(long, value_enum, default_value_t = DumpFormat::Csv)]
        format: DumpFormat,
        /// Output file (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Write a deterministic synthetic capture: a sensor standing in a box-shaped room, real
    /// timing and clock wrap, and (HDL-64E S2) the calibration cycle in the status bytes.
    Synth {
        /// The pcap file to write.
        #[arg(long)]
        out: PathBuf,
        /// Sensor model to simulate.
        #[arg(long, value_enum, default_value_t = ModelArg::Hdl64eS2)]
        model: ModelArg,
        /// The calibration to simulate (vendor db.xml or ROS YAML), not one to decode with.
        ///
        /// The synthetic returns are made with its angles and offsets, and an HDL-64E S2
        /// capture streams it in its status bytes, so that readers of the capture find it
        /// there. Default: the model's bundled calibration (HDL-64E S2: the S2.1 unit of
        /// 64e_s2.1-sztaki.yaml; HDL-32E: its fixed angles).
        #[arg(long, value_name = "FILE")]
        calibration: Option<PathBuf>,
        /// Revolutions to write (15 at 600 RPM carries one whole calibration cycle: 4160
        /// packets).
        #[arg(long, default_value_t = 15.0)]
        revolutions: f64,
        /// Motor speed, RPM.
        #[arg(long, default_value_t = 600.0)]
        rpm: f64,
        /// Seed of the intensity and dropout pattern.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// How `lidar info` and `lidar dump` read the capture's packets (the capture itself and its
/// calibration are the shared [`CaptureArgs`]).
#[derive(Debug, Clone, Args)]
pub struct DecodeArgs {
    /// Sensor model (auto: lower-bank blocks mean an HDL-64E, otherwise an HDL-32E).
    #[arg(long, value_enum, default_value_t = ModelArg::Auto)]
    model: ModelArg,
    /// UDP destination port of the data packets.
    #[arg(long, default_value_t = DATA_PORT)]
    port: u16,
    /// Scan boundary in the sensor's azimuth (clockwise from forward), degrees.
    #[arg(long, default_value_t = 0.0)]
    cut_angle_deg: f64,
}

/// `--model`
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    /// Told from the data packets (reading only).
    Auto,
    /// Velodyne HDL-64E S2.
    #[value(name = "hdl64e_s2")]
    Hdl64eS2,
    /// Velodyne HDL-32E.
    #[value(name = "hdl32e")]
    Hdl32e,
}

impl ModelArg {
    /// The HAL's model, `None` for [`ModelArg::Auto`].
    pub fn model(self) -> Option<Model> {
        match self {
            ModelArg::Auto => None,
            ModelArg::Hdl64eS2 => Some(Model::Hdl64eS2),
            ModelArg::Hdl32e => Some(Model::Hdl32e),
        }
    }
}

/// `--format`
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DumpFormat {
    Csv,
    Pcd,
    Ply,
}

pub fn run(cmd: LidarCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        LidarCommand::Info {
            input,
            decode,
            json,
        } => info(&input, &decode, json),
        LidarCommand::Dump {
            input,
            decode,
            format,
            out,
        } => dump(&input, &decode, format, out.as_deref()),
        LidarCommand::Synth {
            out,
            model,
            calibration,
            revolutions,
            rpm,
            seed,
        } => synth(&out, model, calibration.as_deref(), revolutions, rpm, seed),
    }
}

/// An opened capture with its model and calibration settled: what every command that reads
/// a capture (`lidar info`, `lidar dump`, `odometry`) starts from.
pub(crate) struct Capture {
    file: PcapFile,
    port: u16,
    /// The sensor model, given or detected.
    pub(crate) model: Model,
    model_detected: bool,
    /// The calibration that decodes the capture.
    pub(crate) calibration: Calibration,
    /// Where [`Capture::calibration`] came from.
    pub(crate) choice: CalibrationChoice,
    /// The calibration block the stream carried, if any.
    streamed: Option<Calibration>,
    /// Differences between the given file and the streamed block.
    differences: Vec<CalibrationDifference>,
}

impl Capture {
    /// Opens `input.pcap` as a capture of `model` (detected from the packets for
    /// [`ModelArg::Auto`]) with its data packets on UDP `port`, and settles its calibration
    /// by `rig::calibration`'s rule: `input.calibration` if given, else the block the unit
    /// streamed, else the model's bundled default.
    pub(crate) fn open(input: &CaptureArgs, model: ModelArg, port: u16) -> anyhow::Result<Capture> {
        let file = PcapFile::open(&input.pcap)?;
        let (model, model_detected) = match model.model() {
            Some(model) => (model, false),
            None => (detect_model(&file, port)?, true),
        };
        // The status-byte cycle is an HDL-64E S2 feature; a 32E sends constant factory bytes.
        let streamed = match model {
            Model::Hdl64eS2 => streamed_calibration(&file, port)?,
            Model::Hdl32e => None,
        };
        let (calibration, choice) =
            rig::calibration(model, input.calibration.as_deref(), streamed.clone())?;
        // A given file is what decodes; the unit's own block is still worth comparing with it.
        let differences = match (&choice, &streamed) {
            (CalibrationChoice::File(_), Some(streamed)) => calibration.compare(streamed),
            _ => Vec::new(),
        };
        if choice == CalibrationChoice::Bundled && model == Model::Hdl64eS2 {
            log::warn!(
                "{}: no --calibration and no complete calibration block in the status bytes \
                 (S2.1 firmware streams one every 4160 packets; older units never do): \
                 decoding with the bundled HDL-64E S2.1 calibration, another unit's; pass \
                 --calibration db.xml|calibration.yaml for this unit's",
                input.pcap.display()
            );
        }
        Ok(Capture {
            file,
            port,
            model,
            model_detected,
            calibration,
            choice,
            streamed,
            differences,
        })
    }

    /// Decodes every data packet, handing each finished scan to `on_scan`.
    fn decode(
        &self,
        cut_angle_deg: f64,
        mut on_scan: impl FnMut(&Scan) -> anyhow::Result<()>,
    ) -> anyhow::Result<DecodeSummary> {
        let config = ScanConfig {
            cut_azimuth_centideg: cut_azimuth_centideg(cut_angle_deg)?,
            ..ScanConfig::default()
        };
        let mut assembler = ScanAssembler::new(self.model, &self.calibration, config)?;
        let mut summary = DecodeSummary::default();
        let mut datagrams = self.file.datagrams(Some(self.port))?;
        for datagram in datagrams.by_ref() {
            summary.packets += 1;
            match assembler.push_bytes(datagram.payload) {
                Ok(Some(scan)) => {
                    summary.add(&scan);
                    on_scan(&scan)?;
                    assembler.recycle(scan.points);
                }
                Ok(None) => {}
                Err(e) => {
                    log::debug!("packet {}: {e}", summary.packets);
                    summary.malformed.add(e.kind());
                }
            }
        }
        while let Some(scan) = assembler.finish() {
            summary.add(&scan);
            on_scan(&scan)?;
        }
        summary.pcap = datagrams.stats().clone();
        Ok(summary)
    }
}

/// Lower-bank (0xDDFF) blocks exist only on the HDL-64E; a stream of upper blocks only is
/// taken for an HDL-32E.
fn detect_model(file: &PcapFile, port: u16) -> anyhow::Result<Model> {
    for datagram in file.datagrams(Some(port))?.take(64) {
        if let Ok(packet) = Packet::new_checked(datagram.payload) {
            let lower = (0..hal::velodyne::packet::BLOCKS_PER_PACKET)
                .any(|k| packet.bank(k) == Some(Bank::Lower));
            return Ok(if lower {
                Model::Hdl64eS2
            } else {
                Model::Hdl32e
            });
        }
    }
    bail!(
        "{}: no valid Velodyne data packet on UDP port {port} among the first 64: nothing to \
         detect the model from (is --port right?)",
        file.path().display()
    )
}

/// The calibration block the stream's status bytes carry, if a whole one is there. Every
/// command that reads a capture gets its streamed block here (through [`Capture::open`], and
/// `fuse --run`).
pub(crate) fn streamed_calibration(
    file: &PcapFile,
    port: u16,
) -> anyhow::Result<Option<Calibration>> {
    Ok(UnitReport::from_capture(file, port, None)?.calibration)
}

fn cut_azimuth_centideg(cut_angle_deg: f64) -> anyhow::Result<u16> {
    if !(0.0..360.0).contains(&cut_angle_deg) {
        bail!("--cut-angle-deg {cut_angle_deg} is out of range 0..360");
    }
    Ok((cut_angle_deg * 100.0).round() as u16 % 36_000)
}

/// What decoding a capture found.
#[derive(Debug, Default)]
struct DecodeSummary {
    packets: u64,
    malformed: MalformedCounts,
    pcap: PcapStats,
    scans: u64,
    partial_scans: u64,
    points: u64,
    gaps: u64,
    missing_packets: u64,
    rpm: Vec<f64>,
    t_first_us: Option<f64>,
    t_last_us: Option<f64>,
}

impl DecodeSummary {
    fn add(&mut self, scan: &Scan) {
        self.scans += 1;
        self.partial_scans += u64::from(scan.partial);
        self.points += scan.points.len() as u64;
        self.gaps += scan.gaps.len() as u64;
        self.missing_packets += scan
            .gaps
            .iter()
            .map(|g| u64::from(g.missing_packets))
            .sum::<u64>();
        if !scan.partial {
            self.rpm.extend(scan.rpm());
        }
        self.t_first_us.get_or_insert(scan.t_first_us);
        self.t_last_us = Some(scan.t_last_us);
    }
}

/// The position (GPS/PPS) packets of a capture, on UDP port 8308.
#[derive(Debug, Default, Serialize)]
struct PositionSummary {
    /// Valid 512-byte position packets.
    packets: u64,
    /// Datagrams on the position port that are not position packets (wrong length).
    malformed: u64,
    /// Packets carrying a parseable $GPRMC sentence.
    nmea_sentences: u64,
    /// Sentences that are present but do not parse (bad checksum, bad field).
    bad_nmea: u64,
    /// Of the parsed sentences, those with a valid fix (status A).
    valid_fixes: u64,
    /// First and last packet timestamps, microseconds past the hour.
    timestamp_first_us: Option<u32>,
    timestamp_last_us: Option<u32>,
}

fn position_summary(file: &PcapFile) -> anyhow::Result<PositionSummary> {
    let mut summary = PositionSummary::default();
    for datagram in file.datagrams(Some(POSITION_PORT))? {
        let Ok(packet) = PositionPacket::new_checked(datagram.payload) else {
            summary.malformed += 1;
            continue;
        };
        summary.packets += 1;
        summary
            .timestamp_first_us
            .get_or_insert(packet.timestamp_us());
        summary.timestamp_last_us = Some(packet.timestamp_us());
        match packet.gprmc() {
            Ok(Some(gprmc)) => {
                summary.nmea_sentences += 1;
                summary.valid_fixes += u64::from(gprmc.status == FixStatus::Valid);
            }
            Ok(None) => {}
            Err(e) => {
                log::debug!("position packet {}: {e}", summary.packets);
                summary.bad_nmea += 1;
            }
        }
    }
    Ok(summary)
}

/// `truthcart lidar info --json`: stable keys for scripts and tests.
#[derive(Debug, Serialize)]
struct InfoJson {
    pcap: String,
    model: &'static str,
    model_detected: bool,
    calibration_source: String,
    /// `file`, `streamed` or `bundled`: which branch of the calibration rule decoded.
    calibration_choice: &'static str,
    calibration_lasers: usize,
    streamed_calibration: bool,
    calibration_differences: usize,
    data_packets: u64,
    malformed_packets: u64,
    malformed_by_kind: std::collections::BTreeMap<&'static str, u64>,
    skipped_records: u64,
    pcap_truncated_at: Option<u64>,
    scans: u64,
    complete_scans: u64,
    partial_scans: u64,
    points: u64,
    rpm_mean: Option<f64>,
    rpm_min: Option<f64>,
    rpm_max: Option<f64>,
    gaps: u64,
    missing_packets: u64,
    sensor_time_first_s: Option<f64>,
    sensor_time_last_s: Option<f64>,
    duration_s: Option<f64>,
    position: PositionSummary,
}

fn info(args: &CaptureArgs, decode: &DecodeArgs, json: bool) -> anyhow::Result<ExitCode> {
    let capture = Capture::open(args, decode.model, decode.port)?;
    let summary = capture.decode(decode.cut_angle_deg, |_| Ok(()))?;
    let rpm_mean = (!summary.rpm.is_empty())
        .then(|| summary.rpm.iter().sum::<f64>() / summary.rpm.len() as f64);
    let rpm_min = summary.rpm.iter().copied().reduce(f64::min);
    let rpm_max = summary.rpm.iter().copied().reduce(f64::max);
    let report = InfoJson {
        pcap: args.pcap.display().to_string(),
        model: capture.model.name(),
        model_detected: capture.model_detected,
        calibration_source: capture.calibration.source.to_string(),
        calibration_choice: match capture.choice {
            CalibrationChoice::File(_) => "file",
            CalibrationChoice::Streamed => "streamed",
            CalibrationChoice::Bundled => "bundled",
        },
        calibration_lasers: capture.calibration.lasers.len(),
        streamed_calibration: capture.streamed.is_some(),
        calibration_differences: capture.differences.len(),
        data_packets: summary.packets,
        malformed_packets: summary.malformed.total(),
        malformed_by_kind: summary
            .malformed
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(kind, n)| (kind.name(), n))
            .collect(),
        skipped_records: summary.pcap.skipped(),
        pcap_truncated_at: summary.pcap.truncated_file,
        scans: summary.scans,
        complete_scans: summary.scans - summary.partial_scans,
        partial_scans: summary.partial_scans,
        points: summary.points,
        rpm_mean,
        rpm_min,
        rpm_max,
        gaps: summary.gaps,
        missing_packets: summary.missing_packets,
        sensor_time_first_s: summary.t_first_us.map(|t| t * 1e-6),
        sensor_time_last_s: summary.t_last_us.map(|t| t * 1e-6),
        duration_s: summary
            .t_first_us
            .zip(summary.t_last_us)
            .map(|(a, b)| (b - a) * 1e-6),
        position: position_summary(&capture.file)?,
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    let r = &report;
    println!("capture      {}", r.pcap);
    println!(
        "model        {}{}",
        r.model,
        if r.model_detected { " (detected)" } else { "" }
    );
    println!(
        "calibration  {} ({} lasers, {}){}",
        r.calibration_source,
        r.calibration_lasers,
        match capture.choice {
            CalibrationChoice::File(_) => "--calibration",
            CalibrationChoice::Streamed => "streamed by the unit",
            CalibrationChoice::Bundled => "bundled default",
        },
        match (&capture.streamed, args.calibration.is_some()) {
            (Some(_), true) => format!(
                "; the stream's own block differs in {} fields",
                r.calibration_differences
            ),
            (Some(_), false) => String::new(),
            (None, _) if capture.model == Model::Hdl64eS2 => {
                "; no calibration block in the stream".to_string()
            }
            (None, _) => String::new(),
        }
    );
    for difference in capture.differences.iter().take(10) {
        println!("             {difference}");
    }
    println!(
        "packets      {} data packets on port {}, {} malformed{}",
        r.data_packets,
        capture.port,
        r.malformed_packets,
        if r.malformed_by_kind.is_empty() {
            String::new()
        } else {
            format!(
                " ({})",
                r.malformed_by_kind
                    .iter()
                    .map(|(k, n)| format!("{k}: {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    );
    println!("pcap         {}", summary.pcap);
    println!(
        "scans        {} ({} complete, {} partial), {} points",
        r.scans, r.complete_scans, r.partial_scans, r.points
    );
    match (r.rpm_mean, r.rpm_min, r.rpm_max) {
        (Some(mean), Some(min), Some(max)) => {
            println!("rpm          {mean:.1} (min {min:.1}, max {max:.1})")
        }
        _ => println!("rpm          - (no complete scan)"),
    }
    println!(
        "gaps         {} ({} packets missing)",
        r.gaps, r.missing_packets
    );
    if let (Some(first), Some(last), Some(duration)) =
        (r.sensor_time_first_s, r.sensor_time_last_s, r.duration_s)
    {
        println!(
            "time span    {duration:.3} s (sensor clock {first:.6} .. {last:.6} s, unwrapped past the hour)"
        );
    }
    let p = &r.position;
    if p.packets + p.malformed > 0 {
        println!(
            "position     {} packets on port {POSITION_PORT} ({} malformed), {} NMEA $GPRMC sentences ({} with a fix, {} unreadable){}",
            p.packets,
            p.malformed,
            p.nmea_sentences,
            p.valid_fixes,
            p.bad_nmea,
            match (p.timestamp_first_us, p.timestamp_last_us) {
                (Some(a), Some(b)) => format!(", stamps {:.6} .. {:.6} s past the hour", f64::from(a) * 1e-6, f64::from(b) * 1e-6),
                _ => String::new(),
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn dump(
    args: &CaptureArgs,
    decode: &DecodeArgs,
    format: DumpFormat,
    out: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    let capture = Capture::open(args, decode.model, decode.port)?;
    let sink: Box<dyn Write> = match out {
        Some(path) => {
            Box::new(File::create(path).with_context(|| format!("creating {}", path.display()))?)
        }
        None => Box::new(std::io::stdout().lock()),
    };
    let mut w = BufWriter::with_capacity(1 << 20, sink);
    // PCD and PLY headers carry the point count up front: decode once to count, then write.
    if format != DumpFormat::Csv {
        let summary = capture.decode(decode.cut_angle_deg, |_| Ok(()))?;
        write_header(&mut w, format, summary.points)?;
    } else {
        writeln!(
            w,
            "scan,laser,ring,azimuth_deg,distance_m,x,y,z,intensity,t_s"
        )?;
    }
    let summary = capture.decode(decode.cut_angle_deg, |scan| {
        for p in &scan.points {
            match format {
                DumpFormat::Csv => writeln!(
                    w,
                    "{},{},{},{:.2},{:.3},{:.4},{:.4},{:.4},{},{:.7}",
                    scan.index,
                    p.laser,
                    p.ring,
                    f64::from(p.azimuth_centideg) / 100.0,
                    p.distance_m,
                    p.x,
                    p.y,
                    p.z,
                    p.intensity,
                    f64::from(p.t_us) * 1e-6
                )?,
                DumpFormat::Pcd | DumpFormat::Ply => writeln!(
                    w,
                    "{:.4} {:.4} {:.4} {} {} {} {:.7}",
                    p.x,
                    p.y,
                    p.z,
                    p.intensity,
                    p.ring,
                    scan.index,
                    f64::from(p.t_us) * 1e-6
                )?,
            }
        }
        Ok(())
    })?;
    w.flush()?;
    log::info!(
        "{} points in {} scans from {} packets ({} malformed skipped)",
        summary.points,
        summary.scans,
        summary.packets,
        summary.malformed.total()
    );
    Ok(ExitCode::SUCCESS)
}

fn write_header(w: &mut impl Write, format: DumpFormat, points: u64) -> std::io::Result<()> {
    match format {
        DumpFormat::Pcd => write!(
            w,
            "# .PCD v0.7 - truthcart lidar dump (sensor frame: x right, y forward, z up)\n\
             VERSION 0.7\nFIELDS x y z intensity ring scan t\nSIZE 4 4 4 4 1 4 4\n\
             TYPE F F F F U U F\nCOUNT 1 1 1 1 1 1 1\nWIDTH {points}\nHEIGHT 1\n\
             VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA ascii\n"
        ),
        DumpFormat::Ply => write!(
            w,
            "ply\nformat ascii 1.0\n\
             comment truthcart lidar dump (sensor frame: x right, y forward, z up)\n\
             element vertex {points}\nproperty float x\nproperty float y\nproperty float z\n\
             property float intensity\nproperty uchar ring\nproperty uint scan\n\
             property float t\nend_header\n"
        ),
        DumpFormat::Csv => Ok(()),
    }
}

/// Capture timestamps of synthetic files: the test pattern's unit clock starts in hour 23 of
/// 2011-01-01 (UTC), and the pcap records carry that same wall-clock time.
const SYNTH_HOUR_EPOCH_S: u64 = 1_293_922_800;

fn synth(
    out: &Path,
    model: ModelArg,
    calibration: Option<&Path>,
    revolutions: f64,
    rpm: f64,
    seed: u64,
) -> anyhow::Result<ExitCode> {
    let Some(model) = model.model() else {
        bail!("--model auto means nothing when writing: pick hdl64e_s2 or hdl32e")
    };
    if !(rpm.is_finite() && (60.0..=1200.0).contains(&rpm)) {
        bail!("--rpm {rpm} is out of range 60..=1200");
    }
    if !(revolutions.is_finite() && revolutions > 0.0 && revolutions <= 100_000.0) {
        bail!("--revolutions {revolutions} is out of range (0, 100000]");
    }
    // The calibration to simulate: the file, else the model's bundled one. (Nothing is
    // streamed yet: this capture is what will stream it.)
    let (calibration, _) = rig::calibration(model, calibration, None)?;
    let revolution_us = 60e6 / rpm;
    let packets = (revolutions * revolution_us / model.packet_period_us()).ceil() as u64;
    let config = TestPatternConfig {
        model,
        rpm,
        seed,
        packets: Some(packets),
        ..TestPatternConfig::default()
    };
    let mut pattern = TestPattern::new(config, &calibration)?;
    let mut writer = PcapWriter::create(out, PcapWriterOptions::default())?;
    let mut index = 0;
    while let Some(bytes) = pattern.next_bytes() {
        let t_ns =
            SYNTH_HOUR_EPOCH_S * 1_000_000_000 + (pattern.packet_time_us(index) * 1e3) as u64;
        writer.write_payload(t_ns, &bytes)?;
        index += 1;
    }
    writer.flush()?;
    println!(
        "{}: {} {} packets ({revolutions} revolutions at {rpm} RPM), calibration {}",
        out.display(),
        index,
        model,
        calibration.source
    );
    Ok(ExitCode::SUCCESS)
}
