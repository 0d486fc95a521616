//! The samples the processes exchange: `#[repr(C)]`, fixed size (up to `MAX_JOINTS`), with an
//! explicit iceoryx2 type name, a seq and CLOCK_MONOTONIC timestamps in every one.
//!
//! Each sample's fields are listed once, in its [`Fields::visit`]: the recording writes them
//! from it, the run's time series reads them back through it, and a new field is added in
//! one place. Arrays are visited only as far as their count (`joints`, `dim`) reaches.

use iceoryx2::prelude::ZeroCopySend;
use nerve_motion::{Command, CommandKind, Point, Scaling};
pub use nerve_plant::MAX_JOINTS;
use nerve_plant::{FaultKind, HealthStatus, StopReason};

/// State flags.
pub mod flags {
    /// The plant has latched a safe stop; `stop_reason` and `stop_seq` say why and when.
    pub const SAFE_STOP: u32 = 1;
    /// The last sample of a run: the plant has ended; `tau_applied` is the last tick's torque.
    pub const END: u32 = 2;
    /// The run is ending (its duration, a signal): the controller holds, the plant waits for
    /// the arm to come to rest.
    pub const ENDING: u32 = 4;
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

/// The most waypoints a command carries.
pub const MAX_WAYPOINTS: usize = nerve_motion::MAX_WAYPOINTS;
/// Bytes of a client's name.
pub const NAME_BYTES: usize = 32;

/// State flags of a [`StatusSample`].
pub mod status_flags {
    /// The plant has latched a safe stop.
    pub const SAFE_STOP: u32 = 1;
    /// The run is ending: the arm is being brought to rest; no more motions are taken.
    pub const ENDING: u32 = 2;
    /// The active motion is done: its generator has finished and |e| is below
    /// `motion.tolerance`.
    pub const DONE: u32 = 4;
}

/// A client to the cell: a request (claim, release, keep-alive, or a motion), on the
/// command service the controller's command broker reads (never the loop itself).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::CommandSample")]
pub struct CommandSample {
    /// The sending client's id (random, chosen once per client; never 0).
    pub client: u64,
    /// Commands this client sent before this one (a gap at the broker is a lost command).
    pub seq: u64,
    /// The command's id, chosen by the client: replies and status name it.
    pub id: u64,
    /// CLOCK_MONOTONIC when sent.
    pub sent_ns: u64,
    /// Start at this tick (`u64::MAX`: as soon as the loop takes it). A script's commands.
    pub at_seq: u64,
    /// `nerve_motion::CommandKind` code.
    pub kind: u32,
    /// 0: joint space (rad), 1: task space (m).
    pub space: u32,
    /// Values per point.
    pub count: u32,
    /// Points in `values` (1 for a move or a servo).
    pub points: u32,
    /// Fractions (0, 1] of the motion limits (move, waypoints, trajectory).
    pub velocity_scaling: f64,
    pub acceleration_scaling: f64,
    /// Servo: bit 0 set when `velocity` holds the velocity to arrive with, bit 1 when
    /// `acceleration` holds the acceleration (a path's own: a circle's centripetal one).
    pub derivatives: u32,
    /// The client's process id (claim), for who holds control.
    pub pid: u32,
    /// The client's name (claim), UTF-8, NUL-padded.
    pub name: [u8; NAME_BYTES],
    pub values: [f64; MAX_WAYPOINTS * MAX_JOINTS],
    pub velocity: [f64; MAX_JOINTS],
    pub acceleration: [f64; MAX_JOINTS],
}

/// [`CommandSample::space`] codes: what the values are.
pub mod space {
    /// Joint angles, rad (one per joint).
    pub const JOINT: u32 = 0;
    /// The end effector's position, m (x, y).
    pub const TASK: u32 = 1;
}

/// [`CommandSample::derivatives`] bits.
pub mod derivatives {
    pub const VELOCITY: u32 = 1;
    pub const ACCELERATION: u32 = 2;
}

/// The broker to clients: one per command, when it was refused or queued, and again when
/// the loop started it (or refused it there).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::ReplySample")]
pub struct ReplySample {
    /// The client and command it answers.
    pub client: u64,
    pub id: u64,
    /// Replies the broker published before this one.
    pub index: u64,
    pub t_ns: u64,
    /// [`reply::QUEUED`], [`reply::STARTED`], [`reply::GRANTED`], [`reply::RELEASED`] or
    /// [`reply::REFUSED`].
    pub result: u32,
    /// `nerve_motion::Reason` code when refused.
    pub reason: u32,
    /// The axis, joint or waypoint concerned, and the numbers (see `Reason`).
    pub index_of: u32,
    /// The holder's pid when refused for `held_by_other`.
    pub holder_pid: u32,
    pub value: f64,
    pub bound: f64,
    /// The loop's tick it started at (started).
    pub seq: u64,
    /// The holder's id and name when refused for `held_by_other`.
    pub holder: u64,
    pub holder_name: [u8; NAME_BYTES],
}

/// [`ReplySample::result`] values.
pub mod reply {
    /// Valid and queued for the loop.
    pub const QUEUED: u32 = 1;
    /// The loop started it at tick `seq`.
    pub const STARTED: u32 = 2;
    /// Control is this client's.
    pub const GRANTED: u32 = 3;
    /// Control was given back (the cell holds).
    pub const RELEASED: u32 = 4;
    /// Refused: `reason` says why.
    pub const REFUSED: u32 = 5;
}

/// The cell to clients, once per tick (from the controller's loop, published by the broker):
/// the measured state, the reference, the active motion and who holds control.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::StatusSample")]
pub struct StatusSample {
    /// The tick.
    pub seq: u64,
    /// Status samples published before this one.
    pub index: u64,
    /// CLOCK_MONOTONIC of the tick's measurement: the time `q`, `dq` and the reference are
    /// for (a servo target is carried on along its path to it).
    pub t_ns: u64,
    /// The active command's id (0: the cell's own motion) and its client.
    pub command: u64,
    pub command_client: u64,
    /// The client holding control (0: none).
    pub owner: u64,
    pub joints: u32,
    pub dim: u32,
    /// `nerve_motion::Phase` code.
    pub phase: u32,
    /// [`status_flags`].
    pub flags: u32,
    /// `nerve_motion::CommandKind` code of the active command (0: the cell's own motion).
    pub kind: u32,
    pub owner_pid: u32,
    /// The controller's space ([`space`] code): the space of `p` and the reference, and the
    /// one a servo target's velocity and acceleration must be given in.
    pub space: u32,
    /// Zero: keeps the sample free of padding (every byte a field's).
    pub reserved: u32,
    /// The active motion's progress 0..1 (NaN while the trajectory plays).
    pub progress: f64,
    /// |e| as the controller measures it (m or rad).
    pub error: f64,
    /// Commands the broker queued and refused, servo targets the loop dropped as stale, and
    /// commands lost between a client and the broker (gaps in a client's seq), so far.
    pub accepted: u64,
    pub refused: u64,
    pub stale: u64,
    pub lost: u64,
    /// The newest command the loop took: when its client sent it, when the broker read it
    /// and when the loop took it (CLOCK_MONOTONIC), for the command path's latency.
    pub last_sent_ns: u64,
    pub last_brokered_ns: u64,
    pub last_taken_ns: u64,
    pub q: [f64; MAX_JOINTS],
    pub dq: [f64; MAX_JOINTS],
    /// The arm in the controller's space, and the reference there.
    pub p: [f64; MAX_JOINTS],
    pub ref_p: [f64; MAX_JOINTS],
    pub ref_v: [f64; MAX_JOINTS],
    pub ref_a: [f64; MAX_JOINTS],
    pub tau: [f64; MAX_JOINTS],
    pub owner_name: [u8; NAME_BYTES],
}

/// Why the controller changed the motion (a [`MotionRecord`]'s `source`).
pub mod source {
    /// A client's command.
    pub const CLIENT: u32 = 1;
    /// The run is ending: hold.
    pub const END: u32 = 2;
    /// The client holding control fell silent or died: hold.
    pub const CLIENT_LOST: u32 = 3;
    /// The client holding control gave it back: hold.
    pub const RELEASE: u32 = 4;
}

/// Controller to supervisor: a command the loop started, at tick `seq`, in the controller's
/// space. The supervisor runs the same generator on these and checks tracking against it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::MotionRecord")]
pub struct MotionRecord {
    /// The tick it started at.
    pub seq: u64,
    /// Records the controller published before this one.
    pub index: u64,
    pub t_ns: u64,
    pub id: u64,
    pub client: u64,
    /// `nerve_motion::CommandKind` code.
    pub kind: u32,
    /// [`source`] code.
    pub source: u32,
    pub dim: u32,
    /// Waypoints in `points`.
    pub count: u32,
    pub velocity_scaling: f64,
    pub acceleration_scaling: f64,
    pub points: [f64; MAX_WAYPOINTS * MAX_JOINTS],
    pub velocity: [f64; MAX_JOINTS],
    pub acceleration: [f64; MAX_JOINTS],
}

zeroed!(CommandSample, ReplySample, StatusSample, MotionRecord);

impl MotionRecord {
    /// The record of `command` started at tick `seq`.
    pub fn of(seq: u64, id: u64, client: u64, source: u32, dim: usize, command: &Command) -> Self {
        let mut r = MotionRecord {
            seq,
            id,
            client,
            kind: command.kind().code(),
            source,
            dim: dim as u32,
            velocity_scaling: 1.0,
            acceleration_scaling: 1.0,
            ..Default::default()
        };
        let mut put = |p: usize, point: &Point| {
            r.points[p * MAX_JOINTS..(p + 1) * MAX_JOINTS].copy_from_slice(point);
        };
        match *command {
            Command::Move { target, scaling } => {
                put(0, &target);
                r.count = 1;
                (r.velocity_scaling, r.acceleration_scaling) =
                    (scaling.velocity, scaling.acceleration);
            }
            Command::Waypoints {
                points,
                count,
                scaling,
            } => {
                for (p, point) in points.iter().enumerate().take(count) {
                    put(p, point);
                }
                r.count = count as u32;
                (r.velocity_scaling, r.acceleration_scaling) =
                    (scaling.velocity, scaling.acceleration);
            }
            Command::Servo {
                target,
                velocity,
                acceleration,
            } => {
                put(0, &target);
                r.count = 1;
                r.velocity = velocity;
                r.acceleration = acceleration;
            }
            Command::Trajectory { scaling } => {
                (r.velocity_scaling, r.acceleration_scaling) =
                    (scaling.velocity, scaling.acceleration);
            }
            Command::Hold => {}
        }
        r
    }

