//! The CiA 402 master in cyclic synchronous torque mode, as a sans-IO state machine:
//! frames in ([`Master::on_frame`]), frames out (a [`FrameSink`]), time passed in (ns of
//! any monotonic clock). No sockets, threads or clocks of its own.
//!
//! Start ([`Master::poll_start`], called until it returns [`StartProgress::Done`]):
//! NMT reset communication to each drive, wait for every boot-up, then per drive, one SDO
//! at a time (the drives in parallel): check 0x1000 (low 16 bits 402), read 0x6076, map
//! RPDO1 (controlword, target torque), TPDO1 (statusword, position, torque actual), TPDO2
//! (velocity), disable the other PDOs, transmission type 1, set 0x1006, 0x1017, 0x1016 sub 1
//! (the drive watches the master's heartbeat), 0x6007 = 3 (quick stop when the master is
//! lost), 0x6060 = 10 and read 0x6061 until it shows 10; 0x1007 (synchronous window)
//! where the drive has it. Only when every drive is configured: NMT start, then a probe of
//! [`PROBE_SYNCS`] SYNCs sent one at a time, each once every drive answered the last (or it
//! timed out), so no answer can pass for another SYNC's: a drive that answers too few, or
//! whose median answer comes after the synchronous window, fails the start (a drive more
//! than a period late would otherwise look current in the loop, each TPDO the tick
//! before's). Then SYNC every period while each drive is walked to switched on (0x06,
//! 0x07), each step confirmed in its statusword before the next, until every joint is
//! measured: start ends with the drives powered and their brakes holding, none producing
//! torque. The first [`Master::command`] enables operation (0x0F) with the first torque,
//! so an arm whose controller is late for it stays held, never enabled at zero torque.
//! A failure anywhere names the node (and index, sub-index, abort code); no drive is
//! switched on before all are configured, and a failure during the walk quick-stops them
//! all.
//!
//! A cycle: [`Master::begin_cycle`] (SYNC, and the master's heartbeat when due), the
//! TPDOs through [`Master::on_frame`] until [`Master::cycle_complete`] or the caller's
//! deadline, [`Master::end_cycle`] (joint state, or the fault of this cycle), then
//! [`Master::command`] (RPDO1 of every drive). [`Master::quick_stop`] and
//! [`Master::disable`] change what every later `command` sends, whatever the torques.
//! While the drives wait switched on for the first torque (the plant waiting for its
//! controller), [`Master::keep_alive`] goes on with the heartbeat and with SYNC at the
//! cell's period, so drives that watch either keep their control; the answers to such a
//! SYNC are never taken for a cycle's. Nothing in a cycle allocates.

use std::fmt;
use std::time::Duration;

use nerve_can::{CanId, ErrorFrame, Frame};

use crate::codec::AbortCode;
use crate::codec::{
    Address, Emcy, Expedited, Heartbeat, Message, Nmt, NmtCommand, NmtState, NodeId, PdoLayout,
    Rpdo1, SdoRequest, SdoResponse, Sync, Tpdo1, Tpdo2, cob,
};
use crate::eds::Eds;
use crate::factor::{FactorGroup, UnitsMismatch};
use crate::objects::*;
use crate::sink::FrameSink;
use crate::state::{DriveState, controlword, statusword};
use crate::units::{JointGeometry, JointScaling, UnitError, interpolation_period};

/// One drive (one joint).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveParams {
    pub node: NodeId,
    pub geometry: JointGeometry,
    /// When set, start fails unless 0x6076 reads exactly this (mN m).
    pub expected_rated_torque_mnm: Option<u32>,
    /// When set, start fails unless it fits i16 per mille of the rated torque read.
    pub torque_limit_nm: Option<f64>,
    /// 0x605A and 0x605E written at start when set; read (and reported) when not.
    pub quick_stop_option: Option<i16>,
    pub fault_reaction_option: Option<i16>,
    /// 0x6085 (the quick stop ramp), rad/s^2 at the joint, written at start when set; read
    /// (and reported) when not.
    pub quick_stop_deceleration_rad_s2: Option<f64>,
    /// What 0x1018 must read, where known (the EDS's vendor and product, the cell's serial
    /// number): a different device on the node id (two drives swapped, a replaced one)
    /// fails the start instead of being driven.
    pub identity: Identity,
    /// The drive's EDS or DCF, when the cell names one (checked at load): start sends
    /// nothing to an object it says the drive does not have (PDOs beyond those used, the
    /// optional objects).
    pub eds: Option<Eds>,
}

/// A drive's identity (0x1018) as the cell expects it; `None`: not checked.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Identity {
    pub vendor: Option<u32>,
    pub product: Option<u32>,
    pub serial: Option<u32>,
}

/// The master and its drives.
#[derive(Debug, Clone, PartialEq)]
pub struct MasterParams {
    /// The master's own node id: its heartbeat is 0x700 + this, and the drives watch it.
    pub master_node: NodeId,
    /// SYNC period, written to 0x1006.
    pub cycle_period: Duration,
    /// The synchronous window length written to 0x1007 where a drive has it: no TPDO of a
    /// SYNC comes after it, so none can pass for the next SYNC's. It must cover the torque
    /// commands too (CiA 301 lets a drive discard RPDOs after it): the plant's torque
    /// deadline and the frames' time on the bus.
    pub sync_window: Duration,
    /// Whether the loop keeps the clock (false: lockstep, which waits for every answer
    /// however long it takes, so the probe does not judge the drives' answer times).
    pub realtime: bool,
    /// How often the master sends its heartbeat.
    pub heartbeat_period: Duration,
    /// How long a drive waits for the master's heartbeat before its 0x6007 reaction
    /// (0x1016 sub 1, whole ms); must exceed `heartbeat_period`.
    pub drive_consumer_timeout: Duration,
    /// The drives' own heartbeat period (0x1017, whole ms).
    pub drive_heartbeat_period: Duration,
    pub sdo_timeout: Duration,
    pub boot_timeout: Duration,
    /// How long the walk to switched on may take.
    pub enable_timeout: Duration,
    /// How long a drive may take to show operation enabled after the first torque (its
    /// brake's release included): until then the controller's torques move nothing, so
    /// this is kept short.
    pub operation_enable_timeout: Duration,
    /// A joint slower than this (rad/s) counts as at rest.
    pub rest_velocity_rad_s: f64,
    /// Cycles in a row whose torque commands did not all go out before a cycle fails
    /// ([`CycleFault::Unsent`]); the cell's `plant.max_missed_cycles`.
    pub max_unsent_cycles: u32,
    pub drives: Vec<DriveParams>,
}

impl MasterParams {
    /// Defaults for everything but the drives: synchronous window nine tenths of the period, heartbeat every 20 ms, drives react after
    /// 100 ms without one, drives' heartbeat 100 ms, SDO timeout 100 ms, 2 s for boot-up
    /// and for the enable walk, 200 ms to operation enabled after the first torque, at rest
    /// below 0.01 rad/s.
    pub fn new(master_node: NodeId, cycle_period: Duration, drives: Vec<DriveParams>) -> Self {
        Self {
            master_node,
            cycle_period,
            sync_window: cycle_period * 9 / 10,
            realtime: true,
            heartbeat_period: Duration::from_millis(20),
            drive_consumer_timeout: Duration::from_millis(100),
            drive_heartbeat_period: Duration::from_millis(100),
            sdo_timeout: Duration::from_millis(100),
            boot_timeout: Duration::from_secs(2),
            enable_timeout: Duration::from_secs(2),
            operation_enable_timeout: Duration::from_millis(200),
            rest_velocity_rad_s: 0.01,
            max_unsent_cycles: 5,
            drives,
        }
    }
}

/// Parameters the master refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    #[error("a CiA 402 master needs at least one drive")]
    NoDrives,
    #[error("{0} drives: at most 64 per bus")]
    TooManyDrives(usize),
    #[error("node {0} is configured for two drives")]
    DuplicateNode(NodeId),
    #[error("the master's node id {0} is also a drive's")]
    MasterNodeIsADrive(NodeId),
    #[error("cycle period {0:?} must be between 1 us and 4294 s (0x1006 is u32 us)")]
    CyclePeriod(Duration),
    #[error("{what} {value:?} must be between 1 ms and 65535 ms")]
    Milliseconds { what: &'static str, value: Duration },
    #[error(
        "the drives' heartbeat consumer timeout {consumer:?} must exceed the master's heartbeat \
         period {heartbeat:?}, or the drives stop while the master is well"
    )]
    ConsumerTimeout {
        consumer: Duration,
        heartbeat: Duration,
    },
    #[error("drive {node}: {error}")]
    Geometry { node: NodeId, error: UnitError },
    #[error(
        "drive {node}: quick stop deceleration {rad_s2} rad/s^2 must be positive and, in \
         increments/s^2 at the motor, fit 0x6085's u32"
    )]
    QuickStopDeceleration { node: NodeId, rad_s2: f64 },
    #[error("the synchronous window {sync:?} must be within the cycle period {period:?}")]
    SyncWindow { sync: Duration, period: Duration },
}

/// Why start failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StartError {
    #[error("drive {node}: no boot-up within the boot timeout")]
    NoBootUp { node: NodeId },
    #[error("drive {node}: kept booting again during start")]
    UnexpectedBootUp { node: NodeId },
    #[error(
        "drive {node}: most likely a second device with node id {node} on the bus: {evidence}{}",
        .failure.as_ref().map(|f| format!(" (the start failed: {f})")).unwrap_or_default()
    )]
    SecondDevice {
        node: NodeId,
        evidence: SecondDeviceEvidence,
        /// What went wrong at start because of it, if anything did.
        failure: Option<Box<StartError>>,
    },
    #[error("drive {node}: SDO {} of {at} aborted: {code}", if *.write { "write" } else { "read" })]
    SdoAbort {
        node: NodeId,
        at: Address,
        write: bool,
        code: AbortCode,
    },
    #[error("drive {node}: SDO {} of {at} aborted {tries} times, {} to {} ms apart: {code}", if *.write { "write" } else { "read" }, SDO_BUSY_BACKOFF_MS, SDO_BUSY_BACKOFF_MS << (SDO_BUSY_RETRIES - 1))]
    SdoBusy {
        node: NodeId,
        at: Address,
        write: bool,
        code: AbortCode,
        tries: u8,
    },
    #[error("drive {node}: SDO {} of {at} timed out", if *.write { "write" } else { "read" })]
    SdoTimeout {
        node: NodeId,
        at: Address,
        write: bool,
    },
    #[error("drive {node}: unexpected SDO answer {response:?} to the transfer of {at}")]
    UnexpectedSdoResponse {
        node: NodeId,
        at: Address,
        response: SdoResponse,
    },
    #[error(
        "drive {node}: device type {device_type:#010x} (0x1000) is profile {}, not a CiA 402 drive",
        .device_type & 0xFFFF
    )]
    NotCia402 { node: NodeId, device_type: u32 },
    #[error(
        "drive {node}: motor rated torque (0x6076) is {actual} mN m, the cell expects {expected}"
    )]
    RatedTorqueMismatch {
        node: NodeId,
        expected: u32,
        actual: u32,
    },
    #[error(
        "drive {node}: {what} (0x1018:{sub:02x}) is {actual:#010x}, the cell expects {expected:#010x}: another device on this node id (two drives swapped, or one replaced)"
    )]
    Identity {
        node: NodeId,
        what: &'static str,
        sub: u8,
        expected: u32,
        actual: u32,
    },
    #[error("drive {node}: {error}")]
    Units { node: NodeId, error: UnitError },
    #[error(
        "drive {node}: has neither a heartbeat consumer (0x1016) nor node guarding (0x100C, \
         0x100D): it could not tell the master is gone, and would go on with its last torque"
    )]
    NoMasterWatch { node: NodeId },
    #[error("drive {node}: the SDO upload of {at} broke CiA 301's protocol: the drive {what}")]
    SdoProtocol {
        node: NodeId,
        at: Address,
        what: &'static str,
    },
    #[error(
        "drive {node}: polarity (0x607E) is {value:#04x}{}{}: the drive reports them inverted, \
         and the cell's `direction` is nerve's only sign; set 0x607E to 0 in the drive",
        if value & 0x80 != 0 { ", position inverted" } else { "" },
        if value & 0x40 != 0 { ", velocity inverted" } else { "" }
    )]
    Polarity { node: NodeId, value: u8 },
    /// The drive reports positions or velocities in other units than the cell reads them in.
    #[error("drive {node}: {mismatch}")]
    DriveUnits {
        node: NodeId,
        mismatch: UnitsMismatch,
    },
    #[error(
        "drive {node}: max torque (0x6072) is {max_per_mille} per mille of the rated torque, \
         and the cell's torque limit {limit_nm} N m is {limit_per_mille} per mille: the drive \
         would clip it silently"
    )]
    MaxTorque {
        node: NodeId,
        max_per_mille: u16,
        limit_nm: f64,
        limit_per_mille: i16,
    },
    #[error("drive {node}: modes of operation display (0x6061) shows {displayed}, not 10 (CST)")]
    ModeNotConfirmed { node: NodeId, displayed: i8 },
    #[error("drive {node}: emergency {code:#06x} (error register {register:#04x}) during start")]
    Emergency {
        node: NodeId,
        code: u16,
        register: u8,
    },
    #[error("drive {node}: fault during start (statusword {statusword:#06x})")]
    DriveFault { node: NodeId, statusword: u16 },
    #[error(
        "drive {node}: in fault from before the start, and still after {resets} fault resets \
         (statusword {statusword:#06x}{})",
        .emcy_code.map(|c| format!(", error code {c:#06x}")).unwrap_or_default()
    )]
    FaultNotReset {
        node: NodeId,
        statusword: u16,
        emcy_code: Option<u16>,
        resets: u8,
    },
    #[error("drive {node}: not switched on within the enable timeout ({})", describe_statusword(*.statusword))]
    EnableTimeout {
        node: NodeId,
        statusword: Option<u16>,
    },
    #[error(
        "drive {node}: sent no TPDO1 and TPDO2 after any of the {syncs} SYNCs of the enable \
         walk; no drive was enabled: the loop would start from a pose no TPDO described"
    )]
    NotMeasured { node: NodeId, syncs: u32 },
    #[error(
        "drive {node}: answered {answered} of the {probes} SYNCs of the start's probe with \
         TPDO1 and TPDO2 within {timeout_ms} ms; no drive was enabled"
    )]
    SyncUnanswered {
        node: NodeId,
        answered: u8,
        probes: u8,
        timeout_ms: u64,
    },
    #[error(
        "drive {node}: its TPDOs come {median_us} us after SYNC (median of {answered} probe \
         SYNCs, worst {worst_us} us), after the {window_us} us of the period they may take \
         (the synchronous window): in the loop each would come after the next SYNC and pass \
         for its answer; no drive was enabled; give the cell a lower rate"
    )]
    SlowAnswers {
        node: NodeId,
        median_us: u64,
        worst_us: u64,
        answered: u8,
        window_us: u64,
    },
    #[error("CAN bus error during start: {0:?}")]
    Bus(ErrorFrame),
    #[error(
        "drive {node}: {pdo}'s mapping ({index:#06x}) is static (read only) and maps {maps}; \
         the cell needs {needs}, in any order{}",
        if *.pdo == "RPDO1" { " and nothing else" } else { "" }
    )]
    StaticMapping {
        node: NodeId,
        pdo: &'static str,
        index: u16,
        maps: MappingList,
        needs: MappingList,
    },
}

