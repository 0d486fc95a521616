//! The reference as a state machine over ticks: started at the first state, changed by
//! commands, sampled once per tick.
//!
//! Every phase but the trajectory is a Ruckig segment with a start (a tick plus an offset in
//! seconds) and a successor: the approach hands over to the trajectory, whose clock starts
//! where the approach ends; waypoints chain at rest; a servo segment that arrives moving is
//! followed by a stop; moves and stops end held. A successor begins exactly at its
//! predecessor's end (in continuous time, not at the next tick) and is planned from its
//! final state, so the reference at a tick depends only on the tick and on the commands and
//! their ticks, never on which ticks were sampled: the controller, the supervisor (which
//! replays the controller's commands) and the offline runner compute the same reference bit
//! for bit.

use nalgebra::DVector;
use nerve_config::{CellConfig, StartKind};
use nerve_control::{Reference, Trajectory};
use nerve_model::MAX_JOINTS;

use crate::command::{Command, CommandKind, MAX_WAYPOINTS, Point, Reason, Refusal, carry};
use crate::limits::{Limits, Scaling};
use crate::planner::{Planner, State};
use crate::quintic::Quintic;

/// What the reference is doing.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Before the first state.
    NotStarted = 0,
    /// Towards the trajectory's start (its position, velocity and acceleration).
    Approach = 1,
    /// The cell's trajectory.
    Trajectory = 2,
    /// To a target, arriving at rest.
    Move = 3,
    /// Through waypoints.
    Waypoints = 4,
    /// Towards a servo target.
    Servo = 5,
    /// Decelerating to rest.
    Stopping = 6,
    /// At rest, holding a position.
    Held = 7,
}

impl Phase {
    pub const ALL: [Phase; 8] = [
        Phase::NotStarted,
        Phase::Approach,
        Phase::Trajectory,
        Phase::Move,
        Phase::Waypoints,
        Phase::Servo,
        Phase::Stopping,
        Phase::Held,
    ];

    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.code() == code)
    }

    pub fn name(self) -> &'static str {
        match self {
            Phase::NotStarted => "not_started",
            Phase::Approach => "approach",
            Phase::Trajectory => "trajectory",
            Phase::Move => "move",
            Phase::Waypoints => "waypoints",
            Phase::Servo => "servo",
            Phase::Stopping => "stopping",
            Phase::Held => "held",
        }
    }
}

/// What follows the active segment.
/// The servo horizons tried, each twice the last from `commands.servo_lookahead_ms`.
const SERVO_HORIZONS: usize = 5;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Next {
    Trajectory,
    Held,
    Waypoint,
    /// A servo target reached moving: coast on at its velocity while the next target may
    /// still come (`commands.servo_max_age_ms`), then stop and hold.
    StopIfMoving,
}

/// Where the motion stands, for status and "done".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionStatus {
    pub phase: Phase,
    /// The command being executed (0: the cell's own motion: the start, the end's hold).
    pub command: u64,
    pub kind: Option<CommandKind>,
    /// How far the active motion is, 0 to 1 (NaN while the trajectory plays: it has no end).
    pub progress: f64,
    /// The generator has finished: holding at rest.
    pub finished: bool,
}

/// The reference generator of one cell.
#[derive(Debug)]
pub struct Motion {
    dim: usize,
    rate: f64,
    start: StartKind,
    trajectory: Option<Trajectory>,
    limits: Limits,
    planner: Planner,
    phase: Phase,
    /// The active segment (or the trajectory) runs on t = (k - k0) / rate - offset.
    k0: u64,
    offset: f64,
    duration: f64,
    next: Next,
    waypoints: [Point; MAX_WAYPOINTS],
    waypoint_count: usize,
    waypoint: usize,
    waypoint_scaling: Scaling,
    /// How long a servo segment that arrived moving coasts on before it stops, s.
    coast_s: f64,
    /// How far ahead of a servo target the reference meets its path, s.
    lookahead_s: f64,
    /// The active servo segment, when it is a quintic (else the planner's segment is).
    quintic: Option<Quintic>,
    command: u64,
    kind: Option<CommandKind>,
    held: Point,
    /// The reference at the newest tick sampled.
    state: State,
    last_k: u64,
    reference: Reference,
    scratch: Reference,
}

