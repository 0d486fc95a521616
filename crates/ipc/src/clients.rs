//! The services clients use, apart from the loop's: `command-0` to `command-<max_clients - 1>`
//! (one commanding client each, to the broker), `command-ready` (their wake-up call to it),
//! `status` and `reply` (the broker to clients), all under the cell's namespace and carrying
//! its identity.
//!
//! The broker (in the controller's process, on a thread of its own under normal
//! scheduling) creates them; clients only open them. Each admits `max_clients` clients and
//! no more: one more is refused by iceoryx2 itself, and told so. A command slot takes one
//! publisher: a commanding client takes the first free one, and the broker reads the slots
//! in turn, a bounded number from each, so a client that floods its slot cannot crowd out
//! another's (one shared service would hand the broker one publisher's samples before the
//! next's). Whatever clients do here, attach, flood or die, reaches no loop thread: the
//! loop's own services admit only the cell's processes ([`crate::Ports`]).

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::error::{OpenError, PortKind, PublishError, ReceiveError, ServiceError};
use crate::ports::{
    CellIdentity, EventFactory, PortCounts, Svc, create_node, event, identity_of, new_listener,
    new_notifier, new_publisher, new_subscriber, notify, publish, pubsub, service_name, verifier,
};
use crate::wire::{CommandSample, ReplySample, StatusSample};

/// How many samples a client's status and reply subscribers keep (the newest matter; a
/// client that reads every status at 1 kHz has half a second of slack).
pub const CLIENT_BUFFER: usize = 512;

/// The broker's side: creates the services (or opens them after a restart) for
/// `max_clients` clients.
pub struct BrokerPorts {
    command_subs: Vec<Subscriber<Svc, CommandSample, ()>>,
    status_pub: Publisher<Svc, StatusSample, ()>,
    reply_pub: Publisher<Svc, ReplySample, ()>,
    listener: Listener<Svc>,
    listener_fd: i32,
    _ready: EventFactory,
    _commands: Vec<PubSubFactory<Svc, CommandSample, ()>>,
    _status: PubSubFactory<Svc, StatusSample, ()>,
    _reply: PubSubFactory<Svc, ReplySample, ()>,
    _node: Node<Svc>,
}

/// The service of command slot `i`.
fn command_slot(i: usize) -> String {
    format!("command-{i}")
}

/// `max_clients` of one side, one of the other (the broker), and the nodes of both.
fn for_clients(publishers: usize, subscribers: usize) -> PortCounts {
    PortCounts {
        publishers,
        subscribers,
        nodes: Some(publishers.max(subscribers) + 2),
        buffer: CLIENT_BUFFER,
    }
}

