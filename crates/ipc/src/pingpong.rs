//! A raw iceoryx2 ping-pong with nerve's sample types: the baseline `nerve bench` measures
//! a cell's own ports ([`crate::Ports`]) against.
//!
//! The same samples travel the same way (state from the plant side to the controller and
//! supervisor sides, torque and verdict back), over plain iceoryx2 as its examples use it:
//! services opened with `open_or_create` and iceoryx2's defaults, no cell identity, no
//! clean-up of dead nodes. Event waits block either in iceoryx2's own `timed_wait_all` or,
//! as the cell's ports do, in ppoll on the listener's file descriptor ([`EventWait`]).
//! Services live under `nerve-bench/<namespace>/`, apart from any cell's. Opening allocates
//! and reports errors as text; the cycle's send, receive and notify are the cell's own
//! helpers and return nerve-ipc's `Copy` errors, and so is its wait with
//! [`EventWait::PollFd`] ([`EventWait::Iceoryx2`] calls iceoryx2's).

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::error::{PublishError, ReceiveError, WaitError};
use crate::ports::{
    new_listener, new_notifier, new_publisher, new_subscriber, notify, publish, receive,
};
use crate::wire::{CommandSample, StateSample, TorqueSample, VerdictSample};

type Svc = ipc::Service;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// Which end of the ping-pong a thread or process holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Publishes states; receives torques and verdicts.
    Plant,
    /// Receives states; publishes torques.
    Controller,
    /// Receives states; publishes verdicts.
    Supervisor,
}

/// How an event wait blocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventWait {
    /// iceoryx2's `Listener::timed_wait_all`: per call it switches the socket to blocking,
    /// sets its receive timeout, receives, then drains it non-blocking (and, in 0.9.3,
    /// formats an error context: an allocation).
    Iceoryx2,
    /// ppoll(2) on the listener's file descriptor with a nanosecond timeout, then
    /// `try_wait_all`: how nerve's own ports wait.
    PollFd,
}

/// Why the ping-pong's services or ports could not be opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PingPongError(String);

impl std::fmt::Display for PingPongError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "raw iceoryx2 ping-pong: {}", self.0)
    }
}

impl std::error::Error for PingPongError {}

fn failed(what: &str, e: impl std::fmt::Debug) -> PingPongError {
    PingPongError(format!("{what}: {e:?}"))
}

/// One side's ports.
pub struct PingPong {
    // Field order is drop order: ports, then services, then the node.
    state_pub: Option<Publisher<Svc, StateSample, ()>>,
    state_sub: Option<Subscriber<Svc, StateSample, ()>>,
    torque_pub: Option<Publisher<Svc, TorqueSample, ()>>,
    torque_sub: Option<Subscriber<Svc, TorqueSample, ()>>,
    verdict_pub: Option<Publisher<Svc, VerdictSample, ()>>,
    verdict_sub: Option<Subscriber<Svc, VerdictSample, ()>>,
    state_ready: Option<Notifier<Svc>>,
    state_listener: Option<Listener<Svc>>,
    torque_ready: Option<Notifier<Svc>>,
    torque_listener: Option<Listener<Svc>>,
    /// The listener's file descriptor (PollFd waits), -1 without one.
    listener_fd: i32,
    event_wait: EventWait,
    torque_service: PubSubFactory<Svc, TorqueSample, ()>,
    verdict_service: PubSubFactory<Svc, VerdictSample, ()>,
    state_service: PubSubFactory<Svc, StateSample, ()>,
    _events: Option<(EventFactory, EventFactory)>,
    _node: Node<Svc>,
}

fn pubsub<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSubFactory<Svc, T, ()>, PingPongError> {
    let service: ServiceName = name.try_into().map_err(|e| failed(name, e))?;
    node.service_builder(&service)
        .publish_subscribe::<T>()
        .open_or_create()
        .map_err(|e| failed(name, e))
}

