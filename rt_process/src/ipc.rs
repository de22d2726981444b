//! iceoryx2 plumbing shared by the processes: the node, the event services that wake the
//! event-driven loops, waiting for peers, and the removal of dead nodes' resources.

use core::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::{NodeCreationFailure, NodeListFailure, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use shared_types::rt::now_ns;
use shared_types::{ServiceKind, ServiceNames};

/// The iceoryx2 service type of ramp's processes (inter-process, shared memory).
pub type Service = ipc::Service;

/// A ramp process's iceoryx2 node.
pub type IpcNode = Node<Service>;

/// Event id a publisher sends with each new sample (`notify()`).
pub const EVENT_NEW_SAMPLE: EventId = EventId::new(0);
/// Event id iceoryx2 sends when a notifier's node died and was cleaned up.
pub const EVENT_NOTIFIER_DEAD: EventId = EventId::new(1);

/// Why a node could not be set up.
#[derive(Debug, Clone, thiserror::Error)]
pub enum IpcError {
    /// The node name or resource prefix is not acceptable to iceoryx2.
    #[error("invalid iceoryx2 name {0:?}")]
    Name(String),
    /// iceoryx2 could not create the node.
    #[error("creating the iceoryx2 node: {0}")]
    Node(NodeCreationFailure),
    /// iceoryx2 could not list the nodes.
    #[error("listing the iceoryx2 nodes: {0}")]
    List(NodeListFailure),
    /// An event service could not be opened.
    #[error("opening the event service {service}: {source}")]
    Event {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        source: EventOpenOrCreateError,
    },
}

/// Why a process could not set up its ports (the same for every process of the stack).
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// A publish–subscribe service or port.
    #[error("iceoryx2 {what}: {message}")]
    Port {
        /// What was being opened.
        what: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// An event service.
    #[error(transparent)]
    Event(#[from] IpcError),
    /// A bad setting.
    #[error("{0}")]
    Setting(&'static str),
    /// The health publisher.
    #[error("{0}")]
    Health(String),
}

/// `map_err` adapter: iceoryx2's error while opening `what`, as a [`SetupError::Port`].
pub fn port<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> SetupError {
    move |e| SetupError::Port {
        what,
        message: format!("{e:?}"),
    }
}

/// The iceoryx2 configuration of a stack: defaults, with the resource files under `prefix`
/// (not read from `config/iceoryx2.toml`, so the working directory does not matter).
///
/// # Errors
///
/// [`IpcError::Name`] if iceoryx2 refuses the prefix.
pub fn config(prefix: &str) -> Result<Config, IpcError> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|_| IpcError::Name(prefix.to_owned()))?;
    Ok(config)
}

/// What [`remove_dead_nodes`] found and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// Nodes alive.
    pub alive: usize,
    /// Dead nodes found (their process is gone, their resources were left behind).
    pub dead: usize,
    /// Dead nodes whose resources were removed by this call.
    pub removed: usize,
}