    /// The command it records; `None` for a kind this build does not know.
    pub fn command(&self) -> Option<Command> {
        let point = |p: usize| {
            let mut out = [0.0; MAX_JOINTS];
            if p < MAX_WAYPOINTS {
                out.copy_from_slice(&self.points[p * MAX_JOINTS..(p + 1) * MAX_JOINTS]);
            }
            out
        };
        let scaling = Scaling {
            velocity: self.velocity_scaling,
            acceleration: self.acceleration_scaling,
        };
        Some(match CommandKind::from_code(self.kind)? {
            CommandKind::Move => Command::Move {
                target: point(0),
                scaling,
            },
            CommandKind::Waypoints => {
                let count = (self.count as usize).min(MAX_WAYPOINTS);
                let mut points = [[0.0; MAX_JOINTS]; MAX_WAYPOINTS];
                for (p, out) in points.iter_mut().enumerate().take(count) {
                    *out = point(p);
                }
                Command::Waypoints {
                    points,
                    count,
                    scaling,
                }
            }
            CommandKind::Servo => Command::Servo {
                target: point(0),
                velocity: self.velocity,
                acceleration: self.acceleration,
            },
            CommandKind::Trajectory => Command::Trajectory { scaling },
            CommandKind::Hold => Command::Hold,
            CommandKind::Claim | CommandKind::Release | CommandKind::KeepAlive => return None,
        })
    }
}

impl Fields for MotionRecord {
    const TOPIC: &'static str = "/motion";
    const SCHEMA: &'static str = "nerve.Motion";

