//! The simulator's physics and the paper's cells, run offline as `nerve sim` runs them.

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use nerve_config::CellConfig;
use nerve_model::{LinkShape, Manipulator, PlanarChain, PlanarLink, Robot, TwoLinkArm};
use nerve_report::{Field, Trace, metrics};
use nerve_sim::{SimPlant, run_offline};

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn run(name: &str) -> (CellConfig, Trace) {
    let cell = config(name);
    let run = run_offline(&cell, 0, |_, _| {});
    assert!(run.error.is_none(), "{name}: {:?}", run.error);
    assert_eq!(Some(run.trace.tracked_rows() as u64), cell.timing.cycles());
    (cell, run.trace)
}

/// Largest error over t >= duration / 2 (up to the duration: the run's end is not tracked).
fn max_error_second_half(cell: &CellConfig, trace: &Trace) -> f64 {
    let half = cell.timing.second_half_s();
    trace
        .series(Field::T, 0)
        .zip(trace.series(Field::ENorm, 0))
        .take(trace.tracked_rows())
        .filter(|(t, _)| *t >= half)
        .map(|(_, e)| e)
        .fold(0.0, f64::max)
}

fn energy_drift(robot: Robot, q0: &[f64]) -> (f64, f64) {
    let n = robot.dof();
    let mut m = DMatrix::zeros(n, n);
    let q0 = DVector::from_column_slice(q0);
    let dq0 = DVector::from_element(n, 0.5);
    let e0 = robot.total_energy(&q0, &dq0, &mut m);
    let mut plant = SimPlant::new(robot.clone(), q0, dq0, 1000.0, 4);
    let zero = DVector::zeros(n);
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        plant.step(&zero).unwrap();
        let (q, dq) = plant.state();
        worst = worst.max((robot.total_energy(q, dq, &mut m) - e0).abs());
    }
    (worst, e0.abs().max(1.0))
}

#[test]
fn energy_is_conserved_without_torque_or_friction() {
    // RK4 at 4 x 1 kHz: the local error is O(h^5); over 10 s of swinging the energy stays
    // within a few parts per million of its start.
    let (drift, scale) = energy_drift(Robot::TwoLink(TwoLinkArm::paper()), &[0.3, 1.2]);
    assert!(
        drift < 1e-6 * scale,
        "two-link: energy drift {drift:e} J (scale {scale})"
    );
    let links = vec![PlanarLink::new(2.0, 0.5, LinkShape::UniformRod); 3];
    let (drift, scale) = energy_drift(
        Robot::Chain(PlanarChain::new(links, 9.81)),
        &[0.1, 0.7, -0.4],
    );
    assert!(
        drift < 1e-6 * scale,
        "three-link: energy drift {drift:e} J (scale {scale})"
    );
}

#[test]
fn viscous_friction_dissipates_energy() {
    let mut cell = config("paper-two-link.toml");
    cell.plant.sim = Some(nerve_config::SimConfig {
        friction: Some(nerve_config::FrictionConfig {
            viscous: Some(nerve_config::PerAxis::All(2.0)),
            coulomb: Some(nerve_config::PerAxis::All(0.5)),
        }),
        ..cell.sim().clone()
    });
    cell.robot.gravity = 0.0;
    cell.robot.dq0 = Some(vec![2.0, -1.0]);
    let mut plant = SimPlant::from_config(&cell);
    let robot = plant.robot().clone();
    let mut m = DMatrix::zeros(2, 2);
    let (q, dq) = plant.state();
    let initial = robot.total_energy(q, dq, &mut m);
    let mut previous = initial;
    for _ in 0..2000 {
        plant.step(&DVector::zeros(2)).unwrap();
        let (q, dq) = plant.state();
        let e = robot.total_energy(q, dq, &mut m);
        assert!(e <= previous + 1e-9, "energy rose from {previous} to {e}");
        previous = e;
    }
    assert!(
        previous < 0.25 * initial,
        "energy {previous} J of {initial} J left after 2 s"
    );
}

#[test]
fn payload_change_takes_effect_at_its_tick() {
    let cell = config("paper-two-link-robust.toml");
    let mut plant = SimPlant::from_config(&cell);
    let tau = DVector::zeros(2);
    while plant.tick() < 4999 {
        plant.step(&tau).unwrap();
    }
    assert_eq!(plant.robot().link_mass(1), 1.0, "before t = 5 s");
    plant.step(&tau).unwrap();
    assert_eq!(plant.time_s(), 5.0);
    assert_eq!(plant.robot().link_mass(1), 1.5, "from the tick at t = 5 s");
}

