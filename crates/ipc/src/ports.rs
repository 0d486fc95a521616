//! Opening a cell's services and the typed ports of one role.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeSpecifier, AttributeVerifier};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2::service::port_factory::PortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::error::{OpenError, PortKind, PublishError, ReceiveError, ServiceError, WaitError};
use crate::wire::{MotionRecord, StateSample, TelemetrySample, TorqueSample, VerdictSample};

pub(crate) type Svc = ipc::Service;
pub(crate) type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// Which process is opening the ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Plant,
    Controller,
    Supervisor,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Supervisor => "supervisor",
        }
    }
}

/// Which cell a process runs: its name, and a fingerprint of what the loop depends on
/// (joints, rate, the controller's space, the loop mode). Every service of a namespace
/// carries both as attributes; a process of another fingerprint cannot open them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CellIdentity {
    pub name: String,
    pub fingerprint: u64,
}

const CELL_KEY: &str = "nerve.cell";
const FINGERPRINT_KEY: &str = "nerve.fingerprint";

/// How many samples a subscriber keeps. The supervisor polls every few hundred microseconds
/// and a real-time run publishes one state per period, so 512 hold half a second at 1 kHz:
/// a supervisor stalled for longer loses the oldest (safe overflow), and its counters show
/// how many. The controller and the plant read only the newest.
pub const SUPERVISOR_BUFFER: usize = 512;
const PEER_BUFFER: usize = 4;

/// The ports of one role, all created and connected at start.
///
/// The loop's services admit exactly the ports of the cell's three processes (one
/// publisher, and one subscriber per process that reads the stream; one notifier and one
/// listener per event): nothing else can attach to a stream a loop thread publishes on or
/// reads from. That matters beyond access: iceoryx2 0.9.3 sets up a new peer's connection
/// inside the next send or receive, allocating on the loop thread (19 allocations in a
/// publisher's send when a subscriber attaches, 37 in a receive for a new publisher, 84 in a
/// notify for a new listener, measured). Clients are served by the controller's command
/// broker on services of its own (nerve-broker), off the loop thread.
pub struct Ports {
    // Field order is drop order: ports before services before the node.
    state_pub: Option<Publisher<Svc, StateSample, ()>>,
    state_sub: Option<Subscriber<Svc, StateSample, ()>>,
    torque_pub: Option<Publisher<Svc, TorqueSample, ()>>,
    torque_sub: Option<Subscriber<Svc, TorqueSample, ()>>,
    telemetry_pub: Option<Publisher<Svc, TelemetrySample, ()>>,
    telemetry_sub: Option<Subscriber<Svc, TelemetrySample, ()>>,
    verdict_pub: Option<Publisher<Svc, VerdictSample, ()>>,
    verdict_sub: Option<Subscriber<Svc, VerdictSample, ()>>,
    motion_pub: Option<Publisher<Svc, MotionRecord, ()>>,
    motion_sub: Option<Subscriber<Svc, MotionRecord, ()>>,
    state_ready: Option<Notifier<Svc>>,
    state_listener: Option<Listener<Svc>>,
    torque_ready: Option<Notifier<Svc>>,
    torque_listener: Option<Listener<Svc>>,
    /// The listeners' file descriptors, read once (reading them takes a lock).
    state_listener_fd: i32,
    torque_listener_fd: i32,
    // Held for the process's lifetime: the last holder of a service destroys it on drop, and a
    // peer opening it meanwhile would find it marked for destruction.
    state_event: EventFactory,
    torque_event: EventFactory,
    state_service: PubSubFactory<Svc, StateSample, ()>,
    torque_service: PubSubFactory<Svc, TorqueSample, ()>,
    verdict_service: PubSubFactory<Svc, VerdictSample, ()>,
    telemetry_service: PubSubFactory<Svc, TelemetrySample, ()>,
    motion_service: PubSubFactory<Svc, MotionRecord, ()>,
    _node: Node<Svc>,
}