/// Frames the master received and did not use, by kind: each counted, none a stop (those
/// that mean a drive's answers are missing are counted as such, by the cycle).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UnusedFrames {
    /// A TPDO of one of the cell's drives whose length is not its mapping's.
    pub tpdo_length: u64,
    /// A TPDO the cell does not use (3 or 4) from one of its drives.
    pub tpdo_unused: u64,
    /// An SDO response nobody asked for (none outstanding, or about another object).
    pub sdo_unsolicited: u64,
    /// A frame at a drive's heartbeat, EMCY or SDO response id that does not decode (a bad
    /// state byte, a wrong length, an unknown command).
    pub malformed: u64,
    /// A frame of a node that is none of the cell's drives, or at an id CANopen's
    /// predefined connection set does not use.
    pub unknown_node: u64,
    /// Another master's traffic: SYNC, NMT, RPDOs, SDO requests.
    pub foreign: u64,
    /// Remote and extended-id frames (nerve's CANopen uses neither).
    pub not_canopen: u64,
    /// Error frames that do not mean the bus is lost, by what they say: the controller
    /// error passive (it still sends; bus off, which stops the arm, would follow), its error
    /// warning level, lost arbitration, a restart after bus off, and any other.
    pub error_passive: u64,
    pub error_warning: u64,
    pub lost_arbitration: u64,
    pub bus_restarted: u64,
    pub error_frames: u64,
}

impl UnusedFrames {
    /// Each kind by name, as plant-status.json and the run's summary show them.
    pub fn by_kind(&self) -> [(&'static str, u64); 12] {
        [
            ("tpdo_length", self.tpdo_length),
            ("tpdo_unused", self.tpdo_unused),
            ("sdo_unsolicited", self.sdo_unsolicited),
            ("malformed", self.malformed),
            ("unknown_node", self.unknown_node),
            ("foreign", self.foreign),
            ("not_canopen", self.not_canopen),
            ("error_passive", self.error_passive),
            ("error_warning", self.error_warning),
            ("lost_arbitration", self.lost_arbitration),
            ("bus_restarted", self.bus_restarted),
            ("error_frames", self.error_frames),
        ]
    }

    pub fn total(&self) -> u64 {
        self.by_kind().iter().map(|(_, n)| n).sum()
    }
}

/// What says that two devices answer as one node id: a server answers each SDO request
/// once. (Boot-ups say nothing: a boot-up from before the master's reset may come right
/// before the reset's own.)
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SecondDeviceEvidence {
    /// SDO responses that came again, the same, after the one the master took.
    pub sdo_answered_twice: u32,
}

impl SecondDeviceEvidence {
    pub fn any(&self) -> bool {
        self.sdo_answered_twice > 0
    }
}

impl std::fmt::Display for SecondDeviceEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} SDO answers came twice (a device answers each request once)",
            self.sdo_answered_twice
        )
    }
}

/// PDO mapping entries, shown as the objects they map: `0x6041:00 (16 bit), ...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MappingList(pub Vec<u32>);

impl std::fmt::Display for MappingList {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            return write!(f, "nothing");
        }
        for (i, &entry) in self.0.iter().enumerate() {
            let (at, bits) = crate::objects::mapped(entry);
            let sep = if i == 0 { "" } else { ", " };
            write!(f, "{sep}{at} ({bits} bit)")?;
        }
        Ok(())
    }
}

fn describe_statusword(statusword: Option<u16>) -> String {
    match statusword {
        None => "no TPDO received".into(),
        Some(sw) => match DriveState::from_statusword(sw) {
            Some(state) => format!("statusword {sw:#06x}: {state}"),
            None => format!("statusword {sw:#06x}"),
        },
    }
}

/// A set of nodes (by id).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeSet(u128);

impl NodeSet {
    pub fn insert(&mut self, node: NodeId) {
        self.0 |= 1 << node.get();
    }

    pub fn contains(&self, node: NodeId) -> bool {
        self.0 & 1 << node.get() != 0
    }

    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }

    pub fn len(&self) -> usize {
        self.0.count_ones() as usize
    }

    pub fn iter(&self) -> impl Iterator<Item = NodeId> + '_ {
        (1..=127)
            .filter_map(|n| NodeId::new(n).ok())
            .filter(|n| self.contains(*n))
    }
}

impl fmt::Display for NodeSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, node) in self.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{node}")?;
        }
        Ok(())
    }
}

/// Retries of an SDO transfer a drive aborted as busy ([`AbortCode::is_busy`]: its present
/// state or local control), the first after this many ms, each after twice the one before:
/// 10 to 160 ms, 310 ms in all, within what a slow drive (a brake releasing, a commutation
/// search) needs and far inside the start timeout.
pub const SDO_BUSY_RETRIES: u8 = 5;
pub const SDO_BUSY_BACKOFF_MS: u64 = 10;

/// What went wrong in a cycle. Events (an EMCY, a bus error, a drive leaving NMT
/// operational) are reported in the cycle they arrive; conditions (a fault in the
/// statusword, a drive no longer enabled, missing TPDOs) in every cycle they hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CycleFault {
    #[error("CAN bus error: {}", describe_bus_error(.0))]
    Bus(ErrorFrame),
    #[error("drive {node}: emergency {code:#06x} (error register {register:#04x})")]
    Emergency {
        node: NodeId,
        code: u16,
        register: u8,
    },
    #[error("drive {node}: fault (statusword {statusword:#06x}{})", .emcy_code.map(|c| format!(", last emergency {c:#06x}")).unwrap_or_default())]
    DriveFault {
        node: NodeId,
        statusword: u16,
        emcy_code: Option<u16>,
    },
    #[error("drive {node}: left NMT operational ({state:?})")]
    NodeState { node: NodeId, state: NmtState },
    /// In torque, a drive not in operation enabled: it fell out of it, or (`first`) it
    /// never showed it within `operation_enable_timeout` of the first torque.
    #[error("drive {node}: {} ({})", if *.first {
        "not in operation enabled within plant.cia402.operation_enable_ms of the first torque \
         (a brake that does not release, a power stage that does not come up)"
    } else {
        "no longer in operation enabled"
    }, describe_statusword(Some(*.statusword)))]
    NotEnabled {
        node: NodeId,
        statusword: u16,
        first: bool,
    },
    /// The torque commands of this many cycles in a row did not all go out (the transmit
    /// queue full, ENOBUFS): a drive without its RPDO goes on with the last torque.
    #[error(
        "the torque commands of {cycles} cycles in a row could not all be sent (the transmit queue is full): the drives go on with the last torque they got"
    )]
    Unsent { cycles: u32 },
    /// In operation enabled, statusword bit 12 (in CST: the drive follows the target
    /// torque) went to 0 after the drive had shown it: the drive ignores the torque sent.
    #[error(
        "drive {node}: in operation enabled but no longer following the target torque (statusword {statusword:#06x}, bit 12 clear)"
    )]
    NotFollowing { node: NodeId, statusword: u16 },
    #[error("no TPDO this cycle from drive {0}")]
    Missing(NodeSet),
}

fn describe_bus_error(frame: &ErrorFrame) -> String {
    if frame.is_bus_off() {
        "bus off".into()
    } else {
        format!("error class {:#x}", frame.class())
    }
}

/// Misuse of [`Master::command`] or a cycle method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    #[error("the master has not completed start")]
    NotStarted,
    #[error("{got} torques for {expected} drives")]
    WrongLength { expected: usize, got: usize },
    #[error("torque of joint {joint} is not finite")]
    NotFinite { joint: usize },
}

/// How start is going.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartProgress {
    /// Call again by this time (ns), or earlier when a frame arrives.
    Pending { next_poll_ns: u64 },
    /// Every drive is in operation enabled; cycles may begin.
    Done,
}

/// What a drive's statusword said beside its state, counted over the cycles it was
/// commanded torque in operation enabled (CiA 402: bit 7 warning, 9 remote, 11 internal
/// limit active, 12 in CST "follows the command value").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StatusBits {
    /// Cycles counted.
    pub cycles: u64,
    /// With bit 7 (warning) set.
    pub warning: u64,
    /// With bit 9 (remote) clear: something other than the network (a vendor tool) has
    /// control.
    pub not_remote: u64,
    /// With bit 11 (internal limit active) set: the drive limits what it applies.
    pub internal_limit: u64,
    /// Whether the drive ever set bit 12. A drive that never does does not report it (many
    /// do not, python canopen's example drives among them) and is not judged by it; one that
    /// did and clears it while enabled ignores the torque sent, and the cycle fails
    /// ([`CycleFault::NotFollowing`]).
    pub follows_reported: bool,
}

impl StatusBits {
    fn count(&mut self, sw: u16) {
        self.cycles += 1;
        self.warning += u64::from(sw & statusword::WARNING != 0);
        self.not_remote += u64::from(sw & statusword::REMOTE == 0);
        self.internal_limit += u64::from(sw & statusword::INTERNAL_LIMIT != 0);
        self.follows_reported |= sw & statusword::FOLLOWS_COMMAND != 0;
    }
}

/// The measured state of every joint, in joint units, as of the last complete TPDOs.
#[derive(Debug, Clone, PartialEq)]
pub struct JointState {
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub torque: Vec<f64>,
    pub statusword: Vec<u16>,
    /// When this cycle's SYNC was sent.
    pub sync_ns: u64,
    /// Last TPDO's arrival minus the SYNC, when every drive answered.
    pub tpdo_latency_ns: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Check {
    DeviceType,
    RatedTorque,
    ModeDisplay,
    /// A static mapping's entry count (read back instead of written).
    StaticCount(UsedPdo),
    /// A static mapping's entry `n` (from 1) of `count`.
    StaticEntry {
        pdo: UsedPdo,
        n: u8,
        count: u8,
    },
    /// 0x603F, the fault the drive is in (0: none); a drive without it is fine.
    ErrorCode,
    /// 0x1018 sub-index `sub` must read `expected`.
    Identity {
        sub: u8,
        expected: u32,
    },
    /// 0x607E, which must be 0 (the cell's `direction` is the only sign); a drive without
    /// it is not checked.
    Polarity,
    /// One object of the factor group (0x608F, 0x6091, 0x6092, 0x60A8, 0x60A9), judged
    /// whole after its last read ([`FactorGroup::judge`]); a drive without one is not
    /// checked for it.
    Factor(FactorObject),
    /// 0x6072 (per mille), which must not clip the cell's torque limit; read after 0x6076.
    MaxTorque,
    /// 0x1008, reported; a drive without it is fine.
    DeviceName,
    /// 0x605A / 0x605E, the drive's own stop reactions (the cell did not state them); a
    /// drive without them is fine, and said to be.
    QuickStopOption,
    FaultReactionOption,
    /// 0x6085, the drive's own quick stop ramp (the cell stated none).
    QuickStopDeceleration,
}

/// A PDO communication or mapping parameter (0x1400-0x1BFF).
fn is_pdo_parameter(index: u16) -> bool {
    (0x1400..0x1C00).contains(&index)
}

/// What an optional object start checks is, for its note when the drive has none.
fn checked_object_name(index: u16) -> &'static str {
    match index {
        ENCODER_RESOLUTION => "position encoder resolution",
        GEAR_RATIO => "gear ratio",
        FEED_CONSTANT => "feed constant",
        i if i == SI_UNIT_POSITION.index => "SI unit position",
        i if i == SI_UNIT_VELOCITY.index => "SI unit velocity",
        i if i == POLARITY.index => "polarity",
        i if i == MAX_TORQUE.index => "max torque",
        _ => "object",
    }
}