#[test]
fn paper_cell_converges_below_a_millimetre() {
    let (cell, trace) = run("paper-two-link.toml");
    let worst = max_error_second_half(&cell, &trace);
    assert!(worst < 1e-3, "max error over the second half {worst:e} m");
    // The first tick starts 0.1 m off the circle (x(0) = (1, 1), xd(0) = (1.1, 1)).
    assert!((trace.get(0, Field::ENorm)[0] - 0.1).abs() < 1e-12);
}

#[test]
fn boundary_layer_chatters_less_than_sign() {
    let (_, sign) = run("paper-two-link.toml");
    let (cell, layer) = run("paper-two-link-boundary.toml");
    let (c_sign, c_layer) = (
        metrics::torque(&sign).chatter_nm,
        metrics::torque(&layer).chatter_nm,
    );
    assert!(
        c_layer < 0.5 * c_sign,
        "chatter: boundary layer {c_layer} vs sign {c_sign} N m per tick"
    );
    assert!(max_error_second_half(&cell, &layer) < 1e-3);
}

#[test]
fn three_link_joint_space_cell_converges() {
    let (cell, trace) = run("planar-three-link.toml");
    let m = metrics::tracking(&trace, "joint", cell.timing.duration_s.unwrap(), 1e-3);
    let second_half = m
        .rms_second_half
        .expect("a full run reaches its second half");
    assert!(
        second_half < 5e-3,
        "rms over the second half {} rad",
        second_half
    );
    assert!(
        second_half < 0.5 * m.rms,
        "no convergence: {} vs {}",
        second_half,
        m.rms
    );
}

