//! Fixed-size messages exchanged between the processes of ramp, the names of the iceoryx2
//! services that carry them, and the real-time task contract ([`rt`]).
//!
//! ```text
//! plant (sim) or INS ──ins──▶ estimator_bridge ──state──▶ controller ──plan──▶ actuator_bridge ──command──▶ plant / car
//!                                     every process ──health──▶ harness / CLI
//! ```
//!
//! | message            | service leaf | producer          | size (bytes) |
//! |--------------------|--------------|-------------------|--------------|
//! | [`InsSample`]      | `ins`        | plant sim or INS  | 96           |
//! | [`VehicleState`]   | `state`      | `estimator_bridge`| 112          |
//! | [`Plan`]           | `plan`       | `controller`      | 5816         |
//! | [`ActuatorCommand`]| `command`    | `actuator_bridge` | 96           |
//! | [`Health`]         | `health`     | every process     | 72           |
//!
//! Sizes and alignments are pinned by `tests/layout.rs`; changing a layout means bumping
//! [`PROTOCOL_VERSION`] (it is part of every service name and every `type_name`).
//!
//! # Wire rules
//!
//! Every message is `#[repr(C)]`, `Copy`, holds no pointer, `Vec` or `String`, derives
//! iceoryx2's `ZeroCopySend` with a stable `type_name` (`"ramp::v1::<Type>"`), and starts with a
//! [`Header`]. Layouts have **no implicit padding**: where alignment would leave a gap there is
//! an explicit `reserved` byte array that must be zero ([`Message::validate`] rejects anything
//! else), so a message's bytes are fully determined by its fields (byte-exact logs and replays).
//!
//! ## Enums on the wire are raw `u8`
//!
//! A subscriber maps the publisher's shared memory and reads the payload in place; iceoryx2
//! checks the type name, size and alignment when a port connects, but never the bytes of a
//! sample. A Rust `enum` read from a byte that is not one of its discriminants is undefined
//! behaviour, so enum-valued fields ([`Source`], [`PlanStatus`], [`CommandMode`],
//! [`HealthState`], [`StateValidity`]) are stored as raw `u8` and read through checked accessors
//! (`TryFrom<u8>`), and there is no `bool` field (only 0 and 1 are valid bools): flags are bit
//! masks. Every bit pattern of every message is therefore a valid Rust value, and
//! [`Message::validate`] turns a bad one into a [`MessageError`].
//!
//! ## Receiving
//!
//! Copy the payload out of the sample first (`let msg: VehicleState = *sample;`), release the
//! sample, then validate the copy: checking in place and reading again later would let a
//! misbehaving writer change the bytes in between.
//!
//! ```
//! use shared_types::{Header, MessageError, Source, StateValidity, VehicleState};
//!
//! let mut state = VehicleState {
//!     header: Header::new(Source::Estimator, 1, shared_types::rt::now_ns()),
//!     speed_mps: 20.0,
//!     validity: StateValidity::Valid.into(),
//!     ..VehicleState::default()
//! };
//! assert_eq!(state.validate(), Ok(()));
//!
//! // A garbage byte is just a byte: it is caught, never undefined behaviour.
//! state.validity = 0xff;
//! assert_eq!(
//!     state.validate(),
//!     Err(MessageError::InvalidDiscriminant { field: "validity", value: 0xff })
//! );
//! ```
//!
//! ## Zero means unset
//!
//! [`Source`] has no discriminant 0, so an all-zero message (for instance a `Default` one that
//! was never filled in) fails validation.
//!
//! # iceoryx2 0.10 notes
//!
//! - Open every service with [`ServiceNames::open_or_create`], so all processes state the same
//!   [`ServiceLimits`]: the first process to create a service fixes its limits, and a later one
//!   asking for more fails to open it.
//! - `NodeBuilder::create` without `.config(..)` uses `Config::global_config()`, which reads
//!   `config/iceoryx2.toml` relative to the working directory (then the user's and `/etc`'s).
//!   Pass an explicit `Config` where that matters; `config.global.prefix` also separates the
//!   files of different stacks (the tests use `ramp_test_`).
//! - A node's default `SignalHandlingMode` lets `Node::wait` report SIGINT/SIGTERM; processes
//!   that install their own handlers should choose `SignalHandlingMode::Disabled`.
//! - After a crash, a node's files stay in `/dev/shm` and `/tmp/iceoryx2` until the next node
//!   with the same prefix is created (it removes dead nodes' resources). One small
//!   `<prefix>…global_mgmt` file per prefix stays in `/dev/shm` by design.
//! - Each loan allocates once on the heap ([`rt::IPC_ALLOCATIONS_PER_LOAN`]); receiving does not.
//! - This crate enables iceoryx2 without default features, i.e. without a logger backend
//!   (iceoryx2 logs go nowhere). A binary may enable one of iceoryx2's logger features
//!   (`tracing` fits ramp); they are mutually exclusive across the whole build.

mod command;
mod error;
mod header;
mod health;
mod ins;
mod plan;
pub mod rt;
mod services;
pub mod setting;
mod state;
mod wire_enum;

pub use command::{ActuatorCommand, CommandMode};
pub use error::{MessageError, UnknownDiscriminant};
pub use header::{Header, Source};
pub use health::{Health, HealthState};
pub use ins::{InsSample, InsValid};
pub use plan::{
    CONTROL_DIM, N_MAX, N_NODES_MAX, Plan, PlanStatus, STATE_DIM, control_index, plan_flags,
    state_index,
};
pub use services::{
    DEFAULT_SERVICE_PREFIX, ServiceKind, ServiceLimits, ServiceNames, ServiceNamesError,
};
pub use state::{RejectReason, StateValidity, VehicleState};

/// Version of the message layouts and their meaning. It appears in every service name
/// (`<prefix>/v1/state`) and in every `type_name` (`ramp::v1::VehicleState`), so processes built
/// from incompatible versions cannot connect to each other.
pub const PROTOCOL_VERSION: u32 = 1;

/// What every message type offers, for code that handles all of them alike (a generic bridge, a
/// logger, a round-trip test).
pub trait Message: Copy + core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static {
    /// The service this message travels on ([`ServiceNames::get`] gives its name).
    const SERVICE: ServiceKind;

    /// The common header.
    fn header(&self) -> &Header;

    /// The common header, to fill in `seq` and `stamp_ns` just before sending.
    fn header_mut(&mut self) -> &mut Header;

    /// Checks everything a receiver relies on: the header, finiteness of every float that is in
    /// use, documented ranges and signs, enum discriminants and zero reserved bytes.
    ///
    /// # Errors
    ///
    /// The first violation found, as a [`MessageError`].
    fn validate(&self) -> Result<(), MessageError>;
}

/// Returns `Ok(())` if `value` is finite, else [`MessageError::NonFinite`] naming `field`.
#[inline]
pub(crate) fn check_finite(field: &'static str, value: f64) -> Result<(), MessageError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(MessageError::NonFinite { field })
    }
}

/// Returns `Ok(())` if every byte is zero, else [`MessageError::ReservedNonZero`].
#[inline]
pub(crate) fn check_reserved(field: &'static str, bytes: &[u8]) -> Result<(), MessageError> {
    if bytes.iter().all(|&b| b == 0) {
        Ok(())
    } else {
        Err(MessageError::ReservedNonZero { field })
    }
}
