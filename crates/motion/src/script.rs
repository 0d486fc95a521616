//! `[[commands.script]]`: commands at their times, as a client would send them.

use nerve_config::{CellConfig, Problem, ScriptKind};

use crate::command::{CommandKind, Request, RequestSpace};
use crate::limits::Scaling;
use crate::validator::Validator;

/// One scripted command: the tick it is due at and what a client would send.
#[derive(Debug, Clone, PartialEq)]
pub struct Scripted {
    /// Due at tick `round(at_s * rate)`.
    pub tick: u64,
    pub kind: CommandKind,
    pub space: RequestSpace,
    /// Values per point.
    pub count: usize,
    pub values: Vec<f64>,
    pub scaling: Scaling,
}

impl Scripted {
    pub fn request(&self) -> Request<'_> {
        Request {
            kind: self.kind,
            space: self.space,
            count: self.count,
            values: &self.values,
            velocity: None,
            acceleration: None,
            scaling: self.scaling,
        }
    }
}

/// The script of a validated cell, in order.
pub fn script(cell: &CellConfig) -> Vec<Scripted> {
    let rate = cell.timing.rate_hz;
    cell.commands
        .script
        .iter()
        .map(|s| {
            let (kind, space, points): (CommandKind, RequestSpace, Vec<Vec<f64>>) = match s.kind {
                ScriptKind::Move => match (&s.joints, &s.task) {
                    (Some(j), _) => (CommandKind::Move, RequestSpace::Joint, vec![j.clone()]),
                    (_, Some(t)) => (CommandKind::Move, RequestSpace::Task, vec![t.clone()]),
                    _ => unreachable!("validated: a move has a target"),
                },
                ScriptKind::Waypoints => match (&s.joint_points, &s.task_points) {
                    (Some(p), _) => (CommandKind::Waypoints, RequestSpace::Joint, p.clone()),
                    (_, Some(p)) => (CommandKind::Waypoints, RequestSpace::Task, p.clone()),
                    _ => unreachable!("validated: waypoints have points"),
                },
                ScriptKind::Hold => (CommandKind::Hold, RequestSpace::Joint, Vec::new()),
                ScriptKind::Trajectory => {
                    (CommandKind::Trajectory, RequestSpace::Joint, Vec::new())
                }
            };
            Scripted {
                tick: (s.at_s * rate).round() as u64,
                kind,
                space,
                count: points.first().map_or(0, Vec::len),
                values: points.concat(),
                scaling: Scaling {
                    velocity: s.velocity_scaling.unwrap_or(1.0),
                    acceleration: s.acceleration_scaling.unwrap_or(1.0),
                },
            }
        })
        .collect()
}

/// What the generator's checks find in a cell before it runs: an approached trajectory
/// outside `[motion]` ([`crate::trajectory_problems`]), and script commands the cell would
/// refuse (outside the joint limits, out of reach, ...), named by their key.
pub fn problems(cell: &CellConfig) -> Vec<Problem> {
    let mut problems = crate::motion::trajectory_problems(cell);
    let mut validator = Validator::from_cell(cell);
    for (i, s) in script(cell).iter().enumerate() {
        if let Err(refusal) = validator.validate(&s.request()) {
            problems.push(Problem::new(
                format!("commands.script[{i}]"),
                format!("the cell would refuse it: {refusal}"),
            ));
        }
    }
    problems
}
