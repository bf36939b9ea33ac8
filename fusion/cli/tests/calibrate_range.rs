//! `truthcart calibrate range`: the eight model fits through the library, and the command end
//! to end on the simulator's marker-range images.

use std::path::Path;
use std::process::{Command, Output};

use fusion::calibrate::{fit, Calibration, FitError, Model, RangeSample};

fn truthcart() -> Command {
    Command::new(env!("CARGO_BIN_EXE_truthcart"))
}

fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run truthcart");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The models written out again, independently of `Model::eval`, so that the residuals the
/// tests recompute do not share the code under test.
fn formula(model: &str, c: &[f64], x: f64) -> f64 {
    match model {
        "poly1" => c[0] * x + c[1],
        "poly2" => c[0] * x * x + c[1] * x + c[2],
        "poly3" => c[0] * x * x * x + c[1] * x * x + c[2] * x + c[3],
        "exp1" => c[0] * (c[1] * x).exp(),
        "exp2" => c[0] * (c[1] * x).exp() + c[2] * (c[3] * x).exp(),
        "power1" => c[0] * x.powf(c[1]),
        "power2" => c[0] * x.powf(c[1]) + c[2],
        "rat12" => (c[0] * x + c[1]) / (x * x + c[2] * x + c[3]),
        other => panic!("unknown model {other}"),
    }
}

/// Areas like the 82 mm marker's at 0.5..4 m in a 1616x1232 image: 250 to 17000 px^2,
/// spaced evenly in log area.
fn areas(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 250.0 * (17000.0f64 / 250.0).powf(i as f64 / (n - 1) as f64))
        .collect()
}

/// Coefficients (MATLAB's order) of each model that give distances of the right kind over
/// [`areas`]; rat12's are the thesis's 82 mm fit.
fn truth() -> Vec<(Model, Vec<f64>)> {
    vec![
        (Model::Poly1, vec![-1.5e-4, 2.5]),
        (Model::Poly2, vec![2.0e-8, -5.0e-4, 3.0]),
        (Model::Poly3, vec![-4.0e-12, 1.2e-7, -1.0e-3, 3.5]),
        (Model::Exp1, vec![3.7, -4.0e-4]),
        (Model::Exp2, vec![4.0, -2.0e-3, 1.5, -8.0e-5]),
        (Model::Power1, vec![64.0, -0.5]),
        (Model::Power2, vec![67.0, -0.51, 0.03]),
        (Model::Rat12, vec![6285.94, 4142886.5, 7181.78, 784966.9]),
    ]
}

fn samples_of(
    model: &str,
    c: &[f64],
    areas: &[f64],
    noise_m: impl Fn(usize) -> f64,
) -> Vec<RangeSample> {
    areas
        .iter()
        .enumerate()
        .map(|(i, &a)| RangeSample {
            distance_m: formula(model, c, a) + noise_m(i),
            area_px: a,
        })
        .collect()
}

/// SSE recomputed from the reported coefficients.
fn independent_sse(model: &str, c: &[f64], samples: &[RangeSample]) -> f64 {
    samples
        .iter()
        .map(|s| (formula(model, c, s.area_px) - s.distance_m).powi(2))
        .sum()
}

#[test]
fn every_model_recovers_its_own_noise_free_coefficients() {
    let x = areas(15);
    for (model, want) in truth() {
        let samples = samples_of(model.name(), &want, &x, |_| 0.0);
        let got = fit(model, &samples).unwrap_or_else(|e| panic!("{model}: {e}"));
        assert_eq!(got.model, model);
        for (i, (g, w)) in got.coefficients.iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-5 * w.abs(),
                "{model} {}: fitted {g}, true {w} (all: {:?})",
                model.coefficient_names()[i],
                got.coefficients
            );
        }
        assert!(got.sse <= 1e-16, "{model}: SSE {} on exact data", got.sse);
    }
}

/// Deterministic zero-mean "noise" of about 1 cm.
fn wiggle(i: usize) -> f64 {
    0.01 * ((i as f64 * 2.399).sin() + 0.5 * (i as f64 * 0.731).cos())
}

#[test]
fn rmse_is_matlabs_and_the_fit_beats_the_generating_coefficients() {
    let x = areas(12);
    for (model, want) in truth() {
        let samples = samples_of(model.name(), &want, &x, wiggle);
        let got = fit(model, &samples).unwrap_or_else(|e| panic!("{model}: {e}"));
        let sse = independent_sse(model.name(), &got.coefficients, &samples);
        assert!(
            (sse - got.sse).abs() <= 1e-9 * sse,
            "{model}: reported SSE {} but the coefficients give {sse}",
            got.sse
        );
        let k = model.coefficient_count();
        let rmse = got.rmse.unwrap();
        assert!(
            (rmse - (sse / (12 - k) as f64).sqrt()).abs() <= 1e-12,
            "{model}: RMSE {rmse} is not sqrt(SSE / (n - k)) with n = 12, k = {k}"
        );
        // A least-squares fit is at least as good as the curve the data came from.
        let sse_truth = independent_sse(model.name(), &want, &samples);
        assert!(
            got.sse <= sse_truth * (1.0 + 1e-9),
            "{model}: fitted SSE {} above the generating curve's {sse_truth}",
            got.sse
        );
    }
}

