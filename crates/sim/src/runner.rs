//! The offline runner: controller and simulated plant coupled in one process, tick by tick,
//! with the same discretisation and the same decisions the real-time processes make: state
//! s_k at t_k = k T; the reference from the cell's motion generator (started from s_0, the
//! script's commands applied at their ticks); torque tau_k computed from s_k, clamped to
//! `robot.torque_limit` and slewed by `robot.torque_rate_limit` as the real-time plant does,
//! and held over [t_k+d, t_k+d+1] for an actuation delay of d periods. At the run's
//! duration the generator holds and the run goes on until the arm is at rest (`RunEnd`),
//! as a real-time plant's does; the metrics cover the duration only.

use nalgebra::{DMatrix, DVector};
use nerve_config::{CellConfig, Space};
use nerve_control::{Controller, ErrorEvaluator, Reference, Telemetry};
use nerve_model::{Manipulator, task_space_dynamics};
use nerve_motion::{Command, Motion, SpaceMap, Validator};
use nerve_report::{Field, Trace};

use nerve_plant::{EndStep, RunEnd, TorqueLimit};

use crate::plant::{PlantError, SimPlant};

/// Why an offline run stopped early.
#[derive(Debug, Clone, PartialEq)]
pub enum RunError {
    /// The controller produced a non-finite torque.
    NonFiniteTorque {
        t_s: f64,
        joint: usize,
    },
    Plant(PlantError),
    /// The run would not fit the offline trace (every tick is kept in memory).
    TooLong {
        ticks: u64,
        bytes: Option<u64>,
    },
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::NonFiniteTorque { t_s, joint } => {
                write!(
                    f,
                    "the controller commanded a non-finite torque on joint {} at t = {t_s:.4} s",
                    joint + 1
                )
            }
            RunError::Plant(e) => e.fmt(f),

            RunError::TooLong { ticks, bytes } => write!(
                f,
                "an offline run keeps every tick in memory: {ticks} ticks would take {}, more than the {} GiB it may; shorten loop.duration_s",
                bytes.map_or("more than u64 bytes".into(), |b| format!(
                    "{:.1} GiB",
                    b as f64 / GIB
                )),
                MAX_TRACE_BYTES as f64 / GIB
            ),
        }
    }
}

impl std::error::Error for RunError {}

/// A finished (or failed) offline run: the trace up to the last completed tick, its end
/// (the arm brought to rest) included.
pub struct OfflineRun {
    pub trace: Trace,
    /// Ticks of the run's duration (the metrics' window).
    pub cycles: u64,
    /// Ticks whose torque `robot.torque_rate_limit` changed.
    pub slewed: u64,
    /// The run's end: the tick it began at and the tick the arm was at rest (`None`: not
    /// within `plant.end_timeout_s`, where a real-time plant safe-stops with `end_timeout`).
    pub end: Option<(u64, Option<u64>)>,
    /// Set when the run stopped before its end.
    pub error: Option<RunError>,
}

/// The measured state of tick k and the torque acting over [t_k, t_k+1].
#[derive(Clone, Copy)]
pub struct Tick<'a> {
    pub t: f64,
    pub q: &'a DVector<f64>,
    pub dq: &'a DVector<f64>,
    pub tau: &'a DVector<f64>,
}

/// Fills one trace row per tick from the true plant: the evaluator the supervisor will also be,
/// independent of the controller's own kinematics and reference.
pub struct TickRecorder {
    evaluator: ErrorEvaluator,
    space: Space,
    m: DMatrix<f64>,
    c: DMatrix<f64>,
    g: DVector<f64>,
    j: DMatrix<f64>,
    dj: DMatrix<f64>,
}

impl TickRecorder {
    pub fn new(cell: &CellConfig) -> Self {
        let n = cell.joints();
        Self {
            evaluator: ErrorEvaluator::new(cell),
            space: cell.controller.space,
            m: DMatrix::zeros(n, n),
            c: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
            j: DMatrix::zeros(cell.task_dim(), n),
            dj: DMatrix::zeros(cell.task_dim(), n),
        }
    }

    /// Appends the row of tick t: state, reference, error, torque, estimates and truth. The
    /// error is against `reference`, the tick's reference from the recorder's own generator.
    pub fn record(
        &mut self,
        trace: &mut Trace,
        robot: &impl Manipulator,
        tick: Tick<'_>,
        reference: &Reference,
        tm: &Telemetry,
    ) {
        let Tick { t, q, dq, tau } = tick;
        let e_norm = self.evaluator.evaluate(reference, robot, q, dq);
        robot.dynamics(q, dq, &mut self.m, &mut self.c, &mut self.g);
        let x = robot.end_effector(q);
        let mut row = trace.push_row();
        row.set(Field::T, [t]);
        row.set(Field::Q, q.iter().copied());
        row.set(Field::Dq, dq.iter().copied());
        row.set(Field::X, x.iter().copied().take(robot.task_dim()));
        match self.space {
            Space::Task => {
                robot.jacobian(q, &mut self.j);
                robot.jacobian_dot(q, dq, &mut self.dj);
                if let Some(task) =
                    task_space_dynamics(&self.m, &self.c, &self.g, &self.j, &self.dj)
                {
                    // Fixed-size 2 x 2: transposing is free.
                    row.set(Field::MTrue, task.mx.transpose().iter().copied());
                    row.set(Field::CTrue, task.cx.transpose().iter().copied());
                    row.set(Field::GTrue, task.gx.iter().copied());
                }
            }
            Space::Joint => {
                row.set(Field::MTrue, row_major(&self.m));
                row.set(Field::CTrue, row_major(&self.c));
                row.set(Field::GTrue, self.g.iter().copied());
            }
        }
        let ev = &self.evaluator;
        row.set(Field::Ref, ev.ref_p.iter().copied());
        row.set(Field::Pos, ev.pos.iter().copied());
        row.set(Field::RefVel, ev.ref_v.iter().copied());
        row.set(Field::Vel, ev.vel.iter().copied());
        row.set(Field::E, ev.e.iter().copied());
        row.set(Field::ENorm, [e_norm]);
        row.set(Field::Tau, tau.iter().copied());
        row.set(Field::MHat, row_major(&tm.m_hat));
        row.set(Field::CHat, row_major(&tm.c_hat));
        row.set(Field::GHat, tm.g_hat.iter().copied());
        row.set(Field::WeightNorm, tm.weight_norms);
    }
}

