//! After a real-time run: the same time series and plots `nerve sim` leaves, rebuilt from the
//! recording (off the real-time path, once the loop has ended).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::DVector;
use nerve_config::{CellConfig, Space};
use nerve_control::Telemetry;
use nerve_ipc::flags;
use nerve_model::Manipulator;
use nerve_report::recording::read_messages;
use nerve_report::{Trace, plots};
use nerve_sim::{Tick, TickRecorder};
use serde_json::Value;

/// Longest run (ticks) whose trace is rebuilt in memory: 10 minutes at 1 kHz.
const MAX_ROWS: usize = 600_000;

fn floats(v: &Value) -> impl Iterator<Item = f64> + '_ {
    v.as_array()
        .into_iter()
        .flatten()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
}

/// Writes timeseries.csv and the PNG plots of the run in `dir` from its recording.mcap.
pub fn write_trace_outputs(cell: &CellConfig, dir: &Path) -> Result<(), String> {
    let messages = read_messages(&dir.join("recording.mcap")).map_err(|e| e.to_string())?;
    let states: Vec<&Value> = messages
        .iter()
        .filter(|m| m.topic == "/state")
        .map(|m| &m.message)
        .collect();
    if states.len() > MAX_ROWS {
        return Err(format!(
            "{} ticks: too long to plot (limit {MAX_ROWS}); recording.mcap has them all",
            states.len()
        ));
    }
    let telemetry: HashMap<u64, &Value> = messages
        .iter()
        .filter(|m| m.topic == "/telemetry")
        .filter_map(|m| Some((m.message["seq"].as_u64()?, &m.message)))
        .collect();
    let (n, dim) = (cell.joints(), cell.space_dim());
    let rate = cell.timing.rate_hz;
    let mut robot = cell.plant_robot();
    let mut payloads = cell.plant.payload.clone();
    payloads.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    let mut next_payload = 0;
    let mut recorder = TickRecorder::new(cell);
    let mut trace = Trace::with_capacity(n, dim, states.len());
    let mut tm = Telemetry::new(dim);
    let (mut q, mut dq, mut tau) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    // Tick k's torque is the one the plant reports having applied, in state k + 1.
    for pair in states.windows(2) {
        let (state, next) = (pair[0], pair[1]);
        if state["flags"].as_u64().unwrap_or(0) & flags::END as u64 != 0 {
            break;
        }
        let seq = state["seq"].as_u64().unwrap_or(0);
        let t = seq as f64 / rate;
        while payloads.get(next_payload).is_some_and(|p| p.at_s <= t) {
            robot.set_link_mass(payloads[next_payload].link - 1, payloads[next_payload].mass);
            next_payload += 1;
        }
        q.iter_mut()
            .zip(floats(&state["q"]))
            .for_each(|(d, v)| *d = v);
        dq.iter_mut()
            .zip(floats(&state["dq"]))
            .for_each(|(d, v)| *d = v);
        tau.iter_mut()
            .zip(floats(&next["tau_applied"]))
            .for_each(|(d, v)| *d = v);
        if let Some(tel) = telemetry.get(&seq) {
            for (i, v) in floats(&tel["m_hat"]).enumerate().take(dim * dim) {
                tm.m_hat[(i / dim, i % dim)] = v;
            }
            for (i, v) in floats(&tel["c_hat"]).enumerate().take(dim * dim) {
                tm.c_hat[(i / dim, i % dim)] = v;
            }
            tm.g_hat
                .iter_mut()
                .zip(floats(&tel["g_hat"]))
                .for_each(|(d, v)| *d = v);
            tm.weight_norms
                .iter_mut()
                .zip(floats(&tel["weight_norms"]))
                .for_each(|(d, v)| *d = v);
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
        let space = match cell.controller.space {
            Space::Task => "task",
            Space::Joint => "joint",
        };
        plots::write_plots(&trace, space, &cell.name, dir).map_err(|e| e.to_string())?;
    }
    Ok(())
}