/// One attempt at opening a service.
pub(crate) enum Attempt<T> {
    Opened(T),
    /// Someone else is creating or removing it right now.
    Retry,
    /// It exists, made by a process of another cell.
    OtherCell,
    Failed(ServiceError),
}

/// Opens a service of this cell or creates it; another process creating or removing the
/// same service at this instant makes the first attempts fail, so retry for a moment.
pub(crate) fn open_retrying<T>(
    service: &str,
    ns: &str,
    cell: &CellIdentity,
    mut attempt: impl FnMut() -> Attempt<T>,
    theirs: impl Fn() -> Option<CellIdentity>,
) -> Result<T, OpenError> {
    let mut last = ServiceError::Contended;
    for _ in 0..100 {
        match attempt() {
            Attempt::Opened(v) => return Ok(v),
            Attempt::Retry => std::thread::sleep(Duration::from_millis(10)),
            Attempt::OtherCell => {
                return Err(OpenError::OtherCell {
                    namespace: ns.to_owned(),
                    ours: cell.clone(),
                    theirs: theirs(),
                });
            }
            Attempt::Failed(e) => {
                last = e;
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    Err(OpenError::Service {
        service: service.to_owned(),
        error: last,
    })
}

fn key(k: &str) -> AttributeKey {
    AttributeKey::try_from(k).expect("a valid attribute key")
}

fn attribute_value(v: &str) -> iceoryx2::service::attribute::AttributeValue {
    iceoryx2::service::attribute::AttributeValue::try_from(v).expect("a valid attribute value")
}

pub(crate) fn verifier(cell: &CellIdentity) -> AttributeVerifier {
    AttributeVerifier::new()
        .require(
            &key(FINGERPRINT_KEY),
            &attribute_value(&format!("{:016x}", cell.fingerprint)),
        )
        .expect("two attributes fit")
}

pub(crate) fn specifier(cell: &CellIdentity) -> AttributeSpecifier {
    AttributeSpecifier::new()
        .define(
            &key(FINGERPRINT_KEY),
            &attribute_value(&format!("{:016x}", cell.fingerprint)),
        )
        .and_then(|s| s.define(&key(CELL_KEY), &attribute_value(&cell.name)))
        .expect("two attributes fit")
}

/// The cell that made a service, from its attributes.
pub(crate) fn identity_of(
    attributes: &iceoryx2::service::attribute::AttributeSet,
) -> Option<CellIdentity> {
    let name = attributes.key_value(&key(CELL_KEY), 0)?.to_string();
    let fingerprint = u64::from_str_radix(
        &attributes.key_value(&key(FINGERPRINT_KEY), 0)?.to_string(),
        16,
    )
    .ok()?;
    Some(CellIdentity { name, fingerprint })
}

pub(crate) fn service_name(ns: &str, topic: &str) -> Result<(String, ServiceName), OpenError> {
    let name = format!("nerve/{ns}/{topic}");
    let service = name
        .as_str()
        .try_into()
        .map_err(|_| OpenError::Name { name: name.clone() })?;
    Ok((name, service))
}

/// How many ports a service admits.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PortCounts {
    pub publishers: usize,
    pub subscribers: usize,
    /// Nodes that may open it (`None`: iceoryx2's default).
    pub nodes: Option<usize>,
    /// The most a subscriber may keep.
    pub buffer: usize,
}

/// A loop stream: its one publisher, and a subscriber per process that reads it.
const fn read_by(subscribers: usize) -> PortCounts {
    PortCounts {
        publishers: 1,
        subscribers,
        nodes: None,
        buffer: SUPERVISOR_BUFFER,
    }
}

pub(crate) fn pubsub<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<Svc>,
    ns: &str,
    topic: &str,
    cell: &CellIdentity,
    ports: PortCounts,
) -> Result<PubSubFactory<Svc, T, ()>, OpenError> {
    let (name, service) = service_name(ns, topic)?;
    let builder = || {
        let b = node
            .service_builder(&service)
            .publish_subscribe::<T>()
            .max_publishers(ports.publishers)
            .max_subscribers(ports.subscribers)
            .subscriber_max_buffer_size(ports.buffer)
            .history_size(0)
            .enable_safe_overflow(true);
        match ports.nodes {
            Some(n) => b.max_nodes(n),
            None => b,
        }
    };
    open_retrying(
        &name,
        ns,
        cell,
        || match builder().open_with_attributes(&verifier(cell)) {
            Ok(f) => Attempt::Opened(f),
            Err(PublishSubscribeOpenError::IncompatibleAttributes) => Attempt::OtherCell,
            Err(PublishSubscribeOpenError::DoesNotExist) => {
                match builder().create_with_attributes(&specifier(cell)) {
                    Ok(f) => Attempt::Opened(f),
                    Err(
                        PublishSubscribeCreateError::AlreadyExists
                        | PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance,
                    ) => Attempt::Retry,
                    Err(e) => Attempt::Failed(ServiceError::PubSubCreate(e)),
                }
            }
            Err(PublishSubscribeOpenError::IsMarkedForDestruction) => Attempt::Retry,
            Err(e) => Attempt::Failed(ServiceError::PubSubOpen(e)),
        },
        || {
            builder()
                .open()
                .ok()
                .and_then(|f| identity_of(f.attributes()))
        },
    )
}

pub(crate) fn event(
    node: &Node<Svc>,
    ns: &str,
    topic: &str,
    cell: &CellIdentity,
    notifiers: usize,
    listeners: usize,
    nodes: Option<usize>,
) -> Result<EventFactory, OpenError> {
    let (name, service) = service_name(ns, topic)?;
    let builder = || {
        let b = node
            .service_builder(&service)
            .event()
            .max_notifiers(notifiers)
            .max_listeners(listeners);
        match nodes {
            Some(n) => b.max_nodes(n),
            None => b,
        }
    };
    open_retrying(
        &name,
        ns,
        cell,
        || match builder().open_with_attributes(&verifier(cell)) {
            Ok(f) => Attempt::Opened(f),
            Err(EventOpenError::IncompatibleAttributes) => Attempt::OtherCell,
            Err(EventOpenError::DoesNotExist) => {
                match builder().create_with_attributes(&specifier(cell)) {
                    Ok(f) => Attempt::Opened(f),
                    Err(
                        EventCreateError::AlreadyExists
                        | EventCreateError::IsBeingCreatedByAnotherInstance,
                    ) => Attempt::Retry,
                    Err(e) => Attempt::Failed(ServiceError::EventCreate(e)),
                }
            }
            Err(EventOpenError::IsMarkedForDestruction) => Attempt::Retry,
            Err(e) => Attempt::Failed(ServiceError::EventOpen(e)),
        },
        || {
            builder()
                .open()
                .ok()
                .and_then(|f| identity_of(f.attributes()))
        },
    )
}

pub(crate) fn new_publisher<T: std::fmt::Debug + ZeroCopySend>(
    service: &PubSubFactory<Svc, T, ()>,
    topic: &'static str,
) -> Result<Publisher<Svc, T, ()>, OpenError> {
    service
        .publisher_builder()
        .create()
        .map_err(|e| OpenError::Port {
            topic,
            kind: PortKind::Publisher(e),
        })
}

pub(crate) fn new_subscriber<T: std::fmt::Debug + ZeroCopySend>(
    service: &PubSubFactory<Svc, T, ()>,
    buffer: usize,
    topic: &'static str,
) -> Result<Subscriber<Svc, T, ()>, OpenError> {
    service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| OpenError::Port {
            topic,
            kind: PortKind::Subscriber(e),
        })
}

