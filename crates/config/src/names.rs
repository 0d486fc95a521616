//! The one place where each of the config's enums gets its name: the string the file uses
//! (serde's snake_case), printed in summaries, tables and command lines, and parsed back.

use std::fmt;
use std::str::FromStr;

use crate::schema::*;

/// A name that is not one of an enum's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownName {
    pub what: &'static str,
    pub got: String,
    pub expected: Vec<&'static str>,
}

impl fmt::Display for UnknownName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown {} {:?}, expected one of {}",
            self.what,
            self.got,
            self.expected.join(", ")
        )
    }
}

impl std::error::Error for UnknownName {}

macro_rules! named {
    ($($ty:ident ($what:literal) { $($variant:ident => $name:literal),+ $(,)? })+) => {$(
        impl $ty {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$ty] = &[$($ty::$variant),+];

            /// The name the config file uses.
            pub const fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl FromStr for $ty {
            type Err = UnknownName;

            fn from_str(s: &str) -> Result<Self, UnknownName> {
                Self::ALL
                    .iter()
                    .copied()
                    .find(|v| v.name() == s)
                    .ok_or_else(|| UnknownName {
                        what: $what,
                        got: s.to_owned(),
                        expected: Self::ALL.iter().map(|v| v.name()).collect(),
                    })
            }
        }
    )+};
}

named! {
    RobotModel ("robot model") { TwoLink => "two_link", PlanarChain => "planar_chain", Urdf => "urdf" }
    LinkShapeConfig ("link shape") { PointMass => "point_mass", Uniform => "uniform" }
    AdapterKind ("plant adapter") { Sim => "sim", Cia402 => "cia402" }
    BusKind ("bus") { Socketcan => "socketcan", UdpMulticast => "udp_multicast" }
    DisturbanceKind ("disturbance kind") { Constant => "constant", Step => "step", Sine => "sine" }
    ControllerKind ("controller kind") {
        Rbf => "rbf",
        Pd => "pd",
        PdGravity => "pd_gravity",
        ComputedTorque => "computed_torque",
    }
    Space ("space") { Task => "task", Joint => "joint" }
    RobustKind ("robust term") { None => "none", Sign => "sign", BoundaryLayer => "boundary_layer" }
    NetworkInputs ("network inputs") { Task => "task", Joint => "joint" }
    TrajectoryKind ("trajectory kind") {
        Hold => "hold",
        Circle => "circle",
        JointSine => "joint_sine",
        MinJerk => "min_jerk",
    }
    LoopMode ("loop mode") { Realtime => "realtime", Lockstep => "lockstep" }
    StartKind ("start") { Approach => "approach", Step => "step" }
    InitialGravity ("initial gravity") { Nominal => "nominal", Zero => "zero" }
    ScriptKind ("script command kind") {
        Move => "move",
        Waypoints => "waypoints",
        Hold => "hold",
        Trajectory => "trajectory",
    }
    WaitKind ("wait") { Sleep => "sleep", Spin => "spin", Event => "event" }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    /// Each name must be the one serde reads from the file, or the two would drift apart.
    fn round_trips<T>(all: &[T])
    where
        T: Copy + PartialEq + fmt::Debug + fmt::Display + FromStr + for<'de> Deserialize<'de>,
        <T as FromStr>::Err: fmt::Debug,
    {
        #[derive(Deserialize)]
        struct One<T> {
            v: T,
        }
        for &v in all {
            let name = v.to_string();
            let parsed: One<T> = toml::from_str(&format!("v = \"{name}\"")).unwrap();
            assert_eq!(parsed.v, v, "serde reads {name:?} as another variant");
            assert_eq!(name.parse::<T>().unwrap(), v);
        }
    }

    #[test]
    fn every_name_is_the_one_the_file_uses() {
        round_trips(RobotModel::ALL);
        round_trips(LinkShapeConfig::ALL);
        round_trips(AdapterKind::ALL);
        round_trips(BusKind::ALL);
        round_trips(DisturbanceKind::ALL);
        round_trips(ControllerKind::ALL);
        round_trips(Space::ALL);
        round_trips(RobustKind::ALL);
        round_trips(NetworkInputs::ALL);
        round_trips(TrajectoryKind::ALL);
        round_trips(LoopMode::ALL);
        round_trips(StartKind::ALL);
        round_trips(InitialGravity::ALL);
        round_trips(ScriptKind::ALL);
        round_trips(WaitKind::ALL);
    }

    #[test]
    fn an_unknown_name_lists_the_known_ones() {
        let e = "lockstp".parse::<LoopMode>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown loop mode \"lockstp\", expected one of realtime, lockstep"
        );
    }
}