/// The factor group's objects, in the order start reads them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FactorObject {
    EncoderIncrements,
    EncoderRevolutions,
    GearMotor,
    GearShaft,
    Feed,
    FeedShaft,
    SiPosition,
    SiVelocity,
}

impl FactorObject {
    const ALL: [Self; 8] = [
        Self::EncoderIncrements,
        Self::EncoderRevolutions,
        Self::GearMotor,
        Self::GearShaft,
        Self::Feed,
        Self::FeedShaft,
        Self::SiPosition,
        Self::SiVelocity,
    ];

    fn address(self) -> Address {
        let sub = |index, sub| Address { index, sub };
        match self {
            Self::EncoderIncrements => sub(ENCODER_RESOLUTION, 1),
            Self::EncoderRevolutions => sub(ENCODER_RESOLUTION, 2),
            Self::GearMotor => sub(GEAR_RATIO, 1),
            Self::GearShaft => sub(GEAR_RATIO, 2),
            Self::Feed => sub(FEED_CONSTANT, 1),
            Self::FeedShaft => sub(FEED_CONSTANT, 2),
            Self::SiPosition => SI_UNIT_POSITION,
            Self::SiVelocity => SI_UNIT_VELOCITY,
        }
    }

    fn store(self, group: &mut FactorGroup, value: u32) {
        let slot = match self {
            Self::EncoderIncrements => &mut group.encoder[0],
            Self::EncoderRevolutions => &mut group.encoder[1],
            Self::GearMotor => &mut group.gear[0],
            Self::GearShaft => &mut group.gear[1],
            Self::Feed => &mut group.feed[0],
            Self::FeedShaft => &mut group.feed[1],
            Self::SiPosition => &mut group.si_position,
            Self::SiVelocity => &mut group.si_velocity,
        };
        *slot = Some(value);
    }
}

/// The PDOs the cell uses, each with the mapping it needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UsedPdo {
    Rpdo1,
    Tpdo1,
    Tpdo2,
}

impl UsedPdo {
    pub fn name(self) -> &'static str {
        match self {
            Self::Rpdo1 => "RPDO1",
            Self::Tpdo1 => "TPDO1",
            Self::Tpdo2 => "TPDO2",
        }
    }

    /// Its place in a drive's layouts.
    fn slot(self) -> usize {
        self as usize
    }

    /// nerve's own layout of it (the mapping it writes).
    fn packed(self) -> PdoLayout {
        PdoLayout::packed(self.entries())
    }

    /// Its mapping parameter's index.
    pub fn mapping_index(self) -> u16 {
        match self {
            Self::Rpdo1 => RPDO_MAPPING,
            Self::Tpdo1 => TPDO_MAPPING,
            Self::Tpdo2 => TPDO_MAPPING + 1,
        }
    }

    /// The entries the master reads (or writes) its frames by, in order.
    pub fn entries(self) -> &'static [u32] {
        match self {
            Self::Rpdo1 => &RPDO1_MAPPING,
            Self::Tpdo1 => &TPDO1_MAPPING,
            Self::Tpdo2 => &TPDO2_MAPPING,
        }
    }
}

/// What an SDO abort of a write means.
#[derive(Debug, Clone, Copy, PartialEq)]
enum OnAbort {
    /// The start fails naming the abort.
    Fail,
    /// An object the drive need not have (a PDO the cell does not use): "object does not
    /// exist" (0x06020000) or "sub-index does not exist" (0x06090011) skip the write.
    Absent,
    /// The first write of a mapping the cell uses: "read only" (0x06010002) means a static
    /// mapping, read back instead and accepted when it is the one the cell needs.
    Static(UsedPdo),
    /// The heartbeat consumer (0x1016:01): a drive without one watches the master by node
    /// guarding instead (0x100C, 0x100D written next); one with neither fails the start.
    Guarding,
    /// A set-up the drive may not take (0x1019, 0x60C2): absent, read only (a constant of
    /// its own) or out of its range; start goes on, and its note names the abort.
    Declinable,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    Read {
        at: Address,
        check: Check,
    },
    Write {
        at: Address,
        value: u32,
        size: u8,
        on_abort: OnAbort,
    },
}

impl Step {
    fn at(&self) -> Address {
        match *self {
            Self::Read { at, .. } | Self::Write { at, .. } => at,
        }
    }

    fn is_write(&self) -> bool {
        matches!(self, Self::Write { .. })
    }
}

/// How often 0x6061 is read back before start gives up on it.
const MODE_DISPLAY_READS: u8 = 10;
/// The SYNCs of the start's probe, and how long each waits for every drive's answer.
pub const PROBE_SYNCS: u8 = 16;
const PROBE_TIMEOUT_MS: u64 = 20;
/// Boot-ups during set-up after which a drive's set-up starts over, before start fails.
const MAX_REBOOTS: u8 = 2;
/// Fault resets of a drive that came to the start in fault, before start fails.
const MAX_FAULT_RESETS: u8 = 3;

fn ms(d: Duration) -> u64 {
    d.as_millis() as u64
}

fn ns(d: Duration) -> u64 {
    d.as_nanos().min(u64::MAX as u128) as u64
}

/// The SDO transfers that set one drive up, in order.
fn setup_script(node: NodeId, drive: &DriveParams, params: &MasterParams) -> Vec<Step> {
    let id = u32::from(node.get());
    let write = |index: u16, sub: u8, value: u32, size: u8| Step::Write {
        at: Address { index, sub },
        value,
        size,
        on_abort: OnAbort::Fail,
    };
    let mut steps = vec![
        Step::Read {
            at: DEVICE_TYPE,
            check: Check::DeviceType,
        },
        Step::Read {
            at: MOTOR_RATED_TORQUE,
            check: Check::RatedTorque,
        },
    ];
    let identity = [
        (1, drive.identity.vendor),
        (2, drive.identity.product),
        (4, drive.identity.serial),
    ];
    for (sub, expected) in identity {
        if let Some(expected) = expected {
            steps.push(Step::Read {
                at: Address {
                    index: IDENTITY,
                    sub,
                },
                check: Check::Identity { sub, expected },
            });
        }
    }
    // Units and polarity as the drive has them (each optional: a drive without the object
    // is not checked, and said to be).
    steps.extend([Step::Read {
        at: POLARITY,
        check: Check::Polarity,
    }]);
    steps.extend(FactorObject::ALL.map(|o| Step::Read {
        at: o.address(),
        check: Check::Factor(o),
    }));
    steps.extend([
        Step::Read {
            at: MAX_TORQUE,
            check: Check::MaxTorque,
        },
        Step::Read {
            at: ERROR_CODE,
            check: Check::ErrorCode,
        },
        // Reported (a segmented upload when longer than 4 bytes).
        Step::Read {
            at: DEVICE_NAME,
            check: Check::DeviceName,
        },
    ]);
    let mut map = |communication: u16, pdo: UsedPdo, cob_id: u32| {
        let (mapping_index, entries) = (pdo.mapping_index(), pdo.entries());
        steps.push(write(communication, 1, PDO_DISABLED | cob_id, 4));
        // The steps from here to the count are the mapping's (see `Master::read_back`).
        steps.push(Step::Write {
            at: Address {
                index: mapping_index,
                sub: 0,
            },
            value: 0,
            size: 1,
            on_abort: OnAbort::Static(pdo),
        });
        for (i, entry) in entries.iter().enumerate() {
            steps.push(write(mapping_index, i as u8 + 1, *entry, 4));
        }
        steps.push(write(mapping_index, 0, entries.len() as u32, 1));
        steps.push(write(communication, 2, u32::from(EVERY_SYNC), 1));
        steps.push(write(communication, 1, cob_id, 4));
    };
    let rpdo = |n: usize| u32::from(cob::RPDO[n]) + id;
    let tpdo = |n: usize| PDO_NO_RTR | (u32::from(cob::TPDO[n]) + id);
    map(RPDO_COMMUNICATION, UsedPdo::Rpdo1, rpdo(0));
    map(TPDO_COMMUNICATION, UsedPdo::Tpdo1, tpdo(0));
    map(TPDO_COMMUNICATION + 1, UsedPdo::Tpdo2, tpdo(1));
    // The PDOs a drive may have enabled by default would only load the bus; CiA 301 leaves
    // the number of PDOs to the device, so one it does not have is fine.
    let disable = |communication: u16, cob_id: u32| Step::Write {
        at: Address {
            index: communication,
            sub: 1,
        },
        value: PDO_DISABLED | cob_id,
        size: 4,
        on_abort: OnAbort::Absent,
    };
    for n in 1..4 {
        steps.push(disable(RPDO_COMMUNICATION + n as u16, rpdo(n)));
    }
    for n in 2..4 {
        steps.push(disable(TPDO_COMMUNICATION + n as u16, tpdo(n)));
    }
    let at = |a: Address, value: u32, size: u8| Step::Write {
        at: a,
        value,
        size,
        on_abort: OnAbort::Fail,
    };
    let (period_value, period_index) = interpolation_period(params.cycle_period);
    let optional = |a: Address, value: u32, size: u8| Step::Write {
        at: a,
        value,
        size,
        on_abort: OnAbort::Declinable,
    };
    steps.extend([
        // SYNC without a counter (0x1019 = 0, optional), which CiA 301 lets a drive take
        // only while its cycle period is 0: a drive left expecting a counter would take
        // the master's SYNCs for malformed.
        at(CYCLE_PERIOD, 0, 4),
        optional(SYNC_COUNTER_OVERFLOW, 0, 1),
        at(CYCLE_PERIOD, params.cycle_period.as_micros() as u32, 4),
        // The cycle a drive in CST expects its targets at (0x60C2, optional).
        optional(
            Address {
                index: INTERPOLATION_PERIOD,
                sub: 1,
            },
            u32::from(period_value),
            1,
        ),
        optional(
            Address {
                index: INTERPOLATION_PERIOD,
                sub: 2,
            },
            period_index as u8 as u32,
            1,
        ),
        // Optional (CiA 301): a drive without it is probed at start like any other.
        Step::Write {
            at: SYNC_WINDOW,
            value: params.sync_window.as_micros() as u32,
            size: 4,
            on_abort: OnAbort::Absent,
        },
        at(
            PRODUCER_HEARTBEAT,
            ms(params.drive_heartbeat_period) as u32,
            2,
        ),
        Step::Write {
            at: CONSUMER_HEARTBEAT,
            value: u32::from(params.master_node.get()) << 16
                | ms(params.drive_consumer_timeout) as u32,
            size: 4,
            on_abort: OnAbort::Guarding,
        },
        at(
            ABORT_CONNECTION_OPTION,
            ABORT_CONNECTION_QUICK_STOP as u16 as u32,
            2,
        ),
        // The stop reactions: the cell's, written, or the drive's own, read and reported.
        match drive.quick_stop_option {
            Some(code) => at(QUICK_STOP_OPTION, code as u16 as u32, 2),
            None => Step::Read {
                at: QUICK_STOP_OPTION,
                check: Check::QuickStopOption,
            },
        },
        match drive.fault_reaction_option {
            Some(code) => at(FAULT_REACTION_OPTION, code as u16 as u32, 2),
            None => Step::Read {
                at: FAULT_REACTION_OPTION,
                check: Check::FaultReactionOption,
            },
        },
        // Checked by `validate`: it converts.
        match drive
            .quick_stop_deceleration_rad_s2
            .and_then(|a| drive.geometry.acceleration_to_increments_per_s2(a))
        {
            Some(increments) => at(QUICK_STOP_DECELERATION, increments, 4),
            None => Step::Read {
                at: QUICK_STOP_DECELERATION,
                check: Check::QuickStopDeceleration,
            },
        },
        at(MODES_OF_OPERATION, MODE_CST as u8 as u32, 1),
        Step::Read {
            at: MODES_OF_OPERATION_DISPLAY,
            check: Check::ModeDisplay,
        },
    ]);
    // What the drive's EDS says it does not have is not asked for: the PDOs beyond those
    // used, and the optional objects (the required ones were checked at load). One without
    // a heartbeat consumer is guarded (checked at load: it has 0x100C and 0x100D).
    if let Some(eds) = &drive.eds {
        if !eds.has(CONSUMER_HEARTBEAT)
            && let Some(i) = steps.iter().position(|s| s.at() == CONSUMER_HEARTBEAT)
        {
            steps.splice(i..=i, guarding_steps(params));
        }
        steps.retain(|step| eds.has(step.at()));
    }
    steps
}

/// Node guarding: the master's guard requests every heartbeat period, and the drive's life
/// time as near the heartbeat consumer's timeout as whole periods make it. Its own heartbeat
/// off first (0x1017 = 0): CiA 301 has a drive with a heartbeat period answer no guarding.
fn guarding_steps(params: &MasterParams) -> [Step; 3] {
    let guard_ms = ms(params.heartbeat_period).max(1);
    let factor = ms(params.drive_consumer_timeout)
        .div_ceil(guard_ms)
        .clamp(1, 255);
    let write = |at, value, size| Step::Write {
        at,
        value,
        size,
        on_abort: OnAbort::Fail,
    };
    [
        write(PRODUCER_HEARTBEAT, 0, 2),
        write(GUARD_TIME, guard_ms.min(u64::from(u16::MAX)) as u32, 2),
        write(LIFE_TIME_FACTOR, factor as u32, 1),
    ]
}

#[derive(Debug, Clone, Copy)]
struct Outstanding {
    step: Step,
    sent_ns: u64,
}