/// Lists the nodes under `config` and removes the stale resources of every dead one (a
/// process that was SIGKILLed or crashed), so that they cannot block the services the next
/// process opens. Another process cleaning up the same node at the same time is not an error.
///
/// # Errors
///
/// [`IpcError::List`] if the nodes cannot be listed.
pub fn remove_dead_nodes(config: &Config) -> Result<Cleanup, IpcError> {
    let mut out = Cleanup::default();
    Node::<Service>::list(config, |state| {
        match state {
            NodeState::Alive(_) => out.alive += 1,
            NodeState::Dead(view) => {
                out.dead += 1;
                if view.try_remove_stale_resources().is_ok() {
                    out.removed += 1;
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    })
    .map_err(IpcError::List)?;
    Ok(out)
}

/// The names of the nodes alive under `config`, e.g. to see which peers run.
///
/// # Errors
///
/// [`IpcError::List`] if the nodes cannot be listed.
pub fn alive_node_names(config: &Config) -> Result<Vec<String>, IpcError> {
    let mut names = Vec::new();
    Node::<Service>::list(config, |state| {
        if let NodeState::Alive(view) = state
            && let Some(details) = view.details()
        {
            names.push(details.name().as_str().to_owned());
        }
        CallbackProgression::Continue
    })
    .map_err(IpcError::List)?;
    Ok(names)
}

/// Removes dead nodes' resources under `config`, then creates the node `name` (signal
/// handling disabled: [`crate::signal`] owns SIGINT/SIGTERM).
///
/// # Errors
///
/// [`IpcError`] if the name is refused, the nodes cannot be listed or the node not created.
pub fn create_node(name: &str, config: &Config) -> Result<(IpcNode, Cleanup), IpcError> {
    let cleanup = remove_dead_nodes(config)?;
    let node_name = NodeName::new(name).map_err(|_| IpcError::Name(name.to_owned()))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Service>()
        .map_err(IpcError::Node)?;
    Ok((node, cleanup))
}

/// Opens (or creates) the event service that goes with the publish–subscribe service `kind`
/// (same name, event pattern), with the same limits in every process: the publisher notifies
/// [`EVENT_NEW_SAMPLE`] after each send, and iceoryx2 notifies [`EVENT_NOTIFIER_DEAD`] when
/// the publisher's node is found dead.
///
/// # Errors
///
/// [`IpcError::Event`] if iceoryx2 cannot open or create it.
pub fn open_event(
    node: &IpcNode,
    names: &ServiceNames,
    kind: ServiceKind,
) -> Result<EventFactory<Service>, IpcError> {
    let name = names.get(kind);
    node.service_builder(name)
        .event()
        .max_notifiers(4)
        .max_listeners(8)
        .max_nodes(16)
        .event_id_max_value(8)
        .notifier_dead_event(EVENT_NOTIFIER_DEAD)
        .open_or_create()
        .map_err(|source| IpcError::Event {
            service: name.as_str().to_owned(),
            source,
        })
}

/// How [`wait_for`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// The condition held.
    Ready,
    /// The timeout passed first.
    TimedOut,
    /// A shutdown was requested first.
    Stopped,
}

/// Polls `ready` every `poll` until it holds, `timeout` passes, or `stop` holds. For
/// start-up (a process that starts before its peers waits for them), not for loops.
pub fn wait_for(
    timeout: Duration,
    poll: Duration,
    mut ready: impl FnMut() -> bool,
    stop: impl Fn() -> bool,
) -> Waited {
    let deadline = now_ns().saturating_add(timeout.as_nanos() as u64);
    loop {
        if ready() {
            return Waited::Ready;
        }
        if stop() {
            return Waited::Stopped;
        }
        if now_ns() >= deadline {
            return Waited::TimedOut;
        }
        std::thread::sleep(poll);
    }
}

/// A publisher of ramp message `M`.
pub type Pub<M> = iceoryx2::port::publisher::Publisher<Service, M, ()>;
/// A subscriber of ramp message `M`.
pub type Sub<M> = iceoryx2::port::subscriber::Subscriber<Service, M, ()>;
/// A listener of a ramp event service.
pub type Listener = iceoryx2::port::listener::Listener<Service>;
/// A notifier of a ramp event service.
pub type Notifier = iceoryx2::port::notifier::Notifier<Service>;

/// Which iceoryx2 call failed in a loop: `Copy`, no heap data, so a loop can return it
/// without allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum IpcFailure {
    /// `Publisher::loan_uninit`.
    #[error("iceoryx2 loan failed")]
    Loan,
    /// `SampleMut::send`.
    #[error("iceoryx2 send failed")]
    Send,
    /// `Subscriber::receive`.
    #[error("iceoryx2 receive failed")]
    Receive,
    /// `Notifier::notify`.
    #[error("iceoryx2 notify failed")]
    Notify,
    /// `Listener::timed_wait`.
    #[error("iceoryx2 listener wait failed")]
    Wait,
}

/// Sends a copy of `msg` through shared memory (one loan: allocates
/// [`IPC_ALLOCATIONS_PER_LOAN`](shared_types::rt::IPC_ALLOCATIONS_PER_LOAN) block inside
/// iceoryx2). Returns the number of subscribers reached.
///
/// # Errors
///
/// [`IpcFailure::Loan`] or [`IpcFailure::Send`].
#[inline]
pub fn publish<M: shared_types::Message>(publisher: &Pub<M>, msg: &M) -> Result<usize, IpcFailure> {
    let sample = publisher.loan_uninit().map_err(|_| IpcFailure::Loan)?;
    sample
        .write_payload(*msg)
        .send()
        .map_err(|_| IpcFailure::Send)
}

/// Receives every queued sample, copying each out of shared memory before `f` sees it (see
/// `shared_types`' receiving rule). Returns how many there were. Allocation-free.
///
/// # Errors
///
/// [`IpcFailure::Receive`].
#[inline]
pub fn receive_all<M: shared_types::Message>(
    subscriber: &Sub<M>,
    mut f: impl FnMut(M),
) -> Result<usize, IpcFailure> {
    let mut n = 0;
    while let Some(sample) = subscriber.receive().map_err(|_| IpcFailure::Receive)? {
        let msg: M = *sample;
        drop(sample);
        n += 1;
        f(msg);
    }
    Ok(n)
}

/// Waits up to `timeout` for events on `listener` (returns at once on a signal). Returns
/// `(new-sample events, notifier-dead events)`. A wait interrupted by SIGINT/SIGTERM (see
/// [`crate::signal`]) returns `(0, 0)`. Allocation-free.
///
/// # Errors
///
/// [`IpcFailure::Wait`] if the wait failed otherwise.
#[inline]
pub fn wait_events(listener: &Listener, timeout: Duration) -> Result<(u64, u64), IpcFailure> {
    let (mut new, mut dead) = (0, 0);
    listener
        .timed_wait(
            |e| {
                if e.id == EVENT_NOTIFIER_DEAD {
                    dead += e.count;
                } else {
                    new += e.count;
                }
            },
            timeout,
        )
        .or_else(|_| {
            if crate::signal::requested() {
                Ok(0)
            } else {
                Err(IpcFailure::Wait)
            }
        })?;
    Ok((new, dead))
}
