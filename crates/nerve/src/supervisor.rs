//! `nerve supervisor CELL.toml`: subscribes to everything, evaluates the reference itself from
//! the config (it must not trust the controller's), checks the bounds, publishes a verdict per
//! state (its heartbeat), records timing histograms and every sample, and writes the run
//! directory: summary.json, *.hlog, recording.mcap, flight-recorder.mcap on a safe stop.
//!
//! The loop thread only copies samples, does arithmetic and hands records to a writer thread
//! through a bounded queue (`try_send`: a full queue counts a recording gap, it never blocks);
//! files are written by that thread, and the interval logs once a second.

use std::collections::VecDeque;
use std::path::Path;
use std::process::ExitCode;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};

use nalgebra::DVector;
use nerve_config::{CellConfig, LoopMode, Space};
use nerve_control::ErrorEvaluator;
use nerve_ipc::{
    Ports, Role, StateSample, StopReason, TelemetrySample, TorqueSample, VerdictSample, flags,
};
use nerve_report::metrics::MetricsAccumulator;
use nerve_report::plots::{self, LatencyCurve};
use nerve_report::recording::McapRecorder;
use nerve_report::{SafeStop, SampleCounts, Summary, create_run_dir};
use nerve_rt::now_ns;
use nerve_supervisor::checks::{BoundChecker, BoundKind};
use nerve_supervisor::histograms::{IntervalLogs, TimingHistograms};
use serde_json::json;

use crate::common::{CellArgs, Wait, allocations, setup_rt, stop_flag, stopped};
use crate::sim::controller_name;

