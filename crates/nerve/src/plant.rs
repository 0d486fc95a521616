//! `nerve plant CELL.toml`: the clock master. Per tick k it publishes the state s_k, waits
//! (until a deadline inside the period) for the torque answering seq k, applies it over the
//! period through the plant adapter, and watches the supervisor's verdict stream.
//!
//! A late or missing torque holds the previous one and counts a miss; `max_missed_cycles`
//! consecutive misses, a non-finite torque, a silent supervisor or a supervisor's stop latch a
//! safe stop, which the adapter executes whatever the controller does. Torque is clamped to
//! `robot.torque_limit` here, whatever the controller sends.

use std::path::PathBuf;
use std::process::ExitCode;

use nalgebra::DVector;
use nerve_config::{CellConfig, LoopMode};
use nerve_ipc::{MAX_JOINTS, Ports, Role, StateSample, StopReason, TorqueSample, flags};
use nerve_rt::{PeriodicClock, now_ns};
use nerve_sim::{PlantAdapter, SimAdapter};
use serde::Serialize;

use crate::common::{CellArgs, Wait, allocations, secs_to_ns, setup_rt, stop_flag, stopped};

/// What the plant reports at the end (plant-status.json in the run directory).
#[derive(Debug, Serialize)]
pub struct PlantStatus {
    pub cycles: u64,
    pub deadline_misses: u64,
    pub safe_stop: Option<PlantStop>,
    pub at_rest: bool,
    /// Heap allocations on the loop thread after the first ten cycles (must be 0).
    pub cycle_allocations: u64,
    /// States iceoryx2 refused to send (a peer died mid-delivery).
    pub publish_failures: u64,
    pub final_q: Vec<f64>,
    pub final_dq: Vec<f64>,
}

#[derive(Debug, Serialize, Clone)]
pub struct PlantStop {
    pub reason: String,
    pub seq: u64,
    pub t_s: f64,
    pub detail: String,
}

