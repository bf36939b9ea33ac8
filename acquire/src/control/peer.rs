//! Who may control the daemon: the peer's credentials and the access rule.
//!
//! The socket file is mode 0660, owned by the daemon's user and group, so the kernel already
//! lets only those connect. The daemon checks again from the connection's credentials
//! (`SO_PEERCRED`, taken by the kernel at connect time: a client cannot forge them), because
//! file modes get loosened by hand (a `chmod 666` while debugging) and a check in code is
//! logged. Allowed: the daemon's own user, root, and members of the daemon's group; that
//! group is how operators get access (`usermod -aG truthcart alice`; systemd's `Group=`).
//!
//! Group membership is the peer's primary gid from `SO_PEERCRED` or one of its supplementary
//! groups, read from `/proc/PID/status` (`Groups:`): SO_PEERCRED carries no supplementary
//! groups. The pid is that of the process still holding the connection, so it cannot have
//! been reused yet.

use std::fs;
use std::io;
use std::os::unix::net::UnixStream;

use nix::sys::socket::{getsockopt, sockopt};

/// The process at the other end of a control connection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    /// Its process id.
    pub pid: i32,
    /// Its effective user id.
    pub uid: u32,
    /// Its effective primary group id.
    pub gid: u32,
    /// Its supplementary groups (empty if they could not be read).
    pub groups: Vec<u32>,
}

impl Peer {
    /// The credentials of the process connected to `stream`.
    pub fn of(stream: &UnixStream) -> io::Result<Peer> {
        let creds = getsockopt(stream, sockopt::PeerCredentials).map_err(io::Error::from)?;
        let groups = match fs::read_to_string(format!("/proc/{}/status", creds.pid())) {
            Ok(status) => supplementary_groups(&status),
            Err(e) => {
                // Still decidable on uid and primary gid: members through a supplementary
                // group are refused, which is the safe side.
                log::warn!(
                    "control: cannot read the groups of pid {}: {e}",
                    creds.pid()
                );
                Vec::new()
            }
        };
        Ok(Peer {
            pid: creds.pid(),
            uid: creds.uid(),
            gid: creds.gid(),
            groups,
        })
    }

    /// True if the peer belongs to group `gid` (primary or supplementary).
    pub fn in_group(&self, gid: u32) -> bool {
        self.gid == gid || self.groups.contains(&gid)
    }
}

/// The groups on the `Groups:` line of a `/proc/PID/status` text (none if it is missing or
/// unreadable: a token that is not a number is skipped).
pub fn supplementary_groups(proc_status: &str) -> Vec<u32> {
    proc_status
        .lines()
        .find_map(|line| line.strip_prefix("Groups:"))
        .map(|list| {
            list.split_whitespace()
                .filter_map(|g| g.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// The daemon's access rule: its own user, root, and its group's members.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Access {
    /// The daemon's effective uid.
    pub daemon_uid: u32,
    /// The daemon's effective gid: the socket file's group.
    pub daemon_gid: u32,
}

impl Access {
    /// The rule for this process.
    pub fn of_this_process() -> Access {
        Access {
            daemon_uid: nix::unistd::geteuid().as_raw(),
            daemon_gid: nix::unistd::getegid().as_raw(),
        }
    }

    /// True if `peer` may control the daemon.
    pub fn allows(&self, peer: &Peer) -> bool {
        peer.uid == self.daemon_uid || peer.uid == 0 || peer.in_group(self.daemon_gid)
    }

    /// The sentence a refused peer gets.
    pub fn refusal(&self, peer: &Peer) -> String {
        format!(
            "permission denied: uid {} (gid {}, groups {:?}) may not control this daemon (only \
             uid {}, root and members of group {} may)",
            peer.uid, peer.gid, peer.groups, self.daemon_uid, self.daemon_gid
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(uid: u32, gid: u32, groups: &[u32]) -> Peer {
        Peer {
            pid: 1,
            uid,
            gid,
            groups: groups.to_vec(),
        }
    }

    #[test]
    fn the_user_root_and_the_group_are_allowed() {
        let access = Access {
            daemon_uid: 998,
            daemon_gid: 997,
        };
        assert!(access.allows(&peer(998, 998, &[])));
        assert!(access.allows(&peer(0, 0, &[])));
        assert!(access.allows(&peer(1000, 997, &[])), "primary group");
        assert!(
            access.allows(&peer(1000, 1000, &[27, 997])),
            "supplementary"
        );
        assert!(!access.allows(&peer(1000, 1000, &[27, 100])));
        assert!(access
            .refusal(&peer(1000, 1000, &[27]))
            .contains("group 997"));
    }

    #[test]
    fn groups_come_from_proc_status() {
        let status =
            "Name:\tbash\nUid:\t1000\t1000\t1000\t1000\nGroups:\t4 24 27 997 \nNSpid:\t1\n";
        assert_eq!(supplementary_groups(status), vec![4, 24, 27, 997]);
        assert_eq!(supplementary_groups("Groups:\t\n"), Vec::<u32>::new());
        assert_eq!(supplementary_groups("Name:\tx\n"), Vec::<u32>::new());
        assert_eq!(supplementary_groups("Groups:\t4 x 5\n"), vec![4, 5]);
    }

    #[test]
    fn peer_credentials_are_the_connecting_process() {
        let (a, _b) = UnixStream::pair().expect("pair");
        let me = Peer::of(&a).expect("SO_PEERCRED");
        assert_eq!(me.uid, nix::unistd::geteuid().as_raw());
        assert_eq!(me.gid, nix::unistd::getegid().as_raw());
        assert_eq!(me.pid, std::process::id() as i32);
        assert!(Access::of_this_process().allows(&me));
    }
}
