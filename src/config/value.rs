//! The checks of a single number, in one place: "a finite number > 0", "finite and in this
//! range". The predicates ([`positive_finite`], [`non_negative_finite`], [`finite_in`]) serve a
//! command line's options as well as a scenario's fields; the field checks below them say which
//! field of the scenario is at fault, with its value and the reason (an `Invalid`).

use std::fmt;
use std::ops::RangeBounds;

/// `value` when it is a finite number > 0.
pub fn positive_finite(value: f64) -> Option<f64> {
    finite_in(
        value,
        (std::ops::Bound::Excluded(0.0), std::ops::Bound::Unbounded),
    )
}

/// `value` when it is a finite number >= 0.
pub fn non_negative_finite(value: f64) -> Option<f64> {
    finite_in(value, 0.0..)
}

/// `value` when it is finite and in `range` (`0.0..=1.0`; an open end as a pair of bounds:
/// `(Bound::Excluded(0.0), Bound::Included(1.0))` for (0, 1]).
pub fn finite_in(value: f64, range: impl RangeBounds<f64>) -> Option<f64> {
    (value.is_finite() && range.contains(&value)).then_some(value)
}

/// A field of the scenario whose value is not allowed, and why.
pub(super) struct Invalid {
    pub(super) field: String,
    pub(super) value: String,
    pub(super) reason: String,
}

/// `Ok` when `ok`, else the field, its value as shown and the reason.
pub(super) fn check(
    field: &str,
    value: impl fmt::Display,
    ok: bool,
    reason: &str,
) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err(Invalid {
            field: field.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        })
    }
}

/// A finite number > 0.
pub(super) fn positive(field: &str, value: f64) -> Result<(), Invalid> {
    check(
        field,
        value,
        positive_finite(value).is_some(),
        "must be a finite number > 0",
    )
}

/// A finite number >= 0.
pub(super) fn non_negative(field: &str, value: f64) -> Result<(), Invalid> {
    check(
        field,
        value,
        non_negative_finite(value).is_some(),
        "must be a finite number >= 0",
    )
}

/// A finite number in (0, max].
pub(super) fn at_most(field: &str, value: f64, max: f64) -> Result<(), Invalid> {
    positive(field, value)?;
    check(
        field,
        Number(value),
        value <= max,
        &format!("must be at most {max}"),
    )
}

/// A finite number of seconds in (0, max].
pub(super) fn seconds_at_most(field: &str, value: f64, max: f64) -> Result<(), Invalid> {
    positive(field, value)?;
    check(
        field,
        value,
        value <= max,
        &format!("must be at most {max} s"),
    )
}

/// A finite number in `range`, else `reason`.
pub(super) fn in_range(
    field: &str,
    value: f64,
    range: impl RangeBounds<f64>,
    reason: &str,
) -> Result<(), Invalid> {
    check(field, value, finite_in(value, range).is_some(), reason)
}

/// A count of 1 to 1024 (the neurons of a hidden layer).
pub(super) fn count(field: &str, value: usize) -> Result<(), Invalid> {
    check(
        field,
        value,
        (1..=1024).contains(&value),
        "must be between 1 and 1024",
    )
}

/// A number as an error shows it: in exponent form when the digits would run long (1e308).
pub(super) struct Number(pub(super) f64);

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let magnitude = self.0.abs();
        if magnitude >= 1e15 || (magnitude > 0.0 && magnitude < 1e-6) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ops::Bound::{Excluded, Included};

    #[test]
    fn only_finite_numbers_in_range_pass() {
        assert_eq!(positive_finite(0.01), Some(0.01));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(positive_finite(bad), None, "{bad}");
        }
        assert_eq!(non_negative_finite(0.0), Some(0.0));
        assert_eq!(non_negative_finite(f64::INFINITY), None);
        let unit = (Excluded(0.0), Included(1.0));
        assert_eq!(finite_in(1.0, unit), Some(1.0));
        assert_eq!(finite_in(0.0, unit), None);
        assert_eq!(finite_in(f64::INFINITY, 1.0..), None);
    }
}
