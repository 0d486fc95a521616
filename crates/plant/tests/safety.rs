//! The plant's safety policy driven with scripted inputs: no processes, no clocks.

use nerve_alloc_count::allocations_in;
use nerve_config::CellConfig;
use nerve_plant::{
    Awaited, FaultKind, Measurement, PlantFault, SafetyParams, SafetyPolicy, StopCause, StopReason,
    SupervisorStop, TorqueLimit, TorqueOffer, Verdict,
};

#[global_allocator]
static ALLOCATOR: nerve_alloc_count::CountingAllocator = nerve_alloc_count::CountingAllocator;

const PERIOD: u64 = 1_000_000;

/// No hold law known (a measurement that is not finite): a miss keeps the last torque.
const UNKNOWN: [f64; 2] = [f64::NAN; 2];

/// The paper cell with a 60 / 20 N m limit, 3 missed cycles, 100 ms heartbeat, 1 s hold.
fn cell(extra: &str) -> CellConfig {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/paper-two-link.toml"
    ))
    .unwrap()
    .replace(
        "torque_limit = [300.0, 200.0]",
        "torque_limit = [60.0, 20.0]",
    )
    .replace("max_missed_cycles = 10", "max_missed_cycles = 3")
    // The slew has its own test; the others see the clamp alone.
    .replace("torque_rate_limit = 60.0", "torque_rate_limit = 1000.0")
    // The paper cell allows this VM's stalls 250 ms; these tests state the default's 100.
    .replace(
        "heartbeat_timeout_ms = 250.0",
        "heartbeat_timeout_ms = 100.0",
    );
    CellConfig::parse(&format!("{text}\n{extra}"), "test").unwrap()
}

fn policy() -> SafetyPolicy {
    SafetyPolicy::new(SafetyParams::from_cell(&cell("")))
}

fn lockstep_policy() -> SafetyPolicy {
    let mut c = cell("");
    c.timing.mode = nerve_config::LoopMode::Lockstep;
    SafetyPolicy::new(SafetyParams::from_cell(&c))
}

fn ok(seq: u64) -> Verdict {
    Verdict { seq, stop: None }
}

/// A handshake that went well: tick 0 answered and verdicted.
fn started() -> SafetyPolicy {
    let mut p = policy();
    assert_eq!(p.offer_torque(0, 0, 2, &[1.0, 2.0]), TorqueOffer::Taken);
    p.offer_verdict(0, ok(0));
    assert!(p.has_verdict_for(0));
    p
}

fn cause(p: &SafetyPolicy) -> StopCause {
    p.latched().expect("a stop is latched").cause
}

#[test]
fn the_cells_numbers_become_ticks_and_nanoseconds() {
    let p = SafetyParams::from_cell(&cell(""));
    assert_eq!(p.period_ns, PERIOD);
    assert_eq!(p.deadline_ns, 800_000);
    assert_eq!(p.heartbeat_cycles, 100);
    assert_eq!(p.hold_cycles, 1000);
    assert_eq!(p.start_timeout_ns, 30_000_000_000);
    assert_eq!(p.torque_limit.per_joint(), &[60.0, 20.0]);
    assert!(!p.lockstep);
}

#[test]
fn intermittent_misses_reset_the_consecutive_count() {
    let mut p = started();
    // miss, miss, answer, miss, miss: never three in a row.
    p.torque_missing(1, &UNKNOWN);
    p.torque_missing(2, &UNKNOWN);
    assert_eq!(p.offer_torque(3, 3, 2, &[0.5, 0.5]), TorqueOffer::Taken);
    p.torque_missing(4, &UNKNOWN);
    p.torque_missing(5, &UNKNOWN);
    assert!(!p.stopped(), "{:?}", p.latched());
    assert_eq!(p.misses(), 4);
    // The third in a row stops, at that tick.
    p.torque_missing(6, &UNKNOWN);
    let l = p.latched().unwrap();
    assert_eq!(l.cause, StopCause::DeadlineMiss { consecutive: 3 });
    assert_eq!((l.seq, l.cycle), (6, 6));
    assert_eq!(l.cause.reason(), StopReason::DeadlineMiss);
}

