//! The supervisor's per-sample logic as a state machine: the process loop hands it every
//! sample it receives and publishes the verdicts it returns; everything the supervisor
//! decides and counts is here, testable with scripted samples.
//!
//! Per state k it evaluates the tracking error from the true kinematics against its own
//! reference (never the controller's): it runs the cell's motion generator itself, started
//! from the first state it sees, and replays the commands the controller reports starting
//! ([`MotionRecord`]s), so it follows the reference the cell is actually meant to follow and
//! catches a controller that computes another. It checks the bounds and answers with a verdict
//! (its heartbeat; a latched stop rides on every later one). The torque that acted over
//! [t_k, t_k+1] arrives in state k+1, so tick k enters the metrics then: the metrics are of
//! what really happened, equal to the offline runner's in lockstep. It counts what each
//! stream lost from the publishers' own sample numbers, and records the timing histograms.
//!
//! Nothing here allocates after [`Supervision::new`], formats or reads a clock: the stop is
//! kept as facts and described by [`Supervision::safe_stop`] after the loop.

use nalgebra::DVector;
use nerve_config::{CellConfig, LoopMode};
use nerve_control::ErrorEvaluator;
use nerve_ipc::{
    MAX_JOINTS, MotionRecord, ReferenceSample, StateSample, TelemetrySample, TorqueSample,
    VerdictSample, flags,
};
use nerve_model::Robot;
use nerve_motion::{Motion, MotionStatus, SpaceMap};
use nerve_plant::StopReason;
use nerve_report::metrics::MetricsAccumulator;
use nerve_report::{SafeStop, SampleCounts, StreamCounts};

use crate::checks::{BoundChecker, BoundKind, Violation};
use crate::histograms::TimingHistograms;

/// The timing histograms the supervisor keeps, in this order.
pub const HISTOGRAMS: [&str; 5] = [
    "wake_latency",
    "cycle_period",
    "roundtrip",
    "controller_compute",
    "measure_latency",
];
const WAKE: usize = 0;
const PERIOD: usize = 1;
const ROUNDTRIP: usize = 2;
const COMPUTE: usize = 3;
/// The plant's measurement (drives: SYNC to the last TPDO); nothing for the simulator.
const MEASURE: usize = 4;

impl BoundKind {
    pub fn stop_reason(self) -> StopReason {
        match self {
            BoundKind::TrackingError => StopReason::TrackingError,
            BoundKind::JointPosition => StopReason::JointPosition,
            BoundKind::JointVelocity => StopReason::JointVelocity,
            BoundKind::Torque => StopReason::Torque,
            BoundKind::TorqueSaturated => StopReason::TorqueSaturated,
        }
    }
}

/// One stream's bookkeeping: what arrived, and what the publisher's own sample numbers say
/// it sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamCounter {
    received: u64,
    /// The publisher's number of the newest sample received, plus one.
    published: u64,
    /// Samples whose count did not fit the cell (wrong joints or dimension).
    rejected: u64,
}

impl StreamCounter {
    fn arrived(&mut self, index: u64) {
        self.received += 1;
        self.published = self.published.max(index + 1);
    }

    pub fn counts(&self) -> StreamCounts {
        StreamCounts {
            published: self.published,
            received: self.received,
            lost: self.published.saturating_sub(self.received),
            rejected: self.rejected,
        }
    }
}

/// The stop the supervisor saw, as facts.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SeenStop {
    /// The plant latched it (its flag in a state); `Some` if it was the supervisor's own.
    Plant {
        reason: Option<StopReason>,
        code: u32,
        seq: u64,
        own: Option<Violation>,
    },
    /// No state came for the plant timeout after `last_seq`.
    PlantSilent {
        last_seq: Option<u64>,
        after_ms: f64,
    },
}

/// What the loop does after a state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateOutcome {
    /// Publish this verdict.
    Verdict(VerdictSample),
    /// The plant's last sample: the run is over.
    Ended,
    /// Not a state of this cell (wrong joint count): dropped, counted.
    Rejected,
}

