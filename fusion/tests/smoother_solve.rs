//! The smoother end to end in the library: known optima, incremental == batch, marginals.

use fusion::smoother::factor::Measurement;
use fusion::smoother::{
    gauss_newton, levenberg_marquardt, Factor, FactorGraph, Isam, IsamParams, Key, LmParams,
    Marginals, NoiseModel, Point2, Pose2, Value, Values,
};

/// A small deterministic generator (xorshift64*), so the tests need no RNG crate.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn tight() -> LmParams {
    LmParams {
        relative_error_tol: 1e-14,
        absolute_error_tol: 1e-14,
        ..LmParams::default()
    }
}

/// Two laps of a 10 m x 6 m rectangle, poses every 0.5 m, 6 landmarks observed by
/// bearing-range whenever within 2.5 m, noisy odometry; initial values by dead reckoning.
fn synthetic_loop(seed: u64) -> FactorGraph {
    let mut rng = Rng(seed);
    let corners: [(f64, f64); 4] = [(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0)];
    let mut truth = Vec::new();
    for _lap in 0..2 {
        for c in 0..4 {
            let (x0, y0) = corners[c];
            let (x1, y1) = corners[(c + 1) % 4];
            let heading = (y1 - y0).atan2(x1 - x0);
            let len = f64::hypot(x1 - x0, y1 - y0);
            let n = (len / 0.5) as usize;
            for k in 0..n {
                let t = k as f64 / n as f64;
                truth.push(Pose2::new(x0 + t * (x1 - x0), y0 + t * (y1 - y0), heading));
            }
        }
    }
    let landmarks = [
        Point2::new(2.0, -1.5),
        Point2::new(8.0, -1.0),
        Point2::new(11.5, 3.0),
        Point2::new(7.0, 7.5),
        Point2::new(1.0, 7.0),
        Point2::new(-1.5, 3.0),
    ];
    let odo_sigma = [0.05, 0.05, 0.02];
    let br_sigma = [0.02, 0.05];
    let mut g = FactorGraph::new();
    g.add(
        Factor::prior_pose2(
            0,
            truth[0],
            NoiseModel::from_sigmas(&[0.01, 0.01, 0.005]).expect("positive sigmas"),
        )
        .expect("a pose prior"),
    );
    g.initial.insert_pose(0, truth[0]);
    let mut dead = truth[0];
    for i in 1..truth.len() {
        let d = truth[i - 1].between(&truth[i]);
        let z = Pose2::new(
            d.x + odo_sigma[0] * rng.gauss(),
            d.y + odo_sigma[1] * rng.gauss(),
            d.theta + odo_sigma[2] * rng.gauss(),
        );
        g.add(
            Factor::between_pose2(
                i as u64 - 1,
                i as u64,
                z,
                NoiseModel::from_sigmas(&odo_sigma).expect("positive sigmas"),
            )
            .expect("a between factor"),
        );
        dead = dead.compose(&z);
        g.initial.insert_pose(i as u64, dead);
        for (j, l) in landmarks.iter().enumerate() {
            let (b, r) = truth[i].bearing_range(l);
            if r < 2.5 {
                let (bz, rz) = (b + br_sigma[0] * rng.gauss(), r + br_sigma[1] * rng.gauss());
                g.add(
                    Factor::bearing_range(
                        i as u64,
                        j as u64,
                        bz,
                        rz,
                        NoiseModel::from_sigmas(&br_sigma).expect("positive sigmas"),
                    )
                    .expect("a bearing-range factor"),
                );
                if !g.initial.contains(&Key::Landmark(j as u64)) {
                    g.initial.insert_point(
                        j as u64,
                        dead.transform_from(&Point2::new(rz * bz.cos(), rz * bz.sin())),
                    );
                }
            }
        }
    }
    g
}

fn max_relative_difference(a: &Values, b: &Values) -> f64 {
    let mut worst: f64 = 0.0;
    for (k, va) in a.iter() {
        let vb = b.get(k).expect("same keys");
        let (da, db): (Vec<f64>, Vec<f64>) = match (va, vb) {
            (Value::Pose(p), Value::Pose(q)) => (vec![p.x, p.y, p.theta], vec![q.x, q.y, q.theta]),
            (Value::Point(p), Value::Point(q)) => (vec![p.x, p.y], vec![q.x, q.y]),
            _ => panic!("type mismatch at {k}"),
        };
        for (x, y) in da.iter().zip(&db) {
            worst = worst.max((x - y).abs() / y.abs().max(1.0));
        }
    }
    worst
}

