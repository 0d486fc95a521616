//! A SocketCAN raw socket (the `socketcan` crate opens it and sets its options; frames are
//! converted here, field by field, so nothing on the send and receive paths allocates).
//!
//! Error frames of every class are received (bus-off, error-passive, controller problems);
//! the kernel's loopback delivers this socket's frames to other sockets on the host, never
//! back to this one.

use std::os::fd::{AsFd, BorrowedFd};
use std::time::Duration;

use nix::errno::Errno;
use socketcan::frame::can_frame_default;
use socketcan::{CanFrame, CanSocket, Socket, SocketOptions};

use crate::OpenError;
use crate::bus::{
    BusCounters, CanBus, ReceiveError, Received, SendError, WaitError, count_send, errno_of,
    monotonic_ns, wait_fd_readable,
};
use crate::frame::{CanId, DataFrame, EXTENDED_ID_MAX, ErrorFrame, Frame, RemoteFrame};

const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// One raw socket on a SocketCAN interface (`can0`, `vcan0`, ...).
pub struct SocketCanBus {
    socket: CanSocket,
    counters: BusCounters,
}

impl SocketCanBus {
    pub fn open(interface: &str) -> Result<Self, OpenError> {
        // The socketcan crate looks the interface up before it creates the socket; without
        // AF_CAN that reports "no such device", which hides the real cause.
        if let Err(e) = socket2::Socket::new_raw(
            socket2::Domain::from(libc::AF_CAN),
            socket2::Type::RAW,
            Some(socket2::Protocol::from(libc::CAN_RAW)),
        ) && matches!(
            errno_of(&e),
            Errno::EAFNOSUPPORT | Errno::EPROTONOSUPPORT | Errno::EINVAL
        ) {
            return Err(OpenError::AfCanUnavailable {
                interface: interface.to_owned(),
            });
        }
        let socket = CanSocket::open(interface).map_err(|source| {
            if errno_of(&source) == Errno::ENODEV {
                OpenError::NoSuchInterface {
                    interface: interface.to_owned(),
                }
            } else {
                OpenError::SocketCan {
                    interface: interface.to_owned(),
                    source,
                }
            }
        })?;
        let configure = |step: &'static str| {
            move |source| OpenError::SocketCanSetup {
                interface: interface.to_owned(),
                step,
                source,
            }
        };
        socket
            .set_nonblocking(true)
            .map_err(configure("make the socket non-blocking"))?;
        socket
            .set_error_filter_accept_all()
            .map_err(configure("receive error frames"))?;
        Ok(Self {
            socket,
            counters: BusCounters::default(),
        })
    }

    /// A socket that already speaks SocketCAN's frame format (`struct can_frame`, one per
    /// datagram): a CAN_RAW socket opened elsewhere (a supervisor that holds the
    /// capability, systemd socket activation), or a test's fake where the kernel has no
    /// AF_CAN (one end of an AF_UNIX SOCK_SEQPACKET pair). Made non-blocking; send and
    /// receive run the same code as on `can0`.
    pub fn from_fd(fd: std::os::fd::OwnedFd) -> std::io::Result<Self> {
        let socket = CanSocket::from(fd);
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            counters: BusCounters::default(),
        })
    }

    /// The socket, for a caller that waits on several sources at once.
    pub fn fd(&self) -> BorrowedFd<'_> {
        self.socket.as_fd()
    }
}

fn to_socketcan(frame: &Frame) -> Result<CanFrame, SendError> {
    let mut raw = can_frame_default();
    let (id, len, data) = match frame {
        Frame::Data(f) => (f.id(), f.dlc(), f.data()),
        Frame::Remote(f) => {
            raw.can_id = CAN_RTR_FLAG;
            (f.id(), f.dlc(), &[][..])
        }
        Frame::Error(_) => return Err(SendError::Unsupported("an error frame")),
    };
    raw.can_id |= id.raw() | if id.is_extended() { CAN_EFF_FLAG } else { 0 };
    raw.can_dlc = len;
    raw.data[..data.len()].copy_from_slice(data);
    Ok(CanFrame::from(raw))
}

fn from_socketcan(raw: &libc::can_frame) -> Option<Frame> {
    let len = usize::from(raw.can_dlc.min(8));
    if raw.can_id & CAN_ERR_FLAG != 0 {
        return ErrorFrame::new(raw.can_id & EXTENDED_ID_MAX, raw.data)
            .ok()
            .map(Frame::Error);
    }
    let extended = raw.can_id & CAN_EFF_FLAG != 0;
    let mask = if extended { EXTENDED_ID_MAX } else { 0x7FF };
    let id = CanId::new(raw.can_id & mask, extended).ok()?;
    if raw.can_id & CAN_RTR_FLAG != 0 {
        RemoteFrame::new(id, len as u8).ok().map(Frame::Remote)
    } else {
        DataFrame::new(id, &raw.data[..len]).ok().map(Frame::Data)
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &Frame) -> Result<(), SendError> {
        let frame = to_socketcan(frame)?;
        count_send(self.socket.write_frame(&frame), &mut self.counters)
    }

    fn try_receive(&mut self) -> Result<Option<Received>, ReceiveError> {
        loop {
            let raw = match self.socket.read_raw_frame() {
                Ok(raw) => raw,
                Err(e) => match errno_of(&e) {
                    Errno::EAGAIN => return Ok(None),
                    Errno::EINTR => continue,
                    errno => return Err(ReceiveError::Failed(errno)),
                },
            };
            let timestamp_ns = monotonic_ns();
            // The kernel only delivers well-formed frames; anything else is counted.
            let Some(frame) = from_socketcan(&raw) else {
                self.counters.malformed += 1;
                continue;
            };
            self.counters.count_received(&frame);
            return Ok(Some(Received {
                frame,
                timestamp_ns,
            }));
        }
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, WaitError> {
        wait_fd_readable(self.socket.as_fd(), timeout)
    }

    fn counters(&self) -> BusCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways_with_the_kernel_flags() {
        let frames = [
            Frame::data(CanId::standard(0x181).unwrap(), &[1, 2, 3]).unwrap(),
            Frame::data(CanId::extended(0x1234_5678).unwrap(), &[0; 8]).unwrap(),
            Frame::remote(CanId::standard(0x701).unwrap(), 1).unwrap(),
            Frame::remote(CanId::extended(0x701).unwrap(), 0).unwrap(),
        ];
        for frame in frames {
            let socketcan = to_socketcan(&frame).unwrap();
            let raw: &libc::can_frame = socketcan.as_ref();
            assert_eq!(from_socketcan(raw), Some(frame));
        }
        let mut raw = can_frame_default();
        raw.can_id = CAN_ERR_FLAG | 0x40;
        raw.can_dlc = 8;
        raw.data[1] = 0x20;
        let Some(Frame::Error(e)) = from_socketcan(&raw) else {
            panic!("not an error frame")
        };
        assert!(e.is_bus_off());
        assert_eq!(e.data()[1], 0x20);
        assert_eq!(
            to_socketcan(&Frame::Error(e)).unwrap_err(),
            SendError::Unsupported("an error frame")
        );
    }
}
