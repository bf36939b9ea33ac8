//! SIGTERM/SIGINT for a subscriber process (`truthcart ipc listen`, fusion): iceoryx2's own
//! handling is disabled on every node ([`contract::schema::node`]), so the process takes the
//! signals itself, the daemon's way: blocked in every thread, taken by one `sigwait` thread
//! that raises a flag the loops look at between waits (each wait has a deadline).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use nix::sys::signal::{SigSet, Signal};

/// Blocks SIGTERM and SIGINT in the calling thread (call it before starting any other
/// thread, so they all inherit the mask) and starts the thread that takes them. The flag
/// turns true at the first one.
pub fn termination_flag() -> std::io::Result<Arc<AtomicBool>> {
    let mut signals = SigSet::empty();
    signals.add(Signal::SIGTERM);
    signals.add(Signal::SIGINT);
    signals.thread_block().map_err(std::io::Error::from)?;
    let flag = Arc::new(AtomicBool::new(false));
    let raised = flag.clone();
    std::thread::Builder::new()
        .name("signals".to_owned())
        .spawn(move || {
            if let Ok(signal) = signals.wait() {
                log::info!("{signal}: stopping");
            }
            raised.store(true, Ordering::Release);
        })?;
    Ok(flag)
}