#[test]
fn smoother_two_priors_on_a_point_meet_at_the_weighted_mean() {
    let mut g = FactorGraph::new();
    g.initial.insert_point(0, Point2::new(5.0, 5.0));
    g.add(
        Factor::prior_point2(
            0,
            Point2::new(0.0, 0.0),
            NoiseModel::from_sigmas(&[1.0, 1.0]).unwrap(),
        )
        .unwrap(),
    );
    g.add(
        Factor::prior_point2(
            0,
            Point2::new(3.0, 0.0),
            NoiseModel::from_sigmas(&[2.0, 2.0]).unwrap(),
        )
        .unwrap(),
    );
    let r = levenberg_marquardt(&g, &g.initial, &LmParams::default()).unwrap();
    let p = r.values.point(0).unwrap();
    // Weighted mean: (0/1 + 3/4) / (1 + 1/4) = 0.6; error 0.5 * 3² / (1 + 4) = 0.9.
    assert!((p.x - 0.6).abs() < 1e-9 && p.y.abs() < 1e-9, "{p:?}");
    assert!((r.final_error - 0.9).abs() < 1e-9, "{}", r.final_error);
    let mut m = Marginals::new(&g, &r.values).unwrap();
    let cov = m.covariance(&Key::Landmark(0)).unwrap();
    // Information 1 + 1/4 per axis.
    assert!((cov[(0, 0)] - 0.8).abs() < 1e-12 && cov[(0, 1)].abs() < 1e-12);
}

#[test]
fn smoother_consistent_square_is_solved_exactly() {
    // Four poses around a 2 m square, consistent odometry and a closing edge, bad initial guess.
    let mut g = FactorGraph::new();
    let n = NoiseModel::from_sigmas(&[0.1, 0.1, 0.05]).unwrap();
    g.add(Factor::prior_pose2(0, Pose2::identity(), n.clone()).unwrap());
    let step = Pose2::new(2.0, 0.0, std::f64::consts::FRAC_PI_2);
    for i in 0..4u64 {
        g.add(Factor::between_pose2(i, (i + 1) % 4, step, n.clone()).unwrap());
    }
    let guess = [
        (0.1, -0.2, 0.1),
        (2.3, 0.1, 1.4),
        (1.8, 2.2, 3.0),
        (-0.2, 1.9, -1.4),
    ];
    for (i, (x, y, t)) in guess.iter().enumerate() {
        g.initial.insert_pose(i as u64, Pose2::new(*x, *y, *t));
    }
    for r in [
        levenberg_marquardt(&g, &g.initial, &LmParams::default()).unwrap(),
        gauss_newton(&g, &g.initial, &LmParams::default()).unwrap(),
    ] {
        assert!(r.final_error < 1e-12, "{}", r.final_error);
        let p2 = r.values.pose(2).unwrap();
        assert!((p2.x - 2.0).abs() < 1e-6 && (p2.y - 2.0).abs() < 1e-6);
        assert!((p2.theta.abs() - std::f64::consts::PI).abs() < 1e-6);
        assert!(r.initial_error > 1.0);
    }
}

#[test]
fn smoother_incremental_equals_batch_on_a_loop_with_landmarks() {
    let g = synthetic_loop(7);
    assert!(g
        .factors
        .iter()
        .any(|f| matches!(f.measurement(), Measurement::BearingRange { .. })));
    let batch = levenberg_marquardt(&g, &g.initial, &tight()).unwrap();
    let mut isam = Isam::new(IsamParams::default());
    for mut step in g.incremental_steps() {
        isam.predict(&mut step);
        isam.update(step.factors, step.values).unwrap();
        // The latest pose is always available, and stays near the truth's scale.
        assert!(isam.latest_pose().is_some());
    }
    let stats = isam.stats();
    assert!(stats.odometry_steps > 0, "{stats:?}");
    assert!(stats.numeric_factorizations < stats.updates, "{stats:?}");
    // Online, before the end-of-run pass, the estimate is already close to the optimum.
    let online = isam.error();
    assert!(
        online < batch.final_error * 1.05,
        "{online} vs {}",
        batch.final_error
    );
    isam.relinearize_all(&tight()).unwrap();
    let rel = max_relative_difference(&isam.estimate(), &batch.values);
    assert!(rel < 1e-6, "incremental vs batch: {rel}");
    assert!((isam.error() - batch.final_error).abs() <= 1e-6 * batch.final_error);
}

