//! The plant's safety policy: what the plant process decides every tick, as a state machine.
//!
//! The process loop tells the policy what happened (a torque arrived, none came by the
//! deadline, a verdict arrived, the adapter faulted, the clock overran) and asks it what to
//! do (the deadline to wait until, the torque to apply, whether to brake, whether the run is
//! over). Every input is a plain value and every decision a pure function of the inputs so
//! far, so the policy is tested with scripted inputs, without processes or clocks.
//!
//! Nothing here allocates, formats or reads a clock: a latched stop records facts
//! ([`StopCause`] is `Copy`) and [`StopCause::describe`] turns them into text after the loop.

use nerve_config::{CellConfig, LoopMode};
use nerve_model::MAX_JOINTS;

use crate::adapter::{Measurement, PlantFault};
use crate::limits::TorqueLimit;
use crate::reason::StopReason;

/// The numbers the policy works with, all integers of nanoseconds or ticks, computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyParams {
    pub joints: usize,
    /// Lockstep: no clock; every tick waits for its torque and its verdict.
    pub lockstep: bool,
    pub period_ns: u64,
    /// The torque for tick k must arrive by t_k + deadline_ns.
    pub deadline_ns: u64,
    /// The adapter measures tick k until t_k + measure_ns (`plant.measure_fraction` of
    /// the torque window).
    pub measure_ns: u64,
    /// Consecutive missing torques (or incomplete measurements) that latch a stop.
    pub max_missed_cycles: u32,
    /// How much of the last torque a miss keeps against the hold law, per tick:
    /// exp(-T / `plant.miss_fade_s`) (see [`MissHold`](crate::MissHold)).
    pub miss_fade: f64,
    /// The newest verdict may be for a tick at most this many ticks back.
    pub heartbeat_cycles: u64,
    /// Ticks the plant goes on after a stop (braking, then holding).
    pub hold_cycles: u64,
    /// The first exchange (tick 0) waits this long for the peers' first answers.
    pub start_timeout_ns: u64,
    /// Lockstep: how long a tick waits for its torque and its verdict.
    pub lockstep_timeout_ns: u64,
    pub torque_limit: TorqueLimit,
}

/// Seconds to nanoseconds; validated config values are at most a day, far from overflow.
fn ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

impl SafetyParams {
    /// The parameters of a validated cell.
    pub fn from_cell(cell: &CellConfig) -> Self {
        let rate = cell.timing.rate_hz;
        let period_ns = (1e9 / rate).round() as u64;
        Self {
            joints: cell.joints(),
            lockstep: cell.timing.mode == LoopMode::Lockstep,
            period_ns,
            deadline_ns: (cell.plant.deadline_fraction * period_ns as f64) as u64,
            measure_ns: (cell.plant.measure_fraction
                * cell.plant.deadline_fraction
                * period_ns as f64) as u64,
            max_missed_cycles: cell.plant.max_missed_cycles,
            miss_fade: (-(period_ns as f64 * 1e-9) / cell.plant.miss_fade_s).exp(),
            heartbeat_cycles: (cell.supervisor.heartbeat_timeout_ms * 1e-3 * rate).ceil() as u64,
            hold_cycles: (cell.plant.safe_stop_hold_s * rate).round() as u64,
            start_timeout_ns: ns(cell.timing.start_timeout_s),
            lockstep_timeout_ns: ns(cell.plant.lockstep_timeout_s),
            torque_limit: TorqueLimit::from_cell(cell),
        }
    }
}

/// What a tick waited for in vain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Awaited {
    Torque,
    Verdict,
}

impl Awaited {
    fn name(self) -> &'static str {
        match self {
            Awaited::Torque => "torque",
            Awaited::Verdict => "verdict",
        }
    }
}

/// A stop the supervisor latched and sent in its verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorStop {
    /// The wire code; one this build does not know still stops (on the safe side).
    pub code: u32,
    /// The joint (from 0) or axis of the violation.
    pub index: u32,
    /// The tick the violation was confirmed on.
    pub seq: u64,
    pub value: f64,
    pub bound: f64,
}

/// One verdict of the supervisor, as the policy needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    pub seq: u64,
    pub stop: Option<SupervisorStop>,
}

