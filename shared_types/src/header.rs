//! The header every message starts with.

use iceoryx2::prelude::ZeroCopySend;

use crate::wire_enum::wire_enum;
use crate::{MessageError, check_reserved};

wire_enum! {
    /// Which process (or role) wrote a message. Travels as `u8` in [`Header::source`].
    ///
    /// There is no discriminant 0: a zeroed header is "unset" and fails validation.
    pub enum Source {
        /// The plant simulator (stands where the car and its INS stand).
        Plant = 1,
        /// A real inertial navigation system (or its driver).
        Ins = 2,
        /// `estimator_bridge`.
        Estimator = 3,
        /// The MPC `controller`.
        Controller = 4,
        /// `actuator_bridge`.
        Actuator = 5,
        /// A test harness or the CLI injecting messages.
        Harness = 6,
    }
}

/// Common first field of every message (24 bytes, align 8).
///
/// Build it with [`Header::new`]; `reserved` exists only to make the padding explicit and must
/// stay zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend)]
#[type_name("ramp::v1::Header")]
#[repr(C)]
pub struct Header {
    /// Per-publisher sequence number, incremented by one for each message sent on a service
    /// (a gap means lost or dropped messages).
    pub seq: u64,
    /// When the message was written, in ns of `CLOCK_MONOTONIC` ([`crate::rt::now_ns`]),
    /// comparable across processes on the same host.
    pub stamp_ns: u64,
    /// Raw [`Source`]; read it with [`Header::source`].
    pub source: u8,
    /// Explicit padding; zero.
    pub reserved: [u8; 7],
}

impl Header {
    /// A header from `source` with sequence number `seq`, stamped `stamp_ns`.
    #[inline]
    pub const fn new(source: Source, seq: u64, stamp_ns: u64) -> Self {
        Self {
            seq,
            stamp_ns,
            source: source.as_u8(),
            reserved: [0; 7],
        }
    }

    /// The writer of the message.
    ///
    /// # Errors
    ///
    /// [`MessageError::InvalidDiscriminant`] if the byte is not a [`Source`] (0 = unset).
    #[inline]
    pub fn source(&self) -> Result<Source, MessageError> {
        Source::try_from(self.source).map_err(|e| e.in_field("header.source"))
    }

    /// Checks the source byte and the reserved bytes.
    ///
    /// # Errors
    ///
    /// [`MessageError::InvalidDiscriminant`] or [`MessageError::ReservedNonZero`].
    #[inline]
    pub fn validate(&self) -> Result<(), MessageError> {
        self.source()?;
        check_reserved("header.reserved", &self.reserved)
    }
}
