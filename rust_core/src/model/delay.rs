//! One transport delay, shared by the sensors, the actuators and (in platoons) V2V: a ring
//! buffer of the last `n` samples pushed at a fixed rate, so that each push returns the sample
//! pushed `n` pushes earlier. Allocated once, when an episode starts; stepping never allocates.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A delay of a whole number of samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DelayLine<T> {
    buf: Vec<T>,
    head: usize,
}

impl<T: Copy> DelayLine<T> {
    /// A delay of `steps` pushes, holding `initial` until the first real sample comes out.
    pub fn new(steps: usize, initial: T) -> Self {
        Self { buf: vec![initial; steps], head: 0 }
    }

    /// Samples in a delay of `delay` seconds at `rate` Hz (rounded to the nearest sample).
    pub fn steps(delay: f64, rate: f64) -> usize {
        (delay * rate).round().max(0.0) as usize
    }

    /// The delay in samples.
    #[allow(clippy::len_without_is_empty)] // a delay, not a container
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Pushes `x`; returns the sample pushed `len()` pushes ago (`x` itself for a zero delay).
    #[inline]
    pub fn push(&mut self, x: T) -> T {
        let Some(slot) = self.buf.get_mut(self.head) else { return x };
        let out = std::mem::replace(slot, x);
        self.head += 1;
        if self.head == self.buf.len() {
            self.head = 0;
        }
        out
    }

    /// Asks the CPU to bring the slots of the next `pushes` pushes into its cache, without
    /// waiting for them. A line is read again only `len()` pushes after it was written, and in a
    /// batch of a thousand envs everything else of the other envs passes through the cache in
    /// between: each push's slot was a miss to memory (three fifths of a noisy sensor suite's
    /// time and a sixth of the lane physics' with a dead time, sampled on a batch of 1024 with
    /// every robustness option). Issued at a control period's start for its physics steps, the
    /// misses overlap instead of stalling one by one. Changes nothing but the timing; a no-op
    /// where the target has no prefetch hint (x86-64 has one).
    #[inline]
    pub fn prefetch(&self, pushes: usize) {
        let n = self.buf.len();
        if n == 0 {
            return;
        }
        let first = pushes.min(n - self.head);
        prefetch_slots(&self.buf[self.head..self.head + first]);
        prefetch_slots(&self.buf[..(pushes - first).min(self.head)]);
    }

    /// The samples still in the line, oldest first.
    pub fn pending(&self) -> impl Iterator<Item = &T> {
        self.buf[self.head..].iter().chain(&self.buf[..self.head])
    }

    /// Forgets the history: every stored sample becomes `x`.
    pub fn fill(&mut self, x: T) {
        self.buf.fill(x);
    }

    /// Checks a restored line (its read position must lie inside it).
    pub fn validate(&self, field: &str) -> Result<()> {
        if self.head >= self.buf.len().max(1) {
            return Err(Error::State(format!("{field}: read position {} outside a delay of {} samples", self.head, self.buf.len())));
        }
        Ok(())
    }
}

/// Prefetches the cache lines that hold `slots`.
#[inline]
fn prefetch_slots<T>(slots: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        const LINE: usize = 64;
        let bytes = std::mem::size_of_val(slots);
        if bytes == 0 {
            return;
        }
        let start = slots.as_ptr().cast::<i8>();
        // Every line from the first slot's to the last byte's (a slot may straddle two lines).
        let (first, last) = (start as usize / LINE, (start as usize + bytes - 1) / LINE);
        for line in 0..=last - first {
            // SAFETY: a prefetch is a hint that never faults nor reads into the program; the
            // address is inside (or at the line of) `slots` anyway.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(line * LINE)) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = slots;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_by_exactly_n_samples() {
        let mut d = DelayLine::new(3, -1.0);
        let out: Vec<f64> = (0..8).map(|k| d.push(k as f64)).collect();
        assert_eq!(out, [-1.0, -1.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        let mut zero = DelayLine::new(0, 0.0);
        assert_eq!(zero.push(7.0), 7.0);
        assert_eq!(DelayLine::<f64>::steps(0.1, 1000.0), 100);
        assert_eq!(DelayLine::<f64>::steps(0.0004, 1000.0), 0);
    }

    #[test]
    fn a_prefetch_changes_nothing_wherever_the_read_position_is() {
        // Ahead of fewer, as many and more pushes than the line holds, from every read position
        // (the slots wrap around the end), and on a line of no delay.
        for len in [0, 1, 3, 10, 100] {
            let (mut fetched, mut plain) = (DelayLine::new(len, -1.0), DelayLine::new(len, -1.0));
            for k in 0..3 * len + 5 {
                for ahead in [0, 1, len.saturating_sub(1), len, len + 1, 2 * len + 3] {
                    fetched.prefetch(ahead);
                }
                assert_eq!(fetched.push(k as f64), plain.push(k as f64), "delay of {len}, push {k}");
                assert_eq!(fetched, plain);
            }
        }
    }

    #[test]
    fn a_corrupted_read_position_is_an_error() {
        let mut d = DelayLine::new(2, 0.0);
        d.validate("x").unwrap();
        d.head = 2;
        assert!(d.validate("sensors.lidar").unwrap_err().to_string().contains("sensors.lidar"));
        DelayLine::new(0, 0.0).validate("x").unwrap();
    }
}
