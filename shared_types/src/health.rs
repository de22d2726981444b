//! Process health reports.

use iceoryx2::prelude::ZeroCopySend;

use crate::wire_enum::wire_enum;
use crate::{Header, Message, MessageError, ServiceKind, check_reserved};

wire_enum! {
    /// Lifecycle state of a process.
    pub enum HealthState {
        /// Opening ports, allocating, warming up: not yet in its loop.
        Starting = 0,
        /// In its loop, meeting its deadlines.
        Running = 1,
        /// In its loop, but missing deadlines, rejecting inputs or running a fallback.
        Degraded = 2,
        /// Shutting down (after SIGINT/SIGTERM or a fatal error).
        Stopping = 3,
    }
}

/// A process's health (72 bytes, align 8), published on the `health` service at a low rate
/// (from outside the deadline, e.g. in [`Task::after_step`](crate::rt::Task::after_step)).
///
/// The reporting process is `header.source`. Counters count since the process started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend)]
#[type_name("ramp::v1::Health")]
#[repr(C)]
pub struct Health {
    /// Common header; `header.source` is the process reporting.
    pub header: Header,
    /// Loop iterations (`step` calls) so far.
    pub ticks: u64,
    /// Iterations that overran their deadline.
    pub misses: u64,
    /// Inputs rejected (invalid or out-of-order messages).
    pub rejects: u64,
    /// Longest `step` so far (ns).
    pub max_step_ns: u64,
    /// The last error, as the process's own error code (its `Copy` error enum's discriminant
    /// plus one); 0 = none yet.
    pub last_error_code: u32,
    /// OS process id.
    pub pid: u32,
    /// Raw [`HealthState`]; read it with [`Health::state`].
    pub state: u8,
    /// Explicit padding; zero.
    pub reserved: [u8; 7],
}

impl Health {
    /// The lifecycle state reported.
    ///
    /// # Errors
    ///
    /// [`MessageError::InvalidDiscriminant`] if the byte is not a [`HealthState`].
    #[inline]
    pub fn state(&self) -> Result<HealthState, MessageError> {
        HealthState::try_from(self.state).map_err(|e| e.in_field("state"))
    }

    /// See [`Message::validate`]: header, `misses <= ticks`, a known state byte, zero reserved
    /// bytes.
    ///
    /// # Errors
    ///
    /// The first violation, as a [`MessageError`].
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        if self.misses > self.ticks {
            return Err(MessageError::OutOfRange { field: "misses" });
        }
        self.state()?;
        check_reserved("reserved", &self.reserved)
    }
}

impl Message for Health {
    const SERVICE: ServiceKind = ServiceKind::Health;

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), MessageError> {
        Health::validate(self)
    }
}
