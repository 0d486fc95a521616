//! The plant-adapter contract.

use std::fmt;

/// What drives the joints: the simulator, or drives on a bus.
///
/// Lifecycle: built from the cell config (allocation allowed), [`start`](Self::start) (may
/// take seconds; everything the cycle needs is allocated by its end), then once per tick
/// [`measure`](Self::measure) and [`apply`](Self::apply), neither of which may allocate,
/// log or block beyond the deadline it is given; finally [`stop`](Self::stop).
pub trait PlantAdapter {
    /// The config's name for this adapter ("sim", "cia402").
    fn kind(&self) -> &'static str;

    fn joints(&self) -> usize;

    /// Whether the adapter can run without a clock (lockstep). Only a simulator can: drives
    /// move in real time whatever the loop does.
    fn supports_lockstep(&self) -> bool;

    /// Brings the plant to operation (drives: NMT, SDO set-up, enable).
    fn start(&mut self) -> Result<(), StartError>;

    /// Samples this tick's state, waiting at most until `deadline_ns` (CLOCK_MONOTONIC) for
    /// it (drives: SYNC and their TPDOs; the simulator has it at once). A joint that did
    /// not answer keeps its last value and is reported, so the policy can count the miss.
    fn measure(&mut self, deadline_ns: u64) -> Result<Measurement, PlantFault>;

    /// Joint angles and rates of the last measurement (rad, rad/s).
    fn state(&self) -> (&[f64], &[f64]);

    /// Commands `tau` (N m per joint, already clamped) for the coming period, or, once a
    /// safe stop is latched, executes the stop whatever `tau` is. Returns the torque that
    /// acts over the period (the simulator's delayed or braking torque, the drives' target).
    fn apply(&mut self, tau: &[f64]) -> Result<&[f64], PlantFault>;

    /// Latches the adapter's own safe stop (a brake, a drive's quick stop): every later
    /// `apply` executes it, so the stop works with the controller dead.
    fn safe_stop(&mut self);

    fn is_stopping(&self) -> bool;

    /// Whether the stop has completed: every joint at rest and held.
    fn at_rest(&self) -> bool;

    /// Disables the plant at the end of a run (drives: disable voltage).
    fn stop(&mut self) -> Result<(), PlantFault>;

    /// What the adapter counted beyond its health, read once after the loop.
    fn diagnostics(&self) -> Diagnostics {
        Diagnostics::default()
    }

    /// How the adapter is doing, read every cycle and published with the state.
    fn health(&self) -> Health;

    /// Called while the plant waits between cycles (for its peers, for a torque): what the
    /// hardware needs to hear from a living master meanwhile (drives: its heartbeat).
    /// Allocation-free; a no-op for the simulator.
    fn keep_alive(&mut self) {}

    /// How long the last measurement took from its request to its last answer (drives:
    /// SYNC to the last TPDO), ns; 0 where there is nothing to wait for (the simulator).
    fn measure_latency_ns(&self) -> u64 {
        0
    }

    /// Each joint's device status as the last measurement read it (drives: the CiA 402
    /// statusword); empty where there is none.
    fn statuswords(&self) -> &[u16] {
        &[]
    }
}

/// The outcome of one [`PlantAdapter::measure`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measurement {
    /// Every joint answered for this tick.
    Complete,
    /// These joints did not answer in time (bit j for joint j, from 0): their values are
    /// the last ones they sent.
    Missing { joints: u8 },
}

/// What went wrong in a plant, in terms a simulator and a drive share.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum FaultKind {
    /// The simulated state became non-finite (the loop went unstable).
    NonFiniteState = 1,
    /// The simulated inertia matrix lost positive definiteness.
    SingularInertia = 2,
    /// A drive reports a fault in its statusword.
    DriveFault = 3,
    /// A drive sent an emergency message (EMCY).
    Emergency = 4,
    /// The bus failed (bus-off, error-passive, a transmit queue that stays full).
    Bus = 5,
    /// A drive booted again while it ran (a boot-up from an operational node): it lost
    /// its set-up and no longer follows the master.
    Rebooted = 6,
    /// A drive left NMT operational (stopped or pre-operational) while it ran.
    LeftOperational = 7,
    /// A drive in operation enabled stopped following the torque sent (statusword bit 12
    /// clear after it had shown it).
    NotFollowing = 8,
    /// The torque commands of `plant.max_missed_cycles` cycles in a row did not all go out
    /// (the transmit queue full): the drives go on with the last torque they got.
    CommandsUnsent = 9,
    /// At the end, a joint the cell says is held by a brake moved beyond the slip allowed
    /// once its drive was disabled.
    BrakeNotHolding = 10,
    /// A drive sent the first torque did not show operation enabled within
    /// `plant.cia402.operation_enable_ms` (its brake, its power stage).
    NotEnabled = 11,
    /// A drive left operation enabled while it ran, without a fault.
    LeftEnabled = 12,
}

