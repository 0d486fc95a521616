//! From a client's request to a command in the controller's space, or a refusal.
//!
//! Everything that can be checked without the arm's current state is checked here, before
//! anything reaches the generator: the kind, the dimension, finiteness, the scaling, every
//! target inside `robot.joint_limits`, task targets inside the arm's reach (and their joint
//! solution inside the limits), servo velocities inside `[motion]`. A joint target of a
//! task-space cell is mapped by the nominal kinematics; a task target of a two-joint arm in
//! joint space by its inverse (the elbow of `robot.q0`). No allocation: the command side
//! validates in its own thread, the offline runner in its loop.

use nalgebra::DVector;
use nerve_config::{CellConfig, Space};
use nerve_model::{MAX_JOINTS, Manipulator, Robot};

use crate::command::{
    Command, CommandKind, MAX_WAYPOINTS, Point, Reason, Refusal, Request, RequestSpace,
    UNSUPPORTED_DERIVATIVE_SPACE,
};
use crate::limits::Limits;

/// Task targets closer than this to a singular pose (|sin q2| below it: the arm stretched or
/// folded) are out of reach: the task-space map degenerates there.
const SINGULAR_SIN: f64 = 0.05;

/// The cell's rules for commands.
#[derive(Debug, Clone)]
pub struct Validator {
    space: Space,
    dim: usize,
    joints: usize,
    /// `[lower, upper]` per joint (infinite where the cell sets none).
    joint_limits: [[f64; 2]; MAX_JOINTS],
    limits: Limits,
    /// The controller's model, for the forward kinematics.
    robot: Robot,
    /// A two-joint arm's link lengths and elbow sign, for the inverse kinematics.
    two_joint: Option<(f64, f64, f64)>,
    has_trajectory: bool,
    /// How long a servo target may be carried on along its path, s.
    carried_s: f64,
    /// Scratch for the forward kinematics (sized at construction).
    q: DVector<f64>,
}

impl Validator {
    pub fn from_cell(cell: &CellConfig) -> Self {
        let n = cell.joints();
        let mut joint_limits = [[f64::NEG_INFINITY, f64::INFINITY]; MAX_JOINTS];
        if let Some(l) = &cell.robot.joint_limits {
            joint_limits[..n].copy_from_slice(l);
        }
        let length = cell
            .controller
            .nominal
            .as_ref()
            .and_then(|nom| nom.length.clone())
            .unwrap_or_else(|| cell.robot.length.clone());
        let two_joint = (n == 2).then(|| {
            let elbow = if cell.robot.q0[1] < 0.0 { -1.0 } else { 1.0 };
            (length[0], length[1], elbow)
        });
        Self {
            space: cell.controller.space,
            dim: cell.space_dim(),
            joints: n,
            joint_limits,
            limits: Limits::from_cell(cell),
            robot: cell.nominal_robot(),
            two_joint,
            has_trajectory: cell.trajectory.kind != nerve_config::TrajectoryKind::Hold,
            carried_s: (2.0 * cell.commands.servo_max_age_ms + cell.commands.servo_lookahead_ms)
                * 1e-3,
            q: DVector::zeros(n),
        }
    }

