//! After a real-time run: the same time series and plots `nerve sim` leaves, rebuilt from the
//! recording (off the real-time path, once the loop has ended).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::DVector;
use nerve_config::CellConfig;
use nerve_control::Telemetry;
use nerve_ipc::{Fields, StateSample, TelemetrySample, cdr, flags};
use nerve_report::recording::{RecordedMessage, read_messages};
use nerve_report::{Trace, plots};
use nerve_sim::{PayloadSchedule, Tick, TickRecorder};

/// The most ticks rebuilt into the trace: the last 10 minutes at 1 kHz of the recording's
/// current segment (`supervisor.recording_rotate_s` keeps a segment about that long).
const MAX_ROWS: usize = 600_000;

/// The rebuilt trace and which of its rows carry recorded estimates.
pub struct RebuiltTrace {
    pub trace: Trace,
    pub estimated: Vec<bool>,
}

/// The recording's samples of one topic, typed.
fn samples<T: Fields>(messages: &[RecordedMessage]) -> Result<Vec<T>, String> {
    messages
        .iter()
        .filter(|m| m.topic == T::TOPIC)
        .map(|m| cdr::decode::<T>(&m.data).map_err(|e| format!("{}: {e}", T::TOPIC)))
        .collect()
}

/// Writes timeseries.csv and the PNG plots of the run in `dir` from its recording.mcap (the
/// current segment; its last [`MAX_ROWS`] ticks), and returns the trace they were made from.
pub fn write_trace_outputs(cell: &CellConfig, dir: &Path) -> Result<RebuiltTrace, String> {
    let messages = read_messages(&dir.join("recording.mcap")).map_err(|e| e.to_string())?;
    let mut states: Vec<StateSample> = samples(&messages)?;
    if states.len() > MAX_ROWS {
        states.drain(..states.len() - MAX_ROWS);
    }
    let telemetry: HashMap<u64, TelemetrySample> = samples::<TelemetrySample>(&messages)?
        .into_iter()
        .map(|t| (t.seq, t))
        .collect();
    let (n, dim) = (cell.joints(), cell.space_dim());
    let rate = cell.timing.rate_hz;
    let mut robot = cell.plant_robot();
    let mut payloads = PayloadSchedule::from_config(cell);
    let mut recorder = TickRecorder::new(cell);
    let mut trace = Trace::with_capacity(n, dim, states.len());
    let mut estimated = Vec::with_capacity(states.len());
    let mut tm = Telemetry::new(dim);
    let (mut q, mut dq, mut tau) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    // Tick k's torque is the one the plant reports having applied, in state k + 1.
    for pair in states.windows(2) {
        let (state, next) = (&pair[0], &pair[1]);
        if state.flags & flags::END != 0 {
            break;
        }
        let t = state.seq as f64 / rate;
        payloads.apply_due(t, &mut robot);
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
