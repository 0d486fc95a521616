//! `nerve controller CELL.toml`: waits for each state, computes the torque answering it with
//! the cell's controller (the same object `nerve sim` runs), publishes torque and telemetry.
//! It stops commanding once the plant or the supervisor reports a safe stop, and gives up
//! (exit 1) when the plant never comes or goes silent.

use std::process::ExitCode;

use nalgebra::DVector;
use nerve_control::Controller;
use nerve_ipc::{MAX_JOINTS, Ports, Role, StateSample, TelemetrySample, TorqueSample, flags};
use nerve_rt::now_ns;
use serde::Serialize;

use crate::common::{
    AllocationCounter, CellArgs, Service, WARMUP_CYCLES, Wait, identity, plant_timeout_ns,
    secs_to_ns, setup_rt, stop_flag, stopped, write_json,
};
use crate::log::say;

/// The longest single wait, so a signal is noticed promptly.
const WAIT_SLICE_NS: u64 = 50_000_000;

/// controller-status.json.
#[derive(Debug, Serialize)]
struct ControllerStatus {
    answered: u64,
    /// States that were not this cell's (another joint count): dropped.
    rejected_states: u64,
    /// Heap allocations on the loop thread from the tenth state to the end of the loop
    /// (must be 0; null for a run shorter than that).
    cycle_allocations: Option<u64>,
    /// Why the controller gave up, if it did.
    error: Option<String>,
}

pub fn run(args: &CellArgs, out: Option<&std::path::Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let ns = cell.namespace();
    let ports = Ports::open(
        &ns,
        Role::Controller,
        &identity(&cell),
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
    let start_timeout_ns = secs_to_ns(cell.timing.start_timeout_s);
    let plant_timeout_ns = plant_timeout_ns(&cell);
    let (mut q, mut dq, mut tau) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let mut commanding = true;
    let mut nan_sent = false;
    let (mut states, mut answered, mut rejected) = (0u64, 0u64, 0u64);
    let mut telemetry_sent = 0u64;
    let mut allocations = AllocationCounter::new();
    let mut last_state: Option<(u64, u64)> = None;
    let started_ns = now_ns();
    let mut gone = None;
    let mut service = Service::start(|p| format!("{} states answered", p.cycles))?;
    say!("controller", "namespace {ns}, waiting for the plant");
    loop {
        if stopped(&stop) {
            break;
        }
        // The plant never came, or went silent.
        let silent_deadline = match last_state {
            None => started_ns.saturating_add(start_timeout_ns),
            Some((_, at)) => at.saturating_add(plant_timeout_ns),
        };
        let now = now_ns();
        if now > silent_deadline {
            gone = Some(last_state.map(|(seq, _)| seq));
            break;
        }
        let state: Option<StateSample> = wait.until(
            silent_deadline.min(now + WAIT_SLICE_NS),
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
            continue;
        };
        let received_ns = now_ns();
        last_state = Some((state.seq, received_ns));
        if state.flags & flags::END != 0 {
            break;
        }
        if state.joints as usize != n {
            rejected += 1;
            continue;
        }
        states += 1;
        if states > WARMUP_CYCLES {
            allocations.start();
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
            index: answered,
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
        // A plant or supervisor that died mid-delivery is the plant's business (it stops);
        // the controller keeps answering whoever is left.
        if ports.publish_torque(&out).is_ok() {
            answered += 1;
            service.progress.set_cycles(answered);
            service.ready();
        }
        if ports
            .publish_telemetry(&telemetry(&controller, state.seq, telemetry_sent))
            .is_ok()
        {
            telemetry_sent += 1;
        }
    }
    let cycle_allocations = allocations.count();
    service.stopping();
    let error = gone.map(|last| match last {
        None => format!(
            "no plant in namespace {ns} after {} s (loop.start_timeout_s)",
            cell.timing.start_timeout_s
        ),
        Some(seq) => format!(
            "no state from the plant for {} ms after seq {seq} (supervisor.plant_timeout_ms): the plant is gone",
            plant_timeout_ns / 1_000_000
        ),
    });
    say!(
        "controller",
        "answered {answered} states, {} allocations after the first {WARMUP_CYCLES}",
        cycle_allocations.map_or("no count of".into(), |a| a.to_string())
    );
    let status = ControllerStatus {
        answered,
        rejected_states: rejected,
        cycle_allocations,
        error: error.clone(),
    };
    if let Some(dir) = out {
        write_json(dir, "controller-status.json", &status)?;
    }
    match error {
        Some(e) => Err(e),
        None => Ok(ExitCode::SUCCESS),
    }
}

fn telemetry(controller: &Controller, seq: u64, index: u64) -> TelemetrySample {
    let tm = controller.telemetry();
    let m = controller.dim();
    let mut s = TelemetrySample {
        seq,
        index,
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
