//! `nerve controller CELL.toml`: waits for each state, takes the reference from the cell's
//! motion generator (started at the first state, changed by the commands the broker hands
//! over), computes the torque answering the state with the cell's controller (the same
//! objects `nerve sim` runs), publishes torque, telemetry and every command it starts (for
//! the supervisor's own generator). The command broker (nerve-broker) serves the clients on
//! a thread of its own under normal scheduling; the loop only moves samples between the
//! ports, two lock-free queues and the libraries. It stops commanding once the plant or the
//! supervisor reports a safe stop, holds when the run ends, and gives up (exit 1) when the
//! plant never comes or goes silent.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use nalgebra::DVector;
use nerve_broker::queue::{ASAP, Inbound, LoopEnd, MAX_PER_TICK, Outbound};
use nerve_config::Space;
use nerve_control::Controller;
use nerve_ipc::{
    MAX_JOINTS, MotionRecord, Ports, Role, StateSample, StatusSample, TelemetrySample,
    TorqueSample, flags, source, status_flags,
};
use nerve_motion::{Command, CommandKind, Motion, Reason, Refusal, SpaceMap};
use nerve_rt::now_ns;
use serde::Serialize;

use crate::common::{
    AllocationCounter, CellArgs, Service, WARMUP_CYCLES, Wait, identity, plant_timeout_ns,
    secs_to_ns, setup_rt, stop_flag, stopped, write_json,
};
use crate::log::say;

/// The longest single wait, so a signal is noticed promptly.
const WAIT_SLICE_NS: u64 = 50_000_000;
/// The broker's thread: iceoryx2 ports, a socket server and JSON lines for the events (locked
/// in full under mlockall, so no more than it needs).
const BROKER_STACK_BYTES: usize = 1 << 20;

/// controller-status.json.
#[derive(Debug, Serialize)]
struct ControllerStatus {
    answered: u64,
    /// States that were not this cell's (another joint count): dropped.
    rejected_states: u64,
    /// Heap allocations on the loop thread from the tenth state to the end of the loop
    /// (must be 0; null for a run shorter than that).
    cycle_allocations: Option<u64>,
    /// Commands the loop started, and refused (late, stale, stopped, cannot plan).
    commands_started: u64,
    commands_refused: u64,
    /// Servo targets the loop dropped as older than `commands.servo_max_age_ms`.
    stale_servo: u64,
    /// Status samples and results the loop dropped because the broker was behind.
    broker_dropped: u64,
    /// What the broker counted (clients, claims, refusals), once it has stopped.
    broker: Option<nerve_broker::BrokerReport>,
    /// Why the controller gave up, if it did.
    error: Option<String>,
}

/// What the loop counts about commands.
#[derive(Default)]
struct CommandCounts {
    started: u64,
    refused: u64,
    stale: u64,
    records: u64,
    /// The newest command taken: sent, brokered, taken (CLOCK_MONOTONIC).
    last: (u64, u64, u64),
    /// The active command's client.
    client: u64,
}

