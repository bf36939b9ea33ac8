//! Argument groups shared by several commands (`#[command(flatten)]`): each flag is declared
//! once, so it has one meaning, one default and one `--help` text wherever it appears.

use std::path::PathBuf;

use clap::Args;

/// `--runtime-dir DIR`: where the acquisition daemon's control socket is. Flattened into
/// `acquire`, `replay` (which create the socket), `start`, `stop`, `status` and `fuse` (which
/// connect to it).
#[derive(Debug, Clone, Default, Args)]
pub struct RuntimeDirArgs {
    /// The acquisition daemon's runtime directory: it holds the control socket,
    /// DIR/control.sock.
    ///
    /// `acquire` and `replay` create the socket there; `start`, `stop`, `status` and live
    /// `fuse` connect to it. Default: $RUNTIME_DIRECTORY (systemd sets it from the unit's
    /// RuntimeDirectory=truthcart); else, for a command given --config, the socket named by
    /// its ipc.control_socket (default /run/truthcart/control.sock); else /run/truthcart.
    #[arg(long, value_name = "DIR")]
    pub runtime_dir: Option<PathBuf>,
}

impl RuntimeDirArgs {
    /// The control socket's path by the contract's one rule
    /// (`contract::control::socket_path`): `--runtime-dir`, else `$RUNTIME_DIRECTORY`, else
    /// `config`'s `ipc.control_socket` (when the command has a configuration), else
    /// `/run/truthcart/control.sock`.
    pub fn socket_path(&self, config: Option<&::config::Config>) -> PathBuf {
        contract::control::socket_path(
            self.runtime_dir.as_deref(),
            config.map(|c| c.ipc.control_socket.as_path()),
        )
    }
}

/// `--pcap FILE [--calibration FILE]`: a Velodyne capture to read and the calibration file
/// that decodes it. Flattened into every command that reads a capture (`lidar info`, `lidar
/// dump`, `odometry`); `super::lidar::Capture::open` applies the calibration rule.
#[derive(Debug, Clone, Args)]
pub struct CaptureArgs {
    /// The capture: a pcap or pcapng file of the Velodyne's UDP packets (a run's lidar.pcap).
    #[arg(long, value_name = "FILE")]
    pub pcap: PathBuf,
    /// The calibration to decode with (vendor db.xml or ROS YAML); default: the one the unit
    /// streams, else the bundled one.
    ///
    /// A file given here always wins. Without it, the capture is decoded by truthcart's one
    /// calibration rule (the same for every command that reads a capture): the calibration
    /// block the unit streams in its status bytes, when the capture holds a whole cycle of it
    /// (an HDL-64E S2.1 sends its factory calibration every 4160 packets, 1.2 s; older units
    /// and the HDL-32E never do), else the model's bundled default (HDL-64E S2: one real S2.1
    /// unit's, 64e_s2.1-sztaki.yaml, which is not your unit; HDL-32E: its fixed angles).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
}