impl BrokerPorts {
    pub fn open(
        namespace: &str,
        cell: &CellIdentity,
        max_clients: usize,
    ) -> Result<Self, OpenError> {
        let node = create_node(&format!("nerve-broker-{namespace}"))?;
        let (many, one) = (max_clients, 1);
        let commands = (0..max_clients)
            .map(|i| {
                pubsub::<CommandSample>(&node, namespace, &command_slot(i), cell, for_clients(1, 1))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let status =
            pubsub::<StatusSample>(&node, namespace, "status", cell, for_clients(one, many))?;
        let reply = pubsub::<ReplySample>(&node, namespace, "reply", cell, for_clients(one, many))?;
        let ready = event(
            &node,
            namespace,
            "command-ready",
            cell,
            many,
            one,
            Some(many + 2),
        )?;
        let command_subs = commands
            .iter()
            .map(|c| new_subscriber(c, CLIENT_BUFFER, "command"))
            .collect::<Result<Vec<_>, _>>()?;
        let status_pub = new_publisher(&status, "status")?;
        let reply_pub = new_publisher(&reply, "reply")?;
        let listener = new_listener(&ready, "command-ready")?;
        // SAFETY: the raw fd is only polled, never closed; the listener lives as long as self.
        let listener_fd = unsafe { listener.file_descriptor().native_handle() };
        Ok(Self {
            command_subs,
            status_pub,
            reply_pub,
            listener,
            listener_fd,
            _ready: ready,
            _commands: commands,
            _status: status,
            _reply: reply,
            _node: node,
        })
    }

    /// Command slots (`commands.max_clients`).
    pub fn slots(&self) -> usize {
        self.command_subs.len()
    }

    /// The descriptor to poll for clients' wake-up calls.
    pub fn wake_fd(&self) -> i32 {
        self.listener_fd
    }

    /// Drains the wake-up calls (after a poll said there are some).
    pub fn drain_wake(&self) {
        let _ = self.listener.try_wait_all(|_| {});
    }

    /// The next command in slot `slot` (below [`BrokerPorts::slots`]).
    pub fn receive_command(&self, slot: usize) -> Result<Option<CommandSample>, ReceiveError> {
        Ok(self.command_subs[slot]
            .receive()
            .map_err(ReceiveError)?
            .map(|s| *s))
    }

    pub fn publish_status(&self, s: &StatusSample) -> Result<(), PublishError> {
        send(&self.status_pub, s)
    }

    pub fn publish_reply(&self, s: &ReplySample) -> Result<(), PublishError> {
        send(&self.reply_pub, s)
    }

    /// Clients with a status subscriber now.
    pub fn status_readers(&self) -> usize {
        self._status.dynamic_config().number_of_subscribers()
    }
}

fn send<T: std::fmt::Debug + ZeroCopySend + Copy>(
    p: &Publisher<Svc, T, ()>,
    value: &T,
) -> Result<(), PublishError> {
    let sample = p.loan_uninit().map_err(PublishError::Loan)?;
    sample
        .write_payload(*value)
        .send()
        .map_err(PublishError::Send)?;
    Ok(())
}

/// Why a client could not join a cell.
#[derive(Debug)]
pub enum ClientOpenError {
    /// No broker has made the namespace's command services: no cell runs there (or it is
    /// still starting).
    NoCell {
        namespace: String,
    },
    /// The cell serves `max` clients at once and all are taken.
    Full {
        namespace: String,
        what: &'static str,
    },
    Open(OpenError),
}

impl std::fmt::Display for ClientOpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClientOpenError::NoCell { namespace } => write!(
                f,
                "no cell in namespace {namespace}: nothing serves its commands (is the cell running, and under this namespace?)"
            ),
            ClientOpenError::Full { namespace, what } => write!(
                f,
                "the cell in namespace {namespace} serves no more clients (its {what} is full: commands.max_clients)"
            ),
            ClientOpenError::Open(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for ClientOpenError {}

/// A client's side: opens what the broker made.
pub struct ClientPorts {
    command_pub: Option<Publisher<Svc, CommandSample, ()>>,
    notifier: Option<Notifier<Svc>>,
    status_sub: Subscriber<Svc, StatusSample, ()>,
    reply_sub: Subscriber<Svc, ReplySample, ()>,
    identity: CellIdentity,
    _ready: EventFactory,
    _command: Option<PubSubFactory<Svc, CommandSample, ()>>,
    _status: PubSubFactory<Svc, StatusSample, ()>,
    _reply: PubSubFactory<Svc, ReplySample, ()>,
    _node: Node<Svc>,
}

fn open_only<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<Svc>,
    ns: &str,
    topic: &str,
    cell: Option<&CellIdentity>,
) -> Result<PubSubFactory<Svc, T, ()>, ClientOpenError> {
    let (_, service) = service_name(ns, topic).map_err(ClientOpenError::Open)?;
    let builder = || node.service_builder(&service).publish_subscribe::<T>();
    for _ in 0..100 {
        let opened = match cell {
            Some(c) => builder().open_with_attributes(&verifier(c)),
            None => builder().open(),
        };
        match opened {
            Ok(f) => return Ok(f),
            Err(PublishSubscribeOpenError::DoesNotExist) => {
                return Err(ClientOpenError::NoCell {
                    namespace: ns.to_owned(),
                });
            }
            Err(PublishSubscribeOpenError::IncompatibleAttributes) => {
                let theirs = builder()
                    .open()
                    .ok()
                    .and_then(|f| identity_of(f.attributes()));
                return Err(ClientOpenError::Open(OpenError::OtherCell {
                    namespace: ns.to_owned(),
                    ours: cell.cloned().expect("only with attributes"),
                    theirs,
                }));
            }
            Err(PublishSubscribeOpenError::ExceedsMaxNumberOfNodes) => {
                return Err(ClientOpenError::Full {
                    namespace: ns.to_owned(),
                    what: "node count",
                });
            }
            Err(
                PublishSubscribeOpenError::IsMarkedForDestruction
                | PublishSubscribeOpenError::InternalFailure
                | PublishSubscribeOpenError::HangsInCreation,
            ) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => {
                return Err(ClientOpenError::Open(OpenError::Service {
                    service: format!("nerve/{ns}/{topic}"),
                    error: ServiceError::PubSubOpen(e),
                }));
            }
        }
    }
    Err(ClientOpenError::Open(OpenError::Service {
        service: format!("nerve/{ns}/{topic}"),
        error: ServiceError::Contended,
    }))
}

fn full_or(e: OpenError, ns: &str, what: &'static str) -> ClientOpenError {
    match e {
        OpenError::Port {
            kind:
                PortKind::Subscriber(iceoryx2::port::subscriber::SubscriberCreateError::ExceedsMaxSupportedSubscribers)
                | PortKind::Publisher(iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers)
                | PortKind::Notifier(iceoryx2::port::notifier::NotifierCreateError::ExceedsMaxSupportedNotifiers),
            ..
        } => ClientOpenError::Full {
            namespace: ns.to_owned(),
            what,
        },
        e => ClientOpenError::Open(e),
    }
}

type CommandSlot = PubSubFactory<Svc, CommandSample, ()>;

/// The first command slot with no publisher yet, and this client's publisher there.
fn free_slot(
    node: &Node<Svc>,
    namespace: &str,
    identity: &CellIdentity,
) -> Result<(CommandSlot, Publisher<Svc, CommandSample, ()>), ClientOpenError> {
    for i in 0.. {
        let slot =
            match open_only::<CommandSample>(node, namespace, &command_slot(i), Some(identity)) {
                Ok(slot) => slot,
                // Past the last slot: all taken.
                Err(ClientOpenError::NoCell { .. }) if i > 0 => break,
                // A slot whose nodes are full (a dead client not yet cleaned up): the next.
                Err(ClientOpenError::Full { .. }) => continue,
                Err(e) => return Err(e),
            };
        match new_publisher(&slot, "command") {
            Ok(publisher) => return Ok((slot, publisher)),
            Err(e) => match full_or(e, namespace, "command slots") {
                ClientOpenError::Full { .. } => continue,
                e => return Err(e),
            },
        }
    }
    Err(ClientOpenError::Full {
        namespace: namespace.to_owned(),
        what: "command slots",
    })
}

/// How often a client tries to join before it says there is no cell.
pub const NO_CELL_TRIES: u32 = 3;

impl ClientPorts {
    /// Joins the cell in `namespace`: as the cell `cell` (refused when the namespace runs
    /// another), or, with `None`, whichever cell runs there. `commanding`: with a command
    /// publisher (a read-only client has none and takes no command slot).
    ///
    /// "No cell" is said only after [`NO_CELL_TRIES`] tries 10 ms apart: once in CI, under
    /// load and with two other clients joining, a client was told a running cell's service
    /// did not exist (iceoryx2 0.9.3), a moment after another had opened it.
    pub fn open(
        namespace: &str,
        cell: Option<&CellIdentity>,
        commanding: bool,
    ) -> Result<Self, ClientOpenError> {
        let mut tries = 1;
        loop {
            match Self::open_once(namespace, cell, commanding) {
                Err(ClientOpenError::NoCell { .. }) if tries < NO_CELL_TRIES => {
                    tries += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
                other => return other,
            }
        }
    }

    fn open_once(
        namespace: &str,
        cell: Option<&CellIdentity>,
        commanding: bool,
    ) -> Result<Self, ClientOpenError> {
        let node = create_node(&format!("nerve-client-{}-{namespace}", std::process::id()))
            .map_err(ClientOpenError::Open)?;
        let status = open_only::<StatusSample>(&node, namespace, "status", cell)?;
        let identity = identity_of(status.attributes()).ok_or_else(|| ClientOpenError::NoCell {
            namespace: namespace.to_owned(),
        })?;
        let reply = open_only::<ReplySample>(&node, namespace, "reply", Some(&identity))?;
        let (_, ready_name) =
            service_name(namespace, "command-ready").map_err(ClientOpenError::Open)?;
        let ready = node
            .service_builder(&ready_name)
            .event()
            .open_with_attributes(&verifier(&identity))
            .map_err(|e| match e {
                EventOpenError::DoesNotExist => ClientOpenError::NoCell {
                    namespace: namespace.to_owned(),
                },
                e => ClientOpenError::Open(OpenError::Service {
                    service: format!("nerve/{namespace}/command-ready"),
                    error: ServiceError::EventOpen(e),
                }),
            })?;
        let status_sub = new_subscriber(&status, CLIENT_BUFFER, "status")
            .map_err(|e| full_or(e, namespace, "status stream"))?;
        let reply_sub = new_subscriber(&reply, CLIENT_BUFFER, "reply")
            .map_err(|e| full_or(e, namespace, "reply stream"))?;
        let (command, command_pub, notifier) = if commanding {
            let (command, publisher) = free_slot(&node, namespace, &identity)?;
            (
                Some(command),
                Some(publisher),
                Some(
                    new_notifier(&ready, "command-ready")
                        .map_err(|e| full_or(e, namespace, "command stream"))?,
                ),
            )
        } else {
            (None, None, None)
        };
        Ok(Self {
            command_pub,
            notifier,
            status_sub,
            reply_sub,
            identity,
            _ready: ready,
            _command: command,
            _status: status,
            _reply: reply,
            _node: node,
        })
    }

    /// The cell this client joined.
    pub fn identity(&self) -> &CellIdentity {
        &self.identity
    }

    /// Sends a command and wakes the broker.
    pub fn send(&self, c: &CommandSample) -> Result<(), PublishError> {
        publish(&self.command_pub, c)?;
        notify(&self.notifier)
    }

    pub fn receive_status(&self) -> Result<Option<StatusSample>, ReceiveError> {
        Ok(self.status_sub.receive().map_err(ReceiveError)?.map(|s| *s))
    }

    pub fn receive_reply(&self) -> Result<Option<ReplySample>, ReceiveError> {
        Ok(self.reply_sub.receive().map_err(ReceiveError)?.map(|s| *s))
    }
}
