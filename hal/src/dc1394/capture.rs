//! The capture path: the live camera as a [`CameraSource`], and a capture thread that runs
//! any camera source on its own thread into preallocated buffers.
//!
//! [`Dc1394Source`] dequeues a frame, reads the bus cycle timer together with the host clock,
//! converts the frame's embedded cycle-time stamp to CLOCK_MONOTONIC, counts drops from the
//! sequence id, copies the frame once into the caller's buffer and gives the DMA buffer back.
//! Acquisition can call it directly on its own receive thread (one copy: DMA ring -> the
//! caller's buffer, e.g. a shared-memory loan) or wrap it in a [`CaptureThread`], which
//! decouples the DMA ring from a consumer that may stall (two copies, ~1 ms each per 12 MB
//! frame).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::sync::Arc;
use std::thread::{self, JoinHandle};
use std::time::Duration;

use crate::ladybug::cycle_time::HostClockSample;
use crate::ladybug::CycleTime;
use crate::source::camera::{copy_frame, CameraFrameMeta, CameraSource};

use crate::host_clock::realtime_to_monotonic;

/// The host time (CLOCK_MONOTONIC ns) of a frame, from what the capture path knows right
/// after dequeuing it:
///
/// - `stamp`: the frame's embedded cycle-time stamp, if any;
/// - `bus_now` and `real_at_read_ns`: `dc1394_read_cycle_timer`'s bus cycle time and host
///   wall clock (latched together by the kernel);
/// - `libdc1394_timestamp_us`: libdc1394's own wall-clock estimate of the frame start (only
///   an 8 s bus window: the fallback when the frame has no stamp);
/// - `real_now_ns`, `mono_now_ns`: the wall and monotonic clocks read together just after.
///
/// With a stamp: `t = t_read - ((bus_now - stamp) mod 128 s)`, with `t_read` moved from the
/// wall clock onto the monotonic one by the short difference to "now".
pub fn frame_host_ns(
    stamp: Option<CycleTime>,
    bus_now: Option<CycleTime>,
    real_at_read_ns: u64,
    libdc1394_timestamp_us: u64,
    real_now_ns: u64,
    mono_now_ns: u64,
) -> u64 {
    match (stamp, bus_now) {
        (Some(stamp), Some(bus)) => {
            let mono_at_read = realtime_to_monotonic(real_at_read_ns, real_now_ns, mono_now_ns);
            HostClockSample {
                bus,
                host_ns: mono_at_read,
            }
            .host_ns_of(stamp)
        }
        _ => realtime_to_monotonic(
            libdc1394_timestamp_us.saturating_mul(1000),
            real_now_ns,
            mono_now_ns,
        ),
    }
}

/// Counters of a capture path.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CaptureStats {
    /// Frames delivered.
    pub frames: u64,
    /// Frames lost before delivery (sequence-id gaps, corrupt frames, frames discarded for
    /// want of a buffer).
    pub dropped: u64,
    /// Frames libdc1394 flagged as corrupt.
    pub corrupt: u64,
    /// Frames discarded by a capture thread because the consumer held every buffer.
    pub no_buffer: u64,
    /// Errors from the source.
    pub errors: u64,
}

#[cfg(feature = "dc1394")]
pub use live::Dc1394Source;

#[cfg(feature = "dc1394")]
mod live {
    use super::*;
    use crate::dc1394::camera::{Capture, Context};
    use crate::dc1394::info::{CameraDescription, Format7Setup};
    use crate::dc1394::settings::CaptureSettings;
    use crate::dc1394::Error;
    use crate::host_clock::{monotonic_ns, realtime_ns};
    use crate::ladybug::frame::Frame;
    use crate::ladybug::frame_meta_fields;
    use crate::ladybug::sequence::SequenceTracker;
    use crate::ladybug::Mode;

    /// The live Ladybug3 through libdc1394, as a [`CameraSource`].
    pub struct Dc1394Source {
        capture: Capture,
        mode: Mode,
        timeout: Duration,
        tracker: SequenceTracker,
        stats: CaptureStats,
        pending_dropped: u32,
    }

