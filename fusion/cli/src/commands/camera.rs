//! `truthcart camera`: the Ladybug3 on the IEEE-1394 bus, and images out of its recordings.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Subcommand;
use fusion::camera::decode::encode_jpeg;
use fusion::camera::{BayerPattern, DecodeParams, Decoder};
use hal::dc1394::{self, CameraReport};
use hal::ladybug::file_source::{FrameFilesSource, PgrSource};
use hal::ladybug::frame::Frame;
use hal::ladybug::raw::RawFrame;
use hal::ladybug::{ErrorCounts, ErrorKind, Mode, SENSORS};
use hal::record::frame_store::FrameStoreSource;
use hal::record::RunDir;
use hal::source::{CameraFrameMeta, CameraSource};

/// `truthcart camera ...`
#[derive(Debug, Subcommand)]
pub enum CameraCommand {
    /// List the IEEE-1394 cameras on the bus: GUID, vendor, model, unit, 1394b capability.
    List,
    /// Show one camera's video modes, Ladybug registers and serial numbers.
    Info {
        /// The camera's 64-bit GUID in hex (`0x00b09d0100a1b2c3`, the `0x` optional).
        guid: String,
    },
    /// Write every frame's sensor images (`<frame>_<sensor>.jpg`) and a `frames.csv`
    /// (`frame,sensor,t_host_s,t_camera_s,sequence`) from .pgr streams, libdc1394
    /// `ladybug.c` frame files, truthcart frame stores (`camera/frames.tcf`), or a run
    /// directory holding them.
    Extract {
        /// Inputs: .pgr files, frame files (`<name>-NNNNN.raw`), or a directory of them.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Sensors to write, e.g. `--sensors 1` or `--sensors 0,1,2` (default: all six).
        #[arg(long, value_delimiter = ',')]
        sensors: Vec<usize>,
        /// Bayer layout of the reassembled mosaic.
        #[arg(long, default_value = "rggb")]
        bayer: BayerPattern,
        /// Buffer position (libdc1394 `cam`) of s0..s5, six comma-separated numbers
        /// (default: libdc1394's example numbering, 0,1,2,3,4,5).
        #[arg(long, value_delimiter = ',', num_args = 1)]
        buffer_index: Vec<u8>,
        /// JPEG quality of the written images, percent.
        #[arg(long, default_value_t = 95, value_parser = clap::value_parser!(u8).range(1..=100))]
        quality: u8,
    },
}

/// Runs a `truthcart camera` subcommand.
pub fn run(cmd: CameraCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        CameraCommand::List => list(),
        CameraCommand::Info { guid } => info(&guid),
        CameraCommand::Extract {
            inputs,
            out,
            sensors,
            bayer,
            buffer_index,
            quality,
        } => {
            let buffer_index = match buffer_index.len() {
                0 => DecodeParams::default().buffer_index,
                6 => {
                    let mut b = [0u8; SENSORS];
                    b.copy_from_slice(&buffer_index);
                    b
                }
                n => bail!("--buffer-index needs six numbers (s0..s5), got {n}"),
            };
            let sensors = if sensors.is_empty() {
                (0..SENSORS).collect()
            } else {
                sensors
            };
            if let Some(bad) = sensors.iter().find(|&&s| s >= SENSORS) {
                bail!("--sensors: there is no sensor {bad} (the Ladybug3 has 0..5)");
            }
            let params = DecodeParams {
                buffer_index,
                bayer,
                plane_size: None,
            };
            extract(&inputs, &out, &sensors, params, quality)
        }
    }
}

