//! The IEEE-1394 cycle-time register format, and how a frame's embedded cycle-time stamp
//! becomes a host time.
//!
//! The bus clock runs at 24.576 MHz and is kept as a 32-bit register: seconds in bits 31..25
//! (0..127), the 8 kHz cycle count in bits 24..12 (0..7999, 125 us each) and the offset within
//! the cycle in bits 11..0 (0..3071, 1/3072 of a cycle, ~40.7 ns). It wraps every 128 s, so a
//! stamp alone says nothing about *when*; paired with a simultaneous reading of the bus clock
//! and the host clock ([`HostClockSample`], from `dc1394_read_cycle_timer`) it does, as long as
//! the frame is less than 128 s old:
//!
//! ```text
//! t_frame_host = t_host_now - ((bus_now - frame_stamp) mod 128 s)
//! ```
//!
//! Everything here works in whole *ticks* (1/3072 of a cycle) so that subtraction modulo
//! 128 s is exact; nanoseconds are derived at the end (1 tick = 15625/384 ns).

use std::fmt;

/// Offset ticks per 125 us bus cycle.
pub const TICKS_PER_CYCLE: u64 = 3072;
/// Bus cycles per second.
pub const CYCLES_PER_SECOND: u64 = 8000;
/// The register's seconds field counts 0..127.
pub const SECONDS_PER_PERIOD: u64 = 128;
/// Ticks in one full period of the register (128 s).
pub const TICKS_PER_PERIOD: u64 = SECONDS_PER_PERIOD * CYCLES_PER_SECOND * TICKS_PER_CYCLE;
/// Length of one period of the register, ns: stamps are ambiguous beyond this.
pub const PERIOD_NS: u64 = SECONDS_PER_PERIOD * 1_000_000_000;

/// One reading of the 32-bit IEEE-1394 cycle-time register (or a frame's copy of it).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct CycleTime(u32);

impl CycleTime {
    /// Wraps a raw register value as read (no check: see [`CycleTime::is_valid`]).
    pub const fn from_raw(raw: u32) -> CycleTime {
        CycleTime(raw)
    }

    /// Wraps a raw register value if its fields are in range (cycle count < 8000, offset <
    /// 3072): a frame whose first quadlet is pixel data rather than a stamp usually fails this.
    pub const fn new_checked(raw: u32) -> Option<CycleTime> {
        let t = CycleTime(raw);
        if t.is_valid() {
            Some(t)
        } else {
            None
        }
    }

    /// Builds a register value from its fields; `None` if one is out of range.
    pub const fn from_parts(seconds: u32, cycles: u32, offset_ticks: u32) -> Option<CycleTime> {
        if seconds >= SECONDS_PER_PERIOD as u32
            || cycles >= CYCLES_PER_SECOND as u32
            || offset_ticks >= TICKS_PER_CYCLE as u32
        {
            return None;
        }
        Some(CycleTime((seconds << 25) | (cycles << 12) | offset_ticks))
    }

    /// The register value for a time `ns` after a whole multiple of 128 s (taken modulo 128 s,
    /// rounded down to a tick). The simulator stamps frames with this.
    pub const fn from_ns(ns: u64) -> CycleTime {
        let ns = ns % PERIOD_NS;
        // ticks = ns * 384 / 15625 exactly, without overflow (ns < 1.28e11).
        let ticks = ns * 384 / 15_625;
        CycleTime::from_ticks(ticks)
    }

    const fn from_ticks(ticks: u64) -> CycleTime {
        let ticks = ticks % TICKS_PER_PERIOD;
        let offset = ticks % TICKS_PER_CYCLE;
        let cycles_total = ticks / TICKS_PER_CYCLE;
        let cycles = cycles_total % CYCLES_PER_SECOND;
        let seconds = cycles_total / CYCLES_PER_SECOND;
        CycleTime(((seconds as u32) << 25) | ((cycles as u32) << 12) | offset as u32)
    }

    /// The raw register value.
    pub const fn raw(self) -> u32 {
        self.0
    }

    /// Seconds field, 0..127.
    pub const fn seconds(self) -> u32 {
        self.0 >> 25
    }

    /// Cycle count field, 0..7999 when valid (125 us each).
    pub const fn cycles(self) -> u32 {
        (self.0 >> 12) & 0x1FFF
    }

    /// Cycle offset field, 0..3071 when valid (1/3072 of a cycle each).
    pub const fn offset_ticks(self) -> u32 {
        self.0 & 0xFFF
    }

    /// True when the cycle count and offset are in range.
    pub const fn is_valid(self) -> bool {
        (self.cycles() as u64) < CYCLES_PER_SECOND && (self.offset_ticks() as u64) < TICKS_PER_CYCLE
    }

    /// Ticks since the start of the 128 s period (meaningful only when valid).
    pub const fn ticks(self) -> u64 {
        (self.seconds() as u64 * CYCLES_PER_SECOND + self.cycles() as u64) * TICKS_PER_CYCLE
            + self.offset_ticks() as u64
    }

    /// Time since the start of the 128 s period, ns (rounded down):
    /// `sec * 1e9 + count * 125_000 + offset * 125_000 / 3072`.
    pub const fn to_ns(self) -> u64 {
        ticks_to_ns(self.ticks())
    }

