//! Typed decode and encode errors. Every failure of [`crate::decode`] maps to one
//! of these; none of them panics.

/// Why a frame was rejected or could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// Fewer bytes than the fixed header plus tag.
    Truncated,
    /// The protocol version byte is not [`crate::PROTOCOL_VERSION`].
    BadVersion(u8),
    /// The kind byte names no message (or, from
    /// [`crate::envelope::decode_transition`], not a transition).
    BadKind(u8),
    /// The frame belongs to another run.
    WrongRun,
    /// The declared payload length disagrees with the frame length.
    BadLength,
    /// Tag mismatch (HMAC-SHA256 or SipHash-2-4-128): not sent under the run's key, or corrupted.
    BadAuth,
    /// The payload did not decode as the kind's struct (or had trailing bytes).
    BadPayload,
    /// A decoded value is outside its allowed range (e.g. action >= 5, NaN pose).
    BadValue,
    /// The output buffer is too small for the frame.
    BufferTooSmall,
}

impl core::fmt::Display for WireError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WireError::Truncated => write!(f, "frame shorter than header + tag"),
            WireError::BadVersion(v) => write!(
                f,
                "protocol version {v} (expected {})",
                crate::PROTOCOL_VERSION
            ),
            WireError::BadKind(k) => write!(f, "unknown message kind {k}"),
            WireError::WrongRun => write!(f, "frame belongs to another run"),
            WireError::BadLength => write!(f, "payload length field disagrees with frame length"),
            WireError::BadAuth => write!(f, "tag mismatch (not under the run's key, or corrupted)"),
            WireError::BadPayload => write!(f, "payload does not decode"),
            WireError::BadValue => write!(f, "decoded value out of range"),
            WireError::BufferTooSmall => write!(f, "output buffer too small"),
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::string::ToString;

    #[test]
    fn messages_name_the_value() {
        assert_eq!(
            WireError::BadVersion(9).to_string(),
            "protocol version 9 (expected 3)"
        );
        assert_eq!(
            WireError::BadKind(200).to_string(),
            "unknown message kind 200"
        );
    }
}
