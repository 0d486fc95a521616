//! A simulated CiA 402 drive node, sans-IO like the master: frames in
//! ([`SimDrive::on_frame`]), timers ([`SimDrive::poll`]), frames out (a [`FrameSink`]).
//!
//! It implements what the master relies on, as drives do: NMT states and boot-up; an SDO
//! server for exactly the objects of [`crate::objects`] (0x1000, 0x1001, 0x1006, 0x1007 (the
//! host honours its window, [`SimDrive::sync_window_ns`]), 0x1016,
//! 0x1017, the four RPDO and TPDO communication and mapping records, 0x6007, 0x6040,
//! 0x6041, 0x605A, 0x605E, 0x6060, 0x6061, 0x6064, 0x606C, 0x6071, 0x6076, 0x6077, 0x6085 (the
//! host brakes by it, [`SimDrive::quick_stop_deceleration_rad_s2`]), aborting with
//! 0x06020000 for any other object, 0x06090011 for a missing sub-index, 0x06010002 for a
//! write to a read-only object, 0x06070010 for a wrong length, 0x06090030 for a value out
//! of range (only mode 10, CST, is supported) and 0x08000022 / 0x06040041 / 0x06040042 for
//! PDO mapping changes CiA 301 forbids; PDO mapping as the master writes it; the CiA 402
//! state machine driven by the controlword; heartbeat producer (0x1017) and consumer
//! (0x1016) with the 0x6007 reaction when the master's heartbeat stops; EMCY on faults.
//!
//! PDOs are synchronous (transmission type 1). At each SYNC the drive first samples its
//! inputs and sends its TPDOs, then applies what its RPDOs brought since the previous SYNC:
//! a target torque received after SYNC k takes effect at SYNC k+1. A host that moves the
//! arm one period per SYNC therefore, on every SYNC: integrates the arm over the period with
//! each drive's [`SimDrive::actuation`], hands the result to [`SimDrive::set_measured`],
//! then passes the SYNC to [`SimDrive::on_frame`]. Positions, velocities and torques are
//! quantised to increments and per mille on the way.
//!
//! Fault hooks ([`DriveFaults`]): go silent at a time (as if its cable were pulled: it
//! neither sends nor hears anything, so its own heartbeat consumer fires), an EMCY with a
//! given code at a time (and the fault state), a fraction of SYNCs whose TPDOs are dropped
//! (deterministic from a seed), and refusing mode 10.

use nerve_can::Frame;

use crate::codec::{
    AbortCode, Address, DecodeError, Emcy, Expedited, Heartbeat, Message, Nmt, NmtCommand,
    NmtState, NodeId, PdoData, SdoRequest, SdoResponse, cob,
};
use crate::factor::{SI_POSITION_INCREMENTS, SI_VELOCITY_INCREMENTS_PER_S, SI_VELOCITY_RPM};
use crate::objects::*;
use crate::sink::FrameSink;
use crate::state::{Command, DriveState, statusword};
use crate::units::{JointGeometry, JointScaling, UnitError};

/// Device type of a CiA 402 servo drive (profile 402, additional information 0x0002).
pub const SERVO_DRIVE_DEVICE_TYPE: u32 = 0x0002_0192;

/// EMCY codes the drive sends itself (CiA 301).
pub mod emcy_code {
    /// Heartbeat consumer timeout (life guard or heartbeat error).
    pub const HEARTBEAT: u16 = 0x8130;
    /// A PDO too short for its mapping.
    pub const PDO_LENGTH: u16 = 0x8210;
    /// Communication error: the master left (NMT state change, reset communication), or
    /// its SYNCs stopped (SYNC monitoring).
    pub const COMMUNICATION: u16 = 0x8100;
    /// Unexpected SYNC data length (a SYNC without the counter 0x1019 asks for).
    pub const SYNC_LENGTH: u16 = 0x8240;
}

/// How long a simulated warning stands before the drive's all-clear EMCY.
pub const WARNING_CLEARS_AFTER_NS: u64 = 500_000_000;

/// An EMCY the drive raises by itself, with its fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmcyFault {
    pub at_ns: u64,
    pub code: u16,
}

/// What goes wrong with this drive, and when.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DriveFaults {
    pub silent_at_ns: Option<u64>,
    pub emcy: Option<EmcyFault>,
    /// An EMCY the drive sends without faulting (a warning), then the all-clear (0x0000)
    /// [`WARNING_CLEARS_AFTER_NS`] later.
    pub warning: Option<EmcyFault>,
    /// Fraction (0 to 1) of SYNCs whose TPDOs this drive drops.
    pub tpdo_drop_fraction: f64,
    pub drop_seed: u64,
    /// Abort the write of mode 10 to 0x6060 with 0x06090030.
    pub reject_mode_cst: bool,
    /// RPDOs and TPDOs the drive has, each (1 to 4; `None`: 4). Those beyond do not exist
    /// (0x06020000), as CiA 301 leaves the number to the device.
    pub pdos: Option<u8>,
    /// TPDO1's mapping is fixed (read only, 0x06010002), with these entries.
    pub static_tpdo1: Option<StaticMapping>,
    /// The drive powers on in fault, with this EMCY code latched (a fault of the last run
    /// it kept).
    pub boot_fault: Option<u16>,
    /// A fault reset (controlword bit 7 rising) leaves it in fault.
    pub fault_reset_refused: bool,
    /// From this time on the drive, still in operation enabled, ignores the target torque
    /// (statusword bit 12 clear) and holds the joint by its brake.
    pub ignore_at_ns: Option<u64>,
    /// The drive answers its first this many SDO requests with abort 0x08000022 (the
    /// present device state: busy, as while a brake releases).
    pub busy_sdo_answers: u32,
    /// Enable operation (switched on to operation enabled) takes the drive this long the
    /// first time (its brake releasing), ns: until then it stays switched on.
    pub enable_delay_ns: u64,
    /// 0x607E as the drive was left (bit 7: position inverted, bit 6: velocity inverted;
    /// it reports them so).
    pub polarity: u8,
    /// 0x6072 as the drive was left (per mille; `None`: 32767, no clipping short of the
    /// register); it clips every target torque to it.
    pub max_torque_per_mille: Option<u16>,
    /// 0x608F:01 as the drive reports it (`None`: the geometry's increments per revolution,
    /// the encoder it measures with).
    pub encoder_increments: Option<u32>,
    /// 0x6091 as the drive was left (motor revolutions per shaft revolution; `None`: 1:1),
    /// with the feed constant (0x6092) one motor revolution's increments: it reports
    /// positions and velocities in units of `gear` increments.
    pub gear: Option<u32>,
    /// 0x60A9 as the drive was left (`None`: increments/s): [`SI_VELOCITY_RPM`] makes it
    /// report velocity actual in rev/min of the motor. It takes only these two.
    pub velocity_unit: Option<u32>,
    /// From this time on the joint's holding brake does not hold: whenever the power stage
    /// is off the joint is free ([`Actuation::Free`]).
    pub brake_slips_at_ns: Option<u64>,
    /// 0x1019 as the drive keeps it stored (back at every reset communication; 0: SYNC
    /// without a counter): a drive expecting a counter takes a SYNC without one for the
    /// wrong length (EMCY 0x8240 once) and does not act on it.
    pub sync_counter_overflow: u8,
    /// The drive has none of the optional objects start checks its units and torque by
    /// (0x607E, 0x608F, 0x6091, 0x6092, 0x60A8, 0x60A9, 0x6072), as a simple drive.
    pub without_unit_objects: bool,
    /// The drive has no heartbeat consumer (0x1016 does not exist): it watches the master
    /// by node guarding (0x100C guard time, 0x100D life time factor) instead, answering
    /// the master's remote frames on 0x700 + node with its state and a toggle bit.
    pub guarding_only: bool,
}

