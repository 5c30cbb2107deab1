//! The stop request ([`StopSignal`]) shared by the signal handler, the tick thread and the receive
//! thread.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// Set once by whoever wants the run to end; never cleared.
///
/// A flag that threads poll between messages, plus a condition variable the tick thread sleeps on,
/// so that SIGINT/SIGTERM wakes a tick that is waiting for its deadline at once instead of at the
/// end of the period. `ctrlc` runs its handler on an ordinary thread, so notifying the condition
/// variable from it is sound.
#[derive(Debug, Default)]
pub struct StopSignal {
    requested: AtomicBool,
    lock: Mutex<()>,
    wake: Condvar,
}

impl StopSignal {
    /// Not requested.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask every loop to end, and wake the sleepers.
    pub fn request(&self) {
        self.requested.store(true, Ordering::SeqCst);
        // The lock orders the store against a sleeper that has checked the flag but not yet
        // started waiting: it cannot miss the notification.
        let _g = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        self.wake.notify_all();
    }

    /// Whether a stop has been requested.
    pub fn is_requested(&self) -> bool {
        self.requested.load(Ordering::SeqCst)
    }

    /// Sleep until `deadline` or a stop request, whichever comes first; true if stopped.
    pub fn wait_until(&self, deadline: Instant) -> bool {
        let mut g = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if self.is_requested() {
                return true;
            }
            let now = Instant::now();
            if now >= deadline {
                return false;
            }
            g = self
                .wake
                .wait_timeout(g, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// [`StopSignal::wait_until`] for `timeout` from now.
    pub fn wait_for(&self, timeout: Duration) -> bool {
        self.wait_until(Instant::now() + timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_request_wakes_a_sleeper_long_before_its_deadline() {
        let stop = Arc::new(StopSignal::new());
        let s = stop.clone();
        let sleeper = std::thread::spawn(move || {
            let t = Instant::now();
            let stopped = s.wait_for(Duration::from_secs(30));
            (stopped, t.elapsed())
        });
        std::thread::sleep(Duration::from_millis(20));
        stop.request();
        let (stopped, took) = sleeper.join().unwrap();
        assert!(stopped);
        assert!(took < Duration::from_secs(10), "woke after {took:?}");
        assert!(stop.is_requested());
    }

    #[test]
    fn without_a_request_the_wait_runs_to_its_deadline() {
        let stop = StopSignal::new();
        let t = Instant::now();
        assert!(!stop.wait_for(Duration::from_millis(15)));
        assert!(t.elapsed() >= Duration::from_millis(15));
        stop.request();
        assert!(stop.wait_for(Duration::from_secs(30)));
    }
}