/// Each histogram's whole-run percentile distribution, for latency.png.
type LatencyCurves = Vec<(&'static str, Vec<(f64, u64)>)>;

const HISTOGRAMS: [&str; 4] = [
    "wake_latency",
    "cycle_period",
    "roundtrip",
    "controller_compute",
];
const WAKE: usize = 0;
const PERIOD: usize = 1;
const ROUNDTRIP: usize = 2;
const COMPUTE: usize = 3;
/// Without a state for this long after the run started, the plant is gone.
const PLANT_SILENT_NS: u64 = 2_000_000_000;

/// What the loop hands the writer thread. Unboxed on purpose: the queue's slots are
/// allocated once, boxing would allocate per sample.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy)]
enum Record {
    State(StateSample),
    Torque(TorqueSample),
    Telemetry(TelemetrySample),
    Verdict(VerdictSample),
    /// Save the flight recorder now.
    SafeStop,
}

pub fn run(args: &CellArgs, out: Option<&Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let ns = cell.namespace();
    let dir = create_run_dir(out, Path::new(&cell.output.dir), &cell.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    let ports = Ports::open(
        &ns,
        Role::Supervisor,
        crate::common::peer_blocks(&cell, Role::Controller),
        crate::common::peer_blocks(&cell, Role::Plant),
    )
    .map_err(|e| e.to_string())?;
    let _rt = setup_rt(&cell, "supervisor", &cell.timing.supervisor)?;
    let stop = stop_flag()?;
    std::fs::copy(&args.cell, dir.join("cell.toml"))
        .map_err(|e| format!("cannot copy the config: {e}"))?;

    let (sender, receiver) = sync_channel::<Record>(1 << 16);
    let writer_dir = dir.clone();
    let flight_ns = (cell.supervisor.flight_recorder_s * 1e9) as u64;
    let writer = std::thread::Builder::new()
        .name("recorder".into())
        .stack_size(512 * 1024)
        .spawn(move || write_recordings(&writer_dir, receiver, flight_ns))
        .map_err(|e| format!("cannot start the recorder thread: {e}"))?;

    eprintln!(
        "nerve supervisor: namespace {ns}, run directory {}",
        dir.display()
    );
    let outcome = supervise(&cell, &ports, &dir, &sender, &stop);
    drop(sender);
    let recording = writer
        .join()
        .map_err(|_| "the recorder thread panicked".to_string())?;
    let (mut summary, cycle_allocations, curves) = outcome?;
    if let Err(e) = recording {
        summary.error.get_or_insert(format!("recording: {e}"));
    }
    // The time series and plots `nerve sim` leaves, from the recording, now that the loop is over.
    if let Err(e) = crate::outputs::write_trace_outputs(&cell, &dir) {
        eprintln!("nerve supervisor: no time series or plots: {e}");
    }
    let latency: Vec<LatencyCurve> = curves
        .iter()
        .map(|(name, points)| LatencyCurve { name, points })
        .collect();
    if let Err(e) = plots::write_latency_plot(&latency, &cell.name, &dir) {
        eprintln!("nerve supervisor: no latency plot: {e}");
    }
    let path = dir.join("summary.json");
    std::fs::write(&path, summary.to_json())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    let status = json!({ "cycle_allocations": cycle_allocations });
    let _ = std::fs::write(dir.join("supervisor-status.json"), status.to_string());
    eprintln!("nerve supervisor: summary written to {}", path.display());
    Ok(if summary.safe_stop.is_some() {
        ExitCode::from(2)
    } else if summary.error.is_some() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// The loop. Returns the summary and the allocations its per-sample work made.
fn supervise(
    cell: &CellConfig,
    ports: &Ports,
    dir: &Path,
    sender: &SyncSender<Record>,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<(Summary, u64, LatencyCurves), String> {
    let n = cell.joints();
    let rate = cell.timing.rate_hz;
    let robot = cell.plant_robot();
    let mut evaluator = ErrorEvaluator::new(cell);
    let mut metrics =
        MetricsAccumulator::new(n, cell.timing.duration_s, cell.output.settle_tolerance);
    let mut checker = BoundChecker::from_config(cell);
    let mut hists = TimingHistograms::new(&HISTOGRAMS);
    let start_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0);
    let mut logs = IntervalLogs::create(dir, &HISTOGRAMS, start_unix)
        .map_err(|e| format!("cannot create the interval logs: {e}"))?;
    let interval_ns = (cell.supervisor.histogram_interval_s * 1e9) as u64;
    let wait = Wait::for_process(cell, &cell.timing.supervisor);
    let realtime = cell.timing.mode == LoopMode::Realtime;
    let (mut q, mut dq) = (DVector::zeros(n), DVector::zeros(n));

    let mut pending: Option<(f64, f64)> = None;
    let mut expected_seq = 0u64;
    let (mut received, mut lost, mut published, mut recording_gaps) = (0u64, 0u64, 0u64, 0u64);
    let mut last_wake: Option<(u64, u64)> = None;
    let mut misses = 0u64;
    let mut safe_stop: Option<SafeStop> = None;
    let mut flight_saved = false;
    let mut ended = false;
    let mut error = None;
    let mut allocs = 0u64;
    let mut processed = 0u64;
    let started_ns = now_ns();
    let (mut last_state_ns, mut next_interval_ns, mut interval_index) =
        (0u64, started_ns + interval_ns, 0u64);
    let mut last_e = 0.0;
    let send = |r: Record, gaps: &mut u64| {
        if let Err(TrySendError::Full(_)) = sender.try_send(r) {
            *gaps += 1;
        }
    };

    while !ended {
        if stopped(stop) {
            error = Some("stopped by a signal before the plant ended the run".to_string());
            break;
        }
        let now = now_ns();
        let silent_since = if last_state_ns == 0 {
            started_ns
        } else {
            last_state_ns
        };
        let patience = if last_state_ns == 0 {
            (cell.timing.start_timeout_s * 1e9) as u64
        } else {
            PLANT_SILENT_NS
        };
        if now.saturating_sub(silent_since) > patience {
            error = Some(format!(
                "no state from the plant for {:.1} s: the plant is gone",
                patience as f64 / 1e9
            ));
            break;
        }
        if now >= next_interval_ns {
            let _ = logs.write_interval(
                &mut hists,
                interval_index as f64 * cell.supervisor.histogram_interval_s,
                cell.supervisor.histogram_interval_s,
            );
            interval_index += 1;
            next_interval_ns += interval_ns;
            eprintln!(
                "nerve supervisor: t = {:5.1} s  {:>7} cycles  {} misses  |e| = {:.3e} {}{}",
                expected_seq as f64 / rate,
                expected_seq,
                misses,
                last_e,
                if cell.controller.space == Space::Task {
                    "m"
                } else {
                    "rad"
                },
                if safe_stop.is_some() {
                    "  SAFE STOP"
                } else {
                    ""
                }
            );
        }
        // The poll does all the work; the result only ends the wait early.
        let _ = wait.until(
            now_ns() + 5_000_000,
            || {
                // Connections are set up lazily on the first receives: count from cycle 10 on,
                // decided before this batch so a first batch of many states is not counted.
                let counting = processed > 10;
                let before = allocations();
                let mut any = false;
                while let Ok(Some(t)) = ports.receive_torque() {
                    any = true;
                    hists.record(COMPUTE, t.compute_ns);
                    send(Record::Torque(t), &mut recording_gaps);
                }
                while let Ok(Some(t)) = ports.receive_telemetry() {
                    any = true;
                    send(Record::Telemetry(t), &mut recording_gaps);
                }
                while let Ok(Some(s)) = ports.receive_state() {
                    any = true;
                    last_state_ns = now_ns();
                    received += 1;
                    if s.seq > expected_seq {
                        lost += s.seq - expected_seq;
                    }
                    expected_seq = s.seq + 1;
                    published = s.seq + 1;
                    misses = s.misses;
                    send(Record::State(s), &mut recording_gaps);
                    // The tick before this one is complete now: its torque is in this sample.
                    if let Some((t, e)) = pending.take() {
                        metrics.push(t, e, &s.tau_applied[..n]);
                    }
                    if realtime && s.wake_ns != 0 {
                        hists.record(WAKE, s.wake_ns.saturating_sub(s.scheduled_ns));
                        if let Some((seq, wake)) = last_wake
                            && seq + 1 == s.seq
                        {
                            hists.record(PERIOD, s.wake_ns.saturating_sub(wake));
                        }
                        last_wake = Some((s.seq, s.wake_ns));
                    }
                    if s.roundtrip_ns != 0 {
                        hists.record(ROUNDTRIP, s.roundtrip_ns);
                    }
                    if s.flags & flags::SAFE_STOP != 0 && safe_stop.is_none() {
                        let reason = StopReason::from_wire(s.stop_reason);
                        let detail = match checker.latched() {
                            Some(v) if v.seq == s.stop_seq => v.describe(),
                            _ => format!("latched by the plant: {}", reason.name()),
                        };
                        safe_stop = Some(SafeStop {
                            reason: reason.name().into(),
                            seq: s.stop_seq,
                            t_s: s.stop_seq as f64 / rate,
                            detail,
                        });
                    }
                    if safe_stop.is_some() && !flight_saved {
                        send(Record::SafeStop, &mut recording_gaps);
                        flight_saved = true;
                    }
                    if s.flags & flags::END != 0 {
                        ended = true;
                        break;
                    }
                    let t = s.seq as f64 / rate;
                    q.as_mut_slice().copy_from_slice(&s.q[..n]);
                    dq.as_mut_slice().copy_from_slice(&s.dq[..n]);
                    let e = evaluator.evaluate(t, &robot, &q, &dq);
                    last_e = e;
                    pending = Some((t, e));
                    let violation = checker
                        .check(s.seq, t, e, &s.q[..n], &s.dq[..n], &s.tau_applied[..n])
                        .copied();
                    let mut verdict = VerdictSample {
                        seq: s.seq,
                        t_ns: now_ns(),
                        ..Default::default()
                    };
                    if let Some(v) = violation {
                        verdict.stop_reason = match v.kind {
                            BoundKind::TrackingError => StopReason::TrackingError,
                            BoundKind::JointPosition => StopReason::JointPosition,
                            BoundKind::JointVelocity => StopReason::JointVelocity,
                            BoundKind::Torque => StopReason::Torque,
                        } as u32;
                        verdict.index = v.index as u32;
                        verdict.stop_seq = v.seq;
                        verdict.value = v.value;
                        verdict.bound = v.bound;
                    }
                    if ports.publish_verdict(&verdict).is_err() {
                        recording_gaps += 1;
                    }
                    send(Record::Verdict(verdict), &mut recording_gaps);
                    processed += 1;
                }
                if counting {
                    allocs += allocations() - before;
                }
                any.then_some(())
            },
            |_| {},
        );
    }
    // The last tick's torque comes with the END sample; a run cut short keeps its last error.
    if let Some((t, e)) = pending.take() {
        metrics.push(t, e, &[0.0; nerve_ipc::MAX_JOINTS][..n]);
    }
    let _ = logs.write_interval(
        &mut hists,
        interval_index as f64 * cell.supervisor.histogram_interval_s,
        cell.supervisor.histogram_interval_s,
    );
    let _ = logs.flush();

    let space = match cell.controller.space {
        Space::Task => "task",
        Space::Joint => "joint",
    };
    let mut timing = hists.summary();
    if !realtime {
        timing.remove("wake_latency");
        timing.remove("cycle_period");
    }
    if recording_gaps > 0 {
        error.get_or_insert(format!(
            "the recording lost {recording_gaps} samples (writer queue full)"
        ));
    }
    let summary = Summary {
        cell: cell.name.clone(),
        mode: if realtime { "realtime" } else { "lockstep" }.into(),
        rate_hz: rate,
        duration_s: cell.timing.duration_s,
        cycles: metrics.ticks() as u64,
        controller: controller_name(cell),
        tracking: metrics.tracking(space),
        torque: metrics.torque(),
        model_error: None,
        timing: Some(timing),
        deadline_misses: Some(misses),
        samples: Some(SampleCounts {
            published,
            received,
            lost,
        }),
        safe_stop,
        error,
    };
    // Percentile curves for latency.png (allocates: the loop is over).
    let curves = HISTOGRAMS
        .iter()
        .enumerate()
        .filter(|(_, name)| realtime || !matches!(**name, "wake_latency" | "cycle_period"))
        .map(|(i, name)| (*name, hists.percentile_curve(i)))
        .collect();
    Ok((summary, allocs, curves))
}

fn slice(v: &[f64], n: usize) -> &[f64] {
    &v[..n.min(v.len())]
}

fn to_json(r: &Record) -> Option<(&'static str, u64, u64, serde_json::Value)> {
    Some(match r {
        Record::State(s) => {
            let n = s.joints as usize;
            (
                "/state",
                s.t_ns,
                s.seq,
                json!({
                    "seq": s.seq, "t_ns": s.t_ns, "scheduled_ns": s.scheduled_ns, "wake_ns": s.wake_ns,
                    "roundtrip_ns": s.roundtrip_ns, "misses": s.misses, "flags": s.flags,
                    "stop_reason": StopReason::from_wire(s.stop_reason).name(), "stop_seq": s.stop_seq,
                    "q": slice(&s.q, n), "dq": slice(&s.dq, n), "tau_applied": slice(&s.tau_applied, n),
                }),
            )
        }
        Record::Torque(t) => {
            let n = t.joints as usize;
            (
                "/torque",
                t.t_ns,
                t.seq,
                json!({
                    "seq": t.seq, "t_ns": t.t_ns, "state_received_ns": t.state_received_ns,
                    "compute_ns": t.compute_ns, "tau": slice(&t.tau, n),
                }),
            )
        }
        Record::Telemetry(t) => {
            let m = t.dim as usize;
            (
                "/telemetry",
                t.t_ns,
                t.seq,
                json!({
                    "seq": t.seq, "e": slice(&t.e, m), "r": slice(&t.r, m),
                    "m_hat": slice(&t.m_hat, m * m), "c_hat": slice(&t.c_hat, m * m), "g_hat": slice(&t.g_hat, m),
                    "weight_norms": t.weight_norms,
                }),
            )
        }
        Record::Verdict(v) => (
            "/verdict",
            v.t_ns,
            v.seq,
            json!({
                "seq": v.seq, "stop_reason": StopReason::from_wire(v.stop_reason).name(), "index": v.index,
                "stop_seq": v.stop_seq, "value": v.value, "bound": v.bound,
            }),
        ),
        Record::SafeStop => return None,
    })
}

struct Channels {
    recorder: McapRecorder,
    ids: [u16; 4],
}

fn open_recording(path: &Path) -> Result<Channels, String> {
    let mut recorder = McapRecorder::create(path).map_err(|e| e.to_string())?;
    let schema = json!({ "type": "object" });
    let mut ids = [0u16; 4];
    for (i, (topic, name)) in [
        ("/state", "nerve.State"),
        ("/torque", "nerve.Torque"),
        ("/telemetry", "nerve.Telemetry"),
        ("/verdict", "nerve.Verdict"),
    ]
    .iter()
    .enumerate()
    {
        ids[i] = recorder
            .add_channel(topic, name, &schema)
            .map_err(|e| e.to_string())?;
    }
    Ok(Channels { recorder, ids })
}

fn channel_index(topic: &str) -> usize {
    match topic {
        "/state" => 0,
        "/torque" => 1,
        "/telemetry" => 2,
        _ => 3,
    }
}

/// The writer thread: every record into recording.mcap, the last `flight_ns` of them kept in
/// memory and saved to flight-recorder.mcap when a safe stop is announced.
fn write_recordings(dir: &Path, records: Receiver<Record>, flight_ns: u64) -> Result<(), String> {
    let mut main = open_recording(&dir.join("recording.mcap"))?;
    let mut flight: VecDeque<(&'static str, u64, u64, serde_json::Value)> = VecDeque::new();
    // Polls rather than blocks so the loop's try_send never has a sleeping receiver to wake
    // (a futex syscall in the control cycle).
    loop {
        match records.try_recv() {
            Ok(Record::SafeStop) => {
                let mut box_ = open_recording(&dir.join("flight-recorder.mcap"))?;
                for (topic, t, seq, value) in &flight {
                    let id = box_.ids[channel_index(topic)];
                    box_.recorder
                        .write(id, *t, *seq as u32, value)
                        .map_err(|e| e.to_string())?;
                }
                box_.recorder.finish().map_err(|e| e.to_string())?;
            }
            Ok(r) => {
                if let Some((topic, t, seq, value)) = to_json(&r) {
                    let id = main.ids[channel_index(topic)];
                    main.recorder
                        .write(id, t, seq as u32, &value)
                        .map_err(|e| e.to_string())?;
                    while flight
                        .front()
                        .is_some_and(|(_, t0, _, _)| t.saturating_sub(*t0) > flight_ns)
                    {
                        flight.pop_front();
                    }
                    flight.push_back((topic, t, seq, value));
                }
            }
            Err(std::sync::mpsc::TryRecvError::Empty) => {
                std::thread::sleep(std::time::Duration::from_millis(2))
            }
            Err(std::sync::mpsc::TryRecvError::Disconnected) => break,
        }
    }
    main.recorder.finish().map_err(|e| e.to_string())
}