    impl Dc1394Source {
        /// Opens the camera (`settings.guid`, or the only Ladybug3), configures it and starts
        /// capture. Everything is undone on error.
        pub fn open(settings: &CaptureSettings) -> Result<Dc1394Source, Error> {
            settings.validate()?;
            let context = Context::new()?;
            let camera = context.open_ladybug(settings.guid)?;
            let capture = Capture::start(camera, settings)?;
            let setup = capture.setup();
            log::info!(
                "camera {:#018x}: {} {}x{} container, packet {} B, {} B per frame, stamp {}",
                capture.camera().guid(),
                setup.mode,
                setup.width,
                setup.height,
                setup.packet_size,
                setup.total_bytes,
                if setup.stamp_embedded {
                    "embedded"
                } else {
                    "off"
                }
            );
            Ok(Dc1394Source {
                capture,
                mode: settings.mode,
                timeout: settings.frame_timeout,
                tracker: SequenceTracker::new(),
                stats: CaptureStats::default(),
                pending_dropped: 0,
            })
        }

        /// What libdc1394 knows about the camera (vendor, model, GUID).
        pub fn description(&self) -> CameraDescription {
            self.capture.camera().description()
        }

        /// How the capture was set up.
        pub fn setup(&self) -> Format7Setup {
            self.capture.setup()
        }

        /// Counters so far.
        pub fn stats(&self) -> CaptureStats {
            self.stats
        }

        /// Stops capture, reporting errors (dropping the source does the same, logging them).
        pub fn stop(self) -> Result<(), Error> {
            self.capture.stop()
        }
    }

    impl CameraSource for Dc1394Source {
        type Error = Error;

        fn max_frame_len(&self) -> usize {
            self.capture.setup().total_bytes as usize
        }

        fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, Error> {
            let timeout = self.timeout;
            let mode = self.mode;
            loop {
                let Some(frame) = self.capture.dequeue(timeout)? else {
                    return Err(Error::Timeout {
                        timeout_ms: timeout.as_millis() as u64,
                    });
                };
                if frame.is_corrupt() {
                    self.stats.corrupt += 1;
                    self.stats.dropped += 1;
                    self.pending_dropped += 1;
                    log::warn!(
                        "libdc1394 flagged frame in DMA buffer {} as corrupt: dropped",
                        frame.ring_index()
                    );
                    continue;
                }
                // Clocks first, as close to the dequeue as possible.
                let clock = frame.read_cycle_timer();
                let (real_now, mono_now) = (realtime_ns(), monotonic_ns());
                let (bus_now, real_at_read) = match clock {
                    Ok((bus, local_us)) => (Some(bus), local_us.saturating_mul(1000)),
                    Err(e) => {
                        log::debug!("{e}: falling back to libdc1394's frame timestamp");
                        (None, real_now)
                    }
                };
                let data = frame.data();
                let (stamp, sequence, _) = frame_meta_fields(data, mode);
                let t_host_ns = frame_host_ns(
                    stamp,
                    bus_now,
                    real_at_read,
                    frame.timestamp_us(),
                    real_now,
                    mono_now,
                );
                let len = match mode.raw() {
                    Some(raw) => raw.frame_len().min(data.len()),
                    None => {
                        let f = Frame::new_unchecked(data);
                        // A frame whose table does not fit is handed over whole: the
                        // consumer's validation reports it.
                        if f.check_len().is_ok() {
                            f.frame_len()
                        } else {
                            data.len()
                        }
                    }
                };
                copy_frame(&data[..len], buf);
                drop(frame); // back to the DMA ring before anything else
                let gap = sequence.map_or(0, |s| self.tracker.observe(s));
                self.stats.dropped += gap as u64;
                let dropped = gap + self.pending_dropped;
                self.pending_dropped = 0;
                self.stats.frames += 1;
                return Ok(Some(CameraFrameMeta {
                    len,
                    t_host_ns,
                    cycle_time: stamp,
                    sequence,
                    mode,
                    dropped,
                }));
            }
        }
    }
}

/// How a [`CaptureThread`] is sized.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureThreadConfig {
    /// Preallocated frame buffers (at least 2: one being filled, one being consumed).
    pub buffers: usize,
    /// Bytes per buffer; 0 = the source's `max_frame_len`.
    pub buffer_len: usize,
    /// Longest wait in the consumer's `next_frame` before a timeout error.
    pub recv_timeout: Duration,
}

