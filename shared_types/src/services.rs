//! Names of the iceoryx2 services, built from a configurable prefix and [`PROTOCOL_VERSION`].

use core::fmt;

use iceoryx2::node::Node;
use iceoryx2::prelude::ServiceName;
use iceoryx2::service::Service;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use serde::Deserialize;

use crate::{Message, PROTOCOL_VERSION};

/// Prefix used when the configuration names none.
pub const DEFAULT_SERVICE_PREFIX: &str = "ramp";

/// The five publish–subscribe services of ramp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceKind {
    /// [`InsSample`](crate::InsSample)s: plant simulator or INS → `estimator_bridge`.
    Ins,
    /// [`VehicleState`](crate::VehicleState)s: `estimator_bridge` → `controller`.
    State,
    /// [`Plan`](crate::Plan)s: `controller` → `actuator_bridge`.
    Plan,
    /// [`ActuatorCommand`](crate::ActuatorCommand)s: `actuator_bridge` → plant / car.
    Command,
    /// [`Health`](crate::Health) reports: every process → harness / CLI.
    Health,
}

impl ServiceKind {
    /// Every service.
    pub const ALL: [Self; 5] = [
        Self::Ins,
        Self::State,
        Self::Plan,
        Self::Command,
        Self::Health,
    ];

    /// The last component of the service name.
    pub const fn leaf(self) -> &'static str {
        match self {
            Self::Ins => "ins",
            Self::State => "state",
            Self::Plan => "plan",
            Self::Command => "command",
            Self::Health => "health",
        }
    }
}

/// Why a service prefix was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceNamesError {
    /// The prefix is empty.
    EmptyPrefix,
    /// The prefix holds a character other than ASCII letters, digits, `_`, `-`, `.` and `/`.
    InvalidCharacter,
    /// The prefix starts or ends with `/`, or holds `//`.
    MisplacedSlash,
    /// A full name would exceed iceoryx2's service name length (255 bytes).
    TooLong,
}

impl fmt::Display for ServiceNamesError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self {
            Self::EmptyPrefix => "the service prefix is empty",
            Self::InvalidCharacter => {
                "the service prefix may only hold ASCII letters, digits, '_', '-', '.' and '/'"
            }
            Self::MisplacedSlash => {
                "the service prefix must not start or end with '/' or contain \"//\""
            }
            Self::TooLong => "the service prefix is too long for an iceoryx2 service name",
        };
        write!(f, "ServiceNamesError::{self:?}: {what}")
    }
}

impl core::error::Error for ServiceNamesError {}

/// The iceoryx2 service names of one ramp stack: `<prefix>/v<PROTOCOL_VERSION>/<leaf>`, e.g.
/// `ramp/v1/state`.
///
/// The version comes from the code, not from the configuration, so processes built with
/// different message layouts never share a service. The prefix lets several stacks (or
/// parallel tests) run side by side.
///
/// Deserializes from a `[services]` table whose only key is `prefix` (optional, default
/// [`DEFAULT_SERVICE_PREFIX`]); unknown keys are an error:
///
/// ```toml
/// [services]
/// prefix = "ramp"
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(try_from = "ServicesTable")]
pub struct ServiceNames {
    /// [`ServiceKind::Ins`].
    pub ins: ServiceName,
    /// [`ServiceKind::State`].
    pub state: ServiceName,
    /// [`ServiceKind::Plan`].
    pub plan: ServiceName,
    /// [`ServiceKind::Command`].
    pub command: ServiceName,
    /// [`ServiceKind::Health`].
    pub health: ServiceName,
}

impl ServiceNames {
    /// The names under `prefix`.
    ///
    /// # Errors
    ///
    /// A [`ServiceNamesError`] if the prefix is empty, has characters outside
    /// `[A-Za-z0-9_.\-/]`, misplaced slashes, or is too long.
    pub fn with_prefix(prefix: &str) -> Result<Self, ServiceNamesError> {
        if prefix.is_empty() {
            return Err(ServiceNamesError::EmptyPrefix);
        }
        if !prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b'/'))
        {
            return Err(ServiceNamesError::InvalidCharacter);
        }
        if prefix.starts_with('/') || prefix.ends_with('/') || prefix.contains("//") {
            return Err(ServiceNamesError::MisplacedSlash);
        }
        let name = |kind: ServiceKind| {
            let full = format!("{prefix}/v{PROTOCOL_VERSION}/{}", kind.leaf());
            ServiceName::new(&full).map_err(|_| ServiceNamesError::TooLong)
        };
        Ok(Self {
            ins: name(ServiceKind::Ins)?,
            state: name(ServiceKind::State)?,
            plan: name(ServiceKind::Plan)?,
            command: name(ServiceKind::Command)?,
            health: name(ServiceKind::Health)?,
        })
    }

    /// The name of one service.
    #[inline]
    pub const fn get(&self, kind: ServiceKind) -> &ServiceName {
        match kind {
            ServiceKind::Ins => &self.ins,
            ServiceKind::State => &self.state,
            ServiceKind::Plan => &self.plan,
            ServiceKind::Command => &self.command,
            ServiceKind::Health => &self.health,
        }
    }
}

