//! Validation errors of messages.

use core::fmt;

/// Why a message failed [`Message::validate`](crate::Message::validate).
///
/// `Copy + Eq` and free of heap data, so it can pass through a 1 kHz loop. `field` names the
/// offending field as spelled in the struct (array fields by their name, e.g. `"controls"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageError {
    /// A float that is in use is NaN or infinite.
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A value is outside its documented range or has the wrong sign (e.g. `n_nodes` above
    /// [`N_NODES_MAX`](crate::N_NODES_MAX), `ds_m <= 0`, a brake torque above zero).
    OutOfRange {
        /// The field.
        field: &'static str,
    },
    /// A raw enum byte is none of the enum's discriminants.
    InvalidDiscriminant {
        /// The field.
        field: &'static str,
        /// The byte found.
        value: u8,
    },
    /// A flag word has bits set that have no meaning.
    UnknownFlags {
        /// The field.
        field: &'static str,
        /// The bits that have no meaning.
        bits: u32,
    },
    /// A `reserved` byte is not zero.
    ReservedNonZero {
        /// The field.
        field: &'static str,
    },
    /// Two fields that encode the same quantity disagree (e.g. `tau_engine_nm` is not
    /// `max(0, tau_comb_r_nm)`).
    Inconsistent {
        /// The field that disagrees with the one it is derived from.
        field: &'static str,
    },
}

impl fmt::Display for MessageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NonFinite { field } => write!(f, "MessageError::NonFinite: `{field}`"),
            Self::OutOfRange { field } => write!(f, "MessageError::OutOfRange: `{field}`"),
            Self::InvalidDiscriminant { field, value } => {
                write!(f, "MessageError::InvalidDiscriminant: `{field}` = {value}")
            }
            Self::UnknownFlags { field, bits } => {
                write!(
                    f,
                    "MessageError::UnknownFlags: `{field}` has bits {bits:#x}"
                )
            }
            Self::ReservedNonZero { field } => {
                write!(f, "MessageError::ReservedNonZero: `{field}`")
            }
            Self::Inconsistent { field } => write!(f, "MessageError::Inconsistent: `{field}`"),
        }
    }
}

impl core::error::Error for MessageError {}

/// A byte that is not a discriminant of the enum it was converted to (the `TryFrom<u8>` error
/// of every wire enum).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct UnknownDiscriminant(pub u8);

impl UnknownDiscriminant {
    /// The [`MessageError`] for this byte found in `field`.
    #[inline]
    pub const fn in_field(self, field: &'static str) -> MessageError {
        MessageError::InvalidDiscriminant {
            field,
            value: self.0,
        }
    }
}

impl fmt::Display for UnknownDiscriminant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown discriminant {}", self.0)
    }
}

impl core::error::Error for UnknownDiscriminant {}
