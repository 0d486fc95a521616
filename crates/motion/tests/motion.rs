//! The generator as the controller, the supervisor and the offline runner use it: the safe
//! start, every command, the limits on every reference, determinism, and no allocation.

use std::path::PathBuf;

use nerve_alloc_count::{CountingAllocator, allocations};
use nerve_config::CellConfig;
use nerve_control::{Reference, Trajectory};
use nerve_model::MAX_JOINTS;
use nerve_motion::{
    Command, CommandKind, Limits, Motion, Phase, Planner, Reason, Request, RequestSpace, Scaling,
    State, Validator,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn point(values: &[f64]) -> [f64; MAX_JOINTS] {
    let mut p = [0.0; MAX_JOINTS];
    p[..values.len()].copy_from_slice(values);
    p
}

/// The references of ticks `from..to`, as (p, v, a) per axis.
fn sampled(m: &mut Motion, from: u64, to: u64) -> Vec<Reference> {
    (from..to).map(|k| m.reference(k).clone()).collect()
}

/// Every reference within the limits: velocity, acceleration, and the jerk between ticks
/// (the mean jerk over a tick is at most the largest).
fn assert_within(refs: &[Reference], limits: &Limits, dt: f64, what: &str) {
    for (k, r) in refs.iter().enumerate() {
        for i in 0..limits.dim {
            assert!(
                r.v[i].abs() <= limits.velocity[i] * (1.0 + 1e-9),
                "{what}: tick {k} axis {i} velocity {}",
                r.v[i]
            );
            assert!(
                r.a[i].abs() <= limits.acceleration[i] * (1.0 + 1e-9),
                "{what}: tick {k} axis {i} acceleration {}",
                r.a[i]
            );
            if k > 0 {
                let jerk = (r.a[i] - refs[k - 1].a[i]) / dt;
                assert!(
                    jerk.abs() <= limits.jerk[i] * (1.0 + 1e-6),
                    "{what}: tick {k} axis {i} jerk {jerk}"
                );
            }
        }
    }
}

#[test]
fn the_approach_starts_at_the_measured_state_and_arrives_on_the_trajectory() {
    let cell = config("paper-two-link-approach.toml");
    let mut m = Motion::new(&cell);
    // The paper arm at q0 = (0, pi/2): the tip at (1, 1) at rest, 0.1 m from the circle.
    m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    let r0 = m.reference(0).clone();
    assert_eq!(
        (r0.p[0], r0.p[1]),
        (1.0, 1.0),
        "the first reference is the measured pose"
    );
    assert_eq!((r0.v[0], r0.v[1], r0.a[0], r0.a[1]), (0.0, 0.0, 0.0, 0.0));
    assert_eq!(m.phase(), Phase::Approach);
    let refs = sampled(&mut m, 0, 3000);
    assert_within(&refs, m.limits(), 1e-3, "approach");
    assert_eq!(m.phase(), Phase::Trajectory);
    // On the circle from the approach's end on (radius 0.1 about (1, 1), speed 0.2 pi,
    // centripetal acceleration): the circle at its own clock, handed over without a jump
    // (the limits held across the handover above).
    let first = (0..3000)
        .find(|&k| {
            let r = &refs[k];
            ((r.p[0] - 1.0).hypot(r.p[1] - 1.0) - 0.1).abs() < 1e-9
                && (r.v[0].hypot(r.v[1]) - 0.2 * std::f64::consts::PI).abs() < 1e-9
        })
        .expect("the reference reaches the circle");
    assert!(
        first > 100 && first < 1000,
        "the approach took {first} ticks"
    );
    let w2 = (2.0 * std::f64::consts::PI).powi(2);
    for r in &refs[first..] {
        let radius = (r.p[0] - 1.0).hypot(r.p[1] - 1.0);
        assert!((radius - 0.1).abs() < 1e-9, "off the circle: {radius}");
        assert!((r.a[0] + w2 * (r.p[0] - 1.0)).abs() < 1e-9);
        assert!((r.a[1] + w2 * (r.p[1] - 1.0)).abs() < 1e-9);
    }
}

#[test]
fn a_step_start_is_the_trajectory_from_t_zero_bit_for_bit() {
    let cell = config("paper-two-link.toml");
    let mut m = Motion::new(&cell);
    m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    let circle = Trajectory::from_config(&cell).unwrap();
    let mut c = Reference::new(2);
    for k in [0u64, 1, 37, 999, 5000, 9999] {
        c.sample(&circle, k as f64 / 1000.0);
        assert_eq!(m.reference(k), &c, "tick {k}");
    }
}

#[test]
fn a_cell_without_a_trajectory_comes_to_rest_where_it_stands() {
    let mut cell = config("paper-two-link-approach.toml");
    cell.trajectory = nerve_config::TrajectoryConfig::default();
    let mut m = Motion::new(&cell);
    // Moving when the cell starts: it decelerates within the limits and holds.
    m.start(0, &[1.0, 1.0], &[0.8, -0.5]);
    assert_eq!(m.phase(), Phase::Stopping);
    let refs = sampled(&mut m, 0, 2000);
    assert_within(&refs, m.limits(), 1e-3, "stop");
    assert_eq!(m.phase(), Phase::Held);
    let last = refs.last().unwrap();
    assert_eq!(
        (last.v[0], last.v[1], last.a[0], last.a[1]),
        (0.0, 0.0, 0.0, 0.0)
    );
    assert!(
        last.p[0] > 1.0 && last.p[1] < 1.0,
        "it stopped further on: {last:?}"
    );
    assert!(m.status().finished);
}

#[test]
fn a_command_starts_from_the_reference_where_it_is_and_ends_at_its_target() {
    let cell = config("paper-two-link-approach.toml");
    let mut m = Motion::new(&cell);
    m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    let before = sampled(&mut m, 0, 1501);
    let target = point(&[0.8, 1.2]);
    m.apply(
        1500,
        7,
        &Command::Move {
            target,
            scaling: Scaling::FULL,
        },
    )
    .unwrap();
    // The reference at the command's tick is unchanged: position, velocity, acceleration.
    assert_eq!(m.reference(1500), &before[1500]);
    let status = m.status();
    assert_eq!((status.phase, status.command), (Phase::Move, 7));
    assert_eq!(status.kind, Some(CommandKind::Move));
    let mut refs = vec![before[1499].clone()];
    refs.extend(sampled(&mut m, 1500, 5000));
    assert_within(&refs, m.limits(), 1e-3, "move");
    let last = refs.last().unwrap();
    assert!(
        (last.p[0] - 0.8).abs() < 1e-9 && (last.p[1] - 1.2).abs() < 1e-9,
        "{last:?}"
    );
    assert_eq!(m.phase(), Phase::Held);
    assert_eq!(m.status().progress, 1.0);
}

#[test]
fn waypoints_pass_each_point_at_rest_and_a_scaling_slows_the_motion() {
    let cell = config("paper-two-link-approach.toml");
    let moved = |scaling: Scaling| {
        let mut m = Motion::new(&cell);
        m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
        let mut points = [[0.0; MAX_JOINTS]; nerve_motion::MAX_WAYPOINTS];
        points[0] = point(&[1.0, 1.2]);
        points[1] = point(&[0.9, 1.1]);
        points[2] = point(&[1.0, 1.0]);
        m.apply(
            0,
            1,
            &Command::Waypoints {
                points,
                count: 3,
                scaling,
            },
        )
        .unwrap();
        let refs = sampled(&mut m, 0, 20_000);
        assert_within(&refs, &m.limits().scaled(scaling), 1e-3, "waypoints");
        (refs, m.phase())
    };
    let (full, phase) = moved(Scaling::FULL);
    assert_eq!(phase, Phase::Held);
    for p in [[1.0, 1.2], [0.9, 1.1], [1.0, 1.0]] {
        // At rest there between two ticks: within a tick of it, nearly still.
        let at_rest_there = full.iter().any(|r| {
            (r.p[0] - p[0]).abs() < 1e-6 && (r.p[1] - p[1]).abs() < 1e-6 && r.v[0].abs() < 1e-3
        });
        assert!(at_rest_there, "never at rest at {p:?}");
    }
    // Back at the start, (1, 1), held: the last waypoint reached.
    let arrived = |refs: &[Reference]| {
        refs.iter().skip(1).position(|r| {
            (r.p[0] - 1.0).abs() < 1e-9 && (r.p[1] - 1.0).abs() < 1e-9 && r.v[1] == 0.0
        })
    };
    assert!(arrived(&full).is_some());
    let slow = moved(Scaling {
        velocity: 0.5,
        acceleration: 0.25,
    })
    .0;
    assert!(
        arrived(&slow) > arrived(&full),
        "{:?} {:?}",
        arrived(&slow),
        arrived(&full)
    );
}

#[test]
fn a_servo_target_reached_moving_is_followed_by_a_stop() {
    let cell = config("paper-two-link-approach.toml");
    let mut m = Motion::new(&cell);
    m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    m.apply(
        10,
        3,
        &Command::Servo {
            target: point(&[1.05, 1.0]),
            velocity: point(&[0.3, 0.0]),
            acceleration: point(&[0.0, 0.0]),
        },
    )
    .unwrap();
    assert_eq!(m.phase(), Phase::Servo);
    let refs = sampled(&mut m, 10, 4000);
    assert_within(&refs, m.limits(), 1e-3, "servo");
    assert_eq!(m.phase(), Phase::Held);
    let last = refs.last().unwrap();
    assert!(
        last.p[0] > 1.05,
        "it stopped beyond the target: {}",
        last.p[0]
    );
    assert_eq!(last.v[0], 0.0);
}

/// A script of commands for `determinism` tests.
fn scripted(m: &mut Motion, k: u64) {
    let command = match k {
        700 => Some(Command::Move {
            target: point(&[0.9, 1.1]),
            scaling: Scaling::FULL,
        }),
        1300 => Some(Command::Servo {
            target: point(&[0.95, 1.05]),
            velocity: point(&[0.2, -0.1]),
            acceleration: point(&[0.0, 0.0]),
        }),
        1900 => Some(Command::Trajectory {
            scaling: Scaling::FULL,
        }),
        2600 => Some(Command::Hold),
        _ => None,
    };
    if let Some(c) = command {
        m.apply(k, k, &c).unwrap();
    }
}

#[test]
fn the_reference_depends_only_on_the_tick_and_the_commands() {
    let cell = config("paper-two-link-approach.toml");
    let (mut every, mut sparse) = (Motion::new(&cell), Motion::new(&cell));
    every.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    sparse.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    for k in 0..4000u64 {
        scripted(&mut every, k);
        scripted(&mut sparse, k);
        let r = every.reference(k).clone();
        // The other one is sampled only at some ticks (a controller that missed some, a
        // supervisor that joined late): where it is, it is bit for bit the same.
        if k % 7 == 0 || k % 100 == 0 {
            assert_eq!(sparse.reference(k), &r, "tick {k}");
        }
    }
}

#[test]
fn a_command_heard_late_starts_at_its_own_tick() {
    let cell = config("paper-two-link-approach.toml");
    let (mut on_time, mut late) = (Motion::new(&cell), Motion::new(&cell));
    on_time.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    late.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    let command = Command::Move {
        target: point(&[0.85, 1.15]),
        scaling: Scaling::FULL,
    };
    for k in 0..1504 {
        if k == 1500 {
            on_time.apply(k, 1, &command).unwrap();
        }
        on_time.reference(k);
        late.reference(k);
    }
    // The supervisor hears of the command of tick 1500 after sampling tick 1503.
    late.apply(1500, 1, &command).unwrap();
    for k in 1504..4000 {
        assert_eq!(late.reference(k), on_time.reference(k), "tick {k}");
    }
}

#[test]
fn stops_from_any_state_keep_the_jerk_and_acceleration_limits() {
    // rsruckig 3.0.1's time-synchronised velocity profiles can exceed the jerk limit; the
    // generator's stops brake each axis on its own. Random states, within the limits and
    // beyond them, sampled ten times a tick.
    let limits = Limits {
        dim: 3,
        velocity: point(&[1.0, 2.0, 0.5]),
        acceleration: point(&[5.0, 3.0, 8.0]),
        jerk: point(&[40.0, 20.0, 90.0]),
    };
    let mut planner = Planner::new(3, 1000.0);
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = |lo: f64, hi: f64| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        lo + (hi - lo) * (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for case in 0..500 {
        let beyond = if case % 2 == 0 { 1.0 } else { 1.5 };
        let mut from = State::ZERO;
        for i in 0..3 {
            from.p[i] = uniform(-1.0, 1.0);
            from.v[i] = uniform(-1.0, 1.0) * limits.velocity[i] * beyond;
            from.a[i] = uniform(-1.0, 1.0) * limits.acceleration[i] * beyond;
        }
        let duration = planner.plan_stop(&from, &limits).expect("a stop");
        let (mut s, mut previous) = (State::ZERO, State::ZERO);
        let steps = (duration / 1e-4).ceil() as usize + 10;
        for step in 0..=steps {
            planner.sample(step as f64 * 1e-4, &mut s);
            for i in 0..3 {
                if step > 0 {
                    let jerk = (s.a[i] - previous.a[i]) / 1e-4;
                    assert!(
                        jerk.abs() <= limits.jerk[i] * (1.0 + 1e-6),
                        "case {case} axis {i}: jerk {jerk} from {from:?}"
                    );
                }
                if beyond == 1.0 {
                    assert!(
                        s.a[i].abs() <= limits.acceleration[i] * (1.0 + 1e-9),
                        "case {case} axis {i}: acceleration {}",
                        s.a[i]
                    );
                }
            }
            previous = s;
        }
        for i in 0..3 {
            assert!(
                s.v[i].abs() < 1e-9 && s.a[i].abs() < 1e-9,
                "case {case}: {s:?}"
            );
        }
    }
}

#[test]
fn nothing_allocates_after_construction() {
    let cell = config("paper-two-link-approach.toml");
    let mut m = Motion::new(&cell);
    let mut validator = Validator::from_cell(&cell);
    let values = [0.9, 1.1, 1.0, 1.0, 1.05, 0.95];
    let before = allocations();
    m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    for k in 0..6000u64 {
        scripted(&mut m, k);
        if k == 3000 {
            let request = Request {
                kind: CommandKind::Waypoints,
                space: RequestSpace::Task,
                count: 2,
                values: &values,
                velocity: None,
                acceleration: None,
                scaling: Scaling::FULL,
            };
            let command = validator.validate(&request).unwrap();
            m.apply(k, 9, &command).unwrap();
            // A refusal allocates nothing either.
            let bad = Request {
                values: &[f64::NAN, 1.0],
                count: 2,
                kind: CommandKind::Move,
                ..request
            };
            assert!(validator.validate(&bad).is_err());
        }
        std::hint::black_box(m.reference(k));
        std::hint::black_box(m.status());
    }
    assert_eq!(allocations() - before, 0);
}

fn request(kind: CommandKind, space: RequestSpace, values: &[f64]) -> Request<'_> {
    Request {
        kind,
        space,
        count: values.len(),
        values,
        velocity: None,
        acceleration: None,
        scaling: Scaling::FULL,
    }
}

#[test]
fn every_invalid_request_is_refused_with_its_reason() {
    let cell = config("paper-two-link-approach.toml");
    let mut v = Validator::from_cell(&cell);
    let reason = |v: &mut Validator, r: &Request| v.validate(r).unwrap_err().reason;
    let joint = RequestSpace::Joint;
    let task = RequestSpace::Task;
    assert_eq!(
        reason(&mut v, &request(CommandKind::Move, joint, &[0.1])),
        Reason::WrongDimension
    );
    assert_eq!(
        reason(
            &mut v,
            &request(CommandKind::Move, task, &[1.0, f64::INFINITY])
        ),
        Reason::NonFinite
    );
    // robot.joint_limits = [[-1.0, 1.0], [0.2, 2.8]]: q2 = 3.0 is beyond; the bound is named.
    let e = v
        .validate(&request(CommandKind::Move, joint, &[0.0, 3.0]))
        .unwrap_err();
    assert_eq!(
        (e.reason, e.index, e.bound),
        (Reason::OutsideJointLimits, 1, 2.8)
    );
    assert_eq!(
        reason(&mut v, &request(CommandKind::Move, task, &[2.5, 0.0])),
        Reason::Unreachable
    );
    // A task target whose elbow-up solution leaves the joint limits: (0, -1.9) needs q1 < -1.
    assert_eq!(
        reason(&mut v, &request(CommandKind::Move, task, &[0.0, -1.9])),
        Reason::OutsideJointLimits
    );
    let slow = Request {
        scaling: Scaling {
            velocity: 0.0,
            acceleration: 1.0,
        },
        ..request(CommandKind::Move, task, &[1.0, 1.1])
    };
    assert_eq!(reason(&mut v, &slow), Reason::BadScaling);
    let fast = Request {
        velocity: Some(&[5.0, 0.0]),
        ..request(CommandKind::Servo, task, &[1.0, 1.1])
    };
    let e = v.validate(&fast).unwrap_err();
    assert_eq!((e.reason, e.bound), (Reason::VelocityOutsideLimits, 1.0));
    // A joint target of a task-space cell is mapped by the kinematics: (0, pi/2) is (1, 1).
    match v
        .validate(&request(
            CommandKind::Move,
            joint,
            &[0.0, std::f64::consts::FRAC_PI_2],
        ))
        .unwrap()
    {
        Command::Move { target, .. } => {
            assert!((target[0] - 1.0).abs() < 1e-12 && (target[1] - 1.0).abs() < 1e-12)
        }
        other => panic!("{other:?}"),
    }
    // A three-link arm in joint space has no inverse nerve can take.
    let three = config("planar-three-link.toml");
    assert_eq!(
        reason(
            &mut Validator::from_cell(&three),
            &request(CommandKind::Move, task, &[0.5, 0.5])
        ),
        Reason::Unsupported
    );
}

#[test]
fn an_approached_trajectory_beyond_the_limits_and_a_refused_script_are_named_at_load() {
    let mut cell = config("paper-two-link-approach.toml");
    cell.motion.as_mut().unwrap().max_acceleration = nerve_config::PerAxis::All(3.0);
    let problems = nerve_motion::problems(&cell);
    assert!(
        problems
            .iter()
            .any(|p| p.key == "motion.max_acceleration" && p.message.contains("3.9478")),
        "{problems:#?}"
    );
    // The paper's own step start follows no limit: nothing to check.
    let mut step = config("paper-two-link.toml");
    step.motion.as_mut().unwrap().max_acceleration = nerve_config::PerAxis::All(3.0);
    assert!(nerve_motion::problems(&step).is_empty());
    let mut scripted = config("paper-two-link-approach.toml");
    scripted.commands.script = vec![nerve_config::ScriptCommand {
        at_s: 1.0,
        kind: nerve_config::ScriptKind::Move,
        joints: Some(vec![0.0, 3.0]),
        task: None,
        joint_points: None,
        task_points: None,
        velocity_scaling: None,
        acceleration_scaling: None,
    }];
    let problems = nerve_motion::problems(&scripted);
    assert!(
        problems
            .iter()
            .any(|p| p.key == "commands.script[0]" && p.message.contains("outside_joint_limits")),
        "{problems:#?}"
    );
}

/// A 0.05 rad circle in joint space at half a turn a second: its point, velocity and
/// acceleration at `t`.
fn circle(t: f64) -> ([f64; MAX_JOINTS], [f64; MAX_JOINTS], [f64; MAX_JOINTS]) {
    let (r, w) = (0.05, std::f64::consts::PI);
    let (c, s) = ((w * t).cos(), (w * t).sin());
    (
        point(&[0.95 + r * c, 1.0 + r * s]),
        point(&[-r * w * s, r * w * c]),
        point(&[-r * w * w * c, -r * w * w * s]),
    )
}

#[test]
fn a_servo_stream_is_followed_on_its_path_through_late_targets_and_clock_noise() {
    let cell = config("paper-two-link-approach.toml");
    let mut m = Motion::new(&cell);
    m.start(0, &[1.0, 1.0], &[0.0, 0.0]);
    // As a client on another process sends them: a target every 3 to 5 ticks (250 Hz),
    // each up to 2 ms old when the loop takes it, carried on to its tick by its age as the
    // controller does, with the two processes' clocks disagreeing by up to 0.1 ms.
    let mut seed = 12345u64;
    let mut random = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut worst, mut next): (f64, u64) = (0.0, 0);
    let mut refs = Vec::new();
    for k in 0..4000u64 {
        let t = k as f64 * 1e-3;
        if k == next {
            let sent = t - 0.002 * random();
            let (target, velocity, acceleration) = circle(sent);
            let age = t - sent + 1e-4 * (random() - 0.5);
            let servo = Command::Servo {
                target,
                velocity,
                acceleration,
            };
            m.apply(k, k, &servo.carried_on(age)).unwrap();
            next = k + 3 + (random() * 3.0) as u64;
        }
        let reference = m.reference(k).clone();
        // The stream starts at full speed beside a reference at rest: the first second
        // is the catching up (by Ruckig's plans, the quintic being beyond the limits).
        if t > 1.0 {
            let (p, _, _) = circle(t);
            worst = worst.max((reference.p[0] - p[0]).hypot(reference.p[1] - p[1]));
        }
        refs.push(reference);
    }
    // Time-optimal replanning at each target wobbles by centimetres here; a quintic to the
    // path 50 ms on stays on it.
    assert!(worst < 1e-4, "{worst} rad off the stream");
    assert_within(&refs, m.limits(), 1e-3, "servo stream");
    assert_eq!(m.phase(), Phase::Servo);
    // The stream stops: a coast of commands.servo_max_age_ms, then a stop, then held.
    for k in 4000..6000 {
        refs.push(m.reference(k).clone());
    }
    assert_eq!(m.phase(), Phase::Held);
    assert_within(&refs[3900..], m.limits(), 1e-3, "the stream's end");
}
