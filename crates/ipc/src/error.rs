//! One error type per operation, holding iceoryx2's own error enums: failures on the cycle
//! (publish, receive, wait) are `Copy` and allocate nothing; only opening carries names.

use std::fmt;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, SendError};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2_cal::event::ListenerWaitError;

use crate::ports::CellIdentity;

/// Why a role's ports could not be opened.
#[derive(Debug)]
pub enum OpenError {
    Node {
        error: NodeCreationFailure,
        /// iceoryx2's directory, and whether this user may write it.
        root: String,
        accessible: bool,
    },
    /// A namespace that makes no valid iceoryx2 name.
    Name {
        name: String,
    },
    Service {
        service: String,
        error: ServiceError,
    },
    Port {
        topic: &'static str,
        kind: PortKind,
    },
    /// The namespace's services were made by a process of another cell.
    OtherCell {
        namespace: String,
        ours: CellIdentity,
        theirs: Option<CellIdentity>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceError {
    PubSubOpen(PublishSubscribeOpenError),
    PubSubCreate(PublishSubscribeCreateError),
    EventOpen(EventOpenError),
    EventCreate(EventCreateError),
    /// Other processes kept creating and removing it.
    Contended,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortKind {
    Publisher(PublisherCreateError),
    Subscriber(SubscriberCreateError),
    Notifier(NotifierCreateError),
    Listener(ListenerCreateError),
}

impl fmt::Display for OpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OpenError::Node {
                error,
                root,
                accessible,
            } => {
                write!(f, "cannot create the iceoryx2 node: {error:?}")?;
                if !accessible {
                    write!(
                        f,
                        " ({root} belongs to another user: iceoryx2 makes a cell's files \
                         owner-only, so only the user who started it can join it)"
                    )?;
                }
                Ok(())
            }
            OpenError::Name { name } => write!(f, "{name:?} is not a valid iceoryx2 name"),
            OpenError::Service { service, error } => {
                write!(f, "cannot open service {service}: {error:?}")?;
                if matches!(
                    error,
                    ServiceError::PubSubOpen(PublishSubscribeOpenError::InsufficientPermissions)
                        | ServiceError::EventOpen(EventOpenError::InsufficientPermissions)
                ) {
                    write!(f, " (the cell belongs to another user)")?;
                }
                Ok(())
            }
            OpenError::Port { topic, kind } => {
                write!(f, "cannot create the {topic} port: {kind:?}")
            }
            OpenError::OtherCell {
                namespace,
                ours,
                theirs,
            } => {
                write!(f, "namespace {namespace} is in use by ")?;
                match theirs {
                    Some(t) => write!(f, "cell {} (fingerprint {:016x})", t.name, t.fingerprint)?,
                    None => write!(f, "a cell of another fingerprint")?,
                }
                write!(
                    f,
                    ", but this process runs cell {} (fingerprint {:016x}): they differ in joints, \
                     rate, controller space or loop mode; give one of them another --namespace",
                    ours.name, ours.fingerprint
                )
            }
        }
    }
}

impl std::error::Error for OpenError {}

/// Why a sample could not be published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PublishError {
    Loan(LoanError),
    Send(SendError),
    Notify(NotifierNotifyError),
}

impl fmt::Display for PublishError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PublishError::Loan(e) => write!(f, "cannot loan a sample: {e:?}"),
            PublishError::Send(e) => write!(f, "cannot send a sample: {e:?}"),
            PublishError::Notify(e) => write!(f, "cannot notify the peer: {e:?}"),
        }
    }
}

impl std::error::Error for PublishError {}

/// Why a subscriber could not receive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReceiveError(pub iceoryx2::port::ReceiveError);

impl fmt::Display for ReceiveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot receive: {:?}", self.0)
    }
}

impl std::error::Error for ReceiveError {}

/// Why waiting for an event failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitError {
    /// ppoll(2) failed with this errno.
    Poll(i32),
    Listener(ListenerWaitError),
}

impl fmt::Display for WaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WaitError::Poll(errno) => write!(
                f,
                "ppoll on the event failed: {}",
                std::io::Error::from_raw_os_error(*errno)
            ),
            WaitError::Listener(e) => write!(f, "cannot drain the event: {e:?}"),
        }
    }
}

impl std::error::Error for WaitError {}
