//! What a motion can be asked to do, and every reason a request is refused.
//!
//! A [`Command`] is in the controller's space, fixed-size and `Copy`: it crosses from the
//! command side to the loop thread through a lock-free queue and from the controller to the
//! supervisor in a sample, with no allocation anywhere. Clients speak [`Request`]s, in joint
//! or task space; [`crate::Validator`] turns a request into a command or a [`Refusal`].

use std::fmt;

use nerve_model::MAX_JOINTS;

use crate::limits::Scaling;

/// The most waypoints one command carries.
pub const MAX_WAYPOINTS: usize = nerve_config::MAX_WAYPOINTS;

/// A point in the controller's space (the first `dim` values count).
pub type Point = [f64; MAX_JOINTS];

/// A motion the generator can be given, in the controller's space.
// Waypoints make it 1 KiB: fixed-size and `Copy` on purpose, since it crosses a lock-free
// queue to the loop thread and a sample to the supervisor (a box would allocate).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// To `target`, arriving at rest.
    Move { target: Point, scaling: Scaling },
    /// Through `points[..count]` in turn, at rest at each.
    Waypoints {
        points: [Point; MAX_WAYPOINTS],
        count: usize,
        scaling: Scaling,
    },
    /// The newest target of a stream at the tick it starts, with its path's `velocity` and
    /// `acceleration` (zero unless the client gives them): the reference meets the path
    /// where they carry it `commands.servo_lookahead_ms` on; after that it goes on as it
    /// arrived for `commands.servo_max_age_ms`, then comes to rest.
    Servo {
        target: Point,
        velocity: Point,
        acceleration: Point,
    },
    /// The cell's own trajectory, approached from where the reference is.
    Trajectory { scaling: Scaling },
    /// Decelerate within the limits and stay.
    Hold,
}

/// The kinds of requests, with their wire codes (never reuse one).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// Take control (the first thing a commanding client sends).
    Claim = 1,
    /// Give control back: the cell holds.
    Release = 2,
    /// Keep control without commanding.
    KeepAlive = 3,
    Move = 4,
    Waypoints = 5,
    Servo = 6,
    Trajectory = 7,
    Hold = 8,
}

impl CommandKind {
    pub const ALL: [CommandKind; 8] = [
        CommandKind::Claim,
        CommandKind::Release,
        CommandKind::KeepAlive,
        CommandKind::Move,
        CommandKind::Waypoints,
        CommandKind::Servo,
        CommandKind::Trajectory,
        CommandKind::Hold,
    ];

    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.code() == code)
    }

    pub fn name(self) -> &'static str {
        match self {
            CommandKind::Claim => "claim",
            CommandKind::Release => "release",
            CommandKind::KeepAlive => "keep_alive",
            CommandKind::Move => "move",
            CommandKind::Waypoints => "waypoints",
            CommandKind::Servo => "servo",
            CommandKind::Trajectory => "trajectory",
            CommandKind::Hold => "hold",
        }
    }

    /// Whether the kind moves the arm (the others are about control).
    pub fn is_motion(self) -> bool {
        !matches!(
            self,
            CommandKind::Claim | CommandKind::Release | CommandKind::KeepAlive
        )
    }
}

impl Command {
    pub fn kind(&self) -> CommandKind {
        match self {
            Command::Move { .. } => CommandKind::Move,
            Command::Waypoints { .. } => CommandKind::Waypoints,
            Command::Servo { .. } => CommandKind::Servo,
            Command::Trajectory { .. } => CommandKind::Trajectory,
            Command::Hold => CommandKind::Hold,
        }
    }

    /// A servo target carried `dt` s along its path (at its acceleration: position,
    /// velocity; the acceleration stays): where the client's path is `dt` after the target
    /// was taken. The controller carries each target from when its client sent it to the
    /// tick it starts at, so targets that arrive early or late by a few milliseconds still
    /// lie on one path. Any other command is returned as it is.
    pub fn carried_on(&self, dt: f64) -> Command {
        match *self {
            Command::Servo {
                mut target,
                mut velocity,
                acceleration,
            } => {
                carry(&mut target, &mut velocity, &acceleration, dt);
                Command::Servo {
                    target,
                    velocity,
                    acceleration,
                }
            }
            other => other,
        }
    }
}

/// Position `p` and velocity `v` carried `dt` s on at the constant acceleration `a`.
pub(crate) fn carry(p: &mut Point, v: &mut Point, a: &Point, dt: f64) {
    for i in 0..MAX_JOINTS {
        p[i] += (v[i] + 0.5 * a[i] * dt) * dt;
        v[i] += a[i] * dt;
    }
}

