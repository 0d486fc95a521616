//! The samples the processes exchange: `#[repr(C)]`, fixed size (up to `MAX_JOINTS`), with an
//! explicit iceoryx2 type name, a seq and CLOCK_MONOTONIC timestamps in every one.

use iceoryx2::prelude::ZeroCopySend;

/// Joints a sample carries at most.
pub const MAX_JOINTS: usize = 8;

/// State flags.
pub mod flags {
    /// The plant has latched a safe stop; `stop_reason` and `stop_seq` say why and when.
    pub const SAFE_STOP: u32 = 1;
    /// The last sample of a run: the plant has ended; `tau_applied` is the last tick's torque.
    pub const END: u32 = 2;
}

/// Why a safe stop was latched. The numbers are wire values: never reuse one.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    None = 0,
    /// `plant.max_missed_cycles` consecutive missing or late torques.
    DeadlineMiss = 1,
    /// The controller sent a NaN or infinite torque.
    NonFiniteTorque = 2,
    /// No verdict from the supervisor within `supervisor.heartbeat_timeout_ms`.
    SupervisorSilent = 3,
    /// The supervisor's bounds, relayed by the plant.
    TrackingError = 4,
    JointPosition = 5,
    JointVelocity = 6,
    Torque = 7,
    /// Lockstep: no torque or verdict within `plant.lockstep_timeout_s`.
    LockstepTimeout = 8,
    /// The simulated plant itself failed (non-finite state).
    PlantFault = 9,
}

impl StopReason {
    pub fn from_wire(v: u32) -> Self {
        use StopReason::*;
        [
            None,
            DeadlineMiss,
            NonFiniteTorque,
            SupervisorSilent,
            TrackingError,
            JointPosition,
            JointVelocity,
            Torque,
            LockstepTimeout,
            PlantFault,
        ]
        .into_iter()
        .find(|r| *r as u32 == v)
        .unwrap_or(PlantFault)
    }

    pub fn name(self) -> &'static str {
        match self {
            StopReason::None => "none",
            StopReason::DeadlineMiss => "deadline_miss",
            StopReason::NonFiniteTorque => "non_finite_torque",
            StopReason::SupervisorSilent => "supervisor_silent",
            StopReason::TrackingError => "tracking_error",
            StopReason::JointPosition => "joint_position",
            StopReason::JointVelocity => "joint_velocity",
            StopReason::Torque => "torque",
            StopReason::LockstepTimeout => "lockstep_timeout",
            StopReason::PlantFault => "plant_fault",
        }
    }
}

/// Plant to all: the measured state at tick `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::StateSample")]
pub struct StateSample {
    pub seq: u64,
    /// When the sample was published.
    pub t_ns: u64,
    /// When tick `seq` was scheduled and when the plant woke for it (realtime; 0 in lockstep).
    pub scheduled_ns: u64,
    pub wake_ns: u64,
    /// State-published-to-torque-received time of the previous tick, measured by the plant
    /// (0 when that torque was missed).
    pub roundtrip_ns: u64,
    /// Deadline misses so far.
    pub misses: u64,
    pub joints: u32,
    pub flags: u32,
    pub stop_reason: u32,
    pub _pad: u32,
    pub stop_seq: u64,
    pub q: [f64; MAX_JOINTS],
    pub dq: [f64; MAX_JOINTS],
    /// The torque applied over the previous period, [t_seq-1, t_seq] (after hold and clamp).
    pub tau_applied: [f64; MAX_JOINTS],
}

/// Controller to plant (and supervisor): the torque answering state `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::TorqueSample")]
pub struct TorqueSample {
    pub seq: u64,
    pub t_ns: u64,
    /// When the controller received state `seq`.
    pub state_received_ns: u64,
    /// The controller's compute time for this tick.
    pub compute_ns: u64,
    pub joints: u32,
    pub _pad: u32,
    pub tau: [f64; MAX_JOINTS],
}

/// Controller to supervisor: what the controller computed at tick `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::TelemetrySample")]
pub struct TelemetrySample {
    pub seq: u64,
    pub t_ns: u64,
    /// Dimension of the controller's space.
    pub dim: u32,
    pub _pad: u32,
    pub e: [f64; MAX_JOINTS],
    pub r: [f64; MAX_JOINTS],
    /// M, C estimates row-major (dim x dim) and G (dim).
    pub m_hat: [f64; MAX_JOINTS * MAX_JOINTS],
    pub c_hat: [f64; MAX_JOINTS * MAX_JOINTS],
    pub g_hat: [f64; MAX_JOINTS],
    pub weight_norms: [f64; 3],
}

/// Supervisor to all: the verdict on state `seq`, the supervisor's heartbeat.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::VerdictSample")]
pub struct VerdictSample {
    pub seq: u64,
    pub t_ns: u64,
    /// 0: ok; otherwise a latched safe stop with `StopReason` code.
    pub stop_reason: u32,
    /// The joint (from 0) or axis the violation was on, if any.
    pub index: u32,
    pub stop_seq: u64,
    /// The offending value and its bound.
    pub value: f64,
    pub bound: f64,
}

macro_rules! zeroed {
    ($($t:ty),*) => {$(
        impl Default for $t {
            fn default() -> Self {
                // Plain old data: all fields are integers and floats.
                unsafe { core::mem::zeroed() }
            }
        }
    )*};
}
zeroed!(StateSample, TorqueSample, TelemetrySample, VerdictSample);