#[test]
fn offline_runs_are_deterministic() {
    let (_, a) = run("paper-two-link-robust.toml");
    let (_, b) = run("paper-two-link-robust.toml");
    let bits = |t: &Trace| {
        t.series(Field::Tau, 0)
            .chain(t.series(Field::Tau, 1))
            .map(f64::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
}

#[test]
fn an_unstable_loop_ends_with_an_error_and_keeps_its_trace() {
    let mut cell = config("paper-two-link-pd.toml");
    // A derivative gain far beyond the discrete-time limit at 1 kHz, and no torque limit or
    // slew to keep the arm within reach.
    cell.controller.kd = Some(nerve_config::PerAxis::All(1e6));
    cell.robot.torque_limit = None;
    cell.robot.torque_rate_limit = None;
    let run = run_offline(&cell, 0, |_, _| {});
    assert!(run.error.is_some());
    assert!(run.trace.rows() > 0 && (run.trace.rows() as u64) < cell.timing.cycles().unwrap());
}

#[test]
fn the_offline_runner_applies_the_torque_limit() {
    let mut cell = config("paper-two-link.toml");
    cell.robot.torque_limit = Some(nerve_config::PerAxis::Each(vec![60.0, 20.0]));
    let run = run_offline(&cell, 0, |_, _| {});
    assert!(run.error.is_none(), "{:?}", run.error);
    let torque = metrics::torque(&run.trace);
    // The paper cell asks for 251 N m on joint 1 at t = 0.037 s: the limit holds it at 60.
    assert_eq!(torque.max_nm[0], 60.0);
    assert!(
        torque.max_nm[1] <= 20.0 && torque.min_nm[1] >= -20.0,
        "{torque:?}"
    );
}

#[test]
fn an_actuation_delay_applies_each_torque_periods_later() {
    let mut cell = config("paper-two-link.toml");
    cell.plant.sim = Some(nerve_config::SimConfig {
        actuation_delay_cycles: 2,
        ..cell.sim().clone()
    });
    let mut plant = SimPlant::from_config(&cell);
    let commands: Vec<DVector<f64>> = (1..=5)
        .map(|i| DVector::from_vec(vec![i as f64, -(i as f64)]))
        .collect();
    let mut acted = Vec::new();
    for c in &commands {
        let due = plant.due_torque(c).clone();
        plant.step(c).unwrap();
        assert_eq!(
            plant.applied(),
            &due,
            "due_torque foretells what step applies"
        );
        acted.push(plant.applied()[0]);
    }
    // Nothing acts before the first command has waited two periods.
    assert_eq!(acted, [0.0, 0.0, 1.0, 2.0, 3.0]);
}

#[test]
fn the_paper_cell_still_converges_with_one_period_of_actuation_delay() {
    let mut cell = config("paper-two-link.toml");
    cell.plant.sim = Some(nerve_config::SimConfig {
        actuation_delay_cycles: 1,
        ..cell.sim().clone()
    });
    let run = run_offline(&cell, 0, |_, _| {});
    assert!(run.error.is_none(), "{:?}", run.error);
    let worst = max_error_second_half(&cell, &run.trace);
    assert!(worst < 1e-3, "max error over the second half {worst:e} m");
}

#[test]
fn the_approached_paper_cell_starts_at_gravity_and_stays_within_its_bound_and_its_limits() {
    let (cell, trace) = run("paper-two-link-approach.toml");
    let robot = cell.plant_robot();
    let rows = trace.tracked_rows();
    let column = |f: Field, i: usize| -> Vec<f64> { trace.series(f, i).take(rows).collect() };
    let (q, dq, tau) = (
        [column(Field::Q, 0), column(Field::Q, 1)],
        [column(Field::Dq, 0), column(Field::Dq, 1)],
        [column(Field::Tau, 0), column(Field::Tau, 1)],
    );
    let at = |k: usize| {
        (
            DVector::from_vec(vec![q[0][k], q[1][k]]),
            DVector::from_vec(vec![dq[0][k], dq[1][k]]),
            [tau[0][k], tau[1][k]],
        )
    };
    // The bound holds from the first tick: no grace.
    let bound = cell.supervisor.max_tracking_error.unwrap();
    assert_eq!(cell.supervisor.grace_s, 0.0);
    let worst = column(Field::ENorm, 0).into_iter().fold(0.0, f64::max);
    assert!(worst < bound, "|e| reached {worst} m, bound {bound} m");
    // The first tick holds the arm against gravity where it stands, and moves it no more.
    let (q0, _, tau0) = at(0);
    let mut g = DVector::zeros(2);
    robot.gravity(&q0, &mut g);
    let g0 = g.clone();
    for i in 0..2 {
        assert!(
            (tau0[i] - g0[i]).abs() < 1.0,
            "joint {i}: {} N m at the first tick, gravity {} N m",
            tau0[i],
            g0[i]
        );
    }
    // The approach, tick by tick as the controller's generator plays it.
    let mut motion = nerve_motion::Motion::new(&cell);
    let x0 = robot.end_effector(&q0);
    motion.start(0, &[x0[0], x0[1]], &[0.0, 0.0]);
    let end = (0..rows as u64)
        .find(|&k| {
            motion.reference(k);
            motion.phase() == nerve_motion::Phase::Trajectory
        })
        .expect("the approach ends") as usize;
    // What the limits imply at each tick: gravity, plus the inertia of the largest task-space
    // acceleration [motion] allows, plus the velocity terms, at the measured state
    // (M q'' + C q' + G with q'' = J^-1 (x'' - J' q')).
    let a_max = motion.limits().acceleration;
    let (mut m, mut c, mut j, mut jd) = (
        DMatrix::zeros(2, 2),
        DMatrix::zeros(2, 2),
        DMatrix::zeros(2, 2),
        DMatrix::zeros(2, 2),
    );
    let (mut implied, mut peak) = ([0.0f64; 2], [0.0f64; 2]);
    for k in 0..end {
        let (qk, dqk, tau_k) = at(k);
        robot.mass_matrix(&qk, &mut m);
        robot.coriolis_matrix(&qk, &dqk, &mut c);
        robot.gravity(&qk, &mut g);
        robot.jacobian(&qk, &mut j);
        robot.jacobian_dot(&qk, &dqk, &mut jd);
        let m_jinv = &m * j.clone().try_inverse().expect("away from a singularity");
        let velocity_terms = &c * &dqk + &m_jinv * (&jd * &dqk);
        for i in 0..2 {
            let inertia: f64 = (0..2).map(|l| m_jinv[(i, l)].abs() * a_max[l]).sum();
            implied[i] = implied[i].max(g[i].abs() + velocity_terms[i].abs() + inertia);
            peak[i] = peak[i].max(tau_k[i].abs());
        }
    }
    eprintln!(
        "approach of {end} ticks: peak torque {peak:?} N m, the limits imply {implied:?} N m, \
         first tick {:?}, gravity there {:?}",
        tau0,
        (g0[0], g0[1])
    );
    for i in 0..2 {
        assert!(
            peak[i] <= implied[i],
            "joint {i}: {} N m during the approach, the limits imply at most {} N m",
            peak[i],
            implied[i]
        );
    }
}