#[test]
fn too_few_points_names_the_model_and_n_equal_k_has_no_rmse() {
    let samples = samples_of("power1", &[64.0, -0.5], &areas(3), |_| 0.0);
    for model in [Model::Poly3, Model::Exp2, Model::Rat12] {
        let err = fit(model, &samples).unwrap_err();
        assert_eq!(
            err,
            FitError::TooFewPoints {
                model,
                needed: 4,
                got: 3
            }
        );
        assert!(err.to_string().starts_with(model.name()), "{err}");
    }
    let calibration = Calibration::fit_all(&samples);
    let not_fitted: Vec<Model> = calibration
        .not_fitted
        .iter()
        .filter_map(FitError::model)
        .collect();
    assert_eq!(not_fitted, vec![Model::Poly3, Model::Exp2, Model::Rat12]);
    let poly2 = calibration.get(Model::Poly2).unwrap();
    assert_eq!(poly2.rmse, None, "n = k = 3 leaves no degrees of freedom");
    // Ranked only among models with an RMSE: power1 is the generating model.
    assert_eq!(calibration.best().map(|f| f.model), Some(Model::Power1));
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).expect("write the input CSV");
}

#[test]
fn the_command_names_a_malformed_line_and_the_models_it_cannot_fit() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.csv");
    write(&bad, "distance_m,area_px\n0.5,17000\n1.0,4200;\n");
    let out = truthcart()
        .args(["calibrate", "range", "--input"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv:3:"), "{err}");
    assert!(err.contains("area_px \"4200;\""), "{err}");

    let few = dir.path().join("few.csv");
    write(&few, "distance_m,area_px\n0.5,17000\n1.0,4200\n2.0,1050\n");
    let out = run_ok(
        truthcart()
            .args(["calibrate", "range", "--input"])
            .arg(&few),
    );
    let table = String::from_utf8_lossy(&out.stdout);
    for model in ["poly3", "exp2", "rat12"] {
        assert!(
            table.contains(&format!(
                "{model} has 4 coefficients and cannot be fitted to 3 points"
            )),
            "{table}"
        );
    }
    assert!(table.contains("none (n=3 <= k=3)"), "{table}");

    let two = dir.path().join("two.csv");
    write(&two, "distance_m,area_px\n0.5,17000\n1.0,4200\n");
    let out = truthcart()
        .args(["calibrate", "range", "--input"])
        .arg(&two)
        .output()
        .unwrap();
    assert!(!out.status.success(), "no model has an RMSE with 2 pairs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no model could be ranked with 2 pairs"),
        "{err}"
    );
}

fn sim_marker_range(out: &Path, distances: &str) {
    run_ok(
        truthcart()
            .args([
                "sim",
                "marker-range",
                "--sizes",
                "0.082",
                "--distances",
                distances,
            ])
            .arg("--out")
            .arg(out),
    );
}

fn held_out(path: &Path) -> Vec<(f64, f64)> {
    std::fs::read_to_string(path)
        .expect("read the held-out CSV")
        .lines()
        .skip(1)
        .map(|l| {
            let (d, a) = l.split_once(',').expect("a `distance,area` line");
            (d.parse().expect("a distance"), a.parse().expect("an area"))
        })
        .collect()
}

/// The model the JSON calls best, its coefficients and its RMSE.
fn best_of(json: &serde_json::Value) -> (String, Vec<f64>) {
    let best = json["best"]
        .as_str()
        .expect("\"best\" is a model name")
        .to_string();
    let entry = json["models"]
        .as_array()
        .expect("\"models\" is an array")
        .iter()
        .find(|m| m["name"] == best.as_str())
        .expect("the best model is among \"models\"");
    let c = entry["coefficients"]
        .as_array()
        .expect("\"coefficients\" is an array")
        .iter()
        .map(|v| v.as_f64().expect("a coefficient is a number"))
        .collect();
    (best, c)
}

/// Held-out distances within this of the truth, metres: the 82 mm marker's thesis fit had
/// sigma 3.1 cm on real images; the simulator's are cleaner.
const HELD_OUT_BOUND_M: f64 = 0.05;

