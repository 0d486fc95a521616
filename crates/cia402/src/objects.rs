//! The object dictionary entries the master sets up and the simulated drive serves
//! (CiA 301 communication objects, CiA 402 drive objects).

use crate::codec::Address;

const fn at(index: u16, sub: u8) -> Address {
    Address { index, sub }
}

/// Device type (u32, ro): low 16 bits are the device profile, 402 for a drive.
pub const DEVICE_TYPE: Address = at(0x1000, 0);
/// Error register (u8, ro).
pub const ERROR_REGISTER: Address = at(0x1001, 0);
/// Identity object (record of u32): 1 vendor-ID, 2 product code, 3 revision, 4 serial.
pub const IDENTITY: u16 = 0x1018;
/// Manufacturer device name (VISIBLE_STRING, read by a segmented upload when longer than
/// 4 bytes).
pub const DEVICE_NAME: Address = at(0x1008, 0);
/// Node guarding: guard time (u16, ms) and life time factor (u8); the drive's node life
/// time is their product, after which without the master's guarding it reacts (0x6007).
pub const GUARD_TIME: Address = at(0x100C, 0);
pub const LIFE_TIME_FACTOR: Address = at(0x100D, 0);
/// Communication cycle period (u32, us).
pub const CYCLE_PERIOD: Address = at(0x1006, 0);
/// Synchronous window length (u32, us): a drive that has it sends no synchronous TPDO
/// later than this after a SYNC (CiA 301 lets it discard them, and the RPDOs that come
/// later, until the next SYNC).
pub const SYNC_WINDOW: Address = at(0x1007, 0);
/// Synchronous counter overflow value (u8, optional): 0, SYNC without a counter, as the
/// master sends it. CiA 301 lets it change only while 0x1006 is 0.
pub const SYNC_COUNTER_OVERFLOW: Address = at(0x1019, 0);
/// Interpolation time period (CiA 402, optional record): 1 value (u8) x 10^(2 index, i8)
/// s, the cycle a drive in a cyclic synchronous mode expects its targets at.
pub const INTERPOLATION_PERIOD: u16 = 0x60C2;
/// Consumer heartbeat time, entry 1 (u32): `node << 16 | ms`.
pub const CONSUMER_HEARTBEAT: Address = at(0x1016, 1);
/// Producer heartbeat time (u16, ms).
pub const PRODUCER_HEARTBEAT: Address = at(0x1017, 0);

/// Communication parameter index of RPDO n (1-based) is `0x1400 + n - 1`, its mapping
/// `0x1600 + n - 1`; TPDOs `0x1800` and `0x1A00`. Sub 1 of the communication parameter is
/// the COB-ID (bit 31 set: PDO disabled), sub 2 the transmission type.
pub const RPDO_COMMUNICATION: u16 = 0x1400;
pub const RPDO_MAPPING: u16 = 0x1600;
pub const TPDO_COMMUNICATION: u16 = 0x1800;
pub const TPDO_MAPPING: u16 = 0x1A00;
/// Bit 31 of a PDO COB-ID: the PDO is not valid (disabled).
pub const PDO_DISABLED: u32 = 0x8000_0000;
/// Bit 30 of a TPDO COB-ID: no remote transmission request allowed.
pub const PDO_NO_RTR: u32 = 0x4000_0000;
/// Transmission type: synchronous, every SYNC.
pub const EVERY_SYNC: u8 = 1;

/// Abort connection option code (i16): the reaction to losing the master.
pub const ABORT_CONNECTION_OPTION: Address = at(0x6007, 0);
/// CiA 402's quick stop option code (i16): what the drive does on a quick stop.
pub const QUICK_STOP_OPTION: Address = at(0x605A, 0);
/// Quick stop deceleration (u32, the drive's acceleration unit: increments/s^2 here): the
/// ramp of quick stop options 2 and 6.
pub const QUICK_STOP_DECELERATION: Address = at(0x6085, 0);
/// CiA 402's fault reaction option code (i16): what the drive does when it faults.
pub const FAULT_REACTION_OPTION: Address = at(0x605E, 0);

/// What a quick stop option code (0x605A) makes the drive do.
pub fn quick_stop_option_text(code: i16) -> &'static str {
    match code {
        0 => "disable drive function, the motor free to rotate",
        1 => "slow down on the slow down ramp, then switch on disabled",
        2 => "slow down on the quick stop ramp, then switch on disabled",
        3 => "slow down at the current limit, then switch on disabled",
        4 => "slow down at the voltage limit, then switch on disabled",
        5 => "slow down on the slow down ramp and stay in quick stop active",
        6 => "slow down on the quick stop ramp and stay in quick stop active",
        7 => "slow down at the current limit and stay in quick stop active",
        8 => "slow down at the voltage limit and stay in quick stop active",
        _ => "a manufacturer's own reaction",
    }
}

