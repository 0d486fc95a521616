//! The factor group: what a drive's position and velocity values are in.
//!
//! nerve reads position actual (0x6064) in encoder increments and velocity actual (0x606C)
//! in increments per second, and turns them into the joint's angle and velocity with the
//! cell's `gear_ratio` and `increments_per_rev` ([`crate::units`]). A CiA 402 drive may
//! scale both into user units of its own, and many are shipped that way (velocity in
//! rev/min is common). Where the drive has the objects, start reads them and refuses a
//! drive whose units are not the cell's, naming what it reports:
//!
//! - position encoder resolution (0x608F): encoder increments per motor revolutions; must
//!   be the cell's `increments_per_rev` per revolution.
//! - the position factor, increments per position unit: encoder resolution x gear ratio
//!   (0x6091: motor revolutions per shaft revolutions) / feed constant (0x6092: feed per
//!   shaft revolutions); must be 1 (positions in increments). A drive with a gear ratio
//!   but no feed constant must have 1:1: the cell's `gear_ratio` is nerve's only gear.
//! - SI unit position (0x60A8) and SI unit velocity (0x60A9), UNSIGNED32 in CiA 303-2's
//!   encoding: bits 31-24 a power of ten (signed), 23-16 the unit, 15-8 the time unit it
//!   is per. Position must be increments (0x00B50000), velocity increments per second
//!   (0x00B50300); 0 (nothing stated) is taken as the drive saying nothing.
//!
//! An object the drive does not have is not checked (start notes it). The arithmetic is
//! exact (u128): a factor is 1 or it is not.

use std::fmt;

/// CiA 303-2 unit codes (bits 23-16 of an SI unit object; bits 15-8 for the time unit).
pub mod unit_code {
    pub const NONE: u8 = 0x00;
    pub const METRE: u8 = 0x01;
    pub const SECOND: u8 = 0x03;
    pub const RADIAN: u8 = 0x10;
    pub const DEGREE: u8 = 0x41;
    pub const MINUTE: u8 = 0x47;
    pub const HOUR: u8 = 0x48;
    pub const REVOLUTION: u8 = 0xB4;
    pub const INCREMENT: u8 = 0xB5;
}

/// The SI unit position nerve reads positions in: increments.
pub const SI_POSITION_INCREMENTS: u32 = (unit_code::INCREMENT as u32) << 16;
/// The SI unit velocity nerve reads velocities in: increments per second.
pub const SI_VELOCITY_INCREMENTS_PER_S: u32 =
    SI_POSITION_INCREMENTS | (unit_code::SECOND as u32) << 8;
/// Revolutions per minute, as many drives ship 0x60A9.
pub const SI_VELOCITY_RPM: u32 =
    (unit_code::REVOLUTION as u32) << 16 | (unit_code::MINUTE as u32) << 8;

/// An SI unit object's value, decoded for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SiUnit(pub u32);

impl SiUnit {
    pub fn exponent(self) -> i8 {
        (self.0 >> 24) as u8 as i8
    }
    pub fn unit(self) -> u8 {
        (self.0 >> 16) as u8
    }
    pub fn per(self) -> u8 {
        (self.0 >> 8) as u8
    }
}

fn unit_name(code: u8) -> Option<&'static str> {
    use unit_code::*;
    Some(match code {
        METRE => "m",
        SECOND => "s",
        RADIAN => "rad",
        DEGREE => "degree",
        MINUTE => "min",
        HOUR => "h",
        REVOLUTION => "rev",
        INCREMENT => "increments",
        _ => return None,
    })
}

impl fmt::Display for SiUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.exponent() != 0 {
            write!(f, "10^{} ", self.exponent())?;
        }
        match unit_name(self.unit()) {
            Some(name) => f.write_str(name)?,
            None if self.unit() == unit_code::NONE => f.write_str("(no unit)")?,
            None => write!(f, "unit {:#04x}", self.unit())?,
        }
        match (self.per(), unit_name(self.per())) {
            (unit_code::NONE, _) => Ok(()),
            (_, Some(name)) => write!(f, "/{name}"),
            (code, None) => write!(f, "/unit {code:#04x}"),
        }
    }
}

/// The factor group as a drive's set-up read it; `None` where the drive has no such object.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FactorGroup {
    /// 0x608F:01, :02: encoder increments per motor revolutions.
    pub encoder: [Option<u32>; 2],
    /// 0x6091:01, :02: motor revolutions per shaft revolutions.
    pub gear: [Option<u32>; 2],
    /// 0x6092:01, :02: feed per shaft revolutions.
    pub feed: [Option<u32>; 2],
    /// 0x60A8.
    pub si_position: Option<u32>,
    /// 0x60A9.
    pub si_velocity: Option<u32>,
}

/// A pair both of whose values the drive has.
fn pair(p: [Option<u32>; 2]) -> Option<(u32, u32)> {
    Some((p[0]?, p[1]?))
}