impl Default for ServiceNames {
    /// The names under [`DEFAULT_SERVICE_PREFIX`]: `ramp/v1/ins`, `ramp/v1/state`, ...
    fn default() -> Self {
        Self::with_prefix(DEFAULT_SERVICE_PREFIX)
            .expect("DEFAULT_SERVICE_PREFIX is a valid prefix (tested)")
    }
}

/// The limits every ramp process states when it opens or creates a service.
///
/// iceoryx2 fixes a service's limits when the first process creates it, and a later process
/// that explicitly asks for more than that fails to open it
/// (`DoesNotSupportRequestedAmountOf...`). Processes start in any order, so all of them must
/// ask for the same: open services through [`ServiceNames::open_or_create`], which applies
/// [`ServiceLimits::for_kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ServiceLimits {
    /// Publishers per service: the producer, plus one for a harness injecting messages.
    pub max_publishers: usize,
    /// Subscribers per service: the consumer, a logger, a monitor, tests.
    pub max_subscribers: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
    /// Largest receive queue a subscriber may ask for. Queues overflow safely: when one is
    /// full the oldest sample is dropped, so a publisher never blocks on a slow subscriber
    /// (the header's `seq` shows the gap).
    pub subscriber_max_buffer_size: usize,
}

impl ServiceLimits {
    /// The limits of every ramp service.
    pub const RAMP: Self = Self {
        max_publishers: 2,
        max_subscribers: 8,
        max_nodes: 16,
        subscriber_max_buffer_size: 8,
    };

    /// The limits of the `health` service, on which every process publishes (four processes,
    /// a supervisor and a harness): [`ServiceLimits::RAMP`] with 8 publishers.
    pub const HEALTH: Self = Self {
        max_publishers: 8,
        ..Self::RAMP
    };

    /// The limits of the service `kind`: [`ServiceLimits::HEALTH`] for
    /// [`ServiceKind::Health`], [`ServiceLimits::RAMP`] for the others.
    pub const fn for_kind(kind: ServiceKind) -> Self {
        match kind {
            ServiceKind::Health => Self::HEALTH,
            _ => Self::RAMP,
        }
    }
}

impl ServiceNames {
    /// Opens the publish–subscribe service of message type `M` (creating it if no process has
    /// yet) with [`ServiceLimits::for_kind`] of its service, on any iceoryx2 service type (`ipc::Service` between
    /// processes). Allocates: call it at start-up, not in a loop.
    ///
    /// ```no_run
    /// use iceoryx2::prelude::*;
    /// use shared_types::{ServiceNames, VehicleState};
    ///
    /// # fn main() -> Result<(), Box<dyn core::error::Error>> {
    /// let node = NodeBuilder::new().create::<ipc::Service>()?;
    /// let service = ServiceNames::default().open_or_create::<VehicleState, _>(&node)?;
    /// let subscriber = service.subscriber_builder().buffer_size(4).create()?;
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    ///
    /// iceoryx2's error when the service exists with another payload type
    /// (`IncompatibleTypes`, e.g. a process built from another version), other limits, or
    /// cannot be created.
    pub fn open_or_create<M: Message, S: Service>(
        &self,
        node: &Node<S>,
    ) -> Result<PortFactory<S, M, ()>, PublishSubscribeOpenOrCreateError> {
        let limits = ServiceLimits::for_kind(M::SERVICE);
        node.service_builder(self.get(M::SERVICE))
            .publish_subscribe::<M>()
            .max_publishers(limits.max_publishers)
            .max_subscribers(limits.max_subscribers)
            .max_nodes(limits.max_nodes)
            .subscriber_max_buffer_size(limits.subscriber_max_buffer_size)
            .enable_safe_overflow(true)
            .history_size(0)
            .open_or_create()
    }
}

/// The `[services]` table as written in TOML.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ServicesTable {
    #[serde(default = "default_prefix")]
    prefix: String,
}

fn default_prefix() -> String {
    DEFAULT_SERVICE_PREFIX.to_owned()
}

impl TryFrom<ServicesTable> for ServiceNames {
    type Error = ServiceNamesError;

    fn try_from(table: ServicesTable) -> Result<Self, Self::Error> {
        Self::with_prefix(&table.prefix)
    }
}