pub(crate) fn new_notifier(
    service: &EventFactory,
    topic: &'static str,
) -> Result<Notifier<Svc>, OpenError> {
    service
        .notifier_builder()
        .create()
        .map_err(|e| OpenError::Port {
            topic,
            kind: PortKind::Notifier(e),
        })
}

pub(crate) fn new_listener(
    service: &EventFactory,
    topic: &'static str,
) -> Result<Listener<Svc>, OpenError> {
    service
        .listener_builder()
        .create()
        .map_err(|e| OpenError::Port {
            topic,
            kind: PortKind::Listener(e),
        })
}

/// Cleans up after dead nodes, then creates this process's node (signals left to the
/// process's own handler).
pub(crate) fn create_node(name: &str) -> Result<Node<Svc>, OpenError> {
    // iceoryx2 warns on every start that no config file was loaded (its defaults are what
    // nerve wants); keep its errors, drop that noise.
    set_log_level(LogLevel::Error);
    let config = Config::global_config();
    let _ = Node::<Svc>::try_cleanup_dead_nodes(config);
    NodeBuilder::new()
        .name(&name.try_into().map_err(|_| OpenError::Name {
            name: name.to_owned(),
        })?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|error| OpenError::Node {
            error,
            root: config.global.root_path().to_string(),
            accessible: accessible(&config.global.root_path().to_string()),
        })
}

