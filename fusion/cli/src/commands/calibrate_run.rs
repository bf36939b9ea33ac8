//! `truthcart calibrate time-offset RUN_DIR` and `truthcart calibrate extrinsics RUN_DIR`:
//! what a recorded run says about the cart's own knowledge, offline. Both run the fusion over
//! the run (no database is written) and print its end-of-run self-calibration
//! (`fusion::selfcal`): the camera's delay, the head's planar mount, each with its sigma, or
//! why the run does not constrain it.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use config::camera::SensorId;
use fusion::fuse::offline::feed_run_dir;
use fusion::fuse::FusionRun;
use fusion::selfcal::SelfCalibration;
use hal::ladybug::RigidCorrection;
use serde_json::json;

/// The recorded run both commands fuse.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The recorded run directory (its lidar.pcap, camera/ and run.toml).
    pub run: PathBuf,
    /// The cart configuration (default: the run's run.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The landmark survey (overrides markers.landmarks).
    #[arg(long)]
    pub survey: Option<PathBuf>,
}

/// `truthcart calibrate time-offset`
#[derive(Debug, Args)]
pub struct TimeOffsetArgs {
    /// The run.
    #[command(flatten)]
    pub run: RunArgs,
    /// Print `{"delay_s":D,"sigma_s":S,"prior_s":P,"increments":N,"residual_rad":R}` (or
    /// `{"not_constrained":REASON}`) instead of a sentence.
    #[arg(long)]
    pub json: bool,
}

/// `truthcart calibrate extrinsics`
#[derive(Debug, Args)]
pub struct ExtrinsicsArgs {
    /// The run.
    #[command(flatten)]
    pub run: RunArgs,
    /// Print the head correction and its sigmas as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write the configuration with every sensor's extrinsics corrected to FILE (default
    /// RUN_DIR/calibrated.toml): the recording's own run.toml is never touched.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "")]
    pub write_config: Option<PathBuf>,
}

/// Runs the fusion over `run` with the self-calibration on; returns the configuration and the
/// finished run.
fn calibrated_run(args: &RunArgs) -> anyhow::Result<(config::Config, FusionRun)> {
    let run = args.run.as_path();
    let (cfg, mut setup) =
        super::fuse::configured_setup(args.config.as_deref(), Some(run), args.survey.as_deref())?;
    setup.fuse.self_calibrate = true;
    setup.fuse.batch_after_run = true;
    if setup.fuse.ceiling.is_none() {
        log::warn!(
            "fusion.ceiling_sensor {} does not look up or down: no image rotation to time the \
             camera with",
            cfg.fusion.ceiling_sensor
        );
    }
    let mut fusion = FusionRun::new(setup.fuse)?;
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(format!("fusing {}", run.display()));
    let mut n = 0u64;
    feed_run_dir(run, &mut fusion, |_, _| {
        n += 1;
        if n.is_multiple_of(4096) {
            bar.tick();
        }
    })
    .with_context(|| format!("fusing {}", run.display()))?;
    fusion.finish()?;
    bar.finish_and_clear();
    Ok((cfg, fusion))
}

fn self_calibration(fusion: &FusionRun) -> anyhow::Result<&SelfCalibration> {
    fusion
        .self_calibration()
        .context("the run has no solved graph to calibrate against (no LIDAR scans?)")
}

