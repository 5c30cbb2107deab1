//! Fixed-rate schedule on absolute deadlines ([`Schedule`]): tick k is due at
//! `start_us + k · period_us`, always.

use crate::run::Clock;
use crate::run::StopSignal;

/// When one tick starts, as decided by [`Schedule::wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickStart {
    /// Tick number on the grid (gaps where slots were missed).
    pub tick: i64,
    /// Scheduled start, µs: the tick time every stage sees.
    pub scheduled_us: i64,
    /// Actual wake-up, µs: telemetry only (jitter).
    pub actual_us: i64,
    /// Slots missed just before this tick.
    pub missed: u64,
}

/// Absolute-deadline tick schedule.
///
/// A tick that starts more than `late_threshold_us` after its deadline is a deadline miss; a slot
/// that has ended before its tick could start is skipped and also counted as a miss. The schedule
/// never slips: late ticks are not bunched up and the next deadline stays on the grid.
#[derive(Debug, Clone)]
pub struct Schedule {
    start_us: i64,
    period_us: i64,
    late_threshold_us: i64,
    next_tick: i64,
    misses: u64,
}

impl Schedule {
    /// Tick `first_tick` at `start_us`, then one every `period_us` (clamped to ≥ 1 µs; the config
    /// validation rejects non-positive rates before this).
    pub fn new(start_us: i64, period_us: i64, first_tick: i64, late_threshold_us: i64) -> Self {
        let period_us = period_us.max(1);
        Self {
            start_us: start_us - first_tick * period_us,
            period_us,
            late_threshold_us: late_threshold_us.max(0),
            next_tick: first_tick,
            misses: 0,
        }
    }

    /// Deadline of tick `k`.
    pub fn deadline_us(&self, tick: i64) -> i64 {
        self.start_us + tick * self.period_us
    }

    /// Deadline of the next tick.
    pub fn next_deadline_us(&self) -> i64 {
        self.deadline_us(self.next_tick)
    }

    /// Move the next tick forward to the first grid slot at or after `time_us` (replay skips
    /// long gaps in a log this way; skipped slots are not misses). Never moves backwards.
    pub fn skip_to(&mut self, time_us: i64) {
        let k = (time_us - self.start_us + self.period_us - 1).div_euclid(self.period_us);
        self.next_tick = self.next_tick.max(k);
    }

    /// Total deadline misses so far.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// Sleep until the next tick is due and claim it. If its whole slot has already passed, skip
    /// to the latest slot that has started, counting each skipped slot as a miss; the claimed
    /// tick is a miss too if it starts more than the late threshold after its deadline.
    pub fn wait(&mut self, clock: &dyn Clock) -> TickStart {
        self.wait_with(clock, |deadline| {
            clock.sleep_until_us(deadline);
            false
        })
        .expect("a plain sleep is never stopped")
    }

    /// [`Schedule::wait`], unless `stop` is requested before the tick starts (then `None`, and
    /// the schedule is left as it was).
    pub fn wait_or_stop(&mut self, clock: &dyn Clock, stop: &StopSignal) -> Option<TickStart> {
        if stop.is_requested() {
            return None;
        }
        self.wait_with(clock, |deadline| {
            clock.sleep_until_us_or_stop(deadline, stop)
        })
    }

