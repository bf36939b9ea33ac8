//! Stale resources: a node killed with -9 leaves its shared memory in `/dev/shm` and its
//! bookkeeping in `/tmp/iceoryx2`, and its ports stay registered in the services it used
//! (a dead publisher would hold the only publisher place). The daemon removes them at start,
//! before it creates its services, and reports what it did.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use serde::Serialize;

use contract::schema::IpcService;
use contract::IpcError;

/// What the start-up cleanup found and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StaleCleanup {
    /// Dead nodes found.
    pub dead_nodes: u64,
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes whose resources could not be removed (see the log).
    pub failed: u64,
}

/// Removes the resources of every dead node on this machine (any prefix: a dead node is
/// dead for every service it used). Logs each one.
pub fn remove_stale_nodes() -> Result<StaleCleanup, IpcError> {
    contract::schema::quiet_iceoryx2_logs();
    let mut report = StaleCleanup::default();
    Node::<IpcService>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            report.dead_nodes += 1;
            let id = format!("{:?}", view.id());
            let (name, pid) = view.details().as_ref().map_or_else(
                || (String::new(), String::from("?")),
                |d| (d.name().to_string(), format!("{:?}", d.process_id())),
            );
            match view.try_remove_stale_resources() {
                Ok(()) => {
                    report.cleaned += 1;
                    log::warn!("iceoryx2: removed the stale resources of dead node {name:?} of process {pid} ({id})");
                }
                Err(e) => {
                    report.failed += 1;
                    log::error!("iceoryx2: cannot remove the stale resources of dead node {name:?} of process {pid} ({id}): {e:?}");
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::List(Box::new(e)))?;
    Ok(report)
}
