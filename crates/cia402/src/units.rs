//! Units between the joint and the drive, and the bus load of a cell (CAN.md).
//!
//! - torque: joint torque = motor torque x gear ratio x direction; the drive's torques
//!   (0x6071, 0x6077) are signed per mille of the motor rated torque 0x6076 (mN m), so one
//!   per-mille step is `rated / 1e6 x gear` N m at the joint.
//! - angle: joint angle = increments / increments per motor revolution x 2 pi / gear ratio
//!   x direction + offset; velocity the same without the offset, in increments per second.
//! - bus load: a classic CAN frame with n data bytes takes at most
//!   47 + 8n + floor((34 + 8n - 1) / 4) bits with worst-case bit stuffing; a CST cycle is one
//!   SYNC plus, per axis, RPDO1 (4 bytes), TPDO1 (8) and TPDO2 (4).

use std::f64::consts::TAU;
use std::fmt;

/// Which way the joint turns when the motor turns positive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Positive,
    Negative,
}

impl Direction {
    pub fn sign(self) -> f64 {
        match self {
            Self::Positive => 1.0,
            Self::Negative => -1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UnitError {
    #[error("gear ratio {0} must be finite and positive")]
    GearRatio(f64),
    #[error("increments per motor revolution must be positive")]
    IncrementsPerRevolution,
    #[error("joint offset {0} rad must be finite")]
    Offset(f64),
    #[error("motor rated torque (0x6076) must be positive")]
    RatedTorque,
    #[error(
        "torque limit {limit_nm} N m is {per_mille:.0} per mille of the rated torque \
         ({rated_torque_mnm} mN m x gear {gear_ratio}), beyond what i16 per mille holds (32767)"
    )]
    TorqueLimitDoesNotFit {
        limit_nm: f64,
        per_mille: f64,
        rated_torque_mnm: u32,
        gear_ratio: f64,
    },
}

/// The mechanical side of a joint: gear, encoder, direction and zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointGeometry {
    pub gear_ratio: f64,
    pub increments_per_rev: u32,
    pub direction: Direction,
    /// Joint angle at zero increments, rad.
    pub offset_rad: f64,
}

impl JointGeometry {
    pub fn validate(&self) -> Result<(), UnitError> {
        if !(self.gear_ratio.is_finite() && self.gear_ratio > 0.0) {
            return Err(UnitError::GearRatio(self.gear_ratio));
        }
        if self.increments_per_rev == 0 {
            return Err(UnitError::IncrementsPerRevolution);
        }
        if !self.offset_rad.is_finite() {
            return Err(UnitError::Offset(self.offset_rad));
        }
        Ok(())
    }

    /// A joint acceleration (rad/s^2, positive) in the drive's increments/s^2 at the motor,
    /// as 0x6085 holds it; None when it is not positive, finite and within u32.
    pub fn acceleration_to_increments_per_s2(&self, rad_s2: f64) -> Option<u32> {
        let increments = (rad_s2 / self.rad_per_increment().abs()).round();
        (rad_s2.is_finite()
            && rad_s2 > 0.0
            && increments >= 1.0
            && increments <= f64::from(u32::MAX))
        .then_some(increments as u32)
    }

    /// Increments/s^2 at the motor as joint rad/s^2.
    pub fn increments_per_s2_to_acceleration(&self, increments_per_s2: u32) -> f64 {
        f64::from(increments_per_s2) * self.rad_per_increment().abs()
    }

    /// Joint radians per increment.
    fn rad_per_increment(&self) -> f64 {
        TAU / f64::from(self.increments_per_rev) / self.gear_ratio * self.direction.sign()
    }
}

/// Conversions between one joint and its drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointScaling {
    geometry: JointGeometry,
    rated_torque_mnm: u32,
}

/// Rounds and saturates into an integer range (the drive's registers cannot hold more).
fn saturate(value: f64, min: f64, max: f64) -> f64 {
    if value.is_nan() {
        0.0
    } else {
        value.round().clamp(min, max)
    }
}