/// Progress for the live line and status: plain numbers.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    pub cycles: u64,
    pub misses: u64,
    pub overruns: u64,
    pub last_error: f64,
    pub worst_error: f64,
    pub stopped: bool,
}

/// What the summary is made of, as plain values: `Copy`, so the loop can hand a snapshot to
/// another thread (the periodic summary.json) without allocating.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot {
    rate: f64,
    metrics: MetricsAccumulator,
    states: StreamCounter,
    torques: StreamCounter,
    telemetry: StreamCounter,
    last_state: Option<StateSample>,
    stop: Option<SeenStop>,
    worst_error: f64,
    last_error: f64,
    /// The run's end: the first ending state, and the last state if the arm came to rest.
    end_began: Option<u64>,
    end_at_rest: Option<u64>,
}

/// Records that arrive before the first state (a command at tick 0) wait this many at most.
const EARLY_RECORDS: usize = 16;

/// States whose recorded reference waits for the controller's records of their tick: a
/// stalled controller holds at most this many back; beyond, the oldest is written as the
/// supervisor's generator has it.
const REFERENCE_LAG: usize = 64;

/// A checked state whose recorded reference is not yet final.
#[derive(Debug, Clone, Copy)]
struct Unrecorded {
    seq: u64,
    t_ns: u64,
    error: f64,
}

pub struct Supervision {
    joints: usize,
    dim: usize,
    realtime: bool,
    robot: Robot,
    /// The supervisor's own reference generator and its start.
    motion: Motion,
    /// The same generator for the recording, sampled at a tick only once the controller's
    /// records for it are in. The checking generator samples a state's tick when the state
    /// arrives; a controller that answers after the next state (a deadline miss) reports a
    /// command it started back at its own tick, and that generator, already past, starts it
    /// there: right from then on, but the references it already gave for the ticks between
    /// were of the old motion. Recording those would show a jump the controller never
    /// tracked; this one never samples ahead of the records.
    recorded: Motion,
    unrecorded: std::collections::VecDeque<Unrecorded>,
    references: std::collections::VecDeque<ReferenceSample>,
    space: SpaceMap,
    early: [Option<MotionRecord>; EARLY_RECORDS],
    records: StreamCounter,
    /// Ticks of the run's duration: the metrics' window (`None`: until stopped).
    cycles: Option<u64>,
    evaluator: ErrorEvaluator,
    checker: BoundChecker,
    hists: TimingHistograms,
    q: DVector<f64>,
    dq: DVector<f64>,
    /// Tick k's (t, e), waiting for the torque that acted over it (in state k+1).
    pending: Option<(f64, f64)>,
    last_wake: Option<(u64, u64)>,
    snap: Snapshot,
}

impl Supervision {
    pub fn new(cell: &CellConfig) -> Self {
        let n = cell.joints();
        Self {
            joints: n,
            dim: cell.space_dim(),
            realtime: cell.timing.mode == LoopMode::Realtime,
            robot: cell.plant_robot(),
            motion: Motion::new(cell),
            recorded: Motion::new(cell),
            unrecorded: std::collections::VecDeque::with_capacity(REFERENCE_LAG),
            references: std::collections::VecDeque::with_capacity(REFERENCE_LAG),
            space: SpaceMap::new(cell),
            early: [None; EARLY_RECORDS],
            records: StreamCounter::default(),
            cycles: cell.timing.cycles(),
            evaluator: ErrorEvaluator::new(cell),
            checker: BoundChecker::from_config(cell),
            hists: TimingHistograms::new(&HISTOGRAMS),
            q: DVector::zeros(n),
            dq: DVector::zeros(n),
            pending: None,
            last_wake: None,
            snap: Snapshot {
                rate: cell.timing.rate_hz,
                metrics: MetricsAccumulator::new(
                    n,
                    cell.timing.duration_s.unwrap_or(f64::INFINITY),
                    cell.output.settle_tolerance,
                ),
                states: StreamCounter::default(),
                torques: StreamCounter::default(),
                telemetry: StreamCounter::default(),
                last_state: None,
                stop: None,
                worst_error: 0.0,
                last_error: 0.0,
                end_began: None,
                end_at_rest: None,
            },
        }
    }