/// A matrix's entries row by row (the trace's order; nalgebra stores column-major), without
/// the allocation a `transpose()` of a dynamic matrix would make.
fn row_major(m: &DMatrix<f64>) -> impl Iterator<Item = f64> + '_ {
    (0..m.nrows()).flat_map(move |i| (0..m.ncols()).map(move |j| m[(i, j)]))
}

/// The most an offline trace may hold.
const MAX_TRACE_BYTES: u64 = 4 << 30;
const GIB: f64 = (1u64 << 30) as f64;

/// Runs a validated cell offline (one with a length: [`CellConfig::offline_problems`]).
/// `progress(done, total)` is called every `progress_every` ticks (and at the end) for
/// terminal output on long runs. A run whose trace would not fit in memory ends at once with
/// [`RunError::TooLong`].
pub fn run_offline(
    cell: &CellConfig,
    progress_every: u64,
    mut progress: impl FnMut(u64, u64),
) -> OfflineRun {
    let cycles = cell
        .timing
        .cycles()
        .expect("an offline run has a length (CellConfig::offline_problems)");
    let rate = cell.timing.rate_hz;
    // The run's end: at most the end timeout after the duration.
    let end_ticks = (cell.plant.end_timeout_s * rate).round() as u64 + 1;
    let rows = cycles.saturating_add(end_ticks);
    let bytes = Trace::bytes_for(cell.joints(), cell.space_dim(), cell.task_dim(), rows);
    if bytes.is_none_or(|b| b > MAX_TRACE_BYTES) {
        return OfflineRun {
            trace: Trace::with_capacity(cell.joints(), cell.space_dim(), cell.task_dim(), 0),
            cycles,
            slewed: 0,
            end: None,
            error: Some(RunError::TooLong { ticks: rows, bytes }),
        };
    }
    let mut plant = SimPlant::from_config(cell);
    let mut controller = Controller::from_config(cell);
    let mut motion = Motion::new(cell);
    let mut space = SpaceMap::new(cell);
    let mut validator = Validator::from_cell(cell);
    let script = nerve_motion::script(cell);
    let mut next = 0;
    let mut run_end = RunEnd::from_cell(cell);
    let mut recorder = TickRecorder::new(cell);
    let limit = TorqueLimit::from_cell(cell);
    let mut trace = Trace::with_capacity(
        cell.joints(),
        cell.space_dim(),
        cell.task_dim(),
        rows as usize,
    );
    let mut tau = DVector::zeros(cell.joints());
    let mut previous = DVector::zeros(cell.joints());
    let (mut slewed, mut error) = (0, None);
    for k in 0..rows {
        let t = k as f64 / rate;
        let (q, dq) = plant.state();
        if k == 0 {
            let (p, v) = space.map(q.as_slice(), dq.as_slice());
            motion.start(0, &p, &v);
        }
        if k == cycles {
            // The run's end: the generator holds, the metrics' window closes.
            run_end.begin(k);
            trace.end_tracking();
            let _ = motion.apply(k, 0, &Command::Hold);
        }
        match run_end.observe(k, dq.as_slice()) {
            EndStep::AtRest | EndStep::TimedOut => break,
            EndStep::Running | EndStep::Ending => {}
        }
        while k < cycles && next < script.len() && script[next].tick <= k {
            // Refused commands change nothing, as on the real-time cell (the cell's checks
            // refuse a script with one at load).
            if let Ok(command) = validator.validate(&script[next].request()) {
                let _ = motion.apply(k, next as u64 + 1, &command);
            }
            next += 1;
        }
        let reference = motion.reference(k);
        controller.step(reference, q, dq, &mut tau);
        if let Some(joint) = tau.iter().position(|v| !v.is_finite()) {
            error = Some(RunError::NonFiniteTorque { t_s: t, joint });
            break;
        }
        if limit.shape(previous.as_slice(), tau.as_mut_slice()) {
            slewed += 1;
        }
        previous.copy_from(&tau);
        recorder.record(
            &mut trace,
            plant.robot(),
            Tick {
                t,
                q,
                dq,
                tau: plant.due_torque(&tau),
            },
            reference,
            controller.telemetry(),
        );
        if let Err(e) = plant.step(&tau) {
            error = Some(RunError::Plant(e));
            break;
        }
        if progress_every > 0 && (k + 1) % progress_every == 0 {
            progress(k + 1, cycles);
        }
    }
    OfflineRun {
        trace,
        cycles,
        slewed,
        end: run_end.began().map(|b| (b, run_end.at_rest())),
        error,
    }
}