/// Why the plant latched a safe stop: the facts, formatted only by [`StopCause::describe`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopCause {
    DeadlineMiss {
        consecutive: u32,
    },
    NonFiniteTorque {
        joint: usize,
        value: f64,
    },
    SupervisorSilent {
        last_verdict_seq: Option<u64>,
        behind: u64,
    },
    Supervisor(SupervisorStop),
    LockstepTimeout {
        awaited: Awaited,
        timeout_ns: u64,
    },
    HandshakeTimeout {
        awaited: Awaited,
        timeout_ns: u64,
    },
    PlantFault(PlantFault),
    MeasurementMissing {
        /// The joints missing in every one of those ticks (bit j for joint j, from 0); none
        /// when they missed in turn.
        joints: u8,
        consecutive: u32,
    },
    /// The run's end began at `began` and the arm was still moving `ticks` later.
    EndTimeout {
        began: u64,
        ticks: u64,
    },
}

impl StopCause {
    pub fn reason(&self) -> StopReason {
        match self {
            StopCause::DeadlineMiss { .. } => StopReason::DeadlineMiss,
            StopCause::NonFiniteTorque { .. } => StopReason::NonFiniteTorque,
            StopCause::SupervisorSilent { .. } => StopReason::SupervisorSilent,
            StopCause::Supervisor(s) => {
                StopReason::from_code(s.code).unwrap_or(StopReason::UnknownStopCode)
            }
            StopCause::LockstepTimeout { .. } => StopReason::LockstepTimeout,
            StopCause::HandshakeTimeout { .. } => StopReason::HandshakeTimeout,
            StopCause::PlantFault(_) => StopReason::PlantFault,
            StopCause::MeasurementMissing { .. } => StopReason::MeasurementMissing,
            StopCause::EndTimeout { .. } => StopReason::EndTimeout,
        }
    }

    /// The text for summaries and logs (allocates: call it after the loop).
    pub fn describe(&self) -> String {
        match *self {
            StopCause::DeadlineMiss { consecutive } => {
                format!("{consecutive} consecutive torques missing or late")
            }
            StopCause::NonFiniteTorque { joint, value } => {
                format!("torque on joint {} was {value}", joint + 1)
            }
            StopCause::SupervisorSilent {
                last_verdict_seq,
                behind,
            } => match last_verdict_seq {
                Some(seq) => format!("newest verdict is for seq {seq}, {behind} ticks behind"),
                None => format!("no verdict at all, {behind} ticks in"),
            },
            StopCause::Supervisor(s) => match StopReason::from_code(s.code) {
                Some(reason) => format!(
                    "supervisor: {reason} (value {:.4e}, bound {:.4e}, index {})",
                    s.value, s.bound, s.index
                ),
                None => format!(
                    "supervisor sent stop code {} that this build does not know",
                    s.code
                ),
            },
            StopCause::LockstepTimeout {
                awaited,
                timeout_ns,
            } => format!("no {} within {} s", awaited.name(), timeout_ns as f64 / 1e9),
            StopCause::HandshakeTimeout {
                awaited,
                timeout_ns,
            } => format!(
                "no first {} within {} s (loop.start_timeout_s)",
                awaited.name(),
                timeout_ns as f64 / 1e9
            ),
            StopCause::PlantFault(f) => f.to_string(),
            StopCause::EndTimeout { began, ticks } => format!(
                "the run's end began at seq {began} and the arm was not at rest {ticks} ticks later (plant.end_timeout_s)"
            ),
            StopCause::MeasurementMissing {
                joints: 0,
                consecutive,
            } => format!(
                "a joint measured nothing in each of {consecutive} consecutive ticks, none in \
                 all of them"
            ),
            StopCause::MeasurementMissing {
                joints,
                consecutive,
            } => {
                let names: Vec<String> = (0..8)
                    .filter(|j| joints & (1 << j) != 0)
                    .map(|j| (j + 1).to_string())
                    .collect();
                let noun = if names.len() == 1 { "joint" } else { "joints" };
                format!(
                    "{noun} {} measured nothing for {consecutive} consecutive ticks",
                    names.join(", ")
                )
            }
        }
    }
}