/// The space a request's values are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestSpace {
    /// Joint angles, rad (one per joint).
    Joint,
    /// The planar end-effector position, m (x, y).
    Task,
}

/// A client's motion request, before validation: values as the client sent them.
#[derive(Debug, Clone, Copy)]
pub struct Request<'a> {
    pub kind: CommandKind,
    pub space: RequestSpace,
    /// Values per point (the client's idea of the dimension).
    pub count: usize,
    /// `points` x `count` values, point after point (one point for move and servo).
    pub values: &'a [f64],
    /// Servo: the velocity and acceleration to arrive with (`count` values each), if the
    /// client gives them.
    pub velocity: Option<&'a [f64]>,
    pub acceleration: Option<&'a [f64]>,
    pub scaling: Scaling,
}

/// Why a request was refused: the facts (`Copy`), turned into text by [`Refusal::describe`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refusal {
    pub reason: Reason,
    /// The axis, joint or waypoint the reason concerns (from 0), if any.
    pub index: u32,
    /// The offending value and its bound, where there are numbers.
    pub value: f64,
    pub bound: f64,
}

/// The [`Refusal::index`] of an [`Reason::Unsupported`] refusal of a servo target whose
/// velocity or acceleration is in another space than the cell's.
pub const UNSUPPORTED_DERIVATIVE_SPACE: usize = 1;

/// Every reason a request is refused, with its wire code (never reuse one).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// The sender does not hold control.
    NotOwner = 1,
    /// Another client holds control (the reply names it).
    HeldByOther = 2,
    /// `value` values per point where the space has `bound`.
    WrongDimension = 3,
    /// A NaN or an infinity at `index`.
    NonFinite = 4,
    /// Joint `index` at `value`, outside its limit `bound` (the nearer end).
    OutsideJointLimits = 5,
    /// A task target at `value` m from the base, outside the reachable `bound`.
    Unreachable = 6,
    /// A scaling of `value`, outside (0, 1].
    BadScaling = 7,
    /// A task-space target for an arm whose task space nerve cannot invert (more than two
    /// joints in joint space); or, with index [`UNSUPPORTED_DERIVATIVE_SPACE`], a servo
    /// target's velocity or acceleration given in another space than the cell's.
    Unsupported = 8,
    /// `value` waypoints, more than `bound`.
    TooManyPoints = 9,
    /// A waypoint command without a point.
    NoPoints = 10,
    /// A servo velocity of `value` on axis `index` beyond the limit `bound`.
    VelocityOutsideLimits = 11,
    /// The generator found no motion within the limits from the current state.
    CannotPlan = 12,
    /// A servo target `value` ms old when it reached the loop, older than `bound`.
    Stale = 13,
    /// The loop's queue was full (a client sending faster than the loop takes commands).
    Busy = 14,
    /// The cell is ending or in a safe stop: it takes no more motions.
    Stopped = 15,
    /// A scheduled command for tick `value` reached the loop at tick `bound`.
    Late = 16,
    /// A kind code this build does not know.
    UnknownKind = 17,
    /// A trajectory command on a cell without a trajectory.
    NoTrajectory = 18,
    /// The cell serves `bound` clients at once, all taken.
    TooManyClients = 19,
    /// A servo acceleration of `value` on axis `index` beyond the limit `bound`.
    AccelerationOutsideLimits = 20,
    /// A hold (the client's, a release's, a lost client's) came after it was queued.
    Superseded = 21,
}