/// A fixed TPDO1 mapping, as simple drives have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StaticMapping {
    /// Statusword, position actual, torque actual: nerve's own layout.
    AsTheCellNeeds,
    /// Statusword and position actual only.
    WithoutTorque,
    /// What the cell needs in another order: position actual, torque actual, statusword.
    OtherOrder,
}

impl StaticMapping {
    fn entries(self) -> &'static [u32] {
        const WITHOUT_TORQUE: [u32; 2] = [TPDO1_MAPPING[0], TPDO1_MAPPING[1]];
        const OTHER_ORDER: [u32; 3] = [TPDO1_MAPPING[1], TPDO1_MAPPING[2], TPDO1_MAPPING[0]];
        match self {
            Self::AsTheCellNeeds => &TPDO1_MAPPING,
            Self::WithoutTorque => &WITHOUT_TORQUE,
            Self::OtherOrder => &OTHER_ORDER,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveConfig {
    pub node: NodeId,
    /// 0x1000; [`SERVO_DRIVE_DEVICE_TYPE`] unless testing a device that is not a drive.
    pub device_type: u32,
    /// 0x6076, mN m.
    pub rated_torque_mnm: u32,
    pub geometry: JointGeometry,
    pub faults: DriveFaults,
    /// 0x1018: vendor-ID, product code, revision number, serial number.
    pub identity: [u32; 4],
    /// SYNC monitoring: once the master has written 0x1006 and sent a SYNC in operational,
    /// a gap longer than this raises EMCY 0x8100 (once) and the 0x6007 reaction, as
    /// CANopenNode's does at 1.5 x 0x1006. `None`: not monitored.
    pub sync_timeout_ns: Option<u64>,
}

/// nerve's simulated drive's vendor-ID, product code and revision (its EDS's), and the
/// serial number of the drive on node n: `SIM_SERIAL_BASE + n` unless the cell sets one.
pub const SIM_IDENTITY: [u32; 3] = [0x0000_0000, 0x0000_0001, 0x0000_0001];
pub const SIM_SERIAL_BASE: u32 = 0x4E56_0000;
/// nerve's simulated drive's device name (0x1008), longer than an expedited transfer.
pub const SIM_DEVICE_NAME: &str = "nerve drive-sim";

impl DriveConfig {
    /// A fault-free servo drive.
    pub fn new(node: NodeId, geometry: JointGeometry, rated_torque_mnm: u32) -> Self {
        let [vendor, product, revision] = SIM_IDENTITY;
        Self {
            node,
            device_type: SERVO_DRIVE_DEVICE_TYPE,
            rated_torque_mnm,
            geometry,
            faults: DriveFaults::default(),
            identity: [
                vendor,
                product,
                revision,
                SIM_SERIAL_BASE + u32::from(node.get()),
            ],
            sync_timeout_ns: None,
        }
    }
}

/// The joint as the host's dynamics measured it at the SYNC instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JointMeasurement {
    pub position_rad: f64,
    pub velocity_rad_s: f64,
    /// The torque that acted on the joint over the last period.
    pub torque_nm: f64,
}

/// What the drive does to its joint until the next SYNC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// Operation enabled in CST: this joint torque (quantised to per mille).
    Torque(f64),
    /// Any other state: the drive brakes the joint to standstill and holds it (its quick
    /// stop ramp, then its holding brake).
    Brake,
    /// The power stage off (not operation enabled, quick stop active nor a fault reaction)
    /// and a holding brake that does not hold (`DriveFaults::brake_slips_at_ns`): the motor
    /// applies nothing and the joint moves under gravity and its own dynamics.
    Free,
}

/// NMT state of the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeState {
    /// Not powered on yet.
    Initialising,
    PreOperational,
    Operational,
    Stopped,
}

