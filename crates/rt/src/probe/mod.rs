//! Can this machine run a cell? Read-only checks of the kernel, cgroups, CPUs, limits,
//! capabilities and shared memory, and a short measurement of wake-up latency at the
//! cell's priority and rate, judged against the cell's deadlines.
//!
//! The caller describes what the cell needs in a [`Request`] (nerve-rt knows nothing of
//! cell files); [`assess`] returns an [`Assessment`]: one [`Check`] per item with a
//! [`Verdict`], the value found and what to do about it, plus the [`Measurement`] when one
//! was asked for. [`Assessment::one_line`] is the summary `nerve run` prints.
//!
//! Verdicts: `fail` means the cell cannot run as configured: a real-time setting it asks for
//! cannot be applied while `loop.require_rt = true` (the processes would refuse to start),
//! /dev/shm is missing or full, a CPU it pins to does not exist, or the measurement makes
//! a deadline_miss safe stop likely (P >= 50 %) within the cell's duration. `warn` is
//! everything that costs latency or would fail in another setting (under systemd, without
//! `require_rt`). The estimation method is in [`measure`](mod@measure).
//!
//! Nothing here writes anything, except that the measurement holds /dev/cpu_dma_latency
//! while it runs when the cell asks for it, as the cell's processes would.

mod facts;
mod judge;
pub mod measure;
mod stale;

use std::fmt;

use serde::Serialize;

pub use measure::Measurement;

/// What a cell needs from the machine.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Request {
    /// The cell's name, for messages.
    pub cell: String,
    pub rate_hz: f64,
    /// A torque must arrive by t_k + deadline_fraction x T.
    pub deadline_fraction: f64,
    /// Consecutive misses that latch a safe stop.
    pub max_missed_cycles: u32,
    /// The run's length; `None` for a cell that runs until stopped.
    pub duration_s: Option<f64>,
    /// The cell's processes; the first one runs the clock (the plant), and the measurement
    /// uses its priority and CPU.
    pub processes: Vec<Process>,
    pub lock_memory: bool,
    pub dma_latency: bool,
    /// The processes refuse to start when a real-time setting fails.
    pub require_rt: bool,
}

/// One process of the cell and how its loop thread runs.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Process {
    pub name: String,
    /// SCHED_FIFO priority; `None` for normal scheduling.
    pub priority: Option<u8>,
    /// The CPU its loop thread is pinned to.
    pub cpu: Option<usize>,
    /// It busy-polls (a spin wait) instead of sleeping.
    pub spins: bool,
}

impl Request {
    /// The period T in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round().max(1.0) as u64
    }

    /// The deadline budget B = deadline_fraction x T in nanoseconds.
    pub fn budget_ns(&self) -> u64 {
        (self.deadline_fraction * self.period_ns() as f64) as u64
    }

    /// A stall longer than this makes `max_missed_cycles` consecutive misses:
    /// B + (m - 1) x T.
    pub fn stall_limit_ns(&self) -> u64 {
        self.budget_ns() + u64::from(self.max_missed_cycles.max(1) - 1) * self.period_ns()
    }

    /// The controller's loop is pinned to the clock process's CPU. A stall of that CPU then
    /// holds both: the plant wakes after it, misses the one torque in flight (two, when the
    /// stall began before the previous deadline) and skips the ticks the stall covered as
    /// its own overruns, and the controller answers the next state at once. So a stall
    /// costs one or two misses, never a run of them.
    pub fn controller_shares_clock_cpu(&self) -> bool {
        let clock = self.processes.first().and_then(|p| p.cpu);
        clock.is_some()
            && self
                .processes
                .iter()
                .any(|p| p.name == "controller" && p.cpu == clock)
    }

    fn highest_priority(&self) -> Option<u8> {
        self.processes.iter().filter_map(|p| p.priority).max()
    }
}

/// How a check came out. Ordered: `Ok < Warn < Fail`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Ok,
    Warn,
    Fail,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Verdict::Ok => "ok",
            Verdict::Warn => "warn",
            Verdict::Fail => "fail",
        })
    }
}

/// One item: what was looked at, the verdict, the value found and what to do about it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Check {
    /// Stable identifier, e.g. `rt_throttling` (for scripts reading the JSON).
    pub id: &'static str,
    pub title: &'static str,
    pub verdict: Verdict,
    pub found: String,
    /// What to do; empty when nothing needs doing.
    pub advice: String,
}