pub fn run(args: &CellArgs, out: Option<&std::path::Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let ns = cell.namespace();
    // The processes start in any order: the first one makes the run directory.
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let ports = Ports::open(
        &ns,
        Role::Controller,
        &identity(&cell),
        crate::common::peer_blocks(&cell, Role::Controller),
        crate::common::peer_blocks(&cell, Role::Plant),
    )
    .map_err(|e| e.to_string())?;
    let mut controller = Controller::from_config(&cell);
    let mut motion = Motion::new(&cell);
    let mut space = SpaceMap::new(&cell);
    let (mut queue, broker_end) = nerve_broker::queue::queues();
    let _rt = setup_rt(&cell, "controller", &cell.timing.controller)?;
    let stop = stop_flag()?;
    // Spawned after the real-time set-up: it drops to normal scheduling itself.
    let broker_stop = Arc::new(AtomicBool::new(false));
    let broker = {
        let (cell, out, stop) = (cell.clone(), out.map(|d| d.to_owned()), broker_stop.clone());
        let (ready_tx, ready) = std::sync::mpsc::sync_channel(1);
        // Off the loop's CPU (it inherited the pinning): clients never wait for the loop to
        // sleep, and the loop's CPU is the loop's.
        let pinned: Vec<usize> = cell.timing.controller.cpu.into_iter().collect();
        let handle = nerve_rt::spawn_normal_thread("broker", BROKER_STACK_BYTES, move || {
            if let Err(e) = nerve_rt::leave_cpus(&pinned) {
                eprintln!("nerve controller: the broker stays on the loop's CPU: {e}");
            }
            nerve_broker::serve(&cell, broker_end, out.as_deref(), &stop, ready_tx)
        })
        .map_err(|e| format!("cannot start the command broker's thread: {e}"))?;
        match ready.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(format!("the command broker cannot start: {e}")),
            Err(_) => return Err("the command broker's thread ended at start".into()),
        }
        handle
    };
    let n = cell.joints();
    let rate = cell.timing.rate_hz;
    let wait = Wait::for_process(&cell, &cell.timing.controller);
    let nan_at = cell.faults.nan_torque_at_s;
    let silent_at = cell.faults.controller_silent_at_s;
    let start_timeout_ns = secs_to_ns(cell.timing.start_timeout_s);
    let plant_timeout_ns = plant_timeout_ns(&cell);
    let servo_max_age_ns = secs_to_ns(cell.commands.servo_max_age_ms * 1e-3);
    let tolerance = cell.motion.as_ref().map_or(0.0, |m| m.tolerance);
    let (mut q, mut dq, mut tau) = (DVector::zeros(n), DVector::zeros(n), DVector::zeros(n));
    let mut commanding = true;
    let mut ending = false;
    let mut nan_sent = false;
    let (mut states, mut answered, mut rejected) = (0u64, 0u64, 0u64);
    let mut telemetry_sent = 0u64;
    let mut counts = CommandCounts::default();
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
        } else {
            ports.connect();
        }
        while let Ok(Some(v)) = ports.receive_verdict() {
            if v.stop_reason != 0 {
                commanding = false;
            }
        }
        if state.flags & flags::SAFE_STOP != 0 {
            commanding = false;
        }
        let k = state.seq;
        let t = k as f64 / rate;
        q.as_mut_slice().copy_from_slice(&state.q[..n]);
        dq.as_mut_slice().copy_from_slice(&state.dq[..n]);
        if !motion.started() {
            let (p, v) = space.map(&state.q[..n], &state.dq[..n]);
            motion.start(k, &p, &v);
        }
        // The run's end: hold (once), and take no more motions.
        if state.flags & flags::ENDING != 0 && !ending {
            ending = true;
            start(
                &ports,
                &mut motion,
                &mut counts,
                &mut queue,
                k,
                &Inbound {
                    client: 0,
                    id: 0,
                    sent_ns: 0,
                    brokered_ns: 0,
                    at_seq: ASAP,
                    source: source::END,
                    command: Command::Hold,
                    generation: 0,
                },
            );
        }
        for _ in 0..MAX_PER_TICK {
            let Some(inbound) = queue.next_due(k) else {
                break;
            };
            let taken_ns = now_ns();
            counts.last = (inbound.sent_ns, inbound.brokered_ns, taken_ns);
            let refusal = if ending || !commanding {
                Some(Refusal::new(Reason::Stopped))
            } else if queue.superseded(&inbound) {
                Some(Refusal::new(Reason::Superseded))
            } else if inbound.at_seq != ASAP && inbound.at_seq < k {
                Some(Refusal::at(
                    Reason::Late,
                    0,
                    inbound.at_seq as f64,
                    k as f64,
                ))
            } else if inbound.command.kind() == CommandKind::Servo
                && taken_ns.saturating_sub(inbound.sent_ns) > servo_max_age_ns
            {
                counts.stale += 1;
                Some(Refusal::at(
                    Reason::Stale,
                    0,
                    taken_ns.saturating_sub(inbound.sent_ns) as f64 * 1e-6,
                    cell.commands.servo_max_age_ms,
                ))
            } else {
                None
            };
            match refusal {
                Some(refusal) => {
                    counts.refused += 1;
                    queue.send(Outbound::Refused {
                        client: inbound.client,
                        id: inbound.id,
                        refusal,
                    });
                }
                None => {
                    // A servo target is where its client's path was when it was sent:
                    // carried on to this tick's measurement (one clock, CLOCK_MONOTONIC), so
                    // targets that took longer or shorter to arrive still lie on one path.
                    let mut inbound = inbound;
                    let age_s = (state.t_ns as i128 - inbound.sent_ns as i128) as f64 * 1e-9;
                    inbound.command = inbound.command.carried_on(age_s);
                    start(&ports, &mut motion, &mut counts, &mut queue, k, &inbound)
                }
            }
        }
        if commanding && !silent_at.is_some_and(|s| t >= s) {
            let reference = motion.reference(k);
            controller.step(reference, &q, &dq, &mut tau);
            let compute_ns = now_ns() - received_ns;
            let mut out = TorqueSample {
                seq: k,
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
            // A plant or supervisor that died mid-delivery is the plant's business (it
            // stops); the controller keeps answering whoever is left.
            if ports.publish_torque(&out).is_ok() {
                answered += 1;
                service.progress.set_cycles(answered);
                service.ready();
            }
            if ports
                .publish_telemetry(&telemetry(&controller, k, telemetry_sent))
                .is_ok()
            {
                telemetry_sent += 1;
            }
        }
        // Clients hear of every tick, a stopped one included.
        queue.send(Outbound::Status(status(
            &state,
            &controller,
            &motion,
            &counts,
            tolerance,
            ending,
        )));
    }
    let cycle_allocations = allocations.count();
    service.stopping();
    broker_stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let broker = broker.join().ok().and_then(Result::ok);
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
        "answered {answered} states, {} allocations after the first {WARMUP_CYCLES}; {} commands started, {} refused",
        cycle_allocations.map_or("no count of".into(), |a| a.to_string()),
        counts.started,
        counts.refused
    );
    let status = ControllerStatus {
        answered,
        rejected_states: rejected,
        cycle_allocations,
        commands_started: counts.started,
        commands_refused: counts.refused,
        stale_servo: counts.stale,
        broker_dropped: queue.dropped,
        broker,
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

/// Starts `inbound` at tick `k` on the generator; the supervisor hears of it, the broker of
/// its fate.
fn start(
    ports: &Ports,
    motion: &mut Motion,
    counts: &mut CommandCounts,
    queue: &mut LoopEnd,
    k: u64,
    inbound: &Inbound,
) {
    match motion.apply(k, inbound.id, &inbound.command) {
        Ok(()) => {
            counts.started += 1;
            counts.client = inbound.client;
            let mut record = MotionRecord::of(
                k,
                inbound.id,
                inbound.client,
                inbound.source,
                motion.dim(),
                &inbound.command,
            );
            record.index = counts.records;
            record.t_ns = now_ns();
            if ports.publish_motion(&record).is_ok() {
                counts.records += 1;
            }
            queue.send(Outbound::Started {
                client: inbound.client,
                id: inbound.id,
                seq: k,
                kind: inbound.command.kind().code(),
            });
        }
        Err(refusal) => {
            counts.refused += 1;
            queue.send(Outbound::Refused {
                client: inbound.client,
                id: inbound.id,
                refusal,
            });
        }
    }
}

/// This tick's status for the clients (the broker adds who holds control).
fn status(
    state: &StateSample,
    controller: &Controller,
    motion: &Motion,
    counts: &CommandCounts,
    tolerance: f64,
    ending: bool,
) -> StatusSample {
    let tm = controller.telemetry();
    let m = motion.status();
    let dim = controller.dim();
    let n = controller.joints();
    let error = tm.e.norm();
    let mut s = StatusSample {
        seq: state.seq,
        t_ns: state.t_ns,
        command: m.command,
        command_client: if m.command == 0 { 0 } else { counts.client },
        joints: n as u32,
        dim: dim as u32,
        space: match controller.space() {
            Space::Joint => nerve_ipc::space::JOINT,
            Space::Task => nerve_ipc::space::TASK,
        },
        phase: m.phase.code(),
        kind: m.kind.map_or(0, CommandKind::code),
        progress: m.progress,
        error,
        stale: counts.stale,
        last_sent_ns: counts.last.0,
        last_brokered_ns: counts.last.1,
        last_taken_ns: counts.last.2,
        ..Default::default()
    };
    if state.flags & flags::SAFE_STOP != 0 {
        s.flags |= status_flags::SAFE_STOP;
    }
    if ending {
        s.flags |= status_flags::ENDING;
    }
    if m.finished && error < tolerance {
        s.flags |= status_flags::DONE;
    }
    s.q[..n].copy_from_slice(&state.q[..n]);
    s.dq[..n].copy_from_slice(&state.dq[..n]);
    s.tau[..n].copy_from_slice(&state.tau_applied[..n]);
    let r = motion.current();
    for i in 0..dim.min(MAX_JOINTS) {
        s.p[i] = tm.p[i];
        s.ref_p[i] = r.p[i];
        s.ref_v[i] = r.v[i];
        s.ref_a[i] = r.a[i];
    }
    s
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