/// A latched stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latched {
    pub cause: StopCause,
    /// The tick the stop refers to (for a supervisor's stop: the tick it confirmed the
    /// violation on).
    pub seq: u64,
    /// The tick the plant latched it on (the hold time counts from here).
    pub cycle: u64,
}

/// What became of a torque sample offered to the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorqueOffer {
    /// It answers this tick and is the command now (clamped; zero if it was not finite).
    Taken,
    /// It answers an earlier tick: too late, dropped.
    Late,
    /// Not a torque of this cell's (wrong joint count, or a tick not yet published): dropped.
    Rejected,
}

/// The plant's safety state machine (see the module docs).
#[derive(Debug, Clone)]
pub struct SafetyPolicy {
    p: SafetyParams,
    command: [f64; MAX_JOINTS],
    /// The last torque taken from the controller (shaped): what a run of misses fades from.
    taken: [f64; MAX_JOINTS],
    latched: Option<Latched>,
    misses: u64,
    consecutive_misses: u32,
    late: u64,
    rejected: u64,
    last_verdict_seq: Option<u64>,
    incomplete: u64,
    consecutive_incomplete: u32,
    /// The joints missing in every tick of the current run of incomplete ones.
    missing_throughout: u8,
    overruns: u64,
    skipped_ticks: u64,
    /// Ticks whose torque the rate limit changed.
    slewed: u64,
}

impl SafetyPolicy {
    pub fn new(params: SafetyParams) -> Self {
        Self {
            p: params,
            command: [0.0; MAX_JOINTS],
            taken: [0.0; MAX_JOINTS],
            latched: None,
            misses: 0,
            consecutive_misses: 0,
            late: 0,
            rejected: 0,
            last_verdict_seq: None,
            incomplete: 0,
            consecutive_incomplete: 0,
            missing_throughout: 0,
            overruns: 0,
            skipped_ticks: 0,
            slewed: 0,
        }
    }

    pub fn params(&self) -> &SafetyParams {
        &self.p
    }

    // ---- what happened ----------------------------------------------------------------

    /// A torque sample arrived while tick `k` waits. Only the answer to `k` is taken.
    pub fn offer_torque(&mut self, k: u64, seq: u64, joints: usize, tau: &[f64]) -> TorqueOffer {
        let n = self.p.joints;
        if joints != n || tau.len() < n || seq > k {
            self.rejected += 1;
            return TorqueOffer::Rejected;
        }
        if seq < k {
            self.late += 1;
            return TorqueOffer::Late;
        }
        self.consecutive_misses = 0;
        if let Some(joint) = tau[..n].iter().position(|v| !v.is_finite()) {
            let value = tau[joint];
            self.latch(k, k, StopCause::NonFiniteTorque { joint, value });
            self.command = [0.0; MAX_JOINTS];
            self.taken = [0.0; MAX_JOINTS];
            return TorqueOffer::Taken;
        }
        let previous = self.command;
        self.command[..n].copy_from_slice(&tau[..n]);
        if self
            .p
            .torque_limit
            .shape(&previous[..n], &mut self.command[..n])
        {
            self.slewed += 1;
        }
        self.taken = self.command;
        TorqueOffer::Taken
    }

    /// Tick `k`'s torque did not come by its deadline. The command fades from the last torque
    /// taken towards `hold`, the hold law at the measured state ([`MissHold::target`](
    /// crate::MissHold::target)): the m-th miss in a row applies w^m of the one and 1 - w^m
    /// of the other (w = [`SafetyParams::miss_fade`]), clamped and slewed like a taken torque.
    /// A joint whose `hold` is not finite keeps its command as it is (a fade under way is not
    /// undone).
    pub fn torque_missing(&mut self, k: u64, hold: &[f64]) {
        self.misses += 1;
        self.consecutive_misses = self.consecutive_misses.saturating_add(1);
        let n = self.p.joints;
        let kept = self
            .p
            .miss_fade
            .powi(self.consecutive_misses.min(i32::MAX as u32) as i32);
        let previous = self.command;
        for ((c, &last), &h) in self.command[..n]
            .iter_mut()
            .zip(&self.taken[..n])
            .zip(hold.iter().chain(std::iter::repeat(&f64::NAN)))
        {
            if h.is_finite() {
                *c = kept * last + (1.0 - kept) * h;
            }
        }
        if self
            .p
            .torque_limit
            .shape(&previous[..n], &mut self.command[..n])
        {
            self.slewed += 1;
        }
        if k == 0 || self.p.lockstep {
            self.timed_out(k, Awaited::Torque);
        } else if self.consecutive_misses >= self.p.max_missed_cycles {
            let consecutive = self.consecutive_misses;
            self.latch(k, k, StopCause::DeadlineMiss { consecutive });
        }
    }

