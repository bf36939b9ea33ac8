//! The host timeline: every stamp truthcart publishes is CLOCK_MONOTONIC nanoseconds.
//!
//! Why MONOTONIC and not the wall clock: CLOCK_REALTIME is stepped whenever NTP/chrony (or an
//! operator) sets the time, and a cart often boots without a network and syncs mid-run; a step
//! would tear every LIDAR stamp away from the camera's, which libdc1394 and iceoryx2 time on
//! the monotonic clock. CLOCK_MONOTONIC never jumps; NTP frequency corrections slew both clocks
//! alike, so `REALTIME - MONOTONIC` stays constant between steps. The kernel, however, stamps
//! received datagrams (`SO_TIMESTAMPNS`) only on CLOCK_REALTIME, so receive stamps are mapped
//! onto the host timeline with a sampled [`ClockOffset`]; both the raw kernel stamp and the
//! host stamp are kept, and the offset is recorded, so nothing is lost in the mapping.

use serde::{Deserialize, Serialize};

/// A difference of `REALTIME - MONOTONIC` larger than this between two samples is a step of
/// the wall clock (NTP step, `date -s`, leap second), not sampling noise (well under 10 us).
pub const REALTIME_STEP_THRESHOLD_NS: i64 = 1_000_000;

/// Samples taken per [`ClockOffset::sample`]; the tightest bracket wins, so one preemption
/// between the reads does not spoil the offset.
const SAMPLES: usize = 5;

fn now_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write into; CLOCK_MONOTONIC and CLOCK_REALTIME
    // always exist on Linux, so the call cannot fail with these ids.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    debug_assert_eq!(rc, 0);
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

/// Now on the host timeline (CLOCK_MONOTONIC), nanoseconds.
pub fn monotonic_ns() -> u64 {
    now_ns(libc::CLOCK_MONOTONIC)
}

/// Now on the wall clock (CLOCK_REALTIME), nanoseconds since the Unix epoch.
pub fn realtime_ns() -> u64 {
    now_ns(libc::CLOCK_REALTIME)
}

/// Converts a wall-clock instant (`CLOCK_REALTIME` ns, as libdc1394's `local_time` and
/// `frame->timestamp` are, in microseconds) to CLOCK_MONOTONIC, using a pair of clock
/// readings taken together "now". Only the short difference `real_now - real_then` is used,
/// so a wall-clock step between unrelated frames does not leak into the timeline; a
/// `real_then` in the future (a step backwards) counts as "now".
pub const fn realtime_to_monotonic(real_then_ns: u64, real_now_ns: u64, mono_now_ns: u64) -> u64 {
    mono_now_ns.saturating_sub(real_now_ns.saturating_sub(real_then_ns))
}

/// One measurement of `CLOCK_REALTIME - CLOCK_MONOTONIC`, which maps kernel receive stamps
/// (wall clock) onto the host timeline (monotonic).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockOffset {
    /// CLOCK_REALTIME minus CLOCK_MONOTONIC, nanoseconds.
    pub realtime_minus_monotonic_ns: i64,
    /// CLOCK_MONOTONIC at the sample (midpoint of the bracketing reads), nanoseconds.
    pub monotonic_ns: u64,
    /// CLOCK_REALTIME at the sample, nanoseconds since the Unix epoch.
    pub realtime_ns: u64,
    /// Time between the two monotonic reads around the realtime read: the sample's
    /// uncertainty, nanoseconds.
    pub uncertainty_ns: u64,
}

impl ClockOffset {
    /// Measures the offset now: a realtime read bracketed by two monotonic reads, the
    /// tightest of a few tries.
    pub fn sample() -> ClockOffset {
        let mut best = ClockOffset::sample_once();
        for _ in 1..SAMPLES {
            let candidate = ClockOffset::sample_once();
            if candidate.uncertainty_ns < best.uncertainty_ns {
                best = candidate;
            }
        }
        best
    }

    fn sample_once() -> ClockOffset {
        let before = monotonic_ns();
        let realtime = realtime_ns();
        let after = monotonic_ns();
        let monotonic = before + (after - before) / 2;
        ClockOffset {
            realtime_minus_monotonic_ns: realtime as i64 - monotonic as i64,
            monotonic_ns: monotonic,
            realtime_ns: realtime,
            uncertainty_ns: after - before,
        }
    }

    /// A wall-clock stamp (e.g. a kernel receive stamp) on the host timeline, nanoseconds.
    #[inline]
    pub fn host_ns(&self, realtime_ns: u64) -> u64 {
        (realtime_ns as i64).saturating_sub(self.realtime_minus_monotonic_ns) as u64
    }

    /// True if `later` shows a step of the wall clock since `self`.
    pub fn stepped(&self, later: &ClockOffset) -> bool {
        (later.realtime_minus_monotonic_ns - self.realtime_minus_monotonic_ns).abs()
            > REALTIME_STEP_THRESHOLD_NS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn realtime_instants_map_onto_the_monotonic_clock() {
        assert_eq!(realtime_to_monotonic(1_000, 1_500, 10_000), 9_500);
        // A wall clock stepped backwards: the instant counts as now.
        assert_eq!(realtime_to_monotonic(2_000, 1_500, 10_000), 10_000);
        let (m1, r, m2) = (monotonic_ns(), realtime_ns(), monotonic_ns());
        assert!(m1 <= m2 && r > 1_600_000_000_000_000_000);
    }

    #[test]
    fn offset_maps_realtime_now_onto_monotonic_now() {
        let offset = ClockOffset::sample();
        assert!(offset.uncertainty_ns < 1_000_000, "{offset:?}");
        let host = offset.host_ns(realtime_ns());
        let now = monotonic_ns();
        assert!(
            host.abs_diff(now) < 1_000_000,
            "host {host} monotonic {now}"
        );
        assert!(!offset.stepped(&ClockOffset::sample()));
    }
}