    /// Dimension of the controller's space.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The command a request stands for, or why not. `Claim`, `Release` and `KeepAlive` are
    /// not motions: they are refused with `UnknownKind` here (the command side handles them).
    pub fn validate(&mut self, r: &Request<'_>) -> Result<Command, Refusal> {
        if r.kind.is_motion() && r.kind != CommandKind::Hold && r.kind != CommandKind::Servo {
            for s in [r.scaling.velocity, r.scaling.acceleration] {
                if !(s > 0.0 && s <= 1.0) {
                    return Err(Refusal::at(Reason::BadScaling, 0, s, 1.0));
                }
            }
        }
        match r.kind {
            CommandKind::Hold => Ok(Command::Hold),
            CommandKind::Trajectory => {
                if self.has_trajectory {
                    Ok(Command::Trajectory { scaling: r.scaling })
                } else {
                    Err(Refusal::new(Reason::NoTrajectory))
                }
            }
            CommandKind::Move => {
                let target = self.point(r, 0)?;
                Ok(Command::Move {
                    target,
                    scaling: r.scaling,
                })
            }
            CommandKind::Servo => {
                let target = self.point(r, 0)?;
                let acceleration = self.derivative(r, r.acceleration)?;
                let velocity = self.derivative(r, r.velocity)?;
                for i in 0..self.dim {
                    let (a_max, v_max) = (self.limits.acceleration[i], self.limits.velocity[i]);
                    if acceleration[i].abs() > a_max {
                        return Err(Refusal::at(
                            Reason::AccelerationOutsideLimits,
                            i,
                            acceleration[i],
                            a_max,
                        ));
                    }
                    // The target is carried on at its acceleration: to the tick it starts at
                    // (up to the oldest a target may be), a lookahead further, and through
                    // the coast after it: its velocity must stay within the limit all that
                    // while.
                    let room = v_max - acceleration[i].abs() * self.carried_s;
                    if velocity[i].abs() > room {
                        return Err(Refusal::at(
                            Reason::VelocityOutsideLimits,
                            i,
                            velocity[i],
                            room,
                        ));
                    }
                }
                Ok(Command::Servo {
                    target,
                    velocity,
                    acceleration,
                })
            }
            CommandKind::Waypoints => {
                if r.count == 0 || r.values.is_empty() {
                    return Err(Refusal::new(Reason::NoPoints));
                }
                let count = r.values.len() / r.count;
                if count > MAX_WAYPOINTS {
                    return Err(Refusal::at(
                        Reason::TooManyPoints,
                        0,
                        count as f64,
                        MAX_WAYPOINTS as f64,
                    ));
                }
                let mut points = [[0.0; MAX_JOINTS]; MAX_WAYPOINTS];
                for (p, point) in points.iter_mut().enumerate().take(count) {
                    *point = self.point(r, p).map_err(|mut e| {
                        // Name the waypoint when the problem is not an axis's.
                        if matches!(e.reason, Reason::Unreachable) {
                            e.index = p as u32;
                        }
                        e
                    })?;
                }
                Ok(Command::Waypoints {
                    points,
                    count,
                    scaling: r.scaling,
                })
            }
            CommandKind::Claim | CommandKind::Release | CommandKind::KeepAlive => Err(Refusal::at(
                Reason::UnknownKind,
                0,
                r.kind.code() as f64,
                0.0,
            )),
        }
    }

    /// A servo target's velocity or acceleration (zero when not given), in the cell's space.
    fn derivative(&self, r: &Request<'_>, values: Option<&[f64]>) -> Result<Point, Refusal> {
        let mut out = [0.0; MAX_JOINTS];
        let Some(v) = values else {
            return Ok(out);
        };
        if r.space != self.request_space() {
            // A velocity maps through the Jacobian at a pose the target does not fix for a
            // moving arm; keep servo velocities in the cell's space.
            return Err(Refusal::at(
                Reason::Unsupported,
                UNSUPPORTED_DERIVATIVE_SPACE,
                0.0,
                0.0,
            ));
        }
        if v.len() != self.dim {
            return Err(Refusal::at(
                Reason::WrongDimension,
                0,
                v.len() as f64,
                self.dim as f64,
            ));
        }
        for (i, &x) in v.iter().enumerate() {
            if !x.is_finite() {
                return Err(Refusal::at(Reason::NonFinite, i, x, 0.0));
            }
            out[i] = x;
        }
        Ok(out)
    }

    fn request_space(&self) -> RequestSpace {
        match self.space {
            Space::Joint => RequestSpace::Joint,
            Space::Task => RequestSpace::Task,
        }
    }

