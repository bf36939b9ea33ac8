//! The on-disk layout of a run directory: one drive, everything it produced. The acquisition
//! recorder writes it from the real sensors, the simulator writes it from a synthetic world,
//! and fusion, export, replay and recovery read it, all through [`RunDir`], so a file name
//! lives here once.
//!
//! ```text
//! RUN_DIR/
//!   run.toml            the cart configuration the run was recorded with (config crate TOML);
//!                       recorded runs add `[run]` (version, host, start, camera identity,
//!                       the Velodyne's status-byte report, the calibration's SHA-256)
//!   calibration/        recorded runs: a copy of the LIDAR calibration file used
//!   lidar.pcap          Velodyne data packets as Ethernet/IPv4/UDP frames to the data port,
//!                       nanosecond pcap, record time = host receive time of each packet
//!   camera/             the camera frame store ([`super::frame_store`]): frames.tcf, every
//!                       camera frame as the camera sent it with its host arrival time, and
//!                       frames.idx, its index (rebuilt from frames.tcf if lost)
//!   events.jsonl        recorded runs: start (with the clock offset), stop, gaps, drops,
//!                       recoveries, disk full, clock models; one JSON object per line
//!   .recording          present while a recorder writes the run (a crash leaves it)
//!   fusion.sqlite       the geo-tagged image database fusion writes
//!   fusion.graph        the run's factor graph (truthcart's graph format)
//!   truth_platform.tum  a fused simulated run: the true platform trajectory on the
//!                       database's timeline, for evo
//!   sim.toml            simulated runs only: the `[sim]` settings that reproduce the run
//!   truth/              simulated runs only: ground truth in the environment frame E
//!     world.toml        the world file the run was simulated in
//!     platform.tum      platform pose, `t x y z qx qy qz qw`, t in host seconds, 100 Hz
//!     landmarks.csv     `id,x,y,z,nx,ny,nz`: true marker centres and wall normals
//!     survey.csv        `id,x,y,z`: the markers as surveyed with a tape (seeded error)
//!     camera_frames.csv one row per camera frame and sensor: exposure and arrival time,
//!                       the sensor's true pose
//! ```

use std::path::{Path, PathBuf};

/// `run.toml`.
pub const RUN_TOML: &str = "run.toml";
/// `calibration/`.
pub const CALIBRATION_DIR: &str = "calibration";
/// `lidar.pcap`.
pub const LIDAR_PCAP: &str = "lidar.pcap";
/// `camera/`.
pub const CAMERA_DIR: &str = "camera";
/// `events.jsonl`.
pub const EVENTS_FILE: &str = "events.jsonl";
/// `.recording`: the marker of a run being written.
pub const RECORDING_MARKER: &str = ".recording";
/// `fusion.sqlite`.
pub const DATABASE_FILE: &str = "fusion.sqlite";
/// `fusion.graph`.
pub const GRAPH_FILE: &str = "fusion.graph";
/// `truth_platform.tum`.
pub const TRUTH_PLATFORM_TUM: &str = "truth_platform.tum";
/// `sim.toml`.
pub const SIM_TOML: &str = "sim.toml";
/// `truth/`.
pub const TRUTH_DIR: &str = "truth";

/// The files of a run's `truth/` folder (a simulated run's ground truth). It is a directory of
/// its own so that a comparison can be pointed at any copy of it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TruthDir {
    root: PathBuf,
}

impl TruthDir {
    /// The truth folder at `root`.
    pub fn new(root: impl Into<PathBuf>) -> TruthDir {
        TruthDir { root: root.into() }
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `world.toml`.
    pub fn world_toml(&self) -> PathBuf {
        self.root.join("world.toml")
    }

    /// `platform.tum`.
    pub fn platform_tum(&self) -> PathBuf {
        self.root.join("platform.tum")
    }

    /// `landmarks.csv`.
    pub fn landmarks_csv(&self) -> PathBuf {
        self.root.join("landmarks.csv")
    }

    /// `survey.csv`.
    pub fn survey_csv(&self) -> PathBuf {
        self.root.join("survey.csv")
    }

    /// `camera_frames.csv`.
    pub fn camera_frames_csv(&self) -> PathBuf {
        self.root.join("camera_frames.csv")
    }

    /// `offsets.toml`: how the simulated cart differed from its configuration (only when
    /// it did).
    pub fn offsets_toml(&self) -> PathBuf {
        self.root.join("offsets.toml")
    }
}

/// The paths of a run directory (see the module documentation).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run directory at `root`.
    pub fn new(root: impl Into<PathBuf>) -> RunDir {
        RunDir { root: root.into() }
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `run.toml`, the config snapshot.
    pub fn run_toml(&self) -> PathBuf {
        self.root.join(RUN_TOML)
    }

    /// `calibration/`, the copy of the LIDAR calibration a recorded run used.
    pub fn calibration_dir(&self) -> PathBuf {
        self.root.join(CALIBRATION_DIR)
    }

    /// `lidar.pcap`.
    pub fn lidar_pcap(&self) -> PathBuf {
        self.root.join(LIDAR_PCAP)
    }

    /// `camera/`, the frame store.
    pub fn camera_dir(&self) -> PathBuf {
        self.root.join(CAMERA_DIR)
    }

    /// `events.jsonl`, the recorder's event log.
    pub fn events_jsonl(&self) -> PathBuf {
        self.root.join(EVENTS_FILE)
    }

    /// `.recording`, present while the run is being written.
    pub fn recording_marker(&self) -> PathBuf {
        self.root.join(RECORDING_MARKER)
    }

    /// `fusion.sqlite`, the geo-tagged image database.
    pub fn database(&self) -> PathBuf {
        self.root.join(DATABASE_FILE)
    }

    /// `fusion.graph`, the run's factor graph.
    pub fn graph(&self) -> PathBuf {
        self.root.join(GRAPH_FILE)
    }

    /// `truth_platform.tum`, the true trajectory on the database's timeline.
    pub fn truth_platform_tum(&self) -> PathBuf {
        self.root.join(TRUTH_PLATFORM_TUM)
    }

    /// `sim.toml`, the simulator settings.
    pub fn sim_toml(&self) -> PathBuf {
        self.root.join(SIM_TOML)
    }

    /// `truth/`.
    pub fn truth(&self) -> TruthDir {
        TruthDir::new(self.root.join(TRUTH_DIR))
    }

    /// `truth/` as a path.
    pub fn truth_dir(&self) -> PathBuf {
        self.root.join(TRUTH_DIR)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_of_a_run_is_under_its_root() {
        let run = RunDir::new("/data/runs/r1");
        let files = [
            run.run_toml(),
            run.calibration_dir(),
            run.lidar_pcap(),
            run.camera_dir(),
            run.events_jsonl(),
            run.recording_marker(),
            run.database(),
            run.graph(),
            run.truth_platform_tum(),
            run.sim_toml(),
            run.truth().world_toml(),
            run.truth().platform_tum(),
            run.truth().landmarks_csv(),
            run.truth().survey_csv(),
            run.truth().camera_frames_csv(),
        ];
        for f in &files {
            assert!(f.starts_with("/data/runs/r1"), "{}", f.display());
        }
        let mut names: Vec<_> = files.iter().collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), files.len(), "two files share a name");
        assert_eq!(run.truth().root(), run.truth_dir());
    }
}