struct Drive {
    params: DriveParams,
    script: Vec<Step>,
    next_step: usize,
    outstanding: Option<Outstanding>,
    mode_reads: u8,
    booted: bool,
    reboots: u8,
    failure: Option<StartError>,
    scaling: Option<JointScaling>,
    tpdo1: Option<(Tpdo1, u64)>,
    tpdo2: Option<(Tpdo2, u64)>,
    statusword: Option<u16>,
    last_emcy: Option<u16>,
    /// The entries of the static mapping being read back.
    static_read: Vec<u32>,
    /// PDO parameters the drive does not have (the writes that disable unused PDOs,
    /// skipped), and the mappings it has static (read back, as the cell needs them).
    absent: Vec<Address>,
    static_pdos: Vec<UsedPdo>,
    /// Frames of this drive the master did not use (counted in [`UnusedFrames`] too).
    unused_frames: u64,
    /// Warning EMCYs so far, the last one's code, and whether it still stands (no
    /// all-clear 0x0000 since).
    emcy_warnings: u64,
    last_warning: Option<u16>,
    warning_active: bool,
    /// TPDOs that came while no cycle was open (after its measurement ended, before the
    /// next SYNC): answers to an earlier SYNC, never taken.
    late_tpdos: u64,
    /// TPDOs that came twice in one cycle: the first answered an earlier SYNC (the newer
    /// one is taken).
    stale_tpdos: u64,
    /// TPDO1 and TPDO2 answers to the last SYNC between cycles not yet come; at a cycle's
    /// SYNC, those still owed: the first of each kind in the cycle is taken for the late
    /// answer it may be, never for the cycle's.
    idle_owed: [bool; 2],
    idle_skip: [bool; 2],
    /// Whether a cycle has seen it in operation enabled (from then on, switched on is a
    /// drive that left operation).
    enabled: bool,
    /// The disable's first round: disable operation (0x07) whatever its last statusword.
    disable_operation_first: bool,
    /// What its statusword said in the cycles it was commanded torque in operation enabled.
    bits: StatusBits,
    /// Busy aborts of the current step so far, and when its next try goes out; and of the
    /// whole set-up.
    busy_retries: u8,
    retry_at_ns: u64,
    busy_total: u32,
    /// The last SDO response taken and when: what a second device with this node id is
    /// seen by.
    last_answer: Option<(SdoResponse, u64)>,
    twin: SecondDeviceEvidence,
    /// Fault resets sent to a drive that came to the walk in fault, whether bit 7 is high
    /// now (a reset is its rising edge), and the fault's EMCY code when it cleared.
    fault_resets: u8,
    reset_bit_high: bool,
    walk_began: bool,
    /// Whether the walk has had both TPDOs from it, and after how many walk SYNCs not.
    measured: bool,
    walk_misses: u32,
    /// The start's probe: SYNC to its last TPDO, per probe SYNC answered (ns).
    probe_latencies: [u64; PROBE_SYNCS as usize],
    probe_answered: u8,
    reset_from: Option<Option<u16>>,
    /// 0x603F as set-up read it (None: no such object, or 0: no fault).
    error_code: Option<u16>,
    /// The drive's own stop reactions as set-up read them (the cell stated none): the code,
    /// or None when the drive has no such object.
    own_reactions: [Option<Option<i16>>; 2],
    /// Its own quick stop ramp (0x6085, increments/s^2) as set-up read it, or None when it
    /// has no such object.
    own_deceleration: Option<Option<u32>>,
    /// The factor group as read so far; the optional checks the drive had no object for.
    factor: FactorGroup,
    /// Optional set-up writes the drive declined (read only, out of range), with the abort.
    declined: Vec<(Address, AbortCode)>,
    unchecked: Vec<Address>,
    /// Where the used PDOs' objects sit in their frames (RPDO1, TPDO1, TPDO2): nerve's own
    /// order, or a static mapping's.
    layouts: [PdoLayout; 3],
    /// 0x1008 as read, and the segmented upload under way.
    device_name: Option<String>,
    segment: Option<Segmented>,
    /// Watched by node guarding (it has no heartbeat consumer): the master's guard requests,
    /// the toggle its next answer must carry, and the answers whose toggle did not alternate.
    guarded: bool,
    guard_toggle: bool,
    guard_answers: u64,
    guard_toggle_errors: u64,
}

/// A segmented upload under way: the toggle its next segment must carry, the bytes so far,
/// and whether the next segment's request is still to be sent.
#[derive(Debug)]
struct Segmented {
    toggle: bool,
    bytes: Vec<u8>,
    request_due: bool,
}

/// The longest device name the master takes.
const MAX_DEVICE_NAME: u32 = 255;

/// A VISIBLE_STRING's text, without the NULs some devices pad it with.
fn visible_string(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes)
        .trim_end_matches('\0')
        .to_owned()
}

impl Drive {
    fn node(&self) -> NodeId {
        self.params.node
    }

    fn configured(&self) -> bool {
        self.next_step == self.script.len() && self.outstanding.is_none()
    }

    /// RPDO1 as this drive maps it.
    fn rpdo_frame(&self, rpdo: Rpdo1) -> Frame {
        rpdo.encode_in(self.node(), &self.layouts[UsedPdo::Rpdo1.slot()])
    }

    fn state(&self) -> Option<DriveState> {
        self.statusword.and_then(DriveState::from_statusword)
    }

    /// The probe's median and worst SYNC-to-answer times (ns), once it answered any.
    fn sync_answer(&self) -> Option<(u64, u64)> {
        let mut answers = self.probe_latencies;
        let answers = &mut answers[..usize::from(self.probe_answered)];
        answers.sort_unstable();
        Some((*answers.get(answers.len() / 2)?, *answers.last()?))
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    Booting {
        since_ns: u64,
    },
    Configuring,
    /// SYNCs one at a time, each answered (or timed out) before the next: how long each
    /// drive takes to answer a SYNC, measured where no answer can pass for another SYNC's.
    Probing {
        probes: u8,
        sent_ns: Option<u64>,
        last_sent_ns: u64,
    },
    Enabling {
        since_ns: u64,
        next_sync_ns: u64,
    },
    Operational,
    Failed,
}

/// What every later [`Master::command`] sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Intent {
    Torque,
    QuickStop,
    Disable,
}

/// The CiA 402 master; see the module documentation.
pub struct Master {
    params: MasterParams,
    drives: Vec<Drive>,
    /// Drive index by node id.
    index_of: [Option<u8>; 128],
    phase: Phase,
    intent: Intent,
    failure: Option<StartError>,
    next_heartbeat_ns: u64,
    /// The first event of this cycle (EMCY, bus error, NMT state change).
    event: Option<CycleFault>,
    /// Drives whose TPDOs were all there at the last `end_cycle`.
    fresh: NodeSet,
    state: JointState,
    unused: UnusedFrames,
    /// Between `begin_cycle` and `end_cycle`: a TPDO that comes outside answered an earlier
    /// SYNC.
    window_open: bool,
    /// Cycles in a row whose torque commands did not all go out.
    unsent_cycles: u32,
    /// The last SYNC sent (a cycle's or one between cycles), and whether it was one
    /// between cycles ([`Master::keep_alive`]).
    last_sync_ns: u64,
    last_sync_idle: bool,
    /// Whether a command has carried torque (enable operation) yet, and the SYNC that
    /// followed the first: the drives have `operation_enable_timeout` from then to show operation
    /// enabled.
    torque_sent: bool,
    first_torque_ns: Option<u64>,
}

impl Master {
    /// What the start found a drive to be other than nerve's default (PDOs it does not
    /// have, mappings it has static), a line per drive, for the plant's log.
    pub fn start_notes(&self) -> Vec<String> {
        self.drives
            .iter()
            .filter_map(|d| {
                let mut parts = Vec::new();
                if d.busy_total > 0 {
                    parts.push(format!(
                        "answered {} SDO request(s) busy (its present state or local control), \
                         each asked again after a back-off",
                        d.busy_total
                    ));
                }
                let pdos: Vec<String> = d
                    .absent
                    .iter()
                    .filter(|a| is_pdo_parameter(a.index))
                    .map(|a| a.to_string())
                    .collect();
                if !pdos.is_empty() {
                    parts.push(format!(
                        "has no {} (PDOs the cell does not use)",
                        pdos.join(", ")
                    ));
                }
                if d.guarded {
                    let [_, guard, factor] = guarding_steps(&self.params).map(|s| match s {
                        Step::Write { value, .. } => value,
                        Step::Read { .. } => 0,
                    });
                    parts.push(format!(
                        "has no heartbeat consumer ({CONSUMER_HEARTBEAT}): watches the master by \
                         node guarding ({GUARD_TIME} = {guard} ms, {LIFE_TIME_FACTOR} = {factor})"
                    ));
                }
                if !d.unchecked.is_empty() {
                    let list: Vec<String> = d
                        .unchecked
                        .iter()
                        .map(|a| format!("{} ({:#06x})", checked_object_name(a.index), a.index))
                        .collect();
                    parts.push(format!("has no {}: not checked", list.join(", ")));
                }
                if !d.declined.is_empty() {
                    let list: Vec<String> = d
                        .declined
                        .iter()
                        .map(|(a, code)| format!("{a} ({code})"))
                        .collect();
                    parts.push(format!("declined {}: left as it has them", list.join(", ")));
                }
                if d.absent.contains(&SYNC_WINDOW) {
                    parts.push(format!(
                        "has no synchronous window ({SYNC_WINDOW}): nothing keeps an answer \
                         later than a period from looking current"
                    ));
                }
                if d.fault_resets > 0 {
                    let code = d
                        .reset_from
                        .flatten()
                        .map(|c| format!(" (error code {c:#06x})"))
                        .unwrap_or_default();
                    parts.push(format!(
                        "came to the start in fault{code}, reset by {} fault reset(s)",
                        d.fault_resets
                    ));
                }
                for (reaction, at, text) in [
                    (
                        d.own_reactions[0],
                        QUICK_STOP_OPTION,
                        "on a quick stop" as &str,
                    ),
                    (d.own_reactions[1], FAULT_REACTION_OPTION, "on a fault"),
                ] {
                    let describe = |code| {
                        if at == QUICK_STOP_OPTION {
                            quick_stop_option_text(code)
                        } else {
                            fault_reaction_option_text(code)
                        }
                    };
                    match reaction {
                        Some(Some(code)) => parts.push(format!(
                            "{text} its own reaction {at} = {code} ({})",
                            describe(code)
                        )),
                        Some(None) => parts.push(format!("{text} a reaction of its own (no {at})")),
                        None => {}
                    }
                }
                match d.own_deceleration {
                    Some(Some(increments)) => parts.push(format!(
                        "its own quick stop ramp {QUICK_STOP_DECELERATION} = {increments} \
                         increments/s^2 ({:.3} rad/s^2 at the joint)",
                        d.params
                            .geometry
                            .increments_per_s2_to_acceleration(increments)
                    )),
                    Some(None) => parts.push(format!(
                        "a quick stop ramp of its own (no {QUICK_STOP_DECELERATION})"
                    )),
                    None => {}
                }
                if !d.static_pdos.is_empty() {
                    let list: Vec<String> = d
                        .static_pdos
                        .iter()
                        .map(|&p| {
                            if d.layouts[p.slot()] == p.packed() {
                                p.name().to_owned()
                            } else {
                                format!("{} (in its own order)", p.name())
                            }
                        })
                        .collect();
                    parts.push(format!(
                        "{} mapped static, as the cell needs",
                        list.join(", ")
                    ));
                }
                (!parts.is_empty()).then(|| format!("drive {}: {}", d.node(), parts.join("; ")))
            })
            .collect()
    }

    pub fn new(params: MasterParams) -> Result<Self, ParamsError> {
        validate(&params)?;
        let mut index_of = [None; 128];
        let drives: Vec<Drive> = params
            .drives
            .iter()
            .enumerate()
            .map(|(i, d)| {
                index_of[usize::from(d.node.get())] = Some(i as u8);
                Drive {
                    params: d.clone(),
                    script: setup_script(d.node, d, &params),
                    next_step: 0,
                    outstanding: None,
                    mode_reads: 0,
                    booted: false,
                    reboots: 0,
                    failure: None,
                    scaling: None,
                    tpdo1: None,
                    tpdo2: None,
                    statusword: None,
                    last_emcy: None,
                    static_read: Vec::with_capacity(8),
                    // One whose EDS has no synchronous window is not asked for it, and is
                    // as unguarded against late answers as one that answers "no object".
                    absent: d
                        .eds
                        .as_ref()
                        .filter(|e| !e.has(SYNC_WINDOW))
                        .map_or_else(Vec::new, |_| vec![SYNC_WINDOW]),
                    static_pdos: Vec::new(),
                    layouts: [UsedPdo::Rpdo1, UsedPdo::Tpdo1, UsedPdo::Tpdo2].map(UsedPdo::packed),
                    unused_frames: 0,
                    emcy_warnings: 0,
                    last_warning: None,
                    warning_active: false,
                    late_tpdos: 0,
                    bits: StatusBits::default(),
                    busy_retries: 0,
                    retry_at_ns: 0,
                    busy_total: 0,
                    stale_tpdos: 0,
                    idle_owed: [false; 2],
                    idle_skip: [false; 2],
                    enabled: false,
                    disable_operation_first: false,
                    last_answer: None,
                    twin: SecondDeviceEvidence::default(),
                    fault_resets: 0,
                    reset_bit_high: false,
                    walk_began: false,
                    measured: false,
                    walk_misses: 0,
                    probe_latencies: [0; PROBE_SYNCS as usize],
                    probe_answered: 0,
                    reset_from: None,
                    error_code: None,
                    own_reactions: [None; 2],
                    own_deceleration: None,
                    factor: FactorGroup::default(),
                    declined: Vec::new(),
                    unchecked: Vec::new(),
                    device_name: None,
                    segment: None,
                    guarded: d.eds.as_ref().is_some_and(|e| !e.has(CONSUMER_HEARTBEAT)),
                    guard_toggle: false,
                    guard_answers: 0,
                    guard_toggle_errors: 0,
                }
            })
            .collect();
        let n = drives.len();
        Ok(Self {
            params,
            drives,
            index_of,
            phase: Phase::Idle,
            intent: Intent::Torque,
            failure: None,
            next_heartbeat_ns: 0,
            event: None,
            fresh: NodeSet::default(),
            state: JointState {
                position: vec![0.0; n],
                velocity: vec![0.0; n],
                torque: vec![0.0; n],
                statusword: vec![0; n],
                sync_ns: 0,
                tpdo_latency_ns: None,
            },
            unused: UnusedFrames::default(),
            window_open: false,
            unsent_cycles: 0,
            last_sync_ns: 0,
            last_sync_idle: false,
            torque_sent: false,
            first_torque_ns: None,
        })
    }

