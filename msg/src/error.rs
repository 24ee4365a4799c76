//! Errors of the typed-message boundary.
//!
//! Frame-level problems (CRC, truncation, signatures) are [`crate::codec::FrameError`]; this file
//! holds what goes wrong when a well-formed MAVLink message is turned into (or built from) a typed
//! HMAAC message.

/// A typed HMAAC message could not be built from, or written to, its wire form.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MsgError {
    /// An integer field is outside the range the dialect allows.
    #[error("{message}.{field} = {value} is out of range (allowed: {allowed})")]
    OutOfRange {
        /// MAVLink message name, e.g. `HMAAC_OBSERVATION`.
        message: &'static str,
        /// Field name as in the XML.
        field: &'static str,
        /// The offending value.
        value: String,
        /// What the dialect allows.
        allowed: &'static str,
    },
    /// A float is NaN or infinite, or outside its documented range.
    #[error("{message}.{field}[{index}] = {value} is not allowed (allowed: {allowed})")]
    BadFloat {
        /// MAVLink message name.
        message: &'static str,
        /// Field name as in the XML.
        field: &'static str,
        /// Index inside an array field (0 for scalars).
        index: usize,
        /// The offending value.
        value: f32,
        /// What the dialect allows.
        allowed: &'static str,
    },
    /// Array entries past the used count are not zero, or a grid has bits set past its cells.
    #[error("{message}.{field}: data past the used length (from index {from}) must be zero")]
    TrailingData {
        /// MAVLink message name.
        message: &'static str,
        /// Field name as in the XML.
        field: &'static str,
        /// First index that must be zero.
        from: usize,
    },
    /// The message is a MAVLink message, but not one of the HMAAC messages.
    #[error("message id {message_id} is not an HMAAC message")]
    NotHmaac {
        /// Its MAVLink message id.
        message_id: u32,
    },
}
