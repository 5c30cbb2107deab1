//! Point-cloud buffers handed back from the tick to the decoder ([`CloudRecycler`] →
//! [`CloudPool`]), so that neither thread allocates or frees a cloud per message.

use crossbeam_channel::{Receiver, Sender};
use msg_types::PointCloud;

/// Buffers the pool keeps at most.
pub const POOL_CAPACITY: usize = 4;

/// The decoder's side: where its next cloud buffer comes from.
///
/// A decoded cloud is a boxed `point_cloud_t` with five arrays (2.6 MB at 131,072 points);
/// allocating one per message and freeing the replaced one on the tick thread would put
/// `mmap`/`munmap` and page faults on both threads. Instead the latch gives every cloud it no
/// longer holds (replaced, stale, future or dropped) to a [`CloudRecycler`], and the decoder takes
/// its next buffer from here; `decode_into` overwrites every field, so a recycled buffer decodes to
/// the same message as a fresh one. The pool is bounded: beyond `POOL_CAPACITY` buffers waiting,
/// a given-back cloud is simply dropped, so it holds at most that many clouds of at most
/// `tick.max_points_per_cloud` points.
#[derive(Debug, Clone)]
pub struct CloudPool {
    rx: Receiver<Box<PointCloud>>,
    recycler: CloudRecycler,
}

impl Default for CloudPool {
    fn default() -> Self {
        let (tx, rx) = crossbeam_channel::bounded(POOL_CAPACITY);
        Self {
            rx,
            recycler: CloudRecycler { tx },
        }
    }
}

impl CloudPool {
    /// A buffer: a given-back cloud if one waits, else a new empty one.
    pub fn take(&self) -> Box<PointCloud> {
        self.rx.try_recv().unwrap_or_default()
    }

    /// Give a buffer back (the decoder's own failed decodes); dropped if the pool is full.
    pub fn give_back(&self, cloud: Box<PointCloud>) {
        self.recycler.give(cloud);
    }

    /// The handle that gives buffers back to this pool.
    pub fn recycler(&self) -> CloudRecycler {
        self.recycler.clone()
    }

    /// Buffers waiting now.
    pub fn len(&self) -> usize {
        self.rx.len()
    }

    /// True when no buffer waits.
    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }
}

/// The tick's side: gives clouds it no longer needs back to the decoder's pool.
#[derive(Debug, Clone)]
pub struct CloudRecycler {
    tx: Sender<Box<PointCloud>>,
}

impl CloudRecycler {
    /// Give `cloud` back; dropped here if the pool is full (never blocks).
    pub fn give(&self, cloud: Box<PointCloud>) {
        let _ = self.tx.try_send(cloud);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn given_back_buffers_are_reused_and_the_pool_is_bounded() {
        let pool = CloudPool::default();
        let r = pool.recycler();
        let mut c = Box::<PointCloud>::default();
        c.x = Vec::with_capacity(1000);
        let ptr = c.x.as_ptr();
        r.give(c);
        let again = pool.take();
        assert_eq!(again.x.as_ptr(), ptr, "the same buffer comes back");
        assert!(pool.take().x.capacity() == 0, "then a fresh one");
        for _ in 0..POOL_CAPACITY + 3 {
            r.give(Box::default());
        }
        assert_eq!(pool.len(), POOL_CAPACITY);
    }
}
