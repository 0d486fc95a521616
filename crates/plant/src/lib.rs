//! The plant side of nerve, without any I/O: what an adapter must do, and what the plant
//! process decides every cycle.
//!
//! - [`PlantAdapter`] is the contract between the plant process and whatever moves the
//!   joints: the simulator (nerve-sim) or CiA 402 drives on a CAN bus. An adapter is built
//!   from the cell config, `start`ed (which may take seconds on hardware and allocates
//!   everything the cycle needs), then driven once per tick: `measure` the state, `apply` the
//!   torque over the period. `safe_stop` hands the arm to the adapter's own stop (a brake, a
//!   quick stop), which runs whatever torque it is given afterwards; `stop` disables at the
//!   end. Faults are reported in one neutral, `Copy` type ([`PlantFault`]: which joint, what,
//!   a vendor code) that a simulator and a drive fill alike, and [`Health`] is read every
//!   cycle and published with the state.
//! - [`SafetyPolicy`] is the plant's safety logic as a state machine the process loop drives
//!   step by step: the deadline arithmetic, missing and late torques, the supervisor's
//!   heartbeat (by seq, so a stall of the plant itself is not the supervisor's silence), the
//!   torque clamp, the non-finite check, the fade to [`MissHold`]'s hold law while torques
//!   are missing, the plant's own overruns and the latch (first reason
//!   wins). It records facts only ([`StopCause`] is `Copy`); text is made after the loop. The
//!   loop in the binary only moves samples between the ports, the adapter and this policy,
//!   which is why the policy can be unit-tested with scripted inputs and no processes.
//! - [`RunEnd`] decides when a run that ends (its duration, a signal) has brought the arm to
//!   rest under control, and when it took too long.
//! - [`StopReason`] names every way a run can end in a safe stop, with the stable numbers
//!   the wire carries.

mod adapter;
mod end;
mod hold;
mod limits;
mod reason;
mod safety;

pub use adapter::{
    BrakeCheck, Diagnostics, FaultKind, Health, HealthStatus, Measurement, PlantAdapter,
    PlantFault, StartError, StatusBitCounts,
};
pub use end::{EndStep, RunEnd};
pub use hold::MissHold;
pub use limits::TorqueLimit;
pub use nerve_model::MAX_JOINTS;
pub use reason::StopReason;
pub use safety::{
    Awaited, Latched, SafetyParams, SafetyPolicy, StopCause, SupervisorStop, TorqueOffer, Verdict,
};