/// How a drive's units differ from the cell's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum UnitsMismatch {
    #[error(
        "position encoder resolution (0x608F) is {increments} increments per {revolutions} \
         motor revolution(s); the cell declares increments_per_rev = {expected}"
    )]
    EncoderResolution {
        increments: u32,
        revolutions: u32,
        expected: u32,
    },
    #[error("{object} is {a}:{b}: no ratio (a zero), so no position unit")]
    ZeroRatio {
        object: &'static str,
        a: u32,
        b: u32,
    },
    #[error(
        "gear ratio (0x6091) is {motor}:{shaft} and there is no feed constant (0x6092): \
         the drive would scale positions by its gear, and the cell's gear_ratio is nerve's \
         only gear; set 0x6091 to 1:1"
    )]
    GearWithoutFeed { motor: u32, shaft: u32 },
    #[error(
        "position factor is {numerator}/{denominator} increments per position unit \
         (0x608F {}/{} x 0x6091 {}/{} / 0x6092 {}/{}): position actual (0x6064) would not be \
         in increments; set the feed constant to the increments per shaft revolution \
         ({numerator_feed}/{denominator_feed}) or the gear and feed to 1:1",
        .encoder.0, .encoder.1, .gear.0, .gear.1, .feed.0, .feed.1
    )]
    PositionFactor {
        numerator: u128,
        denominator: u128,
        encoder: (u32, u32),
        gear: (u32, u32),
        feed: (u32, u32),
        numerator_feed: u128,
        denominator_feed: u128,
    },
    #[error(
        "SI unit position (0x60A8) is {} ({:#010x}): the cell reads position actual (0x6064) \
         in encoder increments ({SI_POSITION_INCREMENTS:#010x})",
        SiUnit(*.0), .0
    )]
    PositionUnit(u32),
    #[error(
        "SI unit velocity (0x60A9) is {} ({:#010x}): the cell reads velocity actual (0x606C) \
         in increments/s ({SI_VELOCITY_INCREMENTS_PER_S:#010x})",
        SiUnit(*.0), .0
    )]
    VelocityUnit(u32),
}

fn gcd(mut a: u128, mut b: u128) -> u128 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