/// Whether this user may create entries in `dir` (a missing directory counts: it will be
/// created).
fn accessible(dir: &str) -> bool {
    let Ok(path) = std::ffi::CString::new(dir) else {
        return false;
    };
    // SAFETY: a valid NUL-terminated path; access(2) only reads it.
    let rc = unsafe { libc::access(path.as_ptr(), libc::W_OK | libc::X_OK) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::ENOENT)
}

impl Ports {
    /// Cleans up after dead nodes, then opens (or creates) the cell's services and this role's
    /// ports. Refuses a namespace whose services another cell (another fingerprint) made.
    ///
    /// `notify_state` / `notify_torque`: whether this process notifies the state-ready /
    /// torque-ready event after publishing (only when the peer blocks on it; unread events
    /// would fill the peer's socket).
    pub fn open(
        namespace: &str,
        role: Role,
        cell: &CellIdentity,
        notify_state: bool,
        notify_torque: bool,
    ) -> Result<Self, OpenError> {
        let node = create_node(&format!("nerve-{}-{namespace}", role.name()))?;
        // state: controller and supervisor read it; torque: plant and supervisor; telemetry
        // and motion: the supervisor; verdict: plant and controller.
        let state_service = pubsub::<StateSample>(&node, namespace, "state", cell, read_by(2))?;
        let torque_service = pubsub::<TorqueSample>(&node, namespace, "torque", cell, read_by(2))?;
        let telemetry_service =
            pubsub::<TelemetrySample>(&node, namespace, "telemetry", cell, read_by(1))?;
        let verdict_service =
            pubsub::<VerdictSample>(&node, namespace, "verdict", cell, read_by(2))?;
        let motion_service = pubsub::<MotionRecord>(&node, namespace, "motion", cell, read_by(1))?;
        let state_event = event(&node, namespace, "state-ready", cell, 1, 1, None)?;
        let torque_event = event(&node, namespace, "torque-ready", cell, 1, 1, None)?;

        let mut ports = Ports {
            state_pub: None,
            state_sub: None,
            torque_pub: None,
            torque_sub: None,
            telemetry_pub: None,
            telemetry_sub: None,
            verdict_pub: None,
            verdict_sub: None,
            motion_pub: None,
            motion_sub: None,
            state_ready: None,
            state_listener: None,
            torque_ready: None,
            torque_listener: None,
            state_listener_fd: -1,
            torque_listener_fd: -1,
            state_service,
            torque_service,
            verdict_service,
            state_event,
            torque_event,
            telemetry_service,
            motion_service,
            _node: node,
        };
        match role {
            Role::Plant => {
                ports.state_pub = Some(new_publisher(&ports.state_service, "state")?);
                ports.torque_sub = Some(new_subscriber(
                    &ports.torque_service,
                    PEER_BUFFER,
                    "torque",
                )?);
                ports.verdict_sub = Some(new_subscriber(
                    &ports.verdict_service,
                    PEER_BUFFER,
                    "verdict",
                )?);
                if notify_state {
                    ports.state_ready = Some(new_notifier(&ports.state_event, "state-ready")?);
                }
                ports.torque_listener = Some(new_listener(&ports.torque_event, "torque-ready")?);
            }
            Role::Controller => {
                ports.state_sub = Some(new_subscriber(&ports.state_service, PEER_BUFFER, "state")?);
                ports.torque_pub = Some(new_publisher(&ports.torque_service, "torque")?);
                ports.telemetry_pub = Some(new_publisher(&ports.telemetry_service, "telemetry")?);
                ports.motion_pub = Some(new_publisher(&ports.motion_service, "motion")?);
                ports.verdict_sub = Some(new_subscriber(
                    &ports.verdict_service,
                    PEER_BUFFER,
                    "verdict",
                )?);
                if notify_torque {
                    ports.torque_ready = Some(new_notifier(&ports.torque_event, "torque-ready")?);
                }
                ports.state_listener = Some(new_listener(&ports.state_event, "state-ready")?);
            }
            Role::Supervisor => {
                ports.state_sub = Some(new_subscriber(
                    &ports.state_service,
                    SUPERVISOR_BUFFER,
                    "state",
                )?);
                ports.torque_sub = Some(new_subscriber(
                    &ports.torque_service,
                    SUPERVISOR_BUFFER,
                    "torque",
                )?);
                ports.telemetry_sub = Some(new_subscriber(
                    &ports.telemetry_service,
                    SUPERVISOR_BUFFER,
                    "telemetry",
                )?);
                ports.motion_sub = Some(new_subscriber(
                    &ports.motion_service,
                    SUPERVISOR_BUFFER,
                    "motion",
                )?);
                ports.verdict_pub = Some(new_publisher(&ports.verdict_service, "verdict")?);
            }
        }
        // SAFETY: the raw fd is only polled, never closed, and the listener owning it lives as
        // long as `ports`.
        let fd = |l: &Option<Listener<Svc>>| {
            l.as_ref()
                .map(|l| unsafe { l.file_descriptor().native_handle() })
                .unwrap_or(-1)
        };
        ports.state_listener_fd = fd(&ports.state_listener);
        ports.torque_listener_fd = fd(&ports.torque_listener);
        Ok(ports)
    }

