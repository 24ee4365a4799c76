//! Field checks shared by the typed messages (one place that decides what "valid" means).

use crate::error::MsgError;

/// Checks `values[..used]` are finite and inside `range` (inclusive), and `values[used..]` are zero.
pub(crate) fn floats(
    message: &'static str,
    field: &'static str,
    values: &[f32],
    used: usize,
    range: Option<(f32, f32)>,
    allowed: &'static str,
) -> Result<(), MsgError> {
    for (index, &value) in values.iter().enumerate().take(used) {
        let in_range = range.is_none_or(|(lo, hi)| (lo..=hi).contains(&value));
        if !value.is_finite() || !in_range {
            return Err(MsgError::BadFloat {
                message,
                field,
                index,
                value,
                allowed,
            });
        }
    }
    if values.iter().skip(used).any(|&v| v.to_bits() != 0) {
        return Err(MsgError::TrailingData {
            message,
            field,
            from: used,
        });
    }
    Ok(())
}

/// Checks one finite float.
pub(crate) fn finite(
    message: &'static str,
    field: &'static str,
    value: f32,
) -> Result<f32, MsgError> {
    floats(message, field, &[value], 1, None, "any finite value")?;
    Ok(value)
}

/// Checks an integer count field lies in `lo..=hi`.
pub(crate) fn count(
    message: &'static str,
    field: &'static str,
    value: usize,
    lo: usize,
    hi: usize,
    allowed: &'static str,
) -> Result<u8, MsgError> {
    if (lo..=hi).contains(&value) {
        // hi never exceeds u8::MAX for a wire count field
        u8::try_from(value).map_err(|_| out_of_range(message, field, value, allowed))
    } else {
        Err(out_of_range(message, field, value, allowed))
    }
}

pub(crate) fn out_of_range(
    message: &'static str,
    field: &'static str,
    value: impl std::fmt::Display,
    allowed: &'static str,
) -> MsgError {
    MsgError::OutOfRange {
        message,
        field,
        value: value.to_string(),
        allowed,
    }
}

/// Copies `values` into a zero-padded wire array; the caller has checked the length.
pub(crate) fn padded<const N: usize>(values: &[f32]) -> [f32; N] {
    let mut out = [0.0; N];
    for (slot, v) in out.iter_mut().zip(values) {
        *slot = *v;
    }
    out
}

/// A cell index (area row or column) on the wire: `-1000..=1000`.
pub(crate) fn cell(
    message: &'static str,
    field: &'static str,
    value: i16,
) -> Result<i16, MsgError> {
    if (-1000..=1000).contains(&value) {
        Ok(value)
    } else {
        Err(out_of_range(message, field, value, "-1000..=1000"))
    }
}