fn list() -> anyhow::Result<ExitCode> {
    let ctx = dc1394::Context::new()?;
    let ids = ctx.enumerate()?;
    if ids.is_empty() {
        return Err(dc1394::Error::NoCamera {
            reason: format!(
                "the bus was enumerated and holds no IIDC camera; {}",
                dc1394::bus_diagnosis()
            ),
        }
        .into());
    }
    println!(
        "{:<20} {:<28} {:<24} {:>4}  1394b",
        "GUID", "vendor", "model", "unit"
    );
    for id in ids {
        match ctx.open(id.guid) {
            Ok(camera) => {
                let d = camera.description();
                println!(
                    "{:<20} {:<28} {:<24} {:>4}  {}",
                    format!("{:#018x}", d.guid),
                    d.vendor,
                    d.model,
                    d.unit,
                    if d.bmode_capable { "yes" } else { "no" }
                );
            }
            Err(e) => println!("{:<20} (cannot open: {e})", format!("{:#018x}", id.guid)),
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Parses a GUID written in hex, `0x` optional.
pub fn parse_guid(s: &str) -> anyhow::Result<u64> {
    let hex = s.trim().trim_start_matches("0x").trim_start_matches("0X");
    u64::from_str_radix(hex, 16)
        .with_context(|| format!("{s:?} is not a 64-bit GUID in hex (e.g. 0x00b09d0100a1b2c3)"))
}

const COLOR_CODINGS: [&str; 11] = [
    "MONO8", "YUV411", "YUV422", "YUV444", "RGB8", "MONO16", "RGB16", "MONO16S", "RGB16S", "RAW8",
    "RAW16",
];

fn color_coding_name(coding: u32) -> String {
    coding
        .checked_sub(352)
        .and_then(|i| COLOR_CODINGS.get(i as usize))
        .map_or_else(|| format!("coding {coding}"), |s| (*s).to_owned())
}

fn info(guid: &str) -> anyhow::Result<ExitCode> {
    let guid = parse_guid(guid)?;
    let ctx = dc1394::Context::new()?;
    let camera = ctx.open(guid)?;
    print!("{}", format_report(&camera.report()));
    Ok(ExitCode::SUCCESS)
}

/// The text `truthcart camera info` prints.
pub fn format_report(r: &CameraReport) -> String {
    use std::fmt::Write as _;
    let d = &r.description;
    let mut s = String::new();
    let _ = writeln!(s, "camera {:#018x}: {} {}", d.guid, d.vendor, d.model);
    let _ = writeln!(
        s,
        "  unit {}, vendor id {:#08x}, model id {:#08x}, 1394b {}{}",
        d.unit,
        d.vendor_id,
        d.model_id,
        if d.bmode_capable { "yes" } else { "no" },
        if d.is_ladybug3() {
            ""
        } else {
            "  (not a Ladybug3)"
        }
    );
    match &r.video_modes {
        Ok(modes) => {
            let _ = writeln!(s, "video modes ({}):", modes.len());
            for f7 in &r.format7 {
                match f7 {
                    Ok(m) => {
                        let known = Mode::from_format7_index(m.index)
                            .map_or(String::new(), |mode| format!("  [{mode}]"));
                        let _ = writeln!(
                            s,
                            "  FORMAT7_{}: max {}x{}, {}, packets {}..{} B{known}",
                            m.index,
                            m.max_width,
                            m.max_height,
                            color_coding_name(m.color_coding),
                            m.packet_unit_bytes,
                            m.packet_max_bytes
                        );
                    }
                    Err(e) => {
                        let _ = writeln!(s, "  (Format7 mode unreadable: {e})");
                    }
                }
            }
            let others = modes
                .iter()
                .filter(|&&m| hal_format7_index(m).is_none())
                .count();
            if others > 0 {
                let _ = writeln!(s, "  and {others} fixed IIDC modes");
            }
        }
        Err(e) => {
            let _ = writeln!(s, "video modes: unreadable: {e}");
        }
    }
    match &r.registers {
        Ok(regs) => {
            let _ = writeln!(s, "Ladybug registers:");
            for line in regs.to_string().lines() {
                let _ = writeln!(s, "  {line}");
            }
        }
        Err(e) => {
            let _ = writeln!(s, "Ladybug registers: unreadable: {e}");
        }
    }
    s
}

/// Format7 mode number of a `dc1394video_mode_t` (88..=95), as libdc1394 numbers them.
fn hal_format7_index(mode: u32) -> Option<u8> {
    (88..=95).contains(&mode).then(|| (mode - 88) as u8)
}

/// One recording to extract from.
#[derive(Debug, PartialEq, Eq)]
enum Input {
    Pgr(PathBuf),
    FrameFiles(Vec<PathBuf>),
    /// A frame store directory, and the JPEG plane size its run.toml records when it is not
    /// the camera's own (a simulated run at a reduced resolution).
    FrameStore(PathBuf, Option<(usize, usize)>),
}

/// The plane size of the images the run's `run.toml` (beside the `camera/` directory `dir`)
/// describes, when it differs from the Ladybug3's 1616x1232.
fn recorded_plane_size(dir: &Path) -> anyhow::Result<Option<(usize, usize)>> {
    let Some(run_toml) = dir.parent().map(|p| RunDir::new(p).run_toml()) else {
        return Ok(None);
    };
    if !run_toml.is_file() {
        return Ok(None);
    }
    let cart = super::load_config(&run_toml)?;
    let s0 = cart.camera.sensors.get(config::camera::SensorId::S0);
    let (w, h) = (s0.width as usize, s0.height as usize);
    Ok(
        ((w, h) != (hal::ladybug::SENSOR_WIDTH, hal::ladybug::SENSOR_HEIGHT))
            .then_some((w / 2, h / 2)),
    )
}

/// The recordings in the inputs: .pgr files one by one, runs of frame files together, and a
/// directory expanded to the .pgr and .raw files in it (and in its `camera/` subdirectory),
/// sorted by name.
fn collect_inputs(inputs: &[PathBuf]) -> anyhow::Result<Vec<Input>> {
    let mut files = Vec::new();
    let mut stores = Vec::new();
    for input in inputs {
        let store_dir = [input.clone(), RunDir::new(input).camera_dir()]
            .into_iter()
            .find(|d| d.join(hal::record::frame_store::DATA_FILE).is_file());
        if let Some(dir) = store_dir {
            let size = recorded_plane_size(&dir)?;
            stores.push(Input::FrameStore(dir, size));
            continue;
        }
        if input.is_dir() {
            let mut found = Vec::new();
            for dir in [input.clone(), RunDir::new(input).camera_dir()] {
                if !dir.is_dir() {
                    continue;
                }
                for entry in
                    fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))?
                {
                    let path = entry
                        .with_context(|| format!("reading {}", dir.display()))?
                        .path();
                    let ext = path
                        .extension()
                        .and_then(|e| e.to_str())
                        .map(str::to_ascii_lowercase);
                    if path.is_file() && matches!(ext.as_deref(), Some("pgr") | Some("raw")) {
                        found.push(path);
                    }
                }
            }
            if found.is_empty() {
                bail!(
                    "{}: no frame store, .pgr streams or .raw frame files in this run directory (or its camera/ subdirectory)",
                    input.display()
                );
            }
            found.sort();
            files.extend(found);
        } else if input.is_file() {
            files.push(input.clone());
        } else {
            bail!("{}: no such file or directory", input.display());
        }
    }
    let mut out: Vec<Input> = Vec::new();
    for f in files {
        let is_pgr = f
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("pgr"));
        if is_pgr {
            out.push(Input::Pgr(f));
        } else if let Some(Input::FrameFiles(run)) = out.last_mut() {
            run.push(f);
        } else {
            out.push(Input::FrameFiles(vec![f]));
        }
    }
    out.extend(stores);
    Ok(out)
}

