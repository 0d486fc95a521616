//! The wire types and iceoryx2 services of a cell: the only crate that knows iceoryx2 exists.
//!
//! Services live under `nerve/<namespace>/`: `state` (plant to all), `torque` (controller to
//! plant), `telemetry` (controller to supervisor), `verdict` (supervisor to all), and two
//! events, `state-ready` and `torque-ready`, for peers that block instead of polling. Each
//! process opens its [`Ports`] once at start; after that it only publishes, receives, notifies
//! and waits, none of which allocates (iceoryx2 0.9.3; 0.10.0 allocates per loan), and whose
//! errors are `Copy` enums.
//!
//! Every service carries the cell's name and a fingerprint of what the loop depends on as
//! iceoryx2 attributes ([`CellIdentity`]): a process of another cell cannot open a namespace
//! in use, and is told which cell holds it. Nodes are created with
//! `SignalHandlingMode::Disabled` so SIGINT/SIGTERM reach the process's own handler, and
//! stale resources of dead nodes (a kill -9) are cleaned up before opening, so the next run
//! starts without manual clean-up. iceoryx2 creates its shared memory with owner-only
//! permissions: another user can neither read nor publish into a cell.
//!
//! [`pingpong`] is the raw iceoryx2 baseline `nerve bench` measures these ports against: the
//! same samples over plain iceoryx2.
//!
//! Each sample lists its fields once ([`Fields`]); [`cdr`] turns samples into the
//! recording's ROS 2 messages (a `ros2msg` schema and CDR bytes) and back through that list.

pub mod cdr;
pub mod clients;
mod error;
pub mod frames;
pub mod pingpong;
mod ports;
mod wire;

pub use error::{OpenError, PortKind, PublishError, ReceiveError, ServiceError, WaitError};
pub use ports::{CellIdentity, Ports, Role, SUPERVISOR_BUFFER};
pub use wire::*;

/// CLOCK_MONOTONIC in nanoseconds: the clock of every stamp on the wire, comparable across
/// the processes of a host.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec; CLOCK_MONOTONIC always exists on Linux (vDSO: no syscall).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
