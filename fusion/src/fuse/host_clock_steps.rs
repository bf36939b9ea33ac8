//! Host clock steps, told from delivery delays and missing data by the LIDAR's own clock.
//!
//! Every host stamp of a run (the LIDAR datagrams' kernel receive stamps, the camera
//! frames' arrival stamps) reaches the clock fits that place it on the LIDAR timeline. A
//! step of the host clock (NTP, an operator setting the clock) of seconds would bend those
//! fits, and every frame after it would be tagged with a pose metres away. The LIDAR's clock
//! (microseconds past the hour) runs on through a host step, so consecutive datagrams say
//! what happened between them:
//!
//! - the host advanced as the LIDAR did, give or take receive jitter: nothing; by more than
//!   a few packets: LIDAR data is missing (a [`GapKind::Lidar`] gap);
//! - the host went back against the LIDAR: a host clock step;
//! - the host jumped ahead of the LIDAR: a host clock step, *or* a delivery delay (a
//!   stalled sender or receive path, then the backlog in a burst), which must not move the
//!   timeline. The datagram is held until the next one, which arrives on pace after a step
//!   and at once after a delay.
//!
//! The steps are recorded ([`GapKind::Clock`]) and summed, and [`HostClockSteps`] hands out
//! every host stamp with the steps so far taken out: one timeline across any step. A frame
//! remembers the steps at its arrival, so its stamp can be placed again at the end of the
//! run. This is its own piece because it is one judgement (is this a step?) that both
//! sensors' stamps depend on, and it is decided by the LIDAR's stamps alone.

use std::time::Duration;

use hal::velodyne::packet::{Packet, MICROS_PER_HOUR};

use super::gaps::GapLog;
use super::records::GapKind;

/// A gap in LIDAR data longer than this is recorded (a scan is 100 ms; a packet 0.29 ms).
const LIDAR_GAP: Duration = Duration::from_millis(50);
/// Host stamps of consecutive datagrams disagreeing with the LIDAR's own clock by more than
/// this are a host clock step or a delivery delay (told apart by the next datagram), not
/// receive jitter (kernel receive stamps jitter by well under a millisecond).
const HOST_STEP: Duration = Duration::from_millis(50);

/// The LIDAR time from stamp `from_us` to stamp `to_us` (microseconds past the hour),
/// microseconds: the nearest turn of the hour, so negative when the stamps went backwards.
fn sensor_dt_us(from_us: u32, to_us: u32) -> i64 {
    let hour_us = i64::from(MICROS_PER_HOUR);
    let dt_us = (i64::from(to_us) - i64::from(from_us)).rem_euclid(hour_us);
    if dt_us > hour_us / 2 {
        dt_us - hour_us
    } else {
        dt_us
    }
}

/// A host stamp with the host clock steps `step_ns` taken out.
fn unstep(t_host_ns: u64, step_ns: i64) -> u64 {
    u64::try_from(i128::from(t_host_ns) - i128::from(step_ns)).unwrap_or(0)
}

/// A datagram held back until the next one says whether the host clock stepped.
#[derive(Debug, Clone)]
struct HeldDatagram {
    t_host_ns: u64,
    payload: Vec<u8>,
    /// How far its host stamp ran ahead of the LIDAR's clock, seconds.
    step_s: f64,
    /// The previous datagram's host stamp, and the LIDAR time between the two.
    last_host_ns: u64,
    sensor_dt_s: f64,
}

/// A held datagram, decided: to be fed before the one that decided it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Released {
    /// Its host stamp on the clock fits' timeline (the steps taken out), ns.
    pub t_fit_ns: u64,
    /// The UDP payload.
    pub payload: Vec<u8>,
}

/// What to do with a datagram after [`HostClockSteps::datagram`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Verdict {
    /// A datagram held before this one, now decided: feed it first.
    pub released: Option<Released>,
    /// This datagram's host stamp on the clock fits' timeline, ns: feed it. `None` while a
    /// datagram is held (this one, or an earlier one this one could not decide because it is
    /// malformed): nothing more to feed now.
    pub t_fit_ns: Option<u64>,
}

/// The host clock steps of a run, found by the LIDAR's clock and taken out of host stamps.
#[derive(Debug, Clone, Default)]
pub struct HostClockSteps {
    /// The previous datagram's host stamp, ns, and its LIDAR stamp, microseconds past the
    /// hour.
    last: Option<(u64, u32)>,
    /// The sum of the host clock steps seen so far, ns: subtracted from every host stamp
    /// before it reaches the clock fits, so they stay on one timeline across a step.
    step_ns: i64,
    /// `step_ns` when each camera frame (by index) arrived.
    frame_steps: Vec<i64>,
    /// A datagram whose host stamp ran ahead of the LIDAR's clock, until the next one says
    /// whether the host clock stepped. A frame arriving in that interval (a fraction of a
    /// millisecond) is placed as if the clock had not stepped.
    held: Option<HeldDatagram>,
}