    pub fn on_torque(&mut self, t: &TorqueSample) -> bool {
        if t.joints as usize != self.joints {
            self.snap.torques.rejected += 1;
            return false;
        }
        self.snap.torques.arrived(t.index);
        // The controller started its commands for this tick before it answered.
        self.record_references_through(t.seq);
        self.hists.record(COMPUTE, t.compute_ns);
        // The latched violation rides on the next verdict.
        self.checker
            .commanded(t.seq, t.seq as f64 / self.snap.rate, &t.tau[..self.joints]);
        true
    }

    /// A command the controller started: the supervisor's generator starts it at the same
    /// tick. False for a record that is not this cell's (another dimension).
    pub fn on_motion(&mut self, r: &MotionRecord) -> bool {
        if r.dim as usize != self.dim {
            self.records.rejected += 1;
            return false;
        }
        self.records.arrived(r.index);
        if !self.motion.started() {
            if let Some(slot) = self.early.iter_mut().find(|s| s.is_none()) {
                *slot = Some(*r);
            }
            return true;
        }
        self.replay(r);
        true
    }

    fn replay(&mut self, r: &MotionRecord) {
        // The ticks before this record's are final: records come in the order of their ticks.
        if let Some(before) = r.seq.checked_sub(1) {
            self.record_references_through(before);
        }
        // A command the generator refuses here was started by the controller from another
        // reference: the tracking bound catches a controller that follows it.
        if let Some(command) = r.command() {
            let _ = self.motion.apply(r.seq, r.id, &command);
            let _ = self.recorded.apply(r.seq, r.id, &command);
        }
    }

    /// The recorded references of every checked state up to tick `seq`, from the recording's
    /// generator (the controller's records for those ticks all in), with the error the state
    /// was checked with.
    fn record_references_through(&mut self, seq: u64) {
        while let Some(u) = self.unrecorded.front().copied() {
            if u.seq > seq {
                break;
            }
            self.unrecorded.pop_front();
            self.record_reference(u);
        }
    }

    fn record_reference(&mut self, u: Unrecorded) {
        let r = self.recorded.reference(u.seq);
        let mut s = ReferenceSample {
            seq: u.seq,
            t_ns: u.t_ns,
            dim: self.dim as u32,
            error: u.error,
            ..Default::default()
        };
        for i in 0..self.dim {
            s.p[i] = r.p[i];
            s.v[i] = r.v[i];
            s.a[i] = r.a[i];
        }
        s.phase = self.recorded.phase().code();
        // The loop takes them after every sample it hands over, so there is room; if it did
        // not, the oldest goes (never an allocation here).
        if self.references.len() == REFERENCE_LAG {
            self.references.pop_front();
        }
        self.references.push_back(s);
    }

    /// The next reference for the recording: each checked state's, in order, once the
    /// controller's records for its tick are in (its torque for that tick or a record of a
    /// later one came, or [`REFERENCE_LAG`] later states did), with the error it was checked
    /// with. At the end of the run, after [`Supervision::finish`], every one left.
    pub fn take_reference(&mut self) -> Option<ReferenceSample> {
        self.references.pop_front()
    }

    /// Where the supervisor's generator stands.
    pub fn motion_status(&self) -> MotionStatus {
        self.motion.status()
    }

    /// The records the controller sent, as received.
    pub fn records(&self) -> nerve_report::StreamCounts {
        self.records.counts()
    }

    pub fn on_telemetry(&mut self, t: &TelemetrySample) -> bool {
        if t.dim as usize != self.dim {
            self.snap.telemetry.rejected += 1;
            return false;
        }
        self.snap.telemetry.arrived(t.index);
        true
    }