impl Default for CaptureThreadConfig {
    fn default() -> Self {
        CaptureThreadConfig {
            buffers: 4,
            buffer_len: 0,
            recv_timeout: Duration::from_secs(2),
        }
    }
}

/// Why a [`CaptureThread`] delivered no frame.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError<E: std::error::Error + 'static> {
    /// The source failed (the thread goes on, backing off).
    #[error("camera source: {0}")]
    Source(#[source] E),
    /// No frame within the consumer's timeout.
    #[error("no frame from the capture thread within {timeout_ms} ms")]
    Timeout {
        /// The timeout.
        timeout_ms: u64,
    },
    /// The capture thread is gone (it panicked).
    #[error("the capture thread stopped unexpectedly")]
    ThreadDied,
}

enum Msg<E> {
    Frame(Vec<u8>, CameraFrameMeta),
    Error(E),
    End,
}

#[derive(Default)]
struct SharedStats {
    frames: AtomicU64,
    dropped: AtomicU64,
    no_buffer: AtomicU64,
    errors: AtomicU64,
}

/// Runs a camera source on its own thread into a fixed pool of preallocated buffers, and is
/// itself a [`CameraSource`] for the consumer. The source is drained continuously so that the
/// DMA ring never overflows; when the consumer holds every buffer, new frames are discarded
/// and counted in the next delivered frame's `dropped`.
pub struct CaptureThread<E: std::error::Error + Send + Sync + 'static> {
    filled: Receiver<Msg<E>>,
    free: SyncSender<Vec<u8>>,
    stop: Arc<AtomicBool>,
    stats: Arc<SharedStats>,
    handle: Option<JoinHandle<()>>,
    buffer_len: usize,
    recv_timeout: Duration,
    ended: bool,
}

impl<E: std::error::Error + Send + Sync + 'static> CaptureThread<E> {
    /// Allocates the buffers and starts the thread.
    pub fn spawn<S>(mut source: S, config: CaptureThreadConfig) -> std::io::Result<CaptureThread<E>>
    where
        S: CameraSource<Error = E> + Send + 'static,
    {
        let buffers = config.buffers.max(2);
        let buffer_len = if config.buffer_len == 0 {
            source.max_frame_len()
        } else {
            config.buffer_len
        };
        // Every buffer exists once: at most `buffers` frames can be in flight, so sends of
        // frames never block; the slack is for error and end messages.
        let (filled_tx, filled) = mpsc::sync_channel::<Msg<E>>(buffers + 8);
        let (free, free_rx) = mpsc::sync_channel::<Vec<u8>>(buffers);
        for _ in 0..buffers {
            free.try_send(vec![0u8; buffer_len])
                .map_err(|_| std::io::Error::other("capture buffer pool"))?;
        }
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(SharedStats::default());
        let (stop_t, stats_t, free_back) = (Arc::clone(&stop), Arc::clone(&stats), free.clone());
        let handle = thread::Builder::new()
            .name("camera-capture".into())
            .spawn(move || {
                let mut discard = vec![0u8; buffer_len];
                let mut pending_dropped = 0u32;
                let mut backoff = Duration::from_millis(10);
                while !stop_t.load(Ordering::Relaxed) {
                    let (mut buf, pooled) = match free_rx.try_recv() {
                        Ok(b) => (b, true),
                        Err(TryRecvError::Empty) => (std::mem::take(&mut discard), false),
                        Err(TryRecvError::Disconnected) => break,
                    };
                    let result = source.next_frame(&mut buf);
                    match result {
                        Ok(Some(mut meta)) if pooled => {
                            backoff = Duration::from_millis(10);
                            meta.dropped += pending_dropped;
                            pending_dropped = 0;
                            stats_t.frames.fetch_add(1, Ordering::Relaxed);
                            stats_t
                                .dropped
                                .fetch_add(meta.dropped as u64, Ordering::Relaxed);
                            if filled_tx.send(Msg::Frame(buf, meta)).is_err() {
                                break;
                            }
                        }
                        Ok(Some(meta)) => {
                            discard = buf;
                            pending_dropped += 1 + meta.dropped;
                            stats_t.no_buffer.fetch_add(1, Ordering::Relaxed);
                        }
                        Ok(None) => {
                            let _ = filled_tx.send(Msg::End);
                            break;
                        }
                        Err(e) => {
                            if pooled {
                                // Back into the pool it came from (which has room for it).
                                let _ = free_back.try_send(buf);
                            } else {
                                discard = buf;
                            }
                            stats_t.errors.fetch_add(1, Ordering::Relaxed);
                            match filled_tx.try_send(Msg::Error(e)) {
                                Ok(()) | Err(TrySendError::Full(_)) => {}
                                Err(TrySendError::Disconnected(_)) => break,
                            }
                            // A failing source (camera unplugged) fails fast: do not spin.
                            thread::sleep(backoff);
                            backoff = (backoff * 2).min(Duration::from_secs(1));
                        }
                    }
                }
            })?;
        Ok(CaptureThread {
            filled,
            free,
            stop,
            stats,
            handle: Some(handle),
            buffer_len,
            recv_timeout: config.recv_timeout,
            ended: false,
        })
    }

    /// Counters so far.
    pub fn stats(&self) -> CaptureStats {
        CaptureStats {
            frames: self.stats.frames.load(Ordering::Relaxed),
            dropped: self.stats.dropped.load(Ordering::Relaxed),
            corrupt: 0,
            no_buffer: self.stats.no_buffer.load(Ordering::Relaxed),
            errors: self.stats.errors.load(Ordering::Relaxed),
        }
    }
}

