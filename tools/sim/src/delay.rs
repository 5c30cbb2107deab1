//! A fixed-length delay line: a driver acts on what it perceived `reaction_delay` ago.

use std::collections::VecDeque;

/// What a following driver perceives about the vehicle in front of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perception {
    /// Bumper-to-bumper gap and the leader's speed; `None` = free road.
    pub leader: Option<(f64, f64)>,
}

/// Returns the sample pushed `len` pushes ago (the oldest one), starting pre-filled.
#[derive(Debug, Clone)]
pub struct DelayBuffer {
    buf: VecDeque<Perception>,
    len: usize,
}

impl DelayBuffer {
    /// A delay of `delay_steps` pushes, pre-filled with `initial`.
    pub fn new(delay_steps: usize, initial: Perception) -> Self {
        let mut buf = VecDeque::with_capacity(delay_steps + 1);
        for _ in 0..delay_steps {
            buf.push_back(initial);
        }
        DelayBuffer {
            buf,
            len: delay_steps,
        }
    }

    /// Push the current perception and get the delayed one.
    pub fn push(&mut self, now: Perception) -> Perception {
        self.buf.push_back(now);
        if self.buf.len() > self.len {
            self.buf.pop_front().unwrap_or(now)
        } else {
            now
        }
    }

    /// The delay in pushes.
    pub(crate) fn delay_steps(&self) -> usize {
        self.len
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_by_exactly_n_pushes() {
        let p = |x: f64| Perception {
            leader: Some((x, 0.0)),
        };
        let mut d = DelayBuffer::new(3, p(0.0));
        let out: Vec<f64> = (1..=6)
            .map(|i| d.push(p(i as f64)).leader.unwrap().0)
            .collect();
        assert_eq!(out, vec![0.0, 0.0, 0.0, 1.0, 2.0, 3.0]);
        let mut z = DelayBuffer::new(0, p(0.0));
        assert_eq!(z.push(p(5.0)).leader.unwrap().0, 5.0);
    }
}