impl JointScaling {
    pub fn new(geometry: JointGeometry, rated_torque_mnm: u32) -> Result<Self, UnitError> {
        geometry.validate()?;
        if rated_torque_mnm == 0 {
            return Err(UnitError::RatedTorque);
        }
        Ok(Self {
            geometry,
            rated_torque_mnm,
        })
    }

    pub fn geometry(&self) -> &JointGeometry {
        &self.geometry
    }

    pub fn rated_torque_mnm(&self) -> u32 {
        self.rated_torque_mnm
    }

    /// Joint N m per per-mille step of the drive's torque.
    pub fn torque_step_nm(&self) -> f64 {
        f64::from(self.rated_torque_mnm) * 1e-6 * self.geometry.gear_ratio
    }

    /// Joint radians per increment (absolute value).
    pub fn angle_step_rad(&self) -> f64 {
        self.geometry.rad_per_increment().abs()
    }

    /// The drive's target torque for a joint torque, rounded to the nearest step and
    /// saturated to i16 (the limit check at config time keeps commands inside).
    pub fn torque_to_per_mille(&self, joint_nm: f64) -> i16 {
        let steps = joint_nm / self.torque_step_nm() * self.geometry.direction.sign();
        saturate(steps, i16::MIN.into(), i16::MAX.into()) as i16
    }

    pub fn per_mille_to_torque(&self, per_mille: i16) -> f64 {
        f64::from(per_mille) * self.torque_step_nm() * self.geometry.direction.sign()
    }

    /// Checks that a joint torque limit fits the drive's i16 per mille; returns it in per mille.
    pub fn check_torque_limit(&self, limit_nm: f64) -> Result<i16, UnitError> {
        let per_mille = limit_nm.abs() / self.torque_step_nm();
        if !per_mille.is_finite() || per_mille.round() > f64::from(i16::MAX) {
            return Err(UnitError::TorqueLimitDoesNotFit {
                limit_nm,
                per_mille,
                rated_torque_mnm: self.rated_torque_mnm,
                gear_ratio: self.geometry.gear_ratio,
            });
        }
        Ok(per_mille.round() as i16)
    }

    pub fn increments_to_angle(&self, increments: i32) -> f64 {
        f64::from(increments) * self.geometry.rad_per_increment() + self.geometry.offset_rad
    }

    /// The nearest increment, saturated to i32.
    pub fn angle_to_increments(&self, angle_rad: f64) -> i32 {
        let increments = (angle_rad - self.geometry.offset_rad) / self.geometry.rad_per_increment();
        saturate(increments, i32::MIN.into(), i32::MAX.into()) as i32
    }

    pub fn increments_per_s_to_velocity(&self, increments_per_s: i32) -> f64 {
        f64::from(increments_per_s) * self.geometry.rad_per_increment()
    }

    pub fn velocity_to_increments_per_s(&self, velocity_rad_s: f64) -> i32 {
        let increments = velocity_rad_s / self.geometry.rad_per_increment();
        saturate(increments, i32::MIN.into(), i32::MAX.into()) as i32
    }
}

/// The cycle period in 0x60C2's form (interpolation time period: value x 10^index s, value
/// u8, index i8): exact where one exists (1 ms: 1 x 10^-3; 1.25 ms: 125 x 10^-5), else the
/// nearest with the most digits a u8 holds.
pub fn interpolation_period(period: std::time::Duration) -> (u8, i8) {
    let ns = period.as_nanos();
    // Coarsest first: the exact form with the smallest value.
    for index in (-9i8..=0).rev() {
        let unit = 10u128.pow(u32::from((9 + index) as u8));
        if ns.is_multiple_of(unit) && ns / unit <= 255 && ns / unit > 0 {
            return ((ns / unit) as u8, index);
        }
    }
    for index in -9i8..=0 {
        let unit = 10u128.pow(u32::from((9 + index) as u8)) as f64;
        let value = (ns as f64 / unit).round();
        if value <= 255.0 {
            return (value.max(1.0) as u8, index);
        }
    }
    (255, 0)
}

