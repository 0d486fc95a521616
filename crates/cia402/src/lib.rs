//! CANopen CiA 402 drives in cyclic synchronous torque mode (CST). The protocol is sans-IO:
//! every protocol type here takes frames and the time as arguments and returns frames; none
//! opens a socket, starts a thread or reads a clock (the plant adapter does, on top). nerve-can carries the frames; the plant adapter owns
//! the loop.
//!
//! - [`codec`]: the CiA 301 frames master and drives exchange (NMT, SYNC, expedited SDO
//!   with abort codes, PDOs, EMCY, heartbeat), typed, with decoders that never panic.
//! - [`eds`]: CiA 306 EDS and DCF files read, and held against what the master needs of a
//!   drive before anything is sent.
//! - [`factor`]: the factor group (0x608F, 0x6091, 0x6092, 0x60A8, 0x60A9) held against the
//!   cell's units: positions in increments, velocities in increments per second.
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
//! - [`brake`]: the brake check at a run's end (every joint watched with its drive disabled,
//!   a braked one that moves named).
//! - [`Cia402Adapter`]: the master behind nerve-plant's adapter contract, on the bus a
//!   cell's `[plant.cia402]` names, recording every frame into `can.log`; [`cell`] maps the
//!   cell config onto the master's and the simulated drives' parameters and runs the checks
//!   only the protocol can make (bus load, torque limit in per mille). The adapter is the
//!   one part of this crate that does I/O.
//!
//! Time is `u64` nanoseconds of one monotonic clock chosen by the host (CLOCK_MONOTONIC,
//! or simulated time in tests); frame receive times must come from the same clock.
//! Frames go out through a [`FrameSink`]: [`BusSink`] sends each on a nerve-can bus at
//! once and keeps the first send error; a `Vec<Frame>` collects them in tests.
//!
//! A plant adapter drives the master like this (here on the in-process bus with one
//! simulated drive hosted in the same loop; `nerve drive-sim` hosts them in a process of
//! its own, moving the arm one period per SYNC before handing the SYNC on):
//!
//! ```
//! use std::time::Duration;
//! use nerve_can::{CanBus, InProcessBus};
//! use nerve_cia402::*;
//!
//! let node = NodeId::new(1).unwrap();
//! let geometry = JointGeometry {
//!     gear_ratio: 100.0,
//!     increments_per_rev: 1 << 17,
//!     direction: Direction::Positive,
//!     offset_rad: 0.0,
//! };
//! let drive_params = DriveParams {
//!     node,
//!     geometry,
//!     expected_rated_torque_mnm: Some(2500),
//!     torque_limit_nm: Some(300.0),
//!     quick_stop_option: Some(6),
//!     fault_reaction_option: None,
//!     quick_stop_deceleration_rad_s2: Some(20.0),
//!     identity: Default::default(),
//!     eds: None,
//! };
//! let params = MasterParams::new(NodeId::new(127).unwrap(), Duration::from_millis(1), vec![drive_params]);
//! let mut master = Master::new(params).unwrap();
//!
//! let bus = InProcessBus::new(64);
//! let (mut master_bus, mut drive_bus) = (bus.endpoint(), bus.endpoint());
//! let mut drive = SimDrive::new(DriveConfig::new(node, geometry, 2500)).unwrap();
//! drive.power_on(0, &mut BusSink::new(&mut drive_bus));
//! // The drive's side: hand it every frame (a real host steps the arm on SYNC first).
//! let serve = |drive: &mut SimDrive, drive_bus: &mut nerve_can::InProcessEndpoint, now| {
//!     while let Some(r) = drive_bus.try_receive().unwrap() {
//!         drive.on_frame(now, &r.frame, &mut BusSink::new(drive_bus));
//!     }
//!     drive.poll(now, &mut BusSink::new(drive_bus));
//! };
//!
//! // Start: poll until done, feeding the master what arrives.
//! let mut now = 0;
//! while master.poll_start(now, &mut BusSink::new(&mut master_bus)).unwrap() != StartProgress::Done {
//!     serve(&mut drive, &mut drive_bus, now);
//!     while let Some(r) = master_bus.try_receive().unwrap() {
//!         master.on_frame(now, &r.frame);
//!     }
//!     now += 100_000;
//! }
//!
//! // One cycle.
//! master.begin_cycle(now, &mut BusSink::new(&mut master_bus)).unwrap();
//! serve(&mut drive, &mut drive_bus, now);
//! while !master.cycle_complete() {
//!     let r = master_bus.try_receive().unwrap().expect("the TPDOs");
//!     master.on_frame(now, &r.frame);
//! }
//! let state = master.end_cycle().unwrap();
//! assert_eq!(state.position, [0.0]);
//! master.command(&[12.3], &mut BusSink::new(&mut master_bus)).unwrap();
//! ```

mod adapter;
pub mod brake;
pub mod cell;
pub mod codec;
mod drive;
pub mod eds;
pub mod factor;
mod master;
pub mod noise;
pub mod objects;
mod sink;
pub mod state;
pub mod units;

pub use adapter::Cia402Adapter;
pub use codec::{AbortCode, Address, NodeId};
pub use drive::{
    Actuation, DriveConfig, DriveFaults, DriveStatus, EmcyFault, JointMeasurement, NodeState,
    SERVO_DRIVE_DEVICE_TYPE, SIM_DEVICE_NAME, SIM_IDENTITY, SIM_SERIAL_BASE, SimDrive,
    StaticMapping, WARNING_CLEARS_AFTER_NS, emcy_code,
};
pub use master::{
    CommandError, CycleFault, DriveParams, Identity, JointState, MappingList, Master, MasterParams,
    NodeSet, PROBE_SYNCS, ParamsError, SecondDeviceEvidence, StartError, StartProgress, UsedPdo,
};
pub use sink::{BusSink, DelayLine, FrameSink};
pub use state::DriveState;
pub use units::{BusLoad, BusLoadError, Direction, JointGeometry, JointScaling, UnitError};
