//! Waiting on a file descriptor with a deadline, and the host clocks: the two pieces of the
//! capture path that talk to the kernel directly rather than through libdc1394.

use std::io;
use std::os::raw::c_int;
use std::time::{Duration, Instant};

/// Waits until `fd` is readable or `timeout` has passed: `Ok(true)` if readable, `Ok(false)`
/// on timeout. Retries on EINTR with the remaining time, so a signal neither shortens nor
/// extends the wait. An fd that reports an error or hang-up without data is an error: the
/// device went away.
pub fn wait_readable(fd: c_int, timeout: Duration) -> io::Result<bool> {
    let deadline = Instant::now() + timeout;
    loop {
        let remaining = deadline.saturating_duration_since(Instant::now());
        // Round up to whole milliseconds so that a sub-millisecond remainder still sleeps.
        let ms = remaining.as_micros().div_ceil(1000).min(c_int::MAX as u128) as c_int;
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `pfd` is a valid, initialised array of one pollfd that outlives the call;
        // poll only writes its `revents`.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n < 0 {
            let err = io::Error::last_os_error();
            if err.kind() == io::ErrorKind::Interrupted {
                continue;
            }
            return Err(err);
        }
        if n == 0 {
            if Instant::now() >= deadline {
                return Ok(false);
            }
            continue;
        }
        if pfd.revents & libc::POLLIN != 0 {
            return Ok(true);
        }
        if pfd.revents & libc::POLLNVAL != 0 {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "capture fd is not open (POLLNVAL)",
            ));
        }
        return Err(io::Error::new(
            io::ErrorKind::BrokenPipe,
            format!(
                "capture device reported an error or hang-up (revents {:#x})",
                pfd.revents
            ),
        ));
    }
}

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write into; CLOCK_MONOTONIC and CLOCK_REALTIME
    // always exist on Linux, so the call cannot fail with these ids.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    debug_assert_eq!(rc, 0);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_MONOTONIC, ns: the host timeline every truthcart sensor is stamped on.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CLOCK_REALTIME, ns.
pub fn realtime_ns() -> u64 {
    clock_ns(libc::CLOCK_REALTIME)
}

/// Converts a wall-clock instant (`CLOCK_REALTIME` ns, as libdc1394's `local_time` and
/// `frame->timestamp` are, in microseconds) to CLOCK_MONOTONIC, using a pair of clock
/// readings taken together "now". Only the short difference `real_now - real_then` is used,
/// so a wall-clock step between unrelated frames does not leak into the timeline; a
/// `real_then` in the future (a step backwards) counts as "now".
pub const fn realtime_to_monotonic(real_then_ns: u64, real_now_ns: u64, mono_now_ns: u64) -> u64 {
    mono_now_ns.saturating_sub(real_now_ns.saturating_sub(real_then_ns))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;

    fn pipe() -> (std::fs::File, std::fs::File) {
        let mut fds = [0 as c_int; 2];
        // SAFETY: `fds` has room for the two descriptors pipe writes.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        use std::os::fd::FromRawFd;
        // SAFETY: both descriptors were just created by pipe and are owned by nobody else.
        unsafe {
            (
                std::fs::File::from_raw_fd(fds[0]),
                std::fs::File::from_raw_fd(fds[1]),
            )
        }
    }

    #[test]
    fn waits_time_out_succeed_and_fail_as_the_fd_says() {
        use std::io::Write;
        let (r, mut w) = pipe();
        let t = Instant::now();
        assert!(!wait_readable(r.as_raw_fd(), Duration::from_millis(30)).unwrap());
        assert!(t.elapsed() >= Duration::from_millis(30));
        w.write_all(b"x").unwrap();
        assert!(wait_readable(r.as_raw_fd(), Duration::from_secs(5)).unwrap());
        // Hang-up with unread data still reads as readable; after draining, hang-up is an error.
        drop(w);
        assert!(wait_readable(r.as_raw_fd(), Duration::from_secs(5)).unwrap());
        let mut buf = [0u8; 1];
        use std::io::Read;
        (&r).read_exact(&mut buf).unwrap();
        let e = wait_readable(r.as_raw_fd(), Duration::from_secs(5));
        // Linux reports POLLHUP alone on a drained pipe whose writer closed.
        assert!(e.is_err(), "{e:?}");
    }

    #[test]
    fn realtime_instants_map_onto_the_monotonic_clock() {
        assert_eq!(realtime_to_monotonic(1_000, 1_500, 10_000), 9_500);
        // A wall clock stepped backwards: the instant counts as now.
        assert_eq!(realtime_to_monotonic(2_000, 1_500, 10_000), 10_000);
        let (m1, r, m2) = (monotonic_ns(), realtime_ns(), monotonic_ns());
        assert!(m1 <= m2 && r > 1_600_000_000_000_000_000);
    }
}