#[test]
fn simulated_marker_images_calibrate_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let (train, verify) = (dir.path().join("train"), dir.path().join("verify"));
    sim_marker_range(
        &train,
        "0.5,0.6,0.75,0.9,1.0,1.25,1.5,1.75,2.0,2.5,3.0,3.5,4.0",
    );
    sim_marker_range(&verify, "0.55,0.8,1.1,1.6,2.2,2.8,3.3");
    let (train, verify) = (train.join("82mm"), verify.join("82mm"));

    let out = run_ok(
        truthcart()
            .args(["calibrate", "range", "--json", "--input"])
            .arg(train.join("range.csv")),
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Every detected sample is fitted. Since the walls carry paint texture and marks (issue
    // 14), the detector misses the 82 mm marker at one of the 13 distances (3.5 m on this
    // scene), and the simulator says so; at least 12 must be detected.
    let detected = held_out(&train.join("range.csv")).len();
    assert!(
        detected >= 12,
        "the marker is detected at only {detected} of 13 distances"
    );
    assert_eq!(json["n"], detected as u64);
    let names: Vec<&str> = json["models"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["poly1", "poly2", "poly3", "exp1", "exp2", "power1", "power2", "rat12"]
    );
    for m in json["models"].as_array().unwrap() {
        let k = m["coefficients"].as_array().unwrap().len();
        let (sse, rmse) = (m["sse"].as_f64().unwrap(), m["rmse"].as_f64().unwrap());
        assert!((rmse - (sse / (detected - k) as f64).sqrt()).abs() <= 1e-12 * (1.0 + rmse));
    }
    let (best, c) = best_of(&json);
    let pairs = held_out(&verify.join("range.csv"));
    assert_eq!(
        pairs.len(),
        7,
        "the marker is detected at every held-out distance"
    );
    for &(d, a) in &pairs {
        let predicted = formula(&best, &c, a);
        assert!(
            (predicted - d).abs() <= HELD_OUT_BOUND_M,
            "{best} predicts {predicted} m at {d} m (area {a} px^2)"
        );
    }

    // Measuring the images itself gives the same pairs, so the same fit.
    let out = run_ok(
        truthcart()
            .args(["calibrate", "range", "--json", "--images"])
            .arg(&train),
    );
    let from_images: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(from_images["n"], detected as u64);
    let (best_images, c_images) = best_of(&from_images);
    assert_eq!(best_images, best);
    for (a, b) in c_images.iter().zip(&c) {
        assert!((a - b).abs() <= 1e-3 * b.abs(), "{c_images:?} vs {c:?}");
    }

    // An image without a marker is reported and skipped; --verify reports the held-out
    // Gaussian of the best model.
    let blank = opencv::core::Mat::new_rows_cols_with_default(
        120,
        160,
        opencv::core::CV_8UC3,
        opencv::core::Scalar::all(255.0),
    )
    .unwrap();
    let blank_path = train.join("blank.png");
    assert!(opencv::imgcodecs::imwrite(
        blank_path.to_str().unwrap(),
        &blank,
        &opencv::core::Vector::new()
    )
    .unwrap());
    let list = train.join("images.csv");
    let listed = std::fs::read_to_string(&list).unwrap();
    write(&list, &format!("{listed}blank.png,5.0\n"));
    let out = run_ok(
        truthcart()
            .args(["calibrate", "range", "--json", "--images"])
            .arg(&train)
            .arg("--verify")
            .arg(verify.join("range.csv")),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("blank.png (5 m): no marker detected"), "{err}");
    let measured = format!("marker measured in {detected} of 14 images");
    assert!(err.contains(&measured), "{err}");
    let verified: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(verified["n"], detected as u64);
    assert_eq!(verified["verify"]["model"], best.as_str());
    assert_eq!(verified["verify"]["n"], 7);
    let residuals: Vec<f64> = verified["verify"]["residuals_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let mu = residuals.iter().sum::<f64>() / 7.0;
    let sigma = (residuals.iter().map(|r| (r - mu).powi(2)).sum::<f64>() / 6.0).sqrt();
    assert!((verified["verify"]["mu_m"].as_f64().unwrap() - mu).abs() <= 1e-12);
    assert!((verified["verify"]["sigma_m"].as_f64().unwrap() - sigma).abs() <= 1e-12);
    assert!(sigma > 0.0 && sigma <= HELD_OUT_BOUND_M, "sigma {sigma}");

    // The configuration accepts the printed section, with the verified noise model.
    let out = run_ok(
        truthcart()
            .args(["calibrate", "range", "--write-config", "--input"])
            .arg(train.join("range.csv"))
            .arg("--verify")
            .arg(verify.join("range.csv")),
    );
    let toml = String::from_utf8(out.stdout).unwrap();
    let cart = config::Config::from_toml_str(&toml, "calibrate output")
        .unwrap_or_else(|e| panic!("{e}\n{toml}"));
    let model = &cart.markers.range_model;
    assert_eq!(cart.markers.range_method, config::RangeMethod::AreaRat12);
    let rat12 = json["models"][7]["coefficients"].as_array().unwrap();
    // The TOML and the JSON print the same f64 by different shortest-round-trip rules: equal
    // to the last few ulps.
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-14 * a.abs().max(b.abs());
    assert!(
        same(model.p1, rat12[0].as_f64().unwrap()),
        "p1 {} vs {}",
        model.p1,
        rat12[0]
    );
    assert!(
        same(model.q2, rat12[3].as_f64().unwrap()),
        "q2 {} vs {}",
        model.q2,
        rat12[3]
    );
    assert_ne!(model.sigma_m, config::RangeModel::MARKER_82MM.sigma_m);
    for &(d, a) in &pairs {
        let r = model.range_m(a) - d;
        assert!(
            (r - model.mu_m).abs() <= 4.0 * model.sigma_m,
            "held-out residual {r} m outside mu {} +- 4 sigma {}",
            model.mu_m,
            model.sigma_m
        );
    }
}
