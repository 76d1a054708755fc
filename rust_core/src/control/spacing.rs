//! The spacing policy: constant time headway (paper eq. 20), shared by the controller and the
//! task's reward so that both mean the same "desired gap".

use serde::{Deserialize, Serialize};

use crate::error::{Interval, Result, check};

/// Desired gap `d0 + h vxs`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpacingPolicy {
    /// Time headway `h` [s] (2 s: the French legal minimum the paper cites).
    pub time_headway: f64,
    /// Standstill gap `d0` [m].
    pub standstill_gap: f64,
}

impl Default for SpacingPolicy {
    fn default() -> Self {
        Self { time_headway: 2.0, standstill_gap: 2.0 }
    }
}

impl SpacingPolicy {
    /// Checks the fields.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        check(prefix, "time_headway", self.time_headway, Interval::closed(0.1, 10.0))?;
        check(prefix, "standstill_gap", self.standstill_gap, Interval::closed(0.0, 50.0))
    }

    /// Desired gap [m] at follower speed `vxs` [m/s].
    #[inline]
    pub fn desired_gap(&self, vxs: f64) -> f64 {
        self.standstill_gap + self.time_headway * vxs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_desired_gap() {
        // Lane change: 2 m + 2 s * 16.66 m/s = 35.32 m.
        assert!((SpacingPolicy::default().desired_gap(16.66) - 35.32).abs() < 1e-12);
    }
}
