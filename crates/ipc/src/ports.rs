//! Opening a cell's services and the typed ports of one role.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::wire::{StateSample, TelemetrySample, TorqueSample, VerdictSample};

type Svc = ipc::Service;

/// Something iceoryx2 refused, with the service it was about.
#[derive(Debug)]
pub struct IpcError {
    pub what: String,
}

impl std::fmt::Display for IpcError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.what)
    }
}

impl std::error::Error for IpcError {}

fn err(what: impl std::fmt::Display, e: impl std::fmt::Debug) -> IpcError {
    IpcError {
        what: format!("{what}: {e:?}"),
    }
}

/// Which process is opening the ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Plant,
    Controller,
    Supervisor,
}

/// Deep enough that the supervisor, polling every few hundred microseconds at up to 10 kHz,
/// never loses a sample; the controller and plant read only the newest.
const SUPERVISOR_BUFFER: usize = 512;
const PEER_BUFFER: usize = 4;

/// The ports of one role, all created and connected at start.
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
    _node: Node<Svc>,
}

fn pubsub<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<Svc>,
    ns: &str,
    topic: &str,
) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
    let name = format!("nerve/{ns}/{topic}");
    let service_name: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| err(format!("service name {name}"), e))?;
    open_retrying(&format!("cannot open service {name}"), || {
        node.service_builder(&service_name)
            .publish_subscribe::<T>()
            .max_publishers(2)
            .max_subscribers(4)
            .subscriber_max_buffer_size(SUPERVISOR_BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

fn new_publisher<T: std::fmt::Debug + ZeroCopySend>(
    service: &PubSubFactory<Svc, T, ()>,
    what: &str,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    service
        .publisher_builder()
        .create()
        .map_err(|e| err(format!("cannot create the {what} publisher"), e))
}

fn new_subscriber<T: std::fmt::Debug + ZeroCopySend>(
    service: &PubSubFactory<Svc, T, ()>,
    buffer: usize,
    what: &str,
) -> Result<Subscriber<Svc, T, ()>, IpcError> {
    service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| err(format!("cannot create the {what} subscriber"), e))
}

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// Opens or creates a service; a peer that is creating or removing the same service at this
/// instant makes the first attempts fail, so retry for a moment.
fn open_retrying<T, E: std::fmt::Debug>(
    what: &str,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let mut attempt = 0;
    loop {
        match open() {
            Ok(v) => return Ok(v),
            Err(_) if attempt < 50 => {
                attempt += 1;
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(err(what, e)),
        }
    }
}

fn event(node: &Node<Svc>, ns: &str, topic: &str) -> Result<EventFactory, IpcError> {
    let name = format!("nerve/{ns}/{topic}");
    let service_name: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| err(format!("service name {name}"), e))?;
    open_retrying(&format!("cannot open event {name}"), || {
        node.service_builder(&service_name).event().open_or_create()
    })
}

impl Ports {
    /// Cleans up after dead nodes, then opens (or creates) the cell's services and this role's
    /// ports.
    ///
    /// `notify_state` / `notify_torque`: whether this process notifies the state-ready /
    /// torque-ready event after publishing (only when the peer blocks on it; unread events
    /// would fill the peer's socket).
    pub fn open(
        namespace: &str,
        role: Role,
        notify_state: bool,
        notify_torque: bool,
    ) -> Result<Self, IpcError> {
        // iceoryx2 warns on every start that no config file was loaded (its defaults are what
        // nerve wants); keep its errors, drop that noise.
        set_log_level(LogLevel::Error);
        let config = Config::global_config();
        let _ = Node::<Svc>::try_cleanup_dead_nodes(config);
        let node_name = format!(
            "nerve-{}-{namespace}",
            match role {
                Role::Plant => "plant",
                Role::Controller => "controller",
                Role::Supervisor => "supervisor",
            }
        );
        let node = NodeBuilder::new()
            .name(
                &node_name
                    .as_str()
                    .try_into()
                    .map_err(|e| err("node name", e))?,
            )
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| err("cannot create the iceoryx2 node", e))?;
        let state_service = pubsub::<StateSample>(&node, namespace, "state")?;
        let torque_service = pubsub::<TorqueSample>(&node, namespace, "torque")?;
        let telemetry_service = pubsub::<TelemetrySample>(&node, namespace, "telemetry")?;
        let verdict_service = pubsub::<VerdictSample>(&node, namespace, "verdict")?;
        let state_event = event(&node, namespace, "state-ready")?;
        let torque_event = event(&node, namespace, "torque-ready")?;

        let mut ports = Ports {
            state_pub: None,
            state_sub: None,
            torque_pub: None,
            torque_sub: None,
            telemetry_pub: None,
            telemetry_sub: None,
            verdict_pub: None,
            verdict_sub: None,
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
                    ports.state_ready = Some(
                        ports
                            .state_event
                            .notifier_builder()
                            .create()
                            .map_err(|e| err("state-ready notifier", e))?,
                    );
                }
                ports.torque_listener = Some(
                    ports
                        .torque_event
                        .listener_builder()
                        .create()
                        .map_err(|e| err("torque-ready listener", e))?,
                );
            }
            Role::Controller => {
                ports.state_sub = Some(new_subscriber(&ports.state_service, PEER_BUFFER, "state")?);
                ports.torque_pub = Some(new_publisher(&ports.torque_service, "torque")?);
                ports.telemetry_pub = Some(new_publisher(&ports.telemetry_service, "telemetry")?);
                ports.verdict_sub = Some(new_subscriber(
                    &ports.verdict_service,
                    PEER_BUFFER,
                    "verdict",
                )?);
                if notify_torque {
                    ports.torque_ready = Some(
                        ports
                            .torque_event
                            .notifier_builder()
                            .create()
                            .map_err(|e| err("torque-ready notifier", e))?,
                    );
                }
                ports.state_listener = Some(
                    ports
                        .state_event
                        .listener_builder()
                        .create()
                        .map_err(|e| err("state-ready listener", e))?,
                );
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

    /// Whether a controller (torque publisher) and a supervisor (verdict publisher) are there.
    pub fn peers_of_plant_present(&self) -> (bool, bool) {
        (
            self.torque_service.dynamic_config().number_of_publishers() > 0,
            self.verdict_service.dynamic_config().number_of_publishers() > 0,
        )
    }

    /// Whether a plant (state publisher) is there.
    pub fn plant_present(&self) -> bool {
        self.state_service.dynamic_config().number_of_publishers() > 0
    }
}

fn publish<T: std::fmt::Debug + ZeroCopySend + Copy>(
    p: &Option<Publisher<Svc, T, ()>>,
    value: &T,
) -> Result<(), IpcError> {
    let p = p.as_ref().expect("this role has the publisher");
    let sample = p.loan_uninit().map_err(|e| err("loan", e))?;
    sample
        .write_payload(*value)
        .send()
        .map_err(|e| err("send", e))?;
    Ok(())
}

fn receive<T: std::fmt::Debug + ZeroCopySend + Copy>(
    s: &Option<Subscriber<Svc, T, ()>>,
) -> Result<Option<T>, IpcError> {
    let s = s.as_ref().expect("this role has the subscriber");
    Ok(s.receive()
        .map_err(|e| err("receive", e))?
        .map(|sample| *sample))
}

/// Waits on a listener up to `timeout`; true if an event came. iceoryx2's `timed_wait_*`
/// allocates on every call (0.9.3, measured), so this polls the listener's file descriptor
/// itself (one poll(2)) and then drains it with the allocation-free `try_wait_all`.
fn wait(l: &Option<Listener<Svc>>, fd: i32, timeout: Duration) -> Result<bool, IpcError> {
    let l = l.as_ref().expect("this role has the listener");
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd; EINTR and timeouts both just return to the caller's loop.
    let ready = unsafe { libc::poll(&mut pfd, 1, ms) };
    if ready <= 0 {
        return Ok(false);
    }
    let mut any = false;
    l.try_wait_all(|_| any = true)
        .map_err(|e| err("event wait", e))?;
    Ok(any)
}

fn notify(n: &Option<Notifier<Svc>>) -> Result<(), IpcError> {
    if let Some(n) = n {
        n.notify().map_err(|e| err("notify", e))?;
    }
    Ok(())
}

impl Ports {
    pub fn publish_state(&self, s: &StateSample) -> Result<(), IpcError> {
        publish(&self.state_pub, s)?;
        notify(&self.state_ready)
    }
    pub fn publish_torque(&self, s: &TorqueSample) -> Result<(), IpcError> {
        publish(&self.torque_pub, s)?;
        notify(&self.torque_ready)
    }
    pub fn publish_telemetry(&self, s: &TelemetrySample) -> Result<(), IpcError> {
        publish(&self.telemetry_pub, s)
    }
    pub fn publish_verdict(&self, s: &VerdictSample) -> Result<(), IpcError> {
        publish(&self.verdict_pub, s)
    }
    pub fn receive_state(&self) -> Result<Option<StateSample>, IpcError> {
        receive(&self.state_sub)
    }
    pub fn receive_torque(&self) -> Result<Option<TorqueSample>, IpcError> {
        receive(&self.torque_sub)
    }
    pub fn receive_telemetry(&self) -> Result<Option<TelemetrySample>, IpcError> {
        receive(&self.telemetry_sub)
    }
    pub fn receive_verdict(&self) -> Result<Option<VerdictSample>, IpcError> {
        receive(&self.verdict_sub)
    }
    /// Controller: block until the plant notifies a new state or `timeout` passes.
    pub fn wait_state_event(&self, timeout: Duration) -> Result<bool, IpcError> {
        wait(&self.state_listener, self.state_listener_fd, timeout)
    }
    /// Plant: block until the controller notifies a torque or `timeout` passes.
    pub fn wait_torque_event(&self, timeout: Duration) -> Result<bool, IpcError> {
        wait(&self.torque_listener, self.torque_listener_fd, timeout)
    }
}
