//! The probe on this machine: every check answers, the measurement counts every tick.
//! Verdicts depend on the machine, so only their shape is checked here (the judgement
//! itself is unit-tested on made-up machines).

use nerve_rt::probe::{self, Process, Request, Verdict, measure};

fn request(max_missed_cycles: u32) -> Request {
    Request {
        cell: "probe-test".into(),
        rate_hz: 1000.0,
        deadline_fraction: 0.8,
        max_missed_cycles,
        duration_s: Some(10.0),
        processes: vec![Process {
            name: "plant".into(),
            priority: Some(80),
            cpu: None,
            spins: false,
        }],
        lock_memory: false,
        dma_latency: false,
        require_rt: false,
    }
}

#[test]
fn a_quick_assessment_answers_every_check_without_measuring() {
    let a = probe::assess(&request(10), None);
    assert_eq!(a.checks.len(), 15, "{a}");
    for check in &a.checks {
        assert!(!check.found.is_empty(), "{check}");
        if check.verdict != Verdict::Ok {
            assert!(
                !check.advice.is_empty(),
                "a warning says what to do: {check}"
            );
        }
    }
    assert!(a.measurement.is_none());
    assert!(a.one_line().ends_with("(not measured)"), "{}", a.one_line());
    assert_eq!(a.can_run(), a.verdict() != Verdict::Fail);
}

#[test]
fn the_measurement_counts_every_tick_in_order() {
    let m = measure::measure(&request(3), 0.3).unwrap();
    assert_eq!(m.cycles, 300);
    assert!(m.late_wakeups <= m.wakeups && m.wakeups <= m.cycles);
    assert!(m.p50_ns <= m.p99_ns && m.p99_ns <= m.p999_ns && m.p999_ns <= m.max_ns);
    assert!(
        m.late_ticks <= m.cycles
            && m.stalls <= m.late_ticks
            && m.longest_stall_ticks <= m.late_ticks
    );
    assert_eq!((m.budget_ns, m.stall_limit_ns), (800_000, 2_800_000));
    assert!((0.0..=1.0).contains(&m.safe_stop_probability));
    assert!(
        m.scheduling.starts_with("SCHED_FIFO priority 80") || !m.as_configured,
        "{}",
        m.scheduling
    );
}

#[test]
fn a_measured_assessment_adds_its_checks() {
    let a = probe::assess(&request(10), Some(0.1));
    let ids: Vec<&str> = a.checks.iter().map(|c| c.id).collect();
    for id in ["wake_latency", "deadline_misses", "safe_stop"] {
        assert!(ids.contains(&id), "{ids:?}");
    }
    assert!(
        a.one_line().contains("; measured 0.1 s: longest stall"),
        "{}",
        a.one_line()
    );
}

#[test]
fn a_measurement_needs_a_positive_length() {
    let err = measure::measure(&request(3), 0.0).unwrap_err();
    assert!(err.contains("positive"), "{err}");
}