impl FactorGroup {
    /// The drive's units held against a cell that declares `increments_per_rev`.
    pub fn judge(&self, increments_per_rev: u32) -> Result<(), UnitsMismatch> {
        let encoder = match pair(self.encoder) {
            Some((increments, revolutions)) => {
                if revolutions == 0
                    || u64::from(increments)
                        != u64::from(increments_per_rev) * u64::from(revolutions)
                {
                    return Err(UnitsMismatch::EncoderResolution {
                        increments,
                        revolutions,
                        expected: increments_per_rev,
                    });
                }
                (increments, revolutions)
            }
            None => (increments_per_rev, 1),
        };
        let gear = pair(self.gear);
        for (object, pair) in [
            ("gear ratio (0x6091)", gear),
            ("feed constant (0x6092)", pair(self.feed)),
        ] {
            if let Some((a, b)) = pair
                && (a == 0 || b == 0)
            {
                return Err(UnitsMismatch::ZeroRatio { object, a, b });
            }
        }
        match (gear, pair(self.feed)) {
            (Some((motor, shaft)), None) if motor != shaft => {
                return Err(UnitsMismatch::GearWithoutFeed { motor, shaft });
            }
            (gear, Some(feed)) => {
                let gear = gear.unwrap_or((1, 1));
                let numerator = u128::from(encoder.0) * u128::from(gear.0) * u128::from(feed.1);
                let denominator = u128::from(encoder.1) * u128::from(gear.1) * u128::from(feed.0);
                if numerator != denominator {
                    let g = gcd(numerator, denominator).max(1);
                    // The feed that would make it 1: increments per shaft revolution.
                    let (fe, fs) = (
                        u128::from(encoder.0) * u128::from(gear.0),
                        u128::from(encoder.1) * u128::from(gear.1),
                    );
                    let h = gcd(fe, fs).max(1);
                    return Err(UnitsMismatch::PositionFactor {
                        numerator: numerator / g,
                        denominator: denominator / g,
                        encoder,
                        gear,
                        feed,
                        numerator_feed: fe / h,
                        denominator_feed: fs / h,
                    });
                }
            }
            _ => {}
        }
        if let Some(u) = self.si_position
            && u != 0
            && u != SI_POSITION_INCREMENTS
        {
            return Err(UnitsMismatch::PositionUnit(u));
        }
        if let Some(u) = self.si_velocity
            && u != 0
            && u != SI_VELOCITY_INCREMENTS_PER_S
        {
            return Err(UnitsMismatch::VelocityUnit(u));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INC: u32 = 1 << 17;

    fn group() -> FactorGroup {
        FactorGroup {
            encoder: [Some(INC), Some(1)],
            gear: [Some(1), Some(1)],
            feed: [Some(INC), Some(1)],
            si_position: Some(SI_POSITION_INCREMENTS),
            si_velocity: Some(SI_VELOCITY_INCREMENTS_PER_S),
        }
    }

    #[test]
    fn si_units_print_as_a_data_sheet_writes_them() {
        assert_eq!(SiUnit(SI_POSITION_INCREMENTS).to_string(), "increments");
        assert_eq!(
            SiUnit(SI_VELOCITY_INCREMENTS_PER_S).to_string(),
            "increments/s"
        );
        assert_eq!(SiUnit(SI_VELOCITY_RPM).to_string(), "rev/min");
        // 0.1 degree (a shipped default of some drives), micro-revolutions per second.
        assert_eq!(SiUnit(0xFF41_0000).to_string(), "10^-1 degree");
        assert_eq!(SiUnit(0xFAB4_0300).to_string(), "10^-6 rev/s");
        assert_eq!(SiUnit(0x00C7_0300).to_string(), "unit 0xc7/s");
    }

    #[test]
    fn a_drive_in_increments_passes_whatever_it_lacks() {
        assert_eq!(group().judge(INC), Ok(()));
        assert_eq!(FactorGroup::default().judge(INC), Ok(()));
        // Two encoder increments per two revolutions, a gear of 10:1 with a feed of ten
        // revolutions' increments: still increments.
        let g = FactorGroup {
            encoder: [Some(2 * INC), Some(2)],
            gear: [Some(10), Some(1)],
            feed: [Some(10 * INC), Some(1)],
            ..group()
        };
        assert_eq!(g.judge(INC), Ok(()));
        // A feed constant without a gear ratio: the encoder's increments per revolution.
        let g = FactorGroup {
            gear: [None, None],
            ..group()
        };
        assert_eq!(g.judge(INC), Ok(()));
        // SI units the drive leaves at 0 say nothing.
        let g = FactorGroup {
            si_position: Some(0),
            si_velocity: Some(0),
            ..group()
        };
        assert_eq!(g.judge(INC), Ok(()));
    }

    #[test]
    fn each_kind_of_other_unit_is_refused_naming_it() {
        let g = FactorGroup {
            encoder: [Some(1 << 16), Some(1)],
            ..group()
        };
        assert_eq!(
            g.judge(INC).unwrap_err().to_string(),
            "position encoder resolution (0x608F) is 65536 increments per 1 motor \
             revolution(s); the cell declares increments_per_rev = 131072"
        );
        let g = FactorGroup {
            gear: [Some(100), Some(1)],
            feed: [None, None],
            ..group()
        };
        assert!(
            g.judge(INC)
                .unwrap_err()
                .to_string()
                .starts_with("gear ratio (0x6091) is 100:1 and there is no feed constant"),
        );
        // The drive applies a 100:1 gear but its feed is one motor revolution's increments:
        // a position unit of 1/100 increment.
        let g = FactorGroup {
            gear: [Some(100), Some(1)],
            ..group()
        };
        assert_eq!(
            g.judge(INC).unwrap_err().to_string(),
            "position factor is 100/1 increments per position unit (0x608F 131072/1 x 0x6091 \
             100/1 / 0x6092 131072/1): position actual (0x6064) would not be in increments; \
             set the feed constant to the increments per shaft revolution (13107200/1) or the \
             gear and feed to 1:1"
        );
        // Feed 360 per revolution: positions in degrees.
        let g = FactorGroup {
            feed: [Some(360), Some(1)],
            ..group()
        };
        assert!(matches!(
            g.judge(INC),
            Err(UnitsMismatch::PositionFactor {
                numerator: 16384,
                denominator: 45,
                ..
            })
        ));
        let g = FactorGroup {
            si_position: Some(0xFF41_0000),
            ..group()
        };
        assert_eq!(
            g.judge(INC).unwrap_err().to_string(),
            "SI unit position (0x60A8) is 10^-1 degree (0xff410000): the cell reads position \
             actual (0x6064) in encoder increments (0x00b50000)"
        );
        let g = FactorGroup {
            si_velocity: Some(SI_VELOCITY_RPM),
            ..group()
        };
        assert_eq!(
            g.judge(INC).unwrap_err().to_string(),
            "SI unit velocity (0x60A9) is rev/min (0x00b44700): the cell reads velocity \
             actual (0x606C) in increments/s (0x00b50300)"
        );
        // A zero in a ratio is no ratio.
        let g = FactorGroup {
            gear: [Some(0), Some(0)],
            feed: [None, None],
            ..group()
        };
        assert_eq!(
            g.judge(INC).unwrap_err().to_string(),
            "gear ratio (0x6091) is 0:0: no ratio (a zero), so no position unit"
        );
        let g = FactorGroup {
            feed: [Some(0), Some(0)],
            ..group()
        };
        assert!(matches!(g.judge(INC), Err(UnitsMismatch::ZeroRatio { .. })));
        // Zero revolutions is no resolution at all.
        let g = FactorGroup {
            encoder: [Some(INC), Some(0)],
            ..group()
        };
        assert!(matches!(
            g.judge(INC),
            Err(UnitsMismatch::EncoderResolution { revolutions: 0, .. })
        ));
    }
}