    /// Tick `k` waited for `awaited` as long as it may: the handshake's start timeout, or
    /// lockstep's own.
    fn timed_out(&mut self, k: u64, awaited: Awaited) {
        let cause = if k == 0 {
            StopCause::HandshakeTimeout {
                awaited,
                timeout_ns: self.p.start_timeout_ns,
            }
        } else {
            StopCause::LockstepTimeout {
                awaited,
                timeout_ns: self.p.lockstep_timeout_ns,
            }
        };
        self.latch(k, k, cause);
    }

    /// A verdict arrived during tick `k`: the supervisor's heartbeat, perhaps its stop.
    pub fn offer_verdict(&mut self, k: u64, verdict: Verdict) {
        self.last_verdict_seq = Some(
            self.last_verdict_seq
                .map_or(verdict.seq, |s| s.max(verdict.seq)),
        );
        if let Some(stop) = verdict.stop {
            self.latch(k, stop.seq, StopCause::Supervisor(stop));
        }
    }

    /// Tick `k` (the handshake, or any lockstep tick) got no verdict for itself in time.
    pub fn verdict_missing(&mut self, k: u64) {
        self.timed_out(k, Awaited::Verdict);
    }

    /// Realtime, after the handshake: is the verdict stream keeping up with tick `k`? It is
    /// silent when its newest verdict is more than `heartbeat_cycles` ticks behind, however
    /// many (old) verdicts keep arriving.
    pub fn check_heartbeat(&mut self, k: u64) {
        let behind = match self.last_verdict_seq {
            Some(seq) => k.saturating_sub(seq),
            None => k.saturating_add(1),
        };
        if behind > self.p.heartbeat_cycles {
            let last_verdict_seq = self.last_verdict_seq;
            self.latch(
                k,
                k,
                StopCause::SupervisorSilent {
                    last_verdict_seq,
                    behind,
                },
            );
        }
    }

    /// The adapter's measurement of tick `k`.
    pub fn measured(&mut self, k: u64, m: Measurement) {
        match m {
            Measurement::Complete => self.consecutive_incomplete = 0,
            Measurement::Missing { joints } => {
                self.incomplete += 1;
                // The stop names the joints that missed throughout, not whichever else was
                // late in its last tick.
                self.missing_throughout = if self.consecutive_incomplete == 0 {
                    joints
                } else {
                    self.missing_throughout & joints
                };
                self.consecutive_incomplete = self.consecutive_incomplete.saturating_add(1);
                if self.consecutive_incomplete >= self.p.max_missed_cycles {
                    let consecutive = self.consecutive_incomplete;
                    let joints = self.missing_throughout;
                    self.latch(
                        k,
                        k,
                        StopCause::MeasurementMissing {
                            joints,
                            consecutive,
                        },
                    );
                }
            }
        }
    }

    /// The adapter failed at tick `k`. A fatal fault (it cannot act any more) ends the run
    /// with the next tick (see [`run_over`](Self::run_over)); after any other (a drive's
    /// own fault) the stop runs its course like every other.
    pub fn plant_fault(&mut self, k: u64, fault: PlantFault) {
        self.latch(k, k, StopCause::PlantFault(fault));
    }

    /// The run's end began at `began` and the arm is not at rest at tick `k`, the end's
    /// timeout: the adapter's safe stop takes over.
    pub fn end_timeout(&mut self, k: u64, began: u64) {
        self.latch(
            k,
            k,
            StopCause::EndTimeout {
                began,
                ticks: k - began,
            },
        );
    }