    pub fn params(&self) -> &MasterParams {
        &self.params
    }

    /// The node of each joint, in joint order.
    pub fn nodes(&self) -> impl Iterator<Item = NodeId> + '_ {
        self.drives.iter().map(Drive::node)
    }

    /// A joint's conversions, known once its rated torque was read at start.
    pub fn scaling(&self, joint: usize) -> Option<&JointScaling> {
        self.drives.get(joint).and_then(|d| d.scaling.as_ref())
    }

    pub fn is_operational(&self) -> bool {
        self.phase == Phase::Operational
    }

    /// Brings every drive to switched on, its joint measured; see the module documentation.
    pub fn poll_start(
        &mut self,
        now_ns: u64,
        tx: &mut impl FrameSink,
    ) -> Result<StartProgress, StartError> {
        if let Some(failure) = &self.failure {
            return Err(failure.clone());
        }
        if let Some(failure) = self.drives.iter().find_map(|d| {
            // Whatever went wrong, two devices answering as one explain it first; and two
            // answers to two requests are enough to stop: both devices would take the
            // torque.
            let twin = |failure: Option<StartError>| StartError::SecondDevice {
                node: d.node(),
                evidence: d.twin,
                failure: failure.map(Box::new),
            };
            match d.failure.clone() {
                Some(f) if d.twin.any() => Some(twin(Some(f))),
                Some(f) => Some(f),
                None if d.twin.sdo_answered_twice >= 2 => Some(twin(None)),
                None => None,
            }
        }) {
            return Err(self.fail(failure, tx));
        }
        match self.phase {
            Phase::Idle => {
                for d in &mut self.drives {
                    d.booted = false;
                    tx.send(
                        Nmt {
                            command: NmtCommand::ResetCommunication,
                            node: Some(d.params.node),
                        }
                        .encode(),
                    );
                }
                self.phase = Phase::Booting { since_ns: now_ns };
                self.next_heartbeat_ns = now_ns;
            }
            Phase::Booting { since_ns } => {
                if let Some(d) = self.drives.iter().find(|d| !d.booted) {
                    if now_ns.saturating_sub(since_ns) > ns(self.params.boot_timeout) {
                        let node = d.node();
                        return Err(self.fail(StartError::NoBootUp { node }, tx));
                    }
                } else {
                    self.phase = Phase::Configuring;
                }
            }
            Phase::Configuring => {
                if let Some(failure) = self.advance_scripts(now_ns, tx) {
                    return Err(self.fail(failure, tx));
                }
                if self.drives.iter().all(Drive::configured) {
                    for d in &self.drives {
                        tx.send(
                            Nmt {
                                command: NmtCommand::Start,
                                node: Some(d.node()),
                            }
                            .encode(),
                        );
                    }
                    self.phase = Phase::Probing {
                        probes: 0,
                        sent_ns: None,
                        last_sent_ns: 0,
                    };
                }
            }
            Phase::Probing {
                mut probes,
                mut sent_ns,
                mut last_sent_ns,
            } => {
                let timeout = PROBE_TIMEOUT_MS * 1_000_000;
                if let Some(sent) = sent_ns
                    && (self.cycle_complete() || now_ns.saturating_sub(sent) > timeout)
                {
                    for d in &mut self.drives {
                        if let (Some((_, at1)), Some((_, at2))) = (d.tpdo1, d.tpdo2) {
                            d.probe_latencies[usize::from(d.probe_answered)] =
                                at1.max(at2).saturating_sub(sent);
                            d.probe_answered += 1;
                        }
                    }
                    probes += 1;
                    sent_ns = None;
                }
                if sent_ns.is_none() && probes == PROBE_SYNCS {
                    if let Some(failure) = self.judge_probe() {
                        return Err(self.fail(failure, tx));
                    }
                    self.phase = Phase::Enabling {
                        since_ns: now_ns,
                        next_sync_ns: now_ns,
                    };
                    return self.poll_start(now_ns, tx);
                }
                // One SYNC at a time, never faster than the cell's period.
                let period = ns(self.params.cycle_period);
                if sent_ns.is_none() && (probes == 0 || now_ns >= last_sent_ns + period) {
                    for d in &mut self.drives {
                        d.tpdo1 = None;
                        d.tpdo2 = None;
                    }
                    self.state.sync_ns = now_ns;
                    tx.send(Sync { counter: None }.encode());
                    (sent_ns, last_sent_ns) = (Some(now_ns), now_ns);
                }
                self.phase = Phase::Probing {
                    probes,
                    sent_ns,
                    last_sent_ns,
                };
            }
            Phase::Enabling {
                since_ns,
                next_sync_ns,
            } => {
                if now_ns >= next_sync_ns {
                    self.walk_measurement(since_ns);
                    if self.walk_step(tx)? {
                        self.phase = Phase::Operational;
                        self.intent = Intent::Torque;
                        return Ok(StartProgress::Done);
                    }
                    if now_ns.saturating_sub(since_ns) > ns(self.params.enable_timeout) {
                        let d = self
                            .drives
                            .iter()
                            .find(|d| d.state() != Some(DriveState::SwitchedOn))
                            .unwrap_or(&self.drives[0]);
                        let failure = match self.drives.iter().find(|d| !d.measured) {
                            Some(late) if late.statusword.is_some() => StartError::NotMeasured {
                                node: late.node(),
                                syncs: late.walk_misses,
                            },
                            _ => StartError::EnableTimeout {
                                node: d.node(),
                                statusword: d.statusword,
                            },
                        };
                        return Err(self.fail(failure, tx));
                    }
                    for d in &mut self.drives {
                        d.tpdo1 = None;
                        d.tpdo2 = None;
                    }
                    self.state.sync_ns = now_ns;
                    self.last_sync_ns = now_ns;
                    tx.send(Sync { counter: None }.encode());
                    let period = ns(self.params.cycle_period);
                    // After a stall, resume the period from now rather than burst SYNCs.
                    let next = next_sync_ns + period;
                    self.phase = Phase::Enabling {
                        since_ns,
                        next_sync_ns: if next <= now_ns {
                            now_ns + period
                        } else {
                            next
                        },
                    };
                }
            }
            Phase::Operational => return Ok(StartProgress::Done),
            Phase::Failed => unreachable!("a failure is returned above"),
        }
        self.heartbeat_if_due(now_ns, tx);
        Ok(StartProgress::Pending {
            next_poll_ns: self.next_start_deadline(now_ns),
        })
    }

    /// The earliest time `poll_start` has something to do without a frame arriving.
    fn next_start_deadline(&self, now_ns: u64) -> u64 {
        let mut next = self.next_heartbeat_ns;
        match self.phase {
            Phase::Booting { since_ns } => {
                next = next.min(since_ns + ns(self.params.boot_timeout) + 1)
            }
            Phase::Configuring => {
                for d in &self.drives {
                    let sent = d.outstanding.map_or(now_ns, |o| o.sent_ns);
                    next = next.min(sent + ns(self.params.sdo_timeout) + 1);
                }
            }
            Phase::Enabling { next_sync_ns, .. } => next = next.min(next_sync_ns),
            Phase::Probing {
                sent_ns,
                last_sent_ns,
                ..
            } => {
                next = next.min(match sent_ns {
                    Some(sent) => sent + PROBE_TIMEOUT_MS * 1_000_000 + 1,
                    None => last_sent_ns + ns(self.params.cycle_period),
                })
            }
            _ => {}
        }
        next.max(now_ns)
    }

    fn heartbeat_if_due(&mut self, now_ns: u64, tx: &mut impl FrameSink) {
        if now_ns < self.next_heartbeat_ns {
            return;
        }
        let state = match self.phase {
            Phase::Probing { .. } | Phase::Enabling { .. } | Phase::Operational => {
                NmtState::Operational
            }
            _ => NmtState::PreOperational,
        };
        tx.send(
            Heartbeat {
                node: self.params.master_node,
                state,
            }
            .encode(),
        );
        // Node guarding, at the same period: a remote frame on each guarded drive's 0x700 +
        // node (its answer keeps the drive's life guarding quiet).
        for d in self.drives.iter().filter(|d| d.guarded) {
            let id = CanId::standard(cob::HEARTBEAT + u16::from(d.node().get())).expect("11-bit");
            if let Ok(request) = Frame::remote(id, 1) {
                tx.send(request);
            }
        }
        let period = ns(self.params.heartbeat_period);
        self.next_heartbeat_ns += period;
        if self.next_heartbeat_ns <= now_ns {
            self.next_heartbeat_ns = now_ns + period;
        }
    }

    /// What the probe found: a drive that answered too few of its SYNCs, or whose median
    /// answer came after the synchronous window (a drive without 0x1007 that would answer
    /// after the next SYNC), fails the start. One slower than the plant's measurement
    /// window starts: the loop counts its late answers and stops the arm on too many.
    fn judge_probe(&mut self) -> Option<StartError> {
        let window = ns(self.params.sync_window);
        for d in &mut self.drives {
            let answered = d.probe_answered;
            if answered < PROBE_SYNCS / 2 {
                return Some(StartError::SyncUnanswered {
                    node: d.node(),
                    answered,
                    probes: PROBE_SYNCS,
                    timeout_ms: PROBE_TIMEOUT_MS,
                });
            }
            let (median, worst) = d.sync_answer().expect("answered");
            if self.params.realtime && median > window {
                return Some(StartError::SlowAnswers {
                    node: d.node(),
                    median_us: median / 1000,
                    worst_us: worst / 1000,
                    answered,
                    window_us: window / 1000,
                });
            }
        }
        None
    }

    /// Sends each idle drive's next SDO request; returns a timeout as a failure.
    fn advance_scripts(&mut self, now_ns: u64, tx: &mut impl FrameSink) -> Option<StartError> {
        let timeout = ns(self.params.sdo_timeout);
        for d in &mut self.drives {
            if let Some(out) = d.outstanding {
                if now_ns.saturating_sub(out.sent_ns) > timeout {
                    let at = out.step.at();
                    let abort = SdoRequest::Abort {
                        at,
                        code: AbortCode::TIMEOUT,
                    };
                    tx.send(abort.encode(d.node()));
                    return Some(StartError::SdoTimeout {
                        node: d.node(),
                        at,
                        write: out.step.is_write(),
                    });
                }
                continue;
            }
            let Some(&step) = d.script.get(d.next_step) else {
                continue;
            };
            if now_ns < d.retry_at_ns {
                continue;
            }
            // A segmented upload's next segment, with its toggle.
            if let Some(seg) = d.segment.as_mut().filter(|s| s.request_due) {
                seg.request_due = false;
                tx.send(SdoRequest::UploadSegment { toggle: seg.toggle }.encode(d.node()));
                d.outstanding = Some(Outstanding {
                    step,
                    sent_ns: now_ns,
                });
                continue;
            }
            let request = match step {
                Step::Read { at, .. } => SdoRequest::Upload { at },
                Step::Write {
                    at, value, size, ..
                } => SdoRequest::Download {
                    at,
                    data: Expedited::new(value, size),
                    size_indicated: true,
                },
            };
            tx.send(request.encode(d.node()));
            d.outstanding = Some(Outstanding {
                step,
                sent_ns: now_ns,
            });
        }
        None
    }

    /// What came since the last walk SYNC: a drive whose TPDO1 and TPDO2 both came is
    /// measured, its joint's state taken from them (the pose the loop's first tick starts
    /// from, even if that tick's own TPDOs are late). Late answers count: a drive not
    /// enabled holds its joint by its brake, so any answer of the walk describes where it
    /// is (one that came to the walk enabled is first brought to switched on).
    fn walk_measurement(&mut self, walk_began_ns: u64) {
        if self.state.sync_ns < walk_began_ns {
            return; // no walk SYNC sent yet
        }
        for (i, d) in self.drives.iter_mut().enumerate() {
            let (Some((t1, _)), Some((t2, _)), Some(scaling)) = (d.tpdo1, d.tpdo2, &d.scaling)
            else {
                d.walk_misses += 1;
                continue;
            };
            d.measured = true;
            self.state.position[i] = scaling.increments_to_angle(t1.position);
            self.state.torque[i] = scaling.per_mille_to_torque(t1.torque);
            self.state.velocity[i] = scaling.increments_per_s_to_velocity(t2.velocity);
        }
    }

    /// One SYNC period of the walk: each drive's next controlword from its last
    /// statusword. True when every drive is switched on and every joint measured.
    fn walk_step(&mut self, tx: &mut impl FrameSink) -> Result<bool, StartError> {
        // Start ends once every drive is switched on and every joint measured: operation
        // is enabled by the first torque (a switched on drive produces none, its brake
        // holding).
        let all_measured = self.drives.iter().all(|d| d.measured);
        let mut all_switched_on = all_measured;
        for i in 0..self.drives.len() {
            let d = &self.drives[i];
            let Some(statusword) = d.statusword else {
                all_switched_on = false;
                continue;
            };
            let state = DriveState::from_statusword(statusword);
            let first = !d.walk_began;
            let in_fault = matches!(
                state,
                Some(DriveState::Fault | DriveState::FaultReactionActive)
            );
            // A drive that comes to the walk in fault kept it from before: reset it (bit 7
            // rising), a few times; one that faults during the walk fails the start.
            let d = &mut self.drives[i];
            d.walk_began = true;
            if in_fault && (first || d.fault_resets > 0) {
                if d.fault_resets >= MAX_FAULT_RESETS && !d.reset_bit_high {
                    let failure = StartError::FaultNotReset {
                        node: d.node(),
                        statusword,
                        emcy_code: d.error_code.or(d.last_emcy),
                        resets: d.fault_resets,
                    };
                    return Err(self.fail(failure, tx));
                }
                let cw = if d.reset_bit_high {
                    controlword::DISABLE_VOLTAGE
                } else {
                    d.fault_resets += 1;
                    controlword::FAULT_RESET
                };
                d.reset_bit_high = !d.reset_bit_high;
                all_switched_on = false;
                let rpdo = Rpdo1 {
                    controlword: cw,
                    target_torque: 0,
                };
                tx.send(d.rpdo_frame(rpdo));
                continue;
            }
            if d.fault_resets > 0 && d.reset_from.is_none() {
                d.reset_from = Some(d.error_code.or(d.last_emcy));
            }
            let d = &self.drives[i];
            let cw = match state {
                // Enabled from before (a drive that kept operation through a reset of
                // communication): disable operation, back to switched on.
                Some(DriveState::OperationEnabled) => controlword::SWITCH_ON,
                Some(DriveState::Fault | DriveState::FaultReactionActive) => {
                    let failure = StartError::DriveFault {
                        node: d.node(),
                        statusword,
                    };
                    return Err(self.fail(failure, tx));
                }
                Some(DriveState::SwitchOnDisabled) => controlword::SHUTDOWN,
                Some(DriveState::ReadyToSwitchOn | DriveState::SwitchedOn) => {
                    controlword::SWITCH_ON
                }
                // Quick stop active (a previous run's stop): back to switch on disabled first.
                Some(DriveState::QuickStopActive) => controlword::DISABLE_VOLTAGE,
                Some(DriveState::NotReadyToSwitchOn) | None => controlword::DISABLE_VOLTAGE,
            };
            all_switched_on &= d.state() == Some(DriveState::SwitchedOn);
            let rpdo = Rpdo1 {
                controlword: cw,
                target_torque: 0,
            };
            tx.send(d.rpdo_frame(rpdo));
        }
        Ok(all_switched_on)
    }

    /// Latches a start failure; a failed walk quick-stops every drive.
    fn fail(&mut self, failure: StartError, tx: &mut impl FrameSink) -> StartError {
        if matches!(self.phase, Phase::Enabling { .. }) {
            self.send_to_all(controlword::QUICK_STOP, tx);
            tx.send(Sync { counter: None }.encode());
        }
        self.phase = Phase::Failed;
        self.failure = Some(failure.clone());
        failure
    }

    /// Whether every drive's frame went out.
    fn send_to_all(&self, controlword: u16, tx: &mut impl FrameSink) -> bool {
        let mut all_sent = true;
        for d in &self.drives {
            let rpdo = Rpdo1 {
                controlword,
                target_torque: 0,
            };
            all_sent &= tx.send(d.rpdo_frame(rpdo));
        }
        all_sent
    }

    /// Takes one received frame, during start and during cycles. `received_ns` is its
    /// receive time on the clock `now_ns` comes from.
    pub fn on_frame(&mut self, received_ns: u64, frame: &Frame) {
        let cob_id = match frame {
            Frame::Error(e) => {
                // Bus off: the master's frames no longer reach the drives. Everything else
                // is counted by its most serious class; a bus that degrades further goes
                // bus off, and drives that stop hearing the master say so (0x8130).
                use nerve_can::{controller_status as cs, error_class as ec};
                let controller = e.class() & ec::CONTROLLER != 0;
                let u = &mut self.unused;
                if e.is_bus_off() {
                    self.on_bus_error(*e);
                } else if e.is_error_passive() {
                    u.error_passive += 1;
                } else if controller && e.data()[1] & (cs::RX_WARNING | cs::TX_WARNING) != 0 {
                    u.error_warning += 1;
                } else if e.class() & ec::LOST_ARBITRATION != 0 {
                    u.lost_arbitration += 1;
                } else if e.class() & ec::RESTARTED != 0 {
                    u.bus_restarted += 1;
                } else {
                    u.error_frames += 1;
                }
                return;
            }
            Frame::Data(f) if !f.id().is_extended() => f.id().raw() as u16,
            _ => {
                self.unused.not_canopen += 1;
                return;
            }
        };
        // A guarded drive's answer to node guarding: its NMT state with a toggle bit (a
        // boot-up, 0x00, is a boot-up still).
        if let Frame::Data(f) = frame
            && cob_id & 0x780 == cob::HEARTBEAT
            && let [byte] = *f.data()
            && byte != 0
            && let Some(i) = self.index_of[usize::from(cob_id & 0x7F)]
            && self.drives[usize::from(i)].guarded
        {
            self.on_guard_answer(usize::from(i), byte);
            return;
        }
        let message = match Message::decode(frame) {
            Ok(m) => m,
            Err(_) => {
                // Whose it was, by its id: a drive's frame that does not decode, or one at
                // an id of nobody the cell knows.
                let (function, node) = (cob_id & 0x780, (cob_id & 0x7F) as usize);
                match self.index_of.get(node).copied().flatten() {
                    Some(i) if function != 0 => {
                        self.unused_of(usize::from(i), |u| &mut u.malformed)
                    }
                    _ if cob_id == cob::NMT || cob_id == cob::SYNC => self.unused.foreign += 1,
                    _ => self.unused.unknown_node += 1,
                }
                return;
            }
        };
        let node = match message {
            Message::Tpdo { node, .. }
            | Message::SdoResponse { node, .. }
            | Message::Heartbeat(Heartbeat { node, .. })
            | Message::Emcy(Emcy { node, .. }) => node,
            _ => {
                // SYNC, NMT, RPDOs and SDO requests: a master's frames, another's.
                self.unused.foreign += 1;
                return;
            }
        };
        let Some(i) = self.index_of[usize::from(node.get())] else {
            self.unused.unknown_node += 1;
            return;
        };
        let i = usize::from(i);
        // Running, a TPDO is this cycle's only while its window is open, and only once.
        let operational = self.phase == Phase::Operational;
        let window_open = self.window_open;
        let idle = self.last_sync_idle;
        // Whether to take TPDO `slot` (0: TPDO1, 1: TPDO2) of drive `d`, `taken` when this
        // cycle has one already.
        let fresh = |d: &mut Drive, slot: usize, taken: bool| {
            if !operational {
                true
            } else if !window_open {
                // An answer to a SYNC between cycles, or one after its cycle ended.
                if idle && d.idle_owed[slot] {
                    d.idle_owed[slot] = false;
                } else {
                    d.late_tpdos += 1;
                }
                false
            } else if d.idle_skip[slot] {
                // The first after a SYNC between cycles it had not answered yet.
                d.idle_skip[slot] = false;
                d.late_tpdos += 1;
                false
            } else {
                if taken {
                    d.stale_tpdos += 1;
                }
                true
            }
        };
        match message {
            Message::Tpdo {
                number: 1, data, ..
            } => match Tpdo1::from_layout(
                data.as_slice(),
                &self.drives[i].layouts[UsedPdo::Tpdo1.slot()],
            ) {
                Ok(t) => {
                    let d = &mut self.drives[i];
                    if fresh(d, 0, d.tpdo1.is_some()) {
                        d.tpdo1 = Some((t, received_ns));
                        if !operational {
                            d.statusword = Some(t.statusword);
                        }
                    }
                }
                Err(_) => self.unused_of(i, |u| &mut u.tpdo_length),
            },
            Message::Tpdo {
                number: 2, data, ..
            } => match Tpdo2::from_layout(
                data.as_slice(),
                &self.drives[i].layouts[UsedPdo::Tpdo2.slot()],
            ) {
                Ok(t) => {
                    let d = &mut self.drives[i];
                    if fresh(d, 1, d.tpdo2.is_some()) {
                        d.tpdo2 = Some((t, received_ns));
                    }
                }
                Err(_) => self.unused_of(i, |u| &mut u.tpdo_length),
            },
            Message::Tpdo { .. } => self.unused_of(i, |u| &mut u.tpdo_unused),
            // The guard takes the response; it is counted when nobody asked for it, and as
            // a second device's when it is the one just taken again.
            Message::SdoResponse { response, .. }
                if !self.on_sdo_response(i, response, received_ns) =>
            {
                let d = &mut self.drives[i];
                if d.last_answer.is_some_and(|(last, at)| {
                    last == response
                        && received_ns.saturating_sub(at) <= ns(self.params.sdo_timeout)
                }) {
                    d.twin.sdo_answered_twice += 1;
                }
                self.unused_of(i, |u| &mut u.sdo_unsolicited);
            }
            Message::Heartbeat(h) => self.on_heartbeat(i, h),
            Message::Emcy(e) => self.on_emcy(i, e),
            _ => {}
        }
    }

    /// Counts a frame of drive `i` the master did not use, as `kind`.
    fn unused_of(&mut self, i: usize, kind: impl FnOnce(&mut UnusedFrames) -> &mut u64) {
        *kind(&mut self.unused) += 1;
        self.drives[i].unused_frames += 1;
    }

    /// The frames received and not used so far, by kind.
    pub fn unused_frames(&self) -> UnusedFrames {
        self.unused
    }

    /// The frames of drive `i` (by the cell's order) received and not used so far.
    pub fn unused_frames_of(&self, i: usize) -> u64 {
        self.drives.get(i).map_or(0, |d| d.unused_frames)
    }

    /// Drive `i`'s warning EMCYs so far, the last one's code and whether it still stands.
    pub fn emcy_warnings_of(&self, i: usize) -> (u64, Option<u16>, bool) {
        self.drives.get(i).map_or((0, None, false), |d| {
            (d.emcy_warnings, d.last_warning, d.warning_active)
        })
    }

    /// What drive `i`'s statusword said so far in the cycles it was commanded torque.
    pub fn status_bits_of(&self, i: usize) -> StatusBits {
        self.drives
            .get(i)
            .map_or_else(StatusBits::default, |d| d.bits)
    }

    /// Drive `i`'s device name (0x1008) as start read it, where it has one.
    pub fn device_name_of(&self, i: usize) -> Option<&str> {
        self.drives.get(i).and_then(|d| d.device_name.as_deref())
    }

    /// Drive `i`'s SYNC-to-TPDO times in the start's probe (ns): the median and the worst
    /// of the probe SYNCs it answered (none before the probe).
    pub fn sync_answer_of(&self, i: usize) -> Option<(u64, u64)> {
        self.drives.get(i).and_then(Drive::sync_answer)
    }

    /// Whether drive `i` answered the last cycle (both TPDOs), whatever else the cycle said.
    pub fn answered_last_cycle(&self, i: usize) -> bool {
        self.drives
            .get(i)
            .is_some_and(|d| self.fresh.contains(d.node()))
    }

    /// Drive `i`'s TPDOs so far that came after their cycle's measurement had ended (never
    /// taken), and those that came twice in a cycle (the first answered an earlier SYNC).
    pub fn late_and_stale_tpdos_of(&self, i: usize) -> (u64, u64) {
        self.drives
            .get(i)
            .map_or((0, 0), |d| (d.late_tpdos, d.stale_tpdos))
    }

    fn on_bus_error(&mut self, e: ErrorFrame) {
        match self.phase {
            Phase::Operational => {
                self.event.get_or_insert(CycleFault::Bus(e));
            }
            Phase::Failed => {}
            _ => {
                self.failure.get_or_insert(StartError::Bus(e));
            }
        }
    }

    /// A guarded drive's answer: the toggle must alternate (counted when it does not, the
    /// next expected from what came); a state other than operational while running stops
    /// the arm as a heartbeat's would.
    fn on_guard_answer(&mut self, i: usize, byte: u8) {
        let d = &mut self.drives[i];
        let toggle = byte & 0x80 != 0;
        d.guard_answers += 1;
        if toggle != d.guard_toggle {
            d.guard_toggle_errors += 1;
        }
        d.guard_toggle = !toggle;
        let state = match byte & 0x7F {
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => {
                self.unused_of(i, |u| &mut u.malformed);
                return;
            }
        };
        let node = d.node();
        self.on_heartbeat(i, Heartbeat { node, state });
    }

    /// Drive `i`'s node guarding, where it is guarded: its answers and those whose toggle
    /// bit did not alternate.
    pub fn guarding_of(&self, i: usize) -> Option<(u64, u64)> {
        self.drives
            .get(i)
            .filter(|d| d.guarded)
            .map(|d| (d.guard_answers, d.guard_toggle_errors))
    }

    fn on_heartbeat(&mut self, i: usize, h: Heartbeat) {
        let d = &mut self.drives[i];
        match (self.phase, h.state) {
            (Phase::Booting { .. }, NmtState::BootUp) => d.booted = true,
            // A boot-up from before the reset can arrive after it, so the reset's own
            // boot-up comes during set-up: the drive forgot what it was told, start over.
            (Phase::Configuring, NmtState::BootUp) if d.reboots < MAX_REBOOTS => {
                d.reboots += 1;
                d.next_step = 0;
                d.outstanding = None;
                d.mode_reads = 0;
                d.scaling = None;
            }
            (Phase::Configuring | Phase::Enabling { .. }, NmtState::BootUp) => {
                d.failure
                    .get_or_insert(StartError::UnexpectedBootUp { node: h.node });
            }
            (Phase::Operational, state) if state != NmtState::Operational => {
                self.event.get_or_insert(CycleFault::NodeState {
                    node: h.node,
                    state,
                });
            }
            _ => {}
        }
    }

    fn on_emcy(&mut self, i: usize, e: Emcy) {
        let d = &mut self.drives[i];
        // Code 0000: "error reset or no error", a drive's all-clear.
        if e.code == 0 {
            d.warning_active = false;
            return;
        }
        // A warning is the drive's diagnostics: counted and reported; whether the drive
        // faulted, its statusword says (checked every cycle).
        if crate::codec::emcy_is_warning(e.code) {
            d.emcy_warnings += 1;
            d.last_warning = Some(e.code);
            d.warning_active = true;
            return;
        }
        d.last_emcy = Some(e.code);
        match self.phase {
            Phase::Operational => {
                self.event.get_or_insert(CycleFault::Emergency {
                    node: e.node,
                    code: e.code,
                    register: e.register,
                });
            }
            Phase::Idle | Phase::Failed => {}
            // Before the walk an EMCY is a fault the drive kept from before (the walk resets
            // it, or fails naming it), or a warning; while it resets that fault, the fault
            // said again.
            Phase::Booting { .. } | Phase::Configuring => {}
            Phase::Enabling { .. } if d.fault_resets > 0 => {}
            _ => {
                d.failure.get_or_insert(StartError::Emergency {
                    node: e.node,
                    code: e.code,
                    register: e.register,
                });
            }
        }
    }

    /// Takes an SDO response of drive `i`; false when nobody asked for it.
    fn on_sdo_response(&mut self, i: usize, response: SdoResponse, received_ns: u64) -> bool {
        let d = &mut self.drives[i];
        let Some(out) = d.outstanding else {
            return false;
        };
        let at = out.step.at();
        // A segment belongs to the segmented upload under way, if one is.
        let Some(answered) = response
            .address()
            .or_else(|| d.segment.as_ref().map(|_| at))
        else {
            return false;
        };
        // An answer about another object is a stale one (to a request from before the
        // drive's set-up restarted); the real answer, or the timeout, is still to come.
        if answered != at {
            return false;
        }
        d.outstanding = None;
        d.last_answer = Some((response, received_ns));
        let node = d.node();
        let result = match (out.step, response) {
            (
                Step::Write {
                    on_abort: OnAbort::Absent | OnAbort::Declinable,
                    ..
                },
                SdoResponse::Abort { code, .. },
            ) if code == AbortCode::NO_OBJECT || code == AbortCode::NO_SUB_INDEX => {
                if !d.absent.contains(&at) {
                    d.absent.push(at);
                }
                Ok(true)
            }
            (
                Step::Write {
                    on_abort: OnAbort::Declinable,
                    ..
                },
                SdoResponse::Abort { code, .. },
            ) if !code.is_busy() => {
                d.declined.push((at, code));
                Ok(true)
            }
            (
                Step::Write {
                    on_abort: OnAbort::Guarding,
                    ..
                },
                SdoResponse::Abort { code, .. },
            ) if code == AbortCode::NO_OBJECT || code == AbortCode::NO_SUB_INDEX => {
                let at = d.next_step + 1;
                let steps = guarding_steps(&self.params);
                d.script.splice(at..at, steps);
                d.guarded = true;
                Ok(true)
            }
            (Step::Write { .. }, SdoResponse::Abort { code, .. })
                if at == GUARD_TIME
                    && (code == AbortCode::NO_OBJECT || code == AbortCode::NO_SUB_INDEX) =>
            {
                Err(StartError::NoMasterWatch { node })
            }
            (
                Step::Write {
                    on_abort: OnAbort::Static(pdo),
                    ..
                },
                SdoResponse::Abort { code, .. },
            ) if code == AbortCode::READ_ONLY => {
                read_back(d, pdo);
                Ok(false)
            }
            (
                Step::Read {
                    check:
                        check @ (Check::ErrorCode
                        | Check::QuickStopOption
                        | Check::FaultReactionOption
                        | Check::QuickStopDeceleration
                        | Check::Polarity
                        | Check::Factor(_)
                        | Check::MaxTorque
                        | Check::DeviceName),
                    ..
                },
                SdoResponse::Abort { code, .. },
            ) if code == AbortCode::NO_OBJECT || code == AbortCode::NO_SUB_INDEX => {
                match check {
                    Check::QuickStopOption => d.own_reactions[0] = Some(None),
                    Check::FaultReactionOption => d.own_reactions[1] = Some(None),
                    Check::QuickStopDeceleration => d.own_deceleration = Some(None),
                    Check::Polarity | Check::Factor(_) | Check::MaxTorque
                        if !d.unchecked.iter().any(|a| a.index == at.index) =>
                    {
                        d.unchecked.push(at);
                    }
                    _ => {}
                }
                Ok(true)
            }
            // Busy for now: the same request again after a back-off, a few times.
            (_, SdoResponse::Abort { code, .. })
                if code.is_busy() && d.busy_retries < SDO_BUSY_RETRIES =>
            {
                d.retry_at_ns = received_ns + (SDO_BUSY_BACKOFF_MS << d.busy_retries) * 1_000_000;
                d.busy_retries += 1;
                d.busy_total += 1;
                Ok(false)
            }
            (_, SdoResponse::Abort { code, .. }) if code.is_busy() => Err(StartError::SdoBusy {
                node,
                at,
                write: out.step.is_write(),
                code,
                tries: d.busy_retries + 1,
            }),
            (_, SdoResponse::Abort { code, .. }) => Err(StartError::SdoAbort {
                node,
                at,
                write: out.step.is_write(),
                code,
            }),
            (Step::Write { .. }, SdoResponse::Download { .. }) => Ok(true),
            // The device name: expedited when it fits 4 bytes, else segment by segment
            // (each requested by the next poll, `advance_scripts`).
            (
                Step::Read {
                    check: Check::DeviceName,
                    ..
                },
                SdoResponse::Upload { data, .. },
            ) => {
                d.device_name = Some(visible_string(data.as_slice()));
                Ok(true)
            }
            (
                Step::Read {
                    check: Check::DeviceName,
                    ..
                },
                SdoResponse::UploadInitiated { size, .. },
            ) => {
                if size.is_some_and(|n| n > MAX_DEVICE_NAME) {
                    Err(StartError::SdoProtocol {
                        node,
                        at,
                        what: "announced a device name longer than 255 bytes",
                    })
                } else {
                    d.segment = Some(Segmented {
                        toggle: false,
                        bytes: Vec::with_capacity(size.unwrap_or(32) as usize),
                        request_due: true,
                    });
                    Ok(false)
                }
            }
            (
                Step::Read {
                    check: Check::DeviceName,
                    ..
                },
                SdoResponse::UploadSegment {
                    toggle,
                    data,
                    len,
                    last,
                },
            ) => match d.segment.as_mut() {
                Some(seg) if seg.toggle != toggle => Err(StartError::SdoProtocol {
                    node,
                    at,
                    what: "answered a segment with the toggle bit not alternated",
                }),
                Some(seg) if seg.bytes.len() + usize::from(len) > MAX_DEVICE_NAME as usize => {
                    Err(StartError::SdoProtocol {
                        node,
                        at,
                        what: "sent a device name longer than 255 bytes",
                    })
                }
                Some(seg) => {
                    seg.bytes
                        .extend_from_slice(&data[..usize::from(len.min(7))]);
                    if last {
                        d.device_name = Some(visible_string(&seg.bytes));
                        d.segment = None;
                        Ok(true)
                    } else {
                        seg.toggle = !seg.toggle;
                        seg.request_due = true;
                        Ok(false)
                    }
                }
                None => Err(StartError::UnexpectedSdoResponse { node, at, response }),
            },
            (Step::Read { check, .. }, SdoResponse::Upload { data, .. }) => {
                check_value(d, check, data.value())
            }
            _ => Err(StartError::UnexpectedSdoResponse { node, at, response }),
        };
        // The factor group is judged whole once its last object is read (or found absent).
        let result = result.and_then(|done| {
            let is_factor = |s: &Step| {
                matches!(
                    s,
                    Step::Read {
                        check: Check::Factor(_),
                        ..
                    }
                )
            };
            if done && is_factor(&out.step) && !d.script[d.next_step + 1..].iter().any(is_factor) {
                let increments_per_rev = d.params.geometry.increments_per_rev;
                d.factor
                    .judge(increments_per_rev)
                    .map_err(|mismatch| StartError::DriveUnits { node, mismatch })?;
            }
            Ok(done)
        });
        match result {
            Ok(true) => {
                d.next_step += 1;
                d.busy_retries = 0;
            }
            // Read again at the next poll.
            Ok(false) => {}
            Err(failure) => {
                d.failure.get_or_insert(failure);
            }
        }
        true
    }

    /// Emits SYNC (and the master's heartbeat when due) and opens a cycle: the TPDOs that
    /// come from now to [`Master::end_cycle`] are this cycle's (one of each per drive; a
    /// second means the first answered an earlier SYNC). Give the master every frame that
    /// came before the SYNC first ([`Master::on_frame`]): those are an earlier SYNC's, late.
    pub fn begin_cycle(
        &mut self,
        now_ns: u64,
        tx: &mut impl FrameSink,
    ) -> Result<(), CommandError> {
        if self.phase != Phase::Operational {
            return Err(CommandError::NotStarted);
        }
        for d in &mut self.drives {
            d.tpdo1 = None;
            d.tpdo2 = None;
            d.idle_skip = std::mem::take(&mut d.idle_owed);
        }
        self.window_open = true;
        self.state.sync_ns = now_ns;
        self.last_sync_ns = now_ns;
        self.last_sync_idle = false;
        if self.torque_sent && self.first_torque_ns.is_none() {
            self.first_torque_ns = Some(now_ns);
        }
        tx.send(Sync { counter: None }.encode());
        self.heartbeat_if_due(now_ns, tx);
        Ok(())
    }

    /// Between cycles: the master's heartbeat when due; and while the drives wait switched
    /// on for the first torque (the plant waiting for its controller, up to its start
    /// timeout), a SYNC once none went out for a period, so drives that watch the
    /// master's SYNC (CiA 301's 0x1006 monitoring) with a timeout of two periods or more
    /// keep their control (the gap to the next cycle's SYNC may reach two periods). Once
    /// torque flows only cycles send SYNC, and in lockstep never another: simulated drives
    /// there move by SYNC. Answers to a SYNC between cycles are nobody's measurement: one
    /// still owed when the next cycle's SYNC goes out is taken for the first TPDO of its
    /// kind in that cycle, which is counted late (answers later than a period, two SYNCs
    /// owed at once, are beyond this bookkeeping).
    pub fn keep_alive(&mut self, now_ns: u64, tx: &mut impl FrameSink) {
        let period = ns(self.params.cycle_period);
        if self.phase == Phase::Operational
            && self.params.realtime
            && !self.torque_sent
            && !self.window_open
            && now_ns >= self.last_sync_ns.saturating_add(period)
        {
            for d in &mut self.drives {
                d.idle_owed = [true; 2];
            }
            self.last_sync_ns = now_ns;
            self.last_sync_idle = true;
            tx.send(Sync { counter: None }.encode());
        }
        self.heartbeat_if_due(now_ns, tx);
    }

    /// Whether every drive's TPDOs of this cycle have arrived.
    pub fn cycle_complete(&self) -> bool {
        self.drives
            .iter()
            .all(|d| d.tpdo1.is_some() && d.tpdo2.is_some())
    }

    /// Closes the cycle: the joint state from this cycle's TPDOs, or what went wrong (see
    /// [`CycleFault`]). Joints whose TPDOs are missing keep their previous values in
    /// [`Master::state`].
    pub fn end_cycle(&mut self) -> Result<&JointState, CycleFault> {
        self.window_open = false;
        let mut missing = NodeSet::default();
        let mut fresh = NodeSet::default();
        let mut last_ns = self.state.sync_ns;
        for (i, d) in self.drives.iter_mut().enumerate() {
            if let Some((t1, _)) = d.tpdo1 {
                d.statusword = Some(t1.statusword);
                self.state.statusword[i] = t1.statusword;
                if self.intent == Intent::Torque
                    && DriveState::from_statusword(t1.statusword)
                        == Some(DriveState::OperationEnabled)
                {
                    d.enabled = true;
                    d.bits.count(t1.statusword);
                }
            }
            let (Some((t1, at1)), Some((t2, at2)), Some(scaling)) = (d.tpdo1, d.tpdo2, &d.scaling)
            else {
                missing.insert(d.params.node);
                continue;
            };
            self.state.position[i] = scaling.increments_to_angle(t1.position);
            self.state.torque[i] = scaling.per_mille_to_torque(t1.torque);
            self.state.velocity[i] = scaling.increments_per_s_to_velocity(t2.velocity);
            last_ns = last_ns.max(at1).max(at2);
            fresh.insert(d.params.node);
        }
        self.fresh = fresh;
        self.state.tpdo_latency_ns = missing
            .is_empty()
            .then(|| last_ns.saturating_sub(self.state.sync_ns));
        if let Some(event) = self.event.take() {
            return Err(event);
        }
        if self.unsent_cycles >= self.params.max_unsent_cycles.max(1) {
            return Err(CycleFault::Unsent {
                cycles: self.unsent_cycles,
            });
        }
        for d in &self.drives {
            let (Some(statusword), Some(state)) = (d.statusword, d.state()) else {
                continue;
            };
            if state.is_fault() {
                return Err(CycleFault::DriveFault {
                    node: d.node(),
                    statusword,
                    emcy_code: d.last_emcy,
                });
            }
            // Whether it is enabled and follows, only a statusword of this cycle tells: a
            // drive whose TPDO1 did not come is missing (below), its state unknown.
            if d.tpdo1.is_none() {
                continue;
            }
            // Switched on is a drive not yet enabled by the first torque, for at most
            // `operation_enable_timeout` after it was sent.
            let enabling = state == DriveState::SwitchedOn
                && !d.enabled
                && self.first_torque_ns.is_none_or(|t| {
                    self.state.sync_ns.saturating_sub(t) <= ns(self.params.operation_enable_timeout)
                });
            if self.intent == Intent::Torque && state != DriveState::OperationEnabled && !enabling {
                return Err(CycleFault::NotEnabled {
                    node: d.node(),
                    statusword,
                    first: !d.enabled,
                });
            }
            if self.intent == Intent::Torque
                && d.bits.follows_reported
                && statusword & statusword::FOLLOWS_COMMAND == 0
            {
                return Err(CycleFault::NotFollowing {
                    node: d.node(),
                    statusword,
                });
            }
        }
        if !missing.is_empty() {
            return Err(CycleFault::Missing(missing));
        }
        Ok(&self.state)
    }

    /// The joint state as of the last [`Master::end_cycle`].
    pub fn state(&self) -> &JointState {
        &self.state
    }

    /// Sends every drive's RPDO1: the torques (joint N m, in joint order) while running,
    /// the quick stop or disable command once one was given.
    pub fn command(
        &mut self,
        torques: &[f64],
        tx: &mut impl FrameSink,
    ) -> Result<(), CommandError> {
        if self.phase != Phase::Operational {
            return Err(CommandError::NotStarted);
        }
        // A round of commands that did not all go out counts towards CycleFault::Unsent,
        // whatever it commanded; one that did (a quick stop's too) ends the count.
        let all_sent = match self.intent {
            Intent::QuickStop => self.send_to_all(controlword::QUICK_STOP, tx),
            Intent::Disable => self.send_disable(tx),
            Intent::Torque => {
                if torques.len() != self.drives.len() {
                    return Err(CommandError::WrongLength {
                        expected: self.drives.len(),
                        got: torques.len(),
                    });
                }
                if let Some(joint) = torques.iter().position(|t| !t.is_finite()) {
                    return Err(CommandError::NotFinite { joint });
                }
                // The first torque enables operation, taking effect at the next SYNC.
                self.torque_sent = true;
                let mut all_sent = true;
                for (d, &torque) in self.drives.iter().zip(torques) {
                    let scaling = d.scaling.as_ref().ok_or(CommandError::NotStarted)?;
                    let rpdo = Rpdo1 {
                        controlword: controlword::ENABLE_OPERATION,
                        target_torque: scaling.torque_to_per_mille(torque),
                    };
                    all_sent &= tx.send(d.rpdo_frame(rpdo));
                }
                // A drive without its RPDO goes on with the last torque it was sent.
                all_sent
            }
        };
        self.unsent_cycles = if all_sent {
            0
        } else {
            self.unsent_cycles.saturating_add(1)
        };
        Ok(())
    }

    /// Quick stop to every drive, now and in every later [`Master::command`].
    pub fn quick_stop(&mut self, tx: &mut impl FrameSink) {
        self.intent = Intent::QuickStop;
        let _ = self.send_to_all(controlword::QUICK_STOP, tx);
    }

    /// Disables every drive, now and in every later [`Master::command`]: a drive in
    /// operation enabled is first taken to switched on (disable operation, controlword
    /// 0x07: the drive stops producing torque by its own disable-operation reaction, its
    /// brake engaging where it has one), then its voltage disabled (0x00); never straight
    /// from operation enabled to disable voltage, which lets a drive coast.
    pub fn disable(&mut self, tx: &mut impl FrameSink) {
        self.intent = Intent::Disable;
        // A drive sent the first torque but not yet seen enabled may be enabled by now (its
        // statusword lags a SYNC): the first round disables its operation, never its voltage.
        let unconfirmed = self.torque_sent;
        for d in &mut self.drives {
            d.disable_operation_first = unconfirmed && !d.enabled;
        }
        let _ = self.send_disable(tx);
        for d in &mut self.drives {
            d.disable_operation_first = false;
        }
    }

    /// Whether every drive's frame went out.
    fn send_disable(&self, tx: &mut impl FrameSink) -> bool {
        let mut all_sent = true;
        for d in &self.drives {
            let controlword =
                if d.state() == Some(DriveState::OperationEnabled) || d.disable_operation_first {
                    controlword::SWITCH_ON
                } else {
                    controlword::DISABLE_VOLTAGE
                };
            let rpdo = Rpdo1 {
                controlword,
                target_torque: 0,
            };
            all_sent &= tx.send(d.rpdo_frame(rpdo));
        }
        all_sent
    }

    /// Every drive answered the last cycle, none is producing torque (no longer operation
    /// enabled nor in a fault reaction) and every joint is slower than the rest velocity.
    pub fn at_rest(&self) -> bool {
        self.drives.iter().enumerate().all(|(i, d)| {
            self.fresh.contains(d.node())
                && !matches!(
                    d.state(),
                    Some(DriveState::OperationEnabled | DriveState::FaultReactionActive) | None
                )
                && self.state.velocity[i].abs() <= self.params.rest_velocity_rad_s
        })
    }

    /// Every drive shows switch on disabled (after [`Master::disable`]).
    pub fn is_disabled(&self) -> bool {
        self.drives
            .iter()
            .all(|d| d.state() == Some(DriveState::SwitchOnDisabled))
    }
}

