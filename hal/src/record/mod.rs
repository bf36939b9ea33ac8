//! The on-disk formats of a recorded run: what the acquisition recorder writes on the cart and
//! the simulator writes on a desk, so every tool reads both alike.
//!
//! - [`frame_store`]: the camera frame store (`RUN_DIR/camera/`), an append-only file of
//!   checksummed frame records plus an index that can always be rebuilt from it: written by
//!   [`FrameStoreWriter`], read in place by [`FrameStore`], repaired after a crash by
//!   [`frame_store::recover`], replayed as a camera by [`FrameStoreSource`].
//! - [`run_dir`]: the layout of a run directory, every file a run holds ([`RunDir`]).

pub mod frame_store;
pub mod run_dir;

pub use frame_store::{FrameStore, FrameStoreError, FrameStoreSource, FrameStoreWriter};
pub use run_dir::{RunDir, TruthDir};