impl HostClockSteps {
    /// No datagram seen, no step.
    pub fn new() -> Self {
        Self::default()
    }

    /// One LIDAR datagram (host receive stamp and UDP payload), compared with the previous
    /// one; `rate` is the LIDAR clock fit's host seconds per LIDAR second (1 on the cart,
    /// 1/N in a replay at N times real time; anything not positive counts as 1). Steps and
    /// LIDAR gaps go into `gaps`. A malformed datagram has no usable stamp and is passed on
    /// as it is (the LIDAR front end counts it).
    pub fn datagram(
        &mut self,
        t_host_ns: u64,
        payload: &[u8],
        rate: f64,
        gaps: &mut GapLog,
    ) -> Verdict {
        let released = self.watch(t_host_ns, payload, rate, gaps);
        Verdict {
            released: released.map(|held| Released {
                t_fit_ns: unstep(held.t_host_ns, self.step_ns),
                payload: held.payload,
            }),
            t_fit_ns: self.held.is_none().then(|| unstep(t_host_ns, self.step_ns)),
        }
    }

    /// The end of the stream: a datagram still held had no successor to tell a clock step
    /// from a delay, so its stamp is taken as it came.
    pub fn finish(&mut self) -> Option<Released> {
        self.held.take().map(|held| Released {
            t_fit_ns: unstep(held.t_host_ns, self.step_ns),
            payload: held.payload,
        })
    }

    /// A camera frame arrived with host stamp `t_host_ns`: remembers the steps so far for it
    /// (frames are counted from 0, in arrival order) and returns its stamp on the clock fits'
    /// timeline, ns.
    pub fn frame(&mut self, t_host_ns: u64) -> u64 {
        self.frame_steps.push(self.step_ns);
        unstep(t_host_ns, self.step_ns)
    }

    /// Frame `index`'s host stamp `t_host_ns` on the clock fits' timeline, with the steps
    /// taken out that had happened when it arrived (none for a frame not seen).
    pub fn frame_fit_ns(&self, index: usize, t_host_ns: u64) -> u64 {
        unstep(t_host_ns, self.frame_steps.get(index).copied().unwrap_or(0))
    }

    /// The sum of the host clock steps so far, ns (positive: the host clock jumped ahead).
    pub fn step_ns(&self) -> i64 {
        self.step_ns
    }

    /// Compares a datagram's host stamp with the LIDAR's own stamp against the previous
    /// datagram's (see the module documentation). Returns the held datagram once it is
    /// decided, to be fed before this one.
    fn watch(
        &mut self,
        t_host_ns: u64,
        payload: &[u8],
        rate: f64,
        gaps: &mut GapLog,
    ) -> Option<HeldDatagram> {
        // A malformed datagram has no usable stamp.
        let sensor_us = Packet::new_checked(payload).ok()?.timestamp_us();
        let (last_host_ns, last_sensor_us) = self.last.replace((t_host_ns, sensor_us))?;
        let rate = if rate > 0.0 { rate } else { 1.0 };
        let sensor_dt_us = sensor_dt_us(last_sensor_us, sensor_us);
        let sensor_dt_s = sensor_dt_us as f64 * 1e-6;
        let host_dt_s = (i128::from(t_host_ns) - i128::from(last_host_ns)) as f64 * 1e-9;
        let released = self.held.take().inspect(|held| {
            // On pace: at least half the expected spacing after the held datagram.
            if sensor_dt_us >= 0 && host_dt_s >= 0.5 * rate * sensor_dt_s {
                self.step(
                    held.step_s,
                    last_host_ns,
                    held.last_host_ns,
                    held.sensor_dt_s,
                    gaps,
                );
            } else {
                log::warn!(
                    "LIDAR datagrams reached the host {:.3} s late (then in a burst): a \
                     delivery delay, not a clock step",
                    held.step_s
                );
            }
        });
        if sensor_dt_us < 0 {
            // Reordered datagrams (or a LIDAR clock reset): nothing to compare the host with.
            return released;
        }
        let step_s = host_dt_s - rate * sensor_dt_s;
        if step_s < -HOST_STEP.as_secs_f64() {
            self.step(step_s, t_host_ns, last_host_ns, sensor_dt_s, gaps);
        } else if step_s > HOST_STEP.as_secs_f64() {
            self.held = Some(HeldDatagram {
                t_host_ns,
                payload: payload.to_vec(),
                step_s,
                last_host_ns,
                sensor_dt_s,
            });
        } else if sensor_dt_s > LIDAR_GAP.as_secs_f64() {
            gaps.record(
                GapKind::Lidar,
                last_host_ns,
                t_host_ns,
                format!("no LIDAR data for {sensor_dt_s:.3} s"),
            );
        }
        released
    }