fn event(node: &Node<Svc>, name: &str) -> Result<EventFactory, PingPongError> {
    let service: ServiceName = name.try_into().map_err(|e| failed(name, e))?;
    node.service_builder(&service)
        .event()
        .open_or_create()
        .map_err(|e| failed(name, e))
}

impl PingPong {
    /// Opens (or creates) the ping-pong's services in `namespace` and `side`'s ports. With
    /// `events`, the plant notifies a state-ready event the controller blocks on, and the
    /// controller a torque-ready event the plant blocks on, each waiting as it says.
    pub fn open(
        namespace: &str,
        side: Side,
        events: Option<EventWait>,
    ) -> Result<Self, PingPongError> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| failed("node", e))?;
        let name = |topic: &str| format!("nerve-bench/{namespace}/{topic}");
        let state_service = pubsub::<StateSample>(&node, &name("state"))?;
        let torque_service = pubsub::<TorqueSample>(&node, &name("torque"))?;
        let verdict_service = pubsub::<VerdictSample>(&node, &name("verdict"))?;
        let event_wait = events.unwrap_or(EventWait::Iceoryx2);
        let events = if events.is_some() {
            Some((
                event(&node, &name("state-ready"))?,
                event(&node, &name("torque-ready"))?,
            ))
        } else {
            None
        };
        let mut p = PingPong {
            state_pub: None,
            state_sub: None,
            torque_pub: None,
            torque_sub: None,
            verdict_pub: None,
            verdict_sub: None,
            state_ready: None,
            state_listener: None,
            torque_ready: None,
            torque_listener: None,
            listener_fd: -1,
            event_wait,
            torque_service,
            verdict_service,
            state_service,
            _events: None,
            _node: node,
        };
        // Subscribers before publishers: a peer that sees this side's publisher can count on
        // its subscriber being connected. iceoryx2's default subscriber buffer holds 2.
        let port = |e: crate::OpenError| PingPongError(e.to_string());
        match side {
            Side::Plant => {
                p.torque_sub = Some(new_subscriber(&p.torque_service, 2, "torque").map_err(port)?);
                p.verdict_sub =
                    Some(new_subscriber(&p.verdict_service, 2, "verdict").map_err(port)?);
                p.state_pub = Some(new_publisher(&p.state_service, "state").map_err(port)?);
                if let Some((state, torque)) = &events {
                    p.torque_listener = Some(new_listener(torque, "torque-ready").map_err(port)?);
                    p.state_ready = Some(new_notifier(state, "state-ready").map_err(port)?);
                }
            }
            Side::Controller => {
                p.state_sub = Some(new_subscriber(&p.state_service, 2, "state").map_err(port)?);
                if let Some((state, torque)) = &events {
                    p.state_listener = Some(new_listener(state, "state-ready").map_err(port)?);
                    p.torque_ready = Some(new_notifier(torque, "torque-ready").map_err(port)?);
                }
                p.torque_pub = Some(new_publisher(&p.torque_service, "torque").map_err(port)?);
            }
            Side::Supervisor => {
                p.state_sub = Some(new_subscriber(&p.state_service, 2, "state").map_err(port)?);
                p.verdict_pub = Some(new_publisher(&p.verdict_service, "verdict").map_err(port)?);
            }
        }
        p._events = events;
        // SAFETY: the descriptor is only polled, never closed, and its listener lives as
        // long as `p`.
        let fd = |l: &Option<Listener<Svc>>| {
            l.as_ref()
                .map(|l| unsafe { l.file_descriptor().native_handle() })
        };
        p.listener_fd = fd(&p.state_listener)
            .or(fd(&p.torque_listener))
            .unwrap_or(-1);
        Ok(p)
    }

    /// Plant side: whether a controller side (torque publisher) is connected.
    pub fn controller_present(&self) -> bool {
        self.torque_service.dynamic_config().number_of_publishers() > 0
    }

    /// Plant side: whether a supervisor side (verdict publisher) is connected.
    pub fn supervisor_present(&self) -> bool {
        self.verdict_service.dynamic_config().number_of_publishers() > 0
    }

    /// Sends a state (and notifies state-ready when events are on).
    pub fn send_state(&self, s: &StateSample) -> Result<(), PublishError> {
        publish(&self.state_pub, s)?;
        notify(&self.state_ready)
    }

    /// Sends a torque (and notifies torque-ready when events are on).
    pub fn send_torque(&self, t: &TorqueSample) -> Result<(), PublishError> {
        publish(&self.torque_pub, t)?;
        notify(&self.torque_ready)
    }

    pub fn send_verdict(&self, v: &VerdictSample) -> Result<(), PublishError> {
        publish(&self.verdict_pub, v)
    }

    pub fn receive_state(&self) -> Result<Option<StateSample>, ReceiveError> {
        receive(&self.state_sub)
    }

    pub fn receive_torque(&self) -> Result<Option<TorqueSample>, ReceiveError> {
        receive(&self.torque_sub)
    }

    pub fn receive_verdict(&self) -> Result<Option<VerdictSample>, ReceiveError> {
        receive(&self.verdict_sub)
    }

    /// Controller side: blocks on state-ready up to `timeout` (iceoryx2's own timed wait).
    pub fn wait_state(&self, timeout: Duration) -> Result<bool, WaitError> {
        self.wait(&self.state_listener, timeout)
    }

    /// Plant side: blocks on torque-ready up to `timeout`.
    pub fn wait_torque(&self, timeout: Duration) -> Result<bool, WaitError> {
        self.wait(&self.torque_listener, timeout)
    }

    fn wait(&self, l: &Option<Listener<Svc>>, timeout: Duration) -> Result<bool, WaitError> {
        match self.event_wait {
            EventWait::PollFd => crate::ports::wait(l, self.listener_fd, timeout),
            EventWait::Iceoryx2 => {
                let l = l.as_ref().expect("this side has the listener");
                let mut any = false;
                l.timed_wait_all(|_| any = true, timeout)
                    .map_err(WaitError::Listener)?;
                Ok(any)
            }
        }
    }
}

