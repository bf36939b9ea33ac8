//! The cart measures what it cannot know: a short simulated run whose true camera delay and
//! head mount differ from its configuration (`sim run --truth-offsets`), and `truthcart
//! calibrate time-offset` / `calibrate extrinsics` recover them from the run alone, each with
//! its sigma; a run that never turns says it cannot time the camera instead of printing a
//! number.

use std::path::Path;
use std::process::Command;

use config::markers::RangeMethod;
use truthcart_tests::{run_ok, truthcart_bin};

fn truthcart(args: &[&str]) -> Command {
    let mut cmd = Command::new(truthcart_bin());
    cmd.args(args);
    cmd
}

/// The offsets the simulated cart really has (the cart's config says zero).
/// No `dx_m`, `dy_m`: the run cannot tell the head's translation in the plane (the trajectory
/// takes it, fusion::selfcal), and an unmeasured one leaks into the yaw through the turns
/// (BENCHMARKS.md, "Accuracy: what the cart measures itself").
const OFFSETS: &str = "[camera]\ndelay_s = 0.021\n[head]\n\
    dz_m = 0.01\ndroll_deg = 0.3\ndpitch_deg = -0.4\ndyaw_deg = 0.6\n";

/// The run's own configuration with the survey the simulator wrote, PnP ranges and the
/// survey's tape sigma (what a user of a real survey would configure).
fn cart_config(run: &Path, out: &Path) {
    let mut cfg = config::Config::load(run.join("run.toml")).expect("run.toml");
    cfg.markers.landmarks = Some(run.join("truth/survey.csv"));
    cfg.markers.range_method = RangeMethod::Pnp;
    cfg.noise.landmark_prior_sigma_m = 0.012;
    cfg.noise.bearing_sigma_deg = 0.2;
    cfg.noise.pnp_range_sigma_m = 0.01;
    std::fs::write(out, cfg.to_toml().expect("toml")).expect("write cart.toml");
}

fn json(cmd: &mut Command) -> serde_json::Value {
    let out = run_ok(cmd);
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn simulate(dir: &Path, seconds: &str, offsets: Option<&Path>) {
    let d = dir.to_str().expect("utf-8 path");
    let mut args = vec![
        "sim",
        "run",
        "--seconds",
        seconds,
        "--seed",
        "4",
        "--resolution",
        "808x616",
        "--out",
        d,
    ];
    let o;
    if let Some(p) = offsets {
        o = p.to_str().expect("utf-8 path").to_owned();
        args.extend(["--truth-offsets", &o]);
    }
    run_ok(&mut truthcart(&args));
}

#[test]
fn a_run_recovers_its_camera_delay_and_head_mount_and_a_straight_run_says_it_cannot() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let offsets = tmp.path().join("offsets.toml");
    std::fs::write(&offsets, OFFSETS).expect("offsets");

    // Two turns: the first two corners of the hallway loop.
    let run = tmp.path().join("run");
    simulate(&run, "75", Some(&offsets));
    let cart = tmp.path().join("cart.toml");
    cart_config(&run, &cart);
    let (r, c) = (run.to_str().expect("utf-8"), cart.to_str().expect("utf-8"));

    // The truth: the simulator's own delay (sim.toml) plus the offsets file's, as recorded.
    let sim_toml = std::fs::read_to_string(run.join("sim.toml")).expect("sim.toml");
    let sim = sim::SimRunConfig::from_sim_toml(&sim_toml, "sim.toml").expect("parses");
    let applied = std::fs::read_to_string(run.join("truth/offsets.toml")).expect("offsets.toml");
    let applied =
        sim::truth_offsets::TruthOffsets::from_toml(&applied, "offsets.toml").expect("parses");
    let true_delay = sim.camera.clock.readout_s + applied.camera.delay_s;

    let t = json(&mut truthcart(&[
        "calibrate",
        "time-offset",
        r,
        "--config",
        c,
        "--json",
    ]));
    let delay = t["delay_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("a delay: {t}"));
    let sigma = t["sigma_s"].as_f64().expect("a sigma");
    // The bound is 1 ms; on a run this short (two turns) the LIDAR yaw's own errors
    // in the turns move the estimate by up to 2 ms (BENCHMARKS.md, "Accuracy: what the cart
    // measures itself"), so the test holds it to 3 ms: the biases it guards against (a
    // delay the simulator shared with fusion, a linearly interpolated or unsmoothed LIDAR
    // yaw, a camera clock fitted to the smallest frames) were 6-20 ms.
    assert!(
        (delay - true_delay).abs() < 0.003,
        "delay {delay} vs true {true_delay} (sigma {sigma}): {t}"
    );
    assert!(sigma > 0.0 && sigma < 0.001, "{t}");

    let e = json(&mut truthcart(&[
        "calibrate",
        "extrinsics",
        r,
        "--config",
        c,
        "--json",
    ]));
    let head = &e["head_correction"];
    let get = |k: &str| head[k].as_f64().unwrap_or_else(|| panic!("{k} in {e}"));
    assert!(
        (get("dyaw_deg") - applied.head.dyaw_deg).abs() < 0.1,
        "head yaw: {e}"
    );
    // In the plane the run cannot tell (the trajectory takes it): said, not printed.
    assert!(
        head["dx_m"].is_null() && head["dy_m"].is_null(),
        "head x, y: {e}"
    );
    assert!(e["sigma"]["dyaw_deg"].as_f64().expect("sigma") > 0.0, "{e}");
    // The tilt from the markers' vertical edges, the height from their surveyed heights.
    assert!(
        (get("droll_deg") - applied.head.droll_deg).abs() < 0.1,
        "head roll: {e}"
    );
    assert!(
        (get("dpitch_deg") - applied.head.dpitch_deg).abs() < 0.1,
        "head pitch: {e}"
    );
    assert!(
        (get("dz_m") - applied.head.dz_m).abs() < 0.006,
        "head z: {e}"
    );

    // The first 25 s: standing, the correlation movements, the first straight. No turn.
    let straight = tmp.path().join("straight");
    simulate(&straight, "25", None);
    let cart2 = tmp.path().join("cart2.toml");
    cart_config(&straight, &cart2);
    let t = json(&mut truthcart(&[
        "calibrate",
        "time-offset",
        straight.to_str().expect("utf-8"),
        "--config",
        cart2.to_str().expect("utf-8"),
        "--json",
    ]));
    let why = t["not_constrained"].as_str().unwrap_or_default();
    assert!(t.get("delay_s").is_none() && why.contains("turn"), "{t}");
}