#[test]
fn a_run_of_misses_fades_from_the_last_torque_to_the_hold_law() {
    let mut c = cell("");
    c.plant.max_missed_cycles = 100;
    let mut p = SafetyPolicy::new(SafetyParams::from_cell(&c));
    // 1 ms ticks, plant.miss_fade_s 5 ms by default: each miss keeps exp(-0.2) more of it.
    let w = (-0.2f64).exp();
    assert!((p.params().miss_fade - w).abs() < 1e-15);
    p.offer_torque(0, 0, 2, &[5.0, -3.0]);
    let hold = [1.0, 2.0];
    let mut expected = [0.0; 2];
    for m in 1..=40 {
        p.torque_missing(m, &hold);
        let kept = w.powi(m as i32);
        for j in 0..2 {
            expected[j] = [5.0, -3.0][j] * kept + hold[j] * (1.0 - kept);
            assert!(
                (p.command()[j] - expected[j]).abs() < 1e-12,
                "miss {m}: {:?}",
                p.command()
            );
        }
    }
    // 40 ms of misses: the last torque is gone, 3e-4 of it left.
    assert!((p.command()[0] - 1.0).abs() < 2e-3 && (p.command()[1] - 2.0).abs() < 2e-3);
    // A joint the hold law knows nothing about keeps its command as it is: a fade under way
    // is not undone (nor pushed on).
    p.offer_torque(41, 41, 2, &[5.0, -3.0]);
    p.torque_missing(42, &[1.0, 2.0]);
    let faded = p.command()[0];
    assert!((faded - (5.0 * w + 1.0 - w)).abs() < 1e-12);
    p.torque_missing(43, &[f64::NAN, 2.0]);
    assert_eq!(p.command()[0], faded);
    assert!((p.command()[1] - (-3.0 * w * w + 2.0 * (1.0 - w * w))).abs() < 1e-12);
    // An answer ends the run of misses: the next miss fades from that answer, once more by w.
    p.offer_torque(44, 44, 2, &[-4.0, 4.0]);
    p.torque_missing(45, &[0.0, 0.0]);
    assert!((p.command()[0] + 4.0 * w).abs() < 1e-12);
    assert!(!p.stopped());
}

#[test]
fn the_fade_is_clamped_and_slewed_like_a_taken_torque() {
    let mut c = cell("");
    c.plant.max_missed_cycles = 100;
    c.robot.torque_rate_limit = Some(nerve_config::PerAxis::Each(vec![1.0, 1.0]));
    let mut p = SafetyPolicy::new(SafetyParams::from_cell(&c));
    p.offer_torque(0, 0, 2, &[1.0, -1.0]);
    // A hold law beyond the 60 / 20 N m limit, and far from the last torque.
    p.torque_missing(1, &[500.0, -500.0]);
    assert_eq!(p.command(), &[2.0, -2.0]);
    for k in 2..200 {
        p.torque_missing(k, &[500.0, -500.0]);
    }
    assert_eq!(p.command(), &[60.0, -20.0]);
}

#[test]
fn a_late_torque_is_dropped_and_never_applied() {
    let mut p = started();
    assert_eq!(p.offer_torque(1, 1, 2, &[1.0, 1.0]), TorqueOffer::Taken);
    // Tick 2's answer does not come in time...
    p.torque_missing(2, &UNKNOWN);
    // ... and arrives during tick 3: too late.
    assert_eq!(p.offer_torque(3, 2, 2, &[9.0, 9.0]), TorqueOffer::Late);
    assert_eq!(
        p.command(),
        &[1.0, 1.0],
        "the late torque must not be applied"
    );
    assert_eq!(p.late_torques(), 1);
    // Tick 3's own answer is.
    assert_eq!(p.offer_torque(3, 3, 2, &[2.0, 2.0]), TorqueOffer::Taken);
    assert_eq!(p.command(), &[2.0, 2.0]);
}

#[test]
fn torques_of_another_cell_or_from_the_future_are_rejected() {
    let mut p = started();
    assert_eq!(
        p.offer_torque(1, 1, 3, &[1.0, 1.0, 1.0]),
        TorqueOffer::Rejected
    );
    assert_eq!(p.offer_torque(1, 2, 2, &[1.0, 1.0]), TorqueOffer::Rejected);
    assert_eq!(p.rejected_torques(), 2);
    assert_eq!(p.command(), &[1.0, 2.0]);
}