impl FaultKind {
    pub const ALL: [FaultKind; 12] = [
        FaultKind::NonFiniteState,
        FaultKind::SingularInertia,
        FaultKind::DriveFault,
        FaultKind::Emergency,
        FaultKind::Bus,
        FaultKind::Rebooted,
        FaultKind::LeftOperational,
        FaultKind::NotFollowing,
        FaultKind::CommandsUnsent,
        FaultKind::BrakeNotHolding,
        FaultKind::NotEnabled,
        FaultKind::LeftEnabled,
    ];

    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.code() == code)
    }

    /// Whether the adapter can no longer act at all: a simulator gone unstable, a bus that
    /// carries nothing. Then the run ends at once (there is nothing to brake with; real
    /// drives stop by themselves when the master falls silent). After a drive's own fault
    /// or EMCY the other drives can still be quick-stopped, so the stop runs its course.
    pub fn is_fatal(self) -> bool {
        matches!(
            self,
            FaultKind::NonFiniteState | FaultKind::SingularInertia | FaultKind::Bus
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::NonFiniteState => "non_finite_state",
            FaultKind::SingularInertia => "singular_inertia",
            FaultKind::DriveFault => "drive_fault",
            FaultKind::Emergency => "emergency",
            FaultKind::Bus => "bus",
            FaultKind::Rebooted => "rebooted",
            FaultKind::LeftOperational => "left_operational",
            FaultKind::NotFollowing => "not_following",
            FaultKind::CommandsUnsent => "commands_unsent",
            FaultKind::BrakeNotHolding => "brake_not_holding",
            FaultKind::NotEnabled => "not_enabled",
            FaultKind::LeftEnabled => "left_enabled",
        }
    }
}

/// A plant fault: `Copy`, so latching it on the loop thread allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantFault {
    pub kind: FaultKind,
    /// The joint it concerns (from 0), if one.
    pub joint: Option<usize>,
    /// The device's own code, if any (EMCY error code, an error register).
    pub code: Option<u32>,
    /// Plant time, s.
    pub t_s: f64,
}

impl fmt::Display for PlantFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.kind {
            FaultKind::NonFiniteState => {
                "the simulated state became non-finite (the loop went unstable)"
            }
            FaultKind::SingularInertia => "the simulated inertia matrix is not positive definite",
            FaultKind::DriveFault => "the drive reports a fault",
            FaultKind::Emergency => "the drive sent an emergency message",
            FaultKind::Bus => "the bus failed",
            FaultKind::Rebooted => {
                "the drive booted again while it ran (a boot-up: it lost its set-up)"
            }
            FaultKind::LeftOperational => "the drive left NMT operational while it ran",
            FaultKind::NotFollowing => {
                "the drive, enabled, no longer follows the torque sent (statusword bit 12 clear)"
            }
            FaultKind::CommandsUnsent => {
                "the torque commands of plant.max_missed_cycles cycles in a row could not all \
                 be sent (the transmit queue stayed full): the drives went on with the last \
                 torque they got"
            }
            FaultKind::BrakeNotHolding => {
                "the holding brake did not hold the joint once its drive was disabled"
            }
            FaultKind::NotEnabled => {
                "the drive did not show operation enabled within plant.cia402.operation_enable_ms \
                 of the first torque (a brake that does not release, a power stage that does not \
                 come up)"
            }
            FaultKind::LeftEnabled => "the drive left operation enabled while it ran",
        };
        write!(f, "{what}")?;
        if let Some(j) = self.joint {
            write!(f, " (joint {})", j + 1)?;
        }
        if let Some(code) = self.code {
            write!(f, ", code 0x{code:04X}")?;
        }
        write!(f, " at t = {:.4} s", self.t_s)
    }
}

impl std::error::Error for PlantFault {}

/// Why `start` failed: set-up runs once, so the message may be as rich as it needs to be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StartError {
    /// The joint (from 0) it concerns, if one.
    pub joint: Option<usize>,
    pub message: String,
}

