//! The measurement: a thread at the clock process's priority and CPU wakes on the cell's
//! period with the plant's absolute-time clock, and what its wake-up latencies predict for
//! the cell's deadlines.
//!
//! # Estimation method
//!
//! Let T be the period and B = `deadline_fraction` x T the deadline budget.
//!
//! * The thread never drops its backlog (unlike the plant, which skips ticks after an
//!   overrun, and unlike cyclictest, which does the same): a stall of length S shows as a
//!   *run* of about (S - B) / T consecutive *late ticks*, wake-ups later than B, because the
//!   clock delivers every tick that fell due during the stall at once. Each run is one
//!   *stall*; cyclictest would count it as one late wake-up. A late tick is a tick whose
//!   torque the controller could not have sent by t_k + B had the same stall hit it, so
//!   the cell's misses follow the late ticks, not the stalls.
//! * The latency percentiles and the late wake-ups are counted the way cyclictest and the
//!   plant's own `wake_latency` count them: over the *wake-ups*, the ticks that were not yet
//!   due when the thread last woke (a tick is backlog when the previous one was a period or
//!   more late), so one stall is one late wake-up there.
//! * The misses per 10 000 cycles are given as a range. At most (every tick a stall covers
//!   misses): late ticks + stalls x `deadline_fraction`, because the stall began somewhere
//!   in the period before its first late tick, and with probability B / T before the
//!   previous tick's deadline too. At least one miss per stall: stalls.
//! * `max_missed_cycles` = m consecutive misses latch a safe stop. A stall of m or more
//!   late ticks is such an event; one of m - 1 is one with probability `deadline_fraction`.
//!   Their rate r (events per second measured) is scaled to the cell's duration D assuming
//!   stalls arrive independently (a Poisson process): N = r x D expected events, and
//!   P(at least one safe stop) = 1 - exp(-N). A cell without a duration is judged per hour.
//!
//! * When the controller is pinned to the plant's CPU
//!   ([`Request::controller_shares_clock_cpu`]), a stall holds the plant too, which then
//!   skips the ticks it covered instead of missing them: one miss per stall, and with
//!   probability `deadline_fraction` a second (the stall began before the previous tick's
//!   deadline). The range is stalls to stalls x (1 + `deadline_fraction`), and only a cell
//!   with `max_missed_cycles` of 1 or 2 can be safe-stopped by a stall. Three pairs of a
//!   run of the paper cell pinned so and one unpinned, on the development VM: pinned 37-51
//!   misses per 10 000 and no safe stop, unpinned 15-67 misses before a deadline_miss stop
//!   in each run.
//!
//! The thread stands in for the controller and assumes the controller's CPU stalls as the
//! thread's did; a stall of the plant itself skips ticks rather than missing them. A timer
//! wake-up waits for its own (virtual) CPU, while the controller is woken by the plant's
//! event and may run on another one, so the real misses fall inside the range rather than at
//! its top: on the 2-vCPU development VM, five pairs of a 5 s measurement and a 10 s
//! realtime run of the paper cell gave ranges of about 40-60 to 550-1350 misses per 10 000
//! against 100-220 measured, and four of the five runs safe-stopped where P(safe stop) was
//! near 1.

use serde::Serialize;

use crate::{DEFAULT_STACK_BYTES, Outcome, PeriodicClock, RtRequest, apply, spawn_normal_thread};

use super::Request;

/// Ticks measured before the figures start (thread start-up, first migration).
const WARMUP_TICKS: usize = 10;