/// Everything a host reports about one drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStatus {
    pub node: NodeId,
    pub nmt: NodeState,
    pub state: DriveState,
    pub statusword: u16,
    pub mode_display: i8,
    /// When the heartbeat consumer last timed out (the master was lost).
    pub heartbeat_consumer_fired_at_ns: Option<u64>,
    /// The EMCY code of the current fault.
    pub emergency: Option<u16>,
    pub silent: bool,
    pub tpdos_dropped: u64,
    /// 0x605A and 0x605E as they stand (what the master wrote, or CiA 402's defaults).
    pub quick_stop_option: i16,
    pub fault_reaction_option: i16,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Access {
    ReadOnly,
    ReadWrite,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mappable {
    No,
    /// Into a TPDO (drive to master).
    Transmit,
    /// Into an RPDO (master to drive).
    Receive,
}

#[derive(Debug, Clone, Copy)]
struct ObjectInfo {
    size: u8,
    access: Access,
    mappable: Mappable,
}

const fn info(size: u8, access: Access, mappable: Mappable) -> ObjectInfo {
    ObjectInfo {
        size,
        access,
        mappable,
    }
}

/// Size, access and mapping of each object the drive has.
fn object_info(at: Address) -> Result<ObjectInfo, AbortCode> {
    use Access::*;
    use Mappable::*;
    let (index, sub) = (at.index, at.sub);
    let record = pdo_record(index).map(|(_, part, _)| part);
    Ok(match (index, sub) {
        (0x1000, 0) => info(4, ReadOnly, No),
        (0x1001, 0) => info(1, ReadOnly, No),
        (0x1006, 0) => info(4, ReadWrite, No),
        (0x1007, 0) => info(4, ReadWrite, No),
        (0x1019, 0) => info(1, ReadWrite, No),
        (0x100C, 0) => info(2, ReadWrite, No),
        (0x100D, 0) => info(1, ReadWrite, No),
        (0x1016, 0) => info(1, ReadOnly, No),
        (0x1016, 1) => info(4, ReadWrite, No),
        (0x1017, 0) => info(2, ReadWrite, No),
        (0x1018, 0) => info(1, ReadOnly, No),
        (0x1018, 1..=4) => info(4, ReadOnly, No),
        _ if record == Some(PdoPart::Communication) => match sub {
            0 => info(1, ReadOnly, No),
            1 => info(4, ReadWrite, No),
            2 => info(1, ReadWrite, No),
            _ => return Err(AbortCode::NO_SUB_INDEX),
        },
        _ if record == Some(PdoPart::Mapping) => match sub {
            0 => info(1, ReadWrite, No),
            1..=8 => info(4, ReadWrite, No),
            _ => return Err(AbortCode::NO_SUB_INDEX),
        },
        (0x6007, 0) => info(2, ReadWrite, No),
        (0x603F, 0) => info(2, ReadOnly, No),
        (0x605A, 0) => info(2, ReadWrite, No),
        (0x605E, 0) => info(2, ReadWrite, No),
        (0x6085, 0) => info(4, ReadWrite, No),
        (0x6040, 0) => info(2, ReadWrite, Receive),
        (0x6041, 0) => info(2, ReadOnly, Transmit),
        (0x6060, 0) => info(1, ReadWrite, No),
        (0x6061, 0) => info(1, ReadOnly, No),
        (0x6064, 0) => info(4, ReadOnly, Transmit),
        (0x606C, 0) => info(4, ReadOnly, Transmit),
        (0x6071, 0) => info(2, ReadWrite, Receive),
        (0x6076, 0) => info(4, ReadOnly, No),
        (0x6077, 0) => info(2, ReadOnly, Transmit),
        (0x6072, 0) => info(2, ReadWrite, No),
        (0x607E, 0) => info(1, ReadWrite, No),
        (0x608F, 0) => info(1, ReadOnly, No),
        (0x608F, 1..=2) => info(4, ReadOnly, No),
        (0x6091 | 0x6092, 0) => info(1, ReadOnly, No),
        (0x6091 | 0x6092, 1..=2) => info(4, ReadWrite, No),
        (0x60A8 | 0x60A9, 0) => info(4, ReadWrite, No),
        (0x60C2, 0) => info(1, ReadOnly, No),
        (0x60C2, 1..=2) => info(1, ReadWrite, No),
        (
            0x1000 | 0x1001 | 0x1006 | 0x1007 | 0x100C | 0x100D | 0x1016 | 0x1017 | 0x1018 | 0x1019,
            _,
        ) => {
            return Err(AbortCode::NO_SUB_INDEX);
        }
        (
            0x6007 | 0x603F | 0x605A | 0x605E | 0x6072 | 0x607E | 0x6085 | 0x6040 | 0x6041 | 0x6060
            | 0x6061 | 0x6064 | 0x606C | 0x6071 | 0x6076 | 0x6077 | 0x6091 | 0x6092 | 0x60A8
            | 0x60A9 | 0x60C2,
            _,
        ) => {
            return Err(AbortCode::NO_SUB_INDEX);
        }
        _ => return Err(AbortCode::NO_OBJECT),
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PdoComm {
    cob_id: u32,
    transmission: u8,
}

impl PdoComm {
    fn valid(&self) -> bool {
        self.cob_id & PDO_DISABLED == 0
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Pdo {
    comm: PdoComm,
    map: PdoMap,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PdoPart {
    Communication,
    Mapping,
}

/// The PDO parameter record an index names: its direction, part and PDO number (0-3).
fn pdo_record(index: u16) -> Option<(Mappable, PdoPart, usize)> {
    [
        (
            RPDO_COMMUNICATION,
            Mappable::Receive,
            PdoPart::Communication,
        ),
        (RPDO_MAPPING, Mappable::Receive, PdoPart::Mapping),
        (
            TPDO_COMMUNICATION,
            Mappable::Transmit,
            PdoPart::Communication,
        ),
        (TPDO_MAPPING, Mappable::Transmit, PdoPart::Mapping),
    ]
    .into_iter()
    .find_map(|(base, direction, part)| {
        let n = usize::from(index.checked_sub(base)?);
        (n < 4).then_some((direction, part, n))
    })
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct PdoMap {
    count: u8,
    entries: [u32; 8],
}

impl PdoMap {
    fn active(&self) -> &[u32] {
        &self.entries[..usize::from(self.count)]
    }
}

/// A CiA 402 option code (i16) written by SDO: the standard's codes 0 to `max` (this drive
/// has no manufacturer's own), else a value range abort.
fn option_code(value: u32, max: i16) -> Result<i16, AbortCode> {
    let code = value as u16 as i16;
    if (0..=max).contains(&code) {
        Ok(code)
    } else {
        Err(AbortCode::VALUE_RANGE)
    }
}

/// Checks a mapping entry against the object dictionary.
fn check_mapping(entry: u32, direction: Mappable) -> Result<u8, AbortCode> {
    let (at, bits) = mapped(entry);
    let info = object_info(at).map_err(|_| AbortCode::NOT_MAPPABLE)?;
    if info.mappable != direction || u32::from(bits) != u32::from(info.size) * 8 {
        return Err(AbortCode::NOT_MAPPABLE);
    }
    Ok(info.size)
}

/// The communication part of the object dictionary (0x1000-0x1FFF), reset by NMT reset
/// communication.
#[derive(Debug, Clone, Copy)]
struct Communication {
    /// 0x100C (ms) and 0x100D: node guarding, the life time their product.
    guard_time_ms: u16,
    life_time_factor: u8,
    cycle_period_us: u32,
    /// 0x1007: no synchronous TPDO later than this after its SYNC (0: no window).
    sync_window_us: u32,
    /// 0x1019: the SYNC's counter wraps here (0: SYNC without a counter).
    sync_counter_overflow: u8,
    producer_heartbeat_ms: u16,
    consumer_heartbeat: u32,
    /// RPDOs 1-4 (master to drive) and TPDOs 1-4.
    rpdo: [Pdo; 4],
    tpdo: [Pdo; 4],
}

impl Communication {
    fn defaults(node: NodeId, faults: &DriveFaults) -> Self {
        let id = u32::from(node.get());
        let pdo = |base: u16| Pdo {
            comm: PdoComm {
                cob_id: PDO_DISABLED | (u32::from(base) + id),
                transmission: EVERY_SYNC,
            },
            map: PdoMap::default(),
        };
        let mut c = Self {
            guard_time_ms: 0,
            life_time_factor: 0,
            cycle_period_us: 0,
            sync_window_us: 0,
            sync_counter_overflow: faults.sync_counter_overflow,
            producer_heartbeat_ms: 0,
            consumer_heartbeat: 0,
            rpdo: cob::RPDO.map(pdo),
            tpdo: cob::TPDO.map(pdo),
        };
        if let Some(fixed) = faults.static_tpdo1 {
            let map = &mut c.tpdo[0].map;
            map.count = fixed.entries().len() as u8;
            map.entries[..fixed.entries().len()].copy_from_slice(fixed.entries());
        }
        c
    }

    fn pdos(&self, direction: Mappable) -> &[Pdo; 4] {
        if direction == Mappable::Receive {
            &self.rpdo
        } else {
            &self.tpdo
        }
    }

    fn pdos_mut(&mut self, direction: Mappable) -> &mut [Pdo; 4] {
        if direction == Mappable::Receive {
            &mut self.rpdo
        } else {
            &mut self.tpdo
        }
    }

    fn consumer(&self) -> Option<(u8, u64)> {
        let node = (self.consumer_heartbeat >> 16) as u8;
        let ms = u64::from(self.consumer_heartbeat & 0xFFFF);
        (node != 0 && ms != 0).then_some((node, ms))
    }
}

/// The drive's application objects (0x6000-), reset by NMT reset node.
#[derive(Debug, Clone, Copy)]
struct Application {
    abort_connection: i16,
    quick_stop_option: i16,
    fault_reaction_option: i16,
    /// 0x6085 (increments/s^2; 0: none set, the host's own braking).
    quick_stop_deceleration: u32,
    controlword: u16,
    mode: i8,
    mode_display: i8,
    target_torque: i16,
    /// 0x6072 and 0x607E.
    max_torque: u16,
    polarity: u8,
    /// The factor group: 0x6091 and 0x6092 (each numerator, denominator), 0x60A8, 0x60A9.
    gear: [u32; 2],
    feed: [u32; 2],
    si_position: u32,
    si_velocity: u32,
    /// 0x60C2: value x 10^index s.
    interpolation_period: (u8, i8),
    position: i32,
    velocity: i32,
    torque_actual: i16,
}

impl Application {
    /// The defaults, with the objects the drive was left with (its faults' polarity and
    /// max torque), as it powers on.
    fn as_left(faults: &DriveFaults, geometry: &JointGeometry) -> Self {
        Self {
            polarity: faults.polarity,
            max_torque: faults.max_torque_per_mille.unwrap_or(i16::MAX as u16),
            gear: [faults.gear.unwrap_or(1), 1],
            feed: [geometry.increments_per_rev, 1],
            si_velocity: faults.velocity_unit.unwrap_or(SI_VELOCITY_INCREMENTS_PER_S),
            ..Self::default()
        }
    }

    /// Increments per position unit (the position factor, 0x608F x 0x6091 / 0x6092), as
    /// a fraction.
    fn position_factor(&self, increments_per_rev: u32) -> (f64, f64) {
        let numerator = f64::from(increments_per_rev) * f64::from(self.gear[0]);
        let denominator =
            f64::from(self.gear[1]) * f64::from(self.feed[0]) / f64::from(self.feed[1]);
        (numerator, denominator)
    }
}

impl Default for Application {
    fn default() -> Self {
        Self {
            // CiA 402's default: a lost master is a fault.
            abort_connection: 1,
            // CiA 402's defaults: a quick stop ramps down to switch on disabled; a fault
            // disables the drive, the motor free to rotate.
            quick_stop_option: 2,
            fault_reaction_option: 0,
            quick_stop_deceleration: 0,
            controlword: 0,
            mode: 0,
            mode_display: 0,
            target_torque: 0,
            max_torque: i16::MAX as u16,
            polarity: 0,
            gear: [1, 1],
            feed: [1, 1],
            si_position: SI_POSITION_INCREMENTS,
            si_velocity: SI_VELOCITY_INCREMENTS_PER_S,
            interpolation_period: (1, -3),
            position: 0,
            velocity: 0,
            torque_actual: 0,
        }
    }
}

/// A simulated drive node; see the module documentation.
pub struct SimDrive {
    config: DriveConfig,
    scaling: JointScaling,
    nmt: NodeState,
    comm: Communication,
    app: Application,
    state: DriveState,
    error_register: u8,
    emergency: Option<u16>,
    /// RPDO payloads received since the last SYNC, applied at the next.
    pending: [Option<PdoData>; 4],
    fault_reset_bit: bool,
    next_heartbeat_ns: Option<u64>,
    master_seen_ns: Option<u64>,
    consumer_fired_at_ns: Option<u64>,
    /// Node guarding: the toggle of the next answer, and when the master last guarded.
    guard_toggle: bool,
    guarded_at_ns: Option<u64>,
    silent: bool,
    /// Ignoring the target torque (`DriveFaults::ignore_at_ns` came).
    ignoring: bool,
    /// Its holding brake no longer holds (`DriveFaults::brake_slips_at_ns` came).
    brake_slipping: bool,
    /// A SYNC of the wrong length was reported (EMCY 0x8240).
    sync_length_reported: bool,
    /// The last SYNC it acted on in operational, and whether its SYNC monitoring fired.
    last_sync_ns: Option<u64>,
    sync_timed_out: bool,
    emcy_raised: bool,
    /// 0: the warning not sent yet, 1: sent, 2: cleared.
    warning_sent: u8,
    rng: u64,
    tpdos_dropped: u64,
    /// SDO requests answered busy so far.
    busy_answered: u32,
    /// When enable operation was first asked for, and whether the brake has let go since.
    enable_asked_ns: Option<u64>,
    enable_released: bool,
    /// The time of the frame (or poll) being handled.
    now_ns: u64,
    /// The segmented upload of 0x1008 under way: the bytes sent so far and the toggle the
    /// next segment request must carry.
    upload: Option<(usize, bool)>,
}

impl SimDrive {
    pub fn new(config: DriveConfig) -> Result<Self, UnitError> {
        let scaling = JointScaling::new(config.geometry, config.rated_torque_mnm)?;
        Ok(Self {
            scaling,
            nmt: NodeState::Initialising,
            comm: Communication::defaults(config.node, &config.faults),
            app: Application::as_left(&config.faults, &config.geometry),
            state: DriveState::NotReadyToSwitchOn,
            error_register: 0,
            emergency: None,
            pending: [None; 4],
            fault_reset_bit: false,
            next_heartbeat_ns: None,
            master_seen_ns: None,
            consumer_fired_at_ns: None,
            guard_toggle: false,
            guarded_at_ns: None,
            silent: false,
            ignoring: false,
            brake_slipping: false,
            sync_length_reported: false,
            last_sync_ns: None,
            sync_timed_out: false,
            emcy_raised: false,
            warning_sent: 0,
            rng: config.faults.drop_seed,
            tpdos_dropped: 0,
            busy_answered: 0,
            enable_asked_ns: None,
            enable_released: false,
            now_ns: 0,
            upload: None,
            config,
        })
    }

    /// The quick stop ramp the master wrote to 0x6085, rad/s^2 at the joint (None: none
    /// written; the host brakes by its own figure): a host braking the joint uses it.
    pub fn quick_stop_deceleration_rad_s2(&self) -> Option<f64> {
        (self.app.quick_stop_deceleration > 0).then(|| {
            self.scaling
                .geometry()
                .increments_per_s2_to_acceleration(self.app.quick_stop_deceleration)
        })
    }

    /// The SYNC timing the master set up: 0x1006 (us), 0x1019, and 0x60C2 in seconds.
    pub fn sync_timing(&self) -> (u32, u8, f64) {
        let (value, index) = self.app.interpolation_period;
        (
            self.comm.cycle_period_us,
            self.comm.sync_counter_overflow,
            f64::from(value) * 10f64.powi(i32::from(index)),
        )
    }

    /// The synchronous window the master wrote to 0x1007 (ns; None: no window): a host that
    /// holds this drive's frames back discards its TPDOs that would go out after it.
    pub fn sync_window_ns(&self) -> Option<u64> {
        (self.comm.sync_window_us > 0).then(|| u64::from(self.comm.sync_window_us) * 1000)
    }

    pub fn node(&self) -> NodeId {
        self.config.node
    }

    /// Replaces the drive's faults (their times are on the host's clock): a host that counts
    /// fault times from the start of the run sets them once it knows when that was.
    pub fn set_faults(&mut self, faults: DriveFaults) {
        self.config.faults = faults;
    }

    pub fn scaling(&self) -> &JointScaling {
        &self.scaling
    }

    /// Powers the node on: initialisation, boot-up message, pre-operational.
    pub fn power_on(&mut self, now_ns: u64, tx: &mut impl FrameSink) {
        // The encoder reads the arm through a reboot: what it measured stays (it used to
        // read 0 until the next SYNC moved the arm, and the first SYNC of a walk reported a
        // pose the arm was not in).
        let measured = Application {
            position: self.app.position,
            velocity: self.app.velocity,
            torque_actual: self.app.torque_actual,
            ..Application::as_left(&self.config.faults, &self.config.geometry)
        };
        self.app = measured;
        self.state = DriveState::SwitchOnDisabled;
        self.boot(now_ns, tx);
        if let Some(code) = self.config.faults.boot_fault {
            self.enter_fault(code, tx);
            self.state = DriveState::Fault;
        }
    }

    fn boot(&mut self, now_ns: u64, tx: &mut impl FrameSink) {
        self.comm = Communication::defaults(self.config.node, &self.config.faults);
        self.pending = [None; 4];
        self.master_seen_ns = None;
        self.last_sync_ns = None;
        self.sync_timed_out = false;
        self.guard_toggle = false;
        self.guarded_at_ns = None;
        self.next_heartbeat_ns = None;
        self.nmt = NodeState::PreOperational;
        self.send(
            tx,
            Heartbeat {
                node: self.config.node,
                state: NmtState::BootUp,
            }
            .encode(),
        );
        self.schedule_heartbeat(now_ns);
    }

    fn schedule_heartbeat(&mut self, now_ns: u64) {
        self.next_heartbeat_ns = (self.comm.producer_heartbeat_ms > 0)
            .then(|| now_ns + u64::from(self.comm.producer_heartbeat_ms) * 1_000_000);
    }

    fn send(&self, tx: &mut impl FrameSink, frame: Frame) {
        if !self.silent {
            tx.send(frame);
        }
    }

    pub fn status(&self) -> DriveStatus {
        DriveStatus {
            node: self.config.node,
            nmt: self.nmt,
            state: self.state,
            statusword: self.statusword(),
            mode_display: self.app.mode_display,
            heartbeat_consumer_fired_at_ns: self.consumer_fired_at_ns,
            emergency: self.emergency,
            silent: self.silent,
            tpdos_dropped: self.tpdos_dropped,
            quick_stop_option: self.app.quick_stop_option,
            fault_reaction_option: self.app.fault_reaction_option,
        }
    }

    pub fn statusword(&self) -> u16 {
        let mut sw = self.state.statusword_bits() | statusword::REMOTE;
        if self.following() {
            sw |= statusword::FOLLOWS_COMMAND;
        }
        sw
    }

    /// In operation enabled in CST, applying the target torque.
    fn following(&self) -> bool {
        self.state == DriveState::OperationEnabled
            && self.app.mode_display == MODE_CST
            && !self.ignoring
    }

    /// What the drive does to the joint until the next SYNC.
    pub fn actuation(&self) -> Actuation {
        if self.following() {
            // Clipped to the max torque (0x6072), as a drive does.
            let max = i16::try_from(self.app.max_torque).unwrap_or(i16::MAX);
            let per_mille = self.app.target_torque.clamp(-max, max);
            Actuation::Torque(self.scaling.per_mille_to_torque(per_mille))
        } else if self.brake_slipping
            && !matches!(
                self.state,
                DriveState::OperationEnabled
                    | DriveState::QuickStopActive
                    | DriveState::FaultReactionActive
            )
        {
            Actuation::Free
        } else {
            Actuation::Brake
        }
    }

    /// The joint's measured state for the next TPDOs, quantised to the drive's units.
    pub fn set_measured(&mut self, m: JointMeasurement) {
        // Polarity (0x607E) inverts what the drive reports.
        let sign = |bit: u8| if self.app.polarity & bit != 0 { -1 } else { 1 };
        // The factor group scales both into the drive's position units; 0x60A9 may make
        // velocity rev/min.
        let increments_per_rev = self.config.geometry.increments_per_rev;
        let (numerator, denominator) = self.app.position_factor(increments_per_rev);
        let units = |increments: i32| (f64::from(increments) * denominator / numerator).round();
        let position = self.scaling.angle_to_increments(m.position_rad);
        self.app.position = units(position) as i32 * sign(0x80);
        let velocity = self.scaling.velocity_to_increments_per_s(m.velocity_rad_s);
        let velocity = if self.app.si_velocity == SI_VELOCITY_RPM {
            (f64::from(velocity) * 60.0 / f64::from(increments_per_rev)).round()
        } else {
            units(velocity)
        };
        self.app.velocity = velocity as i32 * sign(0x40);
        self.app.torque_actual = self.scaling.torque_to_per_mille(m.torque_nm);
    }

    /// The fault hooks whose time has come; checked before anything the drive does.
    fn fault_hooks(&mut self, now_ns: u64, tx: &mut impl FrameSink) {
        if self.config.faults.silent_at_ns.is_some_and(|t| now_ns >= t) {
            self.silent = true;
        }
        if self.config.faults.ignore_at_ns.is_some_and(|t| now_ns >= t) {
            self.ignoring = true;
        }
        if self
            .config
            .faults
            .brake_slips_at_ns
            .is_some_and(|t| now_ns >= t)
        {
            self.brake_slipping = true;
        }
        if let Some(emcy) = self.config.faults.emcy
            && now_ns >= emcy.at_ns
            && !self.emcy_raised
        {
            self.emcy_raised = true;
            self.enter_fault(emcy.code, tx);
        }
        if let Some(w) = self.config.faults.warning {
            if self.warning_sent == 0 && now_ns >= w.at_ns {
                self.warning_sent = 1;
                self.send(tx, self.emcy(w.code).encode());
            } else if self.warning_sent == 1 && now_ns >= w.at_ns + WARNING_CLEARS_AFTER_NS {
                self.warning_sent = 2;
                self.send(tx, self.emcy(0).encode());
            }
        }
    }

    /// Timers: the fault hooks, the heartbeat producer and the heartbeat consumer.
    pub fn poll(&mut self, now_ns: u64, tx: &mut impl FrameSink) {
        self.now_ns = now_ns;
        if self.nmt == NodeState::Initialising {
            return;
        }
        self.fault_hooks(now_ns, tx);
        if let Some(due) = self.next_heartbeat_ns
            && now_ns >= due
        {
            let state = match self.nmt {
                NodeState::Operational => NmtState::Operational,
                NodeState::Stopped => NmtState::Stopped,
                _ => NmtState::PreOperational,
            };
            self.send(
                tx,
                Heartbeat {
                    node: self.config.node,
                    state,
                }
                .encode(),
            );
            self.schedule_heartbeat(now_ns);
        }
        // SYNC monitoring (0x1006 written, a SYNC seen): a gap past the timeout.
        if let (Some(timeout), Some(last)) = (self.config.sync_timeout_ns, self.last_sync_ns)
            && self.nmt == NodeState::Operational
            && self.comm.cycle_period_us > 0
            && !self.sync_timed_out
            && now_ns.saturating_sub(last) > timeout
        {
            self.sync_timed_out = true;
            if !self.lose_connection(emcy_code::COMMUNICATION, tx) {
                self.send(tx, self.emcy(emcy_code::COMMUNICATION).encode());
            }
        }
        // Life guarding: no guard request from the master within the node life time.
        let life_ms = u64::from(self.comm.guard_time_ms) * u64::from(self.comm.life_time_factor);
        if let Some(at) = self.guarded_at_ns
            && life_ms > 0
            && now_ns.saturating_sub(at) > life_ms * 1_000_000
        {
            self.guarded_at_ns = None;
            self.consumer_fired_at_ns = Some(now_ns);
            // 0x8130: life guard error or heartbeat error.
            if !self.lose_connection(emcy_code::HEARTBEAT, tx) {
                self.send(tx, self.emcy(emcy_code::HEARTBEAT).encode());
            }
        }
        if let (Some((_, ms)), Some(seen)) = (self.comm.consumer(), self.master_seen_ns)
            && now_ns.saturating_sub(seen) > ms * 1_000_000
        {
            // Fires once per loss; the next heartbeat re-arms it.
            self.master_seen_ns = None;
            self.consumer_fired_at_ns = Some(now_ns);
            // A heartbeat error is reported once: by the fault's EMCY, or on its own.
            if !self.lose_connection(emcy_code::HEARTBEAT, tx) {
                self.send(tx, self.emcy(emcy_code::HEARTBEAT).encode());
            }
        }
    }

    /// A SYNC without the counter 0x1019 asks for: not acted on, reported once.
    fn on_sync_of_wrong_length(&mut self, tx: &mut impl FrameSink) {
        if !self.sync_length_reported {
            self.sync_length_reported = true;
            self.send(tx, self.emcy(emcy_code::SYNC_LENGTH).encode());
        }
    }

    fn emcy(&self, code: u16) -> Emcy {
        Emcy {
            node: self.config.node,
            code,
            register: self.error_register | error_register_bits(code),
            vendor: [0; 5],
        }
    }

    fn enter_fault(&mut self, code: u16, tx: &mut impl FrameSink) {
        self.error_register |= error_register_bits(code);
        self.emergency = Some(code);
        if self.state != DriveState::Fault {
            self.state = DriveState::FaultReactionActive;
        }
        self.send(tx, self.emcy(code).encode());
    }

    /// The 0x6007 reaction: the master is gone (heartbeat lost, NMT left operational).
    /// True when it faulted the drive (and so sent an EMCY).
    fn lose_connection(&mut self, code: u16, tx: &mut impl FrameSink) -> bool {
        let powered = matches!(
            self.state,
            DriveState::ReadyToSwitchOn
                | DriveState::SwitchedOn
                | DriveState::OperationEnabled
                | DriveState::QuickStopActive
        );
        match self.app.abort_connection {
            1 if powered => {
                self.enter_fault(code, tx);
                return true;
            }
            2 if powered => self.state = DriveState::SwitchOnDisabled,
            3 if self.state == DriveState::OperationEnabled => {
                self.state = DriveState::QuickStopActive
            }
            _ => {}
        }
        false
    }

    /// Takes one frame from the bus at `now_ns`.
    pub fn on_frame(&mut self, now_ns: u64, frame: &Frame, tx: &mut impl FrameSink) {
        self.now_ns = now_ns;
        if self.nmt == NodeState::Initialising {
            return;
        }
        self.fault_hooks(now_ns, tx);
        if self.silent {
            return;
        }
        // Node guarding: the master's remote frame on 0x700 + node, answered with the NMT
        // state and the toggle bit.
        if let Frame::Remote(r) = frame
            && !r.id().is_extended()
            && r.id().raw() == u32::from(cob::HEARTBEAT) + u32::from(self.config.node.get())
        {
            // CiA 301: a node whose heartbeat producer runs answers no guarding.
            if self.config.faults.guarding_only && self.comm.producer_heartbeat_ms == 0 {
                let state = match self.nmt {
                    NodeState::Operational => 0x05,
                    NodeState::Stopped => 0x04,
                    _ => 0x7F,
                };
                let byte = state | u8::from(self.guard_toggle) << 7;
                self.guard_toggle = !self.guard_toggle;
                self.guarded_at_ns = Some(now_ns);
                let id = r.id();
                if let Ok(answer) = Frame::data(id, &[byte]) {
                    self.send(tx, answer);
                }
            }
            return;
        }
        let Some(data) = frame.as_data() else {
            return;
        };
        let id = data.id();
        let operational = self.nmt == NodeState::Operational;
        if !id.is_extended() && operational {
            for n in 0..4 {
                let comm = self.comm.rpdo[n].comm;
                if comm.valid() && comm.cob_id & 0x7FF == id.raw() {
                    self.pending[n] = Some(PdoData::new(data.data()));
                    return;
                }
            }
        }
        let me = self.config.node;
        match Message::decode(frame) {
            Ok(Message::Nmt(nmt)) if nmt.addresses(me) => self.on_nmt(now_ns, nmt, tx),
            Ok(Message::Sync(sync))
                if operational
                    && self.comm.sync_counter_overflow != 0
                    && sync.counter.is_none() =>
            {
                self.on_sync_of_wrong_length(tx);
            }
            Ok(Message::Sync(_)) if operational => {
                self.last_sync_ns = Some(now_ns);
                self.on_sync(tx)
            }
            Ok(Message::SdoRequest { node, request })
                if node == me && self.nmt != NodeState::Stopped =>
            {
                if let Some(response) = self.serve(now_ns, request, tx) {
                    self.send(tx, response.encode(me));
                }
            }
            Ok(Message::Heartbeat(h))
                if self
                    .comm
                    .consumer()
                    .is_some_and(|(node, _)| node == h.node.get()) =>
            {
                self.master_seen_ns = Some(now_ns);
            }
            Err(DecodeError::SdoCommand { index, sub, .. })
                if id.raw() == u32::from(cob::SDO_REQUEST) + u32::from(me.get())
                    && self.nmt != NodeState::Stopped =>
            {
                let response = SdoResponse::Abort {
                    at: Address { index, sub },
                    code: AbortCode::UNKNOWN_COMMAND,
                };
                self.send(tx, response.encode(me));
            }
            _ => {}
        }
    }

    fn on_nmt(&mut self, now_ns: u64, nmt: Nmt, tx: &mut impl FrameSink) {
        let leaving_operational = self.nmt == NodeState::Operational;
        match nmt.command {
            NmtCommand::Start => self.nmt = NodeState::Operational,
            NmtCommand::Stop => self.nmt = NodeState::Stopped,
            NmtCommand::EnterPreOperational => self.nmt = NodeState::PreOperational,
            NmtCommand::ResetCommunication => {
                let _ = self.lose_connection(emcy_code::COMMUNICATION, tx);
                self.boot(now_ns, tx);
            }
            NmtCommand::ResetNode => {
                self.app = Application::as_left(&self.config.faults, &self.config.geometry);
                self.state = DriveState::SwitchOnDisabled;
                self.error_register = 0;
                self.emergency = None;
                self.boot(now_ns, tx);
            }
        }
        if leaving_operational
            && self.nmt != NodeState::Operational
            && nmt.command != NmtCommand::ResetCommunication
        {
            let _ = self.lose_connection(emcy_code::COMMUNICATION, tx);
        }
    }

    /// Draws whether this SYNC's TPDOs are dropped (splitmix64: deterministic per seed).
    fn drop_this_sync(&mut self) -> bool {
        let fraction = self.config.faults.tpdo_drop_fraction;
        if fraction <= 0.0 {
            return false;
        }
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        let uniform = (z >> 11) as f64 / (1u64 << 53) as f64;
        uniform < fraction
    }

    fn on_sync(&mut self, tx: &mut impl FrameSink) {
        // Inputs first: the TPDOs carry the state at this SYNC.
        if self.drop_this_sync() {
            self.tpdos_dropped += 1;
        } else {
            for n in 0..4 {
                let comm = self.comm.tpdo[n].comm;
                if comm.valid() && comm.transmission == EVERY_SYNC {
                    let frame = self.pack_tpdo(n, comm.cob_id);
                    self.send(tx, frame);
                }
            }
        }
        if self.state == DriveState::FaultReactionActive {
            self.state = DriveState::Fault;
        }
        // Then the outputs received since the previous SYNC.
        for n in 0..4 {
            if let Some(data) = self.pending[n].take() {
                self.apply_rpdo(n, data, tx);
            }
        }
    }

    fn pack_tpdo(&self, n: usize, cob_id: u32) -> Frame {
        let mut bytes = [0u8; 8];
        let mut len = 0;
        for &entry in self.comm.tpdo[n].map.active() {
            let (at, bits) = mapped(entry);
            let size = usize::from(bits / 8);
            let value = self.read(at).unwrap_or(0);
            bytes[len..len + size].copy_from_slice(&value.to_le_bytes()[..size]);
            len += size;
        }
        PdoData::new(&bytes[..len]).encode(cob_id as u16)
    }

    fn apply_rpdo(&mut self, n: usize, data: PdoData, tx: &mut impl FrameSink) {
        let map = self.comm.rpdo[n].map;
        let needed: usize = map
            .active()
            .iter()
            .map(|&e| usize::from(mapped(e).1 / 8))
            .sum();
        let bytes = data.as_slice();
        if bytes.len() < needed {
            self.send(tx, self.emcy(emcy_code::PDO_LENGTH).encode());
            return;
        }
        let mut offset = 0;
        for &entry in map.active() {
            let (at, bits) = mapped(entry);
            let size = usize::from(bits / 8);
            let mut value = [0u8; 4];
            value[..size].copy_from_slice(&bytes[offset..offset + size]);
            offset += size;
            self.store(at, u32::from_le_bytes(value), tx);
        }
    }

    /// [`object_info`] of this drive: without the PDOs beyond its count, and with its static
    /// mapping read only.
    fn info(&self, at: Address) -> Result<ObjectInfo, AbortCode> {
        // A drive that guards instead has no heartbeat consumer, and one that has a
        // consumer no node guarding.
        let guarding = self.config.faults.guarding_only;
        if (at.index == 0x1016 && guarding) || (matches!(at.index, 0x100C | 0x100D) && !guarding) {
            return Err(AbortCode::NO_OBJECT);
        }
        if self.config.faults.without_unit_objects
            && matches!(
                at.index,
                0x607E | 0x608F | 0x6091 | 0x6092 | 0x60A8 | 0x60A9 | 0x6072
            )
        {
            return Err(AbortCode::NO_OBJECT);
        }
        let mut info = object_info(at)?;
        if let Some((direction, part, n)) = pdo_record(at.index) {
            if n >= usize::from(self.config.faults.pdos.unwrap_or(4)) {
                return Err(AbortCode::NO_OBJECT);
            }
            let fixed = self.config.faults.static_tpdo1.is_some();
            if fixed && direction == Mappable::Transmit && part == PdoPart::Mapping && n == 0 {
                info.access = Access::ReadOnly;
            }
        }
        Ok(info)
    }

    /// The raw value of an object, little-endian bits in a u32.
    fn read(&self, at: Address) -> Result<u32, AbortCode> {
        self.info(at)?;
        let c = &self.comm;
        let a = &self.app;
        Ok(match (at.index, at.sub) {
            (0x1000, 0) => self.config.device_type,
            (0x1001, 0) => u32::from(self.error_register),
            (0x1006, 0) => c.cycle_period_us,
            (0x1007, 0) => c.sync_window_us,
            (0x1019, 0) => u32::from(c.sync_counter_overflow),
            (0x100C, 0) => u32::from(c.guard_time_ms),
            (0x100D, 0) => u32::from(c.life_time_factor),
            (0x1016, 0) => 1,
            (0x1016, 1) => c.consumer_heartbeat,
            (0x1017, 0) => u32::from(c.producer_heartbeat_ms),
            (0x1018, 0) => 4,
            (0x1018, s @ 1..=4) => self.config.identity[usize::from(s) - 1],
            (0x6007, 0) => a.abort_connection as u16 as u32,
            (0x603F, 0) => u32::from(self.emergency.unwrap_or(0)),
            (0x605A, 0) => a.quick_stop_option as u16 as u32,
            (0x605E, 0) => a.fault_reaction_option as u16 as u32,
            (0x6085, 0) => a.quick_stop_deceleration,
            (0x6040, 0) => u32::from(a.controlword),
            (0x6041, 0) => u32::from(self.statusword()),
            (0x6060, 0) => a.mode as u8 as u32,
            (0x6061, 0) => a.mode_display as u8 as u32,
            (0x6064, 0) => a.position as u32,
            (0x606C, 0) => a.velocity as u32,
            (0x6071, 0) => a.target_torque as u16 as u32,
            (0x6072, 0) => u32::from(a.max_torque),
            (0x607E, 0) => u32::from(a.polarity),
            (0x608F, 0) => 2,
            (0x608F, 1) => self
                .config
                .faults
                .encoder_increments
                .unwrap_or(self.config.geometry.increments_per_rev),
            (0x608F, 2) => 1,
            (0x6091 | 0x6092, 0) => 2,
            (0x6091, s) => a.gear[usize::from(s) - 1],
            (0x6092, s) => a.feed[usize::from(s) - 1],
            (0x60A8, 0) => a.si_position,
            (0x60A9, 0) => a.si_velocity,
            (0x60C2, 0) => 2,
            (0x60C2, 1) => u32::from(a.interpolation_period.0),
            (0x60C2, 2) => a.interpolation_period.1 as u8 as u32,
            (0x6076, 0) => self.config.rated_torque_mnm,
            (0x6077, 0) => a.torque_actual as u16 as u32,
            (_, sub) => {
                let (direction, part, n) = pdo_record(at.index).ok_or(AbortCode::NO_OBJECT)?;
                let pdo = &c.pdos(direction)[n];
                match (part, sub) {
                    (PdoPart::Communication, 0) => 2,
                    (PdoPart::Communication, 1) => pdo.comm.cob_id,
                    (PdoPart::Communication, 2) => u32::from(pdo.comm.transmission),
                    (PdoPart::Mapping, 0) => u32::from(pdo.map.count),
                    (PdoPart::Mapping, s @ 1..=8) => pdo.map.entries[usize::from(s) - 1],
                    _ => return Err(AbortCode::NO_SUB_INDEX),
                }
            }
        })
    }

    /// An SDO write, with CiA 301's checks.
    fn write(
        &mut self,
        now_ns: u64,
        at: Address,
        value: u32,
        tx: &mut impl FrameSink,
    ) -> Result<(), AbortCode> {
        let info = self.info(at)?;
        if info.access == Access::ReadOnly {
            return Err(AbortCode::READ_ONLY);
        }
        match (at.index, at.sub) {
            (0x1006, 0) => self.comm.cycle_period_us = value,
            (0x1007, 0) => self.comm.sync_window_us = value,
            // CiA 301: only while the cycle period is 0; 1 and beyond 240 are no counter.
            (0x1019, 0) if self.comm.cycle_period_us != 0 => {
                return Err(AbortCode::DEVICE_STATE);
            }
            (0x1019, 0) if value == 1 || value > 240 => return Err(AbortCode::VALUE_RANGE),
            (0x1019, 0) => self.comm.sync_counter_overflow = value as u8,
            (0x60C2, 1) => self.app.interpolation_period.0 = value as u8,
            // Milliseconds or tenths of them, as many drives take it.
            (0x60C2, 2) if !(-4..=-3).contains(&(value as u8 as i8)) => {
                return Err(AbortCode::VALUE_RANGE);
            }
            (0x60C2, 2) => self.app.interpolation_period.1 = value as u8 as i8,
            (0x100C, 0) => self.comm.guard_time_ms = value as u16,
            (0x100D, 0) => self.comm.life_time_factor = value as u8,
            (0x1016, 1) => {
                if value >> 24 != 0 {
                    return Err(AbortCode::VALUE_RANGE);
                }
                self.comm.consumer_heartbeat = value;
                self.master_seen_ns = None;
            }
            (0x1017, 0) => {
                self.comm.producer_heartbeat_ms = value as u16;
                self.schedule_heartbeat(now_ns);
            }
            (0x605A, 0) => self.app.quick_stop_option = option_code(value, 8)?,
            (0x605E, 0) => self.app.fault_reaction_option = option_code(value, 4)?,
            (0x6085, 0) => self.app.quick_stop_deceleration = value,
            (0x6091 | 0x6092, _) if value == 0 => return Err(AbortCode::VALUE_RANGE),
            (0x6091, s) => self.app.gear[usize::from(s) - 1] = value,
            (0x6092, s) => self.app.feed[usize::from(s) - 1] = value,
            // The units this drive can work in.
            (0x60A8, 0) if value != SI_POSITION_INCREMENTS => return Err(AbortCode::VALUE_RANGE),
            (0x60A8, 0) => self.app.si_position = value,
            (0x60A9, 0) if value != SI_VELOCITY_INCREMENTS_PER_S && value != SI_VELOCITY_RPM => {
                return Err(AbortCode::VALUE_RANGE);
            }
            (0x60A9, 0) => self.app.si_velocity = value,
            (0x6007, 0) => {
                let option = value as u16 as i16;
                if !(0..=3).contains(&option) {
                    return Err(AbortCode::VALUE_RANGE);
                }
                self.app.abort_connection = option;
            }
            (0x6060, 0) => {
                let mode = value as u8 as i8;
                if mode != MODE_CST || self.config.faults.reject_mode_cst {
                    return Err(AbortCode::VALUE_RANGE);
                }
                self.app.mode = mode;
                self.app.mode_display = mode;
            }
            (0x6040, 0) | (0x6071, 0) => self.store(at, value, tx),
            (_, sub) => {
                let (direction, part, n) = pdo_record(at.index).ok_or(AbortCode::NO_OBJECT)?;
                let pdo = &mut self.comm.pdos_mut(direction)[n];
                match part {
                    PdoPart::Communication => write_pdo_comm(pdo, sub, value)?,
                    PdoPart::Mapping => write_pdo_map(pdo, direction, sub, value)?,
                }
            }
        }
        Ok(())
    }

    /// Writes an object a PDO or an SDO may write without further checks.
    fn store(&mut self, at: Address, value: u32, tx: &mut impl FrameSink) {
        match (at.index, at.sub) {
            (0x6040, 0) => self.on_controlword(value as u16, tx),
            (0x6071, 0) => self.app.target_torque = value as u16 as i16,
            (0x6072, 0) => self.app.max_torque = value as u16,
            (0x607E, 0) => self.app.polarity = value as u8,
            _ => {}
        }
    }

    fn on_controlword(&mut self, cw: u16, tx: &mut impl FrameSink) {
        self.app.controlword = cw;
        let command = Command::from_controlword(cw);
        let rising = command == Command::FaultReset && !self.fault_reset_bit;
        self.fault_reset_bit = command == Command::FaultReset;
        match self.state {
            DriveState::Fault if rising && self.config.faults.fault_reset_refused => {
                // The cause is still there: the fault stays, said again.
                if let Some(code) = self.emergency {
                    self.send(tx, self.emcy(code).encode());
                }
            }
            DriveState::Fault if rising => {
                self.state = DriveState::SwitchOnDisabled;
                self.error_register = 0;
                self.emergency = None;
                // Code 0000: the error is gone.
                self.send(tx, self.emcy(0).encode());
            }
            DriveState::Fault | DriveState::FaultReactionActive => {}
            // The first enable waits for the brake (the controlword comes again with every
            // SYNC's RPDO).
            DriveState::SwitchedOn
                if command == Command::EnableOperation
                    && self.config.faults.enable_delay_ns > 0
                    && !self.enable_released =>
            {
                let asked = *self.enable_asked_ns.get_or_insert(self.now_ns);
                if self.now_ns.saturating_sub(asked) >= self.config.faults.enable_delay_ns {
                    self.enable_released = true;
                    self.state = DriveState::SwitchedOn.after(command);
                }
            }
            state => self.state = state.after(command),
        }
    }

    fn serve(
        &mut self,
        now_ns: u64,
        request: SdoRequest,
        tx: &mut impl FrameSink,
    ) -> Option<SdoResponse> {
        if let SdoRequest::Upload { at } | SdoRequest::Download { at, .. } = request
            && self.busy_answered < self.config.faults.busy_sdo_answers
        {
            self.busy_answered += 1;
            return Some(SdoResponse::Abort {
                at,
                code: AbortCode::DEVICE_STATE,
            });
        }
        Some(match request {
            // The device name, longer than 4 bytes: a segmented upload.
            SdoRequest::Upload { at } if at == DEVICE_NAME => {
                self.upload = Some((0, false));
                SdoResponse::UploadInitiated {
                    at,
                    size: Some(SIM_DEVICE_NAME.len() as u32),
                }
            }
            SdoRequest::UploadSegment { toggle } => match self.upload {
                None => SdoResponse::Abort {
                    at: DEVICE_NAME,
                    code: AbortCode::UNKNOWN_COMMAND,
                },
                Some((_, expected)) if expected != toggle => {
                    self.upload = None;
                    SdoResponse::Abort {
                        at: DEVICE_NAME,
                        code: AbortCode::TOGGLE_NOT_ALTERNATED,
                    }
                }
                Some((sent, _)) => {
                    let rest = &SIM_DEVICE_NAME.as_bytes()[sent..];
                    let len = rest.len().min(7);
                    let mut data = [0u8; 7];
                    data[..len].copy_from_slice(&rest[..len]);
                    let last = len == rest.len();
                    self.upload = (!last).then_some((sent + len, !toggle));
                    SdoResponse::UploadSegment {
                        toggle,
                        data,
                        len: len as u8,
                        last,
                    }
                }
            },
            SdoRequest::Upload { at } => match (self.read(at), self.info(at)) {
                (Ok(value), Ok(info)) => SdoResponse::Upload {
                    at,
                    data: Expedited::new(value, info.size),
                },
                (Err(code), _) | (_, Err(code)) => SdoResponse::Abort { at, code },
            },
            SdoRequest::Download {
                at,
                data,
                size_indicated,
            } => {
                let result = self.info(at).and_then(|info| {
                    if size_indicated && data.size() != info.size && info.access != Access::ReadOnly
                    {
                        Err(AbortCode::LENGTH_MISMATCH)
                    } else {
                        self.write(now_ns, at, data.value(), tx)
                    }
                });
                match result {
                    Ok(()) => SdoResponse::Download { at },
                    Err(code) => SdoResponse::Abort { at, code },
                }
            }
            // The client gave up on a transfer: nothing to answer.
            SdoRequest::Abort { .. } => return None,
        })
    }
}

fn write_pdo_comm(pdo: &mut Pdo, sub: u8, value: u32) -> Result<(), AbortCode> {
    let Pdo { comm, map } = pdo;
    match sub {
        1 => {
            // 29-bit ids (bit 29) and ids beyond 11 bits are not supported.
            if value & 0x2000_0000 != 0 || value & 0x1FFF_F800 != 0 {
                return Err(AbortCode::VALUE_RANGE);
            }
            let new_valid = value & PDO_DISABLED == 0;
            // CiA 301: the COB-ID of a valid PDO cannot change.
            if comm.valid() && new_valid && (value & 0x7FF) != (comm.cob_id & 0x7FF) {
                return Err(AbortCode::VALUE_RANGE);
            }
            if new_valid {
                map_length(map)?;
            }
            comm.cob_id = value;
        }
        2 => {
            if value != u32::from(EVERY_SYNC) {
                return Err(AbortCode::VALUE_RANGE);
            }
            comm.transmission = value as u8;
        }
        _ => return Err(AbortCode::NO_SUB_INDEX),
    }
    Ok(())
}

fn map_length(map: &PdoMap) -> Result<usize, AbortCode> {
    let bits: u32 = map.active().iter().map(|&e| u32::from(mapped(e).1)).sum();
    if bits > 64 {
        return Err(AbortCode::PDO_TOO_LONG);
    }
    Ok(bits as usize / 8)
}

fn write_pdo_map(pdo: &mut Pdo, direction: Mappable, sub: u8, value: u32) -> Result<(), AbortCode> {
    let Pdo { comm, map } = pdo;
    // CiA 301: the mapping changes only while the PDO is invalid.
    if comm.valid() {
        return Err(AbortCode::DEVICE_STATE);
    }
    match sub {
        0 => {
            if value > 8 {
                return Err(AbortCode::VALUE_RANGE);
            }
            let candidate = PdoMap {
                count: value as u8,
                ..*map
            };
            for &entry in candidate.active() {
                check_mapping(entry, direction)?;
            }
            map_length(&candidate)?;
            *map = candidate;
        }
        1..=8 => {
            // Entries change only while the mapping is switched off (count 0).
            if map.count != 0 {
                return Err(AbortCode::DEVICE_STATE);
            }
            check_mapping(value, direction)?;
            map.entries[usize::from(sub) - 1] = value;
        }
        _ => return Err(AbortCode::NO_SUB_INDEX),
    }
    Ok(())
}

/// The error register (0x1001) bits an EMCY code sets: generic always, plus its class.
fn error_register_bits(code: u16) -> u8 {
    if code == 0 {
        return 0;
    }
    0x01 | match code >> 12 {
        0x2 => 0x02,
        0x3 => 0x04,
        0x4 => 0x08,
        0x8 => 0x10,
        _ => 0x00,
    }
}
