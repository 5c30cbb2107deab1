//! The tick clock: one time base (µs since the epoch) for tick times, receive stamps and deadlines,
//! either real ([`MonotonicClock`]) or moved by tests and replay ([`MockClock`]).

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::run::StopSignal;

/// A source of tick time that can also wait for an absolute deadline.
pub trait Clock: Send + Sync {
    /// Now, µs since the epoch, on this clock's monotonic time base.
    fn now_us(&self) -> i64;
    /// Block until `deadline_us` (same base) has passed; returns at once if it already has.
    fn sleep_until_us(&self, deadline_us: i64);
    /// [`Clock::sleep_until_us`], cut short by a stop request; true if a stop was requested.
    fn sleep_until_us_or_stop(&self, deadline_us: i64, stop: &StopSignal) -> bool {
        if stop.is_requested() {
            return true;
        }
        self.sleep_until_us(deadline_us);
        stop.is_requested()
    }
    /// Wait until `deadline_us` without giving up the CPU (the last stretch before a tick, so
    /// the tick starts without a scheduler wake-up). Clocks that cannot spin sleep instead.
    fn spin_until_us(&self, deadline_us: i64) {
        self.sleep_until_us(deadline_us);
    }
}

/// The last stretch before a deadline that [`MonotonicClock`] sleeps with
/// `clock_nanosleep(TIMER_ABSTIME)` (precise); before it, it waits on the stop signal.
pub const FINE_SLEEP_US: i64 = 2_000;

/// Real clock: CLOCK_MONOTONIC, offset to the epoch at construction.
///
/// Anchored to the epoch once at start, it never jumps with wall-clock adjustments, and it sleeps
/// on absolute CLOCK_MONOTONIC deadlines (`clock_nanosleep(TIMER_ABSTIME)`, no drift); the tick
/// loop can busy-wait the last stretch before a deadline on it (`spin_until_us`,
/// `tick.spin_lead_ms`).
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    /// epoch_us - monotonic_us at construction.
    offset_us: i64,
}

fn read_clock_us(id: libc::clockid_t) -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; both clock ids exist on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec * 1_000_000 + ts.tv_nsec / 1_000
}

impl MonotonicClock {
    /// Anchor the monotonic clock to the current wall-clock time.
    pub fn new() -> Self {
        let mono = read_clock_us(libc::CLOCK_MONOTONIC);
        let wall = read_clock_us(libc::CLOCK_REALTIME);
        Self {
            offset_us: wall - mono,
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_us(&self) -> i64 {
        read_clock_us(libc::CLOCK_MONOTONIC) + self.offset_us
    }

    fn sleep_until_us(&self, deadline_us: i64) {
        let mono_us = deadline_us - self.offset_us;
        let ts = libc::timespec {
            tv_sec: mono_us.div_euclid(1_000_000),
            tv_nsec: mono_us.rem_euclid(1_000_000) * 1_000,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            // EINTR: a signal arrived; the deadline is absolute, so just sleep again.
            if rc != libc::EINTR {
                return;
            }
        }
    }

    /// Busy-waits on CLOCK_MONOTONIC (`clock_gettime` through the vDSO, no system call).
    fn spin_until_us(&self, deadline_us: i64) {
        while self.now_us() < deadline_us {
            std::hint::spin_loop();
        }
    }

    /// Waits on `stop` until `FINE_SLEEP_US` before the deadline (a stop wakes it at once),
    /// then sleeps the rest on the absolute deadline, so wake-up precision is unchanged.
    fn sleep_until_us_or_stop(&self, deadline_us: i64, stop: &StopSignal) -> bool {
        let coarse_us = deadline_us - FINE_SLEEP_US;
        let now = self.now_us();
        if now < coarse_us && stop.wait_for(Duration::from_micros((coarse_us - now) as u64)) {
            return true;
        }
        if stop.is_requested() {
            return true;
        }
        self.sleep_until_us(deadline_us);
        stop.is_requested()
    }
}

/// Test and replay clock: time moves only when told to.
///
/// Advanced by tests and by the replay driver: sleeping on it jumps straight to the deadline,
/// nothing ever waits.
#[derive(Debug, Clone, Default)]
pub struct MockClock {
    now_us: Arc<AtomicI64>,
}

impl MockClock {
    /// A mock clock at `start_us`.
    pub fn new(start_us: i64) -> Self {
        Self {
            now_us: Arc::new(AtomicI64::new(start_us)),
        }
    }

    /// Set the time (may go anywhere; the scheduler copes with it).
    pub fn set_us(&self, now_us: i64) {
        self.now_us.store(now_us, Ordering::SeqCst);
    }

    /// Move the time forward by `delta_us`.
    pub fn advance_us(&self, delta_us: i64) {
        self.now_us.fetch_add(delta_us, Ordering::SeqCst);
    }
}

impl Clock for MockClock {
    fn now_us(&self) -> i64 {
        self.now_us.load(Ordering::SeqCst)
    }

    fn sleep_until_us(&self, deadline_us: i64) {
        self.now_us.fetch_max(deadline_us, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_is_near_the_wall_clock_and_sleeps_to_absolute_deadlines() {
        let c = MonotonicClock::new();
        let wall = read_clock_us(libc::CLOCK_REALTIME);
        assert!((c.now_us() - wall).abs() < 100_000);
        let deadline = c.now_us() + 5_000;
        c.sleep_until_us(deadline);
        let after = c.now_us();
        assert!(after >= deadline, "woke {} µs early", deadline - after);
        // A deadline in the past returns at once.
        let t0 = c.now_us();
        c.sleep_until_us(t0 - 1_000_000);
        assert!(c.now_us() - t0 < 50_000);
    }

    #[test]
    fn spinning_returns_at_or_after_the_deadline_and_at_once_for_a_past_one() {
        let c = MonotonicClock::new();
        let deadline = c.now_us() + 2_000;
        c.spin_until_us(deadline);
        assert!(c.now_us() >= deadline);
        let t0 = c.now_us();
        c.spin_until_us(t0 - 1_000_000);
        assert!(c.now_us() - t0 < 50_000);
        // A mock clock cannot spin: it jumps, like its sleep.
        let m = MockClock::new(1_000);
        m.spin_until_us(4_000);
        assert_eq!(m.now_us(), 4_000);
    }

    #[test]
    fn mock_clock_jumps_to_deadlines_and_never_goes_back_when_sleeping() {
        let c = MockClock::new(1_000);
        c.sleep_until_us(5_000);
        assert_eq!(c.now_us(), 5_000);
        c.sleep_until_us(2_000);
        assert_eq!(c.now_us(), 5_000);
        c.advance_us(10);
        assert_eq!(c.now_us(), 5_010);
    }
}
