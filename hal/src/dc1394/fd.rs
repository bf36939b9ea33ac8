//! Waiting on a file descriptor with a deadline: the piece of the capture path that talks to
//! the kernel directly rather than through libdc1394 (the host clocks are
//! [`crate::host_clock`]).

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
}