    /// Time since the start of the 128 s period, seconds (LADYBUG3.md's formula, / 1e6).
    pub fn to_secs_f64(self) -> f64 {
        self.seconds() as f64
            + self.cycles() as f64 * 125e-6
            + self.offset_ticks() as f64 * (125e-6 / TICKS_PER_CYCLE as f64)
    }

    /// Time from `earlier` to `self` modulo 128 s, ns: how long ago `earlier` was latched if
    /// `self` is "now" and less than 128 s have passed.
    pub const fn since(self, earlier: CycleTime) -> u64 {
        let d = (self.ticks() + TICKS_PER_PERIOD - earlier.ticks() % TICKS_PER_PERIOD)
            % TICKS_PER_PERIOD;
        ticks_to_ns(d)
    }
}

const fn ticks_to_ns(ticks: u64) -> u64 {
    // 1 tick = 125_000 / 3072 ns = 15625 / 384 ns; ticks < 3.2e9 so no overflow.
    ticks * 15_625 / 384
}

impl fmt::Debug for CycleTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "CycleTime({}s {}c {}t, {:#010x})",
            self.seconds(),
            self.cycles(),
            self.offset_ticks(),
            self.0
        )
    }
}

impl fmt::Display for CycleTime {
    /// `"97.001234567"`: seconds within the 128 s period.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ns = self.to_ns();
        write!(f, "{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
    }
}

/// A simultaneous reading of the bus cycle timer and a host clock, as
/// `dc1394_read_cycle_timer` returns (the kernel latches both in one ioctl).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostClockSample {
    /// The bus cycle-time register at the sampling instant.
    pub bus: CycleTime,
    /// The host clock at the same instant, ns (whatever clock the caller uses consistently;
    /// the capture path uses CLOCK_MONOTONIC).
    pub host_ns: u64,
}

impl HostClockSample {
    /// The host time at which the bus clock read `stamp`, assuming that was less than 128 s
    /// before this sample (LADYBUG3.md: `t_frame = host - ((bus_now - stamp) mod 128 s)`).
    /// Saturates at 0 rather than wrap for a host clock younger than the age.
    pub const fn host_ns_of(&self, stamp: CycleTime) -> u64 {
        self.host_ns.saturating_sub(self.bus.since(stamp))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_decode_as_the_register_layout_says() {
        // 97 s, cycle 1234, offset 567.
        let raw = (97 << 25) | (1234 << 12) | 567;
        let t = CycleTime::from_raw(raw);
        assert_eq!((t.seconds(), t.cycles(), t.offset_ticks()), (97, 1234, 567));
        assert!(t.is_valid());
        assert_eq!(CycleTime::from_parts(97, 1234, 567), Some(t));
        // LADYBUG3.md: us = sec * 1e6 + count * 125 + offset * 125 / 3072.
        let us = 97.0 * 1e6 + 1234.0 * 125.0 + 567.0 * 125.0 / 3072.0;
        assert!((t.to_secs_f64() * 1e6 - us).abs() < 1e-6);
        assert_eq!(t.to_ns(), (us * 1e3) as u64);
        assert_eq!(t.to_string(), "97.154273071");
    }

    #[test]
    fn out_of_range_fields_are_invalid() {
        assert!(CycleTime::new_checked((1 << 25) | (8000 << 12)).is_none());
        assert!(CycleTime::new_checked(3072).is_none());
        assert!(CycleTime::new_checked(0xFFFF_FFFF).is_none());
        assert!(CycleTime::from_parts(128, 0, 0).is_none());
        assert!(CycleTime::from_parts(0, 8000, 0).is_none());
        assert!(CycleTime::from_parts(0, 0, 3072).is_none());
        assert!(CycleTime::new_checked(0).is_some());
    }

    #[test]
    fn from_ns_round_trips_to_within_a_tick() {
        for ns in [
            0,
            1,
            40,
            41,
            125_000,
            999_999_999,
            127_999_999_999,
            128_000_000_005,
        ] {
            let t = CycleTime::from_ns(ns);
            assert!(t.is_valid());
            let back = t.to_ns();
            let want = ns % PERIOD_NS;
            assert!(back <= want && want - back <= 41, "{ns}: {back}");
        }
    }

    #[test]
    fn elapsed_time_wraps_at_128_seconds() {
        let early = CycleTime::from_parts(127, 7999, 3000).unwrap();
        let late = CycleTime::from_parts(0, 1, 0).unwrap();
        // 72 ticks to the end of the period, then one cycle (3072 ticks).
        assert_eq!(late.since(early), ticks_to_ns(72 + 3072));
        assert_eq!(early.since(early), 0);
        // "Now" just before the stamp means the stamp is almost 128 s old.
        assert_eq!(early.since(late), PERIOD_NS - ticks_to_ns(72 + 3072) - 1);
    }

    #[test]
    fn host_time_of_a_stamp_subtracts_its_age() {
        let stamp = CycleTime::from_parts(127, 7000, 0).unwrap();
        let now = CycleTime::from_parts(0, 500, 0).unwrap(); // 1500 cycles later
        let sample = HostClockSample {
            bus: now,
            host_ns: 10_000_000_000,
        };
        assert_eq!(sample.host_ns_of(stamp), 10_000_000_000 - 1500 * 125_000);
        // A host clock too young for the age saturates rather than wraps.
        let young = HostClockSample {
            bus: now,
            host_ns: 5,
        };
        assert_eq!(young.host_ns_of(stamp), 0);
    }
}
