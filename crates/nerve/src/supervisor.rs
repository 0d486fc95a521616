//! `nerve supervisor CELL.toml`: wiring only. The loop thread moves samples from the ports
//! into nerve-supervisor's `Supervision` state machine, publishes the verdicts it returns,
//! and hands every sample, each second's interval histograms and a progress snapshot to
//! the recorder thread through bounded queues (`try_send`: the loop never blocks on it in
//! realtime). The recorder thread, under normal scheduling, writes recording.mcap, the
//! interval logs and the progress line, and keeps the flight recorder. After the loop:
//! summary.json, the time series and plots, latency.png.

use std::collections::VecDeque;
use std::path::Path;
use std::process::ExitCode;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};

use nerve_config::{CellConfig, LoopMode};
use nerve_ipc::{
    Fields, MotionRecord, Ports, ReferenceSample, Role, StateSample, TelemetrySample, TorqueSample,
    VerdictSample, cdr,
};
use nerve_report::plots::{self, LatencyCurve};
use nerve_report::recording::{McapRecorder, Schema};
use nerve_report::{PlantHealth, Summary, create_run_dir, remove_previous_run};
use nerve_rt::{now_ns, spawn_normal_thread};
use nerve_supervisor::histograms::TimingHistograms;
use nerve_supervisor::histograms::{IntervalLogs, IntervalSet};
use nerve_supervisor::supervision::{HISTOGRAMS, Snapshot, StateOutcome, Supervision};
use serde::Serialize;

use crate::common::{
    AllocationCounter, CellArgs, WARMUP_CYCLES, Wait, identity, plant_timeout_ns, secs_to_ns,
    setup_rt, stop_flag, stopped, write_json,
};
use crate::log::say;

/// How the supervisor's once-an-interval progress line starts (`nerve run` shows its own
/// status line instead of forwarding these).
pub const PROGRESS: &str = "progress ";

/// How many seconds of samples the recorder queues hold: it drains them every few
/// milliseconds, so this only covers a slow disk or a stalled recorder.
const RECORDER_BUFFER_S: f64 = 1.0;
/// The recorder's stack: JSON, MCAP and deflate in an unoptimised build need more than the
/// default helper stack (locked in full under mlockall, so not more than that).
const RECORDER_STACK_BYTES: usize = 1 << 20;

/// The recorder thread's inputs: one bounded queue per stream (sized by the stream's own
/// sample, not the largest), the interval handover, and the flight-recorder trigger.
struct Queues {
    states: SyncSender<StateSample>,
    torques: SyncSender<TorqueSample>,
    telemetry: SyncSender<TelemetrySample>,
    verdicts: SyncSender<VerdictSample>,
    motion: SyncSender<MotionRecord>,
    references: SyncSender<ReferenceSample>,
    intervals: SyncSender<Interval>,
    /// Empty interval sets coming back.
    returned: Receiver<IntervalSet>,
    /// Save the flight recorder now.
    flight: SyncSender<()>,
}

struct Inbox {
    states: Receiver<StateSample>,
    torques: Receiver<TorqueSample>,
    telemetry: Receiver<TelemetrySample>,
    verdicts: Receiver<VerdictSample>,
    motion: Receiver<MotionRecord>,
    references: Receiver<ReferenceSample>,
    intervals: Receiver<Interval>,
    returned: SyncSender<IntervalSet>,
    flight: Receiver<()>,
}

/// One interval's histograms and the figures at its end.
struct Interval {
    set: IntervalSet,
    index: u64,
    snapshot: Snapshot,
}

