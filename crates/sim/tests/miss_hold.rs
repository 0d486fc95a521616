//! What a run of missing torques does to a simulated arm: the plant's safety policy and its
//! hold law (nerve-plant) against the simulator, as the plant process drives them, beside the
//! torque interface that holds the last torque (the baseline, measured in the same test).

use std::path::PathBuf;

use nalgebra::DVector;
use nerve_config::CellConfig;
use nerve_model::Manipulator;
use nerve_plant::{MissHold, SafetyParams, SafetyPolicy, TorqueOffer};
use nerve_sim::SimPlant;

fn config(name: &str) -> CellConfig {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    CellConfig::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

struct Outcome {
    /// The largest |dq| per joint over the misses, rad/s.
    peak: Vec<f64>,
    /// |dq| per joint at the last miss.
    last: Vec<f64>,
    /// Times each joint's velocity changed sign while above a thousandth of its peak: a
    /// brake that overshoots.
    reversals: Vec<u32>,
}

/// The arm stands at q0 and the controller's last torque is gravity plus `offset` on every
/// joint (what a tracking controller adds to gravity, taken back a tick later); then
/// `misses` ticks without an answer. `fade`: the plant's policy and hold law (braking with
/// the cell's time constant, or `damping` s); otherwise the last torque is held.
fn silent_controller(
    cell: &CellConfig,
    offset: f64,
    misses: u64,
    fade: bool,
    damping: Option<f64>,
) -> Outcome {
    let n = cell.joints();
    let mut cell = cell.clone();
    cell.plant.max_missed_cycles = misses as u32 + 1;
    let mut plant = SimPlant::from_config(&cell);
    let mut policy = SafetyPolicy::new(SafetyParams::from_cell(&cell));
    let mut hold = match damping {
        Some(d) => MissHold::new(cell.plant_robot(), d),
        None => MissHold::from_cell(&cell),
    };
    let mut g = DVector::zeros(n);
    plant.robot().gravity(&plant.state().0.clone(), &mut g);
    let last: Vec<f64> = g.iter().map(|g| g + offset).collect();
    assert_eq!(policy.offer_torque(0, 0, n, &last), TorqueOffer::Taken);
    let mut command = DVector::from_column_slice(policy.command());
    plant.step(&command).unwrap();
    let mut peak = vec![0.0f64; n];
    let mut velocities = Vec::new();
    for k in 1..=misses {
        if fade {
            let (q, dq) = plant.state();
            let (q, dq) = (q.as_slice().to_vec(), dq.as_slice().to_vec());
            policy.torque_missing(k, hold.target(&q, &dq));
            command.copy_from_slice(policy.command());
        }
        plant.step(&command).unwrap();
        for (p, v) in peak.iter_mut().zip(plant.state().1.iter()) {
            *p = p.max(v.abs());
        }
        velocities.push(plant.state().1.clone());
        assert!(!policy.stopped(), "{:?}", policy.latched());
    }
    let last = plant.state().1.iter().map(|v| v.abs()).collect();
    let reversals = (0..n)
        .map(|j| {
            let significant: Vec<f64> = velocities
                .iter()
                .map(|v| v[j])
                .filter(|v| v.abs() > 1e-3 * peak[j])
                .collect();
            significant.windows(2).filter(|w| w[0] * w[1] < 0.0).count() as u32
        })
        .collect();
    Outcome {
        peak,
        last,
        reversals,
    }
}

#[test]
fn a_silent_controller_leaves_the_ur5e_braked_not_spun_by_its_last_torque() {
    // The case CI met: wrist 3 (1.3e-4 kg m^2 about its axis) under a held torque.
    let cell = config("ur5e-joint.toml");
    let held = silent_controller(&cell, 0.1, 200, false, None);
    let faded = silent_controller(&cell, 0.1, 200, true, None);
    // The baseline: 0.1 N m held for 200 ms spins the wrist (measured: 152 rad/s); the fade
    // peaks at 3.4 rad/s there and leaves 0.085 rad/s after the 200 ms.
    assert!(held.peak[5] > 50.0, "held: {:?}", held.peak);
    for j in 0..6 {
        assert!(faded.peak[j] < 5.0, "joint {}: {:?}", j + 1, faded.peak);
        assert!(
            faded.last[j] < 0.1 * faded.peak[j].max(1e-3),
            "joint {} still moving: {:?} of peak {:?}",
            j + 1,
            faded.last,
            faded.peak
        );
    }
}

#[test]
fn the_hold_law_brakes_without_overshoot_through_a_period_of_actuation_delay() {
    // The paper cell with one period of delay at 250 Hz (the cell that does not converge
    // under its controller) and the fastest brake validation allows: four periods.
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper-two-link-delay.toml");
    let set = |key: &str, v: f64| (key.to_string(), toml::Value::Float(v));
    let cell = CellConfig::load_with(
        &path,
        &[
            set("loop.rate_hz", 250.0),
            set("plant.miss_damping_s", 4.0 / 250.0),
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    // One period faster is refused, naming the key.
    let err = CellConfig::load_with(
        &path,
        &[
            set("loop.rate_hz", 250.0),
            set("plant.miss_damping_s", 3.0 / 250.0),
        ],
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("plant.miss_damping_s") && err.contains("4 periods"),
        "{err}"
    );
    let faded = silent_controller(&cell, 5.0, 250, true, None);
    for j in 0..2 {
        assert!(
            faded.last[j] < 1e-3 * faded.peak[j],
            "{:?} {:?}",
            faded.last,
            faded.peak
        );
    }
    assert_eq!(faded.reversals, [0, 0], "{:?}", faded.peak);
    // The reason for the rule: half of it (two periods) rings through the delay.
    let ringing = silent_controller(&cell, 5.0, 250, true, Some(2.0 / 250.0));
    assert!(
        ringing.reversals.iter().any(|&r| r >= 2),
        "{:?}",
        ringing.reversals
    );
}
