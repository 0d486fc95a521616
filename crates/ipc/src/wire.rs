//! The samples the processes exchange: `#[repr(C)]`, fixed size (up to `MAX_JOINTS`), with an
//! explicit iceoryx2 type name, a seq and CLOCK_MONOTONIC timestamps in every one.
//!
//! Each sample's fields are listed once, in its [`Fields::visit`]: the recording writes them
//! from it, the run's time series reads them back through it, and a new field is added in
//! one place. Arrays are visited only as far as their count (`joints`, `dim`) reaches.

use iceoryx2::prelude::ZeroCopySend;
pub use nerve_plant::MAX_JOINTS;
use nerve_plant::{FaultKind, HealthStatus, StopReason};

/// State flags.
pub mod flags {
    /// The plant has latched a safe stop; `stop_reason` and `stop_seq` say why and when.
    pub const SAFE_STOP: u32 = 1;
    /// The last sample of a run: the plant has ended; `tau_applied` is the last tick's torque.
    pub const END: u32 = 2;
}

/// "No joint" in a `u32` joint field.
pub const NO_JOINT: u32 = u32::MAX;

/// Plant to all: the measured state at tick `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::StateSample")]
pub struct StateSample {
    pub seq: u64,
    /// States this plant published before this one (its own count: a gap in it at a
    /// subscriber is a lost sample, whatever the seq says).
    pub index: u64,
    /// When the sample was published.
    pub t_ns: u64,
    /// When tick `seq` was scheduled and when the plant woke for it (realtime; 0 in lockstep).
    pub scheduled_ns: u64,
    pub wake_ns: u64,
    /// State-published-to-torque-received time of the previous tick, measured by the plant
    /// (0 when that torque was missed).
    pub roundtrip_ns: u64,
    /// Deadline misses (missing or late torques) so far.
    pub misses: u64,
    /// Overruns of the plant's own clock so far (it woke more than a period late).
    pub overruns: u64,
    /// The adapter's health counters so far.
    pub incomplete_measurements: u64,
    pub transport_errors: u64,
    /// How long this tick's measurement took (drives: SYNC to the last TPDO); 0 for the
    /// simulator.
    pub measure_ns: u64,
    pub joints: u32,
    pub flags: u32,
    /// `StopReason` code of the latched stop (0: none).
    pub stop_reason: u32,
    /// `HealthStatus` code of the adapter.
    pub health: u32,
    /// The adapter's fault, if faulted: `FaultKind` code (0: none), joint, device code.
    pub fault_kind: u32,
    pub fault_joint: u32,
    pub fault_code: u32,
    pub _pad: u32,
    pub stop_seq: u64,
    pub q: [f64; MAX_JOINTS],
    pub dq: [f64; MAX_JOINTS],
    /// The torque applied over the previous period, [t_seq-1, t_seq] (after hold and clamp).
    pub tau_applied: [f64; MAX_JOINTS],
    /// Each joint's device status (drives: the CiA 402 statusword); 0 for the simulator.
    pub statusword: [u32; MAX_JOINTS],
}

/// Controller to plant (and supervisor): the torque answering state `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::TorqueSample")]
pub struct TorqueSample {
    pub seq: u64,
    /// Torques this controller published before this one.
    pub index: u64,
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
    /// Telemetry samples this controller published before this one.
    pub index: u64,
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

/// The enumerations a `u32` field carries, so a recording can show names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codes {
    /// `StopReason`, 0 for none.
    StopReason,
    /// `HealthStatus`.
    Health,
    /// `FaultKind`, 0 for none.
    FaultKind,
}

impl Codes {
    /// The name of `code` ("none" for 0 where 0 means none); `None` for an unknown code.
    pub fn name(self, code: u32) -> Option<&'static str> {
        match self {
            Codes::StopReason if code == 0 => Some("none"),
            Codes::StopReason => StopReason::from_code(code).map(StopReason::name),
            Codes::Health => HealthStatus::from_code(code).map(HealthStatus::name),
            Codes::FaultKind if code == 0 => Some("none"),
            Codes::FaultKind => FaultKind::from_code(code).map(FaultKind::name),
        }
    }

    /// The code of `name`, the inverse of [`Codes::name`].
    pub fn code(self, name: &str) -> Option<u32> {
        match self {
            Codes::StopReason | Codes::FaultKind if name == "none" => Some(0),
            Codes::StopReason => StopReason::from_name(name).map(StopReason::code),
            Codes::Health => [
                HealthStatus::Ok,
                HealthStatus::Degraded,
                HealthStatus::Faulted,
            ]
            .into_iter()
            .find(|s| s.name() == name)
            .map(|s| s as u32),
            Codes::FaultKind => FaultKind::ALL
                .into_iter()
                .find(|k| k.name() == name)
                .map(FaultKind::code),
        }
    }
}

