//! `nerve controller CELL.toml`: waits for each state, computes the torque answering it with
//! the cell's controller (the same object `nerve sim` runs), publishes torque and telemetry.
//! It stops commanding once the plant or the supervisor reports a safe stop.

use std::process::ExitCode;

use nalgebra::DVector;
use nerve_control::Controller;
use nerve_ipc::{MAX_JOINTS, Ports, Role, StateSample, TelemetrySample, TorqueSample, flags};
use nerve_rt::now_ns;

use crate::common::{CellArgs, Wait, allocations, secs_to_ns, setup_rt, stop_flag, stopped};

/// How long without a state, once running, before the controller concludes the plant is gone.
const PLANT_SILENT_S: f64 = 5.0;

pub fn run(args: &CellArgs, out: Option<&std::path::Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let ns = cell.namespace();
    let ports = Ports::open(
        &ns,
        Role::Controller,
        crate::common::peer_blocks(&cell, Role::Controller),
        crate::common::peer_blocks(&cell, Role::Plant),
    )
    .map_err(|e| e.to_string())?;
    let mut controller = Controller::from_config(&cell);
    let _rt = setup_rt(&cell, "controller", &cell.timing.controller)?;
    let stop = stop_flag()?;
    let n = cell.joints();
    let rate = cell.timing.rate_hz;
    let wait = Wait::for_process(&cell, &cell.timing.controller);
    let nan_at = cell.faults.nan_torque_at_s;
    let silent_at = cell.faults.controller_silent_at_s;
    let (mut q, mut dq, mut tau) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let mut commanding = true;
    let mut nan_sent = false;
    let mut answered = 0u64;
    let mut allocs_from = None;
    let mut first = true;
    let mut last_state_ns = now_ns();
    eprintln!("nerve controller: namespace {ns}, waiting for the plant");
    loop {
        if stopped(&stop) {
            break;
        }
        let timeout = if first {
            cell.timing.start_timeout_s
        } else {
            PLANT_SILENT_S
        };
        let state: Option<StateSample> = wait.until(
            now_ns() + secs_to_ns(timeout.min(0.2)),
            || {
                // Only the newest state matters: answering an old one is answering too late.
                let mut newest = None;
                while let Ok(Some(s)) = ports.receive_state() {
                    newest = Some(s);
                }
                newest
            },
            |t| {
                let _ = ports.wait_state_event(t);
            },
        );
        let Some(state) = state else {
            // Nothing within 0.2 s: give up only when the plant never came or went silent.
            let silent_s = (now_ns() - last_state_ns) as f64 / 1e9;
            if silent_s > timeout {
                return Err(if first {
                    format!("no plant in namespace {ns} after {timeout} s (loop.start_timeout_s)")
                } else {
                    format!("no state from the plant for {PLANT_SILENT_S} s: the plant is gone")
                });
            }
            continue;
        };
        first = false;
        last_state_ns = now_ns();
        if state.flags & flags::END != 0 {
            break;
        }
        let received_ns = now_ns();
        if answered == 10 {
            allocs_from = Some(allocations());
        }
        while let Ok(Some(v)) = ports.receive_verdict() {
            if v.stop_reason != 0 {
                commanding = false;
            }
        }
        if state.flags & flags::SAFE_STOP != 0 {
            commanding = false;
        }
        let t = state.seq as f64 / rate;
        if !commanding || silent_at.is_some_and(|s| t >= s) {
            continue;
        }
        q.as_mut_slice().copy_from_slice(&state.q[..n]);
        dq.as_mut_slice().copy_from_slice(&state.dq[..n]);
        controller.step(t, &q, &dq, &mut tau);
        let compute_ns = now_ns() - received_ns;
        let mut out = TorqueSample {
            seq: state.seq,
            state_received_ns: received_ns,
            compute_ns,
            joints: n as u32,
            ..Default::default()
        };
        out.tau[..n].copy_from_slice(tau.as_slice());
        if !nan_sent && nan_at.is_some_and(|at| t >= at) {
            out.tau[0] = f64::NAN;
            nan_sent = true;
        }
        out.t_ns = now_ns();
        ports.publish_torque(&out).map_err(|e| e.to_string())?;
        ports
            .publish_telemetry(&telemetry(&controller, state.seq))
            .map_err(|e| e.to_string())?;
        answered += 1;
    }
    let cycle_allocations = allocs_from.map(|a| allocations() - a).unwrap_or(0);
    eprintln!(
        "nerve controller: answered {answered} states, {cycle_allocations} allocations after the first 10 cycles"
    );
    if let Some(dir) = out {
        let status =
            serde_json::json!({ "answered": answered, "cycle_allocations": cycle_allocations });
        let path = dir.join("controller-status.json");
        std::fs::write(&path, status.to_string())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn telemetry(controller: &Controller, seq: u64) -> TelemetrySample {
    let tm = controller.telemetry();
    let m = controller.dim();
    let mut s = TelemetrySample {
        seq,
        t_ns: now_ns(),
        dim: m as u32,
        weight_norms: tm.weight_norms,
        ..Default::default()
    };
    for a in 0..m.min(MAX_JOINTS) {
        s.e[a] = tm.e[a];
        s.r[a] = tm.r[a];
        s.g_hat[a] = tm.g_hat[a];
        for b in 0..m.min(MAX_JOINTS) {
            s.m_hat[a * m + b] = tm.m_hat[(a, b)];
            s.c_hat[a * m + b] = tm.c_hat[(a, b)];
        }
    }
    s
}
