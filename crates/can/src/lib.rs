//! Classic CAN for nerve: frames, a bus contract, three backends and a bus recorder.
//!
//! - [`Frame`]: data frames (11- or 29-bit [`CanId`], 0 to 8 bytes), remote frames and
//!   SocketCAN error frames. Copy values without heap; every constructor validates.
//! - [`CanBus`]: non-blocking [`CanBus::send`] and [`CanBus::try_receive`] (each frame with
//!   its CLOCK_MONOTONIC receive time), [`CanBus::wait_readable`] with a sub-millisecond
//!   timeout (ppoll), and [`BusCounters`]. Each operation has its own error enum; a full
//!   transmit queue is [`SendError::TxQueueFull`], counted and never retried.
//! - Backends: [`SocketCanBus`] (Linux SocketCAN via the `socketcan` crate),
//!   [`UdpMulticastBus`] (python-can's `udp_multicast` virtual bus, the same datagrams,
//!   group and port, see [`datagram`]) and [`InProcessBus`] (endpoints in one process, for
//!   tests). [`AnyBus::open`] picks one from a [`BusSpec`]. After opening, sending and
//!   receiving allocate nothing on any backend (tested with the counting allocator).
//! - [`Recorder`]: every frame a [`RecordingBus`] sends or receives, in candump log format,
//!   written by a thread of its own so the real-time thread neither formats nor writes.
//!
//! Nothing here knows CANopen; nerve-cia402 builds the protocol on top.

mod bus;
pub mod datagram;
mod frame;
mod in_process;
mod recorder;
mod socketcan_bus;
pub mod testing;
mod udp_multicast;

use std::net::SocketAddr;
use std::time::Duration;

pub use bus::{BusCounters, CanBus, ReceiveError, Received, SendError, WaitError, monotonic_ns};
pub use frame::{
    CanId, DLC_MAX, DataFrame, EXTENDED_ID_MAX, ErrorFrame, Frame, FrameError, RemoteFrame,
    STANDARD_ID_MAX, controller_status, error_class,
};
pub use in_process::{InProcessBus, InProcessEndpoint};
pub use recorder::{
    Recorder, RecorderError, RecorderReport, RecorderTap, RecordingBus, write_candump_line,
};
pub use socketcan_bus::SocketCanBus;
pub use udp_multicast::{
    DEFAULT_GROUP_V4, DEFAULT_GROUP_V6, DEFAULT_PORT, UdpMulticastBus, UdpMulticastConfig,
};

/// Why a bus could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error(
        "cannot open SocketCAN interface {interface}: AF_CAN is unavailable in this kernel \
         (no SocketCAN support; load the can and can_raw modules or use the udp_multicast bus)"
    )]
    AfCanUnavailable { interface: String },
    #[error(
        "cannot open SocketCAN interface {interface}: no such interface \
         (ip link set {interface} up type can bitrate 1000000)"
    )]
    NoSuchInterface { interface: String },
    #[error("cannot open SocketCAN interface {interface}: {source}")]
    SocketCan {
        interface: String,
        source: std::io::Error,
    },
    #[error("SocketCAN interface {interface}: cannot {step}: {source}")]
    SocketCanSetup {
        interface: String,
        step: &'static str,
        source: std::io::Error,
    },
    #[error("udp_multicast bus: {group} is not a multicast address")]
    NotMulticast { group: SocketAddr },
    #[error("udp_multicast bus {group}: cannot {step}: {source}")]
    UdpMulticast {
        group: SocketAddr,
        step: &'static str,
        source: std::io::Error,
    },
    #[error("no multicast network for the udp_multicast bus: IPv6: {v6}; IPv4: {v4}")]
    NoMulticastNetwork {
        v6: Box<OpenError>,
        v4: Box<OpenError>,
    },
}

/// Which bus to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusSpec {
    SocketCan { interface: String },
    UdpMulticast(UdpMulticastConfig),
}

/// Any backend behind one type, for code that picks the bus from its configuration.
pub enum AnyBus {
    SocketCan(SocketCanBus),
    UdpMulticast(UdpMulticastBus),
    InProcess(InProcessEndpoint),
}

impl AnyBus {
    pub fn open(spec: &BusSpec) -> Result<Self, OpenError> {
        Ok(match spec {
            BusSpec::SocketCan { interface } => Self::SocketCan(SocketCanBus::open(interface)?),
            BusSpec::UdpMulticast(config) => Self::UdpMulticast(UdpMulticastBus::open(config)?),
        })
    }

    fn inner(&mut self) -> &mut dyn CanBus {
        match self {
            Self::SocketCan(b) => b,
            Self::UdpMulticast(b) => b,
            Self::InProcess(b) => b,
        }
    }
}

impl CanBus for AnyBus {
    fn send(&mut self, frame: &Frame) -> Result<(), SendError> {
        self.inner().send(frame)
    }

    fn try_receive(&mut self) -> Result<Option<Received>, ReceiveError> {
        self.inner().try_receive()
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, WaitError> {
        self.inner().wait_readable(timeout)
    }

    fn counters(&self) -> BusCounters {
        match self {
            Self::SocketCan(b) => b.counters(),
            Self::UdpMulticast(b) => b.counters(),
            Self::InProcess(b) => b.counters(),
        }
    }
}

impl From<InProcessEndpoint> for AnyBus {
    fn from(endpoint: InProcessEndpoint) -> Self {
        Self::InProcess(endpoint)
    }
}