/// `calibrate time-offset`.
pub fn time_offset(args: TimeOffsetArgs) -> anyhow::Result<ExitCode> {
    let (_, fusion) = calibrated_run(&args.run)?;
    let cal = self_calibration(&fusion)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        let value = match &cal.time_offset {
            Ok(t) => serde_json::to_value(t)?,
            Err(e) => json!({ "not_constrained": e.to_string() }),
        };
        writeln!(out, "{value}")?;
    } else {
        match &cal.time_offset {
            Ok(t) => writeln!(
                out,
                "camera delay (exposure to host arrival, beyond the bus transfer): {:.2} ms +- \
                 {:.2} ms (prior {:.2} ms; {} image-rotation increments, residual {:.3} mrad)",
                t.delay_s * 1e3,
                t.sigma_s * 1e3,
                t.prior_s * 1e3,
                t.increments,
                t.residual_rad * 1e3
            )?,
            Err(e) => writeln!(out, "camera delay not measured: {e}")?,
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `calibrate extrinsics RUN_DIR`.
pub fn extrinsics(args: ExtrinsicsArgs) -> anyhow::Result<ExitCode> {
    let (mut cfg, fusion) = calibrated_run(&args.run)?;
    let cal = self_calibration(&fusion)?;
    let mut out = std::io::stdout().lock();
    let fit = match &cal.head {
        Ok(fit) => fit,
        Err(e) => {
            if args.json {
                writeln!(out, "{}", json!({ "not_constrained": e.to_string() }))?;
                return Ok(ExitCode::SUCCESS);
            }
            bail!("the head's mount was not measured: {e}");
        }
    };
    let c = &fit.correction;
    let s = &fit.sigma;
    let tilt = cal.tilt.as_ref().ok();
    let deg = |v: f64| serde_json::Value::from(v.to_degrees());
    let (roll, pitch, sigma_roll, sigma_pitch) = match tilt {
        Some(t) => (
            deg(t.droll_rad),
            deg(t.dpitch_rad),
            deg(t.sigma_roll_rad),
            deg(t.sigma_pitch_rad),
        ),
        None => Default::default(),
    };
    let height = cal.height;
    // The run does not tell the head's translation in the plane (the trajectory takes it;
    // fusion::selfcal): said, not printed.
    let mut not_constrained = vec!["dx_m", "dy_m"];
    if height.is_none() {
        not_constrained.push("dz_m");
    }
    if tilt.is_none() {
        not_constrained.extend(["droll_deg", "dpitch_deg"]);
    }
    // The run constrains the planar mount, the tilt (the markers' edges) and the height (their
    // surveyed heights); what it cannot is null.
    let report = json!({
        "head_correction": {
            "dx_m": null, "dy_m": null, "dz_m": height.map(|h| h.dz_m),
            "droll_deg": roll, "dpitch_deg": pitch, "dyaw_deg": c.dyaw_rad.to_degrees(),
        },
        "sigma": {
            "dx_m": null, "dy_m": null, "dz_m": height.map(|h| h.sigma_m),
            "droll_deg": sigma_roll, "dpitch_deg": sigma_pitch, "dyaw_deg": s.dyaw_rad.to_degrees(),
        },
        "applied": cal.head_applied,
        "not_constrained": not_constrained,
        "sightings": fit.sightings,
        "landmarks": fit.landmarks,
        "rms_whitened": fit.rms_whitened,
        "edges": tilt.map_or(0, |t| t.edges),
    });
    if args.json {
        writeln!(out, "{report}")?;
    } else {
        writeln!(
            out,
            "head mount, true minus configured (platform axes, about the head's centre), from \
             {} sightings of {} markers:",
            fit.sightings, fit.landmarks
        )?;
        writeln!(
            out,
            "  dx, dy: not constrained: the trajectory takes a head offset in the plane (the \
             geo-tags stay right; measure them on the bench)"
        )?;
        writeln!(
            out,
            "  dyaw {:+8.3} deg +- {:.3} deg",
            c.dyaw_rad.to_degrees(),
            s.dyaw_rad.to_degrees()
        )?;
        match tilt {
            Some(t) => {
                writeln!(
                    out,
                    "  droll {:+8.3} deg +- {:.3} deg   (from {} marker edges)",
                    t.droll_rad.to_degrees(),
                    t.sigma_roll_rad.to_degrees(),
                    t.edges
                )?;
                writeln!(
                    out,
                    "  dpitch {:+7.3} deg +- {:.3} deg",
                    t.dpitch_rad.to_degrees(),
                    t.sigma_pitch_rad.to_degrees()
                )?;
            }
            None => writeln!(
                out,
                "  droll, dpitch: not constrained by the markers' edges"
            )?,
        }
        match height {
            Some(h) => writeln!(
                out,
                "  dz   {:+8.2} mm +- {:.2} mm   (from {} markers' surveyed heights)",
                h.dz_m * 1e3,
                h.sigma_m * 1e3,
                h.markers
            )?,
            None => writeln!(
                out,
                "  dz: not constrained (the survey has no marker heights)"
            )?,
        }
        if !cal.head_applied {
            writeln!(
                out,
                "  (not applied to the geo-tags: within 3 sigma of zero, or a sigma beyond 1 cm / \
                 0.2 deg)"
            )?;
        }
    }
    if let Some(path) = &args.write_config {
        let path = if path.as_os_str().is_empty() {
            args.run.run.join("calibrated.toml")
        } else {
            path.clone()
        };
        let correction = RigidCorrection {
            dx_m: 0.0,
            dy_m: 0.0,
            dyaw_deg: c.dyaw_rad.to_degrees(),
            droll_deg: tilt.map_or(0.0, |t| t.droll_rad.to_degrees()),
            dpitch_deg: tilt.map_or(0.0, |t| t.dpitch_rad.to_degrees()),
            dz_m: height.map_or(0.0, |h| h.dz_m),
        };
        correct_head(&mut cfg, &correction);
        if let Ok(t) = &cal.time_offset {
            cfg.fusion.camera_delay_s = t.delay_s;
        }
        std::fs::write(
            &path,
            cfg.to_toml().context("serializing the configuration")?,
        )
        .with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "wrote {} (the head's sensors moved by the correction)",
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Moves every configured sensor by the head correction `c` (about the head's centre).
fn correct_head(cfg: &mut config::Config, c: &RigidCorrection) {
    let s0 = cfg.camera.sensors.get(SensorId::S0);
    let head = rig::head_model(&cfg.camera, s0.width, s0.height);
    let moved = head.corrected(c);
    for (id, m) in SensorId::ALL.into_iter().zip(moved.sensors.iter()) {
        cfg.camera.sensors.get_mut(id).set_pose(&m.r_p_s, m.t_p_s);
    }
}