impl Reason {
    pub const ALL: [Reason; 21] = [
        Reason::NotOwner,
        Reason::HeldByOther,
        Reason::WrongDimension,
        Reason::NonFinite,
        Reason::OutsideJointLimits,
        Reason::Unreachable,
        Reason::BadScaling,
        Reason::Unsupported,
        Reason::TooManyPoints,
        Reason::NoPoints,
        Reason::VelocityOutsideLimits,
        Reason::CannotPlan,
        Reason::Stale,
        Reason::Busy,
        Reason::Stopped,
        Reason::Late,
        Reason::UnknownKind,
        Reason::NoTrajectory,
        Reason::TooManyClients,
        Reason::AccelerationOutsideLimits,
        Reason::Superseded,
    ];

    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.code() == code)
    }

    pub fn name(self) -> &'static str {
        match self {
            Reason::NotOwner => "not_owner",
            Reason::HeldByOther => "held_by_other",
            Reason::WrongDimension => "wrong_dimension",
            Reason::NonFinite => "non_finite",
            Reason::OutsideJointLimits => "outside_joint_limits",
            Reason::Unreachable => "unreachable",
            Reason::BadScaling => "bad_scaling",
            Reason::Unsupported => "unsupported",
            Reason::TooManyPoints => "too_many_points",
            Reason::NoPoints => "no_points",
            Reason::VelocityOutsideLimits => "velocity_outside_limits",
            Reason::CannotPlan => "cannot_plan",
            Reason::Stale => "stale",
            Reason::Busy => "busy",
            Reason::Stopped => "stopped",
            Reason::Late => "late",
            Reason::UnknownKind => "unknown_kind",
            Reason::NoTrajectory => "no_trajectory",
            Reason::TooManyClients => "too_many_clients",
            Reason::AccelerationOutsideLimits => "acceleration_outside_limits",
            Reason::Superseded => "superseded",
        }
    }
}

impl Refusal {
    pub fn new(reason: Reason) -> Self {
        Self {
            reason,
            index: 0,
            value: 0.0,
            bound: 0.0,
        }
    }

    pub fn at(reason: Reason, index: usize, value: f64, bound: f64) -> Self {
        Self {
            reason,
            index: index as u32,
            value,
            bound,
        }
    }

    /// The message for a client or a log (allocates: not on the loop thread).
    pub fn describe(&self) -> String {
        let i = self.index as usize + 1;
        let (v, b) = (self.value, self.bound);
        match self.reason {
            Reason::NotOwner => "this client does not hold control: claim it first".into(),
            Reason::HeldByOther => "another client holds control".into(),
            Reason::WrongDimension => {
                format!("{v} values per point, but the space has {b}")
            }
            Reason::NonFinite => format!("value {i} is not a finite number"),
            Reason::OutsideJointLimits => {
                format!("joint {i} at {v} rad is outside its limit {b} rad (robot.joint_limits)")
            }
            Reason::Unreachable => format!(
                "the target is {v:.4} m from the base, outside the arm's reach (the nearest reachable distance is {b:.4} m)"
            ),
            Reason::BadScaling => format!("a scaling of {v} is outside (0, 1]"),
            Reason::Unsupported if self.index == UNSUPPORTED_DERIVATIVE_SPACE as u32 => {
                "a servo target's velocity and acceleration must be in the cell's own space \
                 (the status's space): give the target in that space too"
                    .into()
            }
            Reason::Unsupported => {
                "task-space targets need a task-space cell or a two-joint arm".into()
            }
            Reason::TooManyPoints => format!("{v} waypoints, at most {b}"),
            Reason::NoPoints => "a waypoint command needs at least one point".into(),
            Reason::VelocityOutsideLimits => format!(
                "a servo velocity of {v} on axis {i} is beyond {b} (motion.max_velocity, less what its acceleration adds while it coasts to the next target)"
            ),
            Reason::CannotPlan => {
                "the motion generator found no motion within the limits from here".into()
            }
            Reason::Stale => format!(
                "the servo target was {v:.1} ms old when the loop took it, older than {b} ms (commands.servo_max_age_ms)"
            ),
            Reason::Busy => "the loop's command queue is full: send slower".into(),
            Reason::Stopped => "the cell is ending or stopped: it takes no motion".into(),
            Reason::Late => format!("scheduled for tick {v}, but the loop was at tick {b}"),
            Reason::UnknownKind => format!("unknown command kind {v}"),
            Reason::NoTrajectory => "this cell has no trajectory (kind = \"hold\")".into(),
            Reason::TooManyClients => format!("the cell serves {b} clients at once, all taken"),
            Reason::AccelerationOutsideLimits => format!(
                "a servo acceleration of {v} on axis {i} is beyond the limit {b} (motion.max_acceleration)"
            ),
            Reason::Superseded => {
                "a hold came after it was queued (the client's, a release, a lost client)".into()
            }
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.reason.name(), self.describe())
    }
}

impl std::error::Error for Refusal {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_zero_is_nothing() {
        for k in CommandKind::ALL {
            assert_eq!(CommandKind::from_code(k.code()), Some(k));
        }
        for r in Reason::ALL {
            assert_eq!(Reason::from_code(r.code()), Some(r));
        }
        assert_eq!(CommandKind::from_code(0), None);
        assert_eq!(Reason::from_code(0), None);
        assert_eq!(Reason::from_code(999), None);
    }
}
