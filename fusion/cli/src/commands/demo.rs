//! `truthcart demo`: the main job. On a machine without sensors: simulate the thesis run (the
//! hallway, three loops, the HDL-64E S2 and the Ladybug3), start `truthcart replay --record`
//! (the acquisition daemon, streaming the run in over loopback UDP and the replay camera
//! source) and `truthcart fuse` as real processes connected over iceoryx2, let fusion run its
//! end-of-run pass when the replay stops the run, export the database, and report the geo-tag
//! accuracy against the simulator's ground truth.

use std::io::Write;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;
use contract::control::{client, Request};
use hal::record::{run_dir, RunDir};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

use super::args::RuntimeDirArgs;

/// `truthcart demo [--out DIR]`
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Working directory (simulated run, configuration, recordings, exports).
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    /// Counter-clockwise loops of the hallway.
    #[arg(long, default_value_t = 3)]
    loops: u32,
    /// Only the first this many seconds of the run.
    #[arg(long)]
    seconds: Option<f64>,
    /// Camera image size per sensor, WIDTHxHEIGHT.
    #[arg(long, default_value = "808x616", value_parser = super::sim::parse_resolution)]
    resolution: (u32, u32),
    /// Replay speed (1 = real time).
    #[arg(long, default_value_t = 4.0)]
    speed: f64,
    /// The thesis-size run at the camera's full resolution (1616x1232), at real time.
    #[arg(long)]
    full: bool,
    /// Simulation seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulate again even if the working directory holds this very simulation.
    #[arg(long)]
    fresh: bool,
}

/// A child process that is killed if the demo fails before waiting for it.
struct Proc {
    name: &'static str,
    child: Option<Child>,
}

impl Proc {
    fn spawn(name: &'static str, cmd: &mut Command) -> anyhow::Result<Proc> {
        let child = cmd.spawn().with_context(|| format!("starting {name}"))?;
        Ok(Proc {
            name,
            child: Some(child),
        })
    }

    fn signal(&self, sig: i32) {
        if let Some(c) = &self.child {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(c.id() as i32, sig) };
        }
    }

    /// Waits up to `timeout`; kills it after that.
    fn wait(&mut self, timeout: Duration) -> anyhow::Result<std::process::ExitStatus> {
        let Some(mut child) = self.child.take() else {
            bail!("{} was already waited for", self.name);
        };
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = child.try_wait()? {
                return Ok(status);
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                bail!("{} did not finish within {:?}; killed", self.name, timeout);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The free space the demo's daemon keeps (its default, 10 GiB, is for a cart's disk).
const MIN_FREE_BYTES: u64 = 1 << 30;

/// Bytes of a file, or of the files in a directory.
fn dir_bytes(path: &Path) -> u64 {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => m.len(),
        Ok(_) => std::fs::read_dir(path)
            .map(|d| {
                d.filter_map(|e| e.ok().and_then(|e| e.metadata().ok()))
                    .map(|m| m.len())
                    .sum()
            })
            .unwrap_or(0),
        Err(_) => 0,
    }
}

fn free_udp_port() -> anyhow::Result<u16> {
    let s = UdpSocket::bind("127.0.0.1:0")?;
    Ok(s.local_addr()?.port())
}

fn log_file(path: &Path) -> anyhow::Result<Stdio> {
    Ok(Stdio::from(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    ))
}

/// The daemon's status object (`{"ok":true,"status":STATUS}` -> STATUS).
fn status(socket: &Path) -> Option<Value> {
    client::request(socket, Request::Status, Duration::from_secs(5))
        .ok()
        .map(|mut r| r["status"].take())
        .filter(|s| !s.is_null())
}