fn queues(cell: &CellConfig) -> (Queues, Inbox) {
    let samples = ((cell.timing.rate_hz * RECORDER_BUFFER_S).ceil() as usize).max(64);
    let (states, states_rx) = sync_channel(samples);
    let (torques, torques_rx) = sync_channel(samples);
    let (telemetry, telemetry_rx) = sync_channel(samples);
    let (verdicts, verdicts_rx) = sync_channel(samples);
    let (motion, motion_rx) = sync_channel(samples);
    let (references, references_rx) = sync_channel(samples);
    // Two interval sets circulate (one recording, one spare): these never fill.
    let (intervals, intervals_rx) = sync_channel(2);
    let (returned_tx, returned) = sync_channel(2);
    let (flight, flight_rx) = sync_channel(1);
    (
        Queues {
            states,
            torques,
            telemetry,
            verdicts,
            motion,
            references,
            intervals,
            returned,
            flight,
        },
        Inbox {
            states: states_rx,
            torques: torques_rx,
            telemetry: telemetry_rx,
            verdicts: verdicts_rx,
            motion: motion_rx,
            references: references_rx,
            intervals: intervals_rx,
            returned: returned_tx,
            flight: flight_rx,
        },
    )
}

/// supervisor-status.json.
#[derive(Debug, Serialize)]
struct SupervisorStatus {
    /// Heap allocations on the loop thread from the tenth state to the end of the loop (must
    /// be 0; null for a run shorter than that).
    cycle_allocations: Option<u64>,
    /// Samples the recorder queues had no room for (the recording misses them).
    recording_gaps: u64,
}

