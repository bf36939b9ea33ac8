//! How the ring's consumer sleeps while the ring is empty, and how it is woken: a futex word
//! the consumer announces its sleep in, which the receive thread reads after every push.
//!
//! Polling (sleep, look, sleep) costs a timer wake-up per look whether or not a datagram came,
//! and makes a datagram wait up to a poll interval plus timer slack. Here the consumer sleeps
//! until the receive thread has pushed, and the receive thread pays one fence and one atomic
//! load per receive call while the consumer is busy; only when the consumer is asleep does it
//! make a `FUTEX_WAKE` call. That call is the one syscall besides the receive itself on the
//! receive thread (the module notes of [`super::receiver`]): accepted, because it is made only
//! when a consumer waits, at most once per receive call, and it is what lets the consumer
//! sleep instead of spinning or polling.
//!
//! Why a futex: `std::thread::park` would need the consumer's thread handle on the receive
//! thread, and the consumer end moves between threads (it is made on the starting thread,
//! then handed to the writer thread), so the handle would need a lock to swap; an eventfd is a
//! file descriptor and a `write` plus a `read` per wake-up. A futex is a `u32` that needs no
//! identity, and its wait compares the word with the expected value inside the kernel, which
//! closes the window between "announced sleep" and "asleep".
//!
//! No lost wake-up (the word's states are `IDLE`, `SLEEPING`, `INTERRUPTED`):
//!
//! ```text
//!  consumer                                   receive thread
//!  word: IDLE -> SLEEPING (SeqCst CAS)        ring write index := n (Release)
//!  fence(SeqCst)                              fence(SeqCst)
//!  ring empty? (load write index)             word == SLEEPING? (load)
//!  futex_wait(word, SLEEPING, timeout)          yes: CAS SLEEPING -> IDLE, futex_wake
//! ```
//!
//! The two fences are ordered one way or the other: either the consumer's look at the ring
//! sees the push, or the receive thread's load sees `SLEEPING` and wakes it. The receive
//! thread takes the word back to `IDLE` *before* `futex_wake`, so a wake that comes before
//! the consumer has entered `futex_wait` makes that wait return at once (the word is no longer
//! the `SLEEPING` it expects). Spurious returns (a late wake, a signal) only make the consumer
//! look again.
//!
//! [`Waker::interrupt`] (anyone else: a command for the writer thread, shutdown) sets
//! `INTERRUPTED`, which the next or current sleep returns on, so a thread that waits for
//! datagrams can also serve a channel promptly. The ring's own pushes never interrupt.

use std::sync::atomic::{fence, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The consumer is awake (or not waiting for datagrams).
const IDLE: u32 = 0;
/// The consumer has announced it sleeps until a push or an interruption.
const SLEEPING: u32 = 1;
/// Someone asked the consumer to return from its (next) sleep.
const INTERRUPTED: u32 = 2;

/// Why [`WakeWord::sleep`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Wake {
    /// The condition held (before or after sleeping).
    Ready,
    /// [`Waker::interrupt`] was called.
    Interrupted,
    /// The timeout passed.
    TimedOut,
}

/// The futex word shared by the ring's consumer (the only sleeper), the receive thread and
/// any [`Waker`].
#[derive(Debug, Default)]
pub(crate) struct WakeWord {
    state: AtomicU32,
}