/// Seconds with nanosecond digits, exact (`"12.000000500"`).
fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

struct Extractor<'a> {
    out: &'a Path,
    sensors: &'a [usize],
    quality: u8,
    decoder: Decoder,
    csv: BufWriter<fs::File>,
    frames: u64,
    images: u64,
    errors: ErrorCounts,
    bgr: opencv::core::Mat,
}

impl Extractor<'_> {
    fn frame(&mut self, bytes: &[u8], meta: &CameraFrameMeta) -> anyhow::Result<()> {
        let index = self.frames;
        self.frames += 1;
        if meta.is_truncated(bytes.len()) {
            log::warn!(
                "frame {index}: {} bytes do not fit the {}-byte buffer",
                meta.len,
                bytes.len()
            );
            self.errors.record(ErrorKind::Truncated);
            return Ok(());
        }
        let bytes = &bytes[..meta.len];
        // Validate the layout once per frame rather than once per sensor.
        let layout = match meta.mode.raw() {
            None => Frame::new_checked(bytes).map(|_| ()),
            Some(raw) => RawFrame::new_checked(bytes, raw).map(|_| ()),
        };
        if let Err(e) = layout {
            log::warn!("frame {index}: {e}");
            self.errors.record(e.kind());
            return Ok(());
        }
        let t_host = seconds(meta.t_host_ns);
        let t_camera = meta
            .cycle_time
            .map(|c| seconds(c.to_ns()))
            .unwrap_or_default();
        let sequence = meta.sequence.map(|s| s.to_string()).unwrap_or_default();
        for &sensor in self.sensors {
            if let Err(e) = self.decoder.bgr(bytes, meta.mode, sensor, &mut self.bgr) {
                log::warn!("frame {index} sensor {sensor}: {e}");
                self.errors.record(e.kind());
                continue;
            }
            let jpeg = encode_jpeg(&self.bgr, self.quality)?;
            let path = self.out.join(format!("{index:06}_{sensor}.jpg"));
            fs::write(&path, jpeg).with_context(|| format!("writing {}", path.display()))?;
            writeln!(self.csv, "{index},{sensor},{t_host},{t_camera},{sequence}")
                .context("writing frames.csv")?;
            self.images += 1;
        }
        Ok(())
    }

    fn drain<S: CameraSource>(&mut self, source: &mut S, name: &Path) -> anyhow::Result<()> {
        let mut buf = vec![0u8; source.max_frame_len()];
        while let Some(meta) = source
            .next_frame(&mut buf)
            .with_context(|| format!("reading {}", name.display()))?
        {
            self.frame(&buf, &meta)?;
        }
        Ok(())
    }
}

