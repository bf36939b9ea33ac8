//! The `/dev/shm` room check: iceoryx2 reserves every sample of a publisher up front, but
//! tmpfs only allocates pages on the first write, so a too-small `/dev/shm` shows as SIGBUS
//! in the middle of a run rather than as an error at creation. Checking the worst case at
//! start turns that into a clear message.

use std::path::Path;

use contract::IpcError;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Bytes available to this user on the file system at `dir`.
pub fn free_bytes(dir: &Path) -> Result<u64, IpcError> {
    let s = nix::sys::statvfs::statvfs(dir).map_err(|source| IpcError::ShmStat {
        path: dir.display().to_string(),
        source,
    })?;
    Ok((s.blocks_available() as u64).saturating_mul(s.fragment_size() as u64))
}

/// Fails with [`IpcError::ShmTooSmall`] unless `dir` has `needed` bytes free; returns the
/// free bytes.
pub fn check_room(dir: &Path, needed: u64) -> Result<u64, IpcError> {
    let free = free_bytes(dir)?;
    if free < needed {
        return Err(IpcError::ShmTooSmall {
            path: dir.display().to_string(),
            free,
            needed,
        });
    }
    Ok(free)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_more_than_is_free_and_names_the_directory() {
        let dir = std::env::temp_dir();
        let free = free_bytes(&dir).unwrap();
        assert!(free > 0);
        assert!(check_room(&dir, 1).is_ok());
        let e = check_room(&dir, u64::MAX).unwrap_err();
        assert!(matches!(
            e,
            IpcError::ShmTooSmall {
                needed: u64::MAX,
                ..
            }
        ));
        assert!(e.to_string().contains(&dir.display().to_string()));
    }
}