/// Worst-case length in bits of a classic CAN frame with an 11-bit id and `data_bytes` bytes.
pub fn frame_bits(data_bytes: u32) -> u32 {
    47 + 8 * data_bytes + (34 + 8 * data_bytes - 1) / 4
}

/// Bits of one SYNC (no counter).
pub fn sync_bits() -> u32 {
    frame_bits(0)
}

/// Bits one axis adds to a CST cycle: RPDO1 (4 bytes), TPDO1 (8), TPDO2 (4).
pub fn axis_bits() -> u32 {
    frame_bits(4) + frame_bits(8) + frame_bits(4)
}

/// The bus load of a cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoad {
    pub axes: usize,
    pub rate_hz: f64,
    pub bitrate: u32,
    pub bits_per_cycle: u32,
    pub bits_per_second: f64,
    /// Fraction of the bitrate used.
    pub utilisation: f64,
}

impl BusLoad {
    pub fn new(axes: usize, rate_hz: f64, bitrate: u32) -> Self {
        let bits_per_cycle = sync_bits() + axes as u32 * axis_bits();
        let bits_per_second = f64::from(bits_per_cycle) * rate_hz;
        Self {
            axes,
            rate_hz,
            bitrate,
            bits_per_cycle,
            bits_per_second,
            utilisation: bits_per_second / f64::from(bitrate),
        }
    }

    /// The load, or an error with the numbers when it exceeds `margin` of the bitrate
    /// (e.g. 0.8: keep 20 % for heartbeats, EMCY, SDO and retransmissions).
    pub fn check(
        axes: usize,
        rate_hz: f64,
        bitrate: u32,
        margin: f64,
    ) -> Result<Self, BusLoadError> {
        let load = Self::new(axes, rate_hz, bitrate);
        // NaN (a zero rate over a zero bitrate) is refused too.
        let fits = load.utilisation <= margin;
        if bitrate == 0 || !fits {
            return Err(BusLoadError { load, margin });
        }
        Ok(load)
    }
}

impl fmt::Display for BusLoad {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} axes at {} Hz: {} bits per cycle (SYNC {} + {} x {} per axis: RPDO1 {}, TPDO1 {}, \
             TPDO2 {}) = {:.0} bit/s, {:.1} % of {} bit/s",
            self.axes,
            self.rate_hz,
            self.bits_per_cycle,
            sync_bits(),
            self.axes,
            axis_bits(),
            frame_bits(4),
            frame_bits(8),
            frame_bits(4),
            self.bits_per_second,
            self.utilisation * 100.0,
            self.bitrate
        )
    }
}

/// A cell whose bus load exceeds the margin.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("CAN bus load too high: {load}, above the {:.0} % margin", .margin * 100.0)]
pub struct BusLoadError {
    pub load: BusLoad,
    pub margin: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cycle_period_takes_0x60c2s_form() {
        let us = std::time::Duration::from_micros;
        assert_eq!(interpolation_period(us(1000)), (1, -3));
        assert_eq!(interpolation_period(us(2000)), (2, -3));
        assert_eq!(interpolation_period(us(4000)), (4, -3));
        assert_eq!(interpolation_period(us(1250)), (125, -5));
        assert_eq!(interpolation_period(us(500)), (5, -4));
        // 300 Hz: no exact form; 3.3 ms, the nearest a u8 value holds.
        let third = std::time::Duration::from_nanos(3_333_333);
        assert_eq!(interpolation_period(third), (33, -4));
    }

    fn joint() -> JointScaling {
        JointScaling::new(
            JointGeometry {
                gear_ratio: 100.0,
                increments_per_rev: 1 << 17,
                direction: Direction::Positive,
                offset_rad: 0.0,
            },
            2500,
        )
        .unwrap()
    }

    #[test]
    fn frame_lengths_are_those_of_can_md() {
        assert_eq!(sync_bits(), 55);
        assert_eq!(frame_bits(4), 95);
        assert_eq!(frame_bits(8), 135);
        assert_eq!(axis_bits(), 325);
    }

