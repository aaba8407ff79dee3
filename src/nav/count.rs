//! Counts and indices from reals: the one place a float becomes an integer. A sample count
//! is a rate × a duration, an index a time × a rate; Rust's `as` from a float saturates (NaN
//! and negatives to 0, beyond the type's range to its maximum), which is what such a count
//! wants — a longer flight than memory can hold is refused by the allocation, never wrapped.
//! Rounding (or flooring) is the caller's choice and stays visible at the call.

/// A non-negative real as a count or index (saturating; NaN is 0).
#[allow(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    reason = "saturation is the intended conversion (module doc)"
)]
pub fn to_usize(x: f64) -> usize {
    x as usize
}

/// A non-negative real as a 64-bit count (saturating; NaN is 0).
#[allow(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    reason = "saturation is the intended conversion (module doc)"
)]
pub fn to_u64(x: f64) -> u64 {
    x as u64
}

/// A real as a signed 64-bit integer (saturating; NaN is 0).
#[allow(
    clippy::cast_possible_truncation,
    reason = "saturation is the intended conversion (module doc)"
)]
pub fn to_i64(x: f64) -> i64 {
    x as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_saturate_instead_of_wrapping() {
        assert_eq!(to_usize(12.0), 12);
        assert_eq!(to_usize(-3.0), 0);
        assert_eq!(to_usize(f64::NAN), 0);
        assert_eq!(to_usize(1e300), usize::MAX);
        assert_eq!(to_u64(1e300), u64::MAX);
        assert_eq!(to_i64(-1e300), i64::MIN);
        assert_eq!(to_i64(f64::NAN), 0);
    }
}
