//! The supervisor's state machine driven with scripted samples: verdicts, the metrics'
//! pairing of a tick with the torque that acted over it, stream counters, the stop it saw.

use nerve_alloc_count::allocations_in;
use nerve_config::CellConfig;
use nerve_ipc::{StateSample, TelemetrySample, TorqueSample, flags};
use nerve_plant::StopReason;
use nerve_supervisor::supervision::{StateOutcome, Supervision};

#[global_allocator]
static ALLOCATOR: nerve_alloc_count::CountingAllocator = nerve_alloc_count::CountingAllocator;

const PAPER: &str = include_str!("../../../configs/paper-two-link.toml");

/// The paper cell with `keys` added to its own `[supervisor]` table.
fn supervision(keys: &str) -> Supervision {
    assert!(
        PAPER.contains("\n[supervisor]\n"),
        "the paper cell has a [supervisor] table"
    );
    // Without the cell's own bounds: each test states those it needs.
    let paper: String = PAPER
        .lines()
        .filter(|l| {
            ![
                "max_tracking_error",
                "max_joint_position",
                "max_joint_velocity",
            ]
            .iter()
            .any(|k| l.starts_with(k))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let text = paper.replacen("\n[supervisor]\n", &format!("\n[supervisor]\n{keys}"), 1);
    Supervision::new(&CellConfig::parse(&text, "test").unwrap())
}

/// State k of an arm resting at the initial pose, `tau` applied over the tick before.
fn state(seq: u64, index: u64, tau: f64) -> StateSample {
    let mut s = StateSample {
        seq,
        index,
        joints: 2,
        ..Default::default()
    };
    s.q[..2].copy_from_slice(&[0.0, std::f64::consts::FRAC_PI_2]);
    s.tau_applied[..2].copy_from_slice(&[tau, -tau]);
    s
}

fn verdict(outcome: StateOutcome) -> nerve_ipc::VerdictSample {
    match outcome {
        StateOutcome::Verdict(v) => v,
        other => panic!("expected a verdict, got {other:?}"),
    }
}

#[test]
fn every_state_gets_a_verdict_for_its_seq_and_a_bound_stop_rides_on_it() {
    let mut sup = supervision("max_tracking_error = 0.05\ngrace_s = 0.0\ndebounce_cycles = 2\n");
    // The arm rests 0.1 m off the circle's start: over the bound from the first tick.
    let v0 = verdict(sup.on_state(&state(0, 0, 0.0)));
    assert_eq!((v0.seq, v0.stop_reason), (0, 0));
    let v1 = verdict(sup.on_state(&state(1, 1, 0.0)));
    assert_eq!(v1.seq, 1);
    assert_eq!(v1.stop_reason, StopReason::TrackingError.code());
    assert_eq!((v1.stop_seq, v1.bound), (1, 0.05));
    // Latched: later verdicts carry the same stop.
    let v2 = verdict(sup.on_state(&state(2, 2, 0.0)));
    assert_eq!((v2.stop_reason, v2.stop_seq), (v1.stop_reason, 1));
}

#[test]
fn a_tick_enters_the_metrics_with_the_torque_that_acted_over_it() {
    let mut sup = supervision("");
    for k in 0..5 {
        // State k carries the torque applied over tick k - 1: 10 (k - 1) N m.
        sup.on_state(&state(k, k, 10.0 * k.saturating_sub(1) as f64));
    }
    let mut end = state(5, 5, 40.0);
    end.flags = flags::END;
    assert_eq!(sup.on_state(&end), StateOutcome::Ended);
    sup.finish();
    let torque = sup.snapshot().metrics().torque();
    assert_eq!(sup.snapshot().metrics().ticks(), 5);
    assert_eq!(
        torque.max_nm[0], 40.0,
        "tick 4's torque came with the END sample"
    );
    assert_eq!(torque.min_nm[1], -40.0);
}

#[test]
fn losses_are_counted_from_the_publishers_own_numbers() {
    let mut sup = supervision("");
    // States 0..10 published, 3 and 4 never arrive; the last arrives with index 9.
    for k in (0..10).filter(|k| *k != 3 && *k != 4) {
        sup.on_state(&state(k, k, 0.0));
    }
    // Torques: index counts what the controller sent, whatever seq they answer.
    for (seq, index) in [(0, 0), (2, 1), (5, 4)] {
        let t = TorqueSample {
            seq,
            index,
            joints: 2,
            ..Default::default()
        };
        assert!(sup.on_torque(&t));
    }
    let samples = sup.snapshot().samples();
    assert_eq!(
        (
            samples.state.published,
            samples.state.received,
            samples.state.lost
        ),
        (10, 8, 2)
    );
    assert_eq!(
        (
            samples.torque.published,
            samples.torque.received,
            samples.torque.lost
        ),
        (5, 3, 2)
    );
}

#[test]
fn samples_of_another_joint_count_are_rejected_and_counted() {
    let mut sup = supervision("");
    let mut three = state(0, 0, 0.0);
    three.joints = 3;
    assert_eq!(sup.on_state(&three), StateOutcome::Rejected);
    assert!(!sup.on_torque(&TorqueSample {
        joints: 6,
        ..Default::default()
    }));
    assert!(!sup.on_telemetry(&TelemetrySample {
        dim: 6,
        ..Default::default()
    }));
    let s = sup.snapshot().samples();
    assert_eq!((s.state.rejected, s.state.received), (1, 0));
    assert_eq!((s.torque.rejected, s.telemetry.rejected), (1, 1));
}

#[test]
fn the_plants_stop_is_recorded_with_its_reason_and_the_supervisors_own_detail() {
    let mut sup = supervision("");
    sup.on_state(&state(0, 0, 0.0));
    let mut stopped = state(1, 1, 0.0);
    stopped.flags = flags::SAFE_STOP;
    stopped.stop_reason = StopReason::DeadlineMiss.code();
    stopped.stop_seq = 1;
    sup.on_state(&stopped);
    assert!(sup.stopped());
    let stop = sup.snapshot().safe_stop().unwrap();
    assert_eq!((stop.reason.as_str(), stop.seq), ("deadline_miss", 1));
    assert!(stop.detail.contains("latched by the plant"), "{stop:?}");

    // An unknown code stays visible.
    let mut sup = supervision("");
    let mut odd = state(0, 0, 0.0);
    odd.flags = flags::SAFE_STOP;
    odd.stop_reason = 4242;
    sup.on_state(&odd);
    assert_eq!(
        sup.snapshot().safe_stop().unwrap().reason,
        "unknown stop code 4242"
    );
}

#[test]
fn a_silent_plant_is_recorded_with_the_last_seq_it_sent() {
    let mut sup = supervision("");
    for k in 0..7 {
        sup.on_state(&state(k, k, 0.0));
    }
    sup.plant_silent(250.0);
    let stop = sup.snapshot().safe_stop().unwrap();
    assert_eq!((stop.reason.as_str(), stop.seq), ("plant_silent", 6));
    assert!(stop.detail.contains("250 ms after seq 6"), "{stop:?}");
    assert!(sup.plant_is_silent());
}

#[test]
fn the_per_sample_work_is_allocation_free_a_stop_included() {
    let mut sup = supervision("max_tracking_error = 0.05\ngrace_s = 0.5\n");
    let mut spare = sup.histograms().spare_intervals();
    let ((), allocations) = allocations_in(|| {
        for k in 0..2000u64 {
            let mut s = state(k, k, 1.0);
            s.wake_ns = 1_000 + k * 1_000_000;
            s.scheduled_ns = k * 1_000_000;
            s.roundtrip_ns = 40_000;
            if k >= 1500 {
                s.flags = flags::SAFE_STOP;
                s.stop_reason = StopReason::TrackingError.code();
                s.stop_seq = 1500;
            }
            let _ = sup.on_state(&s);
            let _ = sup.on_torque(&TorqueSample {
                seq: k,
                index: k,
                joints: 2,
                compute_ns: 2_000,
                ..Default::default()
            });
            let _ = sup.on_telemetry(&TelemetrySample {
                seq: k,
                index: k,
                dim: 2,
                ..Default::default()
            });
            if k % 1000 == 999 {
                sup.histograms().swap_intervals(&mut spare);
            }
            let _ = sup.progress();
        }
        sup.plant_silent(250.0);
    });
    assert!(sup.stopped());
    assert_eq!(allocations, 0);
}

#[test]
fn a_command_reported_after_later_states_is_recorded_as_the_controller_tracked_it() {
    use nerve_ipc::{MotionRecord, ReferenceSample, source};
    use nerve_motion::{Command, Motion, Scaling, SpaceMap};
    let cell = CellConfig::parse(PAPER, "test").unwrap();
    let mut sup = Supervision::new(&cell);
    // The controller's generator: the move started at tick 100, as its loop does (the
    // command first, then the reference of that tick).
    let (start, late) = (100u64, 3u64);
    let first = state(0, 0, 0.0);
    let (p, v) = SpaceMap::new(&cell).map(&first.q[..2], &first.dq[..2]);
    let mut target = [0.0; nerve_ipc::MAX_JOINTS];
    target[..2].copy_from_slice(&[p[0] - 0.05, p[1] + 0.02]);
    let command = Command::Move {
        target,
        scaling: Scaling {
            velocity: 1.0,
            acceleration: 1.0,
        },
    };
    let mut controller = Motion::new(&cell);
    controller.start(0, &p, &v);
    let mut tracked = Vec::new();
    for k in 0..300u64 {
        if k == start {
            controller.apply(k, 7, &command).unwrap();
        }
        let r = controller.reference(k);
        tracked.push((
            r.p.as_slice().to_vec(),
            r.v.as_slice().to_vec(),
            r.a.as_slice().to_vec(),
        ));
    }
    // The supervisor hears of the move only after states 101 to 103: the controller answered
    // tick 100 late (a deadline miss), its torques for 100 to 103 after the record.
    let torque = |k: u64| TorqueSample {
        seq: k,
        index: k,
        joints: 2,
        ..Default::default()
    };
    let mut recorded: Vec<ReferenceSample> = Vec::new();
    for k in 0..300u64 {
        let _ = sup.on_state(&state(k, k, 0.0));
        if k == start + late {
            sup.on_motion(&MotionRecord::of(start, 7, 1, source::CLIENT, 2, &command));
            for j in start..=k {
                sup.on_torque(&torque(j));
            }
        } else if !(start..start + late).contains(&k) {
            sup.on_torque(&torque(k));
        }
        recorded.extend(std::iter::from_fn(|| sup.take_reference()));
    }
    sup.record_remaining_references();
    recorded.extend(std::iter::from_fn(|| sup.take_reference()));
    assert_eq!(recorded.len(), 300);
    for (k, (r, (p, v, a))) in recorded.iter().zip(&tracked).enumerate() {
        assert_eq!(r.seq, k as u64);
        assert_eq!(
            (&r.p[..2], &r.v[..2], &r.a[..2]),
            (&p[..], &v[..], &a[..]),
            "tick {k}"
        );
    }
    // The move is in the recording from its tick: the reference left the trajectory there.
    assert_ne!(recorded[start as usize + 1].phase, recorded[0].phase);
}
