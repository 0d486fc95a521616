//! The simulator through the plant-adapter contract, as the plant process drives it.

use std::path::PathBuf;

use nerve_config::CellConfig;
use nerve_plant::{FaultKind, HealthStatus, Measurement, PlantAdapter};
use nerve_sim::SimAdapter;

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn the_brake_brings_the_arm_to_rest_and_holds_it_against_gravity() {
    let mut cell = config("paper-two-link.toml");
    cell.robot.dq0 = Some(vec![1.0, -0.5]);
    let decel = cell.sim().brake_deceleration;
    let mut plant = SimAdapter::from_config(&cell);
    plant.start().unwrap();
    assert!(plant.supports_lockstep());
    assert_eq!(plant.measure(0), Ok(Measurement::Complete));
    plant.safe_stop();
    assert!(plant.is_stopping() && !plant.at_rest());
    // 1 rad/s at 20 rad/s^2 stands after 50 ms: 50 ticks, and one more to see it stand.
    let mut ticks = 0;
    while !plant.at_rest() {
        // Whatever is commanded, the brake runs.
        plant.apply(&[1e3, -1e3]).unwrap();
        ticks += 1;
        assert!(ticks < 1000, "never came to rest");
    }
    assert_eq!(ticks, (1.0 / decel * 1000.0) as usize);
    let (q, _) = plant.state();
    let held = q.to_vec();
    for _ in 0..500 {
        let applied = plant.apply(&[1e3, -1e3]).unwrap();
        assert_eq!(applied, &[0.0, 0.0], "a held arm gets no motor torque");
    }
    let (q, dq) = plant.state();
    assert_eq!(
        q,
        held.as_slice(),
        "held where it stood, gravity notwithstanding"
    );
    assert_eq!(dq, &[0.0, 0.0]);
    assert_eq!(plant.health().status, HealthStatus::Ok);
}

#[test]
fn a_simulator_that_goes_unstable_faults_and_stays_faulted() {
    let cell = config("paper-two-link.toml");
    let mut plant = SimAdapter::from_config(&cell);
    let err = plant.apply(&[f64::NAN, 0.0]).unwrap_err();
    assert_eq!(err.kind, FaultKind::NonFiniteState);
    let health = plant.health();
    assert_eq!(health.status, HealthStatus::Faulted);
    assert_eq!(health.fault, Some(err));
    assert_eq!(plant.apply(&[0.0, 0.0]).unwrap_err(), err);
}

#[test]
fn apply_returns_the_delayed_torque_that_acts() {
    let mut cell = config("paper-two-link.toml");
    cell.plant.sim = Some(nerve_config::SimConfig {
        actuation_delay_cycles: 1,
        ..cell.sim().clone()
    });
    let mut plant = SimAdapter::from_config(&cell);
    assert_eq!(plant.apply(&[3.0, 4.0]).unwrap(), &[0.0, 0.0]);
    assert_eq!(plant.apply(&[5.0, 6.0]).unwrap(), &[3.0, 4.0]);
}