    /// Point `p` of a request, checked and in the controller's space.
    fn point(&mut self, r: &Request<'_>, p: usize) -> Result<Point, Refusal> {
        let expected = match r.space {
            RequestSpace::Joint => self.joints,
            RequestSpace::Task => 2,
        };
        if r.count != expected || r.values.len() < (p + 1) * r.count {
            return Err(Refusal::at(
                Reason::WrongDimension,
                0,
                r.count as f64,
                expected as f64,
            ));
        }
        let values = &r.values[p * r.count..(p + 1) * r.count];
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(Refusal::at(Reason::NonFinite, i, values[i], 0.0));
        }
        let mut out = [0.0; MAX_JOINTS];
        match (r.space, self.space) {
            (RequestSpace::Joint, space) => {
                self.within_joint_limits(values)?;
                match space {
                    Space::Joint => out[..self.joints].copy_from_slice(values),
                    Space::Task => {
                        self.q.as_mut_slice().copy_from_slice(values);
                        let x = self.robot.end_effector(&self.q);
                        out[0] = x.x;
                        out[1] = x.y;
                    }
                }
            }
            (RequestSpace::Task, space) => {
                let Some((l1, l2, elbow)) = self.two_joint else {
                    return Err(Refusal::new(Reason::Unsupported));
                };
                let q = inverse_kinematics(values[0], values[1], l1, l2, elbow)?;
                self.within_joint_limits(&q)?;
                match space {
                    Space::Task => out[..2].copy_from_slice(values),
                    Space::Joint => out[..2].copy_from_slice(&q),
                }
            }
        }
        Ok(out)
    }

    fn within_joint_limits(&self, q: &[f64]) -> Result<(), Refusal> {
        for (i, &v) in q.iter().enumerate() {
            let [lo, hi] = self.joint_limits[i];
            if v < lo {
                return Err(Refusal::at(Reason::OutsideJointLimits, i, v, lo));
            }
            if v > hi {
                return Err(Refusal::at(Reason::OutsideJointLimits, i, v, hi));
            }
        }
        Ok(())
    }
}

/// The joint angles of a two-joint arm with its tip at (x, y), on the elbow's side (`elbow`
/// the sign of q2), or why it cannot reach there.
pub fn inverse_kinematics(
    x: f64,
    y: f64,
    l1: f64,
    l2: f64,
    elbow: f64,
) -> Result<[f64; 2], Refusal> {
    let r2 = x * x + y * y;
    let c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
    let s2_sq = 1.0 - c2 * c2;
    if s2_sq < SINGULAR_SIN * SINGULAR_SIN {
        // The nearest distance the arm reaches with |sin q2| at the margin.
        let c_edge = (1.0 - SINGULAR_SIN * SINGULAR_SIN).sqrt() * c2.signum();
        let edge = (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c_edge).sqrt();
        return Err(Refusal::at(Reason::Unreachable, 0, r2.sqrt(), edge));
    }
    let s2 = elbow * s2_sq.sqrt();
    let q2 = s2.atan2(c2);
    let q1 = y.atan2(x) - (l2 * s2).atan2(l1 + l2 * c2);
    Ok([q1, q2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_kinematics_inverts_the_forward_map_on_both_elbows() {
        let (l1, l2) = (1.0, 0.7);
        for &(q1, q2) in &[(0.3, 1.2), (-1.0, -0.5), (2.5, 2.9), (0.0, -2.0)] {
            let x = l1 * f64::cos(q1) + l2 * f64::cos(q1 + q2);
            let y = l1 * f64::sin(q1) + l2 * f64::sin(q1 + q2);
            let [a, b] = inverse_kinematics(x, y, l1, l2, f64::signum(q2)).unwrap();
            assert!((a - q1).abs() < 1e-12 && (b - q2).abs() < 1e-12, "{a} {b}");
        }
    }

    #[test]
    fn out_of_reach_and_singular_targets_are_refused_with_the_reachable_edge() {
        let e = inverse_kinematics(2.5, 0.0, 1.0, 1.0, 1.0).unwrap_err();
        assert_eq!(e.reason, Reason::Unreachable);
        assert_eq!(e.value, 2.5);
        assert!(e.bound < 2.0 && e.bound > 1.99, "{}", e.bound);
        // Stretched to within the margin.
        assert!(inverse_kinematics(1.9999, 0.0, 1.0, 1.0, 1.0).is_err());
        // Folded onto the base of an equal-link arm.
        assert!(inverse_kinematics(0.01, 0.0, 1.0, 1.0, 1.0).is_err());
    }
}
