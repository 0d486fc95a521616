//! The reference every controller tracks, and the commands that change it.
//!
//! nerve's controllers never see a jump: every reference (position, velocity and
//! acceleration in the controller's space) comes out of one online, jerk-limited generator,
//! Ruckig (through rsruckig), within per-axis limits (`[motion]`). [`Motion`] is that
//! generator as a state machine over ticks:
//!
//! - **Safe start.** At the first state it takes the measured position and velocity as its
//!   own and approaches the cell's trajectory, arriving on it with the trajectory's own
//!   velocity and acceleration; the trajectory's clock starts when the approach ends. A cell
//!   without a trajectory comes to rest where it stands. `start = "step"` keeps the paper's
//!   experiment (the trajectory from t = 0 wherever the arm is).
//! - **Commands.** A move, waypoints, a servo stream, the trajectory again, a hold: each
//!   starts from the reference where it is, so position, velocity and acceleration stay
//!   continuous whatever a client sends and whenever. A servo stream's targets, carried on
//!   along their path to the tick they start at, are met a lookahead on by a quintic
//!   (linear in its ends, so targets that disagree slightly make a slight correction;
//!   Ruckig's bang-bang profiles turn that into a limit cycle), checked against the limits.
//! - **Determinism.** The reference at tick k is a function of k and of the commands and
//!   their ticks alone (segments are calculated once and sampled in closed form), so the
//!   supervisor, replaying the controller's commands, computes the same reference bit for
//!   bit and checks tracking against it, and a run offline equals the same run in lockstep.
//!
//! [`Validator`] stands between clients and the generator: a request in joint or task space
//! becomes a [`Command`] in the controller's space, or a [`Refusal`] with its reason and
//! numbers (wrong dimension, non-finite, outside the joint limits, out of reach, ...).
//! [`trajectory_problems`] checks at load that an approached trajectory stays within the
//! limits.
//!
//! Nothing here allocates after construction, logs, or reads a clock: the same objects run on
//! the controller's loop thread, in the supervisor and offline.

mod command;
mod limits;
mod motion;
mod planner;
mod quintic;
mod script;
mod space;
mod validator;

pub use command::{
    Command, CommandKind, MAX_WAYPOINTS, Point, Reason, Refusal, Request, RequestSpace,
};
pub use limits::{Limits, Scaling};
pub use motion::{Motion, MotionStatus, Phase, trajectory_problems};
pub use planner::{CannotPlan, Planner, State};
pub use script::{Scripted, problems, script};
pub use space::SpaceMap;
pub use validator::{Validator, inverse_kinematics};