/// Applies a read value's check; `Ok(false)` asks for the read to be repeated.
/// A static mapping: the writes of `pdo`'s mapping (from the current step: its count
/// cleared, its entries, its count set) become a read of its count, which adds the reads of
/// its entries (`Check::StaticCount`).
fn read_back(d: &mut Drive, pdo: UsedPdo) {
    let writes = pdo.entries().len() + 2;
    let end = (d.next_step + writes).min(d.script.len());
    d.script.splice(
        d.next_step..end,
        [Step::Read {
            at: Address {
                index: pdo.mapping_index(),
                sub: 0,
            },
            check: Check::StaticCount(pdo),
        }],
    );
    if !d.static_pdos.contains(&pdo) {
        d.static_pdos.push(pdo);
    }
}

/// A static mapping read back whole: it carries the objects the cell needs, in any order
/// (a TPDO may carry more beside them; an RPDO, whose every object the master writes,
/// nothing else), and the master reads and writes its frames by it; or the start fails
/// naming it.
fn static_mapping_checked(d: &mut Drive, pdo: UsedPdo) -> Result<bool, StartError> {
    let only = pdo == UsedPdo::Rpdo1;
    if let Some(layout) = PdoLayout::find(pdo.entries(), &d.static_read)
        && (!only || d.static_read.len() == pdo.entries().len())
    {
        d.layouts[pdo.slot()] = layout;
        return Ok(true);
    }
    Err(StartError::StaticMapping {
        node: d.node(),
        pdo: pdo.name(),
        index: pdo.mapping_index(),
        maps: MappingList(d.static_read.clone()),
        needs: MappingList(pdo.entries().to_vec()),
    })
}