    fn visit(&mut self, v: &mut impl FieldVisitor) {
        v.u64("seq", &mut self.seq);
        v.u64("index", &mut self.index);
        v.u64("t_ns", &mut self.t_ns);
        v.u64("id", &mut self.id);
        v.u64("client", &mut self.client);
        v.u32("kind", &mut self.kind);
        v.u32("source", &mut self.source);
        v.u32("dim", &mut self.dim);
        v.u32("count", &mut self.count);
        v.f64("velocity_scaling", &mut self.velocity_scaling);
        v.f64("acceleration_scaling", &mut self.acceleration_scaling);
        let (m, c) = (count(self.dim), (self.count as usize).min(MAX_WAYPOINTS));
        v.f64s("points", &mut self.points[..c * MAX_JOINTS]);
        v.f64s("velocity", &mut self.velocity[..m]);
        v.f64s("acceleration", &mut self.acceleration[..m]);
    }
}

/// The supervisor's reference at tick `seq` and the error it measured against it: written
/// into the recording (never sent over iceoryx2), so the time series and a recording's
/// readers see what the cell was checked against.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("nerve::ReferenceSample")]
pub struct ReferenceSample {
    pub seq: u64,
    pub t_ns: u64,
    pub dim: u32,
    /// `nerve_motion::Phase` code.
    pub phase: u32,
    /// |e| against this reference, from the true kinematics (m or rad).
    pub error: f64,
    pub p: [f64; MAX_JOINTS],
    pub v: [f64; MAX_JOINTS],
    pub a: [f64; MAX_JOINTS],
}

zeroed!(ReferenceSample);

impl Fields for ReferenceSample {
    const TOPIC: &'static str = "/reference";
    const SCHEMA: &'static str = "nerve.Reference";

    fn visit(&mut self, v: &mut impl FieldVisitor) {
        v.u64("seq", &mut self.seq);
        v.u64("t_ns", &mut self.t_ns);
        v.u32("dim", &mut self.dim);
        v.u32("phase", &mut self.phase);
        v.f64("error", &mut self.error);
        let m = count(self.dim);
        v.f64s("p", &mut self.p[..m]);
        v.f64s("v", &mut self.v[..m]);
        v.f64s("a", &mut self.a[..m]);
    }
}
