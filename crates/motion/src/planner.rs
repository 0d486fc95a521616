//! Ruckig behind two calls: plan a segment from a state, sample it at a time.
//!
//! rsruckig (a Rust port of Ruckig) computes the time-optimal jerk-limited motion from a
//! kinematic state to a target state per axis, all axes synchronised to finish together.
//! Each segment is calculated once, when a command or a phase change asks for it, and then
//! sampled in closed form at the tick's time (never stepped, so a process that joins late or
//! skips ticks samples exactly what the others do). Planning writes into a spare trajectory
//! and swaps only on success: a refused plan leaves the running segment untouched.
//!
//! Stops (`plan_stop`) use Ruckig's velocity interface with each axis braking on its own
//! (no synchronisation): time-optimal per axis, and the variant whose profiles hold the jerk
//! limit in rsruckig 3.0.1 (its time-synchronised velocity profiles can exceed it; the
//! crate's tests check every stop against the limits). Neither calculate nor at_time
//! allocates on success; Ruckig's error paths do (they format a message), so every input is
//! checked here first against what Ruckig would refuse.

use nerve_model::MAX_JOINTS;
use rsruckig::error::RuckigError;
use rsruckig::prelude::*;

use crate::command::Point;
use crate::limits::Limits;

/// Ruckig's error messages are dropped unread: the inputs were checked before (and a
/// calculation that fails anyway is refused as `cannot_plan`).
struct Quiet;

impl RuckigErrorHandler for Quiet {
    fn handle_validation_error(_: &str) -> Result<(), RuckigError> {
        Err(RuckigError::ValidationError(String::new()))
    }
    fn handle_calculator_error(_: &str) -> Result<(), RuckigError> {
        Err(RuckigError::CalculatorError(String::new()))
    }
}

/// Position, velocity and acceleration of every axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub p: Point,
    pub v: Point,
    pub a: Point,
}

impl State {
    pub const ZERO: State = State {
        p: [0.0; MAX_JOINTS],
        v: [0.0; MAX_JOINTS],
        a: [0.0; MAX_JOINTS],
    };

    /// At rest at `p`.
    pub fn at_rest(p: Point) -> Self {
        Self { p, ..Self::ZERO }
    }
}

/// Why a plan was not made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CannotPlan;

type Buf = DataArrayOrVec<f64, MAX_JOINTS>;

pub struct Planner {
    dim: usize,
    otg: Ruckig<MAX_JOINTS, Quiet>,
    input: InputParameter<MAX_JOINTS>,
    active: Trajectory<MAX_JOINTS>,
    spare: Trajectory<MAX_JOINTS>,
    p: Buf,
    v: Buf,
    a: Buf,
}

impl std::fmt::Debug for Planner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner")
            .field("dim", &self.dim)
            .field("duration", &self.active.get_duration())
            .finish()
    }
}

impl Planner {
    /// A planner for `dim` axes (the rest disabled); its first segment is "at rest at 0".
    pub fn new(dim: usize, rate_hz: f64) -> Self {
        assert!((1..=MAX_JOINTS).contains(&dim), "1 to {MAX_JOINTS} axes");
        let mut input = InputParameter::new(None);
        for i in 0..MAX_JOINTS {
            input.enabled[i] = i < dim;
            // Disabled axes are validated too: give them limits Ruckig accepts.
            input.max_velocity[i] = 1.0;
            input.max_acceleration[i] = 1.0;
            input.max_jerk[i] = 1.0;
        }
        let mut planner = Self {
            dim,
            otg: Ruckig::new(None, 1.0 / rate_hz),
            input,
            active: Trajectory::new(None),
            spare: Trajectory::new(None),
            p: Buf::new(None, 0.0),
            v: Buf::new(None, 0.0),
            a: Buf::new(None, 0.0),
        };
        planner
            .plan_to(&State::ZERO, &State::ZERO, &planner_limits(dim))
            .expect("a plan from rest to the same rest");
        planner
    }

    /// The time-optimal motion from `from` to `to` (position, velocity and acceleration)
    /// within `limits`, all axes arriving together. On success it becomes the active segment
    /// and its duration is returned; otherwise nothing changes.
    pub fn plan_to(
        &mut self,
        from: &State,
        to: &State,
        limits: &Limits,
    ) -> Result<f64, CannotPlan> {
        self.plan(from, to, limits, Synchronization::Time)
    }