pub fn run(mut args: DemoArgs) -> anyhow::Result<ExitCode> {
    if args.full {
        args.resolution = (1616, 1232);
        args.speed = 1.0;
    }
    if !(args.speed.is_finite() && args.speed > 0.0 && args.speed <= 50.0) {
        bail!("--speed {}: must be in (0, 50]", args.speed);
    }
    let started = Instant::now();
    let exe = std::env::current_exe().context("locating the truthcart binary")?;
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let out = std::fs::canonicalize(out)?;
    let sim = out.join("sim");
    let (w, h) = args.resolution;

    // 1. The simulated run (kept between demos when nothing changed: it is deterministic).
    let stamp = serde_json::json!({
        "loops": args.loops, "seconds": args.seconds, "resolution": format!("{w}x{h}"),
        "seed": args.seed, "version": env!("CARGO_PKG_VERSION"),
        // The simulator's own sources: a new world or renderer is a new run even at the same
        // version (a cache from before the building got its signs and posters was reused).
        "simulator": sim::SOURCE_HASH,
    })
    .to_string();
    let stamp_path = out.join("sim.stamp");
    let sim_run = RunDir::new(&sim);
    // A run simulated by another build whose run.toml this one no longer reads (a config key
    // removed since) is simulated again rather than failing later.
    let reuse = !args.fresh
        && std::fs::read_to_string(&stamp_path).is_ok_and(|s| s == stamp)
        && sim_run.truth().camera_frames_csv().is_file()
        && std::fs::read_to_string(sim_run.run_toml())
            .is_ok_and(|t| config::Config::from_toml_str(&t, run_dir::RUN_TOML).is_ok());
    if reuse {
        println!(
            "[1/5] simulated run: reusing {} (same settings; --fresh to redo)",
            sim.display()
        );
    } else {
        let _ = std::fs::remove_file(&stamp_path);
        let _ = std::fs::remove_dir_all(&sim);
        let bar = spinner(&format!(
            "[1/5] simulating {} loop(s) at {w}x{h} (LIDAR ray-cast, six camera sensors rendered)",
            args.loops
        ));
        let mut cmd = Command::new(&exe);
        cmd.args(["sim", "run", "--out"])
            .arg(&sim)
            .args(["--loops", &args.loops.to_string()])
            .args(["--resolution", &format!("{w}x{h}")])
            .args(["--seed", &args.seed.to_string()])
            .stdout(log_file(&out.join("sim.log"))?)
            .stderr(log_file(&out.join("sim.err"))?);
        if let Some(s) = args.seconds {
            cmd.args(["--seconds", &s.to_string()]);
        }
        let mut p = Proc::spawn("sim run", &mut cmd)?;
        let st = p.wait(Duration::from_secs(3 * 3600))?;
        bar.finish_and_clear();
        if !st.success() {
            bail!(
                "sim run failed ({st}); see {}",
                out.join("sim.err").display()
            );
        }
        std::fs::write(&stamp_path, &stamp)?;
        println!(
            "[1/5] simulated run written to {} ({:.0} s)",
            sim.display(),
            started.elapsed().as_secs_f64()
        );
    }
    let total_packets = count_packets(&sim_run.lidar_pcap())?;
    // The recording is the simulated run again (pcap and frame store); the daemon stops a run
    // that would leave less than its margin free, so check before starting.
    let run_bytes = dir_bytes(&sim_run.lidar_pcap()) + dir_bytes(&sim_run.camera_dir());
    let need = run_bytes + MIN_FREE_BYTES;
    if let Some((free, _)) = acquire::recorder::disk_space(&out) {
        if free < need {
            bail!(
                "{}: {:.1} GB free, the demo's recording needs {:.1} GB (plus {:.1} GB margin): \
                 free some space or pass --out on a bigger disk",
                out.display(),
                free as f64 / 1e9,
                run_bytes as f64 / 1e9,
                MIN_FREE_BYTES as f64 / 1e9
            );
        }
    }
    let total_frames = hal::record::frame_store::FrameStore::open(&sim_run.camera_dir())
        .map(|s| s.len())
        .unwrap_or(0);

    // 2. The cart configuration for this machine: loopback, the replay camera, the survey.
    let runtime = out.join("rt");
    let runs = out.join("runs");
    let _ = std::fs::remove_dir_all(&runs);
    std::fs::create_dir_all(&runs)?;
    std::fs::create_dir_all(&runtime)?;
    let port = free_udp_port()?;
    let cart_path = out.join("cart.toml");
    // The replay and fusion are given --runtime-dir, so the socket is where this says.
    let runtime_args = RuntimeDirArgs {
        runtime_dir: Some(runtime.clone()),
    };
    let socket = runtime_args.socket_path(None);
    write_cart_config(&sim_run, &cart_path, &runs, &socket, port, args.speed)?;

    // 3. The processes: `truthcart replay` (the acquisition daemon replaying the simulated
    // run, re-recording it) and fusion; the replay sends nothing before fusion subscribes.
    let t_acquire = Instant::now();
    let replay_json = out.join("replay.json");
    let mut acquire = Proc::spawn(
        "truthcart replay",
        Command::new(&exe)
            .arg("replay")
            .arg(&sim)
            .arg("--config")
            .arg(&cart_path)
            .arg("--runtime-dir")
            .arg(&runtime)
            .args(["--speed", &args.speed.to_string()])
            .args(["--record", "--hold", "--wait-subscribers", "1", "--json"])
            .stdout(log_file(&replay_json)?)
            .stderr(log_file(&out.join("acquire.log"))?),
    )?;
    let deadline = Instant::now() + Duration::from_secs(30);
    while status(&socket).is_none() {
        if Instant::now() > deadline {
            bail!(
                "the daemon did not come up; see {}",
                out.join("acquire.log").display()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let ready = runtime.join("fuse.ready");
    let _ = std::fs::remove_file(&ready);
    let mut fuse = Proc::spawn(
        "truthcart fuse",
        Command::new(&exe)
            .args(["fuse", "--config"])
            .arg(&cart_path)
            .arg("--runtime-dir")
            .arg(&runtime)
            .arg("--truth")
            .arg(sim_run.truth_dir())
            .arg("--ready-file")
            .arg(&ready)
            .arg("--json")
            .stdout(log_file(&out.join("fuse.json"))?)
            .stderr(log_file(&out.join("fuse.log"))?),
    )?;
    let deadline = Instant::now() + Duration::from_secs(60);
    let run_dir = loop {
        let st = status(&socket).unwrap_or(Value::Null);
        if ready.exists() && st["recording"]["state"] == "recording" {
            break PathBuf::from(st["recording"]["run_dir"].as_str().unwrap_or_default());
        }
        if Instant::now() > deadline {
            bail!(
                "fusion did not subscribe, or the replay did not start recording; see {} and {}",
                out.join("fuse.log").display(),
                out.join("acquire.log").display()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    println!(
        "[2/5] replay (pid {}) recording to {}, fuse subscribed",
        acquire.child.as_ref().map_or(0, |c| c.id()),
        run_dir.display()
    );

    // 4. The replay streams the run in; its summary line says when both streams have ended.
    let t_stream = Instant::now();
    let bar = ProgressBar::new(total_packets);
    bar.set_style(
        ProgressStyle::with_template(
            "[3/5] streaming {bar:40} {pos}/{len} LIDAR packets, {msg} [{elapsed_precise}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let replayed = loop {
        if let Some(summary) = std::fs::read_to_string(&replay_json).ok().and_then(|t| {
            t.lines()
                .last()
                .and_then(|l| serde_json::from_str::<Value>(l).ok())
        }) {
            break summary;
        }
        if let Some(st) = acquire
            .child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
        {
            bail!(
                "truthcart replay failed ({st}); see {}",
                out.join("acquire.log").display()
            );
        }
        if let Some(st) = status(&socket) {
            bar.set_position(st["lidar"]["packets"].as_u64().unwrap_or(0));
            bar.set_message(format!(
                "{}/{} camera frames",
                st["camera"]["frames"].as_u64().unwrap_or(0),
                total_frames
            ));
        }
        std::thread::sleep(Duration::from_millis(250));
    };
    bar.set_position(replayed["lidar"]["packets_received"].as_u64().unwrap_or(0));
    bar.finish();
    let stream_s = t_stream.elapsed().as_secs_f64();
    let final_status = status(&socket).unwrap_or(Value::Null);
    let stop = replayed["recording"].clone();
    if stop.is_null() || stop["failed"] != false {
        bail!(
            "the replay's recording failed ({}); see {}",
            final_status["recording"]["error"]
                .as_str()
                .unwrap_or("no reason given"),
            out.join("acquire.log").display()
        );
    }

    // 5. Fusion's end-of-run pass, then the daemon's exit.
    let bar = spinner("[4/5] fusion: end-of-run batch pass and final re-tagging");
    let fuse_status = fuse.wait(Duration::from_secs(1800))?;
    bar.finish_and_clear();
    acquire.signal(libc::SIGTERM);
    let acquire_status = acquire.wait(Duration::from_secs(60))?;
    let acquire_s = t_acquire.elapsed().as_secs_f64();
    if !fuse_status.success() {
        bail!(
            "fusion failed ({fuse_status}); see {}",
            out.join("fuse.log").display()
        );
    }
    if !acquire_status.success() {
        log::warn!("the daemon exited with {acquire_status}");
    }
    let summary: Value = std::fs::read_to_string(out.join("fuse.json"))
        .ok()
        .and_then(|s| s.lines().last().and_then(|l| serde_json::from_str(l).ok()))
        .context("reading fusion's summary")?;

    // 6. Export.
    let export = out.join("export");
    let _ = std::fs::remove_dir_all(&export);
    for format in ["tum", "colmap", "csv"] {
        let st = Command::new(&exe)
            .arg("export")
            .arg(&run_dir)
            .args(["--format", format, "--out"])
            .arg(export.join(format))
            .stdout(Stdio::null())
            .status()
            .with_context(|| format!("running export --format {format}"))?;
        if !st.success() {
            bail!("export --format {format} failed ({st})");
        }
    }
    println!("[5/5] exported TUM, COLMAP and CSV to {}", export.display());
    report(
        &summary,
        &final_status,
        &stop,
        total_packets,
        total_frames as u64,
        &run_dir,
        args.speed,
        stream_s,
        acquire_s,
        started.elapsed().as_secs_f64(),
    );
    Ok(ExitCode::SUCCESS)
}

fn spinner(msg: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_message(msg.to_owned());
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
}

fn count_packets(pcap: &Path) -> anyhow::Result<u64> {
    let file = hal::pcap::PcapFile::open(pcap)?;
    Ok(file.datagrams(Some(hal::velodyne::DATA_PORT))?.count() as u64)
}

/// The simulated run's own configuration (its sensors' intrinsics at the rendered size),
/// set up for this machine: LIDAR on a loopback port, the camera replaying the simulated
/// frames aligned with the LIDAR stream, recordings and sockets under the demo directory,
/// the survey the simulator wrote, and the noise the simulator models.
fn write_cart_config(
    sim: &RunDir,
    path: &Path,
    runs: &Path,
    socket: &Path,
    port: u16,
    speed: f64,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(sim.run_toml()).context("the simulated run.toml")?;
    let mut doc: toml::Table = text.parse().context("parsing the simulated run.toml")?;
    let table = |doc: &mut toml::Table, k: &str| -> anyhow::Result<toml::Table> {
        Ok(doc
            .remove(k)
            .and_then(|v| v.as_table().cloned())
            .unwrap_or_default())
    };
    let set = |t: &mut toml::Table, k: &str, v: toml::Value| {
        t.insert(k.to_owned(), v);
    };
    let p = |p: &Path| toml::Value::String(p.display().to_string());
    let mut lidar = table(&mut doc, "lidar")?;
    set(&mut lidar, "bind_address", "127.0.0.1".into());
    set(&mut lidar, "port", i64::from(port).into());
    let mut camera = table(&mut doc, "camera")?;
    set(&mut camera, "backend", "replay".into());
    set(&mut camera, "replay_path", p(sim.root()));
    set(&mut camera, "replay_speed", speed.into());
    set(&mut camera, "replay_anchor", "lidar".into());
    let mut markers = table(&mut doc, "markers")?;
    set(&mut markers, "landmarks", p(&sim.truth().survey_csv()));
    // PnP needs no per-camera fit; the thesis's area model is for its own camera (run
    // `truthcart calibrate range` on this camera's images to use it).
    set(&mut markers, "range_method", "pnp".into());
    let mut noise = table(&mut doc, "noise")?;
    // The simulator's survey is a tape measurement with 12 mm per axis (sim::truth).
    set(
        &mut noise,
        "landmark_prior_sigma_m",
        sim::truth::SURVEY_SIGMA_M.into(),
    );
    set(&mut noise, "bearing_sigma_deg", 0.2.into());
    set(&mut noise, "pnp_range_sigma_m", 0.01.into());
    let mut recording = table(&mut doc, "recording")?;
    set(&mut recording, "directory", p(runs));
    set(
        &mut recording,
        "min_free_bytes",
        (MIN_FREE_BYTES as i64).into(),
    );
    // Room for a second of frames per subscriber at the replay speed: fusion takes them out of
    // shared memory promptly, but a loaded machine can stall it. (The reservation is for the
    // mode's largest frame; only the bytes actually written are ever touched.)
    let buffer_frames = ((10.0 * speed).ceil() as i64).clamp(8, 64);
    let mut ipc = table(&mut doc, "ipc")?;
    set(&mut ipc, "camera_buffer_frames", buffer_frames.into());
    set(&mut ipc, "max_subscribers", 2.into());
    set(
        &mut ipc,
        "service_prefix",
        format!("truthcart-demo-{}", std::process::id()).into(),
    );
    set(&mut ipc, "control_socket", p(socket));
    for (k, t) in [
        ("lidar", lidar),
        ("camera", camera),
        ("markers", markers),
        ("noise", noise),
        ("recording", recording),
        ("ipc", ipc),
    ] {
        doc.insert(k.to_owned(), toml::Value::Table(t));
    }
    let text = toml::to_string(&doc)?;
    // Validate it the way the daemon will.
    let tmp = path.with_extension("toml.tmp");
    std::fs::write(&tmp, &text)?;
    super::load_config(&tmp).context("the demo's cart config")?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn report(
    summary: &Value,
    status: &Value,
    stop: &Value,
    sent_packets: u64,
    sent_frames: u64,
    run_dir: &Path,
    speed: f64,
    stream_s: f64,
    acquire_s: f64,
    wall_s: f64,
) {
    let t = &summary["truth"];
    let row = |name: &str, v: &Value| {
        format!(
            "  {name:<16} position RMSE {:>7.2} cm (max {:>6.2} cm)   heading RMSE {:>6.3} deg (max {:.3} deg)   over {} sensor images",
            v["position_rmse_m"].as_f64().unwrap_or(f64::NAN) * 100.0,
            v["position_max_m"].as_f64().unwrap_or(f64::NAN) * 100.0,
            v["heading_rmse_deg"].as_f64().unwrap_or(f64::NAN),
            v["heading_max_deg"].as_f64().unwrap_or(f64::NAN),
            v["n"]
        )
    };
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "\ntruthcart demo report ({})", run_dir.display());
    let _ = writeln!(o, "geo-tags against the simulator's ground truth:");
    let _ = writeln!(o, "{}", row("online", &t["online"]));
    let _ = writeln!(o, "{}", row("final", &t["final"]));
    let _ = writeln!(o, "{}", row("odometry only", &t["odometry_only"]));
    let _ = writeln!(
        o,
        "  landmarks        RMSE {:.2} cm over {} markers",
        t["landmark_rmse_m"].as_f64().unwrap_or(f64::NAN) * 100.0,
        t["landmarks"]
    );
    let _ = writeln!(
        o,
        "keyframes: {} ({} in the graph), per marker per pass: {}",
        summary["keyframes"], summary["keyframes_in_graph"], summary["keyframes_per_marker"]
    );
    let _ = writeln!(
        o,
        "frames: {} sent, {} recorded, {} received by fusion, {} tagged online, {} tagged final",
        sent_frames,
        stop["camera_frames"],
        summary["frames"],
        summary["frames_tagged_online"],
        summary["frames_tagged_final"]
    );
    let recorded = stop["lidar_packets"].as_u64().unwrap_or(0);
    let _ = writeln!(
        o,
        "LIDAR packets: {} sent, {} recorded ({} lost), {} received by fusion; kernel drops {}, \
         ring drops {}; subscriber drops: {} packets, {} frames",
        sent_packets,
        recorded,
        sent_packets.saturating_sub(recorded),
        summary["datagrams"],
        status["lidar"]["kernel_drops"],
        status["lidar"]["ring_drops"],
        summary["subscriber_dropped_packets"],
        summary["subscriber_dropped_frames"]
    );
    let _ = writeln!(
        o,
        "batch pass: error {:.3} -> {:.3} in {} iterations",
        summary["batch_initial_error"].as_f64().unwrap_or(f64::NAN),
        summary["batch_final_error"].as_f64().unwrap_or(f64::NAN),
        summary["batch_iterations"]
    );
    let _ = writeln!(
        o,
        "time: streamed at {speed}x in {stream_s:.1} s; acquisition + fusion {acquire_s:.1} s \
         (fusion CPU: LIDAR {:.1} s, markers {:.1} s, smoother {:.1} s, database {:.1} s; fusion \
         peak memory {:.0} MiB); demo wall time {wall_s:.1} s",
        summary["lidar_s"].as_f64().unwrap_or(0.0),
        summary["markers_s"].as_f64().unwrap_or(0.0),
        summary["smoother_s"].as_f64().unwrap_or(0.0),
        summary["database_s"].as_f64().unwrap_or(0.0),
        summary["peak_rss_mib"].as_f64().unwrap_or(f64::NAN),
    );
}