impl WakeWord {
    /// Sleeps until `ready()` holds, [`Waker::interrupt`] is called, or `timeout` passes.
    /// Only one thread may sleep on a word (the ring's consumer, which `&mut` guarantees).
    ///
    /// `ready` must read what the waking side writes before calling
    /// [`WakeWord::wake_if_sleeping`] (the ring's write index, the receiving flag).
    pub fn sleep(&self, timeout: Duration, ready: impl Fn() -> bool) -> Wake {
        // Read the clock only once a sleep is really needed (at 1x nearly every call sleeps,
        // but under backlog none does).
        let mut deadline: Option<Instant> = None;
        loop {
            if ready() {
                return Wake::Ready;
            }
            match self
                .state
                .compare_exchange(IDLE, SLEEPING, Ordering::SeqCst, Ordering::SeqCst)
            {
                Ok(_) => {}
                Err(INTERRUPTED) => {
                    self.state.store(IDLE, Ordering::SeqCst);
                    return Wake::Interrupted;
                }
                // SLEEPING: only this thread announces, and every sleep ends by taking the
                // word back to IDLE (or leaving an interruption): not reached, and harmless.
                Err(_) => {}
            }
            fence(Ordering::SeqCst);
            let now = Instant::now();
            let deadline = *deadline.get_or_insert(now + timeout);
            if ready() || now >= deadline {
                // Back to IDLE unless an interruption came meanwhile: that one stays for the
                // next sleep (returning Ready/TimedOut now is as prompt).
                let _ = self.state.compare_exchange(
                    SLEEPING,
                    IDLE,
                    Ordering::SeqCst,
                    Ordering::Relaxed,
                );
                return if now >= deadline && !ready() {
                    Wake::TimedOut
                } else {
                    Wake::Ready
                };
            }
            futex_wait(&self.state, SLEEPING, deadline - now);
            // Whoever woke this sleep set the word; a timeout or a signal left it SLEEPING.
            if self.state.swap(IDLE, Ordering::SeqCst) == INTERRUPTED {
                return Wake::Interrupted;
            }
        }
    }

    /// The receive thread, after publishing a push (or the end of receiving): wakes the
    /// consumer if it sleeps. While it does not, this is one fence and one load.
    #[inline]
    pub fn wake_if_sleeping(&self) {
        fence(Ordering::SeqCst);
        if self.state.load(Ordering::Relaxed) == SLEEPING
            && self
                .state
                .compare_exchange(SLEEPING, IDLE, Ordering::SeqCst, Ordering::Relaxed)
                .is_ok()
        {
            futex_wake(&self.state);
        }
    }

    /// Makes the current or next [`WakeWord::sleep`] return [`Wake::Interrupted`].
    pub fn interrupt(&self) {
        if self.state.swap(INTERRUPTED, Ordering::SeqCst) == SLEEPING {
            futex_wake(&self.state);
        }
    }
}

/// A handle that interrupts the LIDAR ring consumer's wait
/// ([`PacketConsumer::pop_timeout`](super::PacketConsumer::pop_timeout) returns `None`), so the
/// thread holding the consumer looks at whatever else it serves (commands, shutdown) at once
/// rather than at the end of its wait. Cheap to clone.
#[derive(Debug, Clone)]
pub struct Waker(pub(crate) Arc<WakeWord>);

impl Waker {
    /// Interrupts the consumer's current wait, or its next one if it is not waiting.
    pub fn interrupt(&self) {
        self.0.interrupt();
    }
}

/// `FUTEX_WAIT`: sleeps while `*word == expected`, up to `timeout`. Returns on a wake, the
/// timeout, a signal, or at once if the word differs; the caller looks at the word itself.
fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let timeout = libc::timespec {
        tv_sec: timeout.as_secs().min(i64::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: the word is a live, aligned u32 for the duration of the call; the timeout is a
    // valid relative timespec; the remaining arguments are unused by FUTEX_WAIT.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT | libc::FUTEX_PRIVATE_FLAG,
            expected,
            &timeout as *const libc::timespec,
            std::ptr::null::<u32>(),
            0u32,
        );
    }
}

