//! The core's one error type, and the range checks every parameter struct uses.

use std::fmt;

/// Everything that can go wrong in the core. Every variant is a user error (bad
/// input); the core never panics on input it was given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A numeric parameter lies outside its allowed range (non-finite values included).
    #[error("{field} = {value} is out of range; allowed: {allowed}")]
    OutOfRange {
        /// Dotted path of the field, e.g. `vehicle.mass`.
        field: String,
        /// The rejected value.
        value: f64,
        /// The allowed range, e.g. `(0, inf)` or `[-1, 1]`.
        allowed: String,
    },
    /// Two or more parameters that are each valid do not fit together.
    #[error("{field}: {reason}")]
    Inconsistent {
        /// Dotted path of the (first) field concerned.
        field: String,
        /// What does not fit.
        reason: String,
    },
    /// The configuration could not be read (unknown key, wrong type, malformed input).
    #[error("invalid configuration at {path}: {reason}")]
    Parse {
        /// Dotted path where reading failed (`.` for the top level).
        path: String,
        /// The reader's message.
        reason: String,
    },
    /// An action or command that is not finite.
    #[error("{field} must be finite, got {value}")]
    NonFiniteAction {
        /// Which component, e.g. `action[0] (torque)`.
        field: String,
        /// The rejected value.
        value: f64,
    },
    /// A buffer or batch of the wrong size.
    #[error("{field} has length {got}, expected {expected}")]
    Shape {
        /// What was passed.
        field: String,
        /// Its length.
        got: usize,
        /// The length required.
        expected: usize,
    },
    /// An operation that needs a state the object is not in (e.g. `step` before `reset`).
    #[error("{0}")]
    State(String),
    /// Recorded data that cannot be a car's trajectory.
    #[error("{}", data_message(file, trajectory, *row, column, reason))]
    Data {
        /// The file it came from (may be empty).
        file: String,
        /// The trajectory's id (empty for the set as a whole).
        trajectory: String,
        /// The file row, if one row is at fault.
        row: Option<u64>,
        /// The column(s) at fault (may be empty).
        column: String,
        /// What is wrong.
        reason: String,
    },
}

fn data_message(file: &str, trajectory: &str, row: Option<u64>, column: &str, reason: &str) -> String {
    let mut at = Vec::new();
    if !trajectory.is_empty() {
        at.push(format!("trajectory {trajectory:?}"));
    }
    if let Some(r) = row {
        at.push(format!("row {r}"));
    }
    if !column.is_empty() {
        at.push(format!("column {column}"));
    }
    let message = if at.is_empty() { reason.to_string() } else { format!("{}: {reason}", at.join(", ")) };
    if file.is_empty() { message } else { format!("{file}: {message}") }
}

/// Result with the core's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// A real interval with open or closed ends, used to state allowed ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    lo: f64,
    hi: f64,
    lo_closed: bool,
    hi_closed: bool,
}

impl Interval {
    /// `[lo, hi]`
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self { lo, hi, lo_closed: true, hi_closed: true }
    }
    /// `(lo, hi]`
    pub const fn open_closed(lo: f64, hi: f64) -> Self {
        Self { lo, hi, lo_closed: false, hi_closed: true }
    }
    /// `[lo, hi)`
    pub const fn closed_open(lo: f64, hi: f64) -> Self {
        Self { lo, hi, lo_closed: true, hi_closed: false }
    }
    /// `(0, inf)`: strictly positive and finite.
    pub const POSITIVE: Self = Self { lo: 0.0, hi: f64::INFINITY, lo_closed: false, hi_closed: false };
    /// `[0, inf)`: non-negative and finite.
    pub const NON_NEGATIVE: Self = Self { lo: 0.0, hi: f64::INFINITY, lo_closed: true, hi_closed: false };
    /// `(-inf, inf)`: any finite value.
    pub const FINITE: Self = Self { lo: f64::NEG_INFINITY, hi: f64::INFINITY, lo_closed: false, hi_closed: false };

    /// Whether `v` is finite and inside the interval.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && (if self.lo_closed { v >= self.lo } else { v > self.lo })
            && (if self.hi_closed { v <= self.hi } else { v < self.hi })
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let end = |v: f64| if v.is_infinite() { if v > 0.0 { "inf".into() } else { "-inf".into() } } else { format!("{v}") };
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_closed { '[' } else { '(' },
            end(self.lo),
            end(self.hi),
            if self.hi_closed { ']' } else { ')' }
        )
    }
}

/// Checks `value` against `allowed`; the error names `prefix.name` (formatted only then: pass an
/// indexed name as `format_args!`, not `&format!`, which would build it for every value checked).
pub fn check(prefix: &str, name: impl fmt::Display, value: f64, allowed: Interval) -> Result<()> {
    if allowed.contains(value) {
        Ok(())
    } else {
        Err(Error::OutOfRange { field: join(prefix, name), value, allowed: allowed.to_string() })
    }
}

/// An [`Error::Inconsistent`] naming `prefix.name`.
pub fn inconsistent(prefix: &str, name: &str, reason: impl Into<String>) -> Error {
    Error::Inconsistent { field: join(prefix, name), reason: reason.into() }
}

/// `prefix.name`, or `name` alone at the top level.
pub fn join(prefix: &str, name: impl fmt::Display) -> String {
    if prefix.is_empty() { name.to_string() } else { format!("{prefix}.{name}") }
}

/// Reads a boolean only from a boolean (`#[serde(deserialize_with = "strict_bool")]`): readers
/// that coerce by truthiness (Python's, where `"no"` is true) would otherwise accept anything.
pub fn strict_bool<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<bool, D::Error> {
    struct Strict;
    impl serde::de::Visitor<'_> for Strict {
        type Value = bool;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("true or false")
        }
        fn visit_bool<E: serde::de::Error>(self, v: bool) -> std::result::Result<bool, E> {
            Ok(v)
        }
    }
    d.deserialize_any(Strict)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interval_display_and_membership() {
        assert_eq!(Interval::POSITIVE.to_string(), "(0, inf)");
        assert_eq!(Interval::closed(-1.0, 1.0).to_string(), "[-1, 1]");
        assert!(!Interval::POSITIVE.contains(0.0));
        assert!(Interval::NON_NEGATIVE.contains(0.0));
        assert!(!Interval::FINITE.contains(f64::NAN));
        assert!(!Interval::FINITE.contains(f64::INFINITY));
        assert!(Interval::closed_open(0.0, 1.0).contains(0.0));
        assert!(!Interval::closed_open(0.0, 1.0).contains(1.0));
    }

    #[test]
    fn check_names_the_field_and_range() {
        let e = check("vehicle", "mass", -3.0, Interval::POSITIVE).unwrap_err();
        assert_eq!(e.to_string(), "vehicle.mass = -3 is out of range; allowed: (0, inf)");
        let e = check("", "dt", f64::NAN, Interval::POSITIVE).unwrap_err();
        assert_eq!(e.to_string(), "dt = NaN is out of range; allowed: (0, inf)");
    }
}
