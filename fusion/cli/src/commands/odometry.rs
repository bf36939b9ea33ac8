//! `truthcart odometry`: LIDAR odometry over a capture, offline.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use hal::velodyne::DATA_PORT;
use serde::Serialize;

use fusion::odometry::capture::odometry_from_pcap;
use fusion::odometry::trajectory::write_tum;
use fusion::odometry::OdometryConfig;

use super::args::CaptureArgs;
use super::lidar::{Capture, ModelArg};

/// `truthcart odometry --pcap FILE --out traj.tum`
#[derive(Debug, Args)]
pub struct OdometryArgs {
    // The capture (an HDL-64E S2's, data packets on the Velodyne data port) and its
    // calibration.
    #[command(flatten)]
    input: CaptureArgs,
    /// The trajectory to write (TUM: `t x y z qx qy qz qw`, host seconds, platform frame P
    /// in the odometry frame, which is P at the first scan).
    #[arg(long)]
    out: PathBuf,
    /// Per-scan between factors as CSV: planar motion, its covariance, degeneracy.
    #[arg(long)]
    factors: Option<PathBuf>,
    /// Map voxel edge, metres.
    #[arg(long, default_value_t = OdometryConfig::default().voxel_size_m)]
    voxel_size: f64,
    /// Print one JSON object instead of the text summary.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Summary {
    pcap: String,
    /// The calibration that decoded the capture and where it came from.
    calibration: String,
    packets: u64,
    malformed_packets: u64,
    scans: usize,
    skipped_scans: usize,
    degenerate_scans: usize,
    planar_degenerate_scans: usize,
    distance_m: f64,
    duration_s: f64,
    decode_s: f64,
    odometry_s: f64,
    odometry_scans_per_s: f64,
    clock_rate: f64,
    clock_residual_us: f64,
}

pub fn run(args: OdometryArgs) -> anyhow::Result<ExitCode> {
    let pcap = &args.input.pcap;
    // The capture odometry decodes HDL-64E S2 data packets on the data port only.
    let capture = Capture::open(&args.input, ModelArg::Hdl64eS2, DATA_PORT)?;
    let calibration = format!("{} ({})", capture.calibration.source, capture.choice);
    log::info!("calibration: {calibration}");
    let config = OdometryConfig {
        voxel_size_m: args.voxel_size,
        ..OdometryConfig::default()
    };
    let result = odometry_from_pcap(pcap, &capture.calibration, config)
        .with_context(|| format!("odometry on {}", pcap.display()))?;
    let trajectory = result.trajectory();
    let out = File::create(&args.out).with_context(|| format!("{}", args.out.display()))?;
    let mut out = BufWriter::new(out);
    write_tum(
        &mut out,
        &format!("truthcart odometry of {}", pcap.display()),
        &trajectory,
    )
    .and_then(|_| out.flush())
    .with_context(|| format!("{}", args.out.display()))?;

    if let Some(path) = &args.factors {
        write_factors(path, &result.scans).with_context(|| format!("{}", path.display()))?;
    }

    let distance_m: f64 = trajectory
        .windows(2)
        .map(|w| (w[1].pose.translation.vector - w[0].pose.translation.vector).norm())
        .sum();
    let odometry_s = result.odometry_time.as_secs_f64();
    let summary = Summary {
        pcap: pcap.display().to_string(),
        calibration,
        packets: result.packets,
        malformed_packets: result.malformed.total(),
        scans: result.scans.len(),
        skipped_scans: result.skipped_scans,
        degenerate_scans: result.degenerate_scans(),
        planar_degenerate_scans: result
            .scans
            .iter()
            .filter(|s| {
                s.registration
                    .is_some_and(|r| r.degeneracy.planar_degenerate)
            })
            .count(),
        distance_m,
        duration_s: match (trajectory.first(), trajectory.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        },
        decode_s: result.decode_time.as_secs_f64(),
        odometry_s,
        odometry_scans_per_s: if odometry_s > 0.0 {
            result.scans.len() as f64 / odometry_s
        } else {
            0.0
        },
        clock_rate: result.clock.rate,
        clock_residual_us: result.clock.residual_rms_s * 1e6,
    };
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "{}: {} scans ({} skipped), {} degenerate ({} in x/y/yaw), {:.1} m in {:.1} s\n\
             odometry {:.2} s ({:.0} scans/s on one thread), decode {:.2} s\n\
             sensor clock -> host: rate {:.9}, residual {:.1} us\ncalibration {}\nwrote {}",
            summary.pcap,
            summary.scans,
            summary.skipped_scans,
            summary.degenerate_scans,
            summary.planar_degenerate_scans,
            summary.distance_m,
            summary.duration_s,
            summary.odometry_s,
            summary.odometry_scans_per_s,
            summary.decode_s,
            summary.clock_rate,
            summary.clock_residual_us,
            summary.calibration,
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn write_factors(path: &Path, scans: &[fusion::odometry::ScanOdometry]) -> std::io::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    writeln!(
        w,
        "t_s,dx_m,dy_m,dtheta_rad,cxx,cxy,cxt,cyy,cyt,ctt,degenerate,planar_degenerate,\
         eig0,eig1,eig2,eig3,eig4,eig5,correspondences,planar,iterations,passes,residual_rms_m"
    )?;
    for s in scans {
        let Some(r) = s.registration else { continue };
        let c = r.motion.covariance;
        let e = r.degeneracy.eigenvalues;
        writeln!(
            w,
            "{:.6},{:.6},{:.6},{:.7},{:.3e},{:.3e},{:.3e},{:.3e},{:.3e},{:.3e},{},{},\
             {:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{},{},{},{},{:.4}",
            s.t_s,
            r.motion.x_m,
            r.motion.y_m,
            r.motion.theta_rad,
            c[0][0],
            c[0][1],
            c[0][2],
            c[1][1],
            c[1][2],
            c[2][2],
            u8::from(r.degeneracy.is_degenerate()),
            u8::from(r.degeneracy.planar_degenerate),
            e[0],
            e[1],
            e[2],
            e[3],
            e[4],
            e[5],
            r.correspondences,
            r.planar_correspondences,
            r.iterations,
            r.passes,
            r.residual_rms_m
        )?;
    }
    w.flush()
}