pub fn run(args: &CellArgs, out: Option<&PathBuf>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let ns = cell.namespace();
    let ports = Ports::open(
        &ns,
        Role::Plant,
        crate::common::peer_blocks(&cell, Role::Controller),
        crate::common::peer_blocks(&cell, Role::Plant),
    )
    .map_err(|e| e.to_string())?;
    let mut adapter = SimAdapter::from_config(&cell);
    adapter.start().map_err(|e| e.to_string())?;
    let _rt = setup_rt(&cell, "plant", &cell.timing.plant)?;
    let stop = stop_flag()?;

    // Every peer must be there before the clock starts: a controller that is still starting
    // is not a deadline miss.
    let give_up = now_ns() + secs_to_ns(cell.timing.start_timeout_s);
    eprintln!("nerve plant: namespace {ns}, waiting for the controller and the supervisor");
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

    let status = cycle_loop(&cell, &ports, &mut adapter, &stop)?;
    eprintln!(
        "nerve plant: {} cycles, {} deadline misses{}",
        status.cycles,
        status.deadline_misses,
        status
            .safe_stop
            .as_ref()
            .map(|s| format!(", SAFE STOP {} at seq {}: {}", s.reason, s.seq, s.detail))
            .unwrap_or_default()
    );
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let path = dir.join("plant-status.json");
        std::fs::write(
            &path,
            serde_json::to_string_pretty(&status).expect("serialises"),
        )
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(if status.safe_stop.is_some() {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

/// The plant's safety state: the latched stop (first reason wins) and the verdict stream.
struct Safety {
    /// Reason, the seq it refers to, detail.
    stop: Option<(StopReason, u64, String)>,
    /// The cycle the stop was latched on (the hold time counts from here).
    stop_cycle: Option<u64>,
    last_verdict_ns: u64,
    last_verdict_seq: Option<u64>,
}

impl Safety {
    fn new() -> Self {
        Self {
            stop: None,
            stop_cycle: None,
            last_verdict_ns: now_ns(),
            last_verdict_seq: None,
        }
    }

    fn stopped(&self) -> bool {
        self.stop.is_some()
    }

    /// Latches a stop at cycle `k` unless one is latched already.
    fn latch(&mut self, k: u64, reason: StopReason, seq: u64, detail: impl FnOnce() -> String) {
        if self.stop.is_none() {
            self.stop = Some((reason, seq, detail()));
            self.stop_cycle = Some(k);
        }
    }

    fn has_verdict_for(&self, k: u64) -> bool {
        self.last_verdict_seq.is_some_and(|s| s >= k)
    }

    /// Drains the verdicts: the supervisor's heartbeat, and possibly its stop.
    fn take_verdicts(&mut self, ports: &Ports, k: u64) {
        while let Ok(Some(v)) = ports.receive_verdict() {
            self.last_verdict_ns = now_ns();
            self.last_verdict_seq = Some(v.seq);
            if v.stop_reason != 0 {
                let reason = StopReason::from_wire(v.stop_reason);
                self.latch(k, reason, v.stop_seq, || {
                    format!(
                        "supervisor: {} (value {:.4e}, bound {:.4e})",
                        reason.name(),
                        v.value,
                        v.bound
                    )
                });
            }
        }
    }
}

fn cycle_loop(
    cell: &CellConfig,
    ports: &Ports,
    adapter: &mut SimAdapter,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<PlantStatus, String> {
    let n = cell.joints();
    let rate = cell.timing.rate_hz;
    let period_ns = (1e9 / rate).round() as u64;
    let cycles = cell.timing.cycles();
    let lockstep = cell.timing.mode == LoopMode::Lockstep;
    let wait = Wait::for_process(cell, &cell.timing.plant);
    let deadline_ns = (cell.plant.deadline_fraction * period_ns as f64) as u64;
    let lockstep_timeout_ns = secs_to_ns(cell.plant.lockstep_timeout_s);
    let start_timeout_ns = secs_to_ns(cell.timing.start_timeout_s);
    let heartbeat_ns = (cell.supervisor.heartbeat_timeout_ms * 1e6) as u64;
    let max_missed = cell.plant.max_missed_cycles as u64;
    let hold_cycles = (cell.plant.safe_stop_hold_s * rate).round() as u64;
    let limit = cell
        .robot
        .torque_limit
        .as_ref()
        .map(|l| l.resolve(n))
        .unwrap_or_else(|| vec![f64::INFINITY; n]);

    let mut tau = DVector::zeros(n);
    let mut applied = [0.0; MAX_JOINTS];
    let mut safety = Safety::new();
    let (mut misses, mut consecutive, mut last_roundtrip) = (0u64, 0u64, 0u64);
    let mut clock = PeriodicClock::starting_now(period_ns);
    let mut allocs_from = None;
    let mut publish_failures = 0u64;
    let mut k = 0u64;
    loop {
        if k == 10 {
            allocs_from = Some(allocations());
        }
        let (scheduled_ns, wake_ns) = if lockstep {
            (0, 0)
        } else {
            let wake = clock.wait();
            (wake.scheduled_ns, wake.woke_ns)
        };
        // After a safe stop the run goes on for the hold time (braking, then holding).
        let end =
            k >= cycles || stopped(stop) || safety.stop_cycle.is_some_and(|s| k >= s + hold_cycles);
        let (q, dq) = adapter.state();
        let mut state = StateSample {
            seq: k,
            t_ns: 0,
            scheduled_ns,
            wake_ns,
            roundtrip_ns: last_roundtrip,
            misses,
            joints: n as u32,
            flags: if end { flags::END } else { 0 },
            ..Default::default()
        };
        if let Some((reason, seq, _)) = &safety.stop {
            state.flags |= flags::SAFE_STOP;
            state.stop_reason = *reason as u32;
            state.stop_seq = *seq;
        }
        state.q[..n].copy_from_slice(q.as_slice());
        state.dq[..n].copy_from_slice(dq.as_slice());
        state.tau_applied = applied;
        state.t_ns = now_ns();
        let published_ns = state.t_ns;
        // A peer that died mid-send must not stop the plant: the safe stop has to run.
        if ports.publish_state(&state).is_err() {
            publish_failures += 1;
        }
        if end {
            break;
        }

        // Once stopped, the brake runs on its own: nobody is waited for any more.
        let stopping = safety.stopped();
        // The torque answering seq k, until the deadline; older ones are stale.
        // The first exchange is a handshake: every peer's connections are set up lazily on its
        // first samples, so tick 0 waits as long as a start may take, and the clock starts
        // after it.
        let first = k == 0;
        let waited_s = if first {
            cell.timing.start_timeout_s
        } else {
            cell.plant.lockstep_timeout_s
        };
        let torque_deadline = if stopping {
            0
        } else if first {
            published_ns + start_timeout_ns
        } else if lockstep {
            published_ns + lockstep_timeout_ns
        } else {
            // Woken late (a stall of the plant's own), the controller still gets half a
            // window: its answer cannot be early for a state it has not been sent.
            (scheduled_ns + deadline_ns).max(published_ns + deadline_ns / 2)
        };
        // A stop verdict ends the wait too: the controller stops commanding once it sees one.
        let answer: Option<Option<TorqueSample>> = wait.until(
            torque_deadline,
            || {
                let mut found = None;
                while let Ok(Some(t)) = ports.receive_torque() {
                    if t.seq == k {
                        found = Some(t);
                    }
                }
                if found.is_none() {
                    safety.take_verdicts(ports, k);
                    if safety.stopped() {
                        return Some(None);
                    }
                }
                found.map(Some)
            },
            |timeout| {
                let _ = ports.wait_torque_event(timeout);
            },
        );
        match answer {
            // Stopped by the supervisor while waiting: the brake takes over below.
            Some(None) => {}
            Some(Some(t)) => {
                last_roundtrip = now_ns().saturating_sub(published_ns);
                consecutive = 0;
                for j in 0..n {
                    tau[j] = t.tau[j];
                }
                if let Some(j) = tau.iter().position(|v| !v.is_finite()) {
                    safety.latch(k, StopReason::NonFiniteTorque, k, || {
                        format!("torque on joint {} was {}", j + 1, tau[j])
                    });
                    tau.fill(0.0);
                }
            }
            None if stopping => {}
            None => {
                // Hold the previous torque.
                last_roundtrip = 0;
                misses += 1;
                consecutive += 1;
                if lockstep || first {
                    safety.latch(k, StopReason::LockstepTimeout, k, || {
                        format!("no torque for seq {k} within {waited_s} s")
                    });
                } else if consecutive >= max_missed {
                    safety.latch(k, StopReason::DeadlineMiss, k, || {
                        format!("{consecutive} consecutive torques missing or late")
                    });
                }
            }
        }

        // The supervisor's verdicts: its heartbeat, and possibly its stop.
        if (lockstep || first) && !stopping {
            let give_up = now_ns()
                + if first {
                    start_timeout_ns
                } else {
                    lockstep_timeout_ns
                };
            while !safety.has_verdict_for(k) && now_ns() < give_up {
                safety.take_verdicts(ports, k);
                if !safety.has_verdict_for(k) {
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
            if !safety.has_verdict_for(k) {
                safety.latch(k, StopReason::LockstepTimeout, k, || {
                    format!("no verdict for seq {k} within {waited_s} s")
                });
            }
        } else {
            safety.take_verdicts(ports, k);
            let silent_ns = now_ns().saturating_sub(safety.last_verdict_ns);
            if silent_ns > heartbeat_ns {
                safety.latch(k, StopReason::SupervisorSilent, k, || {
                    format!("no verdict for {:.1} ms", silent_ns as f64 / 1e6)
                });
            }
        }

        if safety.stopped() && !adapter.is_stopped() {
            adapter.safe_stop();
        }
        for j in 0..n {
            tau[j] = tau[j].clamp(-limit[j], limit[j]);
        }
        match adapter.cycle(&tau) {
            Ok(a) => applied[..n].copy_from_slice(a.as_slice()),
            Err(e) => {
                safety.latch(k, StopReason::PlantFault, k, || e.to_string());
                // A failed simulator cannot brake: end the run now.
                k += 1;
                continue;
            }
        }
        k += 1;
        if k == 1 {
            clock = PeriodicClock::starting_now(period_ns);
            safety.last_verdict_ns = now_ns();
        }
        if !lockstep && clock.scheduled_ns() + period_ns < now_ns() {
            // An overrun of more than a period: do not burst through the backlog.
            clock.skip_to_now();
        }
    }
    let cycle_allocations = allocs_from.map(|a| allocations() - a).unwrap_or(0);
    let (q, dq) = adapter.state();
    Ok(PlantStatus {
        cycles: k,
        deadline_misses: misses,
        safe_stop: safety.stop.map(|(reason, seq, detail)| PlantStop {
            reason: reason.name().into(),
            seq,
            t_s: seq as f64 / rate,
            detail,
        }),
        at_rest: adapter.at_rest(),
        cycle_allocations,
        publish_failures,
        final_q: q.iter().copied().collect(),
        final_dq: dq.iter().copied().collect(),
    })
}
