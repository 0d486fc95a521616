//! The bus contract every backend implements, its errors and counters.

use std::os::fd::BorrowedFd;
use std::time::Duration;

use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::time::TimeSpec;
use nix::time::{ClockId, clock_gettime};

use crate::datagram::DatagramError;
use crate::frame::Frame;

/// A frame as it came off the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    pub frame: Frame,
    /// CLOCK_MONOTONIC when the frame was read (or, in-process, put on the bus), in ns.
    pub timestamp_ns: u64,
}

/// Why a frame was not sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// The transmit queue is full (ENOBUFS / EAGAIN): a dead bus or a load above what it
    /// carries. Counted in [`BusCounters::tx_queue_full`]; retrying in a loop makes it worse.
    #[error("CAN transmit queue full (frame dropped)")]
    TxQueueFull,
    /// This backend cannot put such a frame on the bus (e.g. an error frame on SocketCAN).
    #[error("cannot send {0} on this bus")]
    Unsupported(&'static str),
    /// Any other failure of the interface (e.g. ENETDOWN).
    #[error("CAN send failed: {}", .0.desc())]
    Failed(Errno),
}

/// Why reading the bus failed (nothing waiting is not an error: `Ok(None)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReceiveError {
    #[error("CAN receive failed: {}", .0.desc())]
    Failed(Errno),
}

/// Why waiting for the bus failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WaitError {
    #[error("waiting for the CAN bus failed: {}", .0.desc())]
    Failed(Errno),
}

/// What a bus endpoint has counted since it was opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusCounters {
    pub sent: u64,
    pub received: u64,
    /// Sends refused with [`SendError::TxQueueFull`].
    pub tx_queue_full: u64,
    /// Frames lost before this endpoint read them (in-process: its queue was full).
    pub rx_dropped: u64,
    /// Error frames received (bus-off, error-passive, ...).
    pub error_frames: u64,
    /// Datagrams that were not a CAN frame (udp_multicast), skipped.
    pub malformed: u64,
    /// The reason the last malformed datagram was skipped.
    pub last_malformed: Option<DatagramError>,
    /// Frames this backend does not handle (CAN FD on udp_multicast), skipped.
    pub unsupported: u64,
}

impl BusCounters {
    pub(crate) fn count_received(&mut self, frame: &Frame) {
        self.received += 1;
        if matches!(frame, Frame::Error(_)) {
            self.error_frames += 1;
        }
    }
}

/// A CAN bus endpoint. Every method returns at once except [`CanBus::wait_readable`];
/// after `open` none of them allocates.
pub trait CanBus {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &Frame) -> Result<(), SendError>;

    /// The next frame waiting, if any.
    fn try_receive(&mut self) -> Result<Option<Received>, ReceiveError>;

    /// Blocks until a frame may be waiting or `timeout` has passed (sub-millisecond
    /// timeouts are honoured). `Ok(true)`: call [`CanBus::try_receive`]; `Ok(false)`: the
    /// timeout passed or a signal interrupted the wait.
    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, WaitError>;

    fn counters(&self) -> BusCounters;
}

/// CLOCK_MONOTONIC in nanoseconds, the time base of [`Received::timestamp_ns`].
pub fn monotonic_ns() -> u64 {
    // clock_gettime(CLOCK_MONOTONIC) cannot fail with a valid clock id.
    let now = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(TimeSpec::new(0, 0));
    now.tv_sec() as u64 * 1_000_000_000 + now.tv_nsec() as u64
}

/// Waits until `fd` is readable, with nanosecond resolution (ppoll, unlike poll's
/// milliseconds). An interrupted wait reports "not readable".
pub(crate) fn wait_fd_readable(fd: BorrowedFd<'_>, timeout: Duration) -> Result<bool, WaitError> {
    let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
    match ppoll(&mut fds, Some(TimeSpec::from_duration(timeout)), None) {
        Ok(n) => Ok(n > 0),
        Err(Errno::EINTR) => Ok(false),
        Err(errno) => Err(WaitError::Failed(errno)),
    }
}

/// Counts a send's outcome; ENOBUFS and EAGAIN are a full transmit queue.
pub(crate) fn count_send(
    result: std::io::Result<()>,
    counters: &mut BusCounters,
) -> Result<(), SendError> {
    match result.map_err(|e| errno_of(&e)) {
        Ok(()) => {
            counters.sent += 1;
            Ok(())
        }
        Err(Errno::ENOBUFS | Errno::EAGAIN) => {
            counters.tx_queue_full += 1;
            Err(SendError::TxQueueFull)
        }
        Err(errno) => Err(SendError::Failed(errno)),
    }
}

/// The errno behind an I/O error from the standard library (EIO when it carries none).
pub(crate) fn errno_of(error: &std::io::Error) -> Errno {
    Errno::from_raw(error.raw_os_error().unwrap_or(libc::EIO))
}