    /// The schedule logic; `sleep(deadline)` blocks until the deadline and returns true if the
    /// wait was cut short by a stop request.
    fn wait_with(
        &mut self,
        clock: &dyn Clock,
        sleep: impl FnOnce(i64) -> bool,
    ) -> Option<TickStart> {
        let mut deadline = self.next_deadline_us();
        let mut now = clock.now_us();
        let mut missed = 0;
        if now >= deadline + self.period_us {
            let behind = (now - deadline) / self.period_us;
            missed = behind as u64;
            self.next_tick += behind;
            deadline = self.next_deadline_us();
        } else if now < deadline {
            if sleep(deadline) {
                return None;
            }
            now = clock.now_us();
        }
        if now - deadline > self.late_threshold_us {
            missed += 1;
        }
        self.misses += missed;
        let tick = self.next_tick;
        self.next_tick += 1;
        Some(TickStart {
            tick,
            scheduled_us: deadline,
            actual_us: now,
            missed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::MockClock;

    #[test]
    fn ticks_stay_on_the_grid_without_drift() {
        let clock = MockClock::new(1_000_000);
        let mut s = Schedule::new(1_000_000, 50_000, 0, 10_000);
        for k in 0..1000 {
            let t = s.wait(&clock);
            assert_eq!(t.tick, k);
            assert_eq!(t.scheduled_us, 1_000_000 + k * 50_000);
            // Work takes 3 ms every tick: the grid must not move.
            clock.advance_us(3_000);
        }
        assert_eq!(s.misses(), 0);
    }

    #[test]
    fn a_late_tick_runs_late_but_the_next_stays_on_schedule() {
        let clock = MockClock::new(0);
        let mut s = Schedule::new(0, 50_000, 0, 10_000);
        s.wait(&clock);
        clock.advance_us(55_000); // tick 1 due at 50 ms starts at 55 ms: within the threshold
        let t = s.wait(&clock);
        assert_eq!(
            (t.tick, t.scheduled_us, t.actual_us, t.missed),
            (1, 50_000, 55_000, 0)
        );
        clock.advance_us(70_000); // tick 2 due at 100 ms starts at 125 ms: late, still in its slot
        let t = s.wait(&clock);
        assert_eq!(
            (t.tick, t.scheduled_us, t.actual_us, t.missed),
            (2, 100_000, 125_000, 1)
        );
        let t = s.wait(&clock);
        assert_eq!((t.tick, t.scheduled_us, t.missed), (3, 150_000, 0));
        assert_eq!(s.misses(), 1);
    }

    #[test]
    fn whole_missed_slots_are_skipped_and_counted() {
        let clock = MockClock::new(0);
        let mut s = Schedule::new(0, 50_000, 0, 10_000);
        s.wait(&clock);
        clock.set_us(230_000); // ticks 1, 2, 3 skipped; tick 4 (200 ms) starts 30 ms late
        let t = s.wait(&clock);
        assert_eq!((t.tick, t.scheduled_us, t.missed), (4, 200_000, 4));
        assert_eq!(s.misses(), 4);
        assert_eq!(s.wait(&clock).scheduled_us, 250_000);
    }

    #[test]
    fn skip_to_lands_on_the_grid_and_never_goes_back() {
        let clock = MockClock::new(0);
        let mut s = Schedule::new(0, 50_000, 0, 10_000);
        s.skip_to(1_000_001);
        assert_eq!(s.next_deadline_us(), 1_050_000);
        s.skip_to(10);
        assert_eq!(s.next_deadline_us(), 1_050_000);
        assert_eq!(s.wait(&clock).tick, 21);
        assert_eq!(s.misses(), 0);
    }

    #[test]
    fn first_tick_number_offsets_the_grid() {
        let clock = MockClock::new(0);
        let mut s = Schedule::new(500_000, 50_000, 10, 10_000);
        let t = s.wait(&clock);
        assert_eq!((t.tick, t.scheduled_us), (10, 500_000));
    }

    #[test]
    fn a_stop_request_ends_the_wait_and_leaves_the_schedule_alone() {
        let clock = MockClock::new(0);
        let stop = StopSignal::new();
        let mut s = Schedule::new(0, 50_000, 0, 10_000);
        assert_eq!(s.wait_or_stop(&clock, &stop).map(|t| t.tick), Some(0));
        assert_eq!(s.wait_or_stop(&clock, &stop).map(|t| t.tick), Some(1));
        stop.request();
        assert_eq!(s.wait_or_stop(&clock, &stop), None);
        assert_eq!(s.next_deadline_us(), 100_000);
        assert_eq!(s.misses(), 0);
    }

    #[test]
    fn the_real_clock_wakes_on_a_stop_long_before_a_far_deadline() {
        let clock = crate::run::MonotonicClock::new();
        let stop = std::sync::Arc::new(StopSignal::new());
        let s = stop.clone();
        let requester = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(10));
            s.request();
        });
        let far = clock.now_us() + 60_000_000;
        assert!(clock.sleep_until_us_or_stop(far, &stop));
        assert!(
            clock.now_us() < far - 30_000_000,
            "slept towards the deadline"
        );
        requester.join().unwrap();
    }
}
