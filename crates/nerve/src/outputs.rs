//! After a real-time run: the same time series and plots `nerve sim` leaves, rebuilt from the
//! recording (off the real-time path, once the loop has ended).

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};

use nalgebra::DVector;
use nerve_config::CellConfig;
use nerve_control::{Reference, Telemetry};
use nerve_ipc::{Fields, ReferenceSample, StateSample, TelemetrySample, cdr, flags};
use nerve_report::{Trace, plots};
use nerve_sim::{PayloadSchedule, Tick, TickRecorder};

/// The run time the time series and plots show: the last minute of the run, from the
/// recording's current segment and the finished one before it. Bounded whatever the run's
/// length (a 5-minute run's whole CSV was 251 MB).
pub const TRACE_WINDOW_S: f64 = 60.0;

/// The rebuilt trace and which of its rows carry recorded estimates.
pub struct RebuiltTrace {
    pub trace: Trace,
    pub estimated: Vec<bool>,
}

/// What the last ticks of a recording hold: states, and estimates and references by tick.
struct LastTicks {
    states: Vec<StateSample>,
    telemetry: HashMap<u64, TelemetrySample>,
    references: HashMap<u64, ReferenceSample>,
}

/// The states, estimates and references of the last `rows` ticks of the recording: the
/// segments read oldest first, each message decoded as it is read and the window kept
/// bounded.
fn last_ticks(dir: &Path, rows: usize) -> Result<LastTicks, String> {
    let mut states: VecDeque<StateSample> = VecDeque::with_capacity(rows + 1);
    let mut telemetry: VecDeque<TelemetrySample> = VecDeque::new();
    let mut references: VecDeque<ReferenceSample> = VecDeque::with_capacity(rows + 1);
    let mut error = None;
    for segment in window_segments(dir)? {
        nerve_report::recording::visit_messages(&segment, |m| {
            if error.is_some() {
                return;
            }
            let decoded = match m.topic.as_str() {
                t if t == StateSample::TOPIC => cdr::decode::<StateSample>(&m.data).map(|s| {
                    states.push_back(s);
                    if states.len() > rows + 1 {
                        states.pop_front();
                    }
                }),
                t if t == TelemetrySample::TOPIC => {
                    cdr::decode::<TelemetrySample>(&m.data).map(|t| telemetry.push_back(t))
                }
                t if t == ReferenceSample::TOPIC => {
                    cdr::decode::<ReferenceSample>(&m.data).map(|r| references.push_back(r))
                }
                _ => Ok(()),
            };
            if let Err(e) = decoded {
                error = Some(format!("{}: {}: {e}", segment.display(), m.topic));
            }
            let oldest = states.front().map_or(0, |s| s.seq);
            while telemetry.front().is_some_and(|t| t.seq < oldest) {
                telemetry.pop_front();
            }
            while references.front().is_some_and(|r| r.seq < oldest) {
                references.pop_front();
            }
        })
        .map_err(|e| e.to_string())?;
    }
    if let Some(e) = error {
        return Err(e);
    }
    Ok(LastTicks {
        states: states.into(),
        telemetry: telemetry.into_iter().map(|t| (t.seq, t)).collect(),
        references: references.into_iter().map(|r| (r.seq, r)).collect(),
    })
}

/// The newest finished segment (if any) and the current one, oldest first.
fn window_segments(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let finished = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter_map(|name| {
            let number = name.strip_prefix("recording-")?.strip_suffix(".mcap")?;
            Some((number.parse::<u64>().ok()?, name))
        })
        .max();
    Ok(finished
        .map(|(_, name)| dir.join(name))
        .into_iter()
        .chain(std::iter::once(dir.join("recording.mcap")))
        .collect())
}

/// Writes timeseries.csv and the PNG plots of the run in `dir` from its recording (the last
/// [`TRACE_WINDOW_S`] of it), and returns the trace they were made from.
pub fn write_trace_outputs(cell: &CellConfig, dir: &Path) -> Result<RebuiltTrace, String> {
    let rows = (TRACE_WINDOW_S * cell.timing.rate_hz).round() as usize;
    // One state more than rows: tick k's applied torque arrives with state k + 1.
    let LastTicks {
        states,
        telemetry,
        references,
    } = last_ticks(dir, rows)?;
    let (n, dim) = (cell.joints(), cell.space_dim());
    let rate = cell.timing.rate_hz;
    let mut robot = cell.plant_robot();
    let mut payloads = PayloadSchedule::from_config(cell);
    let mut recorder = TickRecorder::new(cell);
    let mut trace = Trace::with_capacity(n, dim, cell.task_dim(), states.len());
    let mut estimated = Vec::with_capacity(states.len());
    let mut tm = Telemetry::new(dim);
    let mut reference = Reference::new(dim);
    // The run's end (the arm brought to rest) is shown, not measured.
    let cycles = cell.timing.cycles();
    let (mut q, mut dq, mut tau) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    // Tick k's torque is the one the plant reports having applied, in state k + 1.
    for pair in states.windows(2) {
        let (state, next) = (&pair[0], &pair[1]);
        if state.flags & flags::END != 0 {
            break;
        }
        let t = state.seq as f64 / rate;
        if cycles.is_some_and(|c| state.seq >= c) {
            trace.end_tracking();
        }
        payloads.apply_due(t, &mut robot);
        // The reference the supervisor checked this tick against (the last one it
        // recorded, for a tick whose reference the window lacks).
        if let Some(r) = references.get(&state.seq) {
            for i in 0..dim {
                reference.p[i] = r.p[i];
                reference.v[i] = r.v[i];
                reference.a[i] = r.a[i];
            }
        }
        q.as_mut_slice().copy_from_slice(&state.q[..n]);
        dq.as_mut_slice().copy_from_slice(&state.dq[..n]);
        tau.as_mut_slice().copy_from_slice(&next.tau_applied[..n]);
        estimated.push(telemetry.contains_key(&state.seq));
        if let Some(tel) = telemetry.get(&state.seq) {
            for i in 0..dim {
                for j in 0..dim {
                    tm.m_hat[(i, j)] = tel.m_hat[i * dim + j];
                    tm.c_hat[(i, j)] = tel.c_hat[i * dim + j];
                }
                tm.g_hat[i] = tel.g_hat[i];
            }
            tm.weight_norms = tel.weight_norms;
        }
        recorder.record(
            &mut trace,
            &robot,
            Tick {
                t,
                q: &q,
                dq: &dq,
                tau: &tau,
            },
            &reference,
            &tm,
        );
    }
    let csv = std::fs::File::create(dir.join("timeseries.csv"))
        .map_err(|e| format!("timeseries.csv: {e}"))?;
    trace
        .write_csv(csv)
        .map_err(|e| format!("timeseries.csv: {e}"))?;
    if trace.rows() > 0 {
        plots::write_plots(&trace, cell.controller.space.name(), &cell.name, dir)
            .map_err(|e| e.to_string())?;
    }
    Ok(RebuiltTrace { trace, estimated })
}