#[test]
fn the_clamp_acts_per_joint() {
    let mut p = started();
    p.offer_torque(1, 1, 2, &[100.0, -50.0]);
    assert_eq!(p.command(), &[60.0, -20.0]);
    p.offer_torque(2, 2, 2, &[-61.0, 19.5]);
    assert_eq!(p.command(), &[-60.0, 19.5]);
}

#[test]
fn the_rate_limit_slews_each_joint_after_the_clamp_and_counts_when_it_acts() {
    let mut c = cell("");
    c.robot.torque_rate_limit = Some(nerve_config::PerAxis::Each(vec![10.0, 5.0]));
    let mut p = SafetyPolicy::new(SafetyParams::from_cell(&c));
    // From rest: clamped to [60, -20] first, then 10 and 5 N m away from zero at most.
    assert_eq!(p.offer_torque(0, 0, 2, &[100.0, -50.0]), TorqueOffer::Taken);
    assert_eq!(p.command(), &[10.0, -5.0]);
    assert_eq!(p.slewed_torques(), 1);
    // Within reach of the last command: taken as it is.
    p.offer_torque(1, 1, 2, &[12.0, -7.0]);
    assert_eq!(p.command(), &[12.0, -7.0]);
    assert_eq!(p.slewed_torques(), 1);
    // A miss holds the command; the next answer slews from what was held.
    p.torque_missing(2, &UNKNOWN);
    assert_eq!(p.command(), &[12.0, -7.0]);
    p.offer_torque(3, 3, 2, &[-60.0, 20.0]);
    assert_eq!(p.command(), &[2.0, -2.0]);
    assert_eq!(p.slewed_torques(), 2);
}

#[test]
fn a_non_finite_torque_on_one_joint_stops_and_zeroes_the_command() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut p = started();
        assert_eq!(p.offer_torque(7, 7, 2, &[1.0, bad]), TorqueOffer::Taken);
        match cause(&p) {
            StopCause::NonFiniteTorque { joint, value } => {
                assert_eq!(joint, 1);
                assert!(value.is_nan() == bad.is_nan() && (bad.is_nan() || value == bad));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(p.command(), &[0.0, 0.0]);
        assert_eq!(p.latched().unwrap().seq, 7);
    }
}

#[test]
fn the_first_stop_reason_wins() {
    let mut p = started();
    p.offer_torque(5, 5, 2, &[f64::NAN, 0.0]);
    p.offer_verdict(
        6,
        Verdict {
            seq: 5,
            stop: Some(SupervisorStop {
                code: StopReason::TrackingError.code(),
                index: 0,
                seq: 5,
                value: 1.0,
                bound: 0.1,
            }),
        },
    );
    for k in 6..10 {
        p.torque_missing(k, &UNKNOWN);
    }
    p.check_heartbeat(10_000);
    let l = p.latched().unwrap();
    assert_eq!(l.cause.reason(), StopReason::NonFiniteTorque);
    assert_eq!(l.cycle, 5);
}