impl<E: std::error::Error + Send + Sync + 'static> CameraSource for CaptureThread<E> {
    type Error = CaptureError<E>;

    fn max_frame_len(&self) -> usize {
        self.buffer_len
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, CaptureError<E>> {
        if self.ended {
            return Ok(None);
        }
        match self.filled.recv_timeout(self.recv_timeout) {
            Ok(Msg::Frame(frame, meta)) => {
                copy_frame(&frame[..meta.len.min(frame.len())], buf);
                // The pool has room for every buffer, so this cannot fail unless the thread
                // is gone, in which case the buffer is simply freed.
                let _ = self.free.try_send(frame);
                Ok(Some(meta))
            }
            Ok(Msg::Error(e)) => Err(CaptureError::Source(e)),
            Ok(Msg::End) => {
                self.ended = true;
                Ok(None)
            }
            Err(RecvTimeoutError::Timeout) => Err(CaptureError::Timeout {
                timeout_ms: self.recv_timeout.as_millis() as u64,
            }),
            Err(RecvTimeoutError::Disconnected) => {
                self.ended = true;
                Err(CaptureError::ThreadDied)
            }
        }
    }
}

impl<E: std::error::Error + Send + Sync + 'static> Drop for CaptureThread<E> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Drain so that a thread blocked on a full channel can finish.
        while self.filled.try_recv().is_ok() {}
        if let Some(h) = self.handle.take() {
            // The source's own timeout bounds this wait.
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ladybug::Mode;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn host_time_subtracts_the_stamps_age_on_the_monotonic_clock() {
        let stamp = CycleTime::from_parts(10, 0, 0).unwrap();
        let bus = CycleTime::from_parts(10, 800, 0).unwrap(); // 100 ms later
                                                              // Read 2 ms before "now" on the wall clock; now = mono 50 s.
        let t = frame_host_ns(
            Some(stamp),
            Some(bus),
            1_000_000_000,
            0,
            1_002_000_000,
            50_000_000_000,
        );
        assert_eq!(t, 50_000_000_000 - 2_000_000 - 100_000_000);
        // Across the 128 s wrap.
        let stamp = CycleTime::from_parts(127, 7999, 0).unwrap();
        let bus = CycleTime::from_parts(0, 1, 0).unwrap();
        let t = frame_host_ns(Some(stamp), Some(bus), 5, 0, 5, 1_000_000);
        assert_eq!(t, 1_000_000 - 250_000);
        // No stamp: libdc1394's wall-clock timestamp, moved onto the monotonic clock.
        let t = frame_host_ns(None, Some(bus), 0, 1_000_000, 1_030_000_000, 7_000_000_000);
        assert_eq!(t, 7_000_000_000 - 30_000_000);
    }

    /// A synthetic source: `n` frames with sequence ids, optionally failing once.
    struct Synthetic {
        next: u32,
        n: u32,
        fail_at: Option<u32>,
        delay: Duration,
        produced: Arc<AtomicU32>,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("synthetic failure")]
    struct SynthError;

    impl CameraSource for Synthetic {
        type Error = SynthError;
        fn max_frame_len(&self) -> usize {
            64
        }
        fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, SynthError> {
            thread::sleep(self.delay);
            if Some(self.next) == self.fail_at {
                self.fail_at = None;
                return Err(SynthError);
            }
            if self.next == self.n {
                return Ok(None);
            }
            let frame = [self.next as u8; 40];
            copy_frame(&frame, buf);
            self.next += 1;
            self.produced.fetch_add(1, Ordering::Relaxed);
            Ok(Some(CameraFrameMeta {
                len: frame.len(),
                t_host_ns: self.next as u64,
                cycle_time: None,
                sequence: Some(self.next),
                mode: Mode::Jpeg,
                dropped: 0,
            }))
        }
    }

    #[test]
    fn capture_thread_delivers_every_frame_to_a_keen_consumer() {
        let produced = Arc::new(AtomicU32::new(0));
        let src = Synthetic {
            next: 0,
            n: 50,
            fail_at: Some(20),
            delay: Duration::from_micros(200),
            produced,
        };
        let mut t = CaptureThread::spawn(
            src,
            CaptureThreadConfig {
                buffers: 3,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(t.max_frame_len(), 64);
        let mut buf = [0u8; 64];
        let mut got = Vec::new();
        let mut errors = 0;
        loop {
            match t.next_frame(&mut buf) {
                Ok(Some(m)) => {
                    assert_eq!(buf[0], m.sequence.unwrap() as u8 - 1);
                    got.push(m);
                }
                Ok(None) => break,
                Err(CaptureError::Source(_)) => errors += 1,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(errors, 1);
        // Every frame is delivered or discarded for want of a buffer, and every discard
        // before the last delivered frame shows in a `dropped`.
        let stats = t.stats();
        assert_eq!(got.len() as u64 + stats.no_buffer, 50);
        let dropped: u64 = got.iter().map(|m| m.dropped as u64).sum();
        assert!(dropped <= stats.no_buffer);
        assert!(t.next_frame(&mut buf).unwrap().is_none());
        assert_eq!(t.stats().errors, 1);
    }

    #[test]
    fn capture_thread_counts_frames_a_slow_consumer_could_not_take() {
        let produced = Arc::new(AtomicU32::new(0));
        let src = Synthetic {
            next: 0,
            n: 40,
            fail_at: None,
            delay: Duration::from_millis(1),
            produced: Arc::clone(&produced),
        };
        let mut t = CaptureThread::spawn(
            src,
            CaptureThreadConfig {
                buffers: 2,
                ..Default::default()
            },
        )
        .unwrap();
        let mut buf = [0u8; 64];
        let mut delivered = 0u32;
        let mut dropped = 0u32;
        while let Some(m) = t.next_frame(&mut buf).unwrap() {
            delivered += 1;
            dropped += m.dropped;
            thread::sleep(Duration::from_millis(8)); // a consumer slower than the camera
        }
        // Frames discarded after the last delivered one are never reported; all the rest are.
        assert!(delivered + dropped <= 40);
        assert!(dropped > 0, "a slow consumer loses frames");
        assert_eq!(t.stats().no_buffer as u32, 40 - delivered);
        assert_eq!(produced.load(Ordering::Relaxed), 40);
    }

    #[test]
    fn dropping_a_capture_thread_stops_it() {
        let produced = Arc::new(AtomicU32::new(0));
        let src = Synthetic {
            next: 0,
            n: u32::MAX,
            fail_at: None,
            delay: Duration::from_millis(1),
            produced: Arc::clone(&produced),
        };
        let t = CaptureThread::spawn(src, CaptureThreadConfig::default()).unwrap();
        thread::sleep(Duration::from_millis(20));
        drop(t);
        let n = produced.load(Ordering::Relaxed);
        thread::sleep(Duration::from_millis(20));
        assert_eq!(
            produced.load(Ordering::Relaxed),
            n,
            "the thread has stopped"
        );
    }
}