    #[test]
    fn two_axes_fit_a_megabit_at_one_kilohertz_three_do_not() {
        let two = BusLoad::check(2, 1000.0, 1_000_000, 0.8).unwrap();
        assert_eq!(two.bits_per_cycle, 705);
        assert!((two.utilisation - 0.705).abs() < 1e-12);
        let err = BusLoad::check(3, 1000.0, 1_000_000, 0.8).unwrap_err();
        assert_eq!(err.load.bits_per_cycle, 1030);
        assert_eq!(
            err.to_string(),
            "CAN bus load too high: 3 axes at 1000 Hz: 1030 bits per cycle (SYNC 55 + 3 x 325 \
             per axis: RPDO1 95, TPDO1 135, TPDO2 95) = 1030000 bit/s, 103.0 % of 1000000 \
             bit/s, above the 80 % margin"
        );
        assert!(BusLoad::check(1, 1000.0, 0, 0.8).is_err());
    }

    #[test]
    fn quantisation_steps_are_those_of_can_md() {
        let j = joint();
        assert!((j.torque_step_nm() - 0.25).abs() < 1e-12);
        assert!((j.angle_step_rad() - 4.79e-7).abs() < 1e-9);
    }

    #[test]
    fn torque_round_trips_within_half_a_step_and_honours_direction() {
        let j = joint();
        assert_eq!(j.torque_to_per_mille(100.0), 400);
        assert_eq!(j.torque_to_per_mille(100.1), 400);
        assert_eq!(j.per_mille_to_torque(400), 100.0);
        let reversed = JointScaling::new(
            JointGeometry {
                direction: Direction::Negative,
                ..*j.geometry()
            },
            2500,
        )
        .unwrap();
        assert_eq!(reversed.torque_to_per_mille(100.0), -400);
        assert_eq!(reversed.per_mille_to_torque(-400), 100.0);
        assert_eq!(j.torque_to_per_mille(1e9), i16::MAX);
        assert_eq!(j.torque_to_per_mille(f64::NAN), 0);
    }

    #[test]
    fn a_torque_limit_beyond_i16_per_mille_is_refused_with_the_numbers() {
        let j = joint();
        assert_eq!(j.check_torque_limit(300.0), Ok(1200));
        let err = j.check_torque_limit(9000.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "torque limit 9000 N m is 36000 per mille of the rated torque (2500 mN m x gear \
             100), beyond what i16 per mille holds (32767)"
        );
    }

    #[test]
    fn angles_and_velocities_round_trip_with_offset_and_direction() {
        let j = JointScaling::new(
            JointGeometry {
                gear_ratio: 50.0,
                increments_per_rev: 4096,
                direction: Direction::Negative,
                offset_rad: 0.3,
            },
            1000,
        )
        .unwrap();
        let inc = j.angle_to_increments(1.0);
        assert!((j.increments_to_angle(inc) - 1.0).abs() <= j.angle_step_rad() / 2.0);
        assert!(inc < 0, "negative direction");
        assert_eq!(j.increments_to_angle(0), 0.3);
        let v = j.velocity_to_increments_per_s(2.0);
        assert!((j.increments_per_s_to_velocity(v) - 2.0).abs() <= j.angle_step_rad() / 2.0);
    }

    #[test]
    fn invalid_geometry_is_refused() {
        let g = *joint().geometry();
        let bad = |g: JointGeometry| JointScaling::new(g, 1).unwrap_err();
        assert_eq!(
            bad(JointGeometry {
                gear_ratio: 0.0,
                ..g
            }),
            UnitError::GearRatio(0.0)
        );
        assert_eq!(
            bad(JointGeometry {
                increments_per_rev: 0,
                ..g
            }),
            UnitError::IncrementsPerRevolution
        );
        assert_eq!(JointScaling::new(g, 0), Err(UnitError::RatedTorque));
    }
}