    /// Sets up the connections to every peer port there is now. iceoryx2 does it lazily, in
    /// the first send or receive after a peer appears (allocating): a process calls this on
    /// its first ticks, so a stream it first uses late in the run (the controller's commands
    /// to the supervisor) is connected before its loop is counted.
    pub fn connect(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        macro_rules! update {
            ($($port:expr),*) => {$(
                if let Some(p) = &$port {
                    let _ = p.update_connections();
                }
            )*};
        }
        update!(
            self.state_pub,
            self.state_sub,
            self.torque_pub,
            self.torque_sub,
            self.telemetry_pub,
            self.telemetry_sub,
            self.verdict_pub,
            self.verdict_sub,
            self.motion_pub,
            self.motion_sub
        );
    }

    /// Whether a controller (torque publisher) and a supervisor (verdict publisher) are there.
    pub fn peers_of_plant_present(&self) -> (bool, bool) {
        (
            self.torque_service.dynamic_config().number_of_publishers() > 0,
            self.verdict_service.dynamic_config().number_of_publishers() > 0,
        )
    }
}

pub(crate) fn publish<T: std::fmt::Debug + ZeroCopySend + Copy>(
    p: &Option<Publisher<Svc, T, ()>>,
    value: &T,
) -> Result<(), PublishError> {
    let p = p.as_ref().expect("this role has the publisher");
    let sample = p.loan_uninit().map_err(PublishError::Loan)?;
    sample
        .write_payload(*value)
        .send()
        .map_err(PublishError::Send)?;
    Ok(())
}