/// Something that reads or writes a sample field by field (a recording encoder or decoder).
/// A reader assigns through the `&mut`, a writer reads through it.
pub trait FieldVisitor {
    fn u64(&mut self, name: &'static str, v: &mut u64);
    fn u32(&mut self, name: &'static str, v: &mut u32);
    fn f64(&mut self, name: &'static str, v: &mut f64);
    /// An array field, as far as its count reaches.
    fn f64s(&mut self, name: &'static str, v: &mut [f64]);
    fn u32s(&mut self, name: &'static str, v: &mut [u32]);
    /// A `u32` holding one of `codes`.
    fn code(&mut self, name: &'static str, v: &mut u32, codes: Codes);
}

/// A sample with its field list.
pub trait Fields: Copy + Default {
    /// The recording's topic for this sample.
    const TOPIC: &'static str;
    /// The recording's schema name.
    const SCHEMA: &'static str;
    fn visit(&mut self, v: &mut impl FieldVisitor);
}

fn count(n: u32) -> usize {
    (n as usize).min(MAX_JOINTS)
}

impl Fields for StateSample {
    const TOPIC: &'static str = "/state";
    const SCHEMA: &'static str = "nerve.State";

    fn visit(&mut self, v: &mut impl FieldVisitor) {
        v.u64("seq", &mut self.seq);
        v.u64("index", &mut self.index);
        v.u64("t_ns", &mut self.t_ns);
        v.u64("scheduled_ns", &mut self.scheduled_ns);
        v.u64("wake_ns", &mut self.wake_ns);
        v.u64("roundtrip_ns", &mut self.roundtrip_ns);
        v.u64("misses", &mut self.misses);
        v.u64("overruns", &mut self.overruns);
        v.u64("incomplete_measurements", &mut self.incomplete_measurements);
        v.u64("transport_errors", &mut self.transport_errors);
        v.u64("measure_ns", &mut self.measure_ns);
        v.u32("joints", &mut self.joints);
        v.u32("flags", &mut self.flags);
        v.code("stop_reason", &mut self.stop_reason, Codes::StopReason);
        v.u64("stop_seq", &mut self.stop_seq);
        v.code("health", &mut self.health, Codes::Health);
        v.code("fault_kind", &mut self.fault_kind, Codes::FaultKind);
        v.u32("fault_joint", &mut self.fault_joint);
        v.u32("fault_code", &mut self.fault_code);
        let n = count(self.joints);
        v.f64s("q", &mut self.q[..n]);
        v.f64s("dq", &mut self.dq[..n]);
        v.f64s("tau_applied", &mut self.tau_applied[..n]);
        v.u32s("statusword", &mut self.statusword[..n]);
    }
}

impl Fields for TorqueSample {
    const TOPIC: &'static str = "/torque";
    const SCHEMA: &'static str = "nerve.Torque";

    fn visit(&mut self, v: &mut impl FieldVisitor) {
        v.u64("seq", &mut self.seq);
        v.u64("index", &mut self.index);
        v.u64("t_ns", &mut self.t_ns);
        v.u64("state_received_ns", &mut self.state_received_ns);
        v.u64("compute_ns", &mut self.compute_ns);
        v.u32("joints", &mut self.joints);
        let n = count(self.joints);
        v.f64s("tau", &mut self.tau[..n]);
    }
}

impl Fields for TelemetrySample {
    const TOPIC: &'static str = "/telemetry";
    const SCHEMA: &'static str = "nerve.Telemetry";

    fn visit(&mut self, v: &mut impl FieldVisitor) {
        v.u64("seq", &mut self.seq);
        v.u64("index", &mut self.index);
        v.u64("t_ns", &mut self.t_ns);
        v.u32("dim", &mut self.dim);
        let m = count(self.dim);
        v.f64s("e", &mut self.e[..m]);
        v.f64s("r", &mut self.r[..m]);
        v.f64s("m_hat", &mut self.m_hat[..m * m]);
        v.f64s("c_hat", &mut self.c_hat[..m * m]);
        v.f64s("g_hat", &mut self.g_hat[..m]);
        v.f64s("weight_norms", &mut self.weight_norms);
    }
}

impl Fields for VerdictSample {
    const TOPIC: &'static str = "/verdict";
    const SCHEMA: &'static str = "nerve.Verdict";

    fn visit(&mut self, v: &mut impl FieldVisitor) {
        v.u64("seq", &mut self.seq);
        v.u64("t_ns", &mut self.t_ns);
        v.code("stop_reason", &mut self.stop_reason, Codes::StopReason);
        v.u32("index", &mut self.index);
        v.u64("stop_seq", &mut self.stop_seq);
        v.f64("value", &mut self.value);
        v.f64("bound", &mut self.bound);
    }
}