    pub fn on_state(&mut self, s: &StateSample) -> StateOutcome {
        let n = self.joints;
        if s.joints as usize != n {
            self.snap.states.rejected += 1;
            return StateOutcome::Rejected;
        }
        self.snap.states.arrived(s.index);
        self.snap.last_state = Some(*s);
        // The tick before this one is complete now: its torque is in this sample.
        if let Some((t, e)) = self.pending.take() {
            self.snap.metrics.push(t, e, &s.tau_applied[..n]);
        }
        if self.realtime && s.wake_ns != 0 {
            self.hists
                .record(WAKE, s.wake_ns.saturating_sub(s.scheduled_ns));
            if let Some((seq, wake)) = self.last_wake
                && seq + 1 == s.seq
            {
                self.hists.record(PERIOD, s.wake_ns.saturating_sub(wake));
            }
            self.last_wake = Some((s.seq, s.wake_ns));
        }
        if s.roundtrip_ns != 0 {
            self.hists.record(ROUNDTRIP, s.roundtrip_ns);
        }
        if s.measure_ns != 0 {
            self.hists.record(MEASURE, s.measure_ns);
        }
        if s.flags & flags::SAFE_STOP != 0 && self.snap.stop.is_none() {
            let own = self
                .checker
                .latched()
                .copied()
                .filter(|v| v.seq == s.stop_seq);
            self.snap.stop = Some(SeenStop::Plant {
                reason: StopReason::from_code(s.stop_reason),
                code: s.stop_reason,
                seq: s.stop_seq,
                own,
            });
        }
        if s.flags & flags::ENDING != 0 && self.snap.end_began.is_none() {
            self.snap.end_began = Some(s.seq);
        }
        if s.flags & flags::END != 0 {
            if self.snap.stop.is_none() && self.snap.end_began.is_some() {
                self.snap.end_at_rest = Some(s.seq);
            }
            return StateOutcome::Ended;
        }
        let t = s.seq as f64 / self.snap.rate;
        self.q.as_mut_slice().copy_from_slice(&s.q[..n]);
        self.dq.as_mut_slice().copy_from_slice(&s.dq[..n]);
        if !self.motion.started() {
            let (p, v) = self.space.map(&s.q[..n], &s.dq[..n]);
            self.motion.start(s.seq, &p, &v);
            self.recorded.start(s.seq, &p, &v);
            for i in 0..EARLY_RECORDS {
                if let Some(r) = self.early[i].take() {
                    self.replay(&r);
                }
            }
        }
        let reference = self.motion.reference(s.seq);
        let e = self
            .evaluator
            .evaluate(reference, &self.robot, &self.q, &self.dq);
        self.snap.last_error = e;
        self.snap.worst_error = self.snap.worst_error.max(e);
        if self.unrecorded.len() == REFERENCE_LAG
            && let Some(oldest) = self.unrecorded.pop_front()
        {
            self.record_reference(oldest);
        }
        self.unrecorded.push_back(Unrecorded {
            seq: s.seq,
            t_ns: s.t_ns,
            error: e,
        });
        // The metrics cover the run's duration; its end (the arm brought to rest) is checked
        // and recorded, not measured.
        if self.cycles.is_none_or(|c| s.seq < c) {
            self.pending = Some((t, e));
        }
        let mut verdict = VerdictSample {
            seq: s.seq,
            ..Default::default()
        };
        if let Some(v) = self
            .checker
            .check(s.seq, t, e, &s.q[..n], &s.dq[..n], &s.tau_applied[..n])
        {
            verdict.stop_reason = v.kind.stop_reason().code();
            verdict.index = v.index as u32;
            verdict.stop_seq = v.seq;
            verdict.value = v.value;
            verdict.bound = v.bound;
        }
        StateOutcome::Verdict(verdict)
    }

    /// No state came for `after_ms` once the run was going: the plant is gone.
    pub fn plant_silent(&mut self, after_ms: f64) {
        if self.snap.stop.is_none() {
            self.snap.stop = Some(SeenStop::PlantSilent {
                last_seq: self.snap.last_state.map(|s| s.seq),
                after_ms,
            });
        }
    }