/// What one measurement found, with the estimates derived from it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measurement {
    pub seconds: f64,
    pub cycles: u64,
    /// How the thread ran, e.g. "SCHED_FIFO priority 80, CPU 1", or why it could not.
    pub scheduling: String,
    /// True when the thread got the requested priority and CPU.
    pub as_configured: bool,
    /// Ticks that were not yet due when the thread last woke: what cyclictest counts.
    pub wakeups: u64,
    /// Wake-up latency percentiles over those.
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    /// The longest wake-up latency: the longest stall the thread saw.
    pub max_ns: u64,
    /// The deadline budget B (`deadline_fraction` x period).
    pub budget_ns: u64,
    /// Wake-ups later than B, and per 10 000 wake-ups (cyclictest's figure).
    pub late_wakeups: u64,
    pub late_wakeups_per_10k: f64,
    /// Ticks woken later than B, the backlog after a stall included.
    pub late_ticks: u64,
    /// Runs of consecutive late ticks: the stalls.
    pub stalls: u64,
    /// The most late ticks one stall made.
    pub longest_stall_ticks: u64,
    /// A wake-up later than this means `max_missed_cycles` consecutive late ticks.
    pub stall_limit_ns: u64,
    /// The controller shares the plant's CPU: a stall costs one or two misses, not a run.
    pub controller_shares_clock_cpu: bool,
    /// Stalls that make `max_missed_cycles` consecutive misses, and those one miss short of
    /// it (of at least m late ticks and of m - 1; pinned with the plant: one or two misses).
    pub stalls_at_limit: u64,
    pub stalls_one_short: u64,
    /// Late ticks per 10 000 cycles.
    pub late_ticks_per_10k: f64,
    /// The range of the cell's deadline misses per 10 000 cycles (see the method above):
    /// one per stall, and every tick a stall covers.
    pub misses_per_10k_low: f64,
    pub misses_per_10k_high: f64,
    /// Expected safe-stop events per second of running.
    pub safe_stops_per_s: f64,
    /// The span the risk is judged over: the cell's duration, or an hour.
    pub horizon_s: f64,
    pub expected_safe_stops: f64,
    /// P(at least one deadline_miss safe stop within the horizon).
    pub safe_stop_probability: f64,
}

/// The wake-up latencies of one measurement, before [`analyse`] turns them into figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Latencies {
    /// One per tick, in order, the backlog after a stall included (ns).
    pub latencies: Vec<u64>,
    /// How the thread ran, e.g. "SCHED_FIFO priority 80, CPU 1", or why it could not.
    pub scheduling: String,
    /// True when the thread got the requested priority and CPU.
    pub as_configured: bool,
}

/// Measures for `seconds` on a spawned thread with the first process's priority and CPU
/// (and the cell's cpu_dma_latency request while it runs). Errors only when the thread
/// cannot be started; a priority that cannot be applied is measured without it and said so.
pub fn measure(request: &Request, seconds: f64) -> Result<Measurement, String> {
    let recorded = record(request, seconds)?;
    Ok(analyse(
        request,
        &recorded.latencies,
        seconds,
        recorded.scheduling,
        recorded.as_configured,
    ))
}

/// The measurement's raw latencies, for callers that keep them (`nerve bench` logs them
/// as histograms beside the cell's own); [`measure`] is this followed by [`analyse`].
pub fn record(request: &Request, seconds: f64) -> Result<Latencies, String> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!(
            "measurement length must be positive, got {seconds} s"
        ));
    }
    let period_ns = request.period_ns();
    let ticks = (seconds * 1e9 / period_ns as f64).ceil() as usize;
    let clock = request.processes.first().cloned().unwrap_or_default();
    let rt = RtRequest {
        priority: clock.priority,
        cpu: clock.cpu,
        lock_memory: false,
        dma_latency: request.dma_latency,
    };
    // Spawned under normal scheduling; the measurement sets its own priority and CPU.
    let thread = spawn_normal_thread("nerve-probe", DEFAULT_STACK_BYTES, move || {
        // Written here, before the clock starts, so no page fault lands in the measurement.
        let mut latencies = vec![u64::MAX; ticks + WARMUP_TICKS];
        let (report, _guard) = apply(&rt);
        let mut clock = PeriodicClock::starting_now(period_ns);
        for slot in latencies.iter_mut() {
            *slot = clock.wait().latency_ns();
        }
        latencies.drain(..WARMUP_TICKS);
        (report, latencies)
    })
    .map_err(|e| format!("cannot start the measuring thread: {e}"))?;
    let (report, latencies) = thread
        .join()
        .map_err(|_| "the measuring thread panicked".to_owned())?;
    let scheduling = match (&report.scheduling, &report.affinity) {
        (Outcome::Failed(why), _) | (_, Outcome::Failed(why)) => {
            format!("not as configured: {why}")
        }
        (sched, pin) => {
            let sched = match sched {
                Outcome::Applied(what) => what.clone(),
                _ => "normal scheduling".into(),
            };
            match pin {
                Outcome::Applied(_) => format!("{sched}, CPU {}", clock.cpu.unwrap_or(0)),
                _ => format!("{sched}, any CPU"),
            }
        }
    };
    let as_configured = report.scheduling.is_ok() && report.affinity.is_ok();
    Ok(Latencies {
        latencies,
        scheduling,
        as_configured,
    })
}

