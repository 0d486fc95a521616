//! `nerve plant CELL.toml`: the clock master. Wiring only: each tick it moves samples
//! between the ports, the plant adapter (nerve-plant's trait, built by [`crate::adapters`])
//! and the safety policy (nerve-plant's `SafetyPolicy`), which decides everything: the
//! deadlines, what counts as a miss, when to stop, what torque to apply.

use std::path::PathBuf;
use std::process::ExitCode;

use nerve_config::{CellConfig, LoopMode};
use nerve_ipc::{MAX_JOINTS, NO_JOINT, Ports, Role, StateSample, VerdictSample, flags};
use nerve_plant::{
    EndStep, MissHold, PlantAdapter, RunEnd, SafetyParams, SafetyPolicy, SupervisorStop,
    TorqueOffer, Verdict,
};
use nerve_report::{EndReport, HealthReport, PlantStatus, SafeStop};
use nerve_rt::{PeriodicClock, now_ns};

use crate::common::{
    AllocationCounter, CellArgs, Service, WARMUP_CYCLES, Wait, identity, secs_to_ns, setup_rt,
    stop_flag, stopped, write_json,
};
use crate::log::say;

pub fn run(args: &CellArgs, out: Option<&PathBuf>) -> Result<ExitCode, String> {
    let cell = args.load_for_plant()?;
    let ns = cell.namespace();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut adapter = crate::adapters::build(&cell, out.map(PathBuf::as_path))
        .map_err(|e| format!("the plant adapter cannot be built: {e}"))?;
    if cell.timing.mode == LoopMode::Lockstep && !adapter.supports_lockstep() {
        return Err(format!(
            "plant.adapter = \"{}\" moves real joints, which follow the clock whatever the loop \
             does: it cannot run in lockstep (loop.mode or --mode)",
            adapter.kind()
        ));
    }
    let ports = Ports::open(
        &ns,
        Role::Plant,
        &identity(&cell),
        crate::common::peer_blocks(&cell, Role::Controller),
        crate::common::peer_blocks(&cell, Role::Plant),
    )
    .map_err(|e| e.to_string())?;
    let _rt = setup_rt(&cell, "plant", &cell.timing.plant)?;
    let stop = stop_flag()?;

    // Every peer must be there before the clock starts: a controller that is still starting
    // is not a deadline miss.
    let give_up = now_ns() + secs_to_ns(cell.timing.start_timeout_s);
    say!(
        "plant",
        "namespace {ns}, waiting for the controller and the supervisor"
    );
    loop {
        let (controller, supervisor) = ports.peers_of_plant_present();
        if controller && supervisor {
            break;
        }
        if stopped(&stop) {
            return Ok(ExitCode::SUCCESS);
        }
        if now_ns() > give_up {
            return Err(format!(
                "no {} after {} s (loop.start_timeout_s): start `nerve controller` and `nerve supervisor` with namespace {ns}",
                if controller {
                    "supervisor"
                } else if supervisor {
                    "controller"
                } else {
                    "controller or supervisor"
                },
                cell.timing.start_timeout_s
            ));
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // Drop anything left from an earlier run in this namespace.
    while let Ok(Some(_)) = ports.receive_torque() {}
    while let Ok(Some(_)) = ports.receive_verdict() {}
    // The hardware is brought up once the peers are there, so drives are not enabled (and
    // holding a zero torque) while a controller takes its time to start.
    adapter
        .start()
        .map_err(|e| format!("the plant adapter did not start: {e}"))?;

    let mut service =
        Service::start(|p| format!("{} cycles, {} deadline misses", p.cycles, p.misses))?;
    let outcome = cycle_loop(&cell, &ports, adapter.as_mut(), &stop, &mut service);
    service.stopping();
    let disabled = adapter.stop();
    let status = status_of(&cell, &outcome, adapter.as_ref());
    say!(
        "plant",
        "{} cycles, {} deadline misses, {} overruns{}",
        status.cycles,
        status.deadline_misses,
        status.overruns,
        status
            .safe_stop
            .as_ref()
            .map(|s| format!(", SAFE STOP {} at seq {}: {}", s.reason, s.seq, s.detail))
            .unwrap_or_default()
    );
    if let Some(dir) = out {
        write_json(dir, PlantStatus::FILE, &status)?;
    }
    if let Err(e) = disabled {
        return Err(format!("the plant's end failed: {e}"));
    }
    Ok(if status.safe_stop.is_some() {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

/// What the loop leaves: plain numbers and the policy, described after the loop.
struct LoopOutcome {
    cycles: u64,
    policy: SafetyPolicy,
    run_end: RunEnd,
    cycle_allocations: Option<u64>,
    publish_failures: u64,
}

fn verdict(v: &VerdictSample) -> Verdict {
    Verdict {
        seq: v.seq,
        stop: (v.stop_reason != 0).then_some(SupervisorStop {
            code: v.stop_reason,
            index: v.index,
            seq: v.stop_seq,
            value: v.value,
            bound: v.bound,
        }),
    }
}

fn cycle_loop(
    cell: &CellConfig,
    ports: &Ports,
    adapter: &mut dyn PlantAdapter,
    stop: &std::sync::atomic::AtomicBool,
    service: &mut Service,
) -> LoopOutcome {
    let n = cell.joints();
    let cycles = cell.timing.cycles();
    let lockstep = cell.timing.mode == LoopMode::Lockstep;
    let wait = Wait::for_process(cell, &cell.timing.plant);
    let mut policy = SafetyPolicy::new(SafetyParams::from_cell(cell));
    let mut hold = MissHold::from_cell(cell);
    let mut run_end = RunEnd::from_cell(cell);
    let period_ns = policy.params().period_ns;
    let keep_alive_every = std::time::Duration::from_nanos(period_ns);
    let stall_at = cell
        .faults
        .loop_stall_at_s
        .map(|s| (s * cell.timing.rate_hz).round() as u64);

    let mut applied = [0.0; MAX_JOINTS];
    let mut last_roundtrip = 0u64;
    let mut clock = PeriodicClock::starting_now(period_ns);
    let mut allocations = AllocationCounter::new();
    let (mut published, mut publish_failures) = (0u64, 0u64);
    let mut k = 0u64;
    loop {
        if k == WARMUP_CYCLES {
            allocations.start();
        } else if k < WARMUP_CYCLES {
            ports.connect();
        }
        let (scheduled_ns, wake_ns) = if lockstep {
            (0, 0)
        } else {
            let wake = clock.wait();
            (wake.scheduled_ns, wake.woke_ns)
        };
        // The run's end (its duration, a signal) brings the arm to rest under control
        // first; a run in a safe stop ends with its hold, or at once on a signal.
        let over = cycles.is_some_and(|c| k >= c) || stopped(stop);
        if over && !policy.stopped() {
            run_end.begin(k);
        }
        if !policy.adapter_failed() {
            match adapter.measure(policy.measure_deadline(scheduled_ns, now_ns())) {
                Ok(m) => policy.measured(k, m),
                Err(fault) => policy.plant_fault(k, fault),
            }
        }
        let step = if policy.stopped() {
            EndStep::Running
        } else {
            run_end.observe(k, adapter.state().1)
        };
        if step == EndStep::TimedOut
            && let Some(began) = run_end.began()
        {
            policy.end_timeout(k, began);
        }
        let ending = run_end.began().is_some() && !policy.stopped();
        let end = step == EndStep::AtRest || policy.run_over(k) || (policy.stopped() && over);

        let mut state = state_sample(
            k,
            published,
            scheduled_ns,
            wake_ns,
            last_roundtrip,
            end,
            &policy,
            adapter,
            &applied,
        );
        if ending {
            state.flags |= flags::ENDING;
        }
        let published_ns = state.t_ns;
        // A peer that died mid-send must not stop the plant: the safe stop has to run.
        match ports.publish_state(&state) {
            Ok(()) => published += 1,
            Err(_) => publish_failures += 1,
        }
        if end {
            break;
        }

        // Tick k's torque, until its deadline; a stop verdict ends the wait too (the
        // controller stops commanding once it sees one). Once stopped, the adapter's stop
        // runs on its own: nobody is waited for any more.
        if !policy.stopped() {
            let deadline = policy.torque_deadline(k, scheduled_ns, published_ns);
            let answer = wait.until(
                deadline,
                || {
                    adapter.keep_alive();
                    let mut taken = false;
                    while let Ok(Some(t)) = ports.receive_torque() {
                        taken |= policy.offer_torque(k, t.seq, t.joints as usize, &t.tau)
                            == TorqueOffer::Taken;
                    }
                    if taken {
                        return Some(true);
                    }
                    while let Ok(Some(v)) = ports.receive_verdict() {
                        policy.offer_verdict(k, verdict(&v));
                    }
                    policy.stopped().then_some(false)
                },
                // At most a period at a time: while it waits for the first torque (up to
                // the start timeout) the adapter keeps the hardware's watchdogs fed.
                |timeout| {
                    let _ = ports.wait_torque_event(timeout.min(keep_alive_every));
                },
            );
            match answer {
                Some(true) => last_roundtrip = now_ns().saturating_sub(published_ns),
                // Stopped by the supervisor while waiting: the adapter's stop takes over.
                Some(false) => {}
                None => {
                    last_roundtrip = 0;
                    let (q, dq) = adapter.state();
                    policy.torque_missing(k, hold.target(q, dq));
                }
            }
        }

        // The supervisor's verdicts: its heartbeat, and possibly its stop. The first
        // exchange and every lockstep tick wait for their own verdict.
        if policy.waits_for_verdict(k) {
            let give_up = policy.verdict_deadline(k, now_ns());
            while !policy.has_verdict_for(k) && now_ns() < give_up {
                adapter.keep_alive();
                while let Ok(Some(v)) = ports.receive_verdict() {
                    policy.offer_verdict(k, verdict(&v));
                }
                if !policy.has_verdict_for(k) {
                    if lockstep {
                        // Normal scheduling in lockstep: yielding hands the core over.
                        std::thread::yield_now();
                    } else {
                        // The realtime handshake: a SCHED_FIFO yield would never let the
                        // lower-priority supervisor run on this core, so sleep instead.
                        std::thread::sleep(std::time::Duration::from_micros(100));
                    }
                }
            }
            if !policy.has_verdict_for(k) {
                policy.verdict_missing(k);
            }
        } else {
            while let Ok(Some(v)) = ports.receive_verdict() {
                policy.offer_verdict(k, verdict(&v));
            }
            if !lockstep {
                policy.check_heartbeat(k);
            }
        }

        if policy.stopped() && !adapter.is_stopping() {
            adapter.safe_stop();
        }
        match adapter.apply(policy.command()) {
            Ok(a) => applied[..n].copy_from_slice(a),
            // The policy ends the run with the next tick: a failed plant cannot brake.
            Err(fault) => policy.plant_fault(k, fault),
        }
        k += 1;
        service.progress.publish(k, policy.misses(), f64::NAN);
        if k == 1 {
            // The handshake is over: the clock starts now.
            clock = PeriodicClock::starting_now(period_ns);
            service.ready();
        }
        if stall_at == Some(k) {
            // Fault injection: the loop thread hangs (a watchdog must notice).
            while !stopped(stop) {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
        }
        if !lockstep && clock.scheduled_ns() + period_ns < now_ns() {
            // An overrun of more than a period: do not burst through the backlog.
            policy.overrun(clock.skip_to_now());
        }
    }
    LoopOutcome {
        cycle_allocations: allocations.count(),
        cycles: k,
        policy,
        run_end,
        publish_failures,
    }
}

/// The state sample of tick `k`: the adapter's measurement, the policy's counters and
/// latched stop, the adapter's health.
#[allow(clippy::too_many_arguments)]
fn state_sample(
    k: u64,
    index: u64,
    scheduled_ns: u64,
    wake_ns: u64,
    roundtrip_ns: u64,
    end: bool,
    policy: &SafetyPolicy,
    adapter: &dyn PlantAdapter,
    applied: &[f64; MAX_JOINTS],
) -> StateSample {
    let health = adapter.health();
    let mut state = StateSample {
        seq: k,
        index,
        scheduled_ns,
        wake_ns,
        roundtrip_ns,
        misses: policy.misses(),
        overruns: policy.overruns(),
        incomplete_measurements: health.incomplete_measurements,
        transport_errors: health.transport_errors,
        measure_ns: adapter.measure_latency_ns(),
        joints: adapter.joints() as u32,
        flags: if end { flags::END } else { 0 },
        health: health.status as u32,
        fault_joint: NO_JOINT,
        tau_applied: *applied,
        ..Default::default()
    };
    if let Some(f) = health.fault {
        state.fault_kind = f.kind.code();
        state.fault_joint = f.joint.map_or(NO_JOINT, |j| j as u32);
        state.fault_code = f.code.unwrap_or(0);
    }
    if let Some(l) = policy.latched() {
        state.flags |= flags::SAFE_STOP;
        state.stop_reason = l.cause.reason().code();
        state.stop_seq = l.seq;
    }
    let (q, dq) = adapter.state();
    let n = q.len();
    state.q[..n].copy_from_slice(q);
    state.dq[..n].copy_from_slice(dq);
    for (w, s) in state.statusword.iter_mut().zip(adapter.statuswords()) {
        *w = (*s).into();
    }
    state.t_ns = now_ns();
    state
}

fn status_of(cell: &CellConfig, o: &LoopOutcome, adapter: &dyn PlantAdapter) -> PlantStatus {
    let p = &o.policy;
    let health = adapter.health();
    let diagnostics = adapter.diagnostics();
    let (q, dq) = adapter.state();
    PlantStatus {
        adapter: adapter.kind().into(),
        cycles: o.cycles,
        deadline_misses: p.misses(),
        late_torques: p.late_torques(),
        rejected_torques: p.rejected_torques(),
        overruns: p.overruns(),
        skipped_ticks: p.skipped_ticks(),
        safe_stop: p.latched().map(|l| SafeStop {
            reason: l.cause.reason().name().into(),
            seq: l.seq,
            t_s: l.seq as f64 / cell.timing.rate_hz,
            detail: l.cause.describe(),
        }),
        at_rest: adapter.at_rest() || o.run_end.at_rest().is_some(),
        end: o.run_end.began().map(|began_seq| EndReport {
            began_seq,
            at_rest_seq: o.run_end.at_rest(),
        }),
        slewed_torques: p.slewed_torques(),
        health: HealthReport {
            status: health.status.name().into(),
            incomplete_measurements: health.incomplete_measurements,
            transport_errors: health.transport_errors,
            fault: health.fault.map(|f| f.to_string()),
            unused_frames: diagnostics
                .unused_frames
                .iter()
                .map(|(kind, n)| ((*kind).to_owned(), *n))
                .collect(),
            unused_frames_by_joint: diagnostics.unused_frames_by_joint,
            late_tpdos_by_joint: diagnostics.late_tpdos_by_joint,
            stale_tpdos_by_joint: diagnostics.stale_tpdos_by_joint,
            emcy_warnings_by_joint: diagnostics.emcy_warnings_by_joint,
            last_emcy_warning_by_joint: diagnostics.last_emcy_warning_by_joint,
            emcy_warning_active_by_joint: diagnostics.emcy_warning_active_by_joint,
            status_bits_by_joint: diagnostics
                .status_bits_by_joint
                .iter()
                .map(|b| nerve_report::StatusBitsReport {
                    cycles: b.cycles,
                    warning: b.warning,
                    not_remote: b.not_remote,
                    internal_limit: b.internal_limit,
                    follows_reported: b.follows_reported,
                })
                .collect(),
            device_name_by_joint: diagnostics.device_name_by_joint,
            brake_by_joint: diagnostics
                .brake_by_joint
                .iter()
                .map(|c| nerve_report::BrakeReport {
                    holding_brake: c.holding_brake,
                    moved_rad: c.moved_rad,
                    failed: c.failed(),
                })
                .collect(),
            sync_answer_us_by_joint: diagnostics
                .sync_answer_us_by_joint
                .iter()
                .map(|a| {
                    a.map(|(median_us, worst_us)| nerve_report::SyncAnswerReport {
                        median_us,
                        worst_us,
                    })
                })
                .collect(),
        },
        cycle_allocations: o.cycle_allocations,
        publish_failures: o.publish_failures,
        final_q: q.to_vec(),
        final_dq: dq.to_vec(),
    }
}