#[test]
fn a_verdict_stream_hundreds_of_ticks_behind_is_silent() {
    let mut p = started();
    for k in 1..=400u64 {
        // Verdicts keep coming, but for ticks ever further back (a supervisor that cannot
        // keep up): the heartbeat counts their seq, not their arrival.
        p.offer_verdict(k, ok(k.saturating_sub(k * 3 / 4)));
        p.check_heartbeat(k);
        if p.stopped() {
            break;
        }
    }
    match cause(&p) {
        StopCause::SupervisorSilent {
            last_verdict_seq,
            behind,
        } => {
            assert_eq!(behind, 101);
            assert!(last_verdict_seq.is_some());
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_verdict_stream_that_keeps_up_is_never_silent() {
    let mut p = started();
    for k in 1..10_000u64 {
        // The verdict for the tick before arrives during this one, as in a real run.
        p.offer_verdict(k, ok(k - 1));
        p.check_heartbeat(k);
    }
    assert!(!p.stopped(), "{:?}", p.latched());
}

#[test]
fn a_supervisor_that_dies_is_silent_after_the_heartbeat_time() {
    let mut p = started();
    for k in 1..=50 {
        p.offer_verdict(k, ok(k - 1));
        p.check_heartbeat(k);
    }
    let mut k = 51;
    while !p.stopped() {
        p.check_heartbeat(k);
        k += 1;
    }
    assert_eq!(p.latched().unwrap().cycle, 49 + 101);
}

#[test]
fn the_supervisors_stop_is_relayed_with_its_seq_and_an_unknown_code_still_stops() {
    let stop = |code| SupervisorStop {
        code,
        index: 1,
        seq: 1234,
        value: 0.5,
        bound: 0.1,
    };
    let mut p = started();
    p.offer_verdict(
        1240,
        Verdict {
            seq: 1239,
            stop: Some(stop(StopReason::JointVelocity.code())),
        },
    );
    let l = p.latched().unwrap();
    assert_eq!(l.cause.reason(), StopReason::JointVelocity);
    assert_eq!((l.seq, l.cycle), (1234, 1240));

    let mut p = started();
    p.offer_verdict(
        3,
        Verdict {
            seq: 2,
            stop: Some(stop(4242)),
        },
    );
    assert_eq!(cause(&p).reason(), StopReason::UnknownStopCode);
    assert!(cause(&p).describe().contains("4242"));
}

#[test]
fn the_handshake_times_out_by_name() {
    let mut p = policy();
    p.torque_missing(0, &UNKNOWN);
    assert_eq!(
        cause(&p),
        StopCause::HandshakeTimeout {
            awaited: Awaited::Torque,
            timeout_ns: 30_000_000_000
        }
    );
    assert_eq!(cause(&p).reason(), StopReason::HandshakeTimeout);

    let mut p = policy();
    p.offer_torque(0, 0, 2, &[0.0, 0.0]);
    assert!(p.waits_for_verdict(0));
    p.verdict_missing(0);
    assert_eq!(cause(&p).reason(), StopReason::HandshakeTimeout);
    assert!(cause(&p).describe().contains("verdict"));
}

#[test]
fn lockstep_waits_for_every_torque_and_verdict_and_times_out_at_once() {
    let mut p = lockstep_policy();
    p.offer_torque(0, 0, 2, &[0.0, 0.0]);
    p.offer_verdict(0, ok(0));
    assert!(p.waits_for_verdict(1));
    p.torque_missing(1, &UNKNOWN);
    assert_eq!(cause(&p).reason(), StopReason::LockstepTimeout);

    let mut p = lockstep_policy();
    p.offer_torque(0, 0, 2, &[0.0, 0.0]);
    p.offer_verdict(0, ok(0));
    p.offer_torque(1, 1, 2, &[0.0, 0.0]);
    p.verdict_missing(1);
    assert_eq!(
        cause(&p),
        StopCause::LockstepTimeout {
            awaited: Awaited::Verdict,
            timeout_ns: 2_000_000_000
        }
    );
}

#[test]
fn the_deadline_arithmetic() {
    let p = started();
    // On time: t_k + 0.8 T.
    assert_eq!(p.torque_deadline(5, 10_000_000, 10_020_000), 10_800_000);
    // Woken 0.7 T late: the controller still gets half a window after the state went out.
    assert_eq!(p.torque_deadline(5, 10_000_000, 10_700_000), 11_100_000);
    // The first exchange waits as long as a start may take.
    assert_eq!(p.torque_deadline(0, 0, 1_000), 30_000_001_000);
    // Never wraps.
    assert_eq!(p.torque_deadline(5, u64::MAX - 10, u64::MAX - 5), u64::MAX);
    assert_eq!(p.verdict_deadline(0, u64::MAX - 1), u64::MAX);
    assert!(
        !p.waits_for_verdict(1),
        "realtime ticks after the first do not wait"
    );

    let l = lockstep_policy();
    assert_eq!(l.torque_deadline(3, 0, 1_000), 2_000_001_000);
}

#[test]
fn the_run_is_over_after_the_hold_time_and_at_once_after_a_plant_fault() {
    let mut p = started();
    p.torque_missing(1, &UNKNOWN);
    p.torque_missing(2, &UNKNOWN);
    p.torque_missing(3, &UNKNOWN);
    assert!(p.stopped());
    assert!(!p.run_over(3) && !p.run_over(1002));
    assert!(p.run_over(1003));

    let mut p = started();
    assert!(!p.run_over(10));
    let fault = PlantFault {
        kind: FaultKind::NonFiniteState,
        joint: None,
        code: None,
        t_s: 0.01,
    };
    p.plant_fault(10, fault);
    assert!(!p.run_over(10));
    assert!(
        p.run_over(11),
        "a failed plant cannot brake: end with the next tick"
    );
    assert_eq!(cause(&p), StopCause::PlantFault(fault));
    assert!(cause(&p).describe().contains("non-finite"));

    // A drive's own fault leaves the others to quick-stop: the stop runs its hold time.
    let mut p = started();
    let emcy = PlantFault {
        kind: FaultKind::Emergency,
        joint: Some(1),
        code: Some(0x2310),
        t_s: 0.01,
    };
    p.plant_fault(10, emcy);
    assert!(!p.adapter_failed());
    assert!(!p.run_over(11) && p.run_over(1010));
    assert!(
        cause(&p).describe().contains("(joint 2), code 0x2310"),
        "{}",
        cause(&p).describe()
    );
}

#[test]
fn the_plants_own_overruns_are_counted() {
    let mut p = started();
    p.overrun(3);
    p.overrun(12);
    assert_eq!((p.overruns(), p.skipped_ticks()), (2, 15));
    assert!(!p.stopped(), "an overrun is reported, not a stop by itself");
}

#[test]
fn incomplete_measurements_stop_after_the_missed_cycle_budget() {
    let mut p = started();
    let joint_2 = Measurement::Missing { joints: 0b10 };
    p.measured(1, joint_2);
    p.measured(2, joint_2);
    p.measured(3, Measurement::Complete);
    p.measured(4, joint_2);
    p.measured(5, joint_2);
    assert!(!p.stopped());
    // Joint 1 late too in the last tick: the stop still names joint 2, silent throughout.
    p.measured(6, Measurement::Missing { joints: 0b11 });
    assert_eq!(
        cause(&p),
        StopCause::MeasurementMissing {
            joints: 0b10,
            consecutive: 3
        }
    );
    assert_eq!(
        cause(&p).describe(),
        "joint 2 measured nothing for 3 consecutive ticks"
    );
    assert_eq!(p.incomplete_measurements(), 5);
}

#[test]
fn joints_that_miss_in_turn_are_named_as_such() {
    let mut p = started();
    p.measured(1, Measurement::Missing { joints: 0b01 });
    p.measured(2, Measurement::Missing { joints: 0b10 });
    p.measured(3, Measurement::Missing { joints: 0b01 });
    assert_eq!(
        cause(&p),
        StopCause::MeasurementMissing {
            joints: 0,
            consecutive: 3
        }
    );
    assert_eq!(
        cause(&p).describe(),
        "a joint measured nothing in each of 3 consecutive ticks, none in all of them"
    );
}

#[test]
fn every_decision_is_allocation_free_a_safe_stop_included() {
    let mut p = started();
    let ((), allocations) = allocations_in(|| {
        for k in 1..2_000u64 {
            let _ = p.torque_deadline(k, k * PERIOD, k * PERIOD + 10);
            match k % 7 {
                0 => p.torque_missing(k, &[3.0, -1.0]),
                1 => {
                    p.offer_torque(k, k - 1, 2, &[1.0, 1.0]);
                    p.torque_missing(k, &UNKNOWN);
                }
                _ => {
                    p.offer_torque(k, k, 2, &[100.0, -100.0]);
                }
            }
            p.offer_verdict(k, ok(k - 1));
            p.measured(k, Measurement::Complete);
            p.check_heartbeat(k);
            if k == 1500 {
                p.offer_torque(k, k, 2, &[f64::NAN, 0.0]);
                p.overrun(2);
            }
            let _ = p.command();
            let _ = p.run_over(k);
        }
    });
    assert!(p.stopped());
    assert_eq!(allocations, 0);
}

#[test]
fn torque_limit_of_a_cell_without_one_is_infinite() {
    let mut c = cell("");
    c.robot.torque_limit = None;
    let limit = TorqueLimit::from_cell(&c);
    let mut tau = [1e9, -1e9];
    limit.clamp(&mut tau);
    assert_eq!(tau, [1e9, -1e9]);
}