fn check_value(d: &mut Drive, check: Check, value: u32) -> Result<bool, StartError> {
    let node = d.node();
    match check {
        Check::ErrorCode => d.error_code = (value as u16 != 0).then_some(value as u16),
        Check::QuickStopOption => d.own_reactions[0] = Some(Some(value as u16 as i16)),
        Check::FaultReactionOption => d.own_reactions[1] = Some(Some(value as u16 as i16)),
        Check::QuickStopDeceleration => d.own_deceleration = Some(Some(value)),
        // Taken as bytes where the response is matched (`on_sdo_response`).
        Check::DeviceName => {}
        Check::Polarity => {
            if value as u8 != 0 {
                return Err(StartError::Polarity {
                    node,
                    value: value as u8,
                });
            }
        }
        Check::Factor(o) => o.store(&mut d.factor, value),
        Check::MaxTorque => {
            let max = value as u16;
            if let (Some(limit), Some(scaling)) = (d.params.torque_limit_nm, &d.scaling) {
                let per_mille = scaling
                    .check_torque_limit(limit)
                    .map_err(|error| StartError::Units { node, error })?;
                if i32::from(per_mille) > i32::from(max) {
                    return Err(StartError::MaxTorque {
                        node,
                        max_per_mille: max,
                        limit_nm: limit,
                        limit_per_mille: per_mille,
                    });
                }
            }
        }
        Check::StaticCount(pdo) => {
            let count = (value as u8).min(8);
            d.static_read.clear();
            if count == 0 {
                return static_mapping_checked(d, pdo);
            }
            let at = d.next_step + 1;
            d.script.splice(
                at..at,
                (1..=count).map(|n| Step::Read {
                    at: Address {
                        index: pdo.mapping_index(),
                        sub: n,
                    },
                    check: Check::StaticEntry { pdo, n, count },
                }),
            );
        }
        Check::StaticEntry { pdo, n, count } => {
            d.static_read.push(value);
            if n == count {
                return static_mapping_checked(d, pdo);
            }
        }
        Check::DeviceType => {
            if value & 0xFFFF != PROFILE_402 {
                return Err(StartError::NotCia402 {
                    node,
                    device_type: value,
                });
            }
        }
        Check::RatedTorque => {
            if let Some(expected) = d.params.expected_rated_torque_mnm
                && expected != value
            {
                return Err(StartError::RatedTorqueMismatch {
                    node,
                    expected,
                    actual: value,
                });
            }
            let units = |error| StartError::Units { node, error };
            let scaling = JointScaling::new(d.params.geometry, value).map_err(units)?;
            if let Some(limit) = d.params.torque_limit_nm {
                scaling.check_torque_limit(limit).map_err(units)?;
            }
            d.scaling = Some(scaling);
        }
        Check::Identity { sub, expected } => {
            if value != expected {
                let what = match sub {
                    1 => "vendor-ID",
                    2 => "product code",
                    _ => "serial number",
                };
                return Err(StartError::Identity {
                    node,
                    what,
                    sub,
                    expected,
                    actual: value,
                });
            }
        }
        Check::ModeDisplay => {
            let displayed = value as u8 as i8;
            if displayed != MODE_CST {
                d.mode_reads += 1;
                if d.mode_reads >= MODE_DISPLAY_READS {
                    return Err(StartError::ModeNotConfirmed { node, displayed });
                }
                return Ok(false);
            }
        }
    }
    Ok(true)
}