    /// The plant's own clock overran by more than a period and dropped `skipped` ticks.
    pub fn overrun(&mut self, skipped: u64) {
        self.overruns += 1;
        self.skipped_ticks += skipped;
    }

    fn latch(&mut self, cycle: u64, seq: u64, cause: StopCause) {
        if self.latched.is_none() {
            self.latched = Some(Latched { cause, seq, cycle });
        }
    }

    // ---- what to do -------------------------------------------------------------------

    /// Until when tick `k` waits for its torque: the first exchange as long as a start may
    /// take; lockstep up to its timeout; realtime until t_k + deadline, and when the plant
    /// itself woke late, at least half a window after the state went out (the controller
    /// cannot answer a state before it is sent).
    pub fn torque_deadline(&self, k: u64, scheduled_ns: u64, published_ns: u64) -> u64 {
        if k == 0 {
            published_ns.saturating_add(self.p.start_timeout_ns)
        } else if self.p.lockstep {
            published_ns.saturating_add(self.p.lockstep_timeout_ns)
        } else {
            let window = self.p.deadline_ns;
            scheduled_ns
                .saturating_add(window)
                .max(published_ns.saturating_add(window / 2))
        }
    }

    /// Until when the adapter may take to measure a tick: `measure_ns` (a quarter of the
    /// torque window by default) after the tick's start (or after now, if the plant woke
    /// late), so the controller keeps the rest of the window; lockstep: the lockstep
    /// timeout.
    pub fn measure_deadline(&self, scheduled_ns: u64, now_ns: u64) -> u64 {
        if self.p.lockstep {
            now_ns.saturating_add(self.p.lockstep_timeout_ns)
        } else {
            scheduled_ns.max(now_ns).saturating_add(self.p.measure_ns)
        }
    }

    /// Until when tick `k` waits for its own verdict (the handshake and lockstep only).
    pub fn verdict_deadline(&self, k: u64, now_ns: u64) -> u64 {
        now_ns.saturating_add(if k == 0 {
            self.p.start_timeout_ns
        } else {
            self.p.lockstep_timeout_ns
        })
    }

    /// Whether tick `k` must wait for its own verdict before it moves on.
    pub fn waits_for_verdict(&self, k: u64) -> bool {
        !self.stopped() && (k == 0 || self.p.lockstep)
    }

    pub fn has_verdict_for(&self, k: u64) -> bool {
        self.last_verdict_seq.is_some_and(|s| s >= k)
    }

    /// The torque to apply over this tick: the latest answer, clamped; after a miss, the fade
    /// from it to the hold law.
    pub fn command(&self) -> &[f64] {
        &self.command[..self.p.joints]
    }

    pub fn stopped(&self) -> bool {
        self.latched.is_some()
    }

    /// Whether the stop is the adapter's own fatal failure (it is not to be driven any more).
    pub fn adapter_failed(&self) -> bool {
        self.latched
            .is_some_and(|l| matches!(l.cause, StopCause::PlantFault(f) if f.kind.is_fatal()))
    }

    pub fn latched(&self) -> Option<&Latched> {
        self.latched.as_ref()
    }

    /// Whether tick `k` ends the run: the hold time after a stop has passed, or the adapter
    /// failed (it cannot brake, so there is nothing to hold for).
    pub fn run_over(&self, k: u64) -> bool {
        self.latched.is_some_and(|l| {
            (self.adapter_failed() && k > l.cycle)
                || k >= l.cycle.saturating_add(self.p.hold_cycles)
        })
    }

    // ---- counters ---------------------------------------------------------------------

    /// Missing or late torques so far.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// Torques that arrived after their tick's deadline (dropped, never applied).
    pub fn late_torques(&self) -> u64 {
        self.late
    }

    /// Torque samples that were not this cell's (wrong joint count, a future tick).
    pub fn rejected_torques(&self) -> u64 {
        self.rejected
    }

    /// Overruns of the plant's own clock, and the ticks they skipped.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    pub fn skipped_ticks(&self) -> u64 {
        self.skipped_ticks
    }

    /// Ticks whose torque `robot.torque_rate_limit` changed.
    pub fn slewed_torques(&self) -> u64 {
        self.slewed
    }

    pub fn incomplete_measurements(&self) -> u64 {
        self.incomplete
    }
}
