//! A CAN bus over UDP multicast, wire-compatible with python-can's `udp_multicast` interface.
//!
//! Like python-can, each endpoint joins the group on a socket bound to the group's port with
//! SO_REUSEADDR and SO_REUSEPORT, so any number of processes share one bus. Unlike
//! python-can, which reads its own frames back, an endpoint sends from a second socket
//! connected to the group: its source address (the kernel's choice, read back with
//! getsockname) identifies the endpoint's own datagrams, which the receive side drops, as a
//! SocketCAN socket does not see its own frames.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::os::fd::{AsFd, BorrowedFd};
use std::time::Duration;

use nix::errno::Errno;
use nix::time::{ClockId, clock_gettime};
use socket2::{Domain, Protocol, Socket, Type};

use crate::OpenError;
use crate::bus::{
    BusCounters, CanBus, ReceiveError, Received, SendError, WaitError, count_send, errno_of,
    monotonic_ns, wait_fd_readable,
};
use crate::datagram::{self, DatagramError, MAX_DATAGRAM_LEN};
use crate::frame::Frame;

/// python-can's default group (`UdpMulticastBus.DEFAULT_GROUP_IPv6`), site-local scope.
pub const DEFAULT_GROUP_V6: Ipv6Addr = Ipv6Addr::new(
    0xff15, 0x7079, 0x7468, 0x6f6e, 0x6465, 0x6d6f, 0x6d63, 0x6173,
);
/// python-can's IPv4 group (`UdpMulticastBus.DEFAULT_GROUP_IPv4`), for hosts without IPv6.
pub const DEFAULT_GROUP_V4: Ipv4Addr = Ipv4Addr::new(239, 74, 163, 2);
/// python-can's default port.
pub const DEFAULT_PORT: u16 = 43113;

/// Larger than any datagram python-can sends (a 64-byte CAN FD frame is about 230 bytes).
const RECEIVE_BUFFER_LEN: usize = 2048;

/// Where the bus lives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpMulticastConfig {
    /// The multicast group; `None` for python-can's IPv6 default, falling back to its IPv4
    /// group where IPv6 multicast is unavailable.
    pub group: Option<IpAddr>,
    pub port: u16,
    /// IPv6 hop limit / IPv4 TTL: 1 keeps the bus on the local network segment.
    pub hop_limit: u32,
    /// Deliver frames to other endpoints on this host (python-can leaves it on).
    pub loopback: bool,
}

impl Default for UdpMulticastConfig {
    fn default() -> Self {
        Self {
            group: None,
            port: DEFAULT_PORT,
            hop_limit: 1,
            loopback: true,
        }
    }
}

/// One endpoint on a udp_multicast bus.
pub struct UdpMulticastBus {
    receiver: UdpSocket,
    sender: UdpSocket,
    own_source: SocketAddr,
    group: SocketAddr,
    counters: BusCounters,
    /// On the heap, allocated at open: keeps the bus value small.
    datagram: Box<[u8; RECEIVE_BUFFER_LEN]>,
}

impl UdpMulticastBus {
    pub fn open(config: &UdpMulticastConfig) -> Result<Self, OpenError> {
        match config.group {
            Some(group) => Self::open_group(SocketAddr::new(group, config.port), config),
            None => {
                let v6 = SocketAddr::new(DEFAULT_GROUP_V6.into(), config.port);
                Self::open_group(v6, config).or_else(|v6_error| {
                    let v4 = SocketAddr::new(DEFAULT_GROUP_V4.into(), config.port);
                    Self::open_group(v4, config).map_err(|v4_error| OpenError::NoMulticastNetwork {
                        v6: Box::new(v6_error),
                        v4: Box::new(v4_error),
                    })
                })
            }
        }
    }

    /// The group and port this endpoint joined.
    pub fn group(&self) -> SocketAddr {
        self.group
    }

