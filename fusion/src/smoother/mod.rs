//! The smoother: a planar factor graph of LIDAR-scan poses and marker landmarks, solved in
//! batch (Levenberg-Marquardt, end of run) and incrementally (iSAM-style, on the cart).
//!
//! - [`se2`]: Pose2/Point2 and their Jacobians;
//! - [`noise`], [`factor`]: noise models, keys, values, factors;
//! - [`graph`]: the graph as data and its error;
//! - [`linear`]: the sparse normal equations and their Cholesky factor (faer);
//! - [`partial_cholesky`]: the incremental smoother's factor, refactored only where it changes;
//! - [`batch`], [`isam`], [`marginals`]: optimizers and covariances;
//! - [`io`]: graph files (g2o, GTSAM's dataset format, truthcart's own).

pub mod batch;
pub mod factor;
pub mod graph;
pub mod io;
pub mod isam;
pub mod linear;
pub mod marginals;
pub mod noise;
pub mod partial_cholesky;
pub mod se2;

pub use batch::{gauss_newton, levenberg_marquardt, LmParams, SolveError, SolveReport};
pub use factor::{Factor, Key, Measurement, Value, Values};
pub use graph::FactorGraph;
pub use isam::{Isam, IsamParams, IsamStats};
pub use marginals::Marginals;
pub use noise::{NoiseModel, Robust};
pub use se2::{Point2, Pose2};
