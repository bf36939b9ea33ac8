//! `truthcart start|stop|status`: the control CLI of a running `truthcart acquire`.

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use contract::control::{client, Request, Status};
use serde_json::Value;

use super::args::RuntimeDirArgs;

/// Options shared by `start`, `stop` and `status`.
#[derive(Debug, Args)]
pub struct ControlArgs {
    /// Print the daemon's reply as JSON (the stable format: see contract::control).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub runtime: RuntimeDirArgs,
}

/// Sends `request` and prints the reply; exit 1 when the daemon says `"ok": false`.
pub fn run(request: Request, args: ControlArgs) -> anyhow::Result<ExitCode> {
    // No configuration here: the socket is --runtime-dir's, $RUNTIME_DIRECTORY's or the
    // default one.
    let socket = args.runtime.socket_path(None);
    // A stop waits for both files to be synced and closed: give it time.
    let reply = client::request(&socket, request, Duration::from_secs(60))?;
    let ok = reply["ok"].as_bool().unwrap_or(false);
    if args.json {
        println!("{reply}");
    } else if !ok {
        eprintln!(
            "error: {}",
            reply["error"].as_str().unwrap_or("the daemon refused")
        );
    } else {
        print_human(request, &reply)?;
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn print_human(request: Request, reply: &Value) -> anyhow::Result<()> {
    match request {
        Request::Start => {
            println!("recording to {}", reply["run_dir"].as_str().unwrap_or("?"));
            if let Some(recovered) = reply["recovered"].as_array() {
                for r in recovered {
                    println!("recovered an unclean run first: {}", r["dir"]);
                }
            }
        }
        Request::Stop => println!(
            "stopped {}: {} LIDAR packets, {} camera frames, {} bytes{}",
            reply["run_dir"].as_str().unwrap_or("?"),
            reply["lidar_packets"],
            reply["camera_frames"],
            reply["bytes"],
            if reply["failed"].as_bool() == Some(true) {
                " (stopped by an error)"
            } else {
                ""
            }
        ),
        Request::Status => {
            let s: Status = serde_json::from_value(reply["status"].clone())?;
            let l = &s.lidar;
            println!("daemon pid {}, up {:.0} s", s.pid, s.uptime_s);
            println!(
                "lidar   {:5} {} : {} packets ({:.0}/s), kernel drops {}, ring drops {}, \
                 foreign {}, malformed {}, ring high water {}/{}",
                l.state,
                l.local_address,
                l.packets,
                l.rate_pps,
                l.kernel_drops,
                l.ring_drops,
                l.foreign_source_drops,
                l.malformed_total,
                l.ring_high_water,
                l.ring_slots
            );
            for (kind, n) in l.malformed.iter().filter(|(_, n)| **n > 0) {
                println!("          malformed {kind}: {n}");
            }
            let c = &s.camera;
            println!(
                "camera  {:5} {} : {} frames ({:.1}/s), gaps {} ({} frames missing), errors {}",
                c.state, c.backend, c.frames, c.rate_fps, c.gaps, c.dropped_frames, c.errors
            );
            if let Some(e) = &c.error {
                println!("          {e}");
            }
            let r = &s.recording;
            println!(
                "record  {} {} : {} packets, {} frames, {} bytes; disk free {}",
                r.state,
                r.run_dir.as_deref().unwrap_or("-"),
                r.lidar_packets,
                r.camera_frames,
                r.bytes,
                r.disk_free_bytes
                    .map_or_else(|| "?".to_owned(), |b| format!("{:.1} GB", b as f64 / 1e9))
            );
            if let Some(e) = &r.error {
                println!("          {e}");
            }
        }
    }
    Ok(())
}