impl fmt::Display for Check {
    /// One line: `verdict  title  found[; advice]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:<4}  {:<24} {}", self.verdict, self.title, self.found)?;
        if !self.advice.is_empty() {
            write!(f, " -> {}", self.advice)?;
        }
        Ok(())
    }
}

/// Everything [`assess`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Assessment {
    pub request: Request,
    /// The read-only checks, then (with a measurement) the measured ones.
    pub checks: Vec<Check>,
    pub measurement: Option<Measurement>,
    /// Why a requested measurement could not run.
    pub measurement_error: Option<String>,
}

impl Assessment {
    /// The worst verdict.
    pub fn verdict(&self) -> Verdict {
        self.checks
            .iter()
            .map(|c| c.verdict)
            .max()
            .unwrap_or(Verdict::Ok)
    }

    /// True unless some check failed: the cell can run as configured.
    pub fn can_run(&self) -> bool {
        self.verdict() != Verdict::Fail
    }

    /// The checks with the given verdict.
    pub fn with_verdict(&self, verdict: Verdict) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(move |c| c.verdict == verdict)
    }

    /// True when the measurement saw a stall longer than the cell's miss budget
    /// ([`Request::stall_limit_ns`]): one such stall of the controller latches a
    /// deadline_miss safe stop. With the controller on the plant's CPU a stall costs one or
    /// two misses whatever its length, so only a cell that stops after one or two counts.
    /// False without a measurement.
    pub fn stall_exceeds_miss_budget(&self) -> bool {
        self.measurement.as_ref().is_some_and(|m| {
            if m.controller_shares_clock_cpu {
                m.stalls_at_limit + m.stalls_one_short > 0
            } else {
                m.max_ns > m.stall_limit_ns
            }
        })
    }

    /// One line for `nerve run`: the verdict, what failed (or the warnings' titles), and
    /// the measured prediction when there is one.
    pub fn one_line(&self) -> String {
        let cell = &self.request.cell;
        let titles = |v| {
            self.with_verdict(v)
                .map(|c| c.title)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut line = match self.verdict() {
            // The measured checks are summed up by the measurement's part of the line.
            Verdict::Fail => format!(
                "nerve doctor: {cell} cannot run as configured here: {}",
                self.with_verdict(Verdict::Fail)
                    .map(|c| match c.id {
                        "wake_latency" | "deadline_misses" | "safe_stop" => c.title.to_owned(),
                        _ => format!("{}: {}", c.title, c.found),
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
            Verdict::Warn => format!(
                "nerve doctor: {cell} can run here, with warnings ({})",
                titles(Verdict::Warn)
            ),
            Verdict::Ok => format!("nerve doctor: {cell}: every check passed"),
        };
        if let Some(m) = &self.measurement {
            line.push_str(&format!(
                "; measured {} s: longest stall {}, {:.1} wake-ups in 10 000 later than {} \
                 ({:.1} late ticks with the backlog), so {:.0} to {:.0} misses per 10 000 \
                 and P(deadline_miss safe stop within {}) {:.0} %",
                m.seconds,
                fmt_ns(m.max_ns),
                m.late_wakeups_per_10k,
                fmt_ns(m.budget_ns),
                m.late_ticks_per_10k,
                m.misses_per_10k_low,
                m.misses_per_10k_high,
                fmt_horizon(m.horizon_s),
                m.safe_stop_probability * 100.0
            ));
        } else if let Some(why) = &self.measurement_error {
            line.push_str(&format!("; no measurement: {why}"));
        } else {
            line.push_str(" (not measured)");
        }
        line
    }
}

impl fmt::Display for Assessment {
    /// The full report: a header, one line per check, the measured latencies.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.request;
        writeln!(
            f,
            "nerve doctor: {} at {} Hz: deadline budget {} ({} x {}), safe stop after {} \
             consecutive misses (a stall over {}), {}",
            r.cell,
            r.rate_hz,
            fmt_ns(r.budget_ns()),
            r.deadline_fraction,
            fmt_ns(r.period_ns()),
            r.max_missed_cycles,
            fmt_ns(r.stall_limit_ns()),
            r.duration_s
                .map_or("until stopped".to_owned(), |d| format!("runs {d} s"))
        )?;
        for check in &self.checks {
            writeln!(f, "  {check}")?;
        }
        if let Some(m) = &self.measurement {
            writeln!(
                f,
                "  measured {} s ({} wake-ups, {}): wake-up latency p50 {}  p99 {}  p99.9 {}  max {}",
                m.seconds,
                m.wakeups,
                m.scheduling,
                fmt_ns(m.p50_ns),
                fmt_ns(m.p99_ns),
                fmt_ns(m.p999_ns),
                fmt_ns(m.max_ns)
            )?;
        }
        write!(f, "{}", self.one_line())
    }
}

/// Runs every read-only check, then, with `measure_s`, the measurement and its checks.
pub fn assess(request: &Request, measure_s: Option<f64>) -> Assessment {
    let pinned: Vec<usize> = request.processes.iter().filter_map(|p| p.cpu).collect();
    let facts = facts::gather(&pinned);
    let mut checks = judge::judge(request, &facts);
    let (measurement, measurement_error) = match measure_s.map(|s| measure::measure(request, s)) {
        None => (None, None),
        Some(Ok(m)) => {
            checks.extend(judge::judge_measurement(request, &m));
            (Some(m), None)
        }
        Some(Err(why)) => {
            checks.push(judge::MEASUREMENT.check(
                Verdict::Warn,
                why.clone(),
                "the deadlines were not measured",
            ));
            (None, Some(why))
        }
    };
    Assessment {
        request: request.clone(),
        checks,
        measurement,
        measurement_error,
    }
}

/// `21.4 us`, `12.3 ms`, `1.20 s`.
pub(crate) fn fmt_ns(ns: u64) -> String {
    let ns = ns as f64;
    if ns < 1e6 {
        format!("{:.1} us", ns / 1e3)
    } else if ns < 1e9 {
        format!("{:.1} ms", ns / 1e6)
    } else {
        format!("{:.2} s", ns / 1e9)
    }
}

fn fmt_horizon(seconds: f64) -> String {
    if seconds == 3600.0 {
        "an hour".into()
    } else {
        format!("{seconds} s")
    }
}

/// The paper cell's needs (1 kHz, budget 0.8 T, 10 misses, 10 s; plant 80, controller 79),
/// for the tests of this module.
#[cfg(test)]
pub(crate) fn test_request() -> Request {
    let process = |name: &str, priority| Process {
        name: name.into(),
        priority: Some(priority),
        cpu: None,
        spins: false,
    };
    Request {
        cell: "c".into(),
        rate_hz: 1000.0,
        deadline_fraction: 0.8,
        max_missed_cycles: 10,
        duration_s: Some(10.0),
        processes: vec![process("plant", 80), process("controller", 79)],
        lock_memory: true,
        dma_latency: true,
        require_rt: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request() -> Request {
        test_request()
    }

    fn check(verdict: Verdict, title: &'static str) -> Check {
        Check {
            id: "x",
            title,
            verdict,
            found: format!("{title} found"),
            advice: String::new(),
        }
    }

    #[test]
    fn budgets_follow_the_cell() {
        let r = request();
        assert_eq!(
            (r.period_ns(), r.budget_ns(), r.stall_limit_ns()),
            (1_000_000, 800_000, 9_800_000)
        );
    }

    #[test]
    fn the_worst_verdict_decides_and_the_line_names_it() {
        let mut a = Assessment {
            request: request(),
            checks: vec![check(Verdict::Ok, "a"), check(Verdict::Warn, "b")],
            measurement: None,
            measurement_error: None,
        };
        assert!(a.can_run());
        assert_eq!(
            a.one_line(),
            "nerve doctor: c can run here, with warnings (b) (not measured)"
        );
        a.checks.push(check(Verdict::Fail, "d"));
        assert!(!a.can_run());
        assert!(
            a.one_line()
                .starts_with("nerve doctor: c cannot run as configured here: d: d found"),
            "{}",
            a.one_line()
        );
    }

    #[test]
    fn a_check_is_one_line() {
        let mut c = check(Verdict::Warn, "RT throttling");
        c.advice = "do this".into();
        let text = c.to_string();
        assert_eq!(text.lines().count(), 1);
        assert!(text.starts_with("warn  RT throttling"), "{text}");
        assert!(text.ends_with("-> do this"), "{text}");
    }

    #[test]
    fn durations_read_naturally() {
        assert_eq!(fmt_ns(21_400), "21.4 us");
        assert_eq!(fmt_ns(12_345_678), "12.3 ms");
        assert_eq!(fmt_ns(1_200_000_000), "1.20 s");
    }
}