/// The figures and estimates from a sequence of wake-up latencies (one per tick, in order).
pub fn analyse(
    request: &Request,
    latencies: &[u64],
    seconds: f64,
    scheduling: String,
    as_configured: bool,
) -> Measurement {
    let period_ns = request.period_ns();
    let budget_ns = request.budget_ns();
    let m = u64::from(request.max_missed_cycles.max(1));
    // The wake-ups: each tick unless the one before it was a period or more late.
    let mut sorted: Vec<u64> = latencies
        .iter()
        .enumerate()
        .filter(|&(k, _)| k == 0 || latencies[k - 1] < period_ns)
        .map(|(_, &latency)| latency)
        .collect();
    sorted.sort_unstable();
    let late_wakeups = sorted.iter().filter(|&&l| l > budget_ns).count() as u64;
    let percentile = |q: f64| -> u64 {
        if sorted.is_empty() {
            return 0;
        }
        let rank = (q * sorted.len() as f64).ceil() as usize;
        sorted[rank.clamp(1, sorted.len()) - 1]
    };

    let (mut late, mut runs, mut longest, mut at_limit, mut one_short, mut run) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let shared = request.controller_shares_clock_cpu();
    let mut close_run = |run: u64| {
        if run == 0 {
            return;
        }
        runs += 1;
        longest = longest.max(run);
        // Pinned with the plant, a stall of any length makes one miss, or two.
        let misses = if shared { run.min(1) } else { run };
        if misses >= m {
            at_limit += 1;
        } else if misses + 1 == m {
            one_short += 1;
        }
    };
    for &latency in latencies {
        if latency > budget_ns {
            late += 1;
            run += 1;
        } else {
            close_run(run);
            run = 0;
        }
    }
    close_run(run);

    let cycles = latencies.len() as u64;
    let per_10k = |n: f64| {
        if cycles == 0 {
            0.0
        } else {
            n * 10_000.0 / cycles as f64
        }
    };
    let f = request.deadline_fraction;
    let events = at_limit as f64 + f * one_short as f64;
    let safe_stops_per_s = if seconds > 0.0 { events / seconds } else { 0.0 };
    let horizon_s = request.duration_s.unwrap_or(3600.0);
    let expected_safe_stops = safe_stops_per_s * horizon_s;
    Measurement {
        seconds,
        cycles,
        scheduling,
        as_configured,
        wakeups: sorted.len() as u64,
        p50_ns: percentile(0.50),
        p99_ns: percentile(0.99),
        p999_ns: percentile(0.999),
        max_ns: sorted.last().copied().unwrap_or(0),
        budget_ns,
        late_wakeups,
        late_wakeups_per_10k: if sorted.is_empty() {
            0.0
        } else {
            late_wakeups as f64 * 10_000.0 / sorted.len() as f64
        },
        late_ticks: late,
        stalls: runs,
        longest_stall_ticks: longest,
        stall_limit_ns: budget_ns + (m - 1) * period_ns,
        stalls_at_limit: at_limit,
        stalls_one_short: one_short,
        late_ticks_per_10k: per_10k(late as f64),
        controller_shares_clock_cpu: shared,
        misses_per_10k_low: per_10k(runs as f64),
        misses_per_10k_high: if shared {
            per_10k(runs as f64 * (1.0 + f))
        } else {
            per_10k(late as f64 + runs as f64 * f)
        },
        safe_stops_per_s,
        horizon_s,
        expected_safe_stops,
        safe_stop_probability: 1.0 - (-expected_safe_stops).exp(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::test_request;

    /// The paper cell with a safe stop after 3 misses.
    fn paper_like() -> Request {
        Request {
            max_missed_cycles: 3,
            ..test_request()
        }
    }

    const US: u64 = 1_000;

    #[test]
    fn a_quiet_machine_predicts_nothing() {
        let lat = vec![20 * US; 10_000];
        let m = analyse(&paper_like(), &lat, 10.0, String::new(), true);
        assert_eq!((m.p50_ns, m.p99_ns, m.max_ns), (20 * US, 20 * US, 20 * US));
        assert_eq!((m.late_ticks, m.stalls), (0, 0));
        assert_eq!((m.misses_per_10k_low, m.misses_per_10k_high), (0.0, 0.0));
        assert_eq!(m.safe_stop_probability, 0.0);
    }

    #[test]
    fn stalls_count_as_runs_of_late_ticks() {
        let mut lat = vec![20 * US; 10_000];
        // A 2.5 ms stall: the backlog comes out at 2.5, 1.5, 0.5 ms: two ticks past 800 us.
        lat[100..103].copy_from_slice(&[2500 * US, 1500 * US, 500 * US]);
        // A 5 ms stall: 5, 4, 3, 2, 1 ms late: five ticks.
        lat[5000..5005].copy_from_slice(&[5000 * US, 4000 * US, 3000 * US, 2000 * US, 1000 * US]);
        let m = analyse(&paper_like(), &lat, 10.0, String::new(), true);
        assert_eq!((m.late_ticks, m.stalls, m.longest_stall_ticks), (7, 2, 5));
        // A tick after one a period or more late was already due: not a wake-up. Two after
        // the first stall, five after the second; one late wake-up each.
        assert_eq!((m.wakeups, m.late_wakeups), (10_000 - 7, 2));
        assert_eq!(m.late_ticks_per_10k, 7.0);
        assert_eq!(m.max_ns, 5000 * US);
        assert_eq!(m.stall_limit_ns, 2800 * US);
        // 7 late + 2 runs x 0.8 over 10 000 cycles.
        assert!((m.misses_per_10k_high - 8.6).abs() < 1e-9);
        assert_eq!(m.misses_per_10k_low, 2.0);
        // One run >= 3 and one run of exactly 2 (counted with probability 0.8), in 10 s,
        // judged over the cell's 10 s.
        assert_eq!((m.stalls_at_limit, m.stalls_one_short), (1, 1));
        assert!((m.expected_safe_stops - 1.8).abs() < 1e-9);
        assert!((m.safe_stop_probability - (1.0 - (-1.8f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn pinned_with_the_plant_a_stall_is_one_or_two_misses_not_a_run() {
        let mut req = paper_like();
        for p in &mut req.processes {
            p.cpu = Some(0);
        }
        assert!(req.controller_shares_clock_cpu());
        let mut lat = vec![20 * US; 10_000];
        // The same two stalls as above: 2 and 5 late ticks, either enough for m = 3 alone.
        lat[100..103].copy_from_slice(&[2500 * US, 1500 * US, 500 * US]);
        lat[5000..5005].copy_from_slice(&[5000 * US, 4000 * US, 3000 * US, 2000 * US, 1000 * US]);
        let m = analyse(&req, &lat, 10.0, String::new(), true);
        assert!(m.controller_shares_clock_cpu);
        assert_eq!((m.late_ticks, m.stalls, m.longest_stall_ticks), (7, 2, 5));
        assert_eq!(m.misses_per_10k_low, 2.0);
        assert!((m.misses_per_10k_high - 3.6).abs() < 1e-9);
        assert_eq!((m.stalls_at_limit, m.stalls_one_short), (0, 0));
        assert_eq!(m.safe_stop_probability, 0.0);
        // A cell that stops after 2 misses is at risk from every stall with probability f.
        req.max_missed_cycles = 2;
        let m = analyse(&req, &lat, 10.0, String::new(), true);
        assert_eq!((m.stalls_at_limit, m.stalls_one_short), (0, 2));
        assert!((m.expected_safe_stops - 1.6).abs() < 1e-9);
        // Pinned apart, it is the unpinned estimate.
        req.processes[1].cpu = Some(1);
        assert!(!req.controller_shares_clock_cpu());
    }

    #[test]
    fn a_run_at_the_end_is_counted() {
        let mut lat = vec![20 * US; 100];
        lat[97..].copy_from_slice(&[3000 * US, 2000 * US, 1000 * US]);
        let m = analyse(&paper_like(), &lat, 0.1, String::new(), true);
        assert_eq!((m.stalls, m.stalls_at_limit), (1, 1));
    }

    #[test]
    fn without_a_duration_the_risk_is_per_hour() {
        let mut req = paper_like();
        req.duration_s = None;
        let mut lat = vec![20 * US; 1000];
        lat[10..13].copy_from_slice(&[3000 * US, 2000 * US, 1000 * US]);
        let m = analyse(&req, &lat, 1.0, String::new(), true);
        assert_eq!(m.horizon_s, 3600.0);
        assert!((m.expected_safe_stops - 3600.0).abs() < 1e-9);
    }

    #[test]
    fn percentiles_take_the_upper_rank() {
        let lat: Vec<u64> = (1..=1000).collect();
        let m = analyse(&paper_like(), &lat, 1.0, String::new(), true);
        assert_eq!(
            (m.p50_ns, m.p99_ns, m.p999_ns, m.max_ns),
            (500, 990, 999, 1000)
        );
    }
}
