//! The odometry side of `scripts/bench-odometry`.
//!
//! `odometry_bench export PCAP SCANS.bin [CALIBRATION]` decodes an HDL-64E S2 capture once and
//! writes its scans in the platform frame P with per-point times, the one input both
//! odometries read (kiss-icp through numpy, see `scripts/peer/kiss_icp_odometry.py`):
//!
//! ```text
//! "TCSCANS1", u32 scans, then per scan: f64 t_end_host_s, u32 n,
//!   n x (f32 x, f32 y, f32 z) metres in P, n x f32 t_s relative to the scan end (<= 0)
//! ```
//! (little-endian).
//!
//! `odometry_bench run SCANS.bin OUT.tum [VOXEL_M]` runs truthcart's odometry over them on this
//! thread and prints one JSON line: scans, CPU and wall seconds spent in the odometry.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::time::Instant;

use fusion::clock::LidarClock;
use fusion::odometry::capture::MIN_SCAN_POINTS;
use fusion::odometry::trajectory::{write_tum, StampedPose};
use fusion::odometry::{points_from_scan, scan_end_us, Odometry, OdometryConfig, TimedPoint};
use hal::pcap::PcapFile;
use hal::velodyne::packet::Packet;
use hal::velodyne::{Calibration, Model, ScanAssembler, ScanConfig, DATA_PORT};

const MAGIC: &[u8; 8] = b"TCSCANS1";

/// CPU time of this process, seconds: the benchmark machine is shared, and CPU time is what
/// one thread's budget on the cart is about.
fn cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn export(pcap: &Path, out: &Path, calibration: &Calibration) -> anyhow::Result<()> {
    let file = PcapFile::open(pcap)?;
    let model = Model::Hdl64eS2;
    let mut assembler = ScanAssembler::new(model, calibration, ScanConfig::default())?;
    // Host time of a sensor time: the capture odometry's LIDAR clock, fitted to every packet,
    // applied after the pass.
    let mut clock = LidarClock::new(model);
    let mut scans: Vec<(f64, Vec<TimedPoint>)> = Vec::new();
    let mut keep = |scan: hal::velodyne::Scan| {
        if scan.points.len() >= MIN_SCAN_POINTS {
            scans.push((scan_end_us(&scan), points_from_scan(&scan)));
        }
    };
    for d in file.datagrams(Some(DATA_PORT))? {
        if let Ok(scan) = assembler.push_bytes(d.payload) {
            clock.observe(Packet::new_unchecked(d.payload).timestamp_us(), d.t_ns);
            if let Some(scan) = scan {
                keep(scan);
            }
        }
    }
    while let Some(scan) = assembler.finish() {
        keep(scan);
    }
    clock.finish();
    let fit = clock.fit();

    let mut w = BufWriter::new(File::create(out)?);
    w.write_all(MAGIC)?;
    w.write_all(&(scans.len() as u32).to_le_bytes())?;
    for (end_us, points) in &scans {
        w.write_all(&fit.host_s(*end_us).to_le_bytes())?;
        w.write_all(&(points.len() as u32).to_le_bytes())?;
        for p in points {
            for c in [p.position.x, p.position.y, p.position.z] {
                w.write_all(&(c as f32).to_le_bytes())?;
            }
        }
        for p in points {
            w.write_all(&(p.t_s as f32).to_le_bytes())?;
        }
    }
    w.flush()?;
    eprintln!(
        "{}: {} scans -> {}",
        pcap.display(),
        scans.len(),
        out.display()
    );
    Ok(())
}

fn read_scans(path: &Path) -> anyhow::Result<Vec<(f64, Vec<TimedPoint>)>> {
    let mut r = BufReader::new(File::open(path)?);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)?;
    anyhow::ensure!(&magic == MAGIC, "{}: not a scans file", path.display());
    let mut b4 = [0u8; 4];
    let mut b8 = [0u8; 8];
    r.read_exact(&mut b4)?;
    let count = u32::from_le_bytes(b4) as usize;
    let mut scans = Vec::with_capacity(count);
    for _ in 0..count {
        r.read_exact(&mut b8)?;
        let t = f64::from_le_bytes(b8);
        r.read_exact(&mut b4)?;
        let n = u32::from_le_bytes(b4) as usize;
        let mut raw = vec![0u8; n * 16];
        r.read_exact(&mut raw)?;
        let f = |i: usize| f32::from_le_bytes(raw[4 * i..4 * i + 4].try_into().expect("4 bytes"));
        let points = (0..n)
            .map(|i| TimedPoint {
                position: nalgebra::Point3::new(
                    f(3 * i) as f64,
                    f(3 * i + 1) as f64,
                    f(3 * i + 2) as f64,
                ),
                t_s: f(3 * n + i) as f64,
            })
            .collect();
        scans.push((t, points));
    }
    Ok(scans)
}

fn run(scans: &Path, out: &Path, voxel_size_m: Option<f64>) -> anyhow::Result<()> {
    let scans = read_scans(scans)?;
    let mut config = OdometryConfig::default();
    if let Some(v) = voxel_size_m {
        config.voxel_size_m = v;
    }
    let mut odometry = Odometry::new(config);
    let mut poses = Vec::with_capacity(scans.len());
    let mut degenerate = 0;
    let (cpu0, wall0) = (cpu_s(), Instant::now());
    for (t, points) in &scans {
        let r = odometry.register(*t, points);
        degenerate += usize::from(r.registration.is_some_and(|g| g.degeneracy.is_degenerate()));
        poses.push(StampedPose {
            t_s: r.t_s,
            pose: r.pose,
        });
    }
    let (cpu, wall) = (cpu_s() - cpu0, wall0.elapsed().as_secs_f64());
    write_tum(
        BufWriter::new(File::create(out)?),
        "truthcart odometry",
        &poses,
    )?;
    println!(
        "{{\"scans\":{},\"cpu_s\":{cpu:.4},\"wall_s\":{wall:.4},\"degenerate_scans\":{degenerate},\"voxel_size_m\":{}}}",
        scans.len(),
        config.voxel_size_m
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: odometry_bench export PCAP SCANS.bin [CALIBRATION] | run SCANS.bin OUT.tum [VOXEL_M]";
    match args.get(1).map(String::as_str) {
        Some("export") if args.len() >= 4 => {
            let calibration = match args.get(4) {
                Some(p) => Calibration::load(p)?,
                None => Calibration::builtin_hdl64e_s2(),
            };
            export(Path::new(&args[2]), Path::new(&args[3]), &calibration)
        }
        Some("run") if args.len() >= 4 => run(
            Path::new(&args[2]),
            Path::new(&args[3]),
            args.get(4).map(|v| v.parse()).transpose()?,
        ),
        _ => anyhow::bail!("{usage}"),
    }
}