/// Which end of a [`OneWay`] a thread holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    Sender,
    Receiver,
}

/// A raw one-way stream of nerve's command samples: a publisher that notifies an event, a
/// subscriber that waits for it in ppoll on the listener's descriptor, as the command
/// broker waits for its clients. No cell identity, no command slots, no broker: the
/// baseline of the command path (a client's publish to the broker's receipt).
pub struct OneWay {
    // Field order is drop order: ports, then services, then the node.
    publisher: Option<Publisher<Svc, CommandSample, ()>>,
    subscriber: Option<Subscriber<Svc, CommandSample, ()>>,
    notifier: Option<Notifier<Svc>>,
    listener: Option<Listener<Svc>>,
    listener_fd: i32,
    service: PubSubFactory<Svc, CommandSample, ()>,
    _ready: EventFactory,
    _node: Node<Svc>,
}

impl OneWay {
    /// Opens (or creates) the stream's services under `nerve-bench/<namespace>/` and
    /// `end`'s ports. The receiver's buffer holds what a broker's command slot holds.
    pub fn open(namespace: &str, end: End) -> Result<Self, PingPongError> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| failed("node", e))?;
        let name = |topic: &str| format!("nerve-bench/{namespace}/{topic}");
        let command: ServiceName = name("command")
            .as_str()
            .try_into()
            .map_err(|e| failed("command", e))?;
        let service = node
            .service_builder(&command)
            .publish_subscribe::<CommandSample>()
            .subscriber_max_buffer_size(crate::clients::CLIENT_BUFFER)
            .open_or_create()
            .map_err(|e| failed("command", e))?;
        let ready = event(&node, &name("command-ready"))?;
        let port = |e: crate::OpenError| PingPongError(e.to_string());
        let mut w = OneWay {
            publisher: None,
            subscriber: None,
            notifier: None,
            listener: None,
            listener_fd: -1,
            service,
            _ready: ready,
            _node: node,
        };
        match end {
            End::Sender => {
                w.publisher = Some(new_publisher(&w.service, "command").map_err(port)?);
                w.notifier = Some(new_notifier(&w._ready, "command-ready").map_err(port)?);
            }
            End::Receiver => {
                w.subscriber = Some(
                    new_subscriber(&w.service, crate::clients::CLIENT_BUFFER, "command")
                        .map_err(port)?,
                );
                let listener = new_listener(&w._ready, "command-ready").map_err(port)?;
                // SAFETY: the descriptor is only polled, never closed, and its listener
                // lives as long as `w`.
                w.listener_fd = unsafe { listener.file_descriptor().native_handle() };
                w.listener = Some(listener);
            }
        }
        Ok(w)
    }

    /// Sender: whether a receiver is connected.
    pub fn receiver_present(&self) -> bool {
        self.service.dynamic_config().number_of_subscribers() > 0
    }

    /// Sender: publishes `c` and notifies.
    pub fn send(&self, c: &CommandSample) -> Result<(), PublishError> {
        publish(&self.publisher, c)?;
        notify(&self.notifier)
    }

    /// Receiver: blocks in ppoll up to `timeout` for a notification.
    pub fn wait(&self, timeout: Duration) -> Result<bool, WaitError> {
        crate::ports::wait(&self.listener, self.listener_fd, timeout)
    }

    /// Receiver: the next command, if one is there.
    pub fn receive(&self) -> Result<Option<CommandSample>, ReceiveError> {
        receive(&self.subscriber)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_goes_out_and_its_torque_and_verdict_come_back() {
        for (i, wait) in [EventWait::Iceoryx2, EventWait::PollFd]
            .into_iter()
            .enumerate()
        {
            exchange(&format!("unit-{}-{i}", std::process::id()), wait);
        }
    }

    fn exchange(ns: &str, wait: EventWait) {
        let plant = PingPong::open(ns, Side::Plant, Some(wait)).unwrap();
        let controller = PingPong::open(ns, Side::Controller, Some(wait)).unwrap();
        let supervisor = PingPong::open(ns, Side::Supervisor, None).unwrap();
        assert!(plant.controller_present() && plant.supervisor_present());
        plant
            .send_state(&StateSample {
                seq: 7,
                ..Default::default()
            })
            .unwrap();
        assert!(controller.wait_state(Duration::from_secs(1)).unwrap());
        let state = controller.receive_state().unwrap().expect("a state");
        assert_eq!(supervisor.receive_state().unwrap().map(|s| s.seq), Some(7));
        controller
            .send_torque(&TorqueSample {
                seq: state.seq,
                ..Default::default()
            })
            .unwrap();
        supervisor
            .send_verdict(&VerdictSample {
                seq: state.seq,
                ..Default::default()
            })
            .unwrap();
        assert!(plant.wait_torque(Duration::from_secs(1)).unwrap());
        assert_eq!(plant.receive_torque().unwrap().map(|t| t.seq), Some(7));
        assert_eq!(plant.receive_verdict().unwrap().map(|v| v.seq), Some(7));
        assert_eq!(plant.receive_torque().unwrap(), None);
    }

    #[test]
    fn a_command_goes_one_way_and_wakes_the_receiver() {
        let ns = format!("unit-oneway-{}", std::process::id());
        let receiver = OneWay::open(&ns, End::Receiver).unwrap();
        let sender = OneWay::open(&ns, End::Sender).unwrap();
        assert!(sender.receiver_present());
        assert!(!receiver.wait(Duration::from_millis(1)).unwrap());
        sender
            .send(&CommandSample {
                id: 9,
                ..Default::default()
            })
            .unwrap();
        assert!(receiver.wait(Duration::from_secs(1)).unwrap());
        assert_eq!(receiver.receive().unwrap().map(|c| c.id), Some(9));
        assert_eq!(receiver.receive().unwrap(), None);
    }
}