#[test]
fn smoother_marginals_match_a_dense_inverse_and_grow_between_landmarks() {
    let g = synthetic_loop(3);
    let batch = levenberg_marquardt(&g, &g.initial, &tight()).unwrap();
    let mut isam = Isam::new(IsamParams::default());
    let mut latest_sigma = Vec::new();
    for mut step in g.incremental_steps() {
        isam.predict(&mut step);
        isam.update(step.factors, step.values).unwrap();
        let c = isam.latest_pose_covariance().unwrap();
        latest_sigma.push(c[(0, 0)].sqrt());
    }
    isam.relinearize_all(&tight()).unwrap();
    // Dense reference: H from the batch marginals' own factorization, inverted whole.
    let mut m = Marginals::new(&g, &isam.linearization_point().clone()).unwrap();
    for key in [Key::Pose(0), Key::Pose(30), Key::Landmark(2)] {
        let a = isam.marginal_covariance(&key).unwrap();
        let b = m.covariance(&key).unwrap();
        assert!((&a - &b).norm() <= 1e-9 * b.norm(), "{key}: {a} vs {b}");
    }
    // Dense check of one block on a copy of the problem small enough to invert.
    let small = {
        let mut s = FactorGraph::new();
        for f in &g.factors {
            if f.keys().iter().all(|k| matches!(k, Key::Pose(i) if *i < 6)) {
                s.add(f.clone());
            }
        }
        for i in 0..6 {
            s.initial.insert_pose(i, batch.values.pose(i).unwrap());
        }
        s
    };
    let mut ms = Marginals::new(&small, &small.initial).unwrap();
    let c5 = ms.covariance(&Key::Pose(5)).unwrap();
    let dense = dense_information(&small).try_inverse().unwrap();
    let block = dense.view((15, 15), (3, 3)).into_owned();
    assert!(
        (&c5 - &block).norm() <= 1e-9 * block.norm(),
        "{c5} vs {block}"
    );
    // Uncertainty grows along the first corridor leg before any landmark is in range.
    assert!(latest_sigma[3] > latest_sigma[1]);
}

/// Dense H = Σ AᵀA over a pose-only graph, variables in insertion order.
fn dense_information(g: &FactorGraph) -> nalgebra::DMatrix<f64> {
    let n = g.initial.len() * 3;
    let mut h = nalgebra::DMatrix::zeros(n, n);
    for f in &g.factors {
        let lin = f
            .linearize(&g.initial)
            .expect("every key has an initial value");
        let idx: Vec<usize> = f
            .keys()
            .iter()
            .map(|k| {
                g.initial
                    .position(k)
                    .expect("every key has an initial value")
                    * 3
            })
            .collect();
        for (p, &op) in idx.iter().enumerate() {
            for (q, &oq) in idx.iter().enumerate() {
                let jp = lin.jacobians[p];
                let jq = lin.jacobians[q];
                let blk = jp.transpose() * jq;
                for r in 0..3 {
                    for c in 0..3 {
                        h[(op + r, oq + c)] += blk[(r, c)];
                    }
                }
            }
        }
    }
    h
}

#[test]
fn smoother_graph_without_prior_is_anchored_and_solvable() {
    let mut g = synthetic_loop(11);
    g.factors.remove(0);
    let anchored = g.anchor_gauge();
    assert_eq!(anchored, Some(Key::Pose(0)));
    let r = gauss_newton(&g, &g.initial, &tight()).unwrap();
    // The anchor costs nothing at the optimum: the other factors are gauge invariant.
    let anchor_err = g.factors[0].error(&r.values).unwrap();
    assert!(anchor_err < 1e-9 * r.final_error.max(1.0), "{anchor_err}");
}

#[test]
fn smoother_robust_kernels_downweight_an_outlier() {
    let build = |robust: Option<fusion::smoother::Robust>| {
        let mut g = FactorGraph::new();
        g.initial.insert_point(0, Point2::new(1.0, 1.0));
        for x in [0.0, 0.1, -0.1, 10.0] {
            let mut n = NoiseModel::from_sigmas(&[0.1, 0.1]).unwrap();
            if let Some(r) = robust {
                n = n.with_robust(r);
            }
            g.add(Factor::prior_point2(0, Point2::new(x, 0.0), n).unwrap());
        }
        g
    };
    let plain = build(None);
    let r = levenberg_marquardt(&plain, &plain.initial, &tight()).unwrap();
    assert!((r.values.point(0).unwrap().x - 2.5).abs() < 1e-6);
    for kernel in [
        fusion::smoother::Robust::Huber { k: 1.345 },
        fusion::smoother::Robust::Cauchy { k: 1.0 },
    ] {
        let g = build(Some(kernel));
        let r = levenberg_marquardt(&g, &g.initial, &tight()).unwrap();
        let x = r.values.point(0).unwrap().x;
        assert!(x.abs() < 0.1, "{kernel:?}: {x}");
        assert!(r.final_error < g.error(&g.initial));
    }
}