pub(crate) fn receive<T: std::fmt::Debug + ZeroCopySend + Copy>(
    s: &Option<Subscriber<Svc, T, ()>>,
) -> Result<Option<T>, ReceiveError> {
    let s = s.as_ref().expect("this role has the subscriber");
    Ok(s.receive().map_err(ReceiveError)?.map(|sample| *sample))
}

/// Waits on a listener up to `timeout`; true if an event came. iceoryx2's `timed_wait_*`
/// allocates on every call (0.9.3, measured), so this waits on the listener's file descriptor
/// itself, with ppoll's nanosecond timeout (poll's milliseconds would round a 0.3 ms wait up
/// to 1 ms, past a 1 kHz plant's deadline), then drains it with the allocation-free
/// `try_wait_all`.
pub(crate) fn wait(
    l: &Option<Listener<Svc>>,
    fd: i32,
    timeout: Duration,
) -> Result<bool, WaitError> {
    let l = l.as_ref().expect("this role has the listener");
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid pollfd and a valid timespec; no signal mask change (null).
    let ready = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    if ready < 0 {
        let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
        // A signal is the caller's to look at (its stop flag): report it as no event.
        return if errno == libc::EINTR {
            Ok(false)
        } else {
            Err(WaitError::Poll(errno))
        };
    }
    if ready == 0 {
        return Ok(false);
    }
    let mut any = false;
    l.try_wait_all(|_| any = true)
        .map_err(WaitError::Listener)?;
    Ok(any)
}

pub(crate) fn notify(n: &Option<Notifier<Svc>>) -> Result<(), PublishError> {
    if let Some(n) = n {
        n.notify().map_err(PublishError::Notify)?;
    }
    Ok(())
}

impl Ports {
    pub fn publish_state(&self, s: &StateSample) -> Result<(), PublishError> {
        publish(&self.state_pub, s)?;
        notify(&self.state_ready)
    }
    pub fn publish_torque(&self, s: &TorqueSample) -> Result<(), PublishError> {
        publish(&self.torque_pub, s)?;
        notify(&self.torque_ready)
    }
    pub fn publish_telemetry(&self, s: &TelemetrySample) -> Result<(), PublishError> {
        publish(&self.telemetry_pub, s)
    }
    pub fn publish_verdict(&self, s: &VerdictSample) -> Result<(), PublishError> {
        publish(&self.verdict_pub, s)
    }
    pub fn publish_motion(&self, s: &MotionRecord) -> Result<(), PublishError> {
        publish(&self.motion_pub, s)
    }
    pub fn receive_motion(&self) -> Result<Option<MotionRecord>, ReceiveError> {
        receive(&self.motion_sub)
    }
    pub fn receive_state(&self) -> Result<Option<StateSample>, ReceiveError> {
        receive(&self.state_sub)
    }
    pub fn receive_torque(&self) -> Result<Option<TorqueSample>, ReceiveError> {
        receive(&self.torque_sub)
    }
    pub fn receive_telemetry(&self) -> Result<Option<TelemetrySample>, ReceiveError> {
        receive(&self.telemetry_sub)
    }
    pub fn receive_verdict(&self) -> Result<Option<VerdictSample>, ReceiveError> {
        receive(&self.verdict_sub)
    }
    /// Controller: block until the plant notifies a new state or `timeout` passes.
    pub fn wait_state_event(&self, timeout: Duration) -> Result<bool, WaitError> {
        wait(&self.state_listener, self.state_listener_fd, timeout)
    }
    /// Plant: block until the controller notifies a torque or `timeout` passes.
    pub fn wait_torque_event(&self, timeout: Duration) -> Result<bool, WaitError> {
        wait(&self.torque_listener, self.torque_listener_fd, timeout)
    }
}