impl Motion {
    /// The generator of a validated cell; everything is allocated here.
    pub fn new(cell: &CellConfig) -> Self {
        let dim = cell.space_dim();
        let rate = cell.timing.rate_hz;
        Self {
            dim,
            rate,
            start: cell
                .motion
                .as_ref()
                .map_or(StartKind::Approach, |m| m.start),
            trajectory: Trajectory::from_config(cell),
            limits: Limits::from_cell(cell),
            planner: Planner::new(dim, rate),
            phase: Phase::NotStarted,
            k0: 0,
            offset: 0.0,
            duration: 0.0,
            next: Next::Held,
            waypoints: [[0.0; MAX_JOINTS]; MAX_WAYPOINTS],
            waypoint_count: 0,
            waypoint: 0,
            waypoint_scaling: Scaling::FULL,
            coast_s: cell.commands.servo_max_age_ms * 1e-3,
            lookahead_s: cell.commands.servo_lookahead_ms * 1e-3,
            quintic: None,
            command: 0,
            kind: None,
            held: [0.0; MAX_JOINTS],
            state: State::ZERO,
            last_k: 0,
            reference: Reference::new(dim),
            scratch: Reference::new(dim),
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn started(&self) -> bool {
        self.phase != Phase::NotStarted
    }

    /// The first state, at tick `k`: position `p` and velocity `v` in the controller's space.
    /// `start = "step"` plays the trajectory from t = k / rate wherever the arm is (the
    /// paper); `"approach"` plans from (p, v, 0) to the trajectory's start, or to rest where
    /// the cell has no trajectory.
    pub fn start(&mut self, k: u64, p: &[f64], v: &[f64]) {
        let mut from = State::ZERO;
        from.p[..self.dim].copy_from_slice(&p[..self.dim]);
        from.v[..self.dim].copy_from_slice(&v[..self.dim]);
        self.state = from;
        self.last_k = k;
        self.command = 0;
        self.kind = None;
        match (self.start, self.trajectory.is_some()) {
            (StartKind::Step, true) => {
                self.phase = Phase::Trajectory;
                self.k0 = 0;
                self.offset = 0.0;
            }
            (_, true) => {
                if self.approach(k, &from, Scaling::FULL).is_err() {
                    // The cell's checks make this unreachable (the trajectory's start is a
                    // target within the limits); hold rather than jump if it happens.
                    self.stop_from(k, &from);
                }
            }
            (_, false) => self.stop_from(k, &from),
        }
    }

    fn approach(&mut self, k: u64, from: &State, scaling: Scaling) -> Result<(), Refusal> {
        let to = self.trajectory_state(0.0);
        let duration = self
            .planner
            .plan_to(from, &to, &self.limits.scaled(scaling))
            .map_err(|_| Refusal::new(Reason::CannotPlan))?;
        self.begin(k, Phase::Approach, duration, Next::Trajectory);
        Ok(())
    }

    /// A stop from `from` (at rest already: held at once).
    fn stop_from(&mut self, k: u64, from: &State) {
        match self.planner.plan_stop(from, &self.limits) {
            Ok(duration) => self.begin(k, Phase::Stopping, duration, Next::Held),
            // Non-finite inputs only (checked before): hold where the reference is.
            Err(_) => {
                self.held = from.p;
                self.phase = Phase::Held;
            }
        }
    }

    fn begin(&mut self, k: u64, phase: Phase, duration: f64, next: Next) {
        self.quintic = None;
        self.phase = phase;
        self.k0 = k;
        self.offset = 0.0;
        self.duration = duration;
        self.next = next;
    }

    /// The trajectory's position, velocity and acceleration at its own time `t`.
    fn trajectory_state(&mut self, t: f64) -> State {
        let traj = self.trajectory.as_ref().expect("a cell with a trajectory");
        let r = &mut self.scratch;
        traj.sample(t, &mut r.p, &mut r.v, &mut r.a);
        let mut s = State::ZERO;
        for i in 0..self.dim {
            s.p[i] = r.p[i];
            s.v[i] = r.v[i];
            s.a[i] = r.a[i];
        }
        s
    }

    /// Seconds of the active segment (or trajectory) at tick `k`.
    fn local_time(&self, k: u64) -> f64 {
        // Written so that the step start gives exactly k / rate, as the paper cell always did.
        (k as f64 - self.k0 as f64) / self.rate - self.offset
    }

    /// The reference at tick `k`, moving through the phases that end before it.
    fn advance(&mut self, k: u64) {
        loop {
            match self.phase {
                Phase::NotStarted => return,
                Phase::Held => {
                    self.state = State::at_rest(self.held);
                    return;
                }
                Phase::Trajectory => {
                    let t = self.local_time(k);
                    self.state = self.trajectory_state(t);
                    return;
                }
                _ => {
                    let t = self.local_time(k);
                    if t < self.segment_end() {
                        self.state = self.segment_state(t);
                        return;
                    }
                    self.end_segment();
                }
            }
        }
    }

    /// When the active segment hands over: at its end, or a servo segment's coast's end.
    fn segment_end(&self) -> f64 {
        if self.next == Next::StopIfMoving {
            self.duration + self.coast_s
        } else {
            self.duration
        }
    }

    /// The active segment at its own time `t` (up to [`Motion::segment_end`]).
    fn segment_state(&mut self, t: f64) -> State {
        let mut s = State::ZERO;
        match &self.quintic {
            Some(q) => q.sample(t, &mut s),
            None => self.planner.sample(t, &mut s),
        }
        if t > self.duration {
            // Between servo targets: on as it arrived, at constant acceleration (no jerk).
            let dt = t - self.duration;
            for i in 0..self.dim {
                s.p[i] += (s.v[i] + 0.5 * s.a[i] * dt) * dt;
                s.v[i] += s.a[i] * dt;
            }
        }
        s
    }

    /// The active segment has ended: its successor starts at its end.
    fn end_segment(&mut self) {
        let end = self.segment_state(self.duration);
        let ended = self.duration;
        match self.next {
            Next::Trajectory => {
                self.phase = Phase::Trajectory;
                self.offset += ended;
            }
            Next::Held => self.hold_at(end.p),
            Next::Waypoint => {
                self.waypoint += 1;
                if self.waypoint >= self.waypoint_count {
                    self.hold_at(end.p);
                    return;
                }
                let to = State::at_rest(self.waypoints[self.waypoint]);
                match self
                    .planner
                    .plan_to(&end, &to, &self.limits.scaled(self.waypoint_scaling))
                {
                    Ok(duration) => {
                        self.offset += ended;
                        self.duration = duration;
                    }
                    Err(_) => self.hold_at(end.p),
                }
            }
            Next::StopIfMoving => {
                let moving = |x: &[f64]| x.iter().any(|v| *v != 0.0);
                if !moving(&end.v[..self.dim]) && !moving(&end.a[..self.dim]) {
                    self.hold_at(end.p);
                    return;
                }
                // No target came while it coasted: stop from where the coast ended.
                let end = self.segment_state(self.duration + self.coast_s);
                match self.planner.plan_stop(&end, &self.limits) {
                    Ok(duration) => {
                        self.quintic = None;
                        self.phase = Phase::Stopping;
                        self.offset += ended + self.coast_s;
                        self.duration = duration;
                        self.next = Next::Held;
                    }
                    Err(_) => self.hold_at(end.p),
                }
            }
        }
    }

    fn hold_at(&mut self, p: Point) {
        self.held = p;
        self.phase = Phase::Held;
    }

    /// The reference at tick `k` (the newest tick or later; an earlier one gives the newest
    /// tick's). Allocation-free.
    pub fn reference(&mut self, k: u64) -> &Reference {
        if k >= self.last_k {
            self.advance(k);
            self.last_k = k;
        }
        for i in 0..self.dim {
            self.reference.p[i] = self.state.p[i];
            self.reference.v[i] = self.state.v[i];
            self.reference.a[i] = self.state.a[i];
        }
        &self.reference
    }

    /// The reference at the newest tick sampled.
    pub fn current(&self) -> &Reference {
        &self.reference
    }

    /// Starts `command` (id `id`) at tick `k`, from the reference at that tick: the new
    /// motion begins where the old one is, so the reference stays continuous in position,
    /// velocity and acceleration. A command for a tick before the newest one sampled (a
    /// supervisor that hears of it late) starts there if the active segment already ran
    /// then, else at the newest tick. Refused (and nothing changes) when the generator finds
    /// no motion within the limits.
    pub fn apply(&mut self, k: u64, id: u64, command: &Command) -> Result<(), Refusal> {
        if self.phase == Phase::NotStarted {
            return Err(Refusal::new(Reason::Stopped));
        }
        let (k, from) = self.state_for(k);
        let mut quintic = None;
        let mut plan = |s: &mut Self| -> Result<(f64, Phase, Next), Refusal> {
            let cannot = |_| Refusal::new(Reason::CannotPlan);
            Ok(match *command {
                Command::Move { target, scaling } => (
                    s.planner
                        .plan_to(&from, &State::at_rest(target), &s.limits.scaled(scaling))
                        .map_err(cannot)?,
                    Phase::Move,
                    Next::Held,
                ),
                Command::Waypoints {
                    points,
                    count,
                    scaling,
                } => {
                    if count == 0 {
                        return Err(Refusal::new(Reason::NoPoints));
                    }
                    let d = s
                        .planner
                        .plan_to(&from, &State::at_rest(points[0]), &s.limits.scaled(scaling))
                        .map_err(cannot)?;
                    s.waypoints = points;
                    s.waypoint_count = count;
                    s.waypoint = 0;
                    s.waypoint_scaling = scaling;
                    (d, Phase::Waypoints, Next::Waypoint)
                }
                Command::Servo {
                    target,
                    velocity,
                    acceleration,
                } => {
                    // The target is where the client's path is at this tick: meet the path
                    // a lookahead on, in exactly the lookahead, by the quintic between the
                    // two states. Where that breaks a limit (a stream that starts moving
                    // beside a reference at rest), meet it further on: twice, four, eight,
                    // sixteen times the lookahead. A target beyond even that (a jump)
                    // gets Ruckig's time-optimal plan to its path a lookahead on.
                    let at = State {
                        p: target,
                        v: velocity,
                        a: acceleration,
                    };
                    let mut horizon = s.lookahead_s;
                    for _ in 0..SERVO_HORIZONS {
                        let mut to = at;
                        carry(&mut to.p, &mut to.v, &to.a, horizon);
                        let q = Quintic::between(s.dim, &from, &to, horizon);
                        if q.within(&s.limits, 1.0 / s.rate) {
                            quintic = Some(q);
                            return Ok((horizon, Phase::Servo, Next::StopIfMoving));
                        }
                        horizon *= 2.0;
                    }
                    let mut to = at;
                    carry(&mut to.p, &mut to.v, &to.a, s.lookahead_s);
                    (
                        s.planner
                            .plan_each_to(&from, &to, &s.limits)
                            .map_err(cannot)?,
                        Phase::Servo,
                        Next::StopIfMoving,
                    )
                }
                Command::Trajectory { scaling } => {
                    if s.trajectory.is_none() {
                        return Err(Refusal::new(Reason::NoTrajectory));
                    }
                    let to = s.trajectory_state(0.0);
                    (
                        s.planner
                            .plan_to(&from, &to, &s.limits.scaled(scaling))
                            .map_err(cannot)?,
                        Phase::Approach,
                        Next::Trajectory,
                    )
                }
                Command::Hold => (
                    s.planner.plan_stop(&from, &s.limits).map_err(cannot)?,
                    Phase::Stopping,
                    Next::Held,
                ),
            })
        };
        let (duration, phase, next) = plan(self)?;
        self.begin(k, phase, duration, next);
        self.quintic = quintic;
        self.command = id;
        self.kind = Some(command.kind());
        // The reference at k is the new segment's start, the same state it was.
        self.state = from;
        self.last_k = self.last_k.max(k);
        Ok(())
    }

    /// The tick a command starts at and the reference there.
    fn state_for(&mut self, k: u64) -> (u64, State) {
        if k >= self.last_k {
            self.advance(k);
            self.last_k = k;
            return (k, self.state);
        }
        let t = self.local_time(k);
        match self.phase {
            Phase::Trajectory if t >= 0.0 => (k, self.trajectory_state(t)),
            Phase::Held if t >= 0.0 => (k, State::at_rest(self.held)),
            Phase::Approach | Phase::Move | Phase::Waypoints | Phase::Servo | Phase::Stopping
                if t >= 0.0 && t < self.segment_end() =>
            {
                (k, self.segment_state(t))
            }
            _ => (self.last_k, self.state),
        }
    }

    /// Where the motion stands at the newest tick sampled.
    pub fn status(&self) -> MotionStatus {
        let segment = |s: &Self| {
            let t = s.local_time(s.last_k);
            if s.duration > 0.0 {
                (t / s.duration).clamp(0.0, 1.0)
            } else {
                1.0
            }
        };
        let progress = match self.phase {
            Phase::NotStarted => 0.0,
            Phase::Held => 1.0,
            Phase::Trajectory => f64::NAN,
            Phase::Waypoints => {
                (self.waypoint as f64 + segment(self)) / self.waypoint_count.max(1) as f64
            }
            _ => segment(self),
        };
        MotionStatus {
            phase: self.phase,
            command: self.command,
            kind: self.kind,
            progress,
            finished: self.phase == Phase::Held,
        }
    }
}

/// Checks a cell's motion against its limits before anything runs: with `start =
/// "approach"`, the trajectory's start must be a state the generator can hand over at, and
/// the trajectory itself must stay within `[motion]` (sampled at the cell's period over its
/// duration, at most a minute: the shipped paths repeat), since the reference follows it.
pub fn trajectory_problems(cell: &CellConfig) -> Vec<nerve_config::Problem> {
    let mut problems = Vec::new();
    let Some(traj) = Trajectory::from_config(cell) else {
        return problems;
    };
    if cell
        .motion
        .as_ref()
        .is_none_or(|m| m.start == StartKind::Step)
    {
        return problems;
    }
    let limits = Limits::from_cell(cell);
    let dim = cell.space_dim();
    let dt = cell.timing.period_s();
    let span = cell.timing.duration_s.unwrap_or(60.0).min(60.0);
    let ticks = (span / dt).round() as u64;
    let (mut p, mut v, mut a) = (
        DVector::zeros(dim),
        DVector::zeros(dim),
        DVector::zeros(dim),
    );
    let mut previous_a: Option<DVector<f64>> = None;
    // One problem per limit: the first time the trajectory crosses it.
    let mut reported = [false; 3];
    for k in 0..=ticks {
        let t = k as f64 * dt;
        traj.sample(t, &mut p, &mut v, &mut a);
        for i in 0..dim {
            let checks = [
                ("velocity", "max_velocity", v[i].abs(), limits.velocity[i]),
                (
                    "acceleration",
                    "max_acceleration",
                    a[i].abs(),
                    limits.acceleration[i],
                ),
                (
                    "jerk",
                    "max_jerk",
                    previous_a
                        .as_ref()
                        .map_or(0.0, |pa| ((a[i] - pa[i]) / dt).abs()),
                    limits.jerk[i],
                ),
            ];
            for (n, (what, key, value, limit)) in checks.into_iter().enumerate() {
                // A sampled jerk carries the sampling's own error: allow a thousandth.
                let slack = if n == 2 { 1e-3 } else { 1e-9 };
                if !reported[n] && value > limit * (1.0 + slack) {
                    reported[n] = true;
                    problems.push(nerve_config::Problem::new(
                        format!("motion.{key}"),
                        format!(
                            "the trajectory's {what} on axis {} reaches {value:.4} at t = {t:.3} s, above the limit {limit}: with start = \"approach\" the reference follows the trajectory, so it must stay within [motion] (raise the limit, or slow the trajectory)",
                            i + 1
                        ),
                    ));
                }
            }
        }
        previous_a = Some(a.clone());
    }
    problems
}