impl fmt::Display for StartError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.joint {
            Some(j) => write!(f, "joint {}: {}", j + 1, self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for StartError {}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u32)]
pub enum HealthStatus {
    #[default]
    Ok = 0,
    /// Working, with something counted (a drive that missed a tick, a full transmit queue).
    Degraded = 1,
    /// Cannot go on: `Health::fault` says why.
    Faulted = 2,
}

impl HealthStatus {
    pub fn name(self) -> &'static str {
        match self {
            HealthStatus::Ok => "ok",
            HealthStatus::Degraded => "degraded",
            HealthStatus::Faulted => "faulted",
        }
    }

    pub fn from_code(code: u32) -> Option<Self> {
        [
            HealthStatus::Ok,
            HealthStatus::Degraded,
            HealthStatus::Faulted,
        ]
        .into_iter()
        .find(|s| *s as u32 == code)
    }
}

/// What an adapter counted beyond its [`Health`], read once after the loop (allocates):
/// counts by name, for the whole plant and per joint.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Diagnostics {
    /// Frames the adapter received and did not use, by kind (CAN: a TPDO of the wrong
    /// length, an SDO response nobody asked for, ...); kinds with none left out.
    pub unused_frames: Vec<(&'static str, u64)>,
    /// Of those, per joint (frames of its drive), one per joint.
    pub unused_frames_by_joint: Vec<u64>,
    /// Per joint, measurements that came after their tick's measurement had ended (never
    /// taken: the tick counted the joint missing), and those that came twice in a tick (the
    /// first answered an earlier one).
    pub late_tpdos_by_joint: Vec<u64>,
    pub stale_tpdos_by_joint: Vec<u64>,
    /// Per joint, the drive's warning EMCYs (it went on; its statusword showed no fault),
    /// the last one's code, and whether it still stood at the end (no all-clear since).
    pub emcy_warnings_by_joint: Vec<u64>,
    pub last_emcy_warning_by_joint: Vec<Option<u16>>,
    pub emcy_warning_active_by_joint: Vec<bool>,
    /// Drives: per joint, what its statusword said beside its state over the cycles it was
    /// commanded torque (empty for the simulator).
    pub status_bits_by_joint: Vec<StatusBitCounts>,
    /// Drives: per joint, the start's probe of how long its drive takes to answer a SYNC
    /// (us): the median and the worst (empty for the simulator).
    pub sync_answer_us_by_joint: Vec<Option<(u64, u64)>>,
    /// Drives: per joint, its drive's device name (0x1008), where it has one.
    pub device_name_by_joint: Vec<Option<String>>,
    /// Drives: per joint, the brake check once the drives were disabled at the end (empty
    /// when not watched).
    pub brake_by_joint: Vec<BrakeCheck>,
}

/// One joint's brake check at the end of a run: how far it moved while its drive was
/// disabled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeCheck {
    /// The cell says the joint has a holding brake.
    pub holding_brake: bool,
    /// The largest distance from where it stood when the watch began, rad; `None` when its
    /// drive never answered during the watch.
    pub moved_rad: Option<f64>,
    /// Moved more than the slip allowed.
    pub moved_beyond_slip: bool,
}

impl BrakeCheck {
    /// A brake the cell names that did not hold (a joint never measured is not judged).
    pub fn failed(&self) -> bool {
        self.holding_brake && self.moved_beyond_slip
    }
}

/// A drive's statusword bits beside its state, counted over the cycles it was commanded
/// torque in operation enabled (CiA 402 bits 7, 9, 11, 12).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StatusBitCounts {
    pub cycles: u64,
    /// Bit 7 (warning) set.
    pub warning: u64,
    /// Bit 9 (remote) clear: not controlled over the network.
    pub not_remote: u64,
    /// Bit 11 (internal limit active) set.
    pub internal_limit: u64,
    /// Whether bit 12 (CST: follows the command) was ever set: a drive that never sets it
    /// does not report it and is not judged by it.
    pub follows_reported: bool,
}

/// An adapter's health: `Copy`, read every cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Health {
    pub status: HealthStatus,
    /// Ticks whose measurement was incomplete so far.
    pub incomplete_measurements: u64,
    /// Transport errors so far (frames that could not be sent, error frames).
    pub transport_errors: u64,
    pub fault: Option<PlantFault>,
}