/// `FUTEX_WAKE` of the one thread that may sleep on `word`.
fn futex_wake(word: &AtomicU32) {
    // SAFETY: the word is a live, aligned u32; FUTEX_WAKE only reads the address as a key.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
            1i32,
        );
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicU64;

    use super::*;

    #[test]
    fn a_sleep_with_nothing_to_wait_for_times_out() {
        let word = WakeWord::default();
        let t = Instant::now();
        assert_eq!(
            word.sleep(Duration::from_millis(20), || false),
            Wake::TimedOut
        );
        assert!(t.elapsed() >= Duration::from_millis(20));
    }

    #[test]
    fn an_interruption_before_the_sleep_is_kept_for_it() {
        let word = WakeWord::default();
        word.interrupt();
        assert_eq!(
            word.sleep(Duration::from_secs(10), || false),
            Wake::Interrupted
        );
        // Taken: the next sleep waits again.
        assert_eq!(
            word.sleep(Duration::from_millis(1), || false),
            Wake::TimedOut
        );
    }

    #[test]
    fn an_interruption_wakes_a_sleeper() {
        let word = Arc::new(WakeWord::default());
        let sleeper = {
            let word = word.clone();
            std::thread::spawn(move || word.sleep(Duration::from_secs(30), || false))
        };
        while word.state.load(Ordering::SeqCst) != SLEEPING {
            std::thread::yield_now();
        }
        word.interrupt();
        assert_eq!(sleeper.join().unwrap(), Wake::Interrupted);
    }

    /// The interleaving a lost wake-up needs: the wake comes after the sleep is announced but
    /// before the thread is in `futex_wait`. The wait must then return at once.
    #[test]
    fn a_wake_before_the_wait_makes_the_wait_return() {
        let word = WakeWord::default();
        word.state.store(SLEEPING, Ordering::SeqCst);
        word.wake_if_sleeping();
        assert_eq!(word.state.load(Ordering::SeqCst), IDLE);
        let t = Instant::now();
        futex_wait(&word.state, SLEEPING, Duration::from_secs(5));
        assert!(
            t.elapsed() < Duration::from_secs(4),
            "slept through the wake"
        );
    }

    /// The other interleaving: the push (and its wake call, which finds no sleeper) lands
    /// between the sleeper's first look and its announcement. The look after the
    /// announcement must see it. (The first call of `ready` plays the producer.)
    #[test]
    fn a_push_before_the_announcement_is_seen_by_the_second_look() {
        let word = WakeWord::default();
        let pushed = std::cell::Cell::new(false);
        let t = Instant::now();
        let wake = word.sleep(Duration::from_secs(5), || {
            if pushed.get() {
                return true;
            }
            pushed.set(true);
            word.wake_if_sleeping();
            false
        });
        assert_eq!(wake, Wake::Ready);
        assert!(
            t.elapsed() < Duration::from_secs(4),
            "slept through the push"
        );
    }

    /// A producer publishes a counter and wakes; the sleeper waits for each value in turn,
    /// so it is often just announcing its sleep as the value lands (a random pause before
    /// each publication moves that moment around). A lost wake-up shows as a sleep that
    /// runs to its timeout (seconds, where a round takes microseconds).
    #[test]
    fn no_wake_up_is_lost_between_a_producer_and_a_sleeper() {
        const ROUNDS: u64 = 100_000;
        let word = Arc::new(WakeWord::default());
        let published = Arc::new(AtomicU64::new(0));
        let consumed = Arc::new(AtomicU64::new(0));
        let producer = {
            let (word, published, consumed) = (word.clone(), published.clone(), consumed.clone());
            std::thread::spawn(move || {
                let mut jitter = 0x9e37_79b9_7f4a_7c15_u64;
                for i in 1..=ROUNDS {
                    while consumed.load(Ordering::Acquire) < i - 1 {
                        std::thread::yield_now();
                    }
                    jitter ^= jitter << 13;
                    jitter ^= jitter >> 7;
                    jitter ^= jitter << 17;
                    for _ in 0..jitter % 512 {
                        std::hint::spin_loop();
                    }
                    published.store(i, Ordering::Release);
                    word.wake_if_sleeping();
                }
            })
        };
        // A lost wake-up still ends Ready (the value is there at the timeout): it shows as a
        // sleep that lasted the whole timeout.
        let timeout = Duration::from_secs(2);
        for i in 1..=ROUNDS {
            let t = Instant::now();
            let wake = word.sleep(timeout, || published.load(Ordering::Acquire) >= i);
            assert_eq!(wake, Wake::Ready);
            assert!(t.elapsed() < timeout, "round {i}: a lost wake-up");
            consumed.store(i, Ordering::Release);
        }
        producer.join().unwrap();
        assert_eq!(published.load(Ordering::Acquire), ROUNDS);
    }
}