    /// Whether a stop has been seen (the plant's, or a silent plant).
    pub fn stopped(&self) -> bool {
        self.snap.stop.is_some()
    }

    pub fn plant_is_silent(&self) -> bool {
        matches!(self.snap.stop, Some(SeenStop::PlantSilent { .. }))
    }

    pub fn states_received(&self) -> u64 {
        self.snap.states.received
    }

    pub fn histograms(&mut self) -> &mut TimingHistograms {
        &mut self.hists
    }

    /// The whole run's timing, per histogram that has values (allocates: after the loop).
    pub fn histogram_summary(
        &self,
    ) -> std::collections::BTreeMap<String, nerve_report::TimingSummary> {
        let mut timing = self.hists.summary();
        timing.retain(|_, h| h.count > 0);
        timing
    }

    pub fn progress(&self) -> Progress {
        self.snap.progress()
    }

    /// The figures as they stand (a copy: see [`Snapshot`]).
    pub fn snapshot(&self) -> Snapshot {
        self.snap
    }

    // ---- after the loop ---------------------------------------------------------------

    /// Ends the metrics: a run cut short keeps its last tick's error (with no torque after
    /// it). Call once, after the loop.
    /// The run is over: every checked state's reference goes to the recording as the
    /// generator has it (no record can come for it any more).
    pub fn record_remaining_references(&mut self) {
        self.record_references_through(u64::MAX);
    }

    pub fn finish(&mut self) {
        if let Some((t, e)) = self.pending.take() {
            self.snap
                .metrics
                .push(t, e, &[0.0; MAX_JOINTS][..self.joints]);
        }
    }
}

impl Snapshot {
    pub fn progress(&self) -> Progress {
        let last = self.last_state;
        Progress {
            cycles: last.map_or(0, |s| s.seq + 1),
            misses: last.map_or(0, |s| s.misses),
            overruns: last.map_or(0, |s| s.overruns),
            last_error: self.last_error,
            worst_error: self.worst_error,
            stopped: self.stop.is_some(),
        }
    }

    /// The run's end: when it began and when the arm was at rest (s).
    pub fn end(&self) -> Option<nerve_report::RunEndSummary> {
        self.end_began.map(|b| nerve_report::RunEndSummary {
            began_s: b as f64 / self.rate,
            at_rest_s: self.end_at_rest.map(|k| k as f64 / self.rate),
        })
    }

    pub fn metrics(&self) -> &MetricsAccumulator {
        &self.metrics
    }

    pub fn samples(&self) -> SampleCounts {
        SampleCounts {
            state: self.states.counts(),
            torque: self.torques.counts(),
            telemetry: self.telemetry.counts(),
        }
    }

    /// The plant's last report: misses, overruns and the adapter's health counters.
    pub fn last_state(&self) -> Option<&StateSample> {
        self.last_state.as_ref()
    }

    /// The stop the run ended in, described (allocates: not on the loop thread).
    pub fn safe_stop(&self) -> Option<SafeStop> {
        let rate = self.rate;
        Some(match self.stop? {
            SeenStop::Plant {
                reason,
                code,
                seq,
                own,
            } => SafeStop {
                reason: reason
                    .map_or_else(|| format!("unknown stop code {code}"), |r| r.name().into()),
                seq,
                t_s: seq as f64 / rate,
                detail: match own {
                    Some(v) => v.describe(),
                    None => format!(
                        "latched by the plant: {}",
                        reason.map_or("an unknown reason", StopReason::name)
                    ),
                },
            },
            SeenStop::PlantSilent { last_seq, after_ms } => SafeStop {
                reason: StopReason::PlantSilent.name().into(),
                seq: last_seq.unwrap_or(0),
                t_s: last_seq.unwrap_or(0) as f64 / rate,
                detail: match last_seq {
                    Some(seq) => format!(
                        "no state from the plant for {after_ms:.0} ms after seq {seq}: the plant process is gone"
                    ),
                    None => format!("no state from the plant for {after_ms:.0} ms"),
                },
            },
        })
    }
}