    /// As [`Planner::plan_to`], each axis arriving as soon as it can (a servo target the
    /// quintic cannot reach within the limits: no axis waits for another).
    pub fn plan_each_to(
        &mut self,
        from: &State,
        to: &State,
        limits: &Limits,
    ) -> Result<f64, CannotPlan> {
        self.plan(from, to, limits, Synchronization::None)
    }

    fn plan(
        &mut self,
        from: &State,
        to: &State,
        limits: &Limits,
        synchronization: Synchronization,
    ) -> Result<f64, CannotPlan> {
        for i in 0..self.dim {
            let (v_max, a_max, j_max) =
                (limits.velocity[i], limits.acceleration[i], limits.jerk[i]);
            let (vf, af) = (to.v[i], to.a[i]);
            // What Ruckig refuses in a target (its error path allocates): a velocity or
            // acceleration beyond the limits, or one that must overshoot the velocity limit
            // while its acceleration decays.
            let finite = [from.p[i], from.v[i], from.a[i], to.p[i], vf, af]
                .iter()
                .all(|x| x.is_finite());
            let decay = af * af / (2.0 * j_max);
            if !(finite && v_max > 0.0 && a_max > 0.0 && j_max > 0.0)
                || vf.abs() > v_max
                || af.abs() > a_max
                || (af < 0.0 && vf + decay > v_max)
                || (af > 0.0 && vf - decay < -v_max)
            {
                return Err(CannotPlan);
            }
        }
        self.input.control_interface = ControlInterface::Position;
        self.input.synchronization = synchronization;
        self.set(from, limits);
        for i in 0..self.dim {
            self.input.target_position[i] = to.p[i];
            self.input.target_velocity[i] = to.v[i];
            self.input.target_acceleration[i] = to.a[i];
        }
        self.calculate()
    }

    /// The time-optimal stop from `from` within `limits`: every axis to zero velocity and
    /// acceleration, each as fast as it can.
    pub fn plan_stop(&mut self, from: &State, limits: &Limits) -> Result<f64, CannotPlan> {
        for i in 0..self.dim {
            let finite = [from.p[i], from.v[i], from.a[i]]
                .iter()
                .all(|x| x.is_finite());
            if !(finite && limits.acceleration[i] > 0.0 && limits.jerk[i] > 0.0) {
                return Err(CannotPlan);
            }
        }
        self.input.control_interface = ControlInterface::Velocity;
        self.input.synchronization = Synchronization::None;
        self.set(from, limits);
        for i in 0..self.dim {
            self.input.target_position[i] = from.p[i];
            self.input.target_velocity[i] = 0.0;
            self.input.target_acceleration[i] = 0.0;
        }
        self.calculate()
    }

    fn set(&mut self, from: &State, limits: &Limits) {
        for i in 0..self.dim {
            self.input.current_position[i] = from.p[i];
            self.input.current_velocity[i] = from.v[i];
            self.input.current_acceleration[i] = from.a[i];
            self.input.max_velocity[i] = limits.velocity[i];
            self.input.max_acceleration[i] = limits.acceleration[i];
            self.input.max_jerk[i] = limits.jerk[i];
        }
    }

    fn calculate(&mut self) -> Result<f64, CannotPlan> {
        match self.otg.calculate(&self.input, &mut self.spare) {
            Ok(RuckigResult::Working | RuckigResult::Finished) => {
                std::mem::swap(&mut self.active, &mut self.spare);
                Ok(self.active.get_duration())
            }
            _ => Err(CannotPlan),
        }
    }

    /// The active segment at `t` s from its start (clamped to it: past its end it stays at
    /// its final state).
    pub fn sample(&mut self, t: f64, out: &mut State) {
        let t = t.clamp(0.0, self.active.get_duration());
        self.active.at_time(
            t,
            &mut Some(&mut self.p),
            &mut Some(&mut self.v),
            &mut Some(&mut self.a),
            &mut None,
            &mut None,
        );
        for i in 0..self.dim {
            out.p[i] = self.p[i];
            out.v[i] = self.v[i];
            out.a[i] = self.a[i];
        }
    }
}

/// Limits for the planner's first, empty segment.
fn planner_limits(dim: usize) -> Limits {
    Limits {
        dim,
        velocity: [1.0; MAX_JOINTS],
        acceleration: [1.0; MAX_JOINTS],
        jerk: [1.0; MAX_JOINTS],
    }
}
