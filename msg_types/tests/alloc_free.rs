//! Checks that `decode_into` and `LogReader::next_into` do not allocate once the target's
//! buffers are big enough (the daemon's hot path), using a counting global allocator that
//! counts only the measuring thread's allocations (libtest's own threads allocate now and
//! then while a slow test runs; they are not the code under test).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use msg_types::log::{LogEvent, LogReader, LogWriter};
use msg_types::sample::{Sample, SeededSampler};
use msg_types::{LcmMessage, PointCloud, SafetyState};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNT_HERE.try_with(|c| c.get()).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every method forwards its arguments unchanged to `System`, which upholds the
// `GlobalAlloc` contract; the counting in `note` neither allocates nor unwinds (an atomic add
// and a thread-local read that tolerates a destroyed slot via `try_with`).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: the caller upholds `alloc`'s contract for `l` (non-zero size), which is
        // exactly what `System.alloc` requires.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: as for `alloc`: the caller's `l` meets `System.alloc_zeroed`'s contract.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` was allocated by this allocator with `l`, i.e. by `System` (every
        // allocation is forwarded there), as `System.dealloc` requires.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note();
        // SAFETY: `p` came from `System` with layout `l` (all allocations are forwarded) and
        // the caller guarantees `n` is a valid non-zero size for `l`'s alignment.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCS.load(Ordering::Relaxed);
    COUNT_HERE.with(|c| c.set(true));
    f();
    COUNT_HERE.with(|c| c.set(false));
    ALLOCS.load(Ordering::Relaxed) - before
}

#[test]
fn decode_and_log_reading_reuse_buffers() {
    let big = PointCloud::sample(&mut SeededSampler::new(1).with_max_len(2000));
    let small = PointCloud::sample(&mut SeededSampler::new(2).with_max_len(10));
    let (big_b, small_b) = (big.encode(), small.encode());
    let mut target = PointCloud::default();
    target.decode_into(&big_b).unwrap();
    target.decode_into(&small_b).unwrap();
    // Now the capacity suffices for both: no allocation, whichever comes.
    let n = allocations(|| {
        for _ in 0..10 {
            target.decode_into(&small_b).unwrap();
            target.decode_into(&big_b).unwrap();
        }
    });
    assert_eq!(n, 0, "decode_into allocated");
    assert_eq!(target, big);

    let ss = SafetyState::sample(&mut SeededSampler::new(3).with_max_len(127));
    let ss_b = ss.encode();
    let mut ss_t = SafetyState::default();
    ss_t.decode_into(&ss_b).unwrap();
    assert_eq!(allocations(|| ss_t.decode_into(&ss_b).unwrap()), 0);

    // Encoding into a buffer with room does not allocate either.
    let mut out = Vec::with_capacity(big_b.len());
    assert_eq!(allocations(|| big.encode_into(&mut out)), 0);
    assert_eq!(out, big_b);

    // Log reading into a reused event, after warm-up.
    let mut w = LogWriter::new(Vec::new());
    for i in 0..50 {
        w.write_event(
            i,
            "SENSOR_POINTS",
            if i % 3 == 0 { &big_b } else { &small_b },
        )
        .unwrap();
    }
    let bytes = w.into_inner().unwrap();
    let mut r = LogReader::new(&bytes[..]);
    let mut ev = LogEvent::default();
    for _ in 0..4 {
        assert!(r.next_into(&mut ev).unwrap());
    }
    let n = allocations(|| while r.next_into(&mut ev).unwrap() {});
    // The reader's own buffer may grow while it reads ahead; events themselves reuse theirs.
    assert!(n <= 2, "{n} allocations while reading 46 events");
    assert_eq!(r.stats().events, 50);
}