/// What a fault reaction option code (0x605E) makes the drive do.
pub fn fault_reaction_option_text(code: i16) -> &'static str {
    match code {
        0 => "disable drive function, the motor free to rotate",
        1 => "slow down on the slow down ramp",
        2 => "slow down on the quick stop ramp",
        3 => "slow down at the current limit",
        4 => "slow down at the voltage limit",
        _ => "a manufacturer's own reaction",
    }
}

/// CiA 402's error code: the fault a drive is in (u16; optional, read when present).
pub const ERROR_CODE: Address = at(0x603F, 0);
pub const CONTROLWORD: Address = at(0x6040, 0);
pub const STATUSWORD: Address = at(0x6041, 0);
/// Modes of operation (i8) and its display.
pub const MODES_OF_OPERATION: Address = at(0x6060, 0);
pub const MODES_OF_OPERATION_DISPLAY: Address = at(0x6061, 0);
/// Position actual value (i32, increments).
pub const POSITION_ACTUAL: Address = at(0x6064, 0);
/// Velocity actual value (i32, increments/s).
pub const VELOCITY_ACTUAL: Address = at(0x606C, 0);
/// Target torque (i16, per mille of the rated torque).
pub const TARGET_TORQUE: Address = at(0x6071, 0);
/// Max torque (u16, per mille of the rated torque): what the drive clips any target to.
pub const MAX_TORQUE: Address = at(0x6072, 0);
/// Polarity (u8): bit 7 inverts the position values, bit 6 the velocity values.
pub const POLARITY: Address = at(0x607E, 0);
/// Position encoder resolution (record of u32): 1 encoder increments per 2 motor revolutions.
pub const ENCODER_RESOLUTION: u16 = 0x608F;
/// Gear ratio (record of u32): 1 motor revolutions per 2 shaft revolutions.
pub const GEAR_RATIO: u16 = 0x6091;
/// Feed constant (record of u32): 1 feed per 2 shaft revolutions.
pub const FEED_CONSTANT: u16 = 0x6092;
/// SI unit position and velocity (u32, CiA 303-2 encoding; see [`crate::factor`]).
pub const SI_UNIT_POSITION: Address = at(0x60A8, 0);
pub const SI_UNIT_VELOCITY: Address = at(0x60A9, 0);
/// Motor rated torque (u32, mN m).
pub const MOTOR_RATED_TORQUE: Address = at(0x6076, 0);
/// Torque actual value (i16, per mille of the rated torque).
pub const TORQUE_ACTUAL: Address = at(0x6077, 0);

/// Cyclic synchronous torque mode.
pub const MODE_CST: i8 = 10;
/// 0x6007 value: quick stop when the connection to the master is lost.
pub const ABORT_CONNECTION_QUICK_STOP: i16 = 3;
/// The CiA 402 profile number in the low 16 bits of the device type.
pub const PROFILE_402: u32 = 402;

/// A PDO mapping entry: `index << 16 | sub << 8 | bits`.
pub const fn mapping(object: Address, bits: u8) -> u32 {
    (object.index as u32) << 16 | (object.sub as u32) << 8 | bits as u32
}

/// The object and length (bits) a mapping entry names.
pub const fn mapped(entry: u32) -> (Address, u8) {
    (at((entry >> 16) as u16, (entry >> 8) as u8), entry as u8)
}

/// RPDO1: controlword, target torque.
pub const RPDO1_MAPPING: [u32; 2] = [mapping(CONTROLWORD, 16), mapping(TARGET_TORQUE, 16)];
/// TPDO1: statusword, position actual, torque actual.
pub const TPDO1_MAPPING: [u32; 3] = [
    mapping(STATUSWORD, 16),
    mapping(POSITION_ACTUAL, 32),
    mapping(TORQUE_ACTUAL, 16),
];
/// TPDO2: velocity actual.
pub const TPDO2_MAPPING: [u32; 1] = [mapping(VELOCITY_ACTUAL, 32)];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapping_entries_are_those_of_can_md() {
        assert_eq!(RPDO1_MAPPING, [0x6040_0010, 0x6071_0010]);
        assert_eq!(TPDO1_MAPPING, [0x6041_0010, 0x6064_0020, 0x6077_0010]);
        assert_eq!(TPDO2_MAPPING, [0x606C_0020]);
        assert_eq!(mapped(0x6064_0020), (POSITION_ACTUAL, 32));
    }
}
