//! CANopen CiA 402 drives in cyclic synchronous torque mode (CST), sans-IO: every type
//! here takes frames and the time as arguments and returns frames; none opens a socket,
//! starts a thread or reads a clock. nerve-can carries the frames; the plant adapter owns
//! the loop.
//!
//! - [`codec`]: the CiA 301 frames master and drives exchange (NMT, SYNC, expedited SDO
//!   with abort codes, PDOs, EMCY, heartbeat), typed, with decoders that never panic.
//! - [`objects`]: the object dictionary entries the master sets up (0x1000 ... 0x6077).
//! - [`state`]: the CiA 402 state machine (statusword masks, controlword commands).
//! - [`units`]: joint torque <-> per mille of the rated torque, joint angle <-> increments,
//!   velocity, the torque-limit check and the bus-load check of CAN.md.
//! - [`Master`]: start (NMT, SDO set-up, enable walk) and the per-cycle exchange (SYNC,
//!   TPDOs in, joint state out, RPDOs), quick stop, disable, at rest; allocation-free per
//!   cycle.
//! - [`SimDrive`]: a simulated drive node speaking the same protocol (SDO server, PDO
//!   mapping, state machine, heartbeat producer and consumer with the 0x6007 reaction,
//!   EMCY, fault hooks), for tests and `nerve drive-sim`.
//!
//! Time is `u64` nanoseconds of one monotonic clock chosen by the host (CLOCK_MONOTONIC,
//! or simulated time in tests); frame receive times must come from the same clock.

pub mod codec;
mod drive;
mod master;
pub mod objects;
mod sink;
pub mod state;
pub mod units;

pub use codec::{AbortCode, Address, NodeId};
pub use drive::{
    Actuation, DriveConfig, DriveFaults, DriveStatus, EmcyFault, JointMeasurement, NodeState,
    SERVO_DRIVE_DEVICE_TYPE, SimDrive, emcy_code,
};
pub use master::{
    CommandError, CycleFault, DriveParams, JointState, Master, MasterParams, NodeSet, ParamsError,
    StartError, StartProgress,
};
pub use sink::{BusSink, FrameSink};
pub use state::DriveState;
pub use units::{BusLoad, BusLoadError, Direction, JointGeometry, JointScaling, UnitError};