    /// The receive socket, for a caller that waits on several sources at once.
    pub fn receive_fd(&self) -> BorrowedFd<'_> {
        self.receiver.as_fd()
    }

    fn open_group(group: SocketAddr, config: &UdpMulticastConfig) -> Result<Self, OpenError> {
        if !group.ip().is_multicast() {
            return Err(OpenError::NotMulticast { group });
        }
        let fail = |step: &'static str| {
            move |source: std::io::Error| OpenError::UdpMulticast {
                group,
                step,
                source,
            }
        };
        let domain = Domain::for_address(group);
        let receiver = Socket::new(domain, Type::DGRAM, Some(Protocol::UDP))
            .map_err(fail("create the receive socket"))?;
        receiver
            .set_reuse_address(true)
            .and_then(|()| receiver.set_reuse_port(true))
            .map_err(fail("share the port (SO_REUSEADDR, SO_REUSEPORT)"))?;
        match group.ip() {
            IpAddr::V6(ip) => {
                receiver
                    .set_only_v6(true)
                    .map_err(fail("set IPV6_V6ONLY"))?;
                // Only this group's datagrams, not those of every group joined on the host.
                receiver
                    .set_multicast_all_v6(false)
                    .map_err(fail("clear IPV6_MULTICAST_ALL"))?;
                receiver
                    .bind(&SocketAddr::new(Ipv6Addr::UNSPECIFIED.into(), group.port()).into())
                    .map_err(fail("bind the port"))?;
                receiver
                    .join_multicast_v6(&ip, 0)
                    .map_err(fail("join the group"))?;
            }
            IpAddr::V4(ip) => {
                receiver
                    .set_multicast_all_v4(false)
                    .map_err(fail("clear IP_MULTICAST_ALL"))?;
                receiver
                    .bind(&SocketAddr::new(Ipv4Addr::UNSPECIFIED.into(), group.port()).into())
                    .map_err(fail("bind the port"))?;
                receiver
                    .join_multicast_v4(&ip, &Ipv4Addr::UNSPECIFIED)
                    .map_err(fail("join the group"))?;
            }
        }
        receiver
            .set_nonblocking(true)
            .map_err(fail("make the receive socket non-blocking"))?;

        let sender = Socket::new(domain, Type::DGRAM, Some(Protocol::UDP))
            .map_err(fail("create the send socket"))?;
        match group.ip() {
            IpAddr::V6(_) => sender
                .set_multicast_hops_v6(config.hop_limit)
                .and_then(|()| sender.set_multicast_loop_v6(config.loopback)),
            IpAddr::V4(_) => sender
                .set_multicast_ttl_v4(config.hop_limit)
                .and_then(|()| sender.set_multicast_loop_v4(config.loopback)),
        }
        .map_err(fail("set the hop limit and loopback"))?;
        sender
            .connect(&group.into())
            .map_err(fail("route to the group"))?;
        sender
            .set_nonblocking(true)
            .map_err(fail("make the send socket non-blocking"))?;
        let sender: UdpSocket = sender.into();
        let own_source = sender
            .local_addr()
            .map_err(fail("read the send socket's address"))?;
        Ok(Self {
            receiver: receiver.into(),
            sender,
            own_source,
            group,
            counters: BusCounters::default(),
            datagram: Box::new([0; RECEIVE_BUFFER_LEN]),
        })
    }
}

/// Seconds since the epoch, for the datagram's informational `timestamp`.
fn realtime_s() -> f64 {
    clock_gettime(ClockId::CLOCK_REALTIME)
        .map(|t| t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9)
        .unwrap_or(0.0)
}

impl CanBus for UdpMulticastBus {
    fn send(&mut self, frame: &Frame) -> Result<(), SendError> {
        let mut out = [0; MAX_DATAGRAM_LEN];
        let len = datagram::encode(frame, realtime_s(), &mut out);
        let result = self.sender.send(&out[..len]).map(|_| ());
        count_send(result, &mut self.counters)
    }

    fn try_receive(&mut self) -> Result<Option<Received>, ReceiveError> {
        loop {
            let (len, source) = match self.receiver.recv_from(&mut self.datagram[..]) {
                Ok(got) => got,
                Err(e) => match errno_of(&e) {
                    Errno::EAGAIN => return Ok(None),
                    Errno::EINTR => continue,
                    errno => return Err(ReceiveError::Failed(errno)),
                },
            };
            if source.ip() == self.own_source.ip() && source.port() == self.own_source.port() {
                continue;
            }
            let timestamp_ns = monotonic_ns();
            match datagram::decode(&self.datagram[..len]) {
                Ok(frame) => {
                    self.counters.count_received(&frame);
                    return Ok(Some(Received {
                        frame,
                        timestamp_ns,
                    }));
                }
                Err(DatagramError::CanFd) => self.counters.unsupported += 1,
                Err(e) => {
                    self.counters.malformed += 1;
                    self.counters.last_malformed = Some(e);
                }
            }
        }
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, WaitError> {
        wait_fd_readable(self.receiver.as_fd(), timeout)
    }

    fn counters(&self) -> BusCounters {
        self.counters
    }
}