fn extract(
    inputs: &[PathBuf],
    out: &Path,
    sensors: &[usize],
    params: DecodeParams,
    quality: u8,
) -> anyhow::Result<ExitCode> {
    let recordings = collect_inputs(inputs)?;
    fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let csv_path = out.join("frames.csv");
    let csv =
        fs::File::create(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?;
    let mut ex = Extractor {
        out,
        sensors,
        quality,
        decoder: Decoder::new(params)?,
        csv: BufWriter::new(csv),
        frames: 0,
        images: 0,
        errors: ErrorCounts::default(),
        bgr: opencv::core::Mat::default(),
    };
    writeln!(ex.csv, "frame,sensor,t_host_s,t_camera_s,sequence").context("writing frames.csv")?;
    for rec in &recordings {
        match rec {
            Input::FrameStore(dir, plane_size) => {
                let mut source = FrameStoreSource::open(dir)
                    .with_context(|| format!("opening the frame store in {}", dir.display()))?;
                log::info!("{}: {} frames", dir.display(), source.store().len());
                // A reduced-resolution simulated run: decode with the planes it recorded.
                let store_decoder = Decoder::new(DecodeParams {
                    plane_size: *plane_size,
                    ..*ex.decoder.params()
                })?;
                let decoder = std::mem::replace(&mut ex.decoder, store_decoder);
                ex.drain(&mut source, dir)?;
                ex.decoder = decoder;
                for _ in 0..source.damaged() {
                    ex.errors.record(ErrorKind::Truncated);
                }
            }
            Input::Pgr(path) => {
                let mut source = PgrSource::open(path)?;
                let h = source.reader().header();
                log::info!(
                    "{}: {} images, {}, head serial {}, {} bytes of calibration",
                    path.display(),
                    h.image_count,
                    source.reader().mode(),
                    h.serial_head,
                    h.config_size
                );
                ex.drain(&mut source, path)?;
                for (kind, n) in source.errors().iter() {
                    for _ in 0..n {
                        ex.errors.record(kind);
                    }
                }
            }
            Input::FrameFiles(paths) => {
                let first = paths[0].clone();
                let mut source = FrameFilesSource::new(paths.clone());
                ex.drain(&mut source, &first)?;
                for (kind, n) in source.errors().iter() {
                    for _ in 0..n {
                        ex.errors.record(kind);
                    }
                }
            }
        }
    }
    ex.csv.flush().context("writing frames.csv")?;
    println!(
        "wrote {} images of {} frames to {} (index: frames.csv)",
        ex.images,
        ex.frames,
        out.display()
    );
    if ex.images == 0 {
        bail!("no image could be extracted (skipped: {})", ex.errors);
    }
    if ex.errors.total() > 0 {
        eprintln!("skipped (frames or images): {}", ex.errors);
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_fails_clearly_without_a_camera() {
        // No camera on this machine (and maybe no bus, or no libdc1394 in the build).
        let err = run(CameraCommand::List).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("no IEEE-1394 camera found")
                || msg.contains("built without libdc1394 support"),
            "{msg}"
        );
    }

    #[test]
    fn info_fails_clearly_without_a_camera() {
        let err = run(CameraCommand::Info {
            guid: "0x00b09d0100a1b2c3".into(),
        })
        .unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("no IEEE-1394 camera found")
                || msg.contains("built without libdc1394 support"),
            "{msg}"
        );
        assert!(parse_guid("zz").is_err());
        assert_eq!(
            parse_guid("0x00B09D0100A1B2C3").unwrap(),
            0x00b0_9d01_00a1_b2c3
        );
    }

    #[test]
    fn inputs_group_frame_files_and_expand_directories() {
        let dir = tempfile::tempdir().unwrap();
        let cam = dir.path().join("camera");
        fs::create_dir(&cam).unwrap();
        for name in ["b-00001.raw", "a.pgr", "b-00000.raw"] {
            fs::write(cam.join(name), b"x").unwrap();
        }
        fs::write(dir.path().join("notes.txt"), b"x").unwrap();
        let got = collect_inputs(&[dir.path().to_path_buf()]).unwrap();
        assert_eq!(
            got,
            vec![
                Input::Pgr(cam.join("a.pgr")),
                Input::FrameFiles(vec![cam.join("b-00000.raw"), cam.join("b-00001.raw")])
            ]
        );
        let empty = tempfile::tempdir().unwrap();
        assert!(collect_inputs(&[empty.path().to_path_buf()]).is_err());
        assert!(collect_inputs(&[dir.path().join("missing.pgr")]).is_err());
        assert_eq!(seconds(12_000_000_500), "12.000000500");
        assert_eq!(color_coding_name(361), "RAW8");
    }
}