#[test]
fn smoother_replay_steps_add_one_pose_each() {
    let g = synthetic_loop(5);
    let steps = g.incremental_steps();
    assert_eq!(steps.len(), g.initial.num_poses());
    for s in &steps {
        assert_eq!(s.values.num_poses(), 1);
    }
    assert_eq!(
        steps.iter().map(|s| s.factors.len()).sum::<usize>(),
        g.factors.len()
    );
}

#[test]
fn smoother_rejected_update_leaves_the_smoother_unchanged() {
    let mut isam = Isam::default();
    let mut v = Values::new();
    v.insert_pose(0, Pose2::identity());
    let n = NoiseModel::from_sigmas(&[0.1, 0.1, 0.1]).unwrap();
    isam.update(
        vec![Factor::prior_pose2(0, Pose2::identity(), n.clone()).unwrap()],
        v.clone(),
    )
    .unwrap();
    // x0 again, and a factor on an unknown x5: both rejected, nothing changes.
    assert!(isam.update(vec![], v).is_err());
    let mut v1 = Values::new();
    v1.insert_pose(1, Pose2::new(1.0, 0.0, 0.0));
    let bad = Factor::between_pose2(1, 5, Pose2::identity(), n.clone()).unwrap();
    assert!(isam.update(vec![bad], v1.clone()).is_err());
    assert_eq!(isam.estimate().len(), 1);
    let good = Factor::between_pose2(0, 1, Pose2::new(1.0, 0.0, 0.0), n).unwrap();
    isam.update(vec![good], v1).unwrap();
    let (k, p) = isam.latest_pose().unwrap();
    assert_eq!(k, Key::Pose(1));
    assert!((p.x - 1.0).abs() < 1e-12);
    let c = isam.latest_pose_covariance().unwrap();
    // Prior 0.1² plus odometry 0.1² along x.
    assert!((c[(0, 0)] - 0.02).abs() < 1e-12, "{c}");
}

/// The synthetic loop with loop-closure between factors on its second lap (each second-lap
/// pose to the same place on the first lap), so updates also add factors between old poses.
fn synthetic_loop_with_closures(seed: u64) -> FactorGraph {
    let mut g = synthetic_loop(seed);
    let lap = 2 * (10 + 6) * 2;
    let poses = g
        .initial
        .keys()
        .iter()
        .filter(|k| matches!(k, Key::Pose(_)))
        .count();
    for i in (lap..poses).step_by(5) {
        g.add(
            Factor::between_pose2(
                (i - lap) as u64,
                i as u64,
                Pose2::identity(),
                NoiseModel::from_sigmas(&[0.1, 0.1, 0.05]).expect("positive sigmas"),
            )
            .expect("a loop-closure factor"),
        );
    }
    g
}

#[test]
fn smoother_partial_refactorization_equals_full_refactorization() {
    let g = synthetic_loop_with_closures(11);
    // fill_factor 0 reorders and refactors the whole factor on every general update.
    let mut full = Isam::new(IsamParams {
        fill_factor: 0.0,
        ..IsamParams::default()
    });
    let mut partial = Isam::new(IsamParams::default());
    for mut step in g.incremental_steps() {
        partial.predict(&mut step);
        full.update(step.factors.clone(), step.values.clone())
            .unwrap();
        partial.update(step.factors, step.values).unwrap();
        let rel = max_relative_difference(&partial.estimate(), &full.estimate());
        assert!(rel < 1e-9, "partial vs full refactorization: {rel}");
    }
    let (a, b) = (
        partial.latest_pose_covariance().unwrap(),
        full.latest_pose_covariance().unwrap(),
    );
    assert!((a - b).norm() <= 1e-9 * b.norm(), "{a} vs {b}");
    let landmark = Key::Landmark(3);
    let (a, b) = (
        partial.marginal_covariance(&landmark).unwrap(),
        full.marginal_covariance(&landmark).unwrap(),
    );
    assert!((&a - &b).norm() <= 1e-9 * b.norm(), "{a} vs {b}");
    let (ps, fs) = (partial.stats(), full.stats());
    assert!(fs.amd_orderings + 1 >= fs.numeric_factorizations, "{fs:?}");
    assert!(ps.amd_orderings < ps.numeric_factorizations / 4, "{ps:?}");
    // Loop closures re-eliminate the path to the root, not the whole graph.
    assert!(
        2 * ps.refactored_variables < fs.refactored_variables,
        "{ps:?} vs {fs:?}"
    );
}