fn validate(params: &MasterParams) -> Result<(), ParamsError> {
    if params.drives.is_empty() {
        return Err(ParamsError::NoDrives);
    }
    if params.drives.len() > 64 {
        return Err(ParamsError::TooManyDrives(params.drives.len()));
    }
    let mut seen = NodeSet::default();
    for d in &params.drives {
        if seen.contains(d.node) {
            return Err(ParamsError::DuplicateNode(d.node));
        }
        seen.insert(d.node);
        d.geometry
            .validate()
            .map_err(|error| ParamsError::Geometry {
                node: d.node,
                error,
            })?;
        if let Some(a) = d.quick_stop_deceleration_rad_s2
            && d.geometry.acceleration_to_increments_per_s2(a).is_none()
        {
            return Err(ParamsError::QuickStopDeceleration {
                node: d.node,
                rad_s2: a,
            });
        }
    }
    if seen.contains(params.master_node) {
        return Err(ParamsError::MasterNodeIsADrive(params.master_node));
    }
    let us = params.cycle_period.as_micros();
    if us == 0 || us > u128::from(u32::MAX) {
        return Err(ParamsError::CyclePeriod(params.cycle_period));
    }
    for (what, value) in [
        ("master heartbeat period", params.heartbeat_period),
        (
            "drive heartbeat consumer timeout",
            params.drive_consumer_timeout,
        ),
        ("drive heartbeat period", params.drive_heartbeat_period),
    ] {
        if !(1..=u64::from(u16::MAX)).contains(&ms(value)) {
            return Err(ParamsError::Milliseconds { what, value });
        }
    }
    if ms(params.drive_consumer_timeout) <= ms(params.heartbeat_period) {
        return Err(ParamsError::ConsumerTimeout {
            consumer: params.drive_consumer_timeout,
            heartbeat: params.heartbeat_period,
        });
    }
    if params.sync_window.is_zero() || params.sync_window > params.cycle_period {
        return Err(ParamsError::SyncWindow {
            sync: params.sync_window,
            period: params.cycle_period,
        });
    }
    Ok(())
}