    /// Records a host clock step of `step_s` between host stamps `a_ns` and `b_ns` of two
    /// datagrams `sensor_dt_s` apart on the LIDAR's clock, and takes it out of later stamps.
    fn step(&mut self, step_s: f64, a_ns: u64, b_ns: u64, sensor_dt_s: f64, gaps: &mut GapLog) {
        self.step_ns += (step_s * 1e9).round() as i64;
        gaps.record(
            GapKind::Clock,
            a_ns.min(b_ns),
            a_ns.max(b_ns),
            format!(
                "the host clock stepped {step_s:+.3} s between two LIDAR datagrams {:.3} ms \
                 apart on the LIDAR's clock; later host stamps are moved back onto the \
                 timeline before the step",
                sensor_dt_s * 1e3
            ),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::velodyne::packet::Repr;

    /// LIDAR time between datagrams, microseconds (an HDL-64E's data packet).
    const PACKET_US: u32 = 288;
    const T0_NS: u64 = 1_767_225_600_000_000_000;
    const S: i64 = 1_000_000_000;

    fn payload(sensor_us: u32) -> Vec<u8> {
        Repr {
            timestamp_us: sensor_us % MICROS_PER_HOUR,
            ..Repr::default()
        }
        .to_bytes()
        .to_vec()
    }

    /// Feeds datagram `k` of a stream `PACKET_US` apart (LIDAR clock from `sensor0_us`),
    /// host-stamped `host_off_ns` off its pace at rate 1.
    fn feed(
        w: &mut HostClockSteps,
        gaps: &mut GapLog,
        sensor0_us: u32,
        k: u32,
        host_off_ns: i64,
    ) -> Verdict {
        let t_ns = (T0_NS as i64 + i64::from(k * PACKET_US) * 1000 + host_off_ns) as u64;
        w.datagram(t_ns, &payload(sensor0_us + k * PACKET_US), 1.0, gaps)
    }

    fn on_pace(k: u32) -> u64 {
        T0_NS + u64::from(k * PACKET_US) * 1000
    }

    #[test]
    fn receive_jitter_and_the_hour_wrap_are_nothing() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        // Starting 10 ms before the top of the hour: the LIDAR's stamps wrap.
        let sensor0 = MICROS_PER_HOUR - 10_000;
        for k in 0..200 {
            // Up to 0.9 ms of jitter, either way.
            let jitter = (i64::from(k % 7) - 3) * 300_000;
            let v = feed(&mut w, &mut gaps, sensor0, k, jitter);
            assert_eq!(v.released, None);
            assert_eq!(v.t_fit_ns, Some((on_pace(k) as i64 + jitter) as u64));
        }
        assert!(gaps.records().is_empty(), "{:?}", gaps.records());
        assert_eq!(w.step_ns(), 0);
    }

    #[test]
    fn a_backward_step_is_recorded_at_once_and_taken_out() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        for k in 0..10 {
            feed(&mut w, &mut gaps, 1000, k, 0);
        }
        let before = w.frame(on_pace(9));
        let v = feed(&mut w, &mut gaps, 1000, 10, -5 * S);
        assert_eq!(v.released, None);
        assert_eq!(v.t_fit_ns, Some(on_pace(10)));
        assert_eq!(w.step_ns(), -5 * S);
        let r = gaps.records();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].kind, GapKind::Clock);
        assert_eq!(
            (r[0].t_start_host_ns, r[0].t_end_host_ns),
            (on_pace(10) - 5 * S as u64, on_pace(9))
        );
        // Later stamps and frames are moved back onto the timeline; a frame from before the
        // step keeps its stamp.
        assert_eq!(
            feed(&mut w, &mut gaps, 1000, 11, -5 * S).t_fit_ns,
            Some(on_pace(11))
        );
        let after = w.frame(on_pace(11) - 5 * S as u64);
        assert_eq!((before, after), (on_pace(9), on_pace(11)));
        assert_eq!(w.frame_fit_ns(0, on_pace(9)), on_pace(9));
        assert_eq!(w.frame_fit_ns(1, on_pace(11) - 5 * S as u64), on_pace(11));
    }

    #[test]
    fn a_forward_jump_then_on_pace_is_a_step() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        for k in 0..10 {
            feed(&mut w, &mut gaps, 1000, k, 0);
        }
        let held = feed(&mut w, &mut gaps, 1000, 10, 5 * S);
        assert_eq!(held.released, None);
        assert_eq!(held.t_fit_ns, None, "held until the next datagram");
        assert!(gaps.records().is_empty());
        // A frame in between is placed as if the clock had not stepped.
        assert_eq!(w.frame(on_pace(10)), on_pace(10));
        let v = feed(&mut w, &mut gaps, 1000, 11, 5 * S);
        assert_eq!(
            v.released,
            Some(Released {
                t_fit_ns: on_pace(10),
                payload: payload(1000 + 10 * PACKET_US),
            })
        );
        assert_eq!(v.t_fit_ns, Some(on_pace(11)));
        assert_eq!(w.step_ns(), 5 * S);
        let r = gaps.records();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].kind, GapKind::Clock);
        assert_eq!(
            (r[0].t_start_host_ns, r[0].t_end_host_ns),
            (on_pace(9), on_pace(10) + 5 * S as u64)
        );
    }

    #[test]
    fn a_forward_jump_then_a_burst_is_a_delivery_delay() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        for k in 0..10 {
            feed(&mut w, &mut gaps, 1000, k, 0);
        }
        // Datagrams 10..1000 (0.29 s) all reach the host when the last of them is due.
        let late_ns = on_pace(1000);
        let stamp = |k: u32| late_ns as i64 - on_pace(k) as i64;
        assert_eq!(feed(&mut w, &mut gaps, 1000, 10, stamp(10)).t_fit_ns, None);
        let v = feed(&mut w, &mut gaps, 1000, 11, stamp(11));
        // Not a step: the held datagram keeps its late stamp.
        assert_eq!(v.released.map(|r| r.t_fit_ns), Some(late_ns));
        assert_eq!(v.t_fit_ns, Some(late_ns));
        for k in 12..1000 {
            let v = feed(&mut w, &mut gaps, 1000, k, stamp(k));
            assert_eq!((v.released, v.t_fit_ns), (None, Some(late_ns)));
        }
        assert_eq!(
            feed(&mut w, &mut gaps, 1000, 1000, 0).t_fit_ns,
            Some(late_ns)
        );
        assert_eq!(
            feed(&mut w, &mut gaps, 1000, 1001, 0).t_fit_ns,
            Some(on_pace(1001))
        );
        assert_eq!(w.step_ns(), 0);
        assert!(gaps.records().is_empty(), "{:?}", gaps.records());
    }

    #[test]
    fn missing_lidar_data_is_a_lidar_gap_not_a_step() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        feed(&mut w, &mut gaps, 1000, 0, 0);
        // One second of datagrams lost: both clocks advanced.
        let v = feed(&mut w, &mut gaps, 1000, 3472, 0);
        assert_eq!(v.t_fit_ns, Some(on_pace(3472)));
        assert_eq!(w.step_ns(), 0);
        let r = gaps.records();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].kind, GapKind::Lidar);
        assert_eq!(
            (r[0].t_start_host_ns, r[0].t_end_host_ns),
            (on_pace(0), on_pace(3472))
        );
    }

    #[test]
    fn a_replay_s_rate_is_its_pace_and_malformed_datagrams_pass() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        // At 4x real time the host sees a quarter of the LIDAR's spacing.
        for k in 0..100u32 {
            let t_ns = T0_NS + u64::from(k * PACKET_US) * 250;
            let v = w.datagram(t_ns, &payload(1000 + k * PACKET_US), 0.25, &mut gaps);
            assert_eq!(v.t_fit_ns, Some(t_ns));
        }
        let v = w.datagram(T0_NS, &[0u8; 10], 0.25, &mut gaps);
        assert_eq!(
            v.t_fit_ns,
            Some(T0_NS),
            "passed on for the front end to count"
        );
        assert!(gaps.records().is_empty(), "{:?}", gaps.records());
    }

    #[test]
    fn a_datagram_held_at_the_end_keeps_its_stamp() {
        let (mut w, mut gaps) = (HostClockSteps::new(), GapLog::new());
        feed(&mut w, &mut gaps, 1000, 0, 0);
        assert_eq!(feed(&mut w, &mut gaps, 1000, 1, 5 * S).t_fit_ns, None);
        let r = w.finish().expect("the held datagram");
        assert_eq!(r.t_fit_ns, on_pace(1) + 5 * S as u64);
        assert_eq!(w.finish(), None);
        assert_eq!(w.step_ns(), 0);
        assert!(gaps.records().is_empty());
    }
}