pub fn run(args: &CellArgs, out: Option<&Path>) -> Result<ExitCode, String> {
    let cell = args.load()?;
    let ns = cell.namespace();
    let dir = create_run_dir(out, Path::new(&cell.output.dir), &cell.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    // Started on its own (a systemd restart into the same directory), the supervisor clears
    // what an earlier run of it left: a shorter run would not overwrite its segments.
    remove_previous_run(
        &dir,
        &[
            "progress.json",
            "summary.json",
            "supervisor-status.json",
            "flight-recorder.mcap",
        ],
        true,
    )
    .map_err(|e| format!("cannot clear {} of the previous run: {e}", dir.display()))?;
    let ports = Ports::open(
        &ns,
        Role::Supervisor,
        &identity(&cell),
        crate::common::peer_blocks(&cell, Role::Controller),
        crate::common::peer_blocks(&cell, Role::Plant),
    )
    .map_err(|e| e.to_string())?;
    std::fs::copy(&args.cell, dir.join("cell.toml"))
        .map_err(|e| format!("cannot copy the config: {e}"))?;
    let start_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0);
    let logs = IntervalLogs::create(&dir, &HISTOGRAMS, start_unix)
        .map_err(|e| format!("cannot create the interval logs: {e}"))?;
    let mut supervision = Supervision::new(&cell);
    let spare = supervision.histograms().spare_intervals();
    let (queues, inbox) = queues(&cell);

    let _rt = setup_rt(&cell, "supervisor", &cell.timing.supervisor)?;
    let stop = stop_flag()?;
    // Spawned after the real-time set-up, so it must drop to normal scheduling itself.
    let recorder = {
        let (dir, cell) = (dir.clone(), cell.clone());
        spawn_normal_thread("recorder", RECORDER_STACK_BYTES, move || {
            record(&dir, &cell, inbox, logs)
        })
        .map_err(|e| format!("cannot start the recorder thread: {e}"))?
    };

    say!(
        "supervisor",
        "namespace {ns}, run directory {}",
        dir.display()
    );
    let unit = match cell.controller.space {
        nerve_config::Space::Task => "m",
        nerve_config::Space::Joint => "rad",
    };
    let mut service = crate::common::Service::start(move |p| {
        format!(
            "{} cycles, {} deadline misses, |e| = {:.3e} {unit}",
            p.cycles, p.misses, p.tracking_error
        )
    })?;
    let outcome = supervise(
        &cell,
        &ports,
        &mut supervision,
        queues,
        spare,
        &stop,
        &mut service,
    );
    service.stopping();
    let recording = recorder
        .join()
        .map_err(|_| "the recorder thread panicked".to_string())?;

    supervision.finish();
    let mut summary = summarise(
        &cell,
        &supervision.snapshot(),
        supervision.histogram_summary(),
        Some((&outcome.end, outcome.recording_gaps)),
    );
    if let Err(e) = recording {
        summary.error.get_or_insert(format!("recording: {e}"));
    }
    // The time series and plots `nerve sim` leaves, from the recording, now that the loop is
    // over; the model error comes from the same trace, at the ticks whose estimates the
    // recording kept (one in `supervisor.record_telemetry_every`): over the run's second
    // half when the trace holds all of it, else over the whole trace (its last minute).
    match crate::outputs::write_trace_outputs(&cell, &dir) {
        Ok(rebuilt) => {
            let first_t = match rebuilt.trace.rows() {
                0 => 0.0,
                _ => rebuilt.trace.get(0, nerve_report::Field::T)[0],
            };
            let averaged_over = match cell.timing.duration_s {
                Some(d) if first_t <= 0.5 * d => d,
                // The accumulator averages from half the duration it is given.
                _ => 2.0 * first_t,
            };
            summary.model_error =
                nerve_report::metrics::model_error_of_rows(&rebuilt.trace, averaged_over, |row| {
                    rebuilt.estimated[row]
                })
        }
        Err(e) => say!("supervisor", "no time series, plots or model error: {e}"),
    }
    let hists = supervision.histograms();
    let curves: Vec<(&str, Vec<(f64, u64)>)> = HISTOGRAMS
        .iter()
        .enumerate()
        .map(|(i, name)| (*name, hists.percentile_curve(i)))
        .filter(|(_, points)| !points.is_empty())
        .collect();
    let latency: Vec<LatencyCurve> = curves
        .iter()
        .map(|(name, points)| LatencyCurve { name, points })
        .collect();
    if let Err(e) = plots::write_latency_plot(&latency, &cell.name, &dir) {
        say!("supervisor", "no latency plot: {e}");
    }
    let path = dir.join("summary.json");
    write_atomically(&dir, "summary.json", summary.to_json().as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    write_json(
        &dir,
        "supervisor-status.json",
        &SupervisorStatus {
            cycle_allocations: outcome.cycle_allocations,
            recording_gaps: outcome.recording_gaps,
        },
    )?;
    say!("supervisor", "summary written to {}", path.display());
    Ok(if summary.safe_stop.is_some() {
        ExitCode::from(2)
    } else if summary.error.is_some() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// How the loop ended, as facts.
struct LoopOutcome {
    cycle_allocations: Option<u64>,
    recording_gaps: u64,
    end: End,
}

enum End {
    /// The plant's last sample arrived.
    PlantEnded,
    Signal,
    /// No state at all within the start timeout.
    NoPlant,
    /// No state for the plant timeout once running (recorded as a stop).
    PlantSilent,
}

/// Queues a sample for the recorder; a full queue is a recording gap. In lockstep, where
/// nothing waits on the clock, the loop waits for room instead, so the recording is whole.
fn enqueue<T>(queue: &SyncSender<T>, mut sample: T, lockstep: bool, gaps: &mut u64) {
    loop {
        match queue.try_send(sample) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => return,
            Err(TrySendError::Full(back)) if lockstep => {
                sample = back;
                std::thread::yield_now();
            }
            Err(TrySendError::Full(_)) => {
                *gaps += 1;
                return;
            }
        }
    }
}

fn supervise(
    cell: &CellConfig,
    ports: &Ports,
    sup: &mut Supervision,
    queues: Queues,
    spare: IntervalSet,
    stop: &std::sync::atomic::AtomicBool,
    service: &mut crate::common::Service,
) -> LoopOutcome {
    let lockstep = cell.timing.mode == LoopMode::Lockstep;
    let wait = Wait::for_process(cell, &cell.timing.supervisor);
    let interval_ns = secs_to_ns(cell.supervisor.histogram_interval_s);
    let start_timeout_ns = secs_to_ns(cell.timing.start_timeout_s);
    let plant_timeout_ns = plant_timeout_ns(cell);
    let mut allocations = AllocationCounter::new();
    let mut gaps = 0u64;
    let mut spare = Some(spare);
    let telemetry_every = u64::from(cell.supervisor.record_telemetry_every);
    let mut last_telemetry_block: Option<u64> = None;
    // The verdict channel records the changes: a verdict is the same as the one before it
    // on every tick but those where a stop starts.
    let mut last_recorded_verdict: Option<(u32, u64, u32)> = None;
    let mut flight_saved = false;
    let started_ns = now_ns();
    let (mut last_state_ns, mut next_interval_ns, mut interval) =
        (None::<(u64, u64)>, started_ns + interval_ns, 0u64);
    let end = loop {
        if stopped(stop) {
            break End::Signal;
        }
        let now = now_ns();
        // Tick 0 is the handshake: the plant waits up to the start timeout for its peers'
        // first answers (a controller still starting), so the state after it may take that
        // long without the plant being gone.
        let silence_ns = |seq: u64| match seq {
            0 => plant_timeout_ns.max(start_timeout_ns),
            _ => plant_timeout_ns,
        };
        match last_state_ns {
            None if now.saturating_sub(started_ns) > start_timeout_ns => break End::NoPlant,
            Some((seq, at)) if now.saturating_sub(at) > silence_ns(seq) => {
                sup.plant_silent(silence_ns(seq) as f64 / 1e6);
                let _ = queues.flight.try_send(());
                break End::PlantSilent;
            }
            _ => {}
        }
        if now >= next_interval_ns {
            hand_over_interval(sup, &queues, &mut spare, interval);
            interval += 1;
            next_interval_ns += interval_ns;
        }
        let mut ended = false;
        // The poll does all the work; the result only ends the wait early.
        let _ = wait.until(
            now_ns() + 5_000_000,
            || {
                let mut any = false;
                // References go to the recording once the controller's records for their
                // ticks are in (Supervision::take_reference).
                let references = |sup: &mut Supervision, gaps: &mut u64| {
                    while let Some(r) = sup.take_reference() {
                        enqueue(&queues.references, r, lockstep, gaps);
                    }
                };
                while let Ok(Some(t)) = ports.receive_torque() {
                    any = true;
                    if sup.on_torque(&t) {
                        enqueue(&queues.torques, t, lockstep, &mut gaps);
                    }
                    references(sup, &mut gaps);
                }
                while let Ok(Some(t)) = ports.receive_telemetry() {
                    any = true;
                    // The first estimates of each block of `telemetry_every` ticks: a
                    // realtime controller skips the ticks it misses, so not `seq % n == 0`.
                    let block = t.seq / telemetry_every;
                    if sup.on_telemetry(&t) && last_telemetry_block != Some(block) {
                        last_telemetry_block = Some(block);
                        enqueue(&queues.telemetry, t, lockstep, &mut gaps);
                    }
                }
                // The controller's commands for a tick reach the supervisor's generator before
                // the state after that tick does (the controller starts them before it answers).
                let records = |sup: &mut Supervision, gaps: &mut u64| {
                    let mut any = false;
                    while let Ok(Some(r)) = ports.receive_motion() {
                        any = true;
                        if sup.on_motion(&r) {
                            enqueue(&queues.motion, r, lockstep, gaps);
                        }
                        references(sup, gaps);
                    }
                    any
                };
                any |= records(sup, &mut gaps);
                while let Ok(Some(s)) = ports.receive_state() {
                    any = true;
                    records(sup, &mut gaps);
                    last_state_ns = Some((s.seq, now_ns()));
                    let outcome = sup.on_state(&s);
                    if outcome != StateOutcome::Rejected {
                        enqueue(&queues.states, s, lockstep, &mut gaps);
                    }
                    if sup.stopped() && !flight_saved {
                        flight_saved = queues.flight.try_send(()).is_ok();
                    }
                    match outcome {
                        StateOutcome::Verdict(mut v) => {
                            references(sup, &mut gaps);
                            v.t_ns = now_ns();
                            if ports.publish_verdict(&v).is_err() {
                                gaps += 1;
                            }
                            let key = (v.stop_reason, v.stop_seq, v.index);
                            if last_recorded_verdict != Some(key) {
                                last_recorded_verdict = Some(key);
                                enqueue(&queues.verdicts, v, lockstep, &mut gaps);
                            }
                        }
                        StateOutcome::Ended => {
                            ended = true;
                            break;
                        }
                        StateOutcome::Rejected => {}
                    }
                }
                any.then_some(())
            },
            |_| {},
        );
        // iceoryx2 connects lazily on the first samples: count from the tenth state on.
        if sup.states_received() > WARMUP_CYCLES {
            allocations.start();
        } else {
            ports.connect();
        }
        let p = sup.progress();
        service.progress.publish(p.cycles, p.misses, p.last_error);
        if p.cycles > 0 {
            service.ready();
        }
        if ended {
            break End::PlantEnded;
        }
    };
    let cycle_allocations = allocations.count();
    sup.record_remaining_references();
    while let Some(r) = sup.take_reference() {
        enqueue(&queues.references, r, lockstep, &mut gaps);
    }
    hand_over_interval(sup, &queues, &mut spare, interval);
    LoopOutcome {
        cycle_allocations,
        recording_gaps: gaps,
        end,
    }
}

/// Ends an interval: its histograms go to the recorder and the loop records on into the
/// empty spare. Without a spare (the recorder has not returned the last one) the interval
/// goes on, and the next one written covers both. Moves and swaps only: no allocation.
fn hand_over_interval(
    sup: &mut Supervision,
    queues: &Queues,
    spare: &mut Option<IntervalSet>,
    index: u64,
) {
    if spare.is_none() {
        *spare = queues.returned.try_recv().ok();
    }
    let Some(mut set) = spare.take() else {
        return;
    };
    sup.histograms().swap_intervals(&mut set);
    let sent = queues.intervals.try_send(Interval {
        set,
        index,
        snapshot: sup.snapshot(),
    });
    if let Err(TrySendError::Full(back) | TrySendError::Disconnected(back)) = sent {
        let mut set = back.set;
        sup.histograms().swap_intervals(&mut set);
        *spare = Some(set);
    }
}

/// summary.json from the supervisor's figures: after the loop (with how it ended and the
/// recording's gaps), and once an interval while it runs (`end` None: the figures so far).
fn summarise(
    cell: &CellConfig,
    snap: &Snapshot,
    timing: std::collections::BTreeMap<String, nerve_report::TimingSummary>,
    end: Option<(&End, u64)>,
) -> Summary {
    let last = snap.last_state();
    let mut error = match end {
        None | Some((End::PlantEnded | End::PlantSilent, _)) => None,
        Some((End::Signal, _)) => {
            Some("stopped by a signal before the plant ended the run".to_string())
        }
        Some((End::NoPlant, _)) => Some(format!(
            "no plant in namespace {} after {} s (loop.start_timeout_s)",
            cell.namespace(),
            cell.timing.start_timeout_s
        )),
    };
    if let Some((_, gaps)) = end
        && gaps > 0
    {
        error.get_or_insert(format!(
            "the recording lost {gaps} samples (recorder queue full)"
        ));
    }
    let metrics = snap.metrics();
    Summary {
        cell: cell.name.clone(),
        mode: cell.timing.mode.name().into(),
        rate_hz: cell.timing.rate_hz,
        duration_s: cell.timing.duration_s,
        cycles: metrics.ticks() as u64,
        controller: cell.controller.kind.name().into(),
        tracking: metrics.tracking(cell.controller.space.name()),
        torque: metrics.torque(),
        model_error: None,
        timing: Some(timing),
        deadline_misses: Some(last.map_or(0, |s| s.misses)),
        overruns: Some(last.map_or(0, |s| s.overruns)),
        samples: Some(snap.samples()),
        plant_health: last.map(|s| PlantHealth {
            status: nerve_ipc::Codes::Health
                .name(s.health)
                .unwrap_or("unknown")
                .into(),
            incomplete_measurements: s.incomplete_measurements,
            transport_errors: s.transport_errors,
        }),
        safe_stop: snap.safe_stop(),
        end: snap.end(),
        error,
    }
}

/// Replaces `dir/name` whole (written aside, then renamed): a reader, or a service killed
/// mid-write, never leaves half a file.
fn write_atomically(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = dir.join(format!("{name}.tmp"));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(tmp, dir.join(name))
}

/// One MCAP file with a channel per stream, each a `ros2msg` schema with CDR messages.
struct Recording {
    recorder: McapRecorder,
    ids: [u16; 6],
}

impl Recording {
    fn create(path: &Path) -> Result<Self, String> {
        let mut recorder = McapRecorder::create(path).map_err(|e| e.to_string())?;
        let schemas = [
            (
                StateSample::TOPIC,
                StateSample::SCHEMA,
                cdr::schema::<StateSample>(),
            ),
            (
                TorqueSample::TOPIC,
                TorqueSample::SCHEMA,
                cdr::schema::<TorqueSample>(),
            ),
            (
                TelemetrySample::TOPIC,
                TelemetrySample::SCHEMA,
                cdr::schema::<TelemetrySample>(),
            ),
            (
                VerdictSample::TOPIC,
                VerdictSample::SCHEMA,
                cdr::schema::<VerdictSample>(),
            ),
            (
                MotionRecord::TOPIC,
                MotionRecord::SCHEMA,
                cdr::schema::<MotionRecord>(),
            ),
            (
                ReferenceSample::TOPIC,
                ReferenceSample::SCHEMA,
                cdr::schema::<ReferenceSample>(),
            ),
        ];
        let mut ids = [0u16; 6];
        for (i, (topic, name, text)) in schemas.iter().enumerate() {
            let schema = Schema {
                name,
                encoding: "ros2msg",
                data: text.as_bytes(),
            };
            ids[i] = recorder
                .add_channel(topic, schema, "cdr")
                .map_err(|e| e.to_string())?;
        }
        Ok(Self { recorder, ids })
    }

    fn write(&mut self, r: &Recorded) -> Result<(), String> {
        self.recorder
            .write(self.ids[r.channel], r.t_ns, r.seq as u32, &r.data)
            .map_err(|e| e.to_string())
    }
}

/// A sample as recorded: its channel, time, seq and CDR bytes.
struct Recorded {
    channel: usize,
    t_ns: u64,
    seq: u64,
    data: Vec<u8>,
}

/// Encodes `sample` into a buffer from `spare` (the flight recorder's dropped ones), so a
/// long run reuses a fixed set of buffers instead of allocating one per message.
fn recorded<T: Fields>(
    channel: usize,
    t_ns: u64,
    seq: u64,
    sample: &T,
    spare: &mut Vec<Vec<u8>>,
) -> Recorded {
    let mut data = spare.pop().unwrap_or_default();
    data.clear();
    cdr::encode(sample, &mut data);
    Recorded {
        channel,
        t_ns,
        seq,
        data,
    }
}

/// The recording segments: recording.mcap (and the interval logs `<name>.hlog`) being
/// written; each `supervisor.recording_rotate_s` of run time they are finished and renamed
/// to recording-NNNN.mcap (`<name>-NNNN.hlog`), and only the newest
/// `supervisor.recording_keep` finished segments stay.
struct Segments {
    dir: std::path::PathBuf,
    /// Ticks per segment.
    ticks: u64,
    keep: u64,
    /// The segment being written.
    index: u64,
    /// None only between closing a segment and opening the next (or after failing to).
    recording: Option<Recording>,
    logs: IntervalLogs,
}

impl Segments {
    fn open(dir: &Path, cell: &CellConfig, logs: IntervalLogs) -> Result<Self, String> {
        Ok(Self {
            dir: dir.to_owned(),
            ticks: ((cell.supervisor.recording_rotate_s * cell.timing.rate_hz).round() as u64)
                .max(1),
            keep: u64::from(cell.supervisor.recording_keep),
            index: 0,
            recording: Some(Recording::create(&dir.join("recording.mcap"))?),
            logs,
        })
    }

    /// Rotates when the state of tick `seq` starts a new segment. Segment k holds the
    /// states after tick k x ticks up to and including tick (k + 1) x ticks, so a run of a
    /// whole number of segments does not end with one holding only its final state.
    fn before_state(&mut self, seq: u64) -> Result<(), String> {
        let segment = seq.saturating_sub(1) / self.ticks;
        if segment <= self.index {
            return Ok(());
        }
        let finished = self.index;
        self.index = segment;
        // The old segment closed before the next opens: one compression context at a time
        // (each is several MB, and freed ones are not always returned to the system).
        if let Some(old) = self.recording.take() {
            old.recorder.finish().map_err(|e| e.to_string())?;
        }
        let named = |name: &str, ext: &str, i: u64| self.dir.join(format!("{name}-{i:04}.{ext}"));
        let rename = |from: std::path::PathBuf, to: std::path::PathBuf| {
            std::fs::rename(&from, &to).map_err(|e| format!("{}: {e}", from.display()))
        };
        rename(
            self.dir.join("recording.mcap"),
            named("recording", "mcap", finished),
        )?;
        self.recording = Some(Recording::create(&self.dir.join("recording.mcap"))?);
        self.logs.flush().map_err(|e| e.to_string())?;
        for name in HISTOGRAMS {
            rename(
                self.dir.join(format!("{name}.hlog")),
                named(name, "hlog", finished),
            )?;
        }
        let start_unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        self.logs = IntervalLogs::create(&self.dir, &HISTOGRAMS, start_unix)
            .map_err(|e| format!("interval logs: {e}"))?;
        // Bounded: the newest `keep` finished segments stay.
        if let Some(old) = finished.checked_sub(self.keep) {
            let _ = std::fs::remove_file(named("recording", "mcap", old));
            for name in HISTOGRAMS {
                let _ = std::fs::remove_file(named(name, "hlog", old));
            }
        }
        Ok(())
    }

    fn finish(self) -> Result<(), String> {
        let mut logs = self.logs;
        logs.flush().map_err(|e| e.to_string())?;
        match self.recording {
            Some(r) => r.recorder.finish().map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }
}

/// The recorder thread: every sample into the recording (a segment at a time), the last
/// `supervisor.flight_recorder_s` of them kept in memory and saved to flight-recorder.mcap
/// when a stop is announced; once an interval the interval logs, progress.json, the
/// progress line and a summary.json of the figures so far (a service that is killed leaves
/// current ones).
fn record(dir: &Path, cell: &CellConfig, inbox: Inbox, logs: IntervalLogs) -> Result<(), String> {
    // Ahead of every ordinary process: a client flooding the cell's commands, or a build
    // beside the cell, otherwise starves it past its queues (a recording with holes).
    if let Err(e) = nerve_rt::set_own_nice(nerve_rt::RECORDER_NICE) {
        say!(
            "supervisor",
            "recorder at nice 0, not {} ({e}): ordinary processes may starve it",
            nerve_rt::RECORDER_NICE
        );
    }
    // Run time, not wall time: a lockstep run goes some 50 times faster than its clock, and
    // 2 s of its wall time were 200 MB of samples.
    let flight_ticks = (cell.supervisor.flight_recorder_s * cell.timing.rate_hz).ceil() as u64;
    let interval_s = cell.supervisor.histogram_interval_s;
    let unit = match cell.controller.space {
        nerve_config::Space::Task => "m",
        nerve_config::Space::Joint => "rad",
    };
    let mut segments = Segments::open(dir, cell, logs)?;
    let mut whole_run = TimingHistograms::new(&HISTOGRAMS);
    let mut flight: VecDeque<Recorded> = VecDeque::new();
    let mut result = Ok(());
    let mut spare: Vec<Vec<u8>> = Vec::new();
    let mut keep = |r: Recorded,
                    segments: &mut Segments,
                    flight: &mut VecDeque<Recorded>,
                    spare: &mut Vec<Vec<u8>>| {
        if result.is_ok() && r.channel == 0 {
            result = segments.before_state(r.seq);
        }
        if result.is_ok() {
            result = match segments.recording.as_mut() {
                Some(recording) => recording.write(&r),
                None => Err("the recording was closed by an earlier error".to_owned()),
            };
        }
        while flight
            .front()
            .is_some_and(|f| r.seq.saturating_sub(f.seq) > flight_ticks)
        {
            if let Some(old) = flight.pop_front() {
                spare.push(old.data);
            }
        }
        flight.push_back(r);
    };
    // Polls rather than blocks so the loop's try_send never has a sleeping receiver to wake
    // (a futex syscall in the control cycle).
    let mut open = true;
    while open {
        let mut idle = true;
        let mut disconnected = 0;
        macro_rules! drain {
            ($rx:expr, $channel:expr) => {
                loop {
                    match $rx.try_recv() {
                        Ok(s) => {
                            idle = false;
                            let r = recorded($channel, s.t_ns, s.seq, &s, &mut spare);
                            keep(r, &mut segments, &mut flight, &mut spare);
                        }
                        Err(TryRecvError::Empty) => break,
                        Err(TryRecvError::Disconnected) => {
                            disconnected += 1;
                            break;
                        }
                    }
                }
            };
        }
        drain!(inbox.states, 0);
        drain!(inbox.torques, 1);
        drain!(inbox.telemetry, 2);
        drain!(inbox.verdicts, 3);
        drain!(inbox.motion, 4);
        drain!(inbox.references, 5);
        while let Ok(mut iv) = inbox.intervals.try_recv() {
            idle = false;
            whole_run.absorb(&iv.set);
            let start = iv.index as f64 * interval_s;
            if let Err(e) = segments.logs.write_interval(&mut iv.set, start, interval_s) {
                say!("supervisor", "interval log: {e}");
            }
            let _ = inbox.returned.try_send(iv.set);
            let snap = iv.snapshot;
            let p = snap.progress();
            let live = crate::progress::Live {
                t_s: p.cycles as f64 / cell.timing.rate_hz,
                cycles: p.cycles,
                deadline_misses: p.misses,
                overruns: p.overruns,
                error: p.last_error,
                worst_error: p.worst_error,
                safe_stop: p.stopped,
            };
            if let Err(e) = crate::progress::write(dir, &live) {
                say!("supervisor", "cannot write progress.json: {e}");
            }
            let mut timing = whole_run.summary();
            timing.retain(|_, h| h.count > 0);
            let summary = summarise(cell, &snap, timing, None);
            if let Err(e) = write_atomically(dir, "summary.json", summary.to_json().as_bytes()) {
                say!("supervisor", "cannot write summary.json: {e}");
            }
            say!(
                "supervisor",
                "{PROGRESS}t = {:5.1} s  {:>7} cycles  {} misses  {} overruns  |e| = {:.3e} {unit} (worst {:.3e}){}",
                p.cycles as f64 / cell.timing.rate_hz,
                p.cycles,
                p.misses,
                p.overruns,
                p.last_error,
                p.worst_error,
                if p.stopped { "  SAFE STOP" } else { "" }
            );
        }
        if inbox.flight.try_recv().is_ok() {
            idle = false;
            let mut box_ = Recording::create(&dir.join("flight-recorder.mcap"))?;
            for r in &flight {
                box_.write(r)?;
            }
            box_.recorder.finish().map_err(|e| e.to_string())?;
        }
        if disconnected == 6 {
            open = false;
        } else if idle {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }
    // The loop's last interval may have arrived with the disconnect.
    while let Ok(mut iv) = inbox.intervals.try_recv() {
        let _ = segments
            .logs
            .write_interval(&mut iv.set, iv.index as f64 * interval_s, interval_s);
    }
    result?;
    segments.finish()
}
